//! The one Rhai engine shared by `drive run`, the REPL and the script tests.

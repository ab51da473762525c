//! The standard library of Rhai modules (`stdlib/*.rhai`), embedded in the
//! binary at build time so `import "train"` works from any folder.

/// The standard library, `(module name, source)`, embedded at build time.
pub static EMBEDDED_STDLIB: &[(&str, &str)] = include!(concat!(env!("OUT_DIR"), "/stdlib.rs"));

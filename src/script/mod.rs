//! The script API: Rhai registrations only, no learning logic.
//!
//! Each layer's API lives in its own file and exposes `register(engine)`.
pub mod tensor;

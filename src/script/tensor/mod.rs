//! Tensor handles for scripts. Every operation runs natively on the whole
//! tensor, so autograd flows through script-defined functions.
//!
//! Errors from libtorch (a shape mismatch, say) become script errors that
//! name the operation; they never panic: every call goes through tch's
//! fallible `f_*` variants.
//!
//! - [`handle`]: the `Tensor` handle, dtypes and errors;
//! - [`convert`]: script values to tensors and back, argument checks;
//! - [`ops`]: the exported operations;
//! - [`rng`]: the savable random generator `rng(seed)`.

mod convert;
mod handle;
mod ops;
mod rng;

pub use convert::{
    display, flat_values, from_dynamic, from_dynamic_as, new_shape, shape_arg, to_dynamic,
};
pub use handle::{dtype_name, parse_dtype, torch_error, Tensor};
pub use rng::Rng;

/// Registers the `Tensor` and `Rng` types and their functions.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<Tensor>();
    engine.build_type::<Rng>();
    engine.register_global_module(ops::module().into());
    engine.register_global_module(rhai::exported_module!(rng::rng_module).into());
}

//! Assertions for scripts and script test fixtures (`tests/scripts/**`).
//!
//! A failed assertion is an ordinary script error, so it carries the
//! file:line:col of the call like any other error.

use super::tensor::from_dynamic_as;
use crate::script::args::{bare_message, is_fatal, ApiResult};
use rhai::plugin::*;
use rhai::{Dynamic, FnPtr, NativeCallContext};

/// The largest absolute difference of two numbers, tensors or arrays, or an
/// error when their shapes differ.
fn max_abs_diff(a: &Dynamic, b: &Dynamic) -> ApiResult<(f64, String, String)> {
    if let (Ok(x), Ok(y)) = (number(a), number(b)) {
        return Ok(((x - y).abs(), x.to_string(), y.to_string()));
    }
    // Arrays become float64 directly, so expected values keep every digit.
    let as_tensor = |d: &Dynamic| match d.clone().try_cast::<super::tensor::Tensor>() {
        Some(t) => Ok(t.0),
        None => from_dynamic_as(d, Some(tch::Kind::Double)),
    };
    let ta = as_tensor(a)?;
    let tb = as_tensor(b)?;
    if ta.numel() != 1 && tb.numel() != 1 && ta.size() != tb.size() {
        return Err(format!(
            "assert_close: shapes differ: {:?} vs {:?}",
            ta.size(),
            tb.size()
        )
        .into());
    }
    let da = ta
        .detach()
        .to_device(tch::Device::Cpu)
        .to_kind(tch::Kind::Double);
    let db = tb
        .detach()
        .to_device(tch::Device::Cpu)
        .to_kind(tch::Kind::Double);
    let diff = (&da - &db).abs();
    // NaN anywhere must fail, and max() would hide it behind larger values.
    let worst = if diff.isnan().any().int64_value(&[]) != 0 {
        f64::NAN
    } else {
        diff.max().double_value(&[])
    };
    Ok((
        worst,
        super::tensor::display(&ta),
        super::tensor::display(&tb),
    ))
}

fn number(d: &Dynamic) -> Result<f64, ()> {
    d.as_float()
        .or_else(|_| d.as_int().map(|i| i as f64))
        .map_err(|_| ())
}

#[export_module]
pub mod testing_module {
    use super::*;

    /// Fails the script with `message` unless `condition` is true.
    #[rhai_fn(name = "assert", return_raw)]
    pub fn assert_msg(condition: bool, message: &str) -> ApiResult<()> {
        if condition {
            Ok(())
        } else {
            Err(format!("assertion failed: {message}").into())
        }
    }
    /// Fails the script unless `condition` is true.
    #[rhai_fn(name = "assert", return_raw)]
    pub fn assert_plain(condition: bool) -> ApiResult<()> {
        assert_msg(condition, "condition is false")
    }
    /// Fails unless `a == b` (any two values Rhai can compare).
    #[rhai_fn(return_raw)]
    pub fn assert_eq(context: NativeCallContext, a: Dynamic, b: Dynamic) -> ApiResult<()> {
        let equal = context
            .call_native_fn::<bool>("==", (a.clone(), b.clone()))
            .unwrap_or(false);
        if equal {
            Ok(())
        } else {
            Err(format!("assertion failed: {a:?} != {b:?}").into())
        }
    }
    /// Fails unless numbers, tensors or arrays `a` and `b` differ by at most
    /// `tol` in every element (absolute difference; NaN always fails).
    #[rhai_fn(return_raw)]
    pub fn assert_close(a: Dynamic, b: Dynamic, tol: f64) -> ApiResult<()> {
        let (worst, sa, sb) = max_abs_diff(&a, &b)?;
        if worst <= tol {
            Ok(())
        } else {
            Err(format!(
                "assert_close failed: max |a - b| = {worst:e} > tol {tol:e}\n  a = {sa}\n  b = {sb}"
            )
            .into())
        }
    }
    /// Calls `f` and fails unless it raises an error; returns the error's
    /// message so the script can check it.
    #[rhai_fn(return_raw)]
    pub fn assert_err(context: NativeCallContext, f: FnPtr) -> ApiResult<String> {
        match f.call_within_context::<Dynamic>(&context, ()) {
            Ok(value) => Err(format!(
                "assert_err failed: expected an error, but the function returned {value:?}"
            )
            .into()),
            Err(err) if is_fatal(&err) => Err(err),
            Err(err) => Ok(bare_message(&err)),
        }
    }
    /// Calls `f` and fails unless it raises an error whose message contains
    /// `expected`; returns the message.
    #[rhai_fn(name = "assert_err", return_raw)]
    pub fn assert_err_containing(
        context: NativeCallContext,
        f: FnPtr,
        expected: &str,
    ) -> ApiResult<String> {
        let message = assert_err(context, f)?;
        if message.contains(expected) {
            Ok(message)
        } else {
            Err(format!(
                "assert_err failed: the error was `{message}`, which does not contain `{expected}`"
            )
            .into())
        }
    }
}

/// Registers the assertions.
pub fn register(engine: &mut rhai::Engine) {
    engine.register_global_module(rhai::exported_module!(testing_module).into());
}

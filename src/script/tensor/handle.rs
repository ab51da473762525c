//! The tensor handle scripts hold, its dtypes, and the errors tensor
//! operations give: libtorch's errors become script errors that name the
//! operation, and numbers are checked before tch sees them (its Scalar
//! conversion panics on a value the dtype cannot hold).

use rhai::{CustomType, EvalAltResult};
use tch::{Kind, TchError};

use crate::script::args::ApiResult;

/// A handle to a native libtorch tensor (float32 unless made otherwise).
/// Arithmetic (`+ - * /`, unary `-`) broadcasts and mixes tensors and numbers;
/// `< <= > >=` give boolean masks. Operations run on the whole tensor and keep
/// the autograd graph, so script functions of tensors can be differentiated.
#[derive(Debug, CustomType)]
#[rhai_type(name = "Tensor")]
pub struct Tensor(#[rhai_type(skip)] pub tch::Tensor);

impl Clone for Tensor {
    fn clone(&self) -> Self {
        Tensor(self.0.shallow_clone())
    }
}

impl From<tch::Tensor> for Tensor {
    fn from(t: tch::Tensor) -> Self {
        Tensor(t)
    }
}

/// A script error naming the operation; libtorch's message is cut to its
/// first line (the rest is a C++ backtrace).
pub fn torch_error(op: &str) -> impl FnOnce(TchError) -> Box<EvalAltResult> + '_ {
    move |e| {
        let text = match &e {
            TchError::Torch(msg) => msg.clone(),
            other => other.to_string(),
        };
        let first = text
            .lines()
            .map(str::trim)
            .find(|l| !l.is_empty())
            .unwrap_or("libtorch error");
        format!("Tensor.{op}: {first}").into()
    }
}

pub(super) fn script_error(msg: impl Into<String>) -> Box<EvalAltResult> {
    msg.into().into()
}

/// The script-facing name of a dtype: `float32`, `int64`, `bool`, ...
pub fn dtype_name(kind: Kind) -> &'static str {
    match kind {
        Kind::Float => "float32",
        Kind::Double => "float64",
        Kind::Half => "float16",
        Kind::BFloat16 => "bfloat16",
        Kind::Int64 => "int64",
        Kind::Int => "int32",
        Kind::Int16 => "int16",
        Kind::Int8 => "int8",
        Kind::Uint8 => "uint8",
        Kind::Bool => "bool",
        _ => "other",
    }
}

/// Parses a dtype name (`float32`/`float`, `float64`/`double`, `int64`/`long`, ...).
pub fn parse_dtype(name: &str) -> Option<Kind> {
    Some(match name {
        "float32" | "float" | "f32" => Kind::Float,
        "float64" | "double" | "f64" => Kind::Double,
        "float16" | "half" => Kind::Half,
        "bfloat16" => Kind::BFloat16,
        "int64" | "long" | "i64" => Kind::Int64,
        "int32" | "int" | "i32" => Kind::Int,
        "int16" => Kind::Int16,
        "int8" => Kind::Int8,
        "uint8" | "u8" => Kind::Uint8,
        "bool" => Kind::Bool,
        _ => return None,
    })
}

pub(super) fn dtype_arg(name: &str) -> ApiResult<Kind> {
    parse_dtype(name).ok_or_else(|| {
        script_error(format!(
            "unknown dtype `{name}` (expected float32, float64, float16, bfloat16, int64, int32, int16, int8, uint8 or bool)"
        ))
    })
}

pub(super) fn is_float(kind: Kind) -> bool {
    matches!(
        kind,
        Kind::Float | Kind::Double | Kind::Half | Kind::BFloat16
    )
}

/// Checks that `value` converts to `kind` the way libtorch converts the
/// number arguments of an op: a finite float must fit the range of a float
/// kind, and an int kind takes only finite values in its range.
///
/// Why not let libtorch say so: tch drops an op's number argument before it
/// reads libtorch's error, and that drop panics on the pending error. So
/// every op taking a number is checked here first and cannot fail after.
pub(super) fn check_number(op: &str, value: f64, kind: Kind) -> ApiResult<()> {
    let (lowest, highest) = match kind {
        Kind::Double | Kind::Bool => return Ok(()),
        Kind::Float => (f32::MIN as f64, f32::MAX as f64),
        Kind::Half => (-65504.0, 65504.0),
        Kind::BFloat16 => (-3.389_531_389_251_535e38, 3.389_531_389_251_535e38),
        Kind::Int64 => (i64::MIN as f64, i64::MAX as f64),
        Kind::Int => (i32::MIN as f64, i32::MAX as f64),
        Kind::Int16 => (i16::MIN as f64, i16::MAX as f64),
        Kind::Int8 => (i8::MIN as f64, i8::MAX as f64),
        Kind::Uint8 => (0.0, 255.0),
        _ => return Ok(()),
    };
    let fits = if is_float(kind) {
        !value.is_finite() || (lowest..=highest).contains(&value)
    } else {
        value.is_finite() && (lowest..=highest).contains(&value)
    };
    if fits {
        Ok(())
    } else {
        Err(script_error(format!(
            "Tensor.{op}: {value:e} does not fit the {} the op computes in",
            dtype_name(kind)
        )))
    }
}

/// The kind a float argument of an op on `t` is converted to (PyTorch's
/// promotion: a float number makes an integer tensor's op float32).
pub(super) fn float_arg_kind(t: &tch::Tensor) -> Kind {
    if is_float(t.kind()) {
        t.kind()
    } else {
        Kind::Float
    }
}

pub(super) fn options(kind: Kind) -> (Kind, tch::Device) {
    (kind, crate::device::default_device())
}

//! The tensor operations scripts call: creation, arithmetic and comparison
//! operators, reductions, shape changes, autograd. Each goes through tch's
//! fallible `f_*` variant.

use rhai::plugin::*;

use super::convert::*;
use super::handle::*;
use crate::script::args::ApiResult;

#[export_module]
pub mod tensor_module {
    use super::{
        dim_arg, dtype_arg, from_dynamic, new_shape, options, shape_arg, tensors_arg, to_dynamic,
        torch_error, ApiResult, Tensor,
    };
    use crate::script::sizes;
    use rhai::{Array, Dynamic, FnPtr, ImmutableString, NativeCallContext, FLOAT, INT};
    use tch::Kind;

    // ---- creation ------------------------------------------------------

    /// A float32 tensor of zeros with the given shape (an int or an array of ints).
    #[rhai_fn(return_raw)]
    pub fn zeros(shape: Dynamic) -> ApiResult<Tensor> {
        tch::Tensor::f_zeros(new_shape(&shape, "zeros")?, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("zeros"))
    }
    /// A tensor of zeros with the given shape and dtype (`"float64"`, `"int64"`, ...).
    #[rhai_fn(name = "zeros", return_raw)]
    pub fn zeros_dtype(shape: Dynamic, dtype: &str) -> ApiResult<Tensor> {
        tch::Tensor::f_zeros(new_shape(&shape, "zeros")?, options(dtype_arg(dtype)?))
            .map(Tensor)
            .map_err(torch_error("zeros"))
    }
    /// A float32 tensor of ones with the given shape.
    #[rhai_fn(return_raw)]
    pub fn ones(shape: Dynamic) -> ApiResult<Tensor> {
        tch::Tensor::f_ones(new_shape(&shape, "ones")?, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("ones"))
    }
    /// A tensor of ones with the given shape and dtype.
    #[rhai_fn(name = "ones", return_raw)]
    pub fn ones_dtype(shape: Dynamic, dtype: &str) -> ApiResult<Tensor> {
        tch::Tensor::f_ones(new_shape(&shape, "ones")?, options(dtype_arg(dtype)?))
            .map(Tensor)
            .map_err(torch_error("ones"))
    }
    /// A float32 tensor filled with `value`.
    #[rhai_fn(return_raw)]
    pub fn full(shape: Dynamic, value: FLOAT) -> ApiResult<Tensor> {
        super::check_number("full", value, Kind::Float)?;
        tch::Tensor::f_full(new_shape(&shape, "full")?, value, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("full"))
    }
    /// An int64 tensor filled with `value`.
    #[rhai_fn(name = "full", return_raw)]
    pub fn full_int(shape: Dynamic, value: INT) -> ApiResult<Tensor> {
        tch::Tensor::f_full(new_shape(&shape, "full")?, value, options(Kind::Int64))
            .map(Tensor)
            .map_err(torch_error("full"))
    }
    /// Standard Normal samples, float32, drawn from the run's seeded generator.
    #[rhai_fn(return_raw)]
    pub fn randn(shape: Dynamic) -> ApiResult<Tensor> {
        tch::Tensor::f_randn(new_shape(&shape, "randn")?, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("randn"))
    }
    /// Uniform samples on [0, 1), float32.
    #[rhai_fn(return_raw)]
    pub fn rand(shape: Dynamic) -> ApiResult<Tensor> {
        tch::Tensor::f_rand(new_shape(&shape, "rand")?, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("rand"))
    }
    /// A tensor from a number or (nested) arrays: ints give int64, floats
    /// float32, bools bool; an array of tensors is stacked along a new dim 0.
    #[rhai_fn(return_raw)]
    pub fn tensor(value: Dynamic) -> ApiResult<Tensor> {
        from_dynamic(&value).map(Tensor)
    }
    /// A tensor from a number or (nested) arrays, converted to `dtype`.
    #[rhai_fn(name = "tensor", return_raw)]
    pub fn tensor_dtype(value: Dynamic, dtype: &str) -> ApiResult<Tensor> {
        super::from_dynamic_as(&value, Some(dtype_arg(dtype)?)).map(Tensor)
    }
    /// `0, 1, ..., end-1` as int64.
    #[rhai_fn(return_raw)]
    pub fn arange(end: INT) -> ApiResult<Tensor> {
        super::check_arange_int(0, end, 1)?;
        tch::Tensor::f_arange(end, options(Kind::Int64))
            .map(Tensor)
            .map_err(torch_error("arange"))
    }
    /// `start, start+1, ..., end-1` as int64.
    #[rhai_fn(name = "arange", return_raw)]
    pub fn arange_start(start: INT, end: INT) -> ApiResult<Tensor> {
        super::check_arange_int(start, end, 1)?;
        tch::Tensor::f_arange_start(start, end, options(Kind::Int64))
            .map(Tensor)
            .map_err(torch_error("arange"))
    }
    /// `start, start+step, ...` below `end`, as int64.
    #[rhai_fn(name = "arange", return_raw)]
    pub fn arange_step(start: INT, end: INT, step: INT) -> ApiResult<Tensor> {
        super::check_arange_int(start, end, step)?;
        tch::Tensor::f_arange_start_step(start, end, step, options(Kind::Int64))
            .map(Tensor)
            .map_err(torch_error("arange"))
    }
    /// `start, start+step, ...` below `end`, as float32.
    #[rhai_fn(name = "arange", return_raw)]
    pub fn arange_float(start: FLOAT, end: FLOAT, step: FLOAT) -> ApiResult<Tensor> {
        super::check_arange_float(start, end, step)?;
        tch::Tensor::f_arange_start_step(start, end, step, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("arange"))
    }
    /// `steps` evenly spaced float32 values from `start` to `end` inclusive.
    #[rhai_fn(return_raw)]
    pub fn linspace(start: FLOAT, end: FLOAT, steps: INT) -> ApiResult<Tensor> {
        if !start.is_finite() || !end.is_finite() {
            return Err(
                format!("linspace: start and end must be finite, got {start} and {end}").into(),
            );
        }
        sizes::check_shape("linspace", &[steps])?;
        super::check_number("linspace", start, Kind::Float)?;
        super::check_number("linspace", end, Kind::Float)?;
        tch::Tensor::f_linspace(start, end, steps, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("linspace"))
    }
    /// The `n` x `n` float32 identity matrix.
    #[rhai_fn(return_raw)]
    pub fn eye(n: INT) -> ApiResult<Tensor> {
        sizes::check_shape("eye", &[n, n])?;
        tch::Tensor::f_eye(n, options(Kind::Float))
            .map(Tensor)
            .map_err(torch_error("eye"))
    }
    /// Zeros with the shape, dtype and device of `t`.
    #[rhai_fn(return_raw)]
    pub fn zeros_like(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_zeros_like()
            .map(Tensor)
            .map_err(torch_error("zeros_like"))
    }
    /// Ones with the shape, dtype and device of `t`.
    #[rhai_fn(return_raw)]
    pub fn ones_like(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_ones_like()
            .map(Tensor)
            .map_err(torch_error("ones_like"))
    }
    /// Standard Normal samples with the shape, dtype and device of `t`.
    #[rhai_fn(return_raw)]
    pub fn randn_like(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_randn_like()
            .map(Tensor)
            .map_err(torch_error("randn_like"))
    }

    // ---- queries -------------------------------------------------------

    /// The shape as an array of ints, e.g. `[2, 3]`.
    #[rhai_fn(get = "shape", pure)]
    pub fn shape(t: &mut Tensor) -> Array {
        t.0.size().into_iter().map(Dynamic::from_int).collect()
    }
    /// The size of one dim (negative dims count from the end).
    #[rhai_fn(name = "size", return_raw, pure)]
    pub fn size_dim(t: &mut Tensor, dim: INT) -> ApiResult<INT> {
        let d = dim_arg(&t.0, dim, "size")?;
        Ok(t.0.size().get(d as usize).copied().unwrap_or(1))
    }
    /// The number of dims.
    #[rhai_fn(get = "ndim", pure)]
    pub fn ndim(t: &mut Tensor) -> INT {
        t.0.dim() as INT
    }
    /// The number of elements.
    #[rhai_fn(pure)]
    pub fn numel(t: &mut Tensor) -> INT {
        t.0.numel() as INT
    }
    /// The element type: `"float32"`, `"int64"`, `"bool"`, ...
    #[rhai_fn(get = "dtype", pure)]
    pub fn dtype(t: &mut Tensor) -> ImmutableString {
        super::dtype_name(t.0.kind()).into()
    }
    /// Where the tensor lives: `"cpu"` or `"cuda:N"`.
    #[rhai_fn(get = "device", pure)]
    pub fn device(t: &mut Tensor) -> ImmutableString {
        crate::device::device_name(t.0.device()).into()
    }
    /// Whether autograd records operations on this tensor.
    #[rhai_fn(get = "requires_grad", pure)]
    pub fn get_requires_grad(t: &mut Tensor) -> bool {
        t.0.requires_grad()
    }
    /// The value of a one-element tensor as a FLOAT (INT for integer dtypes,
    /// bool for bool).
    #[rhai_fn(return_raw, pure)]
    pub fn item(t: &mut Tensor) -> ApiResult<Dynamic> {
        if t.0.numel() != 1 {
            return Err(format!(
                "Tensor.item: needs exactly one element, this tensor has shape {:?}",
                t.0.size()
            )
            .into());
        }
        let one = t.0.f_reshape([-1]).map_err(torch_error("item"))?;
        to_dynamic(&one).map(|d| {
            d.into_array()
                .ok()
                .and_then(|mut a| a.pop())
                .unwrap_or_default()
        })
    }
    /// The elements as (nested) arrays of numbers; a 0-dim tensor gives a number.
    #[rhai_fn(return_raw, pure)]
    pub fn to_array(t: &mut Tensor) -> ApiResult<Dynamic> {
        to_dynamic(&t.0)
    }
    /// Shape, dtype and (up to 100) elements, e.g. `tensor([1.0, 2.0], shape=[2], dtype=float32)`.
    #[rhai_fn(global, name = "to_string", name = "to_debug", pure)]
    pub fn to_string(t: &mut Tensor) -> String {
        super::display(&t.0)
    }

    // ---- arithmetic: see `arithmetic_operator!` below; unary minus here --

    /// Elementwise negation.
    #[rhai_fn(name = "-", return_raw)]
    pub fn neg(a: Tensor) -> ApiResult<Tensor> {
        a.0.f_neg().map(Tensor).map_err(torch_error("neg"))
    }

    // ---- comparisons to boolean masks: see `comparison_operator!` below --

    /// Elementwise equality with an int as a bool mask.
    #[rhai_fn(name = "eq", return_raw)]
    pub fn eq_i(a: Tensor, n: INT) -> ApiResult<Tensor> {
        a.0.f_eq(n).map(Tensor).map_err(torch_error("eq"))
    }
    /// Elementwise equality as a bool mask (`==` itself compares handles).
    #[rhai_fn(name = "eq", return_raw)]
    pub fn eq(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
        sizes::check_broadcast("eq", &a.0.size(), &b.0.size())?;
        a.0.f_eq_tensor(&b.0).map(Tensor).map_err(torch_error("eq"))
    }
    /// Elementwise equality with a number as a bool mask.
    #[rhai_fn(name = "eq", return_raw)]
    pub fn eq_f(a: Tensor, x: FLOAT) -> ApiResult<Tensor> {
        a.0.f_eq(x).map(Tensor).map_err(torch_error("eq"))
    }
    /// Picks `a` where `mask` is true, else `b` (broadcasting).
    #[rhai_fn(name = "where", return_raw)]
    pub fn where_(mask: Tensor, a: Tensor, b: Tensor) -> ApiResult<Tensor> {
        let ab = sizes::broadcast(&a.0.size(), &b.0.size()).unwrap_or_default();
        sizes::check_broadcast("where", &mask.0.size(), &ab)?;
        a.0.f_where_self(&mask.0, &b.0)
            .map(Tensor)
            .map_err(torch_error("where"))
    }

    // ---- elementwise math ----------------------------------------------

    /// `e^x`.
    #[rhai_fn(return_raw)]
    pub fn exp(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_exp().map(Tensor).map_err(torch_error("exp"))
    }
    /// Natural logarithm.
    #[rhai_fn(return_raw)]
    pub fn log(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_log().map(Tensor).map_err(torch_error("log"))
    }
    /// `1 / (1 + e^-x)`.
    #[rhai_fn(return_raw)]
    pub fn sigmoid(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_sigmoid().map(Tensor).map_err(torch_error("sigmoid"))
    }
    /// Hyperbolic tangent.
    #[rhai_fn(return_raw)]
    pub fn tanh(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_tanh().map(Tensor).map_err(torch_error("tanh"))
    }
    /// `log(1 + e^x)`, computed stably.
    #[rhai_fn(return_raw)]
    pub fn softplus(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_softplus()
            .map(Tensor)
            .map_err(torch_error("softplus"))
    }
    /// `max(x, 0)`.
    #[rhai_fn(return_raw)]
    pub fn relu(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_relu().map(Tensor).map_err(torch_error("relu"))
    }
    /// `x` for x > 0, else `e^x - 1`.
    #[rhai_fn(return_raw)]
    pub fn elu(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_elu().map(Tensor).map_err(torch_error("elu"))
    }
    /// Square root.
    #[rhai_fn(return_raw)]
    pub fn sqrt(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_sqrt().map(Tensor).map_err(torch_error("sqrt"))
    }
    /// `x * x`.
    #[rhai_fn(return_raw)]
    pub fn square(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_square().map(Tensor).map_err(torch_error("square"))
    }
    /// Absolute value.
    #[rhai_fn(return_raw)]
    pub fn abs(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_abs().map(Tensor).map_err(torch_error("abs"))
    }
    /// Sine.
    #[rhai_fn(return_raw)]
    pub fn sin(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_sin().map(Tensor).map_err(torch_error("sin"))
    }
    /// Cosine.
    #[rhai_fn(return_raw)]
    pub fn cos(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_cos().map(Tensor).map_err(torch_error("cos"))
    }
    /// Limits every element to `[min, max]`.
    #[rhai_fn(return_raw)]
    pub fn clamp(t: Tensor, min: FLOAT, max: FLOAT) -> ApiResult<Tensor> {
        super::check_number("clamp", min, super::float_arg_kind(&t.0))?;
        super::check_number("clamp", max, super::float_arg_kind(&t.0))?;
        t.0.f_clamp(min, max)
            .map(Tensor)
            .map_err(torch_error("clamp"))
    }
    /// Limits every element to `[min, max]` (int bounds).
    #[rhai_fn(name = "clamp", return_raw)]
    pub fn clamp_i(t: Tensor, min: INT, max: INT) -> ApiResult<Tensor> {
        super::check_number("clamp", min as f64, t.0.kind())?;
        super::check_number("clamp", max as f64, t.0.kind())?;
        t.0.f_clamp(min, max)
            .map(Tensor)
            .map_err(torch_error("clamp"))
    }
    /// Limits every element to at least `min`.
    #[rhai_fn(return_raw)]
    pub fn clamp_min(t: Tensor, min: FLOAT) -> ApiResult<Tensor> {
        super::check_number("clamp_min", min, super::float_arg_kind(&t.0))?;
        t.0.f_clamp_min(min)
            .map(Tensor)
            .map_err(torch_error("clamp_min"))
    }
    /// Limits every element to at most `max`.
    #[rhai_fn(return_raw)]
    pub fn clamp_max(t: Tensor, max: FLOAT) -> ApiResult<Tensor> {
        super::check_number("clamp_max", max, super::float_arg_kind(&t.0))?;
        t.0.f_clamp_max(max)
            .map(Tensor)
            .map_err(torch_error("clamp_max"))
    }
    /// Every element raised to `exponent`.
    #[rhai_fn(return_raw)]
    pub fn pow(t: Tensor, exponent: FLOAT) -> ApiResult<Tensor> {
        t.0.f_pow_tensor_scalar(exponent)
            .map(Tensor)
            .map_err(torch_error("pow"))
    }
    /// `t ** exponent`: every element raised to `exponent`.
    #[rhai_fn(name = "**", return_raw)]
    pub fn pow_op(t: Tensor, exponent: FLOAT) -> ApiResult<Tensor> {
        pow(t, exponent)
    }
    /// `t ** exponent`: every element raised to an int `exponent`.
    #[rhai_fn(name = "**", return_raw)]
    pub fn pow_op_i(t: Tensor, exponent: INT) -> ApiResult<Tensor> {
        pow_i(t, exponent)
    }
    /// Every element raised to an int `exponent`.
    #[rhai_fn(name = "pow", return_raw)]
    pub fn pow_i(t: Tensor, exponent: INT) -> ApiResult<Tensor> {
        if exponent < 0 && !super::is_float(t.0.kind()) {
            return Err(format!(
                "Tensor.pow: an integer tensor ({}) cannot be raised to a negative int power ({exponent}); use a float exponent",
                super::dtype_name(t.0.kind())
            )
            .into());
        }
        super::check_number("pow", exponent as f64, t.0.kind())?;
        t.0.f_pow_tensor_scalar(exponent)
            .map(Tensor)
            .map_err(torch_error("pow"))
    }
    /// Elementwise power with a tensor of exponents (broadcasting).
    #[rhai_fn(name = "pow", return_raw)]
    pub fn pow_t(t: Tensor, exponent: Tensor) -> ApiResult<Tensor> {
        sizes::check_broadcast("pow", &t.0.size(), &exponent.0.size())?;
        t.0.f_pow(&exponent.0)
            .map(Tensor)
            .map_err(torch_error("pow"))
    }
    /// Softmax along `dim`.
    #[rhai_fn(return_raw)]
    pub fn softmax(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "softmax")?;
        t.0.f_softmax(d, None::<Kind>)
            .map(Tensor)
            .map_err(torch_error("softmax"))
    }
    /// Log-softmax along `dim`.
    #[rhai_fn(return_raw)]
    pub fn log_softmax(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "log_softmax")?;
        t.0.f_log_softmax(d, None::<Kind>)
            .map(Tensor)
            .map_err(torch_error("log_softmax"))
    }

    // ---- reductions: see `reduction!` below for sum, mean, std, min, max, logsumexp --

    /// Elementwise minimum of two tensors (broadcasting).
    #[rhai_fn(name = "minimum", return_raw)]
    pub fn minimum(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
        sizes::check_broadcast("minimum", &a.0.size(), &b.0.size())?;
        a.0.f_minimum(&b.0)
            .map(Tensor)
            .map_err(torch_error("minimum"))
    }
    /// Elementwise maximum of two tensors (broadcasting).
    #[rhai_fn(name = "maximum", return_raw)]
    pub fn maximum(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
        sizes::check_broadcast("maximum", &a.0.size(), &b.0.size())?;
        a.0.f_maximum(&b.0)
            .map(Tensor)
            .map_err(torch_error("maximum"))
    }
    /// Index of the largest element along `dim` (int64).
    #[rhai_fn(return_raw)]
    pub fn argmax(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "argmax")?;
        t.0.f_argmax(d, false)
            .map(Tensor)
            .map_err(torch_error("argmax"))
    }
    /// Index of the smallest element along `dim` (int64).
    #[rhai_fn(return_raw)]
    pub fn argmin(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "argmin")?;
        t.0.f_argmin(d, false)
            .map(Tensor)
            .map_err(torch_error("argmin"))
    }

    // ---- linear algebra and shape ----------------------------------------

    /// Matrix product with PyTorch's `matmul` broadcasting rules.
    #[rhai_fn(return_raw)]
    pub fn matmul(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
        sizes::check_matmul(&a.0.size(), &b.0.size())?;
        a.0.f_matmul(&b.0)
            .map(Tensor)
            .map_err(torch_error("matmul"))
    }
    /// The same elements in a new shape (one entry may be -1); copies if needed.
    #[rhai_fn(return_raw)]
    pub fn reshape(t: Tensor, shape: Dynamic) -> ApiResult<Tensor> {
        t.0.f_reshape(shape_arg(&shape)?)
            .map(Tensor)
            .map_err(torch_error("reshape"))
    }
    /// A view with a new shape; fails if the memory layout does not allow it.
    #[rhai_fn(return_raw)]
    pub fn view(t: Tensor, shape: Dynamic) -> ApiResult<Tensor> {
        t.0.f_view(shape_arg(&shape)?.as_slice())
            .map(Tensor)
            .map_err(torch_error("view"))
    }
    /// Swaps two dims.
    #[rhai_fn(return_raw)]
    pub fn transpose(t: Tensor, dim0: INT, dim1: INT) -> ApiResult<Tensor> {
        t.0.f_transpose(dim0, dim1)
            .map(Tensor)
            .map_err(torch_error("transpose"))
    }
    /// Reorders the dims, e.g. `t.permute([0, 2, 1])`.
    #[rhai_fn(return_raw)]
    pub fn permute(t: Tensor, dims: Array) -> ApiResult<Tensor> {
        let dims = shape_arg(&Dynamic::from_array(dims))?;
        t.0.f_permute(dims.as_slice())
            .map(Tensor)
            .map_err(torch_error("permute"))
    }
    /// Removes a size-1 dim.
    #[rhai_fn(return_raw)]
    pub fn squeeze(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        t.0.f_squeeze_dim(dim)
            .map(Tensor)
            .map_err(torch_error("squeeze"))
    }
    /// Inserts a size-1 dim at `dim`.
    #[rhai_fn(return_raw)]
    pub fn unsqueeze(t: Tensor, dim: INT) -> ApiResult<Tensor> {
        t.0.f_unsqueeze(dim)
            .map(Tensor)
            .map_err(torch_error("unsqueeze"))
    }
    /// Flattens to one dim.
    #[rhai_fn(return_raw)]
    pub fn flatten(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_reshape([-1])
            .map(Tensor)
            .map_err(torch_error("flatten"))
    }
    /// Broadcasts to a larger shape without copying (-1 keeps a dim).
    #[rhai_fn(return_raw)]
    pub fn expand(t: Tensor, shape: Dynamic) -> ApiResult<Tensor> {
        let shape = shape_arg(&shape)?;
        // -1 keeps the dim it lines up with (from the right).
        let old = t.0.size();
        let result: Vec<i64> = shape
            .iter()
            .enumerate()
            .map(|(i, &d)| match (i + old.len()).checked_sub(shape.len()) {
                Some(j) if d == -1 => old[j],
                _ => d,
            })
            .collect();
        if result.iter().all(|&d| d >= 0) {
            sizes::check_shape("expand", &result)?;
        }
        t.0.f_expand(shape, false)
            .map(Tensor)
            .map_err(torch_error("expand"))
    }
    /// Joins tensors along an existing dim.
    #[rhai_fn(return_raw)]
    pub fn cat(tensors: Array, dim: INT) -> ApiResult<Tensor> {
        let parts = tensors_arg(&tensors, "cat")?;
        super::check_total("cat", &parts)?;
        tch::Tensor::f_cat(&parts, dim)
            .map(Tensor)
            .map_err(torch_error("cat"))
    }
    /// Joins tensors along a new dim.
    #[rhai_fn(return_raw)]
    pub fn stack(tensors: Array, dim: INT) -> ApiResult<Tensor> {
        let parts = tensors_arg(&tensors, "stack")?;
        super::check_total("stack", &parts)?;
        tch::Tensor::f_stack(&parts, dim)
            .map(Tensor)
            .map_err(torch_error("stack"))
    }

    // ---- indexing ------------------------------------------------------

    /// Elements `start..end` along `dim` (negative values count from the end).
    #[rhai_fn(return_raw)]
    pub fn slice(t: Tensor, dim: INT, start: INT, end: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "slice")?;
        t.0.f_slice(d, start, end, 1)
            .map(Tensor)
            .map_err(torch_error("slice"))
    }
    /// Every `step`-th element of `start..end` along `dim`.
    #[rhai_fn(name = "slice", return_raw)]
    pub fn slice_step(t: Tensor, dim: INT, start: INT, end: INT, step: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "slice")?;
        t.0.f_slice(d, start, end, step)
            .map(Tensor)
            .map_err(torch_error("slice"))
    }
    /// Entry `i` of dim 0, dropping that dim (negative counts from the end).
    #[rhai_fn(return_raw)]
    pub fn index(t: Tensor, i: INT) -> ApiResult<Tensor> {
        select(t, 0, i)
    }
    /// Entry `i` of `dim`, dropping that dim.
    #[rhai_fn(return_raw)]
    pub fn select(t: Tensor, dim: INT, i: INT) -> ApiResult<Tensor> {
        let d = dim_arg(&t.0, dim, "select")?;
        if t.0.dim() == 0 {
            return Err("Tensor.select: cannot index a 0-dim tensor".into());
        }
        let n = t.0.size()[d as usize];
        if i < -n || i >= n {
            return Err(
                format!("Tensor.index: index {i} is out of range for dim {d} of size {n}").into(),
            );
        }
        t.0.f_select(d, i).map(Tensor).map_err(torch_error("index"))
    }
    /// The entries of `dim` listed in an int64 tensor or an array of ints.
    #[rhai_fn(return_raw)]
    pub fn index_select(t: Tensor, dim: INT, indices: Dynamic) -> ApiResult<Tensor> {
        let idx = from_dynamic(&indices)?;
        let d = dim_arg(&t.0, dim, "index_select")?;
        let mut result = t.0.size();
        if let Some(n) = result.get_mut(d as usize) {
            *n = idx.numel() as i64;
        }
        sizes::check_shape("index_select", &result)?;
        t.0.f_index_select(dim, &idx)
            .map(Tensor)
            .map_err(torch_error("index_select"))
    }
    /// `t[i]`: entry `i` of dim 0, as `t.index(i)`.
    #[rhai_fn(index_get, return_raw)]
    pub fn index_get(t: &mut Tensor, i: INT) -> ApiResult<Tensor> {
        select(t.clone(), 0, i)
    }

    // ---- autograd ------------------------------------------------------

    /// Turns gradient recording on or off for this tensor and returns it.
    #[rhai_fn(name = "requires_grad", return_raw)]
    pub fn set_requires_grad(t: Tensor, on: bool) -> ApiResult<Tensor> {
        if on && !super::is_float(t.0.kind()) {
            return Err(format!(
                "Tensor.requires_grad: only floating-point tensors can require gradients, this one is {}",
                super::dtype_name(t.0.kind())
            )
            .into());
        }
        Ok(Tensor(t.0.set_requires_grad(on)))
    }
    /// Back-propagates from a one-element tensor into the `grad` of its leaves.
    #[rhai_fn(return_raw)]
    pub fn backward(t: Tensor) -> ApiResult<()> {
        if t.0.numel() != 1 {
            return Err(format!(
                "Tensor.backward: needs a one-element tensor (a loss), this one has shape {:?}",
                t.0.size()
            )
            .into());
        }
        if !t.0.requires_grad() {
            return Err(
                "Tensor.backward: this tensor does not depend on anything that requires a gradient"
                    .into(),
            );
        }
        t.0.f_backward().map_err(torch_error("backward"))
    }
    /// The gradient accumulated by `backward`, or `()` when there is none.
    #[rhai_fn(get = "grad", pure)]
    pub fn grad(t: &mut Tensor) -> Dynamic {
        let g = t.0.grad();
        if g.defined() {
            Dynamic::from(Tensor(g))
        } else {
            Dynamic::UNIT
        }
    }
    /// Clears the accumulated gradient.
    #[rhai_fn(pure)]
    pub fn zero_grad(t: &mut Tensor) {
        let mut g = t.0.grad();
        if g.defined() {
            let _ = g.f_zero_();
        }
    }
    /// The same values cut off from the autograd graph.
    #[rhai_fn(return_raw)]
    pub fn detach(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_detach().map(Tensor).map_err(torch_error("detach"))
    }
    /// Calls `f` with gradient recording off (data collection, evaluation).
    #[rhai_fn(return_raw)]
    pub fn no_grad(context: NativeCallContext, f: FnPtr) -> ApiResult<Dynamic> {
        let _guard = tch::no_grad_guard();
        f.call_within_context(&context, ())
    }

    // ---- conversion ----------------------------------------------------

    /// Moves to a device (`"cpu"`, `"cuda"`, `"cuda:1"`) or converts to a
    /// dtype (`"float64"`, `"int64"`, ...).
    #[rhai_fn(return_raw)]
    pub fn to(t: Tensor, target: &str) -> ApiResult<Tensor> {
        if let Some(kind) = super::parse_dtype(target) {
            return t.0.f_to_kind(kind).map(Tensor).map_err(torch_error("to"));
        }
        let device =
            crate::device::parse_device(target).map_err(|e| -> Box<rhai::EvalAltResult> {
                format!("Tensor.to: `{target}` is neither a dtype nor a usable device ({e})").into()
            })?;
        t.0.f_to_device(device)
            .map(Tensor)
            .map_err(torch_error("to"))
    }
    /// Converts to float32.
    #[rhai_fn(return_raw)]
    pub fn float(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_to_kind(Kind::Float)
            .map(Tensor)
            .map_err(torch_error("float"))
    }
    /// Converts to float64.
    #[rhai_fn(return_raw)]
    pub fn double(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_to_kind(Kind::Double)
            .map(Tensor)
            .map_err(torch_error("double"))
    }
    /// Converts to int64 (truncating).
    #[rhai_fn(return_raw)]
    pub fn long(t: Tensor) -> ApiResult<Tensor> {
        t.0.f_to_kind(Kind::Int64)
            .map(Tensor)
            .map_err(torch_error("long"))
    }
    /// A copy with its own storage (still in the autograd graph).
    #[rhai_fn(name = "clone", return_raw)]
    pub fn deep_clone(t: Tensor) -> ApiResult<Tensor> {
        let mut copy = t.0.f_zeros_like().map_err(torch_error("clone"))?;
        copy.f_copy_(&t.0).map_err(torch_error("clone"))?;
        Ok(Tensor(copy))
    }
}

/// One arithmetic operator for every pairing of a tensor with a tensor, a
/// float or an int, on either side, as rhai's own `packages/arithmetic.rs`
/// generates its operator families. `$op` is the script operator, `$name`
/// the operation's name in errors, `$method` tch's fallible method; the docs
/// are those of `tensor op tensor`, `tensor op number`, `number op tensor`.
macro_rules! arithmetic_operator {
    ($module:ident, $op:tt, $name:tt, $method:ident, $both:tt, $right:tt, $left:tt) => {
        #[export_module]
        pub mod $module {
            use super::{int_tensor, scalar_tensor, torch_error, ApiResult, Tensor};
            use crate::script::sizes;
            use rhai::{FLOAT, INT};

            #[doc = $both]
            #[rhai_fn(name = $op, return_raw)]
            pub fn tensor_tensor(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
                sizes::check_broadcast($name, &a.0.size(), &b.0.size())?;
                a.0.$method(&b.0).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $right]
            #[rhai_fn(name = $op, return_raw)]
            pub fn tensor_float(a: Tensor, b: FLOAT) -> ApiResult<Tensor> {
                let b = scalar_tensor(b, &a.0);
                a.0.$method(&b).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $left]
            #[rhai_fn(name = $op, return_raw)]
            pub fn float_tensor(a: FLOAT, b: Tensor) -> ApiResult<Tensor> {
                let a = scalar_tensor(a, &b.0);
                a.$method(&b.0).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $right]
            #[rhai_fn(name = $op, return_raw)]
            pub fn tensor_int(a: Tensor, b: INT) -> ApiResult<Tensor> {
                let b = int_tensor(b, &a.0);
                a.0.$method(&b).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $left]
            #[rhai_fn(name = $op, return_raw)]
            pub fn int_with_tensor(a: INT, b: Tensor) -> ApiResult<Tensor> {
                let a = int_tensor(a, &b.0);
                a.$method(&b.0).map(Tensor).map_err(torch_error($name))
            }
        }
    };
}

arithmetic_operator!(
    add,
    "+",
    "add",
    f_add,
    "Elementwise sum, broadcasting.",
    "Adds a number (float or int) to every element.",
    "Adds a number (float or int) to every element."
);
arithmetic_operator!(
    sub,
    "-",
    "sub",
    f_sub,
    "Elementwise difference, broadcasting.",
    "Subtracts a number (float or int) from every element.",
    "A number (float or int) minus every element."
);
arithmetic_operator!(
    mul,
    "*",
    "mul",
    f_mul,
    "Elementwise product, broadcasting.",
    "Multiplies every element by a number (float or int).",
    "Multiplies every element by a number (float or int)."
);
arithmetic_operator!(
    div,
    "/",
    "div",
    f_div,
    "Elementwise true division (always floating point), broadcasting.",
    "Divides every element by a number (float or int; true division).",
    "A number (float or int) divided by every element (true division)."
);

/// One comparison for a tensor against a tensor, a float or an int, giving
/// a bool mask, under its operator `$op` and its name `$name`; `$tensor` and
/// `$scalar` are tch's fallible methods.
macro_rules! comparison_operator {
    ($module:ident, $op:tt, $name:tt, $tensor:ident, $scalar:ident, $both:tt, $number:tt) => {
        #[export_module]
        pub mod $module {
            use super::{torch_error, ApiResult, Tensor};
            use crate::script::sizes;
            use rhai::{FLOAT, INT};

            #[doc = $both]
            #[rhai_fn(name = $op, name = $name, return_raw)]
            pub fn tensor_tensor(a: Tensor, b: Tensor) -> ApiResult<Tensor> {
                sizes::check_broadcast($name, &a.0.size(), &b.0.size())?;
                a.0.$tensor(&b.0).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $number]
            #[rhai_fn(name = $op, name = $name, return_raw)]
            pub fn tensor_float(a: Tensor, x: FLOAT) -> ApiResult<Tensor> {
                a.0.$scalar(x).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $number]
            #[rhai_fn(name = $op, name = $name, return_raw)]
            pub fn tensor_int(a: Tensor, n: INT) -> ApiResult<Tensor> {
                a.0.$scalar(n).map(Tensor).map_err(torch_error($name))
            }
        }
    };
}

comparison_operator!(
    gt,
    ">",
    "gt",
    f_gt_tensor,
    f_gt,
    "Elementwise `a > b` as a bool mask, broadcasting.",
    "Elementwise `a > x` (a float or int) as a bool mask."
);
comparison_operator!(
    ge,
    ">=",
    "ge",
    f_ge_tensor,
    f_ge,
    "Elementwise `a >= b` as a bool mask, broadcasting.",
    "Elementwise `a >= x` (a float or int) as a bool mask."
);
comparison_operator!(
    lt,
    "<",
    "lt",
    f_lt_tensor,
    f_lt,
    "Elementwise `a < b` as a bool mask, broadcasting.",
    "Elementwise `a < x` (a float or int) as a bool mask."
);
comparison_operator!(
    le,
    "<=",
    "le",
    f_le_tensor,
    f_le,
    "Elementwise `a <= b` as a bool mask, broadcasting.",
    "Elementwise `a <= x` (a float or int) as a bool mask."
);

/// One reduction under the name `$name`, over all elements and along a
/// dim, dropping it or (`keepdim`) keeping it with size 1. `$dim` is the
/// type of the dim argument: `Dynamic` (an int or an array of dims, read by
/// `dims_arg`) or `INT` (one dim, checked by `dim_arg`). `$all` and `$along`
/// are closures over tch's fallible methods; the docs are those of the three
/// overloads.
macro_rules! reduction {
    ($module:ident, $name:tt, $dim:ident, $all:expr, $along:expr, $doc_all:tt, $doc_dim:tt, $doc_keepdim:tt) => {
        #[export_module]
        pub mod $module {
            use super::{torch_error, ApiResult, Tensor};
            // One of the two dim types per family.
            #[allow(unused_imports)]
            use rhai::{Dynamic, INT};

            #[doc = $doc_all]
            #[rhai_fn(name = $name, return_raw)]
            pub fn all(t: Tensor) -> ApiResult<Tensor> {
                let all: fn(&tch::Tensor) -> Result<tch::Tensor, tch::TchError> = $all;
                all(&t.0).map(Tensor).map_err(torch_error($name))
            }
            #[doc = $doc_dim]
            #[rhai_fn(name = $name, return_raw)]
            pub fn along(t: Tensor, dim: $dim) -> ApiResult<Tensor> {
                along_keepdim(t, dim, false)
            }
            #[doc = $doc_keepdim]
            #[rhai_fn(name = $name, return_raw)]
            pub fn along_keepdim(t: Tensor, dim: $dim, keepdim: bool) -> ApiResult<Tensor> {
                let along: fn(&tch::Tensor, &[i64], bool) -> Result<tch::Tensor, tch::TchError> =
                    $along;
                let dims = reduction!(@dims $dim, &t.0, dim, $name);
                along(&t.0, &dims, keepdim)
                    .map(Tensor)
                    .map_err(torch_error($name))
            }
        }
    };
    (@dims Dynamic, $t:expr, $dim:ident, $name:tt) => {
        super::dims_arg(&$dim)?
    };
    (@dims INT, $t:expr, $dim:ident, $name:tt) => {
        vec![super::dim_arg($t, $dim, $name)?]
    };
}

reduction!(
    reduce_sum,
    "sum",
    Dynamic,
    |t| t.f_sum(None::<tch::Kind>),
    |t, dims, keepdim| t.f_sum_dim_intlist(dims, keepdim, None::<tch::Kind>),
    "Sum of all elements (a 0-dim tensor).",
    "Sum along a dim (or an array of dims), dropping it.",
    "Sum along a dim (or dims); `keepdim` keeps it with size 1."
);
reduction!(
    reduce_mean,
    "mean",
    Dynamic,
    |t| t.f_mean(None::<tch::Kind>),
    |t, dims, keepdim| t.f_mean_dim(dims, keepdim, None::<tch::Kind>),
    "Mean of all elements.",
    "Mean along a dim (or an array of dims).",
    "Mean along a dim (or dims); `keepdim` keeps it with size 1."
);
reduction!(
    reduce_std,
    "std",
    Dynamic,
    |t| t.f_std(true),
    |t, dims, keepdim| t.f_std_dim(dims, true, keepdim),
    "Standard deviation of all elements (unbiased, as PyTorch's default).",
    "Unbiased standard deviation along a dim (or dims).",
    "Unbiased standard deviation along a dim (or dims), optionally keeping it."
);
reduction!(
    reduce_min,
    "min",
    INT,
    |t| t.f_min(),
    |t, dims, keepdim| t.f_amin(dims, keepdim),
    "Smallest element.",
    "Smallest values along `dim`.",
    "Smallest values along `dim`, optionally keeping it."
);
reduction!(
    reduce_max,
    "max",
    INT,
    |t| t.f_max(),
    |t, dims, keepdim| t.f_amax(dims, keepdim),
    "Largest element.",
    "Largest values along `dim`.",
    "Largest values along `dim`, optionally keeping it."
);
reduction!(
    reduce_logsumexp,
    "logsumexp",
    Dynamic,
    |t| {
        t.f_reshape([-1])
            .and_then(|f| f.f_logsumexp([0i64].as_slice(), false))
    },
    |t, dims, keepdim| t.f_logsumexp(dims, keepdim),
    "`log(sum(exp(x)))` over all elements, computed stably.",
    "`log(sum(exp(x)))` along a dim (or dims).",
    "`log(sum(exp(x)))` along a dim (or dims), optionally keeping it."
);

/// Every tensor operation as one module: `tensor_module`, the operator
/// families and the reductions.
pub fn module() -> rhai::Module {
    let mut all = exported_module!(tensor_module);
    for family in [
        exported_module!(add),
        exported_module!(sub),
        exported_module!(mul),
        exported_module!(div),
        exported_module!(gt),
        exported_module!(ge),
        exported_module!(lt),
        exported_module!(le),
        exported_module!(reduce_sum),
        exported_module!(reduce_mean),
        exported_module!(reduce_std),
        exported_module!(reduce_min),
        exported_module!(reduce_max),
        exported_module!(reduce_logsumexp),
    ] {
        all.combine(family);
    }
    all
}

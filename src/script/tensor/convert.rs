//! Between script values and tensors: shapes, dims and tensor lists given
//! as arguments (checked before anything is allocated), nested arrays to
//! tensors and back, and the text form of a tensor.

use rhai::{Array, Dynamic, INT};
use tch::Kind;

use super::handle::*;
use crate::script::args::ApiResult;

/// A shape given as an int (`5`) or an array of ints (`[2, 3]`).
pub fn shape_arg(shape: &Dynamic) -> ApiResult<Vec<i64>> {
    if let Some(n) = shape.clone().try_cast::<INT>() {
        return Ok(vec![n]);
    }
    let Some(items) = shape.clone().try_cast::<Array>() else {
        return Err(script_error(format!(
            "expected a shape (an int or an array of ints), got {}",
            shape.type_name()
        )));
    };
    items
        .iter()
        .map(|d| {
            d.as_int()
                .map_err(|t| script_error(format!("a shape holds ints, but one entry is {t}")))
        })
        .collect()
}

/// The shape of a new tensor `op` makes: [`shape_arg`], then checked
/// against the size limit (see [`crate::script::sizes`]).
pub fn new_shape(shape: &Dynamic, op: &str) -> ApiResult<Vec<i64>> {
    let shape = shape_arg(shape)?;
    crate::script::sizes::check_shape(op, &shape)?;
    Ok(shape)
}

/// Checks the length of `arange(start, end, step)` over ints.
pub(super) fn check_arange_int(start: INT, end: INT, step: INT) -> ApiResult<()> {
    if step == 0 {
        return Err(script_error("arange: step must not be 0"));
    }
    // i128 holds every difference of two i64s.
    let span = end as i128 - start as i128;
    if span != 0 && (span > 0) != (step > 0) {
        return Err(script_error(format!(
            "arange: step {step} leads away from end {end} (start {start})"
        )));
    }
    let step = step as i128;
    let count = (span.abs() + step.abs() - 1) / step.abs();
    crate::script::sizes::check_elements(
        "arange",
        u64::try_from(count).ok(),
        &format!("arange({start}, {end}, {step})"),
    )
    .map(|_| ())
}

/// Checks the length of `arange(start, end, step)` over floats.
pub(super) fn check_arange_float(start: f64, end: f64, step: f64) -> ApiResult<()> {
    if !(start.is_finite() && end.is_finite() && step.is_finite()) || step == 0.0 {
        return Err(script_error(format!(
            "arange: start, end and step must be finite and step not 0, got {start}, {end}, {step}"
        )));
    }
    if end != start && (end > start) != (step > 0.0) {
        return Err(script_error(format!(
            "arange: step {step} leads away from end {end} (start {start})"
        )));
    }
    for v in [start, end, step] {
        check_number("arange", v, Kind::Float)?;
    }
    let count = ((end - start) / step).ceil().max(0.0);
    // f64 counts past 2^63 do not convert; the limit refuses them anyway.
    let count = (count < 9.2e18).then_some(count as u64);
    crate::script::sizes::check_elements(
        "arange",
        count,
        &format!("arange({start}, {end}, {step})"),
    )
    .map(|_| ())
}

/// Normalises a possibly negative dim against `ndim` dims.
pub(super) fn dim_arg(t: &tch::Tensor, dim: INT, op: &str) -> ApiResult<i64> {
    let ndim = t.dim() as i64;
    let span = ndim.max(1);
    if dim < -span || dim >= span {
        return Err(script_error(format!(
            "Tensor.{op}: dim {dim} is out of range for a tensor with {ndim} dim(s)"
        )));
    }
    Ok(if dim < 0 { dim + span } else { dim })
}

pub(super) fn dims_arg(dims: &Dynamic) -> ApiResult<Vec<i64>> {
    shape_arg(dims).map_err(|_| script_error("expected a dim (an int) or an array of dims"))
}

pub(super) fn tensors_arg(items: &Array, op: &str) -> ApiResult<Vec<tch::Tensor>> {
    if items.is_empty() {
        return Err(script_error(format!("{op}: needs at least one tensor")));
    }
    items
        .iter()
        .enumerate()
        .map(|(i, d)| {
            d.clone().try_cast::<Tensor>().map(|t| t.0).ok_or_else(|| {
                script_error(format!("{op}: item {i} is {}, not a Tensor", d.type_name()))
            })
        })
        .collect()
}

/// Checks the total element count of tensors joined by `op` (cat, stack).
pub(super) fn check_total(op: &str, parts: &[tch::Tensor]) -> ApiResult<()> {
    let total = parts
        .iter()
        .try_fold(0u64, |acc, t| acc.checked_add(t.numel() as u64));
    crate::script::sizes::check_elements(op, total, &format!("the join of {} tensors", parts.len()))
        .map(|_| ())
}

/// Every value of a tensor, row-major, detached and on the CPU, as `T`
/// (`f32` or `f64`); a torch error names `what`.
pub fn flat_values<T>(t: &tch::Tensor, what: &str) -> ApiResult<Vec<T>>
where
    T: tch::kind::Element,
    for<'a> Vec<T>: TryFrom<&'a tch::Tensor, Error = tch::TchError>,
{
    let flat = t
        .f_detach()
        .and_then(|x| x.f_to_device(tch::Device::Cpu))
        .and_then(|x| x.f_to_kind(T::KIND))
        .and_then(|x| x.f_reshape([-1]))
        .map_err(torch_error(what))?;
    Vec::<T>::try_from(&flat).map_err(torch_error(what))
}

/// Builds a tensor from a number, a bool or (nested) arrays of them. As in
/// PyTorch, ints give int64, any float gives float32, bools give bool; an
/// array of tensors is stacked.
pub fn from_dynamic(value: &Dynamic) -> ApiResult<tch::Tensor> {
    from_dynamic_as(value, None)
}

/// As [`from_dynamic`]; numbers become `kind` directly when given (so
/// float64 tensors keep every digit of the script's floats).
pub fn from_dynamic_as(value: &Dynamic, kind: Option<Kind>) -> ApiResult<tch::Tensor> {
    let convert = |t: tch::Tensor| match kind {
        Some(k) if t.kind() != k => t.f_to_kind(k).map_err(torch_error("tensor")),
        _ => Ok(t),
    };
    if let Some(t) = value.clone().try_cast::<Tensor>() {
        return convert(t.0);
    }
    if let Some(items) = value.clone().try_cast::<Array>() {
        if !items.is_empty() && items.iter().all(|d| d.is::<Tensor>()) {
            let parts = tensors_arg(&items, "tensor")?;
            check_total("tensor", &parts)?;
            return tch::Tensor::f_stack(&parts, 0)
                .map_err(torch_error("tensor"))
                .and_then(convert);
        }
    }
    let mut shape = Vec::new();
    let mut flat = Vec::new();
    let mut kind_seen = Flat::Bool;
    flatten(value, 0, &mut shape, &mut flat, &mut kind_seen)?;
    let device = crate::device::default_device();
    let target = kind;
    let t = match kind_seen {
        Flat::Float => tch::Tensor::from_slice(&flat).to_kind(target.unwrap_or(Kind::Float)),
        Flat::Int => {
            let ints: Vec<i64> = flat.iter().map(|&x| x as i64).collect();
            tch::Tensor::from_slice(&ints)
        }
        Flat::Bool => {
            let bools: Vec<bool> = flat.iter().map(|&x| x != 0.0).collect();
            tch::Tensor::from_slice(&bools)
        }
    };
    t.f_reshape(&shape)
        .and_then(|t| match target {
            Some(k) if t.kind() != k => t.f_to_kind(k),
            _ => Ok(t),
        })
        .and_then(|t| t.f_to_device(device))
        .map_err(torch_error("tensor"))
}

/// The widest element type seen while flattening (bool < int < float).
#[derive(Clone, Copy, PartialEq, PartialOrd)]
enum Flat {
    Bool,
    Int,
    Float,
}

fn flatten(
    value: &Dynamic,
    depth: usize,
    shape: &mut Vec<i64>,
    flat: &mut Vec<f64>,
    kind: &mut Flat,
) -> ApiResult<()> {
    if let Some(items) = value.clone().try_cast::<Array>() {
        if shape.len() == depth {
            shape.push(items.len() as i64);
        } else if shape.len() < depth || shape[depth] != items.len() as i64 {
            return Err(script_error(
                "tensor: nested arrays are ragged (every row must have the same length)",
            ));
        }
        for item in &items {
            flatten(item, depth + 1, shape, flat, kind)?;
        }
        return Ok(());
    }
    if shape.len() > depth {
        return Err(script_error(
            "tensor: nested arrays are ragged (a number sits where an array was expected)",
        ));
    }
    let (x, k) = if let Ok(f) = value.as_float() {
        (f, Flat::Float)
    } else if let Ok(i) = value.as_int() {
        (i as f64, Flat::Int)
    } else if let Ok(b) = value.as_bool() {
        (if b { 1.0 } else { 0.0 }, Flat::Bool)
    } else {
        return Err(script_error(format!(
            "tensor: expected numbers, bools or arrays of them, got {}",
            value.type_name()
        )));
    };
    if k > *kind {
        *kind = k;
    }
    flat.push(x);
    Ok(())
}

/// The tensor's elements as (nested) Rhai arrays of FLOAT, INT or bool.
pub fn to_dynamic(t: &tch::Tensor) -> ApiResult<Dynamic> {
    crate::script::sizes::check_array("to_array", t.numel() as u64)?;
    let kind = t.kind();
    let shape = t.size();
    let flat = t
        .f_to_device(tch::Device::Cpu)
        .and_then(|c| c.f_reshape([-1]))
        .map_err(torch_error("to_array"))?;
    let leaves: Vec<Dynamic> = if is_float(kind) {
        Vec::<f64>::try_from(&flat.to_kind(Kind::Double))
            .map_err(torch_error("to_array"))?
            .into_iter()
            .map(Dynamic::from_float)
            .collect()
    } else if kind == Kind::Bool {
        Vec::<bool>::try_from(&flat)
            .map_err(torch_error("to_array"))?
            .into_iter()
            .map(Dynamic::from_bool)
            .collect()
    } else {
        Vec::<i64>::try_from(&flat.to_kind(Kind::Int64))
            .map_err(torch_error("to_array"))?
            .into_iter()
            .map(Dynamic::from_int)
            .collect()
    };
    if shape.is_empty() {
        return Ok(leaves.into_iter().next().unwrap_or(Dynamic::UNIT));
    }
    let mut iter = leaves.into_iter();
    Ok(nest(&shape, &mut iter))
}

fn nest(shape: &[i64], leaves: &mut impl Iterator<Item = Dynamic>) -> Dynamic {
    let (first, rest) = (shape[0], &shape[1..]);
    let items: Array = (0..first)
        .map(|_| {
            if rest.is_empty() {
                leaves.next().unwrap_or(Dynamic::UNIT)
            } else {
                nest(rest, leaves)
            }
        })
        .collect();
    Dynamic::from_array(items)
}

/// Summarised contents, PyTorch style: tensors over 100 elements show the
/// first and last three entries of each dim.
pub fn display(t: &tch::Tensor) -> String {
    if !t.defined() {
        return "tensor(undefined)".into();
    }
    let shape = t.size();
    let numel: i64 = shape.iter().product();
    let kind = t.kind();
    let values: Vec<f64> = t
        .f_detach()
        .and_then(|d| d.f_to_device(tch::Device::Cpu))
        .and_then(|c| c.f_reshape([-1]))
        .and_then(|f| f.f_to_kind(Kind::Double))
        .ok()
        .and_then(|f| Vec::<f64>::try_from(&f).ok())
        .unwrap_or_default();
    let fmt = |x: f64| -> String {
        if kind == Kind::Bool {
            (x != 0.0).to_string()
        } else if !is_float(kind) {
            format!("{}", x as i64)
        } else if x == x.trunc() && x.abs() < 1e6 {
            format!("{x:.1}")
        } else if x.abs() >= 1e4 || (x != 0.0 && x.abs() < 1e-3) {
            format!("{x:.4e}")
        } else {
            format!("{x:.4}")
        }
    };
    let body = if values.len() as i64 != numel {
        "?".to_string()
    } else if shape.is_empty() {
        values.first().map(|&x| fmt(x)).unwrap_or_default()
    } else {
        let summarise = numel > 100;
        render(&values, &shape, summarise, &fmt)
    };
    let mut text = format!("tensor({body}, shape={shape:?}, dtype={}", dtype_name(kind));
    if t.device() != tch::Device::Cpu {
        text += &format!(", device={}", crate::device::device_name(t.device()));
    }
    if t.requires_grad() {
        text += ", requires_grad=true";
    }
    text + ")"
}

fn render(values: &[f64], shape: &[i64], summarise: bool, fmt: &dyn Fn(f64) -> String) -> String {
    let n = shape[0] as usize;
    let stride: usize = shape[1..].iter().product::<i64>() as usize;
    let shown: Vec<Option<usize>> = if summarise && n > 6 {
        (0..3)
            .map(Some)
            .chain([None])
            .chain((n - 3..n).map(Some))
            .collect()
    } else {
        (0..n).map(Some).collect()
    };
    let parts: Vec<String> = shown
        .into_iter()
        .map(|i| match i {
            None => "...".to_string(),
            Some(i) if shape.len() == 1 => fmt(values[i]),
            Some(i) => render(
                &values[i * stride..(i + 1) * stride],
                &shape[1..],
                summarise,
                fmt,
            ),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

/// Applies a binary op where either side may be a tensor or a number.
pub(super) fn scalar_tensor(x: f64, like: &tch::Tensor) -> tch::Tensor {
    tch::Tensor::from(x)
        .to_kind(if is_float(like.kind()) {
            like.kind()
        } else {
            Kind::Float
        })
        .to_device(like.device())
}

pub(super) fn int_tensor(x: i64, like: &tch::Tensor) -> tch::Tensor {
    tch::Tensor::from(x)
        .to_kind(like.kind())
        .to_device(like.device())
}

//! The conversions every environment handle shares (the suite's tasks in
//! `env_api.rs`, the bandit in `bandit_api.rs`): a frame or observation as
//! a tensor, a time step as the script's step map, an action read from a
//! script value.

use rhai::{Array, Dynamic, Map};

use super::args::{err, ApiResult};
use super::tensor::{flat_values, torch_error, Tensor};
use crate::env::dmc;
use crate::env::{Frame, Observation, TimeStep};

/// HWC RGB bytes as a uint8 tensor `[H, W, 3]`.
pub(crate) fn frame_hwc(frame: &Frame) -> ApiResult<tch::Tensor> {
    tch::Tensor::from_slice(&frame.rgb)
        .f_reshape([frame.height as i64, frame.width as i64, 3])
        .map_err(torch_error("render"))
}

/// HWC RGB bytes as a uint8 tensor `[3, H, W]` (the pixel observation).
pub(crate) fn frame_chw(frame: &Frame) -> ApiResult<tch::Tensor> {
    frame_hwc(frame)?
        .f_permute([2, 0, 1])
        .and_then(|t| t.f_contiguous())
        .map_err(torch_error("obs"))
}

/// The agent's observation: pixels `[3, H, W]` or the flat float32 vector.
pub(crate) fn obs_tensor(obs: &Observation, pixels: bool) -> ApiResult<tch::Tensor> {
    if pixels {
        let frame = obs
            .pixels
            .as_ref()
            .ok_or_else(|| err("internal: a pixel environment returned no frame"))?;
        return frame_chw(frame);
    }
    let flat: Vec<f32> = dmc::flatten(&obs.fields)
        .data
        .iter()
        .map(|&x| x as f32)
        .collect();
    Ok(tch::Tensor::from_slice(&flat))
}

/// The observation dict as a map of float32 tensors (plus `pixels`).
pub(crate) fn obs_dict(obs: &Observation) -> ApiResult<Map> {
    let mut map = Map::new();
    for (name, arr) in &obs.fields {
        let data: Vec<f32> = arr.data.iter().map(|&x| x as f32).collect();
        let shape: Vec<i64> = arr.shape.iter().map(|&d| d as i64).collect();
        let t = tch::Tensor::from_slice(&data)
            .f_reshape(&shape)
            .map_err(torch_error("obs_map"))?;
        map.insert(name.as_str().into(), Dynamic::from(Tensor(t)));
    }
    if let Some(frame) = &obs.pixels {
        map.insert("pixels".into(), Dynamic::from(Tensor(frame_chw(frame)?)));
    }
    Ok(map)
}

pub(crate) fn step_map(obs: tch::Tensor, ts: &TimeStep) -> Map {
    let mut m = Map::new();
    m.insert("obs".into(), Dynamic::from(Tensor(obs)));
    m.insert(
        "reward".into(),
        Dynamic::from_float(ts.reward.unwrap_or(0.0)),
    );
    m.insert("discount".into(), Dynamic::from_float(ts.discount));
    m.insert("last".into(), Dynamic::from_bool(ts.last()));
    m.insert(
        "first".into(),
        Dynamic::from_bool(ts.step_type == crate::env::StepType::First),
    );
    m
}

/// An action given as a Tensor, an array of numbers or (for 1-d actions)
/// a number, checked against the expected length.
pub(crate) fn action_values(action: &Dynamic, dim: usize, what: &str) -> ApiResult<Vec<f64>> {
    let values: Vec<f64> = if let Some(t) = action.clone().try_cast::<Tensor>() {
        let size = t.0.size();
        if t.0.numel() != dim || size.iter().filter(|&&d| d != 1).count() > 1 {
            return Err(err(format!(
                "{what}: action has shape {size:?} ({} values), expected {dim} values (action_dim)",
                t.0.numel()
            )));
        }
        flat_values::<f64>(&t.0, what)?
    } else if let Some(items) = action.clone().try_cast::<Array>() {
        items
            .iter()
            .enumerate()
            .map(|(i, x)| {
                x.as_float()
                    .or_else(|_| x.as_int().map(|v| v as f64))
                    .map_err(|t| err(format!("{what}: action[{i}] must be a number, got {t}")))
            })
            .collect::<ApiResult<_>>()?
    } else if let Ok(x) = action.as_float() {
        vec![x]
    } else if let Ok(x) = action.as_int() {
        vec![x as f64]
    } else {
        return Err(err(format!(
            "{what}: an action is a Tensor or an array of numbers, got {}",
            action.type_name()
        )));
    };
    if values.len() != dim {
        return Err(err(format!(
            "{what}: action has {} values, expected {dim} (action_dim)",
            values.len()
        )));
    }
    Ok(values)
}

/// `n` actions of `dim` values: a Tensor `[n, A]` or an array of `n` actions.
pub(crate) fn action_rows(
    actions: &Dynamic,
    n: usize,
    dim: usize,
    what: &str,
) -> ApiResult<Vec<Vec<f64>>> {
    if let Some(t) = actions.clone().try_cast::<Tensor>() {
        let size = t.0.size();
        if size != [n as i64, dim as i64] && !(dim == 1 && size == [n as i64]) {
            return Err(err(format!(
                "{what}: actions have shape {size:?}, expected [{n}, {dim}] (n, action_dim)"
            )));
        }
        let flat = flat_values::<f64>(&t.0, what)?;
        return Ok(flat.chunks(dim).map(<[f64]>::to_vec).collect());
    }
    if let Some(items) = actions.clone().try_cast::<Array>() {
        if items.len() != n {
            return Err(err(format!(
                "{what}: got {} actions, expected {n} (one per environment)",
                items.len()
            )));
        }
        return items
            .iter()
            .enumerate()
            .map(|(i, a)| action_values(a, dim, &format!("{what} (environment {i})")))
            .collect();
    }
    Err(err(format!(
        "{what}: actions are a Tensor [n, action_dim] or an array of actions, got {}",
        actions.type_name()
    )))
}

/// Floats as a script array.
pub(crate) fn floats_array(values: &[f64]) -> Array {
    values.iter().map(|&x| Dynamic::from_float(x)).collect()
}

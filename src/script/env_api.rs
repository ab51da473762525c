//! Environments for scripts: the DeepMind Control Suite tasks, a vector of
//! them stepped on threads (the bandit of Fig. 3 is `bandit_api.rs`'s).
//!
//! ```rhai
//! let e = env("walker-walk", #{pixels: true, size: 64, action_repeat: 2, seed: 1});
//! let t = e.reset();                       // #{obs, reward, discount, last, first}
//! while !t.last { t = e.step(zeros(e.action_dim)); }
//! let v = envs("cartpole-swingup", 4, #{pixels: false, seed: 3});
//! ```
//!
//! Observations are tensors on the CPU: pixels uint8 `[3, H, W]`, or the
//! observation dict flattened in dm_control's order as float32 `[D]`.

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

use rhai::plugin::*;
use rhai::{Array, CustomType, Dynamic, Map, INT};
use tch::Kind;

use super::args::{anyhow_err, err, settings_from_map, settings_map, ApiResult};
use super::steps::{
    action_rows, action_values, floats_array, frame_hwc, obs_dict, obs_tensor, step_map,
};
use super::tensor::{torch_error, Tensor};
use crate::env::dmc::{self, DmcEnv, DmcOptions, ObsMode, RenderQuality};
use crate::env::vector::VecEnv;
use crate::env::{Env as _, Frame, Observation, TimeStep};
use serde::{Deserialize, Serialize};

// ---- options ----------------------------------------------------------------

/// The options of `env(task, opts)` (`envs(task, n, opts)` adds `threads`),
/// read through the settings' serde reader; each default is the native
/// [`DmcOptions`]'s, written once there. `env_defaults()` shows them, and
/// `train::defaults()` takes its environment keys from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSettings {
    /// Camera images (true) or the state vector.
    pub pixels: bool,
    /// Pixel width and height.
    pub size: i64,
    /// Control steps per agent step.
    pub action_repeat: i64,
    /// The task's seed; () is the run's.
    pub seed: Option<i64>,
    /// A camera id, or -1 for the task's default camera.
    pub camera: i64,
    /// "exact" (dm_control's pixels), "fast", "no_shadows" or "no_multisample".
    pub render: String,
}

impl Default for EnvSettings {
    fn default() -> Self {
        let d = DmcOptions::default();
        EnvSettings {
            pixels: d.obs == ObsMode::Pixels,
            size: d.size as i64,
            action_repeat: d.action_repeat as i64,
            seed: None,
            camera: d.camera.unwrap_or(-1),
            render: d.render.name().to_string(),
        }
    }
}

/// Script options of `env` / `envs`, checked.
struct Opts {
    dmc: DmcOptions,
    pixels: bool,
    threads: usize,
}

/// The most environments one `envs` call steps (each holds its own MuJoCo
/// model, data and renderer).
const MAX_ENVS: i64 = 4096;

/// Reads `opts` of `what` (`env`, or `envs` when `with_threads`) and checks each value.
fn parse_opts(opts: &Map, what: &str, with_threads: bool) -> ApiResult<Opts> {
    let other: &[&str] = if with_threads { &["threads"] } else { &[] };
    let o: EnvSettings = settings_from_map(opts, what, &EnvSettings::default(), other)?;
    if o.size < 1 {
        return Err(err(format!(
            "{what}: option `size` must be at least 1, got {}",
            o.size
        )));
    }
    crate::script::sizes::check_shape(what, &[3, o.size, o.size])?;
    if o.action_repeat < 1 {
        return Err(err(format!(
            "{what}: option `action_repeat` must be at least 1, got {}",
            o.action_repeat
        )));
    }
    let seed = match o.seed {
        None => crate::device::seed(),
        Some(s) if s >= 0 => s as u64,
        Some(s) => return Err(err(format!("{what}: option `seed` must be >= 0, got {s}"))),
    };
    let camera = match o.camera {
        -1 => None,
        c if c >= 0 => Some(c),
        c => {
            return Err(err(format!(
                "{what}: option `camera` must be a camera id >= 0, or -1 for the task's default, got {c}"
            )))
        }
    };
    let threads = match opts.get("threads").map(|t| t.as_int()) {
        None => 0,
        Some(Ok(t)) if t >= 0 => t as usize,
        Some(Ok(t)) => {
            return Err(err(format!(
                "{what}: option `threads` must be >= 0, got {t}"
            )))
        }
        Some(Err(t)) => {
            return Err(err(format!(
                "{what}: option `threads` must be an int, got {t}"
            )))
        }
    };
    Ok(Opts {
        dmc: DmcOptions {
            obs: if o.pixels {
                ObsMode::Pixels
            } else {
                ObsMode::Dict
            },
            size: o.size as usize,
            camera,
            action_repeat: o.action_repeat as usize,
            seed,
            render: RenderQuality::parse(&o.render)
                .map_err(|e| err(format!("{what}: option `render`: {e}")))?,
        },
        pixels: o.pixels,
        threads,
    })
}

fn shape_array(shape: &[i64]) -> Array {
    shape.iter().map(|&d| Dynamic::from_int(d)).collect()
}

fn obs_shape_of(fields: &[(String, Vec<usize>)], opts: &DmcOptions, pixels: bool) -> Vec<i64> {
    if pixels {
        vec![3, opts.size as i64, opts.size as i64]
    } else {
        let d: usize = fields
            .iter()
            .filter(|(k, _)| k != "pixels")
            .map(|(_, s)| s.iter().product::<usize>())
            .sum();
        vec![d as i64]
    }
}

fn obs_spec_of(fields: &[(String, Vec<usize>)], opts: &DmcOptions) -> Map {
    let mut m = Map::new();
    for (name, shape) in fields {
        let shape: Vec<i64> = if name == "pixels" {
            vec![3, opts.size as i64, opts.size as i64]
        } else {
            shape.iter().map(|&d| d as i64).collect()
        };
        m.insert(
            name.as_str().into(),
            Dynamic::from_array(shape_array(&shape)),
        );
    }
    m
}

fn check_render_args(width: INT, height: INT, camera: INT) -> ApiResult<(usize, usize, i64)> {
    if width < 1 || height < 1 {
        return Err(err(format!(
            "render: width and height must be at least 1, got {width}x{height}"
        )));
    }
    crate::script::sizes::check_shape("render", &[height, width, 3])?;
    Ok((width as usize, height as usize, camera))
}

/// A frame tensor (uint8 `[H, W, 3]` or `[3, H, W]`) as RGB bytes.
fn frame_of_tensor(frame: &Tensor) -> ApiResult<Frame> {
    let t = &frame.0;
    if t.kind() != Kind::Uint8 {
        return Err(err(format!(
            "save_frame: a frame is a uint8 tensor [H, W, 3] or [3, H, W], got dtype {}",
            super::tensor::dtype_name(t.kind())
        )));
    }
    let size = t.size();
    let hwc = match size.as_slice() {
        [_, _, 3] => t.shallow_clone(),
        [3, _, _] => t.f_permute([1, 2, 0]).map_err(torch_error("save_frame"))?,
        _ => {
            return Err(err(format!(
                "save_frame: a frame is [H, W, 3] or [3, H, W], got shape {size:?}"
            )))
        }
    };
    let hwc = hwc
        .f_to_device(tch::Device::Cpu)
        .and_then(|x| x.f_contiguous())
        .and_then(|x| x.f_reshape([-1]))
        .map_err(torch_error("save_frame"))?;
    let rgb = Vec::<u8>::try_from(&hwc).map_err(torch_error("save_frame"))?;
    let (height, width) = if size[2] == 3 {
        (size[0], size[1])
    } else {
        (size[1], size[2])
    };
    Ok(Frame {
        width: width as usize,
        height: height as usize,
        rgb,
    })
}

// ---- handles --------------------------------------------------------------------

/// A DeepMind Control Suite task (dm_control 1.0.50 semantics), made by `env(name, opts)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Env")]
pub struct ScriptEnv(#[rhai_type(skip)] Rc<RefCell<EnvState>>);

struct EnvState {
    env: DmcEnv,
    pixels: bool,
    /// The latest observation, for `obs_map`.
    last: Option<Observation>,
}

impl ScriptEnv {
    fn record(&self, ts: TimeStep) -> ApiResult<Map> {
        let mut s = self.0.borrow_mut();
        let obs = obs_tensor(&ts.observation, s.pixels)?;
        let map = step_map(obs, &ts);
        s.last = Some(ts.observation);
        Ok(map)
    }
}

/// `n` copies of a suite task stepped in parallel, made by `envs(name, n, opts)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "VecEnv")]
pub struct ScriptVecEnv(#[rhai_type(skip)] Rc<RefCell<VecState>>);

struct VecState {
    envs: VecEnv,
    options: DmcOptions,
    pixels: bool,
}

impl ScriptVecEnv {
    fn stacked(&self, steps: Vec<TimeStep>) -> ApiResult<Map> {
        let s = self.0.borrow();
        let obs: Vec<tch::Tensor> = steps
            .iter()
            .map(|ts| obs_tensor(&ts.observation, s.pixels))
            .collect::<ApiResult<_>>()?;
        let obs = tch::Tensor::f_stack(&obs, 0).map_err(torch_error("envs"))?;
        let rewards: Vec<f32> = steps
            .iter()
            .map(|t| t.reward.unwrap_or(0.0) as f32)
            .collect();
        let discounts: Vec<f32> = steps.iter().map(|t| t.discount as f32).collect();
        let mut per_env = Array::with_capacity(steps.len());
        for (i, ts) in steps.iter().enumerate() {
            let o = obs.f_select(0, i as i64).map_err(torch_error("envs"))?;
            per_env.push(Dynamic::from_map(step_map(o, ts)));
        }
        let mut m = Map::new();
        m.insert("obs".into(), Dynamic::from(Tensor(obs)));
        m.insert(
            "reward".into(),
            Dynamic::from(Tensor(tch::Tensor::from_slice(&rewards))),
        );
        m.insert(
            "discount".into(),
            Dynamic::from(Tensor(tch::Tensor::from_slice(&discounts))),
        );
        let flags = |f: fn(&TimeStep) -> bool| -> Array {
            steps.iter().map(|t| Dynamic::from_bool(f(t))).collect()
        };
        m.insert("last".into(), Dynamic::from_array(flags(|t| t.last())));
        m.insert(
            "first".into(),
            Dynamic::from_array(flags(|t| t.step_type == crate::env::StepType::First)),
        );
        m.insert("steps".into(), Dynamic::from_array(per_env));
        Ok(m)
    }
}

#[export_module]
pub mod env_module {
    use super::*;

    /// A suite task with the default options (64x64 pixels, action repeat 2,
    /// the run's seed).
    #[rhai_fn(name = "env", return_raw)]
    pub fn env_default(name: &str) -> ApiResult<ScriptEnv> {
        env(name, Map::new())
    }

    /// The options `env(task, opts)` takes, at their defaults (`seed` () is the run's seed;
    /// `envs` adds `threads`).
    #[rhai_fn(return_raw)]
    pub fn env_defaults() -> ApiResult<Map> {
        settings_map(&EnvSettings::default())
    }

    /// A suite task, e.g. `env("walker-walk", #{pixels: true, size: 64,
    /// action_repeat: 2, seed: 1, camera: -1})`. `pixels: false` gives the
    /// observation dict flattened in dm_control's order as float32 `[D]`;
    /// `camera: -1` (the default) takes the task's pixel camera (0; 2 for
    /// quadruped); `seed` defaults to the run's seed; `render` is "exact" (dm_control's
    /// pixels, the default) or "fast" (no shadow map and no multisampling: several times
    /// faster on a software renderer, with pixels that differ from dm_control's; see
    /// `drive bench render`). An unknown name lists the valid ones.
    #[rhai_fn(return_raw)]
    pub fn env(name: &str, opts: Map) -> ApiResult<ScriptEnv> {
        let o = parse_opts(&opts, "env", false)?;
        let e = dmc::make(name, o.dmc).map_err(anyhow_err)?;
        Ok(ScriptEnv(Rc::new(RefCell::new(EnvState {
            env: e,
            pixels: o.pixels,
            last: None,
        }))))
    }

    /// Starts a new episode: `#{obs, reward: 0.0, discount: 1.0, last: false, first: true}`.
    #[rhai_fn(return_raw, pure)]
    pub fn reset(e: &mut ScriptEnv) -> ApiResult<Map> {
        let ts = e.0.borrow_mut().env.reset().map_err(anyhow_err)?;
        e.record(ts)
    }

    /// Takes `action_repeat` control steps with one action (a Tensor or an
    /// array of `action_dim` numbers; NaN/inf rejected, out-of-range values
    /// clamped by MuJoCo as in dm_control); rewards are summed and the
    /// repeat stops at the episode's end. After a `last` step the next call
    /// starts a new episode (`first`), as dm_control does.
    #[rhai_fn(return_raw, pure)]
    pub fn step(e: &mut ScriptEnv, action: Dynamic) -> ApiResult<Map> {
        let ts = {
            let mut s = e.0.borrow_mut();
            let dim = s.env.action_spec().dim();
            let name = s.env.name().to_string();
            let a = action_values(&action, dim, &format!("{name}: step"))?;
            s.env.step(&a).map_err(anyhow_err)?
        };
        e.record(ts)
    }

    /// The latest observation as dm_control's dict: a map of float32
    /// tensors in dm_control's shapes (plus `pixels` uint8 `[3, H, W]` in
    /// pixel mode). Errors before the first `reset`.
    #[rhai_fn(return_raw, pure)]
    pub fn obs_map(e: &mut ScriptEnv) -> ApiResult<Map> {
        let s = e.0.borrow();
        let obs = s
            .last
            .as_ref()
            .ok_or_else(|| err(format!("{}: obs_map before the first reset", s.env.name())))?;
        obs_dict(obs)
    }

    /// The number of action values.
    #[rhai_fn(get = "action_dim", pure)]
    pub fn action_dim(e: &mut ScriptEnv) -> INT {
        e.0.borrow().env.action_spec().dim() as INT
    }

    /// Action bounds: `#{minimum: [..], maximum: [..]}` (dm_control's `action_spec`).
    #[rhai_fn(get = "action_spec", pure)]
    pub fn action_spec(e: &mut ScriptEnv) -> Map {
        let spec = e.0.borrow().env.action_spec();
        let mut m = Map::new();
        m.insert(
            "minimum".into(),
            Dynamic::from_array(floats_array(&spec.minimum)),
        );
        m.insert(
            "maximum".into(),
            Dynamic::from_array(floats_array(&spec.maximum)),
        );
        m
    }

    /// The shape of `obs`: `[3, size, size]` for pixels, else `[D]`.
    #[rhai_fn(get = "obs_shape", pure)]
    pub fn obs_shape(e: &mut ScriptEnv) -> Array {
        let s = e.0.borrow();
        shape_array(&obs_shape_of(
            &s.env.observation_fields(),
            s.env.options(),
            s.pixels,
        ))
    }

    /// The observation dict's fields and shapes, `#{name: [shape], ..}`
    /// (with `pixels: [3, size, size]` in pixel mode).
    #[rhai_fn(get = "obs_spec", pure)]
    pub fn obs_spec(e: &mut ScriptEnv) -> Map {
        let s = e.0.borrow();
        obs_spec_of(&s.env.observation_fields(), s.env.options())
    }

    /// The task's name, e.g. `"walker-walk"`.
    #[rhai_fn(get = "name", pure)]
    pub fn name(e: &mut ScriptEnv) -> String {
        e.0.borrow().env.name().to_string()
    }

    /// Seconds per agent step's control step (dm_control's `control_timestep`).
    #[rhai_fn(get = "control_timestep", pure)]
    pub fn control_timestep(e: &mut ScriptEnv) -> f64 {
        e.0.borrow().env.control_timestep()
    }

    /// Reseeds the task's random generator; the next `reset` draws from it.
    #[rhai_fn(return_raw, pure)]
    pub fn seed(e: &mut ScriptEnv, seed: INT) -> ApiResult<()> {
        if seed < 0 {
            return Err(err(format!("seed must be >= 0, got {seed}")));
        }
        e.0.borrow_mut().env.seed(seed as u64);
        Ok(())
    }

    /// Renders the current state as a uint8 `[H, W, 3]` tensor from camera
    /// `camera` (a fixed camera id, or -1 for the free camera).
    #[rhai_fn(return_raw, pure)]
    pub fn render(e: &mut ScriptEnv, width: INT, height: INT, camera: INT) -> ApiResult<Tensor> {
        let (w, h, c) = check_render_args(width, height, camera)?;
        let frame = e.0.borrow_mut().env.render(w, h, c).map_err(anyhow_err)?;
        Ok(Tensor(frame_hwc(&frame)?))
    }

    /// Renders the current state as a uint8 `[H, W, 3]` tensor from the
    /// pixel-observation camera.
    #[rhai_fn(name = "render", return_raw, pure)]
    pub fn render_default(e: &mut ScriptEnv, width: INT, height: INT) -> ApiResult<Tensor> {
        let camera = e.0.borrow().env.pixel_camera();
        render(e, width, height, camera)
    }

    /// Writes the pixel-observation view of the current state as a PNG file.
    #[rhai_fn(name = "save_frame", return_raw, pure)]
    pub fn env_save_frame(e: &mut ScriptEnv, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_write("save_frame", Path::new(path))?;
        let mut e = e.0.borrow_mut();
        granted.with_write(|io| e.env.save_frame(io))
    }

    /// Writes a frame (uint8 `[H, W, 3]`, or `[3, H, W]` as pixel
    /// observations are) as a PNG file.
    #[rhai_fn(return_raw)]
    pub fn save_frame(frame: Tensor, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_write("save_frame", Path::new(path))?;
        let frame = frame_of_tensor(&frame)?;
        granted.with_write(|io| frame.save_png(io))
    }

    // ---- vector of environments ----

    /// `n` copies of a suite task stepped in parallel on threads; copy `i`
    /// is seeded `seed + i`. Options as `env`, plus `threads` (0, the
    /// default, uses up to one per core). Deterministic whatever `threads`.
    #[rhai_fn(return_raw)]
    pub fn envs(name: &str, n: INT, opts: Map) -> ApiResult<ScriptVecEnv> {
        if n < 1 {
            return Err(err(format!("envs: n must be at least 1, got {n}")));
        }
        if n > MAX_ENVS {
            return Err(err(format!(
                "envs: n must be at most {MAX_ENVS} (each holds its own simulator), got {n}"
            )));
        }
        let o = parse_opts(&opts, "envs", true)?;
        let size = o.dmc.size as i64;
        crate::script::sizes::check_shape("envs", &[n, 3, size, size])?;
        let v = VecEnv::dmc(name, n as usize, o.dmc.clone(), o.threads).map_err(anyhow_err)?;
        Ok(ScriptVecEnv(Rc::new(RefCell::new(VecState {
            envs: v,
            options: o.dmc,
            pixels: o.pixels,
        }))))
    }

    /// Resets every environment: `#{obs [n, ..], reward [n], discount [n],
    /// last [n] bools, first [n] bools, steps}` where `steps` holds each
    /// environment's own step map (for `rb.add`).
    #[rhai_fn(name = "reset", return_raw, pure)]
    pub fn vec_reset(v: &mut ScriptVecEnv) -> ApiResult<Map> {
        let steps = v.0.borrow_mut().envs.reset().map_err(anyhow_err)?;
        v.stacked(steps)
    }

    /// Steps environment `i` with row `i` of `actions` (a Tensor `[n, A]`
    /// or an array of `n` actions); result as `reset`. An environment whose
    /// episode ended starts a new one on its next step.
    #[rhai_fn(name = "step", return_raw, pure)]
    pub fn vec_step(v: &mut ScriptVecEnv, actions: Dynamic) -> ApiResult<Map> {
        let steps = {
            let mut s = v.0.borrow_mut();
            let (n, dim) = (s.envs.len(), s.envs.action_spec().dim());
            let what = format!("{}: envs step", s.envs.name());
            let rows = action_rows(&actions, n, dim, &what)?;
            s.envs.step(&rows).map_err(anyhow_err)?
        };
        v.stacked(steps)
    }

    /// Renders every environment: uint8 `[n, H, W, 3]` from `camera` (-1 = free camera).
    #[rhai_fn(name = "render", return_raw, pure)]
    pub fn vec_render(
        v: &mut ScriptVecEnv,
        width: INT,
        height: INT,
        camera: INT,
    ) -> ApiResult<Tensor> {
        let (w, h, c) = check_render_args(width, height, camera)?;
        let frames = v.0.borrow_mut().envs.render(w, h, c).map_err(anyhow_err)?;
        let t: Vec<tch::Tensor> = frames.iter().map(frame_hwc).collect::<ApiResult<_>>()?;
        Ok(Tensor(
            tch::Tensor::f_stack(&t, 0).map_err(torch_error("render"))?,
        ))
    }

    /// The number of environments.
    #[rhai_fn(get = "n", pure)]
    pub fn vec_n(v: &mut ScriptVecEnv) -> INT {
        v.0.borrow().envs.len() as INT
    }

    /// The number of action values of each environment.
    #[rhai_fn(get = "action_dim", pure)]
    pub fn vec_action_dim(v: &mut ScriptVecEnv) -> INT {
        v.0.borrow().envs.action_spec().dim() as INT
    }

    /// The shape of one environment's `obs` (without the leading `n`).
    #[rhai_fn(get = "obs_shape", pure)]
    pub fn vec_obs_shape(v: &mut ScriptVecEnv) -> Array {
        let s = v.0.borrow();
        shape_array(&obs_shape_of(
            s.envs.observation_fields(),
            &s.options,
            s.pixels,
        ))
    }

    /// One environment's observation dict fields and shapes, as `e.obs_spec`.
    #[rhai_fn(get = "obs_spec", pure)]
    pub fn vec_obs_spec(v: &mut ScriptVecEnv) -> Map {
        let s = v.0.borrow();
        obs_spec_of(s.envs.observation_fields(), &s.options)
    }

    /// The task's name.
    #[rhai_fn(get = "name", pure)]
    pub fn vec_name(v: &mut ScriptVecEnv) -> String {
        v.0.borrow().envs.name().to_string()
    }
}

/// Registers `env`, `envs`, `tasks`, `save_frame` and their types.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<ScriptEnv>();
    engine.build_type::<ScriptVecEnv>();
    engine.register_global_module(rhai::exported_module!(env_module).into());
}

//! The replay buffer for scripts:
//!
//! ```rhai
//! let rb = replay(#{capacity: 1000000, seed: 1, disk: ""});
//! let ts = e.reset();
//! rb.add(ts, ());                  // the reset step (its action is stored as zeros)
//! let ts = e.step(a); rb.add(ts, a);   // `a` led to this step
//! let batch = rb.sample(50, 50);   // a Batch: batch.obs [B,L,..], .action [B,L,A], .reward, .discount, .first
//! ```
//!
//! Pixels are stored once as uint8 and stay uint8 in sampled batches (moved
//! to the default device); the world model turns them into floats
//! (`x/255 - 0.5`) in its own preprocessing. Batches are batch-major, the one
//! layout from replay to the model. Windows never cross an episode boundary
//! (see `crate::replay`).

use std::path::Path;

use rhai::plugin::*;
use rhai::{Array, Dynamic, Map, INT};
use tch::Kind;

use crate::replay::Batch;
use crate::replay::{Pixels, ReplayBuffer, Step, DEFAULT_CAPACITY};
use crate::script::args::{err, settings_from_map, settings_map, ApiResult};
use crate::script::handles::{BatchHandle, Replay};
use crate::script::tensor::{flat_values, from_dynamic, torch_error, Tensor};
use serde::{Deserialize, Serialize};

fn number(v: &Dynamic, what: &str) -> ApiResult<f64> {
    if let Ok(f) = v.as_float() {
        return Ok(f);
    }
    if let Ok(i) = v.as_int() {
        return Ok(i as f64);
    }
    if let Some(t) = v.clone().try_cast::<Tensor>() {
        if t.0.numel() == 1 {
            return t.0.f_double_value(&[]).map_err(torch_error(what));
        }
    }
    Err(err(format!(
        "{what} must be a number, got {}",
        v.type_name()
    )))
}

fn flag(step: &Map, key: &str) -> ApiResult<bool> {
    match step.get(key) {
        None => Err(err(format!(
            "rb.add: the step map has no `{key}` (pass the map that e.reset()/e.step() returns)"
        ))),
        Some(v) => {
            if let Ok(b) = v.as_bool() {
                return Ok(b);
            }
            if let Some(t) = v.clone().try_cast::<Tensor>() {
                if t.0.numel() == 1 {
                    return Ok(t.0.f_double_value(&[]).map_err(torch_error("rb.add"))? != 0.0);
                }
            }
            Err(err(format!(
                "rb.add: step `{key}` must be a bool, got {}",
                v.type_name()
            )))
        }
    }
}

/// Adds one environment step to the buffer.
fn add_step(rb: &Replay, step: &Map, action: &Dynamic) -> ApiResult<()> {
    let obs = step
        .get("obs")
        .and_then(|o| o.clone().try_cast::<Tensor>())
        .ok_or_else(|| err("rb.add: the step map needs `obs` as a Tensor (pixels uint8 [C,H,W] or a float vector)"))?;
    let reward = step
        .get("reward")
        .map_or(Ok(0.0), |r| number(r, "rb.add: step `reward`"))?;
    let discount = step
        .get("discount")
        .map_or(Ok(1.0), |d| number(d, "rb.add: step `discount`"))?;
    let first = flag(step, "first")?;
    let last = flag(step, "last")?;
    let obs = obs
        .0
        .f_to_device(tch::Device::Cpu)
        .map_err(torch_error("rb.add"))?;
    let size = obs.size();
    let (pixel_bytes, proprio) = if obs.kind() == Kind::Uint8 {
        if size.len() != 3 {
            return Err(err(format!(
                "rb.add: uint8 pixel obs must be [C, H, W], got {size:?}"
            )));
        }
        let flat = obs
            .f_contiguous()
            .and_then(|o| o.f_reshape([-1]))
            .map_err(torch_error("rb.add"))?;
        (
            Some(Vec::<u8>::try_from(&flat).map_err(torch_error("rb.add"))?),
            None,
        )
    } else if obs.is_floating_point() {
        (None, Some(flat_values::<f32>(&obs, "rb.add")?))
    } else {
        return Err(err(format!(
            "rb.add: obs must be uint8 pixels or floats, got {:?}",
            obs.kind()
        )));
    };
    // The action that led here; the reset step has none, so it stores zeros.
    let known_dim = rb.0.borrow().spec().map(|s| s.action_dim);
    let mut action = if action.is_unit() {
        match known_dim {
            Some(a) => vec![0.0; a],
            None => return Err(err(
                "rb.add: the first step needs an action (or a zero action) to fix the action size",
            )),
        }
    } else {
        let t = from_dynamic(action)?;
        flat_values::<f32>(&t, "rb.add action")?
    };
    if first {
        action.iter_mut().for_each(|a| *a = 0.0);
    }
    let shape = [
        size.first().copied().unwrap_or(0) as usize,
        size.get(1).copied().unwrap_or(0) as usize,
        size.get(2).copied().unwrap_or(0) as usize,
    ];
    let native = Step {
        pixels: pixel_bytes.as_deref().map(|data| Pixels { data, shape }),
        proprio: proprio.as_deref(),
        action: &action,
        reward: reward as f32,
        discount: discount as f32,
        first,
        last,
    };
    rb.0.borrow_mut()
        .add(native)
        .map_err(|e| err(format!("rb.add: {e:#}")))
}

/// The options of `replay(opts)`, read through the settings' serde reader;
/// `replay_defaults()` shows them and `train::defaults()` takes its
/// `capacity` from there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReplaySettings {
    /// Steps kept (FIFO: whole oldest episodes are evicted beyond it).
    capacity: i64,
    /// The sampling RNG's seed; () is the run's.
    seed: Option<i64>,
    /// A folder to keep pixels in, one file per episode; "" keeps them in memory.
    disk: String,
}

impl Default for ReplaySettings {
    fn default() -> Self {
        ReplaySettings {
            capacity: DEFAULT_CAPACITY as i64,
            seed: None,
            disk: String::new(),
        }
    }
}

/// Checks that a `B x L` batch fits the size limit of one tensor.
fn check_batch(rb: &Replay, op: &str, b: INT, l: INT) -> ApiResult<()> {
    let count = rb.0.borrow().batch_elements(b as usize, l as usize).ok();
    crate::script::sizes::check_elements(op, count, &format!("a batch of B={b} by L={l} steps"))
        .map(|_| ())
}

/// Samples a `[B, L]` batch on the default device, as replay builds it:
/// batch-major, pixels uint8 (the world model maps them to `x/255 - 0.5`).
/// With `seed`, the windows come from a generator of their own and the
/// buffer's RNG does not move.
fn sample_batch(rb: &Replay, b: INT, l: INT, seed: Option<INT>) -> ApiResult<BatchHandle> {
    if b <= 0 || l <= 0 {
        return Err(err(format!(
            "rb.sample: B and L must be positive, got B={b}, L={l}"
        )));
    }
    check_batch(rb, "rb.sample", b, l)?;
    let mut replay = rb.0.borrow_mut();
    let batch = match seed {
        None => replay.sample(b as usize, l as usize),
        Some(seed) => replay.sample_seeded(b as usize, l as usize, seed as u64),
    }
    .map_err(|e| err(format!("rb.sample: {e:#}")))?;
    drop(replay);
    let device = crate::device::default_device();
    let on_device = |t: &tch::Tensor| -> ApiResult<tch::Tensor> {
        t.f_to_device(device).map_err(torch_error("rb.sample"))
    };
    Ok(BatchHandle(Batch {
        obs: on_device(&batch.obs)?,
        proprio: batch.proprio.as_ref().map(on_device).transpose()?,
        action: on_device(&batch.action)?,
        reward: on_device(&batch.reward)?,
        discount: on_device(&batch.discount)?,
        first: on_device(&batch.first)?,
    }))
}

/// A tensor entry of a `batch(#{..})` map.
fn batch_entry(map: &Map, key: &str) -> ApiResult<Option<tch::Tensor>> {
    map.get(key).map(from_dynamic).transpose()
}

/// The keys `batch(#{..})` reads.
const BATCH_KEYS: [&str; 6] = ["obs", "action", "reward", "discount", "first", "proprio"];

/// The [`Batch`] of a script's tensors: `obs`, `action` and `reward` as
/// the replay gives them, `discount` (default 1) and `first` (default: each
/// window starts at its episode's reset) if given, `proprio` optional.
fn batch_from_map(map: &Map) -> ApiResult<Batch> {
    crate::script::args::check_keys(map, "batch", &BATCH_KEYS)?;
    let need = |key: &str| -> ApiResult<tch::Tensor> {
        batch_entry(map, key)?.ok_or_else(|| {
            err(format!(
                "batch: the map needs `{key}` (replay's sample gives it)"
            ))
        })
    };
    let (obs, action, reward) = (need("obs")?, need("action")?, need("reward")?);
    if obs.dim() < 3 || action.dim() != 3 || reward.dim() != 2 {
        return Err(err(format!(
            "batch: expected obs [B, L, ..], action [B, L, A], reward [B, L]; got {:?}, {:?}, {:?}",
            obs.size(),
            action.size(),
            reward.size()
        )));
    }
    let bl = obs.size()[..2].to_vec();
    if action.size()[..2] != *bl || reward.size()[..2] != *bl {
        return Err(err(format!(
            "batch: obs, action and reward must share [B, L]; got {:?}, {:?}, {:?}",
            obs.size(),
            action.size(),
            reward.size()
        )));
    }
    let as_float = |t: tch::Tensor| {
        if t.is_floating_point() {
            t
        } else {
            t.to_kind(Kind::Float)
        }
    };
    let mut batch = Batch::new(obs, action, as_float(reward));
    for (key, slot) in [
        ("discount", &mut batch.discount),
        ("first", &mut batch.first),
    ] {
        if let Some(t) = batch_entry(map, key)? {
            if t.size() != bl {
                return Err(err(format!(
                    "batch: `{key}` must be [B, L] = {bl:?}, got {:?}",
                    t.size()
                )));
            }
            *slot = as_float(t);
        }
    }
    batch.proprio = batch_entry(map, "proprio")?;
    Ok(batch)
}

#[export_module]
pub mod replay_module {
    use super::*;

    /// A replay buffer. Options: `capacity` (steps, default 1000000: whole oldest
    /// episodes are evicted beyond it), `seed` (the sampling RNG's seed, default the
    /// run seed), `disk` (a folder to keep pixels in, one file per episode; `""` keeps
    /// them in memory).
    #[rhai_fn(return_raw)]
    pub fn replay(opts: Map) -> ApiResult<Replay> {
        let o: ReplaySettings =
            settings_from_map(&opts, "replay", &ReplaySettings::default(), &[])?;
        let capacity = o.capacity;
        if capacity <= 0 {
            return Err(err(format!(
                "replay: capacity must be positive, got {capacity}"
            )));
        }
        let seed = o.seed.unwrap_or(crate::device::seed() as i64) as u64;
        let disk = o.disk;
        let rb = if disk.is_empty() {
            ReplayBuffer::new(capacity as usize, seed)
        } else {
            // The store keeps its folder's path: made beneath the run folder first.
            crate::script::permissions::grant_write("replay", Path::new(&disk))?.create_dir()?;
            ReplayBuffer::with_disk(capacity as usize, seed, Path::new(&disk))
        }
        .map_err(|e| err(format!("replay: {e:#}")))?;
        Ok(Replay::new(rb))
    }
    /// The options `replay(opts)` takes, at their defaults (`seed` () is the run's seed).
    #[rhai_fn(return_raw)]
    pub fn replay_defaults() -> ApiResult<Map> {
        settings_map(&ReplaySettings::default())
    }
    /// An in-memory replay buffer with default options.
    #[rhai_fn(name = "replay", return_raw)]
    pub fn replay_default() -> ApiResult<Replay> {
        replay(Map::new())
    }

    /// Adds the step map `e.reset()`/`e.step()` returned (`obs`, `reward`, `discount`,
    /// `first`, `last`) with the action (Tensor or array) that led to it. A step with
    /// `first` starts a new episode and stores a zero action; `last` ends the episode.
    #[rhai_fn(return_raw, pure)]
    pub fn add(rb: &mut Replay, step: Map, action: Dynamic) -> ApiResult<()> {
        add_step(rb, &step, &action)
    }

    /// Samples `b` windows of `l` consecutive steps, each inside one episode, uniformly
    /// over all such windows: a Batch with `obs` [B,L,..] (pixels uint8, which the world model
    /// maps to x/255-0.5 itself, or float state vectors), `action` [B,L,A], `reward` [B,L],
    /// `discount` [B,L], `first` [B,L] (1 at an episode's reset step) and `proprio` (the state
    /// vectors beside stored pixels, or ()).
    #[rhai_fn(return_raw, pure)]
    pub fn sample(rb: &mut Replay, b: INT, l: INT) -> ApiResult<BatchHandle> {
        sample_batch(rb, b, l, None)
    }

    /// `sample(b, l)` drawn with a generator of its own seeded by `seed` (any int): the
    /// buffer's sampling RNG stays where it was, so a diagnostic (the open-loop video of
    /// each eval) does not change the batches training draws.
    #[rhai_fn(name = "sample", return_raw, pure)]
    pub fn sample_seeded(rb: &mut Replay, b: INT, l: INT, seed: INT) -> ApiResult<BatchHandle> {
        sample_batch(rb, b, l, Some(seed))
    }

    /// The windows `sample(b, l)` would draw (and advances the RNG as it would):
    /// an array of `#{episode, start, len}`.
    #[rhai_fn(return_raw, pure)]
    pub fn sample_windows(rb: &mut Replay, b: INT, l: INT) -> ApiResult<Array> {
        if b <= 0 || l <= 0 {
            return Err(err(format!(
                "rb.sample_windows: B and L must be positive, got B={b}, L={l}"
            )));
        }
        check_batch(rb, "rb.sample_windows", b, l)?;
        crate::script::sizes::check_array("rb.sample_windows", b as u64)?;
        let windows =
            rb.0.borrow_mut()
                .sample_windows(b as usize, l as usize)
                .map_err(|e| err(format!("rb.sample_windows: {e:#}")))?;
        Ok(windows
            .into_iter()
            .map(|w| {
                let mut m = Map::new();
                m.insert("episode".into(), Dynamic::from_int(w.episode as INT));
                m.insert("start".into(), Dynamic::from_int(w.start as INT));
                m.insert("len".into(), Dynamic::from_int(w.len as INT));
                Dynamic::from_map(m)
            })
            .collect())
    }

    /// A Batch from tensors: `obs` [B,L,..], `action` [B,L,A] and `reward` [B,L] (needed),
    /// `discount` [B,L] (default 1), `first` [B,L] (default: 1 at each window's first step) and
    /// `proprio` [B,L,D] (optional). The tensors are taken as they are, not copied.
    #[rhai_fn(return_raw)]
    pub fn batch(map: Map) -> ApiResult<BatchHandle> {
        batch_from_map(&map).map(BatchHandle)
    }
    /// The observations [B,L,..]: uint8 pixels or float state vectors.
    #[rhai_fn(get = "obs", pure)]
    pub fn batch_obs(b: &mut BatchHandle) -> Tensor {
        Tensor(b.0.obs.shallow_clone())
    }
    /// The action that led to each observation, [B,L,A].
    #[rhai_fn(get = "action", pure)]
    pub fn batch_action(b: &mut BatchHandle) -> Tensor {
        Tensor(b.0.action.shallow_clone())
    }
    /// The reward received on arriving at each step, [B,L].
    #[rhai_fn(get = "reward", pure)]
    pub fn batch_reward(b: &mut BatchHandle) -> Tensor {
        Tensor(b.0.reward.shallow_clone())
    }
    /// The discount received on arriving at each step, [B,L].
    #[rhai_fn(get = "discount", pure)]
    pub fn batch_discount(b: &mut BatchHandle) -> Tensor {
        Tensor(b.0.discount.shallow_clone())
    }
    /// 1 where a step is its episode's reset, [B,L].
    #[rhai_fn(get = "first", pure)]
    pub fn batch_first(b: &mut BatchHandle) -> Tensor {
        Tensor(b.0.first.shallow_clone())
    }
    /// The state vectors stored beside pixels, [B,L,D], or () when there are none.
    #[rhai_fn(get = "proprio", pure)]
    pub fn batch_proprio(b: &mut BatchHandle) -> Dynamic {
        match &b.0.proprio {
            Some(t) => Dynamic::from(Tensor(t.shallow_clone())),
            None => Dynamic::UNIT,
        }
    }
    /// `[B, L]`: the number of windows and their length.
    #[rhai_fn(get = "shape", pure)]
    pub fn batch_shape(b: &mut BatchHandle) -> Array {
        let (size, length) = b.0.batch_and_length();
        vec![Dynamic::from_int(size), Dynamic::from_int(length)]
    }
    /// `Batch(B=.., L=.., obs=[..])`.
    #[rhai_fn(name = "to_string", pure)]
    pub fn batch_to_string(b: &mut BatchHandle) -> String {
        let (size, length) = b.0.batch_and_length();
        format!("Batch(B={size}, L={length}, obs={:?})", b.0.obs.size())
    }

    /// Steps stored now.
    #[rhai_fn(get = "len", pure)]
    pub fn len(rb: &mut Replay) -> INT {
        rb.0.borrow().len() as INT
    }
    /// Episodes stored now (the one being written included).
    #[rhai_fn(get = "episodes", pure)]
    pub fn episodes(rb: &mut Replay) -> INT {
        rb.0.borrow().num_episodes() as INT
    }
    /// Capacity in steps.
    #[rhai_fn(get = "capacity", pure)]
    pub fn capacity(rb: &mut Replay) -> INT {
        rb.0.borrow().capacity() as INT
    }
    /// Steps ever added, evicted ones included.
    #[rhai_fn(get = "steps_added", pure)]
    pub fn steps_added(rb: &mut Replay) -> INT {
        rb.0.borrow().steps_added() as INT
    }
    /// Lengths of the stored episodes, oldest first.
    #[rhai_fn(get = "episode_lengths", pure)]
    pub fn episode_lengths(rb: &mut Replay) -> Array {
        rb.0.borrow()
            .episode_lengths()
            .into_iter()
            .map(|n| Dynamic::from_int(n as INT))
            .collect()
    }
    /// Bytes one step takes in memory (pixels excluded with a disk store); 0 before the first step.
    #[rhai_fn(get = "bytes_per_step", pure)]
    pub fn bytes_per_step(rb: &mut Replay) -> INT {
        let rb = rb.0.borrow();
        rb.spec()
            .map_or(0, |s| s.bytes_per_step(rb.disk_dir().is_none()) as INT)
    }
    /// Bytes the stored steps hold in memory now.
    #[rhai_fn(get = "memory_bytes", pure)]
    pub fn memory_bytes(rb: &mut Replay) -> INT {
        rb.0.borrow().memory_bytes() as INT
    }
    /// The sampling RNG's state (saved with the buffer; shown for inspection).
    #[rhai_fn(get = "rng_state", pure)]
    pub fn rng_state(rb: &mut Replay) -> INT {
        rb.0.borrow().rng_state() as INT
    }

    /// Saves the whole buffer (steps, RNG state, counters) into the new folder `dir`.
    #[rhai_fn(return_raw, pure)]
    pub fn save(rb: &mut Replay, dir: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_write("rb.save", Path::new(dir))?;
        let rb = rb.0.borrow();
        granted.with_dir(|io| rb.save(io).map(|_| ()))
    }

    /// Loads a buffer saved with `rb.save(dir)` into memory; every file's checksum is verified.
    #[rhai_fn(return_raw)]
    pub fn replay_load(dir: &str) -> ApiResult<Replay> {
        crate::script::permissions::grant_read("replay_load", Path::new(dir))?
            .with_read(|io| ReplayBuffer::load(io, None, true))
            .map(Replay::new)
    }

    /// `Replay(N steps in E episodes)`.
    #[rhai_fn(global, name = "to_string", name = "to_debug", pure)]
    pub fn to_string(rb: &mut Replay) -> String {
        let rb = rb.0.borrow();
        format!(
            "Replay({} steps in {} episodes, capacity {})",
            rb.len(),
            rb.num_episodes(),
            rb.capacity()
        )
    }
}

/// Registers `replay(...)` and the `Replay` type.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<Replay>();
    engine.build_type::<BatchHandle>();
    engine.register_global_module(rhai::exported_module!(replay_module).into());
}

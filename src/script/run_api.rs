//! The run folder for scripts: settings, metrics, checkpoints, plots and
//! videos (see `crate::run` for the layout).
//!
//! ```rhai
//! let run = open_run(run_dir(), cfg);          // writes config.json, or checks it on resume
//! let ck = run.resume(|ck| restore(ck));       // newest checkpoint that verifies and restores, or ()
//! run.check_finite(terms, "world model");      // NaN/inf stops the run, naming the term
//! run.log(#{env_steps: 1000, loss: 3.2});      // one line of metrics.jsonl
//! let w = run.begin_checkpoint(#{env_steps: 1000});
//! wm.save(w.path("world_model.ckpt")); w.put_replay(rb); w.put_json("state.json", state);
//! w.commit();                                  // atomic; the previous checkpoint is kept
//! ```

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use rhai::plugin::*;
use rhai::{Array, CustomType, Dynamic, FnPtr, Map, FLOAT, INT};
use serde_json::{json, Value};
use tch::Kind;

use crate::replay::rng::SplitMix64;
use crate::run::checkpoint::{Checkpoint, CheckpointWriter};
use crate::run::{hist, plot, video, RunDir};
use crate::script::args::{ctx_err, err, ApiResult};
use crate::script::handles::Replay;
use crate::script::tensor::{from_dynamic, torch_error, Tensor};

// ---- Dynamic <-> JSON ---------------------------------------------------------

/// A script value as JSON: numbers, strings, bools, (), arrays, maps and
/// one-element tensors. Non-finite floats and other handles are errors
/// naming the key (`path`).
pub fn to_json(value: &Dynamic, path: &str) -> ApiResult<Value> {
    if value.is_unit() {
        return Ok(Value::Null);
    }
    if let Ok(b) = value.as_bool() {
        return Ok(Value::Bool(b));
    }
    if let Ok(i) = value.as_int() {
        return Ok(json!(i));
    }
    if let Ok(f) = value.as_float() {
        return finite(f, path);
    }
    if value.is_string() {
        return Ok(Value::String(
            value.clone().into_string().unwrap_or_default(),
        ));
    }
    if let Some(t) = value.clone().try_cast::<Tensor>() {
        if t.0.numel() == 1 {
            return finite(
                t.0.f_double_value(&[]).map_err(torch_error("to_json"))?,
                path,
            );
        }
        return Err(err(format!(
            "`{path}` is a tensor of shape {:?}; log a number (e.g. `.item()`)",
            t.0.size()
        )));
    }
    if let Some(items) = value.clone().try_cast::<Array>() {
        return items
            .iter()
            .enumerate()
            .map(|(i, v)| to_json(v, &format!("{path}[{i}]")))
            .collect::<ApiResult<Vec<_>>>()
            .map(Value::Array);
    }
    if let Some(map) = value.clone().try_cast::<Map>() {
        let mut out = serde_json::Map::new();
        for (k, v) in &map {
            let key = if path.is_empty() {
                k.to_string()
            } else {
                format!("{path}.{k}")
            };
            out.insert(k.to_string(), to_json(v, &key)?);
        }
        return Ok(Value::Object(out));
    }
    Err(err(format!(
        "`{path}` is a {}, which cannot be written as JSON",
        value.type_name()
    )))
}

fn finite(f: f64, path: &str) -> ApiResult<Value> {
    if f.is_finite() {
        Ok(json!(f))
    } else {
        Err(err(format!("`{path}` is {f}, not a finite number")))
    }
}

/// JSON as a script value (ints stay ints).
pub fn from_json(value: &Value) -> Dynamic {
    match value {
        Value::Null => Dynamic::UNIT,
        Value::Bool(b) => Dynamic::from_bool(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) => Dynamic::from_int(i),
            None => Dynamic::from_float(n.as_f64().unwrap_or(f64::NAN)),
        },
        Value::String(s) => Dynamic::from(s.clone()),
        Value::Array(items) => Dynamic::from_array(items.iter().map(from_json).collect()),
        Value::Object(map) => Dynamic::from_map(
            map.iter()
                .map(|(k, v)| (k.as_str().into(), from_json(v)))
                .collect(),
        ),
    }
}

/// The first non-finite number in a map of numbers/scalar tensors, by key
/// order, as `(key, value)`.
fn first_non_finite(map: &Map) -> ApiResult<Option<(String, f64)>> {
    for (k, v) in map {
        let x = if let Ok(f) = v.as_float() {
            f
        } else if let Some(t) = v.clone().try_cast::<Tensor>() {
            if t.0.numel() != 1 {
                continue;
            }
            t.0.f_double_value(&[])
                .map_err(torch_error("check_finite"))?
        } else {
            continue;
        };
        if !x.is_finite() {
            return Ok(Some((k.to_string(), x)));
        }
    }
    Ok(None)
}

// ---- handles --------------------------------------------------------------------

/// A run folder (config.json, metrics.jsonl, checkpoints/, plots/, videos/), made by `open_run(dir, settings)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Run")]
pub struct Run(#[rhai_type(skip)] pub Rc<RefCell<RunDir>>);

/// A checkpoint being written (`run.begin_checkpoint(meta)`); `commit()` publishes it atomically.
#[derive(Clone, CustomType)]
#[rhai_type(name = "CheckpointDraft")]
pub struct CheckpointDraft(#[rhai_type(skip)] Rc<RefCell<Option<CheckpointWriter>>>);

impl CheckpointDraft {
    fn with<T>(
        &self,
        op: &str,
        f: impl FnOnce(&mut CheckpointWriter) -> anyhow::Result<T>,
    ) -> ApiResult<T> {
        let mut slot = self.0.borrow_mut();
        let w = slot.as_mut().ok_or_else(|| {
            err(format!(
                "checkpoint.{op}: this checkpoint was already committed"
            ))
        })?;
        f(w).map_err(ctx_err(&format!("checkpoint.{op}")))
    }
}

/// A verified checkpoint (`run.resume_point()`, `open_checkpoint(path)`): its parts, meta and replay.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Checkpoint")]
pub struct CheckpointHandle(#[rhai_type(skip)] pub Rc<Checkpoint>);

/// A seeded random generator with a savable state (`rng(seed)`, `.state`, `.set_state(s)`).
#[derive(Clone, CustomType)]
#[rhai_type(name = "Rng")]
pub struct Rng(#[rhai_type(skip)] Rc<RefCell<SplitMix64>>);

impl Rng {
    fn next_f64(&self) -> f64 {
        // 53 random bits -> [0, 1).
        (self.0.borrow_mut().next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

// ---- helpers ---------------------------------------------------------------------

/// The versions recorded in config.json.
fn versions() -> Value {
    json!({
        "libtorch": crate::device::libtorch_version(),
        "mujoco": crate::device::mujoco_version(),
        "device": crate::device::device_name(crate::device::default_device()),
        "devices_found": crate::device::devices_found(),
    })
}

/// A tensor or array of numbers as f64s.
fn f64_values(v: &Dynamic, what: &str) -> ApiResult<Vec<f64>> {
    let t = from_dynamic(v)?;
    let flat = t
        .f_to_device(tch::Device::Cpu)
        .and_then(|t| t.f_to_kind(Kind::Double))
        .and_then(|t| t.f_reshape([-1]))
        .map_err(torch_error(what))?;
    Vec::<f64>::try_from(&flat).map_err(torch_error(what))
}

/// `(mean, std)` of a return distribution map `#{mean, std}`.
fn dist_arg(dist: &Map, what: &str) -> ApiResult<(Vec<f64>, Vec<f64>)> {
    let get = |k: &str| {
        dist.get(k).ok_or_else(|| {
            err(format!(
                "{what}: the distribution map needs `{k}` (as `ag.return_dist` returns)"
            ))
        })
    };
    Ok((
        f64_values(get("mean")?, what)?,
        f64_values(get("std")?, what)?,
    ))
}

/// Frames `[T, H, W, 3]` or `[T, 3, H, W]` (leading dims flattened), uint8
/// or float in the model's `x/255 - 0.5` space, as HWC uint8 bytes.
fn frames_arg(v: &Dynamic, what: &str) -> ApiResult<(Vec<u8>, usize, usize, usize)> {
    let mut t = from_dynamic(v)?
        .f_to_device(tch::Device::Cpu)
        .map_err(torch_error(what))?;
    if t.dim() < 3 {
        return Err(err(format!(
            "{what}: frames must be [T, H, W, 3] or [T, 3, H, W], got {:?}",
            t.size()
        )));
    }
    if t.dim() == 3 {
        t = t.unsqueeze(0);
    }
    while t.dim() > 4 {
        t = t.flatten(0, 1);
    }
    let size = t.size();
    if size[3] != 3 && size[1] == 3 {
        t = t.permute([0, 2, 3, 1]);
    }
    let size = t.size();
    if size[3] != 3 {
        return Err(err(format!(
            "{what}: frames must have 3 colour channels, got {size:?}"
        )));
    }
    if t.is_floating_point() {
        t = ((t.to_kind(Kind::Float) + 0.5) * 255.0)
            .round()
            .clamp(0.0, 255.0)
            .to_kind(Kind::Uint8);
    } else if t.kind() != Kind::Uint8 {
        return Err(err(format!(
            "{what}: frames must be uint8 or float, got {:?}",
            t.kind()
        )));
    }
    let flat = t.contiguous().reshape([-1]);
    let bytes = Vec::<u8>::try_from(&flat).map_err(torch_error(what))?;
    Ok((bytes, size[0] as usize, size[1] as usize, size[2] as usize))
}

/// The checkpoint at `path`: a checkpoint folder, or a run folder (its newest good one).
fn open_checkpoint_at(path: &Path) -> anyhow::Result<Checkpoint> {
    if path.join("MANIFEST.json").exists() {
        return Checkpoint::open(path);
    }
    let dir = if path.join("checkpoints").is_dir() {
        path.join("checkpoints")
    } else {
        path.to_path_buf()
    };
    anyhow::ensure!(
        dir.is_dir(),
        "{} is neither a checkpoint nor a run folder",
        path.display()
    );
    let cks = crate::run::Checkpoints::new(&dir, 2)?;
    let (found, refused) = cks.latest()?;
    for r in &refused {
        tracing::warn!("refusing checkpoint {}: {}", r.path.display(), r.reason);
    }
    match (found, refused.first()) {
        (Some(ck), _) => Ok(ck),
        (None, Some(r)) => anyhow::bail!(
            "no usable checkpoint in {}; newest refused: {}",
            dir.display(),
            r.reason
        ),
        (None, None) => anyhow::bail!("no checkpoint in {}", dir.display()),
    }
}

/// Reads `/proc/self/status` for `VmRSS` / `VmHWM` in MiB.
fn memory_mib(key: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|rest| {
                    rest.trim()
                        .trim_end_matches("kB")
                        .trim()
                        .parse::<f64>()
                        .ok()
                })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

#[export_module]
pub mod run_module {
    use super::*;

    /// Opens (creating) the run folder `dir` for the resolved `settings` (a map of plain
    /// values). A new folder gets `config.json` with the settings and the versions; an
    /// existing one is resumed and must have the same settings (except `steps`, `device`,
    /// `run_dir`, `log_every`, `threads`, `checkpoint`), else a clear error.
    #[rhai_fn(return_raw)]
    pub fn open_run(dir: &str, settings: Map) -> ApiResult<Run> {
        let settings = to_json(&Dynamic::from_map(settings), "").map_err(|e| {
            err(format!(
                "open_run: settings: {}",
                crate::script::args::bare_message(&e)
            ))
        })?;
        // The run keeps its folder's path: made beneath an allowed folder first.
        crate::script::permissions::grant_write("open_run", Path::new(dir))?.create_dir()?;
        RunDir::open(dir, &settings, &versions())
            .map(|r| Run(Rc::new(RefCell::new(r))))
            .map_err(ctx_err("open_run"))
    }

    /// The run folder's path.
    #[rhai_fn(get = "path", pure)]
    pub fn path(run: &mut Run) -> String {
        run.0.borrow().root().display().to_string()
    }
    /// Whether the folder existed already (this run continues an earlier one).
    #[rhai_fn(get = "resumed", pure)]
    pub fn resumed(run: &mut Run) -> bool {
        run.0.borrow().resumed()
    }
    /// The path of `metrics.jsonl`.
    #[rhai_fn(get = "metrics_path", pure)]
    pub fn metrics_path(run: &mut Run) -> String {
        run.0.borrow_mut().metrics().path().display().to_string()
    }
    /// `plots/<name>` inside the run folder (`name` a relative path without `..`).
    #[rhai_fn(pure, return_raw)]
    pub fn plot_path(run: &mut Run, name: &str) -> ApiResult<String> {
        crate::script::permissions::check_name("run.plot_path", name)?;
        Ok(run.0.borrow().plot_path(name).display().to_string())
    }
    /// `videos/<name>` inside the run folder (`name` a relative path without `..`).
    #[rhai_fn(pure, return_raw)]
    pub fn video_path(run: &mut Run, name: &str) -> ApiResult<String> {
        crate::script::permissions::check_name("run.video_path", name)?;
        Ok(run.0.borrow().video_path(name).display().to_string())
    }

    /// Appends `record` (a map of numbers, strings, bools, arrays, one-element tensors)
    /// as one line of `metrics.jsonl`. A NaN or infinite number is an error naming its key.
    #[rhai_fn(return_raw, pure)]
    pub fn log(run: &mut Run, record: Map) -> ApiResult<()> {
        let value = to_json(&Dynamic::from_map(record), "").map_err(|e| {
            err(format!(
                "run.log: {}",
                crate::script::args::bare_message(&e)
            ))
        })?;
        run.0
            .borrow_mut()
            .metrics()
            .write(&value)
            .map_err(ctx_err("run.log"))
    }

    /// Marks the run finished: writes `done.json` (atomically) holding `record`, a map of
    /// plain values. `drive sweep` skips a finished run; reopening the folder with `open_run`
    /// removes the mark. Call it only when training completed, not after an interrupt.
    #[rhai_fn(return_raw, pure)]
    pub fn mark_done(run: &mut Run, record: Map) -> ApiResult<String> {
        let value = to_json(&Dynamic::from_map(record), "").map_err(|e| {
            err(format!(
                "run.mark_done: {}",
                crate::script::args::bare_message(&e)
            ))
        })?;
        run.0
            .borrow_mut()
            .mark_done(&value)
            .map(|p| p.display().to_string())
            .map_err(ctx_err("run.mark_done"))
    }

    /// Every record of `metrics.jsonl` so far, as maps.
    #[rhai_fn(return_raw, pure)]
    pub fn metrics(run: &mut Run) -> ApiResult<Array> {
        let path = run.0.borrow_mut().metrics().path().to_path_buf();
        read_metrics(&path.display().to_string())
    }

    /// Stops the run with an error if any number (or one-element tensor) in `terms` is
    /// NaN or infinite. The message names `what`, the term and the last good checkpoint,
    /// which is left untouched.
    #[rhai_fn(return_raw, pure)]
    pub fn check_finite(run: &mut Run, terms: Map, what: &str) -> ApiResult<()> {
        let Some((key, value)) = first_non_finite(&terms)? else {
            return Ok(());
        };
        let last = run
            .0
            .borrow()
            .checkpoints()
            .list()
            .ok()
            .and_then(|l| l.last().map(|(_, p)| p.display().to_string()));
        let kept = match last {
            Some(p) => format!("the last good checkpoint {p} is kept"),
            None => "no checkpoint was written yet".to_string(),
        };
        Err(err(format!(
            "{what}: loss term `{key}` is {value}; stopping the run ({kept})"
        )))
    }

    /// Starts checkpoint number n+1, described by `meta` (a map: counters, the settings
    /// it must match). Write its parts, then `commit()`.
    #[rhai_fn(return_raw, pure)]
    pub fn begin_checkpoint(run: &mut Run, meta: Map) -> ApiResult<CheckpointDraft> {
        let meta = to_json(&Dynamic::from_map(meta), "").map_err(|e| {
            err(format!(
                "run.begin_checkpoint: {}",
                crate::script::args::bare_message(&e)
            ))
        })?;
        let w = run
            .0
            .borrow_mut()
            .begin_checkpoint(meta)
            .map_err(ctx_err("run.begin_checkpoint"))?;
        Ok(CheckpointDraft(Rc::new(RefCell::new(Some(w)))))
    }

    /// The newest checkpoint whose files all verify, or `()` when there is none; newer
    /// damaged ones are refused with a warning and left in place. `metrics.jsonl` is cut
    /// back to what that checkpoint had seen. An error when checkpoints exist but none
    /// verifies.
    #[rhai_fn(return_raw, pure)]
    pub fn resume_point(run: &mut Run) -> ApiResult<Dynamic> {
        let found = run
            .0
            .borrow_mut()
            .resume_point()
            .map_err(ctx_err("run.resume_point"))?;
        Ok(found.map_or(Dynamic::UNIT, |c| {
            Dynamic::from(CheckpointHandle(Rc::new(c)))
        }))
    }

    /// Resumes from the newest checkpoint that both verifies and restores. Each published
    /// checkpoint, newest first, is verified (every part's size and CRC-32; damaged replay
    /// pixels are repaired from the run's disk store `<run>/replay` when it has intact
    /// copies) and handed to `restore(ck)`. One that fails either is refused with a warning
    /// naming it and why, and the next older one is tried, so garbage behind a consistent
    /// manifest, a `state.json` that is not JSON or another config's shapes fall back as a
    /// CRC failure does. Returns the checkpoint used (`metrics.jsonl` is cut back to it), or
    /// `()` when the run has none (`metrics.jsonl` is emptied then: a run killed before its
    /// first checkpoint starts over, so call this before writing records); an error when it has some but none restores. `restore`
    /// must redo everything it sets, as a later try starts over from an older checkpoint.
    #[rhai_fn(return_raw, pure)]
    pub fn resume(context: NativeCallContext, run: &mut Run, restore: FnPtr) -> ApiResult<Dynamic> {
        let candidates = run
            .0
            .borrow()
            .resume_candidates()
            .map_err(ctx_err("run.resume"))?;
        let mut refused: Vec<String> = Vec::new();
        for path in candidates {
            let opened = run.0.borrow().open_candidate(&path);
            let reason = match opened {
                Err(e) => format!("{e:#}"),
                Ok(ck) => {
                    let handle = CheckpointHandle(Rc::new(ck));
                    match restore.call_within_context::<Dynamic>(&context, (handle.clone(),)) {
                        Ok(_) => {
                            run.0
                                .borrow_mut()
                                .resumed_from(&handle.0)
                                .map_err(ctx_err("run.resume"))?;
                            if !refused.is_empty() {
                                tracing::warn!(
                                    "resuming from the older checkpoint {}",
                                    handle.0.path().display()
                                );
                            }
                            return Ok(Dynamic::from(handle));
                        }
                        // An interrupt or an exhausted budget is no reason to try another.
                        Err(e) if crate::script::args::is_fatal(&e) => return Err(e),
                        Err(e) => format!(
                            "it verifies but does not restore: {}",
                            crate::script::args::bare_message(&e)
                        ),
                    }
                }
            };
            tracing::warn!("refusing checkpoint {}: {reason}", path.display());
            refused.push(format!("{}: {reason}", path.display()));
        }
        match refused.first() {
            None => {
                run.0
                    .borrow_mut()
                    .start_over()
                    .map_err(ctx_err("run.resume"))?;
                Ok(Dynamic::UNIT)
            }
            Some(newest) => Err(err(format!(
                "run.resume: run folder {} has checkpoints but none restores; newest refused: {newest}",
                run.0.borrow().root().display()
            ))),
        }
    }

    /// Paths of the published checkpoints, oldest first.
    #[rhai_fn(return_raw, pure)]
    pub fn checkpoints(run: &mut Run) -> ApiResult<Array> {
        let list = run
            .0
            .borrow()
            .checkpoints()
            .list()
            .map_err(ctx_err("run.checkpoints"))?;
        Ok(list
            .into_iter()
            .map(|(_, p)| Dynamic::from(p.display().to_string()))
            .collect())
    }

    // ---- checkpoint drafts ----

    /// Where a part that writes itself (e.g. `wm.save(path)`) should write file `name`.
    #[rhai_fn(name = "path", return_raw, pure)]
    pub fn draft_path(w: &mut CheckpointDraft, name: &str) -> ApiResult<String> {
        w.with("path", |w| w.path(name))
            .map(|p| p.display().to_string())
    }
    /// Stores `value` (a map or array of plain values) as the JSON part `name`.
    #[rhai_fn(return_raw, pure)]
    pub fn put_json(w: &mut CheckpointDraft, name: &str, value: Dynamic) -> ApiResult<()> {
        let v = to_json(&value, name).map_err(|e| {
            err(format!(
                "checkpoint.put_json: {}",
                crate::script::args::bare_message(&e)
            ))
        })?;
        w.with("put_json", |w| w.put_json(name, &v))
    }
    /// Stores the whole replay buffer (steps, sampling RNG state, counters).
    #[rhai_fn(return_raw, pure)]
    pub fn put_replay(w: &mut CheckpointDraft, rb: Replay) -> ApiResult<()> {
        let rb = rb.0.borrow();
        w.with("put_replay", |w| w.put_replay(&rb))
    }
    /// The number this checkpoint gets.
    #[rhai_fn(get = "sequence", return_raw, pure)]
    pub fn draft_sequence(w: &mut CheckpointDraft) -> ApiResult<INT> {
        w.with("sequence", |w| Ok(w.sequence() as INT))
    }
    /// Checksums every part, writes the manifest and publishes the checkpoint with one
    /// rename; only then are checkpoints older than the previous one removed.
    #[rhai_fn(return_raw, pure)]
    pub fn commit(w: &mut CheckpointDraft) -> ApiResult<CheckpointHandle> {
        let writer =
            w.0.borrow_mut()
                .take()
                .ok_or_else(|| err("checkpoint.commit: this checkpoint was already committed"))?;
        writer
            .commit()
            .map(|c| CheckpointHandle(Rc::new(c)))
            .map_err(ctx_err("checkpoint.commit"))
    }

    // ---- published checkpoints ----

    /// Opens a checkpoint folder, or the newest good checkpoint of a run folder, verifying
    /// every file against its manifest (a corrupted one is a clear error).
    #[rhai_fn(return_raw)]
    pub fn open_checkpoint(path: &str) -> ApiResult<CheckpointHandle> {
        crate::script::permissions::check_read("open_checkpoint", Path::new(path))?;
        open_checkpoint_at(Path::new(path))
            .map(|c| CheckpointHandle(Rc::new(c)))
            .map_err(ctx_err("open_checkpoint"))
    }
    /// The checkpoint's folder.
    #[rhai_fn(get = "path", pure)]
    pub fn ck_path(c: &mut CheckpointHandle) -> String {
        c.0.path().display().to_string()
    }
    /// Its number.
    #[rhai_fn(get = "sequence", pure)]
    pub fn ck_sequence(c: &mut CheckpointHandle) -> INT {
        c.0.sequence() as INT
    }
    /// The `meta` map it was written with.
    #[rhai_fn(get = "meta", pure)]
    pub fn ck_meta(c: &mut CheckpointHandle) -> Dynamic {
        from_json(c.0.meta())
    }
    /// The names of its parts.
    #[rhai_fn(get = "parts", pure)]
    pub fn ck_parts(c: &mut CheckpointHandle) -> Array {
        c.0.parts().into_iter().map(Dynamic::from).collect()
    }
    /// The path of part `name` (an error naming the parts when it has none such).
    #[rhai_fn(name = "file", return_raw, pure)]
    pub fn ck_file(c: &mut CheckpointHandle, name: &str) -> ApiResult<String> {
        c.0.file(name)
            .map(|p| p.display().to_string())
            .map_err(ctx_err("checkpoint.file"))
    }
    /// Part `name` parsed as JSON.
    #[rhai_fn(name = "json", return_raw, pure)]
    pub fn ck_json(c: &mut CheckpointHandle, name: &str) -> ApiResult<Dynamic> {
        c.0.json(name)
            .map(|v| from_json(&v))
            .map_err(ctx_err("checkpoint.json"))
    }
    /// The replay buffer it holds, in memory.
    #[rhai_fn(name = "replay", return_raw, pure)]
    pub fn ck_replay(c: &mut CheckpointHandle) -> ApiResult<Replay> {
        c.0.replay(None)
            .map(Replay::new)
            .map_err(ctx_err("checkpoint.replay"))
    }
    /// The replay buffer it holds, its pixels in a disk store at `disk` (`""`: memory).
    #[rhai_fn(name = "replay", return_raw, pure)]
    pub fn ck_replay_disk(c: &mut CheckpointHandle, disk: &str) -> ApiResult<Replay> {
        let dir = (!disk.is_empty()).then(|| PathBuf::from(disk));
        if let Some(d) = &dir {
            crate::script::permissions::grant_write("checkpoint.replay", d)?.create_dir()?;
        }
        c.0.replay(dir.as_deref())
            .map(Replay::new)
            .map_err(ctx_err("checkpoint.replay"))
    }
    /// Errors unless the checkpoint's meta agrees with `expected` on every key of it
    /// (the message names each key that differs).
    #[rhai_fn(return_raw, pure)]
    pub fn check_meta(c: &mut CheckpointHandle, expected: Map) -> ApiResult<()> {
        let v = to_json(&Dynamic::from_map(expected), "")?;
        c.0.check_meta(&v).map_err(ctx_err("checkpoint.check_meta"))
    }
    /// Checks that the settings the checkpoint was written with (its JSON part `part`,
    /// e.g. `"config.json"`) are `settings`, but for the keys a resumed run may change
    /// (`steps`, `device`, `run_dir`, `log_every`, `threads`, `checkpoint`, `quiet`):
    /// a checkpoint of another config with the same shapes (another `agent.horizon`, say)
    /// is refused, the error naming each differing key.
    #[rhai_fn(return_raw, pure)]
    pub fn check_settings(c: &mut CheckpointHandle, part: &str, settings: Map) -> ApiResult<()> {
        let v = to_json(&Dynamic::from_map(settings), "")?;
        c.0.check_settings(part, &v)
            .map_err(ctx_err("checkpoint.check_settings"))
    }

    // ---- metrics, plots, videos, histograms ----

    /// Every complete record of a `metrics.jsonl` file, as maps.
    #[rhai_fn(return_raw)]
    pub fn read_metrics(path: &str) -> ApiResult<Array> {
        let records = crate::script::permissions::grant_read("read_metrics", Path::new(path))?
            .with_read(crate::run::read_metrics)?;
        Ok(records
            .into_iter()
            .map(|m| from_json(&Value::Object(m)))
            .collect())
    }
    /// A PNG learning curve: `y_key` against `x_key` from the records of `metrics`.
    #[rhai_fn(return_raw)]
    pub fn plot_learning_curve(
        metrics: &str,
        out: &str,
        x_key: &str,
        y_key: &str,
        title: &str,
    ) -> ApiResult<()> {
        let input =
            crate::script::permissions::grant_read("plot_learning_curve", Path::new(metrics))?;
        let output =
            crate::script::permissions::grant_write("plot_learning_curve", Path::new(out))?;
        input.with_read(|metrics| {
            output
                .with_write(|out| plot::plot_learning_curve(metrics, out, x_key, y_key, title))
                .map_err(|e| anyhow::anyhow!(crate::script::args::bare_message(&e)))
        })
    }
    /// A PNG grid of one chart per key of `keys` (every numeric key when empty) against `x_key`.
    #[rhai_fn(return_raw)]
    pub fn plot_terms(metrics: &str, out: &str, x_key: &str, keys: Array) -> ApiResult<()> {
        let keys: Vec<String> = keys.into_iter().map(|k| k.to_string()).collect();
        let input = crate::script::permissions::grant_read("plot_terms", Path::new(metrics))?;
        let output = crate::script::permissions::grant_write("plot_terms", Path::new(out))?;
        input.with_read(|metrics| {
            output
                .with_write(|out| plot::plot_terms(metrics, out, x_key, &keys))
                .map_err(|e| anyhow::anyhow!(crate::script::args::bare_message(&e)))
        })
    }
    /// A PNG snapshot of a return distribution `#{mean, std}` (as `ag.return_dist` gives):
    /// each state's Normal density and their mixture.
    #[rhai_fn(return_raw)]
    pub fn plot_return_dist(out: &str, dist: Map, title: &str) -> ApiResult<()> {
        let (mu, sigma) = dist_arg(&dist, "plot_return_dist")?;
        crate::script::permissions::grant_write("plot_return_dist", Path::new(out))?
            .with_write(|out| plot::plot_return_dist(out, &mu, &sigma, title))
    }
    /// A PNG figure of line panels from plain numbers (the figure scripts use it):
    /// `#{title, columns, panels: [#{title, x_label, y_label, series: [#{name, x: [..], y: [..],
    /// lo: [..], hi: [..], points: false}]}]}`. `lo`/`hi` shade a band (a confidence interval)
    /// and are optional, as are the titles, labels, `columns` (1) and `points` (a scatter).
    #[rhai_fn(return_raw)]
    pub fn plot_figure(out: &str, figure: Map) -> ApiResult<()> {
        let fig: crate::run::figure::Figure = rhai::serde::from_dynamic(&Dynamic::from_map(figure))
            .map_err(|e| err(format!("plot_figure: {e}")))?;
        crate::script::permissions::grant_write("plot_figure", Path::new(out))?
            .with_write(|out| crate::run::figure::plot_figure(out, &fig))
    }
    /// Writes `text` to the file `path` atomically (e.g. a Markdown or CSV table of results).
    #[rhai_fn(return_raw)]
    pub fn write_text(path: &str, text: &str) -> ApiResult<()> {
        crate::script::permissions::grant_write("write_text", Path::new(path))?
            .with_write(|path| crate::run::write_text(path, text))
    }
    /// A terminal histogram of a return distribution `#{mean, std}`: the density of the
    /// mixture of the states' Normals in `bins` rows.
    #[rhai_fn(return_raw)]
    pub fn return_histogram(dist: Map, bins: INT) -> ApiResult<String> {
        let (mu, sigma) = dist_arg(&dist, "return_histogram")?;
        hist::normal_text(&mu, &sigma, bins.max(0) as usize, 50)
            .map_err(ctx_err("return_histogram"))
    }
    /// A terminal histogram of the numbers in a tensor or array, in `bins` rows.
    #[rhai_fn(return_raw)]
    pub fn histogram(values: Dynamic, bins: INT) -> ApiResult<String> {
        let xs = f64_values(&values, "histogram")?;
        hist::histogram_text(&xs, bins.max(0) as usize, 50).map_err(ctx_err("histogram"))
    }
    /// An animated GIF at `out`: the environment's frames (left) beside the world model's
    /// reconstructions (right). Frames are tensors `[T, H, W, 3]` or `[T, 3, H, W]`,
    /// uint8 or float in the model's `x/255 - 0.5` space (or arrays of such frames).
    #[rhai_fn(return_raw)]
    pub fn write_video(
        out: &str,
        env_frames: Dynamic,
        recon_frames: Dynamic,
        fps: INT,
    ) -> ApiResult<()> {
        let (a, t, h, w) = frames_arg(&env_frames, "write_video")?;
        let (b, t2, h2, w2) = frames_arg(&recon_frames, "write_video")?;
        let scale = if h <= 128 { 4 } else { 1 };
        let granted = crate::script::permissions::grant_write("write_video", Path::new(out))?;
        granted.with_write(|out| {
            video::write_comparison_gif(
                out,
                video::Frames {
                    data: &a,
                    count: t,
                    height: h,
                    width: w,
                },
                video::Frames {
                    data: &b,
                    count: t2,
                    height: h2,
                    width: w2,
                },
                fps.clamp(1, 100) as u32,
                scale,
            )
        })
    }
    /// An animated GIF at `out` of several frame sequences side by side, left to right
    /// (the open-loop video: real | predicted | error). Each element of `panels` is frames
    /// as `write_video` takes them; all must have the same count and size.
    #[rhai_fn(return_raw)]
    pub fn write_video_panels(out: &str, panels: Array, fps: INT) -> ApiResult<()> {
        if panels.is_empty() || panels.len() > 16 {
            return Err(err(format!(
                "write_video_panels: expected 1 to 16 panels, got {}",
                panels.len()
            )));
        }
        let decoded = panels
            .iter()
            .map(|p| frames_arg(p, "write_video_panels"))
            .collect::<ApiResult<Vec<_>>>()?;
        let frames: Vec<video::Frames> = decoded
            .iter()
            .map(|(data, count, height, width)| video::Frames {
                data,
                count: *count,
                height: *height,
                width: *width,
            })
            .collect();
        // Enlarged up to 4x, the longer side at most 512 pixels (a GIF of
        // four stacked 64x64 windows is drawn at 2x).
        let longest = frames[0].height.max(frames[0].width).max(1);
        let scale = (512 / longest).clamp(1, 4) as u32;
        let granted =
            crate::script::permissions::grant_write("write_video_panels", Path::new(out))?;
        granted.with_write(|out| {
            video::write_panels_gif(out, &frames, fps.clamp(1, 100) as u32, scale)
        })
    }
    /// Whether the default device runs bf16 matmuls natively (a CUDA GPU, or a CPU with
    /// AVX512-BF16 / AMX-BF16), so that `precision: "bf16"` takes effect rather than
    /// falling back to fp32.
    pub fn bf16_units() -> bool {
        crate::nn::precision::native_bf16(crate::device::default_device())
    }
    /// Sets the CPU threads libtorch uses within one operation (`n` >= 1). On a
    /// busy machine fewer threads than cores can be much faster.
    #[rhai_fn(return_raw)]
    pub fn set_torch_threads(n: INT) -> ApiResult<()> {
        if !(1..=1024).contains(&n) {
            return Err(err(format!(
                "set_torch_threads: expected 1..=1024 threads, got {n}"
            )));
        }
        tch::set_num_threads(n as i32);
        Ok(())
    }
    /// The CPU threads libtorch uses within one operation.
    pub fn torch_threads() -> INT {
        tch::get_num_threads() as INT
    }
    /// Resident memory of this process, `#{rss_mib, peak_mib}`.
    pub fn process_memory() -> Map {
        let mut m = Map::new();
        m.insert("rss_mib".into(), Dynamic::from_float(memory_mib("VmRSS:")));
        m.insert("peak_mib".into(), Dynamic::from_float(memory_mib("VmHWM:")));
        m
    }

    // ---- a savable RNG ----

    /// A random generator seeded with `seed`, whose state is one int (`.state`), so a
    /// checkpoint can save and restore it exactly.
    pub fn rng(seed: INT) -> Rng {
        Rng(Rc::new(RefCell::new(SplitMix64::new(seed as u64))))
    }
    /// The generator's state (save it; `set_state` restores it).
    #[rhai_fn(get = "state", pure)]
    pub fn rng_state(r: &mut Rng) -> INT {
        r.0.borrow().state() as INT
    }
    /// Restores a state read from `.state`.
    #[rhai_fn(pure)]
    pub fn set_state(r: &mut Rng, state: INT) {
        r.0.borrow_mut().set_state(state as u64);
    }
    /// A uniform float in [0, 1).
    #[rhai_fn(name = "uniform", pure)]
    pub fn uniform01(r: &mut Rng) -> FLOAT {
        r.next_f64()
    }
    /// A float32 tensor of `shape` (int or array), uniform in [low, high), on the default device.
    #[rhai_fn(name = "uniform", return_raw, pure)]
    pub fn uniform_tensor(
        r: &mut Rng,
        shape: Dynamic,
        low: FLOAT,
        high: FLOAT,
    ) -> ApiResult<Tensor> {
        let shape = crate::script::tensor::new_shape(&shape, "rng.uniform")?;
        let n = crate::script::sizes::numel(&shape).unwrap_or(0);
        let values: Vec<f32> = (0..n)
            .map(|_| (low + (high - low) * r.next_f64()) as f32)
            .collect();
        tch::Tensor::from_slice(&values)
            .f_reshape(&shape)
            .and_then(|t| t.f_to_device(crate::device::default_device()))
            .map(Tensor)
            .map_err(torch_error("rng.uniform"))
    }
    /// A uniform int in [low, high).
    #[rhai_fn(name = "int", return_raw, pure)]
    pub fn rng_int(r: &mut Rng, low: INT, high: INT) -> ApiResult<INT> {
        if high <= low {
            return Err(err(format!("rng.int: empty range [{low}, {high})")));
        }
        Ok(low + r.0.borrow_mut().below((high - low) as u64) as INT)
    }
}

/// Registers `open_run`, checkpoints, plots, videos, histograms and `rng`.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<Run>();
    engine.build_type::<CheckpointDraft>();
    engine.build_type::<CheckpointHandle>();
    engine.build_type::<Rng>();
    engine.register_global_module(rhai::exported_module!(run_module).into());
}

//! The run folder for scripts: settings, metrics, checkpoints (see
//! `crate::run` for the layout), and the conversion of script values to and
//! from the JSON these files hold.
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
use rhai::{Array, CustomType, Dynamic, FnPtr, Map, INT};
use serde_json::{json, Value};

use crate::run::checkpoint::{Checkpoint, CheckpointWriter};
use crate::run::RunDir;
use crate::script::args::{ctx_err, err, ApiResult};
use crate::script::handles::Replay;
use crate::script::tensor::{torch_error, Tensor};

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

    // ---- metrics ----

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
}

/// Registers `open_run`, its checkpoints and `read_metrics`.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<Run>();
    engine.build_type::<CheckpointDraft>();
    engine.build_type::<CheckpointHandle>();
    engine.register_global_module(rhai::exported_module!(run_module).into());
}

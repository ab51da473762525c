//! A training run's folder:
//!
//! ```text
//! <run dir>/
//!   config.json      resolved settings and versions (written once)
//!   metrics.jsonl    one JSON object per line, append-only
//!   checkpoints/     ckpt-<n>/ with MANIFEST.json (see `checkpoint`)
//!   replay/          the disk store of replay pixels, when a script keeps one
//!                    there (`.drive-replay-store`); resuming repairs damaged
//!                    checkpoint pixels from it
//!   plots/           PNG figures
//!   videos/          eval GIFs
//!   run.lock         held by the process writing the folder (flock, its PID)
//!   done.json        written last, only when the run finished (not when it
//!                    was interrupted): what `drive sweep` counts as finished
//! ```
//!
//! Opening an existing run folder resumes it: the settings must agree with
//! `config.json` (except the keys allowed to change), and `metrics.jsonl` is
//! cut back to what the checkpoint resumed from had seen, so a resumed run
//! writes the same lines an uninterrupted one would.

pub mod checkpoint;
pub mod curves;
pub mod listing;
pub mod lock;
pub mod video;

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{ensure, Context, Result};
use serde_json::{json, Map, Value};

use crate::durable::Publish;

pub use checkpoint::{Checkpoint, CheckpointWriter, Checkpoints, Refusal};

/// Settings a resumed run may change: they set how long it runs, where
/// and how it reports, never what it computes (a longer run, another
/// device or thread count, quieter output). Every other setting must match
/// both `config.json` and the checkpoint resumed from.
pub const RESUME_MAY_CHANGE: &[&str] = &[
    "steps",
    "device",
    "run_dir",
    "log_every",
    "threads",
    "checkpoint",
    "quiet",
];
/// Settings added after runs were made, each with the value under which a
/// new run computes what those runs computed without it (as JSON): a run
/// folder that lacks such a key still resumes when the new value is this
/// one. The Dreamer control's DreamerV2 actor options: v1's tanh-Normal
/// without an entropy bonus.
pub const ADDED_SETTINGS: &[(&str, &str)] = &[
    ("agent.actor_dist", "\"tanh_normal\""),
    ("agent.actor_entropy", "0.0"),
];
/// Settings that older runs' `config.json` holds and a new run of the same
/// settings no longer writes, each with the one value it had there (as
/// JSON): a run folder with the key at that value still resumes. Before the
/// typed training config, the Dreamer control's `agent` also carried DRIVE's
/// keys at their defaults (any other value was refused), which the control
/// never read.
pub const DROPPED_SETTINGS: &[(&str, &str)] = &[
    ("agent.n", "1"),
    ("agent.value_min_std", "0.001"),
    ("agent.branching", "true"),
    ("agent.regularizer", "true"),
    ("agent.sample_rewards", "true"),
    ("agent.value_loss", "\"closed_form\""),
];
/// The key under which checkpoints written through a [`RunDir`] record the
/// length of `metrics.jsonl`.
pub const METRICS_BYTES: &str = "metrics_bytes";

/// The file that marks a run folder finished (see [`RunDir::mark_done`]).
pub const DONE_FILE: &str = "done.json";

/// The lock file of a run folder (see [`lock`]).
pub const RUN_LOCK: &str = "run.lock";

/// The record of a finished run folder (`done.json`), or `None` while it is
/// not finished.
pub fn read_done(root: &Path) -> Result<Option<Value>> {
    let path = root.join(DONE_FILE);
    match fs::read(&path) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .map(Some)
            .with_context(|| format!("parsing {}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// An append-only JSON-lines writer; every line is flushed as written.
#[derive(Debug)]
pub struct MetricsWriter {
    path: PathBuf,
    file: File,
    bytes: u64,
}

impl MetricsWriter {
    /// Opens `path` for appending (created if missing).
    pub fn open(path: impl Into<PathBuf>) -> Result<Self> {
        let path = path.into();
        // Not through a link: opening truncates on resume, wherever it points.
        let file =
            crate::beneath::open_nofollow(&path, OpenOptions::new().create(true).append(true))?;
        let bytes = file.metadata()?.len();
        Ok(Self { path, file, bytes })
    }

    /// Appends one record (a JSON object) as one line.
    pub fn write(&mut self, record: &Value) -> Result<()> {
        ensure!(
            record.is_object(),
            "a metrics record must be a map, got {record}"
        );
        let mut line = serde_json::to_vec(record)?;
        line.push(b'\n');
        self.file
            .write_all(&line)
            .with_context(|| format!("appending to {}", self.path.display()))?;
        self.file.flush()?;
        self.bytes += line.len() as u64;
        Ok(())
    }

    /// Bytes written so far (the file's length).
    pub fn len_bytes(&self) -> u64 {
        self.bytes
    }

    /// Forces the lines to disk.
    pub fn sync(&self) -> Result<()> {
        self.file
            .sync_data()
            .with_context(|| format!("syncing {}", self.path.display()))
    }

    /// Cuts the file back to `bytes` (lines written after a checkpoint).
    pub fn truncate(&mut self, bytes: u64) -> Result<()> {
        ensure!(
            bytes <= self.bytes,
            "{} has {} bytes, fewer than the {bytes} the checkpoint recorded",
            self.path.display(),
            self.bytes
        );
        self.file.set_len(bytes)?;
        self.bytes = bytes;
        Ok(())
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Writes `text` to `path` atomically (a synced temporary file renamed into
/// place), so a reader never sees half a table.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    crate::durable::write(path, text.as_bytes(), crate::durable::Publish::Replace)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Reads every record of a metrics file (blank lines skipped; a final
/// partial line, as a kill can leave, is ignored).
pub fn read_metrics(path: &Path) -> Result<Vec<Map<String, Value>>> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let complete = text.rfind('\n').map_or("", |end| &text[..end]);
    let mut records = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value: Value = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not JSON", path.display(), i + 1))?;
        match value {
            Value::Object(map) => records.push(map),
            other => anyhow::bail!("{}:{}: expected a map, got {other}", path.display(), i + 1),
        }
    }
    Ok(records)
}

/// What drive itself puts in a run folder before `config.json` (and what a
/// sweep puts there first): a folder holding only these may be opened.
const OWN_ENTRIES: &[&str] = &[
    "checkpoints",
    "plots",
    "videos",
    "replay",
    RUN_LOCK,
    RUN_MARKER,
    ".config.json.tmp",
    "sweep-run.json",
    "drive.log",
];

/// The mark drive leaves in a run folder it claimed ([`claim_folder`]).
pub const RUN_MARKER: &str = ".drive-run";

/// Refuses an existing folder that is not a run folder: one without
/// `config.json` or drive's mark that holds anything drive did not put
/// there (links aside: drive refuses them where it would use them).
/// Opening it would empty its `metrics.jsonl` and write among someone
/// else's files.
fn refuse_foreign_folder(root: &Path) -> Result<()> {
    let Ok(entries) = fs::read_dir(root) else {
        return Ok(());
    };
    if root.join("config.json").exists() || root.join(RUN_MARKER).is_file() {
        return Ok(());
    }
    for entry in entries {
        let entry = entry?;
        if entry.file_type()?.is_symlink() {
            continue;
        }
        let name = entry.file_name();
        let name = name.to_string_lossy();
        ensure!(
            OWN_ENTRIES.contains(&name.as_ref()),
            "{} is not a run folder (it has no config.json, and holds {name:?}); refusing to write into it: pick an empty or new --run-dir",
            root.display()
        );
    }
    Ok(())
}

/// Makes `root` a run folder drive owns, before a script writes in it:
/// created with drive's mark when new, else refused when it is someone
/// else's folder ([`refuse_foreign_folder`]) and marked.
pub fn claim_folder(root: &Path) -> Result<()> {
    refuse_foreign_folder(root)?;
    fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
    let marker = root.join(RUN_MARKER);
    crate::beneath::refuse_link(&marker)?;
    if !marker.exists() {
        crate::durable::write(&marker, b"a drive run folder\n", Publish::Replace)?;
    }
    Ok(())
}

/// An open run folder.
#[derive(Debug)]
pub struct RunDir {
    root: PathBuf,
    metrics: MetricsWriter,
    checkpoints: Checkpoints,
    resumed: bool,
    _lock: lock::FolderLock,
}

impl RunDir {
    /// Opens (creating) the run folder `root` for the resolved `settings`
    /// (a map). A new folder gets `config.json` with the settings and the
    /// versions; an existing one must have been made with the same settings
    /// (keys in [`RESUME_MAY_CHANGE`] may differ).
    pub fn open(root: impl Into<PathBuf>, settings: &Value, versions: &Value) -> Result<Self> {
        let root = root.into();
        ensure!(
            settings.is_object(),
            "run settings must be a map, got {settings}"
        );
        refuse_foreign_folder(&root)?;
        for sub in ["checkpoints", "plots", "videos"] {
            // A linked folder would put checkpoints (or plots) outside the run.
            crate::beneath::refuse_link(&root.join(sub))?;
            fs::create_dir_all(root.join(sub))
                .with_context(|| format!("creating {}", root.join(sub).display()))?;
        }
        // Before anything is read or written: a second writer would duplicate every record.
        let lock = lock::FolderLock::take(&root, RUN_LOCK, "run folder")?;
        let config_path = root.join("config.json");
        crate::beneath::refuse_link(&config_path)?;
        let resumed = config_path.exists();
        if resumed {
            let old: Value = serde_json::from_slice(&fs::read(&config_path)?)
                .with_context(|| format!("parsing {}", config_path.display()))?;
            let old_settings = old.get("settings").cloned().unwrap_or(Value::Null);
            let changes = setting_changes(&old_settings, settings);
            let flags: Vec<String> = changes.iter().filter_map(SettingChange::set_flag).collect();
            let hint = if flags.is_empty() {
                String::new()
            } else {
                format!(" (the folder's values: {})", flags.join(" "))
            };
            ensure!(
                changes.is_empty(),
                "run folder {} was made with other settings ({}); resume with the same settings{hint} or pick another --run-dir",
                root.display(),
                changes.iter().map(SettingChange::to_string).collect::<Vec<_>>().join("; ")
            );
        } else {
            let mut all_versions = json!({ "drive": env!("CARGO_PKG_VERSION") });
            if let (Some(dst), Some(src)) = (all_versions.as_object_mut(), versions.as_object()) {
                dst.extend(src.clone());
            }
            let config = json!({ "settings": settings, "versions": all_versions });
            crate::durable::write(
                &config_path,
                &serde_json::to_vec_pretty(&config)?,
                Publish::Replace,
            )
            .with_context(|| format!("writing {}", config_path.display()))?;
        }
        // A reopened folder trains on: it is not finished until it says so again.
        match fs::remove_file(root.join(DONE_FILE)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e)
                    .with_context(|| format!("removing {}", root.join(DONE_FILE).display()))
            }
            _ => {}
        }
        let metrics = MetricsWriter::open(root.join("metrics.jsonl"))?;
        let checkpoints = Checkpoints::new(root.join("checkpoints"), 2)?;
        Ok(Self {
            root,
            metrics,
            checkpoints,
            resumed,
            _lock: lock,
        })
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// True when the folder existed (this run continues an earlier one).
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// Marks the run finished: `done.json` holding `record` (a map), written
    /// atomically after the metrics are synced. Only a run that completed
    /// its training should call this; an interrupted one must not.
    pub fn mark_done(&mut self, record: &Value) -> Result<PathBuf> {
        ensure!(
            record.is_object(),
            "the done record must be a map, got {record}"
        );
        self.metrics.sync()?;
        let path = self.root.join(DONE_FILE);
        crate::durable::write(&path, &serde_json::to_vec_pretty(record)?, Publish::Replace)?;
        Ok(path)
    }

    /// `plots/<name>`.
    pub fn plot_path(&self, name: &str) -> PathBuf {
        self.root.join("plots").join(name)
    }

    /// `videos/<name>`.
    pub fn video_path(&self, name: &str) -> PathBuf {
        self.root.join("videos").join(name)
    }

    /// The metrics writer.
    pub fn metrics(&mut self) -> &mut MetricsWriter {
        &mut self.metrics
    }

    /// The checkpoints folder.
    pub fn checkpoints(&self) -> &Checkpoints {
        &self.checkpoints
    }

    /// Starts a checkpoint; `meta` (a map) gets the metrics length added, so
    /// resuming can cut `metrics.jsonl` back to it.
    pub fn begin_checkpoint(&mut self, meta: Value) -> Result<CheckpointWriter> {
        let mut meta = match meta {
            Value::Object(m) => m,
            Value::Null => Map::new(),
            other => anyhow::bail!("checkpoint meta must be a map, got {other}"),
        };
        self.metrics.sync()?;
        meta.insert(METRICS_BYTES.into(), json!(self.metrics.len_bytes()));
        self.checkpoints.begin(Value::Object(meta))
    }

    /// The newest complete checkpoint, with the newer ones refused (each is
    /// logged as a warning naming what is wrong). Cuts `metrics.jsonl` back
    /// to the checkpoint's length.
    pub fn resume_point(&mut self) -> Result<Option<Checkpoint>> {
        let (found, refused) = self
            .checkpoints
            .latest_repairing(&[crate::replay::default_disk_dir(&self.root)])?;
        for r in &refused {
            tracing::warn!("refusing checkpoint {}: {}", r.path.display(), r.reason);
        }
        if let Some(ckpt) = &found {
            self.resumed_from(ckpt)?;
        } else if let Some(r) = refused.first() {
            anyhow::bail!(
                "run folder {} has checkpoints but none is usable; newest refused: {}",
                self.root.display(),
                r.reason
            );
        }
        Ok(found)
    }
}

impl RunDir {
    /// The published checkpoints, newest first, not yet verified: what a
    /// resume tries in turn ([`RunDir::open_candidate`]).
    pub fn resume_candidates(&self) -> Result<Vec<PathBuf>> {
        Ok(self
            .checkpoints
            .list()?
            .into_iter()
            .rev()
            .map(|(_, p)| p)
            .collect())
    }

    /// Verifies the checkpoint at `path`, repairing damaged replay pixels
    /// from the run's disk store (`<run>/replay`) when it has intact copies.
    pub fn open_candidate(&self, path: &Path) -> Result<Checkpoint> {
        Checkpoint::open_repairing(path, &[crate::replay::default_disk_dir(&self.root)])
    }

    /// Records that the run starts over although its folder exists (it has
    /// no checkpoint: it was stopped before its first one): `metrics.jsonl`
    /// is emptied, as the records that precede any checkpoint are none, so
    /// the new start does not follow a killed one's records.
    pub fn start_over(&mut self) -> Result<()> {
        self.metrics.truncate(0)
    }

    /// Records that the run resumes from `ck`: `metrics.jsonl` is cut back
    /// to what `ck` had seen.
    pub fn resumed_from(&mut self, ck: &Checkpoint) -> Result<()> {
        if let Some(bytes) = ck.meta().get(METRICS_BYTES).and_then(Value::as_u64) {
            self.metrics.truncate(bytes)?;
        }
        Ok(())
    }
}

/// `key: old -> new` for each setting that differs and may not change
/// ([`RESUME_MAY_CHANGE`]); nested maps are compared key by key
/// (`agent.horizon: 3 -> 5`).
pub fn differing_settings(old: &Value, new: &Value) -> Vec<String> {
    setting_changes(old, new)
        .iter()
        .map(SettingChange::to_string)
        .collect()
}

/// One setting that differs between a run folder and a resumed run.
#[derive(Debug, Clone, PartialEq)]
pub struct SettingChange {
    /// The dotted key (`agent.horizon`).
    pub key: String,
    /// The folder's value (`None`: the folder lacks the key).
    pub old: Option<Value>,
    /// The resumed run's value (`None`: it lacks the key).
    pub new: Option<Value>,
}

impl std::fmt::Display for SettingChange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |v: &Option<Value>| v.as_ref().map_or("unset".to_string(), Value::to_string);
        write!(
            f,
            "{}: {} -> {}",
            self.key,
            show(&self.old),
            show(&self.new)
        )
    }
}

impl SettingChange {
    /// `--set key=value` giving back the folder's value, where it is a
    /// plain value a flag can spell (a default that changed since the
    /// folder was made is the usual cause).
    pub fn set_flag(&self) -> Option<String> {
        let text = match self.old.as_ref()? {
            Value::String(s) if !s.is_empty() && !s.contains(char::is_whitespace) => s.clone(),
            v @ (Value::Number(_) | Value::Bool(_)) => v.to_string(),
            _ => return None,
        };
        self.new
            .is_some()
            .then(|| format!("--set {}={text}", self.key))
    }
}

/// The settings that differ ([`differing_settings`]), as changes.
pub fn setting_changes(old: &Value, new: &Value) -> Vec<SettingChange> {
    let mut out = Vec::new();
    collect_differences("", old, new, &mut out);
    out
}

fn collect_differences(prefix: &str, old: &Value, new: &Value, out: &mut Vec<SettingChange>) {
    let empty = Map::new();
    let old = old.as_object().unwrap_or(&empty);
    let new = new.as_object().unwrap_or(&empty);
    let mut keys: Vec<&String> = old.keys().chain(new.keys()).collect();
    keys.sort();
    keys.dedup();
    for k in keys {
        if prefix.is_empty() && RESUME_MAY_CHANGE.contains(&k.as_str()) {
            continue;
        }
        let (a, b) = (old.get(k), new.get(k));
        let key = format!("{prefix}{k}");
        if a.is_none() && b.is_some_and(|b| listed(ADDED_SETTINGS, &key, b)) {
            continue;
        }
        if b.is_none() && a.is_some_and(|a| listed(DROPPED_SETTINGS, &key, a)) {
            continue;
        }
        match (a, b) {
            (Some(a @ Value::Object(_)), Some(b @ Value::Object(_))) => {
                collect_differences(&format!("{prefix}{k}."), a, b, out)
            }
            (Some(a), Some(b)) if same_value(a, b) => {}
            _ if a != b => out.push(SettingChange {
                key,
                old: a.cloned(),
                new: b.cloned(),
            }),
            _ => {}
        }
    }
}

/// Whether `value` of `key` is the value `table` lists for it
/// ([`ADDED_SETTINGS`], [`DROPPED_SETTINGS`]).
fn listed(table: &[(&str, &str)], key: &str, value: &Value) -> bool {
    table.iter().any(|(k, v)| {
        *k == key && serde_json::from_str::<Value>(v).is_ok_and(|v| same_value(&v, value))
    })
}

/// Equal values, a number by its value (`1` and `1.0` are one setting: a
/// typed config writes the float that an older one wrote as the int given).
fn same_value(a: &Value, b: &Value) -> bool {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

#[cfg(test)]
mod tests;

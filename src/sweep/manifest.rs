//! The sweep folder's records: `sweep.json` (the definition, every run with
//! its settings and last known state, the Slurm submissions), one
//! `sweep-run.json` in each run folder saying which sweep it belongs to,
//! and a lock so two `drive sweep` processes never drive one sweep.
//!
//! ```text
//! runs/<sweep>/
//!   sweep.json                    the manifest (written atomically)
//!   sweep.lock                    held by the drive sweep at work
//!   slurm/                        the job-array script and its logs
//!   <key=value,...>/seed-<n>/     a run folder, as `drive run` makes it,
//!     sweep-run.json              plus which sweep and run it is
//!     done.json                   once its training completed
//! ```

use super::spec::{Definition, RunSpec};
use crate::durable::{self, Publish, Versioned};
use crate::run::{read_done, read_metrics};
use anyhow::{bail, ensure, Context as _, Result};
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::{Path, PathBuf};

/// The manifest's file name in the sweep folder.
pub const MANIFEST: &str = crate::run::listing::SWEEP_MANIFEST;
/// The marker in each run folder.
pub const RUN_MARKER: &str = "sweep-run.json";
const LOCK: &str = "sweep.lock";

/// A run's state as the last executor saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunState {
    /// Not started by this sweep yet.
    Pending,
    /// A process is training it (local), or Slurm has it queued or running.
    Running,
    /// Queued on Slurm.
    Submitted,
    /// Its training completed (`done.json`).
    Finished,
    /// Stopped by a signal after saving; resumes on the next run.
    Interrupted,
    /// Ended with an error (see its log); resumes from its last checkpoint
    /// on the next run.
    Failed,
}

impl RunState {
    pub fn as_str(self) -> &'static str {
        match self {
            RunState::Pending => "pending",
            RunState::Running => "running",
            RunState::Submitted => "submitted",
            RunState::Finished => "finished",
            RunState::Interrupted => "interrupted",
            RunState::Failed => "failed",
        }
    }
}

/// One run in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestRun {
    /// Its index (the Slurm array task id).
    pub index: usize,
    /// Its folder, relative to the sweep folder.
    pub dir: String,
    pub seed: u64,
    /// Its grid point, `key=value` in grid order.
    pub point: Vec<String>,
    /// Every `--set` item it runs with (fixed ones, then the grid point).
    pub settings: Vec<String>,
    pub state: RunState,
    /// The exit status of its last process, if one ended.
    #[serde(default)]
    pub exit: Option<i32>,
    /// Processes started for it by local sweeps.
    #[serde(default)]
    pub attempts: u32,
}

/// One `sbatch` of the sweep.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Submission {
    pub job_id: String,
    /// The run indices (array task ids) it holds.
    pub tasks: Vec<usize>,
    pub script: String,
    pub submitted: String,
}

/// `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub name: String,
    /// [`Definition::id`]: also in every run folder's marker.
    pub id: String,
    pub definition: Definition,
    /// `--device` for every run.
    pub device: String,
    pub runs: Vec<ManifestRun>,
    #[serde(default)]
    pub slurm: Vec<Submission>,
    pub created: String,
    pub updated: String,
}

impl Versioned for Manifest {
    const FORMAT: u32 = crate::run::listing::SWEEP_FORMAT;
    const WHAT: &'static str = "sweep manifest";
}

impl Manifest {
    /// A fresh manifest for `def` (every run pending).
    pub fn new(name: &str, def: Definition, runs: &[RunSpec], device: &str) -> Self {
        let now = crate::clock::utc_stamp();
        Manifest {
            name: name.to_string(),
            id: def.id(),
            runs: runs
                .iter()
                .enumerate()
                .map(|(index, r)| ManifestRun {
                    index,
                    dir: r.dir.clone(),
                    seed: r.seed,
                    point: r.point.iter().map(|(k, v)| format!("{k}={v}")).collect(),
                    settings: r.settings(&def),
                    state: RunState::Pending,
                    exit: None,
                    attempts: 0,
                })
                .collect(),
            definition: def,
            device: device.to_string(),
            slurm: Vec::new(),
            created: now.clone(),
            updated: now,
        }
    }

    /// Reads `<dir>/sweep.json`; `None` when the folder has none.
    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join(MANIFEST);
        let Some(mut m) = durable::read_json_if_present::<Manifest>(&path)? else {
            return Ok(None);
        };
        m.check_runs()
            .with_context(|| format!("{} (edited by hand?)", path.display()))?;
        // The id follows from the definition; one written before ids left
        // out the script's folder is brought up to date.
        m.id = m.definition.id();
        Ok(Some(m))
    }

    /// Checks that `runs` are the runs the definition expands to (folder,
    /// seed, settings, in order): a forged `runs[].dir` (`../..`, absolute)
    /// or `settings` would put a run outside the sweep or widen its reads.
    fn check_runs(&self) -> Result<()> {
        let specs = self.definition.runs()?;
        ensure!(
            specs.len() == self.runs.len(),
            "it lists {} runs, its definition makes {}",
            self.runs.len(),
            specs.len()
        );
        for (i, (run, spec)) in self.runs.iter().zip(&specs).enumerate() {
            crate::beneath::check_plain("runs[].dir", &run.dir)?;
            let point: Vec<String> = spec.point.iter().map(|(k, v)| format!("{k}={v}")).collect();
            ensure!(
                run.index == i
                    && run.dir == spec.dir
                    && run.seed == spec.seed
                    && run.point == point
                    && run.settings == spec.settings(&self.definition),
                "run {i} (folder {:?}, seed {}, settings {:?}) is not the run its definition makes (folder {:?}, seed {}, settings {:?})",
                run.dir,
                run.seed,
                run.settings,
                spec.dir,
                spec.seed,
                spec.settings(&self.definition)
            );
        }
        Ok(())
    }

    /// Reads the manifest of a sweep folder, an error when there is none.
    pub fn open(dir: &Path) -> Result<Self> {
        Self::load(dir)?.with_context(|| {
            format!(
                "{} is not a sweep folder (no {MANIFEST}; `drive sweep SCRIPT ...` makes one)",
                dir.display()
            )
        })
    }

    /// Writes `<dir>/sweep.json` atomically.
    pub fn save(&mut self, dir: &Path) -> Result<()> {
        self.updated = crate::clock::utc_stamp();
        durable::write_json(&dir.join(MANIFEST), self, Publish::Replace)?;
        Ok(())
    }

    /// What differs between this manifest's sweep and `other` (empty: the same).
    pub fn differences(&self, other: &Manifest) -> Vec<String> {
        let (a, b) = (&self.definition, &other.definition);
        let mut out = Vec::new();
        // Only the file name: the same script from another checkout is the
        // same sweep (plan() records where it is now).
        if a.script_name() != b.script_name() {
            out.push(format!("script: {} -> {}", a.script, b.script));
        }
        if a.set != b.set {
            out.push(format!("--set: {:?} -> {:?}", a.set, b.set));
        }
        if a.grid != b.grid {
            let show = |d: &Definition| {
                d.grid
                    .iter()
                    .map(|g| format!("{}={}", g.key, g.values.join(",")))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            out.push(format!("--grid: [{}] -> [{}]", show(a), show(b)));
        }
        if a.seeds != b.seeds {
            out.push(format!("--seeds: {:?} -> {:?}", a.seeds, b.seeds));
        }
        out
    }

    /// The run with array index `index`.
    pub fn run(&self, index: usize) -> Result<&ManifestRun> {
        self.runs.get(index).with_context(|| {
            format!(
                "sweep {} has runs 0..{}, no run {index}",
                self.name,
                self.runs.len()
            )
        })
    }
}

/// The marker a sweep leaves in each of its run folders.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunMarker {
    pub sweep: String,
    pub sweep_id: String,
    pub index: usize,
    pub seed: u64,
    pub settings: Vec<String>,
    /// The script's file name. Empty in markers written while the sweep id
    /// hashed the script's full path (see [`check_run_folder`]).
    #[serde(default)]
    pub script: String,
}

impl RunMarker {
    pub fn of(m: &Manifest, run: &ManifestRun) -> Self {
        RunMarker {
            sweep: m.name.clone(),
            sweep_id: m.id.clone(),
            index: run.index,
            seed: run.seed,
            settings: run.settings.clone(),
            script: m.definition.script_name(),
        }
    }

    /// Written before the sweep id left out the script's folder: its id
    /// cannot be recomputed once the script has moved.
    pub fn is_legacy(&self) -> bool {
        self.script.is_empty()
    }
}

/// How an existing run folder's marker was recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recognised {
    /// No folder yet, or an empty one.
    New,
    /// Its marker is this run's.
    Marker,
    /// A marker from before portable sweep ids, taken by the sweep's name,
    /// the run's index, seed and settings (its id held a path).
    LegacyMarker,
}

/// Checks that `root` (a run folder) is run `run` of sweep `m`, or does not
/// exist yet. A folder from another sweep, or made by hand, is an error that
/// names it; nothing is written. A legacy marker (no script name) is
/// recognised by everything but its id, which hashed the script's full path
/// and so differs once the sweep is restored on another checkout.
pub fn check_run_folder(m: &Manifest, sweep_dir: &Path, run: &ManifestRun) -> Result<Recognised> {
    let root = sweep_dir.join(&run.dir);
    if !root.exists() {
        return Ok(Recognised::New);
    }
    let path = root.join(RUN_MARKER);
    let want = RunMarker::of(m, run);
    let found: RunMarker = match fs::read(&path) {
        Ok(bytes) => {
            serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let empty = fs::read_dir(&root)
                .map(|mut d| d.next().is_none())
                .unwrap_or(false);
            if empty {
                return Ok(Recognised::New);
            }
            bail!(
                "run folder {} exists but is not from sweep {} (it has no {RUN_MARKER}); nothing was changed: move it away or give the sweep another --name",
                root.display(),
                m.name
            );
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    if found == want {
        return Ok(Recognised::Marker);
    }
    let same_run = found.sweep == want.sweep
        && found.index == want.index
        && found.seed == want.seed
        && found.settings == want.settings;
    if found.is_legacy() && same_run {
        return Ok(Recognised::LegacyMarker);
    }
    bail!(
        "run folder {} belongs to another sweep ({} {}, run {} with seed {} and {:?}; this is {} {}, run {} with seed {} and {:?}); nothing was changed",
        root.display(),
        found.sweep,
        found.sweep_id,
        found.index,
        found.seed,
        found.settings,
        want.sweep,
        want.sweep_id,
        want.index,
        want.seed,
        want.settings
    );
}

/// Why `dir`, a sweep folder without its manifest, is not a restored copy
/// of `m` (its first file outside `m`'s run folders, or no run folder with
/// its marker), or `None` when it is one. That is the shape
/// `tools/archive_runs.sh` leaves in `results/<sweep>` (finished runs with
/// their markers, no `sweep.json`): copied back under `--root`, the sweep
/// adopts it and trains only what is missing. A link counts as a stray, so
/// nothing outside is read; the markers are checked by [`check_run_folder`].
pub fn stray_in_restored(m: &Manifest, dir: &Path) -> Result<Option<String>> {
    // Every entry below `dir` that is not a folder (a link is not followed),
    // with whether it is a plain file.
    fn walk(dir: &Path, depth: usize, out: &mut Vec<(PathBuf, bool)>) -> Result<()> {
        for entry in fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
            let path = entry?.path();
            let kind = fs::symlink_metadata(&path)?.file_type();
            if kind.is_dir() && depth < 8 {
                walk(&path, depth + 1, out)?;
            } else {
                out.push((path, kind.is_file()));
            }
        }
        Ok(())
    }
    let mut entries = Vec::new();
    walk(dir, 0, &mut entries)?;
    entries.sort();
    let mut has_marker = false;
    for (path, is_file) in entries {
        let rel = path.strip_prefix(dir).unwrap_or(&path);
        let Some(run) = m
            .runs
            .iter()
            .find(|r| rel.starts_with(&r.dir))
            .filter(|_| is_file)
        else {
            let stray = path.display();
            return Ok(Some(format!(
                "{stray} is not in a run folder of this sweep"
            )));
        };
        has_marker |= rel == Path::new(&run.dir).join(RUN_MARKER);
    }
    Ok((!has_marker).then(|| format!("it holds no run folder of this sweep ({RUN_MARKER})")))
}

/// Creates the run folder of `run` with its marker (kept when present).
pub fn prepare_run_folder(m: &Manifest, sweep_dir: &Path, run: &ManifestRun) -> Result<PathBuf> {
    let root = sweep_dir.join(&run.dir);
    // Beneath the sweep folder: a link there must not lead the run out.
    crate::beneath::check_plain("run folder", &run.dir)?;
    crate::beneath::create_dir_all(sweep_dir, Path::new(&run.dir))?;
    let path = root.join(RUN_MARKER);
    if !path.exists() {
        let marker = RunMarker::of(m, run);
        durable::write(
            &path,
            &serde_json::to_vec_pretty(&marker)?,
            Publish::Replace,
        )?;
    }
    Ok(root)
}

/// What a run folder says about itself.
#[derive(Debug, Clone, PartialEq)]
pub enum FolderState {
    /// Nothing trained yet.
    New,
    /// Some training (`env_steps` of its last record), not finished.
    Partial { env_steps: Option<u64> },
    /// `done.json` is there.
    Finished { env_steps: Option<u64> },
}

impl FolderState {
    pub fn is_finished(&self) -> bool {
        matches!(self, FolderState::Finished { .. })
    }
}

impl std::fmt::Display for FolderState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let steps = |s: &Option<u64>| s.map_or(String::new(), |n| format!(" ({n} env steps)"));
        match self {
            FolderState::New => write!(f, "new"),
            FolderState::Partial { env_steps } => write!(f, "partial{}", steps(env_steps)),
            FolderState::Finished { env_steps } => write!(f, "finished{}", steps(env_steps)),
        }
    }
}

/// The state of run folder `root` from its own files.
pub fn folder_state(root: &Path) -> Result<FolderState> {
    if let Some(done) = read_done(root)? {
        return Ok(FolderState::Finished {
            env_steps: done.get("env_steps").and_then(|v| v.as_u64()),
        });
    }
    let metrics = root.join("metrics.jsonl");
    if !metrics.exists() {
        return Ok(FolderState::New);
    }
    let records = read_metrics(&metrics)?;
    Ok(FolderState::Partial {
        env_steps: records
            .iter()
            .rev()
            .find_map(|r| r.get("env_steps").and_then(|v| v.as_u64())),
    })
}

/// An exclusive lock on a sweep folder, released when dropped.
#[derive(Debug)]
pub struct SweepLock {
    _lock: crate::run::lock::FolderLock,
}

impl SweepLock {
    /// Takes the lock of sweep folder `dir`; an error naming the holder's
    /// PID when another `drive sweep` holds it.
    pub fn take(dir: &Path) -> Result<Self> {
        Ok(SweepLock {
            _lock: crate::run::lock::FolderLock::take(dir, LOCK, "sweep folder")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::spec::{parse_seeds, GridAxis};
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("drive-manifest-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn manifest(values: &str) -> Manifest {
        let def = Definition {
            script: "/x/quick.rhai".into(),
            set: vec![],
            grid: vec![GridAxis::parse(&format!("task={values}")).unwrap()],
            seeds: parse_seeds("0..2").unwrap(),
        };
        let runs = def.runs().unwrap();
        Manifest::new("s", def, &runs, "cpu")
    }

    #[test]
    fn the_manifest_round_trips_and_names_what_differs() {
        let dir = scratch("round");
        let mut m = manifest("a,b");
        m.save(&dir).unwrap();
        assert_eq!(Manifest::load(&dir).unwrap().unwrap(), m);
        let diff = m.differences(&manifest("a,c"));
        assert_eq!(diff, ["--grid: [task=a,b] -> [task=a,c]"]);
        assert!(m.differences(&manifest("a,b")).is_empty());
        assert!(Manifest::load(&dir.join("none")).unwrap().is_none());
        let err = Manifest::open(&dir.join("none")).unwrap_err().to_string();
        assert!(err.contains("not a sweep folder"), "{err}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_run_folder_of_another_sweep_is_refused_untouched() {
        let dir = scratch("foreign");
        let ours = manifest("a,b");
        let run = &ours.runs[0];
        check_run_folder(&ours, &dir, run).unwrap();
        let root = prepare_run_folder(&ours, &dir, run).unwrap();
        check_run_folder(&ours, &dir, run).unwrap();
        let theirs = manifest("a,c");
        let err = check_run_folder(&theirs, &dir, &theirs.runs[0])
            .unwrap_err()
            .to_string();
        assert!(err.contains("belongs to another sweep"), "{err}");
        // A folder made by hand (no marker).
        let hand = dir.join(&ours.runs[1].dir);
        fs::create_dir_all(&hand).unwrap();
        fs::write(hand.join("metrics.jsonl"), "{}\n").unwrap();
        let err = check_run_folder(&ours, &dir, &ours.runs[1])
            .unwrap_err()
            .to_string();
        assert!(err.contains("is not from sweep s"), "{err}");
        assert_eq!(
            fs::read_to_string(hand.join("metrics.jsonl")).unwrap(),
            "{}\n"
        );
        assert!(root.join(RUN_MARKER).is_file());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_sweep_from_another_checkout_keeps_its_run_folders() {
        let dir = scratch("moved");
        let ours = manifest("a,b");
        let run = &ours.runs[0];
        prepare_run_folder(&ours, &dir, run).unwrap();
        // The sweep of manifest("a,b") with its script at `script`.
        let with_script = |script: &str| {
            let mut m = manifest("a,b");
            m.definition.script = script.into();
            m.id = m.definition.id();
            m
        };
        // The same sweep, its script now in another folder.
        let moved = with_script("/elsewhere/scripts/quick.rhai");
        assert!(ours.differences(&moved).is_empty());
        assert_eq!(
            check_run_folder(&moved, &dir, &moved.runs[0]).unwrap(),
            Recognised::Marker
        );
        // A marker from before portable ids: no script name, an id that
        // hashed a path this sweep cannot recompute.
        let legacy = dir.join(&ours.runs[1].dir);
        fs::create_dir_all(&legacy).unwrap();
        let old_marker = |settings: &str| {
            format!(
                r#"{{"sweep": "s", "sweep_id": "0dfdbe8a", "index": 1, "seed": 1, "settings": [{settings}]}}"#
            )
        };
        fs::write(legacy.join(RUN_MARKER), old_marker(r#""task=a""#)).unwrap();
        assert_eq!(
            check_run_folder(&moved, &dir, &moved.runs[1]).unwrap(),
            Recognised::LegacyMarker
        );
        // ... but only for this very run: other settings are another sweep's.
        fs::write(legacy.join(RUN_MARKER), old_marker(r#""task=b""#)).unwrap();
        let err = check_run_folder(&moved, &dir, &moved.runs[1])
            .unwrap_err()
            .to_string();
        assert!(err.contains("belongs to another sweep"), "{err}");
        // Another script of the same name elsewhere is the same sweep; a script
        // of another name is not.
        let renamed = with_script("/x/mini.rhai");
        assert_eq!(ours.differences(&renamed).len(), 1);
        let err = check_run_folder(&renamed, &dir, &renamed.runs[0])
            .unwrap_err()
            .to_string();
        assert!(err.contains("belongs to another sweep"), "{err}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn folder_state_reads_done_and_metrics() {
        let dir = scratch("state");
        assert_eq!(folder_state(&dir).unwrap(), FolderState::New);
        fs::write(
            dir.join("metrics.jsonl"),
            "{\"kind\":\"episode\",\"env_steps\":100}\n{\"kind\":\"x\"}\n",
        )
        .unwrap();
        assert_eq!(
            folder_state(&dir).unwrap(),
            FolderState::Partial {
                env_steps: Some(100)
            }
        );
        fs::write(dir.join("done.json"), "{\"env_steps\": 400}").unwrap();
        assert!(folder_state(&dir).unwrap().is_finished());
        assert_eq!(
            folder_state(&dir).unwrap().to_string(),
            "finished (400 env steps)"
        );
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_lock_is_exclusive() {
        let dir = scratch("lock");
        let held = SweepLock::take(&dir).unwrap();
        let err = SweepLock::take(&dir).unwrap_err().to_string();
        assert!(
            err.contains(&format!("pid {}", std::process::id())),
            "{err}"
        );
        drop(held);
        SweepLock::take(&dir).unwrap();
        let _ = fs::remove_dir_all(&dir);
    }
}

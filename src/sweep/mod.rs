//! Many runs of one script: `drive sweep`.
//!
//! A sweep is a grid of `--set` values times seeds ([`spec`]). Each run is
//! one `drive run` process with its own run folder,
//! `runs/<sweep>/<key=value,...>/seed-<n>`, and the sweep folder keeps a
//! manifest of the runs and their state ([`manifest`]). Before anything is
//! launched the settings are checked by running the script up to its run
//! folder: [`plan`] is given that check ([`SettingsProbe`]) by its caller,
//! since running a script is the runtime's, a layer above this one
//! (`runtime::probe`). Two executors start the processes: [`local`] (`-j N`
//! children of this binary) and [`slurm`] (one sbatch job array; Slurm's own
//! tools do the scheduling).
//!
//! A run is finished when its folder holds `done.json` (train::run writes
//! it when training completed, never after an interrupt). Rerunning a sweep
//! skips finished runs; the others resume from their last checkpoint, as
//! `drive run` on an existing run folder does. A sweep folder copied back
//! from `results/` (`tools/archive_runs.sh` keeps the finished runs with
//! their markers, not the manifest) is adopted the same way, so a sweep
//! continues on a machine that has none of its checkpoints. The sweep's id
//! holds the script's file name, not its folder, so that machine's checkout
//! may be anywhere.

pub mod local;
pub mod manifest;
pub mod slurm;
pub mod spec;

use anyhow::{bail, ensure, Context as _, Result};
use manifest::{
    check_run_folder, folder_state, prepare_run_folder, Manifest, ManifestRun, Recognised,
};
pub use spec::GridAxis;
use spec::{parse_seeds, Definition};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};

/// The grid points whose settings are probed (a huge grid checks its first ones).
const MAX_PROBES: usize = 64;

/// What `drive sweep SCRIPT ...` was asked for.
#[derive(Debug, Clone)]
pub struct Request {
    pub script: PathBuf,
    /// The sweep's name (default: the script's file stem).
    pub name: Option<String>,
    /// The folder sweeps go in (default `runs`).
    pub root: PathBuf,
    pub set: Vec<String>,
    /// The grid's axes (`--grid key=v1,v2,...` parsed by [`GridAxis::parse`]).
    pub grid: Vec<GridAxis>,
    /// `A..B` or `a,b,c`.
    pub seeds: String,
    pub device: String,
    /// The most the runs may read and write (`sweep()` passes its own
    /// permissions); `None`: each run gets `drive run`'s defaults.
    pub bound: Option<Bound>,
}

/// What the runs of a sweep may do at most, as the environment variable
/// that tells each run process so: a script's `sweep()` passes its own
/// permissions this way (the script layer names and writes the variable,
/// and each run reads it back; the sweep only hands it on).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bound {
    pub var: String,
    pub value: String,
}

/// Checks the settings of one run before anything is launched: runs the
/// script with the run's `--set` items and seed up to its run folder, and
/// fails on a key it never read or an error on the way. The runtime
/// implements it (`runtime::probe`); [`plan`] is given one.
pub trait SettingsProbe {
    /// Checks run `what` (its folder) of `script`; the error names it.
    fn check(&self, script: &Path, settings: &[String], seed: u64, what: &str) -> Result<()>;
}

/// A checked sweep: its folder (absolute) and manifest, not yet written
/// when `fresh`.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub fresh: bool,
    /// What the runs may do at most (see [`Request::bound`]); handed to
    /// each local run process.
    pub bound: Option<Bound>,
    /// What the planning adopted that a user should know (a moved script,
    /// legacy run markers); the executors print them first.
    pub notes: Vec<String>,
}

/// Checks a request and finds (or plans) its sweep folder, writing nothing:
/// the script exists, the grid and seeds are well formed, the keys are
/// known to the script, an existing sweep folder holds this same sweep and
/// every existing run folder belongs to it (`probe` runs the script).
pub fn plan(req: &Request, probe: &dyn SettingsProbe) -> Result<Sweep> {
    ensure!(
        req.script.is_file(),
        "script {}: no such file",
        req.script.display()
    );
    let script = req
        .script
        .canonicalize()
        .with_context(|| format!("script {}", req.script.display()))?;
    let name = match &req.name {
        Some(n) => n.clone(),
        None => script
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "sweep".into()),
    };
    ensure!(
        !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '-' | '+'))
            && name != "."
            && name != "..",
        "--name `{name}`: a sweep name must be letters, digits, `_`, `.`, `-` or `+`"
    );
    let grid = req.grid.clone();
    let def = Definition {
        script: script.display().to_string(),
        set: req.set.clone(),
        grid,
        seeds: parse_seeds(&req.seeds)?,
    };
    let runs = def.runs()?;
    let root = if req.root.is_absolute() {
        req.root.clone()
    } else {
        std::env::current_dir()?.join(&req.root)
    };
    let dir = root.join(&name);
    let planned = Manifest::new(&name, def, &runs, &req.device);
    let mut notes = Vec::new();
    let (manifest, fresh) = match Manifest::load(&dir)? {
        Some(mut existing) => {
            let diff = existing.differences(&planned);
            if !diff.is_empty() {
                bail!(
                    "sweep folder {} holds another sweep ({}); nothing was changed: give this one another --name, or rerun the same sweep",
                    dir.display(),
                    diff.join("; ")
                );
            }
            // Another device is allowed on a rerun, as on a resume.
            existing.device = req.device.clone();
            // The same script elsewhere (another checkout, another copy of
            // the binary): the runs go on with it, under the path-free id.
            if existing.definition.script != planned.definition.script {
                notes.push(format!(
                    "the script has moved since this sweep last ran ({} -> {}); its runs go on with the new one",
                    existing.definition.script, planned.definition.script
                ));
                existing.definition.script = planned.definition.script.clone();
            }
            (existing, false)
        }
        None => {
            // A folder restored from results/ (run folders with their
            // markers, no manifest) is adopted; anything else is refused.
            if dir.is_dir() && std::fs::read_dir(&dir)?.next().is_some() {
                if let Some(why) = manifest::stray_in_restored(&planned, &dir)? {
                    bail!(
                        "{} exists and is not a sweep folder (no {}): {why}; nothing was changed: give the sweep another --name",
                        dir.display(),
                        manifest::MANIFEST,
                    );
                }
            }
            (planned, true)
        }
    };
    let mut legacy = 0;
    for run in &manifest.runs {
        if check_run_folder(&manifest, &dir, run)? == Recognised::LegacyMarker {
            legacy += 1;
        }
    }
    if legacy > 0 {
        notes.push(format!(
            "{legacy} run folder{} recorded before sweep ids left out the script's folder; recognised by the sweep's name and each run's index, seed and settings",
            if legacy == 1 { " was" } else { "s were" }
        ));
    }
    // The first seed's run of each grid point, up to MAX_PROBES of them.
    let first_seed = manifest.definition.seeds[0];
    for run in manifest
        .runs
        .iter()
        .filter(|r| r.seed == first_seed)
        .take(MAX_PROBES)
    {
        probe.check(&script, &run.settings, run.seed, &run.dir)?;
    }
    Ok(Sweep {
        dir,
        manifest,
        fresh,
        bound: req.bound.clone(),
        notes,
    })
}

impl Sweep {
    /// Prints [`Sweep::notes`] (each executor does, before it starts).
    pub fn print_notes(&self) {
        for note in &self.notes {
            eprintln!("note: sweep {}: {note}", self.manifest.name);
        }
    }

    /// Writes the manifest and every run folder with its marker (kept when
    /// they exist).
    pub fn materialize(&mut self) -> Result<()> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        self.manifest.save(&self.dir)?;
        self.fresh = false;
        for run in &self.manifest.runs {
            prepare_run_folder(&self.manifest, &self.dir, run)?;
        }
        Ok(())
    }

    /// A run's folder.
    pub fn run_dir(&self, run: &ManifestRun) -> PathBuf {
        self.dir.join(&run.dir)
    }

    /// The indices of the runs not finished yet (by their folders).
    pub fn unfinished(&self) -> Result<Vec<usize>> {
        let mut out = Vec::new();
        for run in &self.manifest.runs {
            if !folder_state(&self.run_dir(run))?.is_finished() {
                out.push(run.index);
            }
        }
        Ok(out)
    }
}

/// The exit status as a shell reports it: the code, or 128 + the signal.
pub fn exit_code(status: ExitStatus) -> i32 {
    use std::os::unix::process::ExitStatusExt as _;
    status
        .code()
        .or_else(|| status.signal().map(|s| 128 + s))
        .unwrap_or(1)
}

/// The `drive run` process of one run: `exe run SCRIPT --run-dir DIR --seed
/// N --device D --threads T --set k=v...`.
pub fn run_command(
    exe: &Path,
    sweep_dir: &Path,
    m: &Manifest,
    run: &ManifestRun,
    threads: usize,
) -> Command {
    let mut c = Command::new(exe);
    c.args(run_args(sweep_dir, m, run, threads));
    c
}

pub fn run_args(sweep_dir: &Path, m: &Manifest, run: &ManifestRun, threads: usize) -> Vec<String> {
    let mut args = vec![
        "run".to_string(),
        m.definition.script.clone(),
        "--run-dir".into(),
        sweep_dir.join(&run.dir).display().to_string(),
        "--seed".into(),
        run.seed.to_string(),
        "--device".into(),
        m.device.clone(),
        "--threads".into(),
        threads.to_string(),
    ];
    for s in &run.settings {
        args.push("--set".into());
        args.push(s.clone());
    }
    args
}

/// A command line as a shell would take it (for logs and the sbatch script).
pub fn shell_line(exe: &Path, args: &[String]) -> String {
    std::iter::once(exe.display().to_string())
        .chain(args.iter().cloned())
        .map(|a| shell_quote(&a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `a` quoted for a POSIX shell when it needs it.
pub fn shell_quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=,+:@%".contains(c))
    {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// The last `eval_return` of a run folder's metrics, if any.
pub fn last_eval(root: &Path) -> Option<f64> {
    let records = crate::run::read_metrics(&root.join("metrics.jsonl")).ok()?;
    records
        .iter()
        .rev()
        .find(|r| r.get("kind").and_then(|k| k.as_str()) == Some("eval"))
        .and_then(|r| r.get("eval_return")?.as_f64())
}

/// `drive sweep status DIR`: every run with its folder's state, the last
/// executor's view and, for Slurm sweeps, what squeue/sacct say.
pub fn status(dir: &Path) -> Result<String> {
    let m = Manifest::open(dir)?;
    let slurm = if m.slurm.is_empty() {
        None
    } else {
        Some(slurm::query(&m))
    };
    let mut rows = vec![vec![
        "#".to_string(),
        "run".into(),
        "folder".into(),
        if slurm.is_some() {
            "slurm".into()
        } else {
            "last state".into()
        },
        "last eval".into(),
    ]];
    let mut finished = 0;
    for run in &m.runs {
        let root = dir.join(&run.dir);
        let state = folder_state(&root)?;
        if state.is_finished() {
            finished += 1;
        }
        let executor = match &slurm {
            Some(view) => view.describe(run.index),
            None => match run.exit {
                Some(code) => format!("{} (exit {code})", run.state.as_str()),
                None => run.state.as_str().to_string(),
            },
        };
        rows.push(vec![
            run.index.to_string(),
            run.dir.clone(),
            state.to_string(),
            executor,
            last_eval(&root).map_or("-".into(), |v| format!("{v:.1}")),
        ]);
    }
    let mut out = format!(
        "sweep {} ({}): {} run{}, {finished} finished\n",
        m.name,
        dir.display(),
        m.runs.len(),
        if m.runs.len() == 1 { "" } else { "s" }
    );
    if let Some(view) = &slurm {
        for note in &view.notes {
            out += &format!("note: {note}\n");
        }
    }
    out += &text_table(&rows);
    Ok(out)
}

/// Left-aligned columns, two spaces apart.
pub fn text_table(rows: &[Vec<String>]) -> String {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..cols)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for row in rows {
        let line: Vec<String> = row
            .iter()
            .enumerate()
            .map(|(c, s)| format!("{s:<w$}", w = widths[c]))
            .collect();
        out += line.join("  ").trim_end();
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_quoting() {
        assert_eq!(shell_quote("task=walker-walk"), "task=walker-walk");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }

    #[test]
    fn text_tables_align() {
        let t = text_table(&[
            vec!["a".into(), "bb".into()],
            vec!["ccc".into(), "d".into()],
        ]);
        assert_eq!(t, "a    bb\nccc  d\n");
    }
}

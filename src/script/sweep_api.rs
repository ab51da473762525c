//! Many runs from a script: `sweep(...)` runs a grid of `drive run`
//! processes through the same local executor as `drive sweep -j N`, and
//! `bootstrap_ci(...)` summarises their numbers. The figure scripts
//! (`scripts/fig4_ablations.rhai`, `scripts/fig5_entropy.rhai`) are built on them.
//!
//! ```rhai
//! let runs = sweep("scripts/mini.rhai", #{ dir: run_dir() + "/a",
//!     grid: #{ task: ["cartpole-balance"], behavior: ["drive", "dreamer"] },
//!     seeds: [0, 1], set: #{ steps: 20000 }, jobs: 2 });
//! for r in runs { print(`${r.dir}: ${r.point}`); }
//! let ci = bootstrap_ci([1.0, 2.0, 3.0], #{});   // #{mean, lo, hi}
//! ```

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use rhai::plugin::*;
use rhai::{Array, Dynamic, Map, FLOAT, INT};

use crate::sweep::local::{self, LocalOptions};
use crate::sweep::{self as sweeps, Bound, Request, SettingsProbe};

use super::args::{err, settings_from_map, ApiResult};
use super::permissions::{Permissions, PARENT_ENV};

/// Makes the settings probe of a `sweep()` from the most its runs may do.
pub type ProbeMaker = fn(Option<Permissions>) -> Box<dyn SettingsProbe>;

/// The runtime's probe maker: a probe runs the script, which only the
/// runtime (a layer above this one) can.
static PROBE: OnceLock<ProbeMaker> = OnceLock::new();

/// Installs the probe `sweep()` gives to `sweep::plan`; the runtime calls it
/// when it builds an engine (it is the same function every time).
pub fn install_probe(make: ProbeMaker) {
    PROBE.get_or_init(|| make);
}

/// A plain script value as the text of a `--set` value.
fn setting_text(v: &Dynamic, what: &str) -> ApiResult<String> {
    if v.is_string() || v.is_bool() || v.is_int() || v.is_float() || v.is_char() {
        Ok(v.to_string())
    } else {
        Err(err(format!(
            "sweep: {what} must be a number, bool or string, got {}",
            v.type_name()
        )))
    }
}

/// The options of `sweep(script, opts)`, checked by serde: a key of no
/// field is an error listing them. The grid, settings and seeds are read
/// value by value below (each error names its key).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct SweepOptions {
    /// The sweep's folder (required).
    dir: Option<String>,
    /// Key to array of values: one run per combination.
    grid: Option<Dynamic>,
    /// Seeds of each grid point (`[0]`).
    seeds: Option<Dynamic>,
    /// `--set` values of every run.
    set: Option<Dynamic>,
    /// Runs side by side (1).
    jobs: Option<Dynamic>,
    /// libtorch threads of each run.
    threads: Option<Dynamic>,
}

/// The options of `bootstrap_ci(values, opts)`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct BootstrapOptions {
    /// Bootstrap resamples (10000).
    resamples: INT,
    /// The resampling seed (0).
    seed: INT,
}

impl Default for BootstrapOptions {
    fn default() -> Self {
        BootstrapOptions {
            resamples: 10_000,
            seed: 0,
        }
    }
}

/// Turns a `sweep(...)` option map into the request `drive sweep` builds from its flags.
fn request(script: &str, opts: &Map) -> ApiResult<(Request, LocalOptions, Box<dyn SettingsProbe>)> {
    let o: SweepOptions = settings_from_map(opts, "sweep", &SweepOptions::default(), &[])?;
    let dir = o
        .dir
        .ok_or_else(|| err("sweep: `dir` (the sweep's folder, a string) is required"))?;
    let dir = PathBuf::from(dir);
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| err(format!("sweep: `dir` {} has no folder name", dir.display())))?;
    let root = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    let mut grid = Vec::new();
    if let Some(g) = opts.get("grid") {
        let g = g
            .clone()
            .try_cast::<Map>()
            .ok_or_else(|| err("sweep: `grid` must be a map of key to array of values"))?;
        for (k, values) in g {
            let values = values
                .try_cast::<Array>()
                .ok_or_else(|| err(format!("sweep: grid key `{k}` needs an array of values")))?;
            let texts = values
                .iter()
                .map(|v| setting_text(v, &format!("grid value of `{k}`")))
                .collect::<ApiResult<Vec<_>>>()?;
            // Values one by one: joined with commas, "x,y" would be two runs.
            let axis = sweeps::spec::GridAxis::new(&k, texts)
                .map_err(|e| err(format!("sweep: grid key `{k}`: {e:#}")))?;
            grid.push(axis);
        }
    }
    let mut set = Vec::new();
    if let Some(s) = opts.get("set") {
        let s = s
            .clone()
            .try_cast::<Map>()
            .ok_or_else(|| err("sweep: `set` must be a map of key to value"))?;
        for (k, v) in s {
            set.push(format!("{k}={}", setting_text(&v, &format!("`set.{k}`"))?));
        }
    }
    let seeds = match opts.get("seeds") {
        None => "0".to_string(),
        Some(s) => {
            let s = s
                .clone()
                .try_cast::<Array>()
                .ok_or_else(|| err("sweep: `seeds` must be an array of ints"))?;
            let seeds = s
                .iter()
                .map(|v| {
                    v.as_int()
                        .ok()
                        .filter(|i| *i >= 0)
                        .map(|i| i.to_string())
                        .ok_or_else(|| err("sweep: `seeds` must hold non-negative ints"))
                })
                .collect::<ApiResult<Vec<_>>>()?;
            seeds.join(",")
        }
    };
    let int = |k: &str| -> ApiResult<Option<usize>> {
        match opts.get(k) {
            None => Ok(None),
            Some(v) => v
                .as_int()
                .ok()
                .filter(|i| *i >= 1)
                .map(|i| Some(i as usize))
                .ok_or_else(|| err(format!("sweep: `{k}` must be a positive int"))),
        }
    };
    let local = LocalOptions::new(int("jobs")?.unwrap_or(1), int("threads")?);
    // The children, and the probe of their settings, may do at most what
    // this script may.
    let permissions = crate::script::permissions::in_force();
    let bound = match &permissions {
        None => None,
        Some(p) => Some(Bound {
            var: PARENT_ENV.into(),
            value: serde_json::to_string(p)
                .map_err(|e| err(format!("sweep: the script's permissions: {e}")))?,
        }),
    };
    let make_probe = PROBE.get().ok_or_else(|| {
        err("sweep: needs the drive runtime (its settings probe runs the script)")
    })?;
    let req = Request {
        script: PathBuf::from(script),
        name: Some(name),
        root,
        set,
        grid,
        seeds,
        device: crate::device::device_name(crate::device::default_device()),
        bound,
    };
    Ok((req, local, make_probe(permissions)))
}

#[export_module]
pub mod sweep_module {
    use super::*;

    /// Runs a sweep of `script` and waits for it: every point of `opts.grid` (a map of
    /// setting key to an array of values) times every seed of `opts.seeds` ([0]) is one
    /// `drive run` process with its own run folder under `opts.dir`, with the settings of
    /// `opts.set` (a map) too; `opts.jobs` (1) at a time with `opts.threads` libtorch threads
    /// each (the cores shared out). Exactly what `drive sweep` does: the same folders and
    /// manifest, so a rerun skips finished runs and resumes the others. Returns one map per
    /// run, `#{dir, seed, point, state}` (`point`: the run's grid values, as strings). An
    /// interrupted or failed run is an error naming it.
    #[rhai_fn(return_raw)]
    pub fn sweep(script: &str, opts: Map) -> ApiResult<Array> {
        let (req, local, probe) = request(script, &opts)?;
        crate::script::permissions::check_read("sweep", &req.script)?;
        // Made beneath the allowed folder now; the sweep keeps its path.
        crate::script::permissions::grant_write(
            "sweep",
            &req.root.join(req.name.as_deref().unwrap_or("")),
        )?
        .create_dir()?;
        let mut plan =
            sweeps::plan(&req, probe.as_ref()).map_err(|e| err(format!("sweep: {e:#}")))?;
        let code = local::run(&mut plan, local);
        // The script goes on after the sweep: signals are its own again.
        crate::interrupts::set_supervising(false);
        let code = code.map_err(|e| err(format!("sweep: {e:#}")))?;
        if code != 0 {
            return Err(err(format!(
                "sweep {}: not every run finished (exit {code}); see its manifest and each run's drive.log; run the script again to resume",
                plan.dir.display()
            )));
        }
        Ok(plan
            .manifest
            .runs
            .iter()
            .map(|run| {
                let mut point = Map::new();
                for item in &run.point {
                    if let Some((k, v)) = item.split_once('=') {
                        point.insert(k.into(), Dynamic::from(v.to_string()));
                    }
                }
                let mut m = Map::new();
                m.insert(
                    "dir".into(),
                    Dynamic::from(plan.run_dir(run).display().to_string()),
                );
                m.insert("seed".into(), Dynamic::from_int(run.seed as INT));
                m.insert("point".into(), Dynamic::from_map(point));
                m.insert(
                    "state".into(),
                    Dynamic::from(run.state.as_str().to_string()),
                );
                Dynamic::from_map(m)
            })
            .collect())
    }

    /// The folder of the script file this call is written in (`"."` for the REPL), so that a
    /// script can name the scripts beside it: `sweep(script_dir() + "/mini.rhai", ...)`.
    pub fn script_dir(context: NativeCallContext) -> String {
        context
            .call_source()
            .map(Path::new)
            .filter(|p| p.is_file())
            .and_then(|p| p.parent())
            .map(|d| {
                if d.as_os_str().is_empty() {
                    ".".to_string()
                } else {
                    d.display().to_string()
                }
            })
            .unwrap_or_else(|| ".".to_string())
    }

    /// The mean of `values` (numbers) with its 95% percentile-bootstrap confidence interval:
    /// `#{mean, lo, hi}` from `opts.resamples` (10000) resamples drawn from `opts.seed` (0),
    /// the statistics `drive report` uses.
    #[rhai_fn(return_raw)]
    pub fn bootstrap_ci(values: Array, opts: Map) -> ApiResult<Map> {
        let o: BootstrapOptions =
            settings_from_map(&opts, "bootstrap_ci", &BootstrapOptions::default(), &[])?;
        let xs = values
            .iter()
            .map(|v| {
                v.as_float()
                    .or_else(|_| v.as_int().map(|i| i as FLOAT))
                    .map_err(|_| {
                        err(format!(
                            "bootstrap_ci: values must be numbers, got {}",
                            v.type_name()
                        ))
                    })
            })
            .collect::<ApiResult<Vec<f64>>>()?;
        for (key, v) in [("resamples", o.resamples), ("seed", o.seed)] {
            if v < 0 {
                return Err(err(format!(
                    "bootstrap_ci: `{key}` must be a non-negative int, got {v}"
                )));
            }
        }
        let (resamples, seed) = (o.resamples, o.seed);
        let e = crate::report::stats::bootstrap(
            &xs,
            crate::report::stats::mean,
            resamples as usize,
            seed as u64,
        )
        .map_err(|e| err(format!("bootstrap_ci: {e:#}")))?;
        let mut m = Map::new();
        m.insert("mean".into(), Dynamic::from_float(e.value));
        m.insert("lo".into(), Dynamic::from_float(e.ci.lo));
        m.insert("hi".into(), Dynamic::from_float(e.ci.hi));
        Ok(m)
    }
}

/// Registers `sweep`, `bootstrap_ci` and `script_dir`.
pub fn register(engine: &mut rhai::Engine) {
    engine.register_global_module(rhai::exported_module!(sweep_module).into());
}

//! `drive report DIR...`: what a paper needs from many runs' metrics.jsonl.
//!
//! - `curves.png` (every task) and `curves-<task>.png`: the eval return
//!   against env steps, the mean over seeds with a 95% bootstrap CI band,
//!   one curve per method;
//! - `report.md` and `table.csv`: a Table-1-style table, per task and
//!   method the mean eval return over seeds with its 95% bootstrap CI, at
//!   `--at STEP` or each run's last eval;
//! - `aggregates.csv` (and rows of the table): the mean, median and IQM over
//!   tasks with stratified-bootstrap CIs ([`stats`]).
//!
//! A method is a sweep (several DIRs side by side), or the values of a grid
//! key within one (`--by agent.branching`), or both.

pub mod curves;
pub mod stats;

use anyhow::{bail, ensure, Context as _, Result};
use serde_json::Value;
use stats::{aggregate_iqm, aggregate_mean, aggregate_median, Aggregate, Estimate};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What `drive report` was asked for.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    pub dirs: Vec<PathBuf>,
    /// The env step of the table (default: each run's last eval).
    pub at: Option<u64>,
    /// A settings key whose values name methods within a sweep.
    pub by: Option<String>,
    /// The settings key naming the task.
    pub task_key: String,
    /// The eval records' metric.
    pub metric: String,
    pub resamples: usize,
    pub seed: u64,
    /// The output folder (default `<first dir>/report`).
    pub out: Option<PathBuf>,
}

/// What a report wrote.
#[derive(Debug, Clone)]
pub struct ReportOutput {
    pub dir: PathBuf,
    pub markdown: String,
    pub files: Vec<PathBuf>,
}

/// One run's data.
#[derive(Debug, Clone)]
pub struct RunData {
    pub path: PathBuf,
    pub task: String,
    pub method: String,
    pub seed: Option<u64>,
    pub finished: bool,
    /// `(env_steps, metric)` of its eval records.
    pub curve: Vec<(u64, f64)>,
}

/// `settings[key]` for a dotted key (`agent.branching` looks in the
/// `agent` map), as text.
fn setting_text(settings: &Value, key: &str) -> Option<String> {
    let v = settings.get(key).or_else(|| {
        let (head, rest) = key.split_once('.')?;
        settings.get(head)?.get(rest)
    })?;
    Some(match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    })
}

/// Run folders under `dir`: the manifest's runs for a sweep folder, else
/// every folder below holding `config.json` and `metrics.jsonl`.
fn run_folders(dir: &Path) -> Result<Vec<PathBuf>> {
    if let Some(listing) = crate::run::listing::SweepListing::load(dir)? {
        return Ok(listing
            .run_dirs(dir)
            .into_iter()
            .filter(|p| p.join("metrics.jsonl").is_file())
            .collect());
    }
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        if d.join("config.json").is_file() && d.join("metrics.jsonl").is_file() {
            found.push(d);
            continue;
        }
        let entries = std::fs::read_dir(&d).with_context(|| format!("reading {}", d.display()))?;
        for e in entries {
            let e = e?;
            let name = e.file_name();
            if e.file_type()?.is_dir() && name != "report" && name != "checkpoints" {
                stack.push(e.path());
            }
        }
    }
    found.sort();
    Ok(found)
}

/// A folder of runs and the method it stands for.
struct Source {
    label: String,
    dir: PathBuf,
}

/// `DIR` (its folder name is the method) or `LABEL=DIR` (folders with one
/// label are one method, e.g. a Table-1 column made of several sweeps).
fn sources(dirs: &[PathBuf]) -> Result<Vec<Source>> {
    let mut out: Vec<(Option<String>, PathBuf)> = Vec::new();
    for d in dirs {
        let text = d.to_string_lossy();
        let labelled = match text.split_once('=') {
            Some((label, dir)) if !d.exists() && !label.is_empty() && !label.contains('/') => {
                Some((label.to_string(), PathBuf::from(dir)))
            }
            _ => None,
        };
        out.push(match labelled {
            Some((label, dir)) => (Some(label), dir),
            None => (None, d.clone()),
        });
    }
    let name = |d: &Path| {
        d.canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| d.display().to_string())
    };
    let names: Vec<String> = out.iter().map(|(_, d)| name(d)).collect();
    let mut seen = std::collections::BTreeSet::new();
    let mut sources = Vec::new();
    for ((label, dir), n) in out.into_iter().zip(&names) {
        ensure!(dir.is_dir(), "{}: no such folder", dir.display());
        ensure!(
            seen.insert(dir.canonicalize()?),
            "{} is given twice",
            dir.display()
        );
        // Two unlabelled folders of one name (runs/a/x, runs/b/x) go by their paths.
        let label = label.unwrap_or_else(|| {
            if names.iter().filter(|m| *m == n).count() > 1 {
                dir.display().to_string()
            } else {
                n.clone()
            }
        });
        sources.push(Source { label, dir });
    }
    Ok(sources)
}

/// Reads every run under `opts.dirs`, each labelled with its task and method.
pub fn load_runs(opts: &ReportOptions) -> Result<Vec<RunData>> {
    ensure!(
        !opts.dirs.is_empty(),
        "drive report: give at least one folder"
    );
    let sources = sources(&opts.dirs)?;
    let several = sources
        .iter()
        .map(|s| &s.label)
        .collect::<std::collections::BTreeSet<_>>()
        .len()
        > 1;
    let mut runs = Vec::new();
    for Source { label, dir } in &sources {
        let folders = run_folders(dir)?;
        ensure!(
            !folders.is_empty(),
            "{} holds no run folders (folders with config.json and metrics.jsonl)",
            dir.display()
        );
        for path in folders {
            let config_path = path.join("config.json");
            let config: Value = serde_json::from_slice(
                &std::fs::read(&config_path)
                    .with_context(|| format!("reading {}", config_path.display()))?,
            )
            .with_context(|| format!("parsing {}", config_path.display()))?;
            let settings = config.get("settings").cloned().unwrap_or(Value::Null);
            let task = setting_text(&settings, &opts.task_key).with_context(|| {
                format!(
                    "{}: no setting `{}` to name the task (--task-key)",
                    config_path.display(),
                    opts.task_key
                )
            })?;
            let mut method = if several || opts.by.is_none() {
                label.clone()
            } else {
                String::new()
            };
            if let Some(by) = &opts.by {
                let v = setting_text(&settings, by).with_context(|| {
                    format!("{}: no setting `{by}` (--by)", config_path.display())
                })?;
                if !method.is_empty() {
                    method.push(' ');
                }
                method += &format!("{by}={v}");
            }
            let records = crate::run::read_metrics(&path.join("metrics.jsonl"))?;
            let curve = records
                .iter()
                .filter(|r| r.get("kind").and_then(Value::as_str) == Some("eval"))
                .filter_map(|r| {
                    Some((
                        r.get("env_steps")?.as_u64()?,
                        r.get(&opts.metric)?.as_f64()?,
                    ))
                })
                .collect();
            runs.push(RunData {
                finished: crate::run::read_done(&path)?.is_some(),
                seed: settings.get("seed").and_then(Value::as_u64),
                path,
                task,
                method,
                curve,
            });
        }
    }
    Ok(runs)
}

/// The value a run contributes to the table: at `at`, or its last eval.
fn score(run: &RunData, at: Option<u64>) -> Option<f64> {
    match at {
        Some(step) => run.curve.iter().find(|(s, _)| *s == step).map(|p| p.1),
        None => run.curve.last().map(|p| p.1),
    }
}

/// Items in first-seen order.
fn ordered<'a>(items: impl Iterator<Item = &'a String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for i in items {
        if !out.contains(i) {
            out.push(i.clone());
        }
    }
    out
}

fn fmt_estimate(e: &Estimate) -> String {
    format!("{:.1} [{:.1}, {:.1}]", e.value, e.ci.lo, e.ci.hi)
}

/// Builds the report of `opts` and writes its files.
pub fn run(opts: &ReportOptions) -> Result<ReportOutput> {
    let runs = load_runs(opts)?;
    let out_dir = match &opts.out {
        Some(d) => d.clone(),
        None => sources(&opts.dirs)?[0].dir.join("report"),
    };
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut tasks = ordered(runs.iter().map(|r| &r.task));
    tasks.sort();
    let methods = ordered(runs.iter().map(|r| &r.method));
    let metric = &opts.metric;
    let where_ = match opts.at {
        Some(s) => format!("at {s} env steps"),
        None => "at each run's last eval".to_string(),
    };

    // Per task and method: the scores of its runs, and their estimate.
    let mut cells: BTreeMap<(String, String), (Vec<f64>, Option<Estimate>)> = BTreeMap::new();
    let mut seed = opts.seed;
    for task in &tasks {
        for method in &methods {
            let scores: Vec<f64> = runs
                .iter()
                .filter(|r| &r.task == task && &r.method == method)
                .filter_map(|r| score(r, opts.at))
                .collect();
            seed = seed.wrapping_add(1);
            let est = if scores.is_empty() {
                None
            } else {
                Some(stats::bootstrap(
                    &scores,
                    stats::mean,
                    opts.resamples,
                    seed,
                )?)
            };
            cells.insert((task.clone(), method.clone()), (scores, est));
        }
    }
    if cells.values().all(|(s, _)| s.is_empty()) {
        bail!(
            "no run has an eval record with `{metric}` {where_} (runs: {})",
            runs.len()
        );
    }

    // Aggregates over the tasks each method has scores for.
    let aggregates: [(&str, Aggregate); 3] = [
        ("mean", aggregate_mean),
        ("median", aggregate_median),
        ("IQM", aggregate_iqm),
    ];
    let mut agg_rows: Vec<(String, String, usize, usize, Estimate)> = Vec::new();
    for method in &methods {
        let scores: Vec<Vec<f64>> = tasks
            .iter()
            .map(|t| cells[&(t.clone(), method.clone())].0.clone())
            .filter(|s| !s.is_empty())
            .collect();
        if scores.is_empty() {
            continue;
        }
        let n_runs = scores.iter().map(Vec::len).sum();
        for (name, f) in aggregates {
            seed = seed.wrapping_add(1);
            let e = stats::stratified_bootstrap(&scores, f, opts.resamples, seed)?;
            agg_rows.push((method.clone(), name.to_string(), scores.len(), n_runs, e));
        }
    }

    // Markdown.
    let mut md = String::new();
    writeln!(
        md,
        "# drive report: {}",
        opts.dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    writeln!(md)?;
    let counts: Vec<usize> = cells
        .values()
        .map(|(s, _)| s.len())
        .filter(|&n| n > 0)
        .collect();
    let same_n = counts.windows(2).all(|w| w[0] == w[1]);
    writeln!(
        md,
        "`{metric}` {where_}: mean over runs (seeds) [95% bootstrap CI]{}.",
        if same_n && !counts.is_empty() {
            format!(
                ", {} run{} per cell",
                counts[0],
                if counts[0] == 1 { "" } else { "s" }
            )
        } else {
            ", (n) runs per cell".to_string()
        }
    )?;
    writeln!(md)?;
    writeln!(md, "| task | {} |", methods.join(" | "))?;
    writeln!(md, "|---|{}", "---|".repeat(methods.len()))?;
    for task in &tasks {
        let row: Vec<String> = methods
            .iter()
            .map(|m| match &cells[&(task.clone(), m.clone())] {
                (_, None) => "-".to_string(),
                (s, Some(e)) if same_n => {
                    let _ = s;
                    fmt_estimate(e)
                }
                (s, Some(e)) => format!("{} ({})", fmt_estimate(e), s.len()),
            })
            .collect();
        writeln!(md, "| {task} | {} |", row.join(" | "))?;
    }
    for (name, _) in aggregates {
        let row: Vec<String> = methods
            .iter()
            .map(|m| {
                agg_rows
                    .iter()
                    .find(|r| &r.0 == m && r.1 == name)
                    .map_or("-".into(), |r| fmt_estimate(&r.4))
            })
            .collect();
        writeln!(md, "| **task {name}** | {} |", row.join(" | "))?;
    }
    writeln!(md)?;
    writeln!(
        md,
        "Over tasks (rliable): mean and median of the per-task means, IQM of all runs' scores; 95% stratified-bootstrap CIs ({} resamples, runs resampled within each task).",
        opts.resamples
    )?;
    let task_sets: Vec<usize> = methods
        .iter()
        .map(|m| {
            tasks
                .iter()
                .filter(|t| !cells[&((*t).clone(), m.clone())].0.is_empty())
                .count()
        })
        .collect();
    if task_sets.windows(2).any(|w| w[0] != w[1]) {
        writeln!(md, "Note: the methods cover different numbers of tasks ({task_sets:?}); their aggregates are not comparable.")?;
    }
    let unfinished: Vec<&RunData> = runs.iter().filter(|r| !r.finished).collect();
    if !unfinished.is_empty() {
        writeln!(md)?;
        writeln!(
            md,
            "Not finished ({} of {} runs; their latest evals are used):",
            unfinished.len(),
            runs.len()
        )?;
        for r in unfinished {
            writeln!(md, "- {}", r.path.display())?;
        }
    }

    // CSV.
    let mut table = String::from("task,method,n,mean,ci_lo,ci_hi\n");
    for ((task, method), (s, e)) in &cells {
        if let Some(e) = e {
            writeln!(
                table,
                "{},{},{},{},{},{}",
                csv(task),
                csv(method),
                s.len(),
                e.value,
                e.ci.lo,
                e.ci.hi
            )?;
        }
    }
    let mut agg = String::from("method,aggregate,tasks,runs,value,ci_lo,ci_hi\n");
    for (method, name, n_tasks, n_runs, e) in &agg_rows {
        writeln!(
            agg,
            "{},{name},{n_tasks},{n_runs},{},{},{}",
            csv(method),
            e.value,
            e.ci.lo,
            e.ci.hi
        )?;
    }

    let mut files = Vec::new();
    for (name, text) in [
        ("report.md", &md),
        ("table.csv", &table),
        ("aggregates.csv", &agg),
    ] {
        let path = out_dir.join(name);
        crate::durable::write(&path, text.as_bytes(), crate::durable::Publish::Replace)?;
        files.push(path);
    }
    let curve_resamples = opts.resamples.min(2000);
    let panels: Vec<curves::TaskCurves> = tasks
        .iter()
        .map(|task| curves::task_curves(&runs, task, &methods, curve_resamples, opts.seed))
        .collect::<Result<_>>()?;
    let all = out_dir.join("curves.png");
    curves::plot_curves(&all, &panels, metric, &methods)?;
    files.push(all);
    for p in &panels {
        let path = out_dir.join(format!("curves-{}.png", file_safe(&p.task)));
        curves::plot_curves(&path, std::slice::from_ref(p), metric, &methods)?;
        files.push(path);
    }
    Ok(ReportOutput {
        dir: out_dir,
        markdown: md,
        files,
    })
}

/// A CSV field, quoted when it needs it.
fn csv(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dotted_settings_reach_nested_maps() {
        let s =
            serde_json::json!({ "task": "walker-walk", "agent": { "branching": false }, "a.b": 3 });
        assert_eq!(setting_text(&s, "task").unwrap(), "walker-walk");
        assert_eq!(setting_text(&s, "agent.branching").unwrap(), "false");
        assert_eq!(setting_text(&s, "a.b").unwrap(), "3");
        assert!(setting_text(&s, "agent.horizon").is_none());
    }

    #[test]
    fn scores_at_a_step_or_the_last() {
        let r = RunData {
            path: PathBuf::new(),
            task: "t".into(),
            method: "m".into(),
            seed: None,
            finished: true,
            curve: vec![(100, 1.0), (200, 2.0)],
        };
        assert_eq!(score(&r, None), Some(2.0));
        assert_eq!(score(&r, Some(100)), Some(1.0));
        assert_eq!(score(&r, Some(150)), None);
        assert_eq!(csv("a,b"), "\"a,b\"");
    }
}

//! Shared helpers of the `train_*` tests: run a script file through the real
//! runtime with `--set` values, a seed and a run folder, as `drive run` does.

#![allow(dead_code)]

use drive::runtime::{Limits, Output, Runtime, RuntimeOptions};
use drive::settings::Settings;
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// The repository root (for `scripts/` and `tests/scripts/`).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch folder for one test.
pub fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-train-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `script` with `settings` (`key=value`), CPU, seed 0, run folder
/// `run_dir`; returns the script's value and what it printed, or the error report.
pub fn run_script(
    script: &Path,
    settings: &[&str],
    run_dir: &Path,
) -> Result<(rhai::Dynamic, String), String> {
    // libtorch's generator is process-wide and every sampling step reseeds it:
    // two runs on parallel test threads would draw from each other's stream.
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    drive::device::set_default_device(tch::Device::Cpu);
    tch::set_num_threads(2);
    let out = Rc::new(RefCell::new(String::new()));
    let rt = Runtime::new(RuntimeOptions {
        limits: Limits::default(),
        settings: Settings::parse(settings).map_err(|e| e.to_string())?,
        seed: 0,
        run_dir: Some(run_dir.to_path_buf()),
        script_stem: Some("test".into()),
        output: Output::Capture(out.clone()),
        // The stdlib sources themselves (the binary embeds the same files).
        stdlib_dir: Some(repo().join("stdlib")),
        permissions: None,
    });
    let result = rt
        .run_file(script)
        .map_err(|e| format!("{e}\n--- output:\n{}", out.borrow()))?;
    let printed = out.borrow().clone();
    Ok((result, printed))
}

/// The records of a run folder's metrics.jsonl.
pub fn metrics(run_dir: &Path) -> Vec<serde_json::Map<String, serde_json::Value>> {
    drive::run::read_metrics(&run_dir.join("metrics.jsonl")).unwrap()
}

/// The records of `kind` `k` (e.g. "train", "eval") of a metrics file.
pub fn kind<'a>(
    records: &'a [serde_json::Map<String, serde_json::Value>],
    k: &str,
) -> Vec<&'a serde_json::Map<String, serde_json::Value>> {
    records.iter().filter(|r| r["kind"] == k).collect()
}

/// The records without the keys that measure time or memory (those differ
/// between two runs of the same settings; everything else must not).
pub fn reproducible(
    records: &[serde_json::Map<String, serde_json::Value>],
) -> Vec<serde_json::Map<String, serde_json::Value>> {
    const TIMING: &[&str] = &[
        "wall_s", "spi", "env_sps", "update_s", "rss_mib", "peak_mib", "eval_s",
    ];
    records
        .iter()
        .map(|r| {
            r.iter()
                .filter(|(k, _)| !TIMING.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect()
        })
        .collect()
}

/// `--set` values for a tiny proprio run of the real loop: a few hundred
/// env steps of cartpole-balance with small networks and a fast schedule.
pub const TINY: &[&str] = &[
    "task=cartpole-balance",
    "pixels=false",
    "steps=400",
    "episode_steps=100",
    "prefill=100",
    "pretrain=5",
    "train_every=100",
    "train_steps=3",
    "batch=4",
    "length=8",
    "eval_every=200",
    "eval_episodes=1",
    "checkpoint_every=200",
    "dist_states=4",
    "quiet=true",
    "wm.stoch=4",
    "wm.belief=8",
    "wm.hidden=8",
    "wm.units=16",
    "wm.layers=1",
    "agent.horizon=3",
    "agent.units=16",
    "agent.layers=1",
];

/// `TINY` plus `extra` (later keys replace earlier ones).
pub fn tiny_with(extra: &[&str]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for item in TINY.iter().chain(extra) {
        let key = item.split('=').next().unwrap();
        out.retain(|o| o.split('=').next().unwrap() != key);
        out.push(item.to_string());
    }
    out
}

/// `run_script` with owned settings.
pub fn run_with(
    script: &Path,
    settings: &[String],
    run_dir: &Path,
) -> Result<(rhai::Dynamic, String), String> {
    let refs: Vec<&str> = settings.iter().map(String::as_str).collect();
    run_script(script, &refs, run_dir)
}

/// Copies folder `from` (recursively) to `to`: a run folder to doctor.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

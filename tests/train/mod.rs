//! Shared helpers of the `train_*` tests: run a script file through the real
//! runtime with `--set` values, a seed and a run folder, as `drive run` does.

#![allow(dead_code)]

use drive::runtime::{Limits, Output, Runtime, RuntimeOptions};
use drive::script::context::Settings;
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
pub fn run_script(script: &Path, settings: &[&str], run_dir: &Path) -> Result<(rhai::Dynamic, String), String> {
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
        ..Default::default()
    });
    let result = rt.run_file(script).map_err(|e| format!("{e}\n--- output:\n{}", out.borrow()))?;
    let printed = out.borrow().clone();
    Ok((result, printed))
}

/// The records of a run folder's metrics.jsonl.
pub fn metrics(run_dir: &Path) -> Vec<serde_json::Map<String, serde_json::Value>> {
    drive::run::read_metrics(&run_dir.join("metrics.jsonl")).unwrap()
}

/// The records without the keys that measure time or memory (those differ
/// between two runs of the same settings; everything else must not).
pub fn reproducible(records: &[serde_json::Map<String, serde_json::Value>]) -> Vec<serde_json::Map<String, serde_json::Value>> {
    const TIMING: &[&str] = &["wall_s", "spi", "env_sps", "update_s", "rss_mib", "peak_mib", "eval_s"];
    records
        .iter()
        .map(|r| r.iter().filter(|(k, _)| !TIMING.contains(&k.as_str())).map(|(k, v)| (k.clone(), v.clone())).collect())
        .collect()
}

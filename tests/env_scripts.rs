//! Runs the environment script fixtures `tests/scripts/env/*.rhai`, one
//! test each, on the real runtime (until the shared fixture harness runs
//! them too). Every file in the folder must be listed here.

use std::path::{Path, PathBuf};

use drive::runtime::{Runtime, RuntimeOptions};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/env")
}

fn run(file: &str) {
    let path = dir().join(file);
    let run_dir = std::env::temp_dir().join(format!(
        "drive-env-scripts-{}-{}",
        std::process::id(),
        file.trim_end_matches(".rhai")
    ));
    let rt = Runtime::new(RuntimeOptions {
        run_dir: Some(run_dir.clone()),
        seed: 1,
        ..Default::default()
    });
    if let Err(e) = rt.run_file(&path) {
        panic!("{}\n{e}", path.display());
    }
    let _ = std::fs::remove_dir_all(&run_dir);
}

const FILES: &[&str] = &[
    "all_tasks.rhai",
    "options.rhai",
    "bad_input.rhai",
    "vector.rhai",
    "bandit.rhai",
];

#[test]
fn every_fixture_is_listed() {
    let mut found: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".rhai"))
        .collect();
    found.sort();
    let mut listed: Vec<String> = FILES.iter().map(|s| s.to_string()).collect();
    listed.sort();
    assert_eq!(found, listed, "tests/scripts/env and FILES differ");
}

#[test]
fn all_tasks() {
    run("all_tasks.rhai");
}

#[test]
fn options() {
    run("options.rhai");
}

#[test]
fn bad_input() {
    run("bad_input.rhai");
}

#[test]
fn vector() {
    run("vector.rhai");
}

#[test]
fn bandit() {
    run("bandit.rhai");
}

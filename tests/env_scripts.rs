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

/// Every environment function scripts can call has a `///` doc comment
/// (`drive doc` is built from them), and the contract's names exist.
#[test]
fn every_env_function_is_documented() {
    let mut engine = rhai::Engine::new_raw();
    drive::script::env_api::register(&mut engine);
    let fns = drive::script::docs::functions(&engine);
    assert!(fns.len() > 30, "only {} functions registered", fns.len());
    for f in &fns {
        assert!(
            f.doc_comments
                .iter()
                .any(|c| !c.trim_start_matches('/').trim().is_empty()),
            "{} has no doc comment",
            f.signature
        );
    }
    let names: Vec<&str> = fns.iter().map(|f| f.name.as_str()).collect();
    for want in [
        "env",
        "reset",
        "step",
        "obs_map",
        "get$action_dim",
        "get$obs_shape",
        "get$obs_spec",
        "render",
        "save_frame",
        "get$name",
        "tasks",
        "envs",
        "bandit",
        "pull",
        "get$arms",
        "true_means",
        "true_stds",
        "adjusted_regret",
    ] {
        assert!(names.contains(&want), "{want} is not registered");
    }
}

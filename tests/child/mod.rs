//! Shared helpers of the tests that run the `drive` binary as a child
//! process (`cli`, `repl`, `sweep`, `slurm`): the command with a clean
//! environment, its output as text, scratch folders, signals, and the
//! `drive run` arguments of one sweep run.

#![allow(dead_code)]

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `drive` binary under test: this build's, or `DRIVE_TEST_BIN` (an
/// older commit's build, to see a test fail there).
pub fn drive_bin() -> PathBuf {
    std::env::var_os("DRIVE_TEST_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_drive")))
}

/// The `drive` binary as a command run in `dir`, without the caller's
/// `RUST_LOG` and `DRIVE_STDLIB` (they change what a test sees).
pub fn drive_command(dir: &Path) -> Command {
    let mut cmd = Command::new(drive_bin());
    cmd.current_dir(dir)
        .env_remove("RUST_LOG")
        .env_remove("DRIVE_STDLIB");
    cmd
}

/// Runs `drive ARGS` in `dir` to completion.
pub fn drive_in<S: AsRef<OsStr>>(dir: &Path, args: &[S]) -> Output {
    drive_command(dir)
        .args(args)
        .output()
        .expect("run the drive binary")
}

/// Runs `drive ARGS` at the repository root to completion.
pub fn drive<S: AsRef<OsStr>>(args: &[S]) -> Output {
    drive_in(&repo(), args)
}

/// Bytes of a child's output as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A fresh scratch folder for one test, named by the test file's `prefix`.
pub fn scratch(prefix: &str, tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-{prefix}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Sends `signal` (`-INT`, `-TERM`, ...) to `child` with kill(1).
pub fn send_signal(child: &Child, signal: &str) {
    let sent = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success(), "kill {signal} {}", child.id());
}

/// Waits for `child` and reads the rest of its stdout (from `stdout`, the
/// reader its first lines came through) and all of its stderr: (exit code,
/// stdout, stderr).
pub fn finish(child: &mut Child, stdout: &mut impl Read) -> (Option<i32>, String, String) {
    let status = child.wait().unwrap();
    let mut rest = String::new();
    stdout.read_to_string(&mut rest).unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    (status.code(), rest, stderr)
}

/// The `drive run` arguments of one run of a sweep manifest (`run`: its
/// entry, with `seed` and `settings`) into `out`, one thread, CPU: the
/// uninterrupted reference a sweep's run must equal; `extra` are more
/// `--set` values.
pub fn run_args(script: &str, run: &serde_json::Value, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args = vec![
        "run".to_string(),
        script.to_string(),
        "--device".into(),
        "cpu".into(),
        "--threads".into(),
        "1".into(),
        "--seed".into(),
        run["seed"].to_string(),
        "--run-dir".into(),
        out.display().to_string(),
    ];
    let settings = run["settings"].as_array().unwrap().iter();
    for s in settings.map(|s| s.as_str().unwrap().to_string()) {
        args.push("--set".into());
        args.push(s);
    }
    for e in extra {
        args.push("--set".into());
        args.push(e.to_string());
    }
    args
}

//! `drive sweep` with the local executor and `drive report`, end to end
//! through the binary: a grid of tiny runs of the real training loop, a
//! rerun that skips them, Ctrl-C that saves every run and a rerun that
//! resumes them to the same metrics as uninterrupted runs, the report's
//! tables and curves, and the clear errors that change nothing.

mod child;
mod train;

use child::text;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use train::{metrics, repo, reproducible, TINY};

fn drive(dir: &Path, args: &[String]) -> Output {
    child::drive_in(dir, args)
}

fn scratch(tag: &str) -> PathBuf {
    child::scratch("sweep", tag)
}

fn quick() -> String {
    repo().join("scripts/quick.rhai").display().to_string()
}

/// `sweep quick.rhai --device cpu` with TINY's settings and `extra`
/// arguments; a key that `extra` sets or grids replaces TINY's.
fn sweep_args(extra: &[&str]) -> Vec<String> {
    let mut args = vec![
        "sweep".to_string(),
        quick(),
        "--device".into(),
        "cpu".into(),
    ];
    let given: Vec<&str> = extra
        .windows(2)
        .filter(|w| w[0] == "--set" || w[0] == "--grid")
        .map(|w| w[1].split('=').next().unwrap())
        .collect();
    for s in TINY
        .iter()
        .filter(|s| !given.contains(&s.split('=').next().unwrap()))
    {
        args.push("--set".into());
        args.push(s.to_string());
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// The stdout of a command that must have succeeded (exit 0); its stdout
/// and stderr are the failure message.
fn succeeded(out: &Output) -> String {
    let stdout = text(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}\n{}",
        text(&out.stderr)
    );
    stdout
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("sweep.json")).unwrap()).unwrap()
}

/// `drive run` of one run's settings into `out`, uninterrupted: the reference.
fn reference_run(cwd: &Path, run: &serde_json::Value, out: &Path, extra: &[&str]) {
    let args = child::run_args(&quick(), run, out, extra);
    let o = drive(cwd, &args);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

#[test]
fn a_local_sweep_runs_skips_and_reports() {
    let dir = scratch("local");
    // This test's sweep (2 tasks x 2 branching values x 2 seeds), with `extra`.
    let grid_sweep = |extra: &[&str]| {
        let grid = [
            "--name",
            "grid",
            "--grid",
            "task=cartpole-balance,pendulum-swingup",
            "--grid",
            "agent.branching=true,false",
            "--seeds",
            "0..2",
        ];
        sweep_args(&[&grid[..], extra].concat())
    };
    let out = drive(&dir, &grid_sweep(&["-j", "2", "--threads", "1"]));
    let stdout = succeeded(&out);
    assert!(
        stdout.contains("8 runs, 0 finished, 8 to run (2 at a time, 1 thread each)"),
        "{stdout}"
    );
    let sweep = dir.join("runs/grid");
    let m = manifest(&sweep);
    let runs = m["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 8);
    assert_eq!(
        runs[0]["dir"],
        "task=cartpole-balance,agent.branching=true/seed-0"
    );
    assert_eq!(
        runs[7]["dir"],
        "task=pendulum-swingup,agent.branching=false/seed-1"
    );
    for run in runs {
        assert_eq!(run["state"], "finished", "{run}");
        assert_eq!(run["exit"], 0);
        let root = sweep.join(run["dir"].as_str().unwrap());
        assert!(root.join("done.json").is_file(), "{}", root.display());
        assert!(root.join("drive.log").is_file());
        // The grid point and the seed reached the run.
        let config: serde_json::Value =
            serde_json::from_slice(&std::fs::read(root.join("config.json")).unwrap()).unwrap();
        let point = run["point"].as_array().unwrap();
        assert_eq!(
            point[0],
            format!("task={}", config["settings"]["task"].as_str().unwrap())
        );
        assert_eq!(
            point[1],
            format!(
                "agent.branching={}",
                config["settings"]["agent"]["branching"]
            )
        );
        assert_eq!(config["settings"]["seed"], run["seed"]);
    }
    // Two seeds of one setting differ; the runs really are distinct.
    let a = metrics(&sweep.join("task=cartpole-balance,agent.branching=true/seed-0"));
    let b = metrics(&sweep.join("task=cartpole-balance,agent.branching=true/seed-1"));
    assert_ne!(reproducible(&a), reproducible(&b));

    // Rerunning the same sweep skips every finished run and changes nothing.
    let before = std::fs::read(
        sweep.join("task=pendulum-swingup,agent.branching=false/seed-1/metrics.jsonl"),
    )
    .unwrap();
    let again = drive(&dir, &grid_sweep(&["-j", "2"]));
    let stdout = succeeded(&again);
    assert!(stdout.contains("8 runs, 8 finished, 0 to run"), "{stdout}");
    assert!(!stdout.contains("] started"), "{stdout}");
    assert_eq!(
        std::fs::read(
            sweep.join("task=pendulum-swingup,agent.branching=false/seed-1/metrics.jsonl")
        )
        .unwrap(),
        before
    );

    // drive sweep status lists every run as finished.
    let status = drive(
        &dir,
        &["sweep".into(), "status".into(), sweep.display().to_string()],
    );
    let stdout = text(&status.stdout);
    assert!(status.status.success(), "{}", text(&status.stderr));
    assert!(stdout.contains("8 runs, 8 finished"), "{stdout}");
    assert_eq!(
        stdout.matches("finished (400 env steps)").count(),
        8,
        "{stdout}"
    );

    // The report: methods by a grid key, tasks as rows, aggregates.
    let report = drive(
        &dir,
        &[
            "report".into(),
            sweep.display().to_string(),
            "--by".into(),
            "agent.branching".into(),
            "--resamples".into(),
            "2000".into(),
        ],
    );
    let md = text(&report.stdout);
    assert!(report.status.success(), "{md}\n{}", text(&report.stderr));
    assert!(
        md.contains("| task | agent.branching=true | agent.branching=false |"),
        "{md}"
    );
    assert!(md.contains("2 runs per cell"), "{md}");
    for row in [
        "| cartpole-balance | ",
        "| pendulum-swingup | ",
        "| **task mean** |",
        "| **task median** |",
        "| **task IQM** |",
    ] {
        assert!(md.contains(row), "{row} missing:\n{md}");
    }
    let out_dir = sweep.join("report");
    for f in [
        "report.md",
        "table.csv",
        "aggregates.csv",
        "curves.png",
        "curves-cartpole-balance.png",
        "curves-pendulum-swingup.png",
    ] {
        let p = out_dir.join(f);
        assert!(
            p.is_file() && std::fs::metadata(&p).unwrap().len() > 0,
            "{f}"
        );
    }
    assert_eq!(
        std::fs::read_to_string(out_dir.join("report.md")).unwrap(),
        md.split("report written to").next().unwrap()
    );
    // The table's numbers are the mean of the runs' last eval returns.
    let table = std::fs::read_to_string(out_dir.join("table.csv")).unwrap();
    let last_eval = |run: &str| {
        metrics(&sweep.join(run))
            .iter()
            .rev()
            .find(|r| r["kind"] == "eval")
            .unwrap()["eval_return"]
            .as_f64()
            .unwrap()
    };
    let want = (last_eval("task=cartpole-balance,agent.branching=false/seed-0")
        + last_eval("task=cartpole-balance,agent.branching=false/seed-1"))
        / 2.0;
    let row = table
        .lines()
        .find(|l| l.starts_with("cartpole-balance,agent.branching=false,"))
        .unwrap_or_else(|| panic!("{table}"));
    let fields: Vec<&str> = row.split(',').collect();
    assert_eq!(fields[2], "2");
    assert!(
        (fields[3].parse::<f64>().unwrap() - want).abs() < 1e-9,
        "{row} vs {want}"
    );
    let (lo, hi): (f64, f64) = (fields[4].parse().unwrap(), fields[5].parse().unwrap());
    assert!(lo <= want && want <= hi, "{row}");
    // At a chosen step.
    let at = drive(
        &dir,
        &[
            "report".into(),
            sweep.display().to_string(),
            "--at".into(),
            "200".into(),
            "--out".into(),
            dir.join("at200").display().to_string(),
        ],
    );
    assert!(at.status.success(), "{}", text(&at.stderr));
    assert!(text(&at.stdout).contains("at 200 env steps"));

    // tools/archive_runs.sh keeps the records of the finished runs (the
    // machine that trained them may be gone next session): a report of the
    // copies is the report of the originals; an unfinished run stays behind.
    let unfinished = sweep.join("task=cartpole-balance,agent.branching=true/seed-9");
    std::fs::create_dir_all(&unfinished).unwrap();
    for f in ["config.json", "metrics.jsonl"] {
        std::fs::copy(
            sweep
                .join("task=cartpole-balance,agent.branching=true/seed-0")
                .join(f),
            unfinished.join(f),
        )
        .unwrap();
    }
    let results = dir.join("results");
    let archive_runs = |sweeps: &[&str]| {
        Command::new("bash")
            .arg(repo().join("tools/archive_runs.sh"))
            .arg(dir.join("runs"))
            .args(sweeps)
            .env("DRIVE_RESULTS_DIR", &results)
            .output()
            .unwrap()
    };
    let archive = archive_runs(&[]);
    assert!(archive.status.success(), "{}", text(&archive.stderr));
    assert!(
        text(&archive.stdout).contains("archived 8 finished runs"),
        "{}",
        text(&archive.stdout)
    );
    let copy = results.join("grid/task=cartpole-balance,agent.branching=false/seed-1");
    for f in [
        "config.json",
        "metrics.jsonl",
        "done.json",
        "sweep-run.json",
    ] {
        assert!(copy.join(f).is_file(), "{f} not archived");
    }
    let original = sweep.join("task=cartpole-balance,agent.branching=false/seed-1");
    assert!(original.join("checkpoints").is_dir());
    assert!(!copy.join("checkpoints").exists(), "checkpoints archived");
    assert!(!results
        .join("grid/task=cartpole-balance,agent.branching=true/seed-9")
        .exists());
    let of_copies = drive(
        &dir,
        &[
            "report".into(),
            results.join("grid").display().to_string(),
            "--by".into(),
            "agent.branching".into(),
            "--resamples".into(),
            "2000".into(),
            "--out".into(),
            dir.join("archived").display().to_string(),
        ],
    );
    assert!(of_copies.status.success(), "{}", text(&of_copies.stderr));
    assert_eq!(
        std::fs::read_to_string(dir.join("archived/table.csv")).unwrap(),
        table
    );
    let missing = archive_runs(&["no-such-sweep"]);
    assert!(!missing.status.success());
    assert!(text(&missing.stderr).contains("no sweep folder"));
    // Copied back under another root (the next machine), the archive is
    // adopted as the sweep's folder: the finished runs are skipped and only
    // the missing one is trained, to the same records as the original.
    // `cp -r results/grid ROOT/grid`, as results/README says; the sweep folder.
    let copy_back = |root: &str| {
        let folder = dir.join(root).join("grid");
        std::fs::create_dir_all(folder.parent().unwrap()).unwrap();
        let cp = Command::new("cp")
            .arg("-r")
            .arg(results.join("grid"))
            .arg(&folder)
            .status()
            .unwrap();
        assert!(cp.success());
        folder
    };
    let restored = copy_back("restored");
    let missing_run = "task=pendulum-swingup,agent.branching=false/seed-1";
    std::fs::remove_dir_all(restored.join(missing_run)).unwrap();
    let resume_args = |root: &Path| {
        grid_sweep(&[
            "--root",
            &root.display().to_string(),
            "-j",
            "1",
            "--threads",
            "1",
        ])
    };
    // A file that is not in a run folder of this sweep: refused, untouched.
    std::fs::write(restored.join("notes.txt"), "mine").unwrap();
    let refused = drive(&dir, &resume_args(restored.parent().unwrap()));
    assert!(!refused.status.success());
    assert!(
        text(&refused.stderr).contains("notes.txt is not in a run folder of this sweep"),
        "{}",
        text(&refused.stderr)
    );
    assert!(!restored.join("sweep.json").exists());
    std::fs::remove_file(restored.join("notes.txt")).unwrap();
    let resumed = drive(&dir, &resume_args(restored.parent().unwrap()));
    let stdout = succeeded(&resumed);
    assert!(stdout.contains("8 runs, 7 finished, 1 to run"), "{stdout}");
    assert_eq!(stdout.matches("] started").count(), 1, "{stdout}");
    assert_eq!(manifest(&restored)["runs"][7]["state"], "finished");
    assert_eq!(
        reproducible(&metrics(&restored.join(missing_run))),
        reproducible(&metrics(&sweep.join(missing_run)))
    );
    // From another checkout (the script at another path, as on a machine
    // whose clone or binary copy lives elsewhere), the same sweep: the
    // archive is adopted, and a sweep with its manifest goes on with the
    // script where it is now.
    let checkout = dir.join("checkout2/scripts");
    std::fs::create_dir_all(&checkout).unwrap();
    let moved_script = checkout.join("quick.rhai");
    std::fs::copy(quick(), &moved_script).unwrap();
    let from_checkout = |root: &Path| {
        let mut args = resume_args(root);
        assert_eq!(args[1], quick());
        args[1] = moved_script.display().to_string();
        args
    };
    let restored2 = copy_back("restored2");
    let adopted = drive(&dir, &from_checkout(restored2.parent().unwrap()));
    let stdout = succeeded(&adopted);
    assert!(stdout.contains("8 runs, 8 finished, 0 to run"), "{stdout}");
    assert_eq!(
        manifest(&restored2)["definition"]["script"],
        moved_script.canonicalize().unwrap().display().to_string()
    );
    let rerun = drive(&dir, &from_checkout(restored.parent().unwrap()));
    let stdout = succeeded(&rerun);
    assert!(stdout.contains("8 runs, 8 finished, 0 to run"), "{stdout}");
    assert!(
        text(&rerun.stderr).contains("the script has moved since this sweep last ran"),
        "{}",
        text(&rerun.stderr)
    );
    assert_eq!(
        manifest(&restored)["definition"]["script"],
        moved_script.canonicalize().unwrap().display().to_string()
    );
    // A finished run without its metrics is an error, not a silent skip.
    std::fs::copy(original.join("done.json"), unfinished.join("done.json")).unwrap();
    std::fs::remove_file(unfinished.join("metrics.jsonl")).unwrap();
    let broken = archive_runs(&["grid"]);
    assert!(!broken.status.success());
    assert!(
        text(&broken.stderr).contains("metrics.jsonl"),
        "{}",
        text(&broken.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_saves_every_run_and_a_rerun_resumes_them_bitwise() {
    let dir = scratch("interrupt");
    // Longer runs, so Ctrl-C comes mid-way.
    let args = sweep_args(&[
        "--name",
        "long",
        "--grid",
        "task=cartpole-balance,pendulum-swingup",
        "--seeds",
        "0",
        "-j",
        "2",
        "--threads",
        "1",
        "--set",
        "steps=1600",
    ]);
    let child = Command::new(env!("CARGO_BIN_EXE_drive"))
        .args(&args)
        .current_dir(&dir)
        .env_remove("RUST_LOG")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let sweep = dir.join("runs/long");
    let watched = [
        sweep.join("task=cartpole-balance/seed-0/metrics.jsonl"),
        sweep.join("task=pendulum-swingup/seed-0/metrics.jsonl"),
    ];
    // Once both runs are past their first checkpoint (the 3rd training phase).
    let mut ready = false;
    for _ in 0..1200 {
        ready = watched.iter().all(|p| {
            std::fs::read_to_string(p)
                .unwrap_or_default()
                .matches("\"kind\":\"train\"")
                .count()
                >= 3
        });
        if ready {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(ready, "the runs did not get going");
    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    let stdout = text(&out.stdout);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("SIGINT received; asking 2 run(s) to save a checkpoint and stop"),
        "{stderr}"
    );
    assert!(stdout.contains("0 finished, 2 interrupted"), "{stdout}");
    let m = manifest(&sweep);
    for run in m["runs"].as_array().unwrap() {
        assert_eq!(run["state"], "interrupted", "{run}");
        assert_eq!(run["exit"], 130);
        let root = sweep.join(run["dir"].as_str().unwrap());
        assert!(!root.join("done.json").exists());
        let log = std::fs::read_to_string(root.join("drive.log")).unwrap();
        assert!(log.contains("interrupted: saved at"), "{log}");
        assert!(
            !log.contains("\u{1b}["),
            "colour codes in a log file: {log}"
        );
    }
    // The rerun resumes both; each ends as an uninterrupted run of its settings.
    let again = drive(&dir, &args);
    let stdout = succeeded(&again);
    assert!(stdout.contains("2 runs, 0 finished, 2 to run"), "{stdout}");
    assert!(
        stdout.contains("2 finished, 0 interrupted, 0 failed"),
        "{stdout}"
    );
    let m = manifest(&sweep);
    for run in m["runs"].as_array().unwrap() {
        assert_eq!(run["state"], "finished");
        assert_eq!(run["attempts"], 2);
        let root = sweep.join(run["dir"].as_str().unwrap());
        let log = std::fs::read_to_string(root.join("drive.log")).unwrap();
        assert!(log.contains("resuming"), "{log}");
        let reference = dir.join(format!("refs/reference-{}", run["index"]));
        reference_run(&dir, run, &reference, &[]);
        assert_eq!(
            reproducible(&metrics(&root)),
            reproducible(&metrics(&reference)),
            "{} differs from an uninterrupted run",
            root.display()
        );
    }
    // Side by side in one report: the sweep and the folder of the uninterrupted
    // references (plain run folders), whose numbers are the same.
    let report = drive(
        &dir,
        &[
            "report".into(),
            sweep.display().to_string(),
            dir.join("refs").display().to_string(),
            "--out".into(),
            dir.join("side").display().to_string(),
            "--resamples".into(),
            "500".into(),
        ],
    );
    let md = text(&report.stdout);
    assert!(report.status.success(), "{}", text(&report.stderr));
    assert!(md.contains("| task | long | refs |"), "{md}");
    let row = md
        .lines()
        .find(|l| l.starts_with("| cartpole-balance |"))
        .unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(cells[2], cells[3], "{row}");
    // LABEL=DIR: folders of one label are one method (2 runs per task here).
    let merged = drive(
        &dir,
        &[
            "report".into(),
            format!("both={}", sweep.display()),
            format!("both={}", dir.join("refs").display()),
            "--out".into(),
            dir.join("merged").display().to_string(),
        ],
    );
    let md = text(&merged.stdout);
    assert!(merged.status.success(), "{}", text(&merged.stderr));
    assert!(md.contains("| task | both |"), "{md}");
    assert!(md.contains("2 runs per cell"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_sweeps_are_clear_errors_that_change_nothing() {
    let dir = scratch("errors");
    let fail = |args: Vec<String>, want: &str| {
        let out = drive(&dir, &args);
        let stderr = text(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{want}: {stderr}\n{}",
            text(&out.stdout)
        );
        assert!(stderr.contains(want), "wanted `{want}` in:\n{stderr}");
    };
    // An unknown key, in the grid or in --set.
    fail(
        sweep_args(&["--name", "typo", "--grid", "agent.horizn=2,3"]),
        "unknown key `agent.horizn`",
    );
    fail(
        sweep_args(&["--name", "typo", "--set", "stpes=5"]),
        "unknown key `stpes`",
    );
    // A value of the wrong type is caught by the same probe.
    fail(
        sweep_args(&["--name", "typo", "--grid", "train_steps=3,x"]),
        "--set train_steps=x: expected i64",
    );
    // An empty grid, empty seeds.
    fail(
        sweep_args(&["--name", "empty", "--grid", "task="]),
        "the grid of `task` is empty",
    );
    fail(
        sweep_args(&["--name", "empty", "--seeds", "2..2"]),
        "--seeds `2..2` is empty",
    );
    // A missing script.
    fail(
        vec!["sweep".into(), "/no/such/script.rhai".into()],
        "script /no/such/script.rhai: no such file",
    );
    assert!(!dir.join("runs").exists(), "an error wrote something");

    // A sweep of one tiny run, then another sweep under the same name.
    let ok = drive(
        &dir,
        &sweep_args(&["--name", "same", "--set", "task=cartpole-balance"]),
    );
    assert!(ok.status.success(), "{}", text(&ok.stdout));
    let sweep = dir.join("runs/same");
    let before = std::fs::read(sweep.join("sweep.json")).unwrap();
    let run_before = std::fs::read(sweep.join("seed-0/metrics.jsonl")).unwrap();
    fail(
        sweep_args(&["--name", "same", "--set", "task=pendulum-swingup"]),
        "holds another sweep (--set: ",
    );
    fail(
        sweep_args(&[
            "--name",
            "same",
            "--set",
            "task=cartpole-balance",
            "--seeds",
            "0..2",
        ]),
        "--seeds: [0] -> [0, 1]",
    );
    assert_eq!(std::fs::read(sweep.join("sweep.json")).unwrap(), before);
    assert_eq!(
        std::fs::read(sweep.join("seed-0/metrics.jsonl")).unwrap(),
        run_before
    );

    // A run folder from a different sweep, moved into this one's place.
    let other = drive(
        &dir,
        &sweep_args(&["--name", "other", "--set", "task=pendulum-swingup"]),
    );
    assert!(other.status.success(), "{}", text(&other.stdout));
    std::fs::remove_dir_all(sweep.join("seed-0")).unwrap();
    std::fs::rename(dir.join("runs/other/seed-0"), sweep.join("seed-0")).unwrap();
    let foreign = std::fs::read(sweep.join("seed-0/metrics.jsonl")).unwrap();
    fail(
        sweep_args(&["--name", "same", "--set", "task=cartpole-balance"]),
        "belongs to another sweep (other",
    );
    assert_eq!(
        std::fs::read(sweep.join("seed-0/metrics.jsonl")).unwrap(),
        foreign
    );
    assert_eq!(std::fs::read(sweep.join("sweep.json")).unwrap(), before);
    // A folder made by hand (no manifest) where the sweep would go.
    let hand = dir.join("runs/hand/seed-0");
    std::fs::create_dir_all(&hand).unwrap();
    std::fs::write(hand.join("metrics.jsonl"), "{\"kind\":\"eval\"}\n").unwrap();
    fail(
        sweep_args(&["--name", "hand", "--set", "task=cartpole-balance"]),
        "runs/hand exists and is not a sweep folder (no sweep.json)",
    );
    assert_eq!(
        std::fs::read_to_string(hand.join("metrics.jsonl")).unwrap(),
        "{\"kind\":\"eval\"}\n"
    );
    assert!(!dir.join("runs/hand/sweep.json").exists());

    // --dry-run prints the sbatch script and writes nothing (no Slurm needed).
    let dry = drive(
        &dir,
        &sweep_args(&[
            "--name",
            "dry",
            "--grid",
            "task=cartpole-balance,pendulum-swingup",
            "--seeds",
            "0..2",
            "--slurm",
            "--dry-run",
            "--partition",
            "gpu",
            "--time",
            "12:00:00",
            "--cpus",
            "4",
            "--gpus",
            "1",
            "--mem",
            "16G",
            "--signal-secs",
            "600",
            "--max-parallel",
            "3",
            "--sbatch=--account=lab",
        ]),
    );
    let script = text(&dry.stdout);
    assert!(dry.status.success(), "{}", text(&dry.stderr));
    for line in [
        "#!/bin/bash",
        "#SBATCH --array=0-3%3",
        "#SBATCH --partition=gpu",
        "#SBATCH --time=12:00:00",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --gres=gpu:1",
        "#SBATCH --mem=16G",
        "#SBATCH --signal=B:USR1@600",
        "#SBATCH --requeue",
        "#SBATCH --account=lab",
        "# task 3: task=pendulum-swingup/seed-1",
        " sweep run-task ",
        "\"$SLURM_ARRAY_TASK_ID\" --requeue",
    ] {
        assert!(script.contains(line), "`{line}` missing in:\n{script}");
    }
    assert!(
        !dir.join("runs/dry").exists(),
        "--dry-run wrote the sweep folder"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

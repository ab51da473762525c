//! The paper's figure scripts (`scripts/fig*.rhai`) end to end at tiny
//! sizes: each trains, writes its PNG and its table into the run folder,
//! and records the numbers the figure shows.

mod train;

use serde_json::Value;
use train::{metrics, repo, run_with, scratch, tiny_with};

#[test]
fn fig2_records_the_criterion_analysis_after_every_phase_and_draws_it() {
    let dir = scratch("fig2");
    let run = dir.join("run");
    let settings = tiny_with(&["bin=8", "samples=200"]);
    let _ = run_with(&repo().join("scripts/fig2_criterion.rhai"), &settings, &run).unwrap();
    let records = metrics(&run);
    let trains = records.iter().filter(|r| r["kind"] == "train").count();
    let analyses: Vec<_> = records
        .iter()
        .filter(|r| r["kind"] == "criterion")
        .collect();
    assert!(trains > 0);
    assert_eq!(analyses.len(), trains, "one analysis per training phase");
    for a in &analyses {
        // batch 4 x length 8 start states, in bins of 8: 4 bins.
        let crit = a["criterion"].as_array().unwrap();
        let mean = a["transformed_mean"].as_array().unwrap();
        assert_eq!(crit.len(), 32);
        assert_eq!(mean.len(), 32);
        let mean: Vec<f64> = mean.iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(
            mean.windows(2).all(|w| w[0] <= w[1]),
            "sorted by the transformed mean"
        );
        // Normalised by exp U_max: the best criterion is exactly 1.
        let top = crit.iter().map(|v| v.as_f64().unwrap()).fold(0.0, f64::max);
        assert!((top - 1.0).abs() < 1e-9, "{top}");
        for key in ["r_std_criterion", "r_std_mean"] {
            if let Some(r) = a[key].as_f64() {
                assert!((-1.0..=1.0).contains(&r), "{key} = {r}");
            } else {
                assert_eq!(a[key], Value::Null, "{key}");
            }
        }
    }
    assert!(
        std::fs::metadata(run.join("fig2_criterion.png"))
            .unwrap()
            .len()
            > 1000
    );
    let table = std::fs::read_to_string(run.join("fig2_criterion.md")).unwrap();
    assert_eq!(
        table
            .lines()
            .filter(|l| l.starts_with("| ") && !l.starts_with("| env"))
            .count(),
        trains
    );
}

#[test]
fn fig2_refuses_an_unknown_preset() {
    let dir = scratch("fig2-preset");
    let e = run_with(
        &repo().join("scripts/fig2_criterion.rhai"),
        &tiny_with(&["preset=huge"]),
        &dir.join("run"),
    )
    .unwrap_err();
    assert!(e.contains("unknown preset 'huge'"), "{e}");
}

/// Runs a figure script through the `drive` binary (its sweeps start
/// `drive run` children of that same binary) with tiny training settings.
fn run_figure(script: &str, run: &std::path::Path, drop: &[&str]) -> String {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_drive"));
    cmd.arg("run")
        .arg(repo().join("scripts").join(script))
        .arg("--run-dir")
        .arg(run)
        .arg("--device")
        .arg("cpu");
    for item in tiny_with(&[]) {
        if !drop.iter().any(|d| item.starts_with(&format!("{d}="))) {
            cmd.arg("--set").arg(item);
        }
    }
    let out = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{script} failed:\n{text}");
    text
}

/// The final eval return of every run folder under `dir` (found by `done.json`).
fn finished_runs(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        if d.join("done.json").is_file() {
            out.push(d);
            continue;
        }
        if let Ok(entries) = std::fs::read_dir(&d) {
            stack.extend(
                entries
                    .filter_map(|e| e.ok())
                    .map(|e| e.path())
                    .filter(|p| p.is_dir()),
            );
        }
    }
    out.sort();
    out
}

#[test]
fn fig4_sweeps_the_ablations_and_reuses_the_full_runs_for_n_1() {
    let dir = scratch("fig4");
    let run = dir.join("run");
    run_figure("fig4_ablations.rhai", &run, &[]);
    // (a) 3 variants x 1 task x 2 seeds, (b) N = 3, 5 x 2 seeds (N = 1 is (a)'s DRIVE).
    let runs = finished_runs(&run);
    assert_eq!(runs.len(), 10, "{runs:?}");
    let configs: Vec<serde_json::Value> = runs
        .iter()
        .map(|r| serde_json::from_slice(&std::fs::read(r.join("config.json")).unwrap()).unwrap())
        .collect();
    let count = |f: &dyn Fn(&Value) -> bool| configs.iter().filter(|c| f(&c["settings"])).count();
    assert_eq!(count(&|s| s["agent"]["branching"] == false), 2);
    assert_eq!(count(&|s| s["agent"]["regularizer"] == false), 2);
    assert_eq!(count(&|s| s["agent"]["n"] == 3), 2);
    assert_eq!(count(&|s| s["agent"]["n"] == 5), 2);
    // The tiny settings reached every run.
    assert_eq!(count(&|s| s["steps"] == 400), 10);
    let table = std::fs::read_to_string(run.join("fig4_ablations.md")).unwrap();
    for row in [
        "| DRIVE |",
        "| posterior = policy |",
        "| no regularizer |",
        "| 1 |",
        "| 3 |",
        "| 5 |",
        "all tasks: mean of task CIs",
        "seconds per iteration",
    ] {
        assert!(table.contains(row), "{row} missing from\n{table}");
    }
    // With one task, the task's CI, the mean of the task CIs and the pooled
    // bootstrap are the same numbers.
    let drive_row = table.lines().find(|l| l.starts_with("| DRIVE |")).unwrap();
    let cells: Vec<&str> = drive_row
        .split('|')
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .collect();
    assert_eq!(cells.len(), 4, "{drive_row}");
    assert!(
        cells[1] == cells[2] && cells[2] == cells[3] && cells[1] != "-",
        "{drive_row}"
    );
    // (c): every N has a positive seconds-per-iteration from its runs' records.
    for n in ["1", "3", "5"] {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| {n} |")))
            .unwrap();
        let spi: f64 = row
            .split('|')
            .nth(3)
            .unwrap()
            .trim()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(spi > 0.0, "{row}");
    }
    assert!(
        std::fs::metadata(run.join("fig4_ablations.png"))
            .unwrap()
            .len()
            > 1000
    );
    // A rerun starts nothing: every run is finished.
    let again = run_figure("fig4_ablations.rhai", &run, &[]);
    assert!(!again.contains("] started"), "{again}");
    assert!(again.contains("2 runs, 2 finished, 0 to run"), "{again}");
    assert_eq!(
        std::fs::read_to_string(run.join("fig4_ablations.md")).unwrap(),
        table
    );
}

#[test]
fn fig5_compares_drive_with_dreamerv2s_actor_and_the_horizon() {
    let dir = scratch("fig5");
    let run = dir.join("run");
    // The default horizon, so that (b)'s H = 15 reuses (a)'s DRIVE runs.
    run_figure("fig5_entropy.rhai", &run, &["agent.horizon"]);
    // (a) DRIVE and the control x 2 seeds, (b) H = 5 and 30 x 2 seeds (H = 15 is (a)'s DRIVE).
    let runs = finished_runs(&run);
    assert_eq!(runs.len(), 8, "{runs:?}");
    // The control is DreamerV2's actor, and every run logs its first update.
    let controls: Vec<_> = runs
        .iter()
        .filter(|r| r.to_string_lossy().contains("dreamer-v2"))
        .collect();
    assert_eq!(controls.len(), 2, "{runs:?}");
    for r in &runs {
        let config: Value =
            serde_json::from_slice(&std::fs::read(r.join("config.json")).unwrap()).unwrap();
        let agent = &config["settings"]["agent"];
        if controls.contains(&r) {
            assert_eq!(agent["actor_dist"], "trunc_normal", "{config}");
            assert_eq!(agent["actor_entropy"], 1e-4, "{config}");
        }
        let first: Vec<_> = metrics(r)
            .into_iter()
            .filter(|m| m["kind"] == "first_update")
            .collect();
        assert_eq!(first.len(), 1, "{r:?}");
        assert_eq!(first[0]["updates"], 0);
        assert!(first[0]["policy_entropy"].as_f64().unwrap().is_finite());
    }
    let table = std::fs::read_to_string(run.join("fig5_entropy.md")).unwrap();
    // Markdown with its headings on lines of their own (a backtick string
    // in Rhai keeps `\n` as two characters).
    assert!(!table.contains("\\n"), "a literal \\n in\n{table}");
    for heading in [
        "# Fig. 5 on ",
        "## (a) DRIVE against the ",
        "## (b) the horizon H",
    ] {
        assert!(
            table.lines().any(|l| l.starts_with(heading)),
            "no line starts with {heading:?} in\n{table}"
        );
    }
    for row in [
        "| DRIVE |",
        "| DreamerV2 actor (control) |",
        "| 5 |",
        "| 15 |",
        "| 30 |",
    ] {
        assert!(table.contains(row), "{row} missing from\n{table}");
    }
    // The entropy cells are `mean [lo, hi]`: at initialisation, first phase, final.
    let cells = |prefix: &str| -> Vec<f64> {
        let row = table.lines().find(|l| l.starts_with(prefix)).unwrap();
        row.split(" | ")
            .skip(2)
            .map(|c| {
                c.trim_end_matches(" |")
                    .split(' ')
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap()
            })
            .collect()
    };
    let control = cells("| DreamerV2");
    assert_eq!(control.len(), 3, "{table}");
    assert!(control.iter().all(|e| e.is_finite()), "{table}");
    // The truncated Normal starts near the uniform action's ln 2 (one action
    // dimension on cartpole), where v1's tanh-Normal scores about -3.6.
    assert!(control[0] > 0.0, "{table}");
    assert_eq!(cells("| DRIVE |").len(), 3, "{table}");
    assert!(
        std::fs::metadata(run.join("fig5_entropy.png"))
            .unwrap()
            .len()
            > 1000
    );
}

/// A tiny state-vector run of `scripts/quick.rhai` in `dir/trained`, for the
/// diagnostic scripts to load.
fn train_tiny_agent(dir: &std::path::Path) -> std::path::PathBuf {
    let trained = dir.join("trained");
    let _ = run_with(
        &repo().join("scripts/quick.rhai"),
        &tiny_with(&[]),
        &trained,
    )
    .unwrap();
    trained
}

/// `scripts/imagination_check.rhai` on a tiny trained run: one row and one
/// point per imagined step, the errors and rewards as numbers, a PNG; and
/// clear errors for bad arguments and for an episode too short for t + k.
#[test]
fn imagination_check_compares_imagined_and_real_states_of_a_saved_agent() {
    let dir = scratch("imagination-check");
    let trained = train_tiny_agent(&dir);
    let script = repo().join("scripts/imagination_check.rhai");
    let checkpoint = format!("checkpoint={}", trained.display());
    let out = dir.join("check");
    let (result, printed) =
        train::run_script(&script, &[&checkpoint, "t=2", "k=5", "draws=4"], &out).unwrap();
    assert!(printed.contains("imagination_check: "), "{printed}");
    let result = result.cast::<rhai::Map>();
    for key in ["squared_error", "imagined_reward", "real_reward"] {
        let values = result[key].clone().into_array().unwrap();
        assert_eq!(values.len(), 5, "{key}");
        for v in values {
            let v = v.as_float().unwrap();
            assert!(v.is_finite(), "{key}: {v}");
            if key == "squared_error" {
                assert!(v >= 0.0);
            }
        }
    }
    let table = std::fs::read_to_string(out.join("imagination_check.md")).unwrap();
    let rows = table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| steps"))
        .count();
    assert_eq!(rows, 5, "{table}");
    assert!(
        std::fs::metadata(out.join("imagination_check.png"))
            .unwrap()
            .len()
            > 1000
    );
    // The tiny episodes have 50 agent steps.
    let err = train::run_script(&script, &[&checkpoint, "t=45", "k=10"], &out).unwrap_err();
    assert!(err.contains("fewer than t + k + 1 = 56"), "{err}");
    let err = train::run_script(&script, &[&checkpoint, "k=0"], &out).unwrap_err();
    assert!(err.contains("needs t >= 0, k >= 1"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The frames of an animated GIF, decoded.
fn gif_frames(path: &std::path::Path) -> Vec<image::Frame> {
    use image::AnimationDecoder;
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    image::codecs::gif::GifDecoder::new(file)
        .unwrap()
        .into_frames()
        .collect_frames()
        .unwrap()
}

/// A tiny pixel run of `scripts/pixels.rhai` (cartpole at action repeat 8,
/// depth-4 convolutions) writes Dreamer's open-loop video and the image
/// error per imagined step at each eval, and `imagination_check.rhai` on it
/// shows frames: real | imagined | error, one GIF frame per step ahead.
#[test]
fn a_pixel_run_writes_its_open_loop_video_and_imagination_check_shows_frames() {
    let dir = scratch("imagination-pixels");
    let trained = dir.join("trained");
    let _ = run_with(
        &repo().join("scripts/pixels.rhai"),
        &tiny_with(&["pixels=true", "wm.cnn_depth=4", "video_frames=4"]),
        &trained,
    )
    .unwrap();
    let metrics = std::fs::read_to_string(trained.join("metrics.jsonl")).unwrap();
    let evals: Vec<Value> = metrics
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| r["kind"] == "eval")
        .collect();
    assert_eq!(evals.len(), 2, "{metrics}");
    for e in &evals {
        // length 8 - 5 context frames = 3 imagined steps.
        let by_step = e["openl_obs_mse_by_step"].as_array().unwrap();
        assert_eq!(by_step.len(), 3, "{e}");
        assert!(by_step.iter().all(|v| v.as_f64().unwrap() > 0.0), "{e}");
        let steps = e["env_steps"].as_i64().unwrap();
        let gif = trained.join(format!("videos/openl_{steps}.gif"));
        let frames = gif_frames(&gif);
        assert_eq!(frames.len(), 3);
        // Three panels of 64 pixels with two gaps of 2, 4 windows high, at 2x.
        assert_eq!(
            frames[0].buffer().dimensions(),
            ((3 * 64 + 2 * 2) * 2, 4 * 64 * 2)
        );
    }
    let script = repo().join("scripts/imagination_check.rhai");
    let checkpoint = format!("checkpoint={}", trained.display());
    let out = dir.join("check");
    let (result, _) =
        train::run_script(&script, &[&checkpoint, "t=1", "k=5", "draws=2"], &out).unwrap();
    let result = result.cast::<rhai::Map>();
    let errors = result["squared_error"].clone().into_array().unwrap();
    assert_eq!(errors.len(), 5);
    assert!(errors.iter().all(|v| v.as_float().unwrap() > 0.0));
    let frames = gif_frames(&out.join("imagination_check.gif"));
    assert_eq!(frames.len(), 5);
    assert_eq!(
        frames[0].buffer().dimensions(),
        ((3 * 64 + 2 * 2) * 4, 64 * 4)
    );
    let table = std::fs::read_to_string(out.join("imagination_check.md")).unwrap();
    assert!(table.contains("imagined mean image"), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `scripts/random_policy.rhai`: one row per task with PlaNet's action
/// repeat, the returns' mean inside its CI, and a clear error for a bad count.
#[test]
fn random_policy_tabulates_each_task_at_its_action_repeat() {
    let dir = scratch("random-policy");
    let script = repo().join("scripts/random_policy.rhai");
    let (result, _) = train::run_script(
        &script,
        &[
            "tasks=cartpole-balance,reacher-easy",
            "seeds=2",
            "episodes=1",
        ],
        &dir,
    )
    .unwrap();
    let result = result.cast::<rhai::Map>();
    for task in ["cartpole-balance", "reacher-easy"] {
        let ci = result[task].clone().cast::<rhai::Map>();
        let (mean, lo, hi) = (
            ci["mean"].as_float().unwrap(),
            ci["lo"].as_float().unwrap(),
            ci["hi"].as_float().unwrap(),
        );
        assert!(
            lo <= mean && mean <= hi && mean >= 0.0,
            "{task}: {mean} [{lo}, {hi}]"
        );
    }
    let table = std::fs::read_to_string(dir.join("random_policy.md")).unwrap();
    assert!(table.contains("| cartpole-balance | 8 |"), "{table}");
    assert!(table.contains("| reacher-easy | 4 |"), "{table}");
    let err = train::run_script(&script, &["seeds=0"], &dir.join("bad")).unwrap_err();
    assert!(
        err.contains("seeds and episodes must be at least 1"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `scripts/frozen_model_check.rhai` on a tiny trained run: the return
/// before and after each block of behavior updates, in the result and the
/// table, and a clear error for a bad argument.
#[test]
fn frozen_model_check_updates_behavior_only_and_tabulates_the_returns() {
    let dir = scratch("frozen-model-check");
    let trained = train_tiny_agent(&dir);
    let script = repo().join("scripts/frozen_model_check.rhai");
    let checkpoint = format!("checkpoint={}", trained.display());
    let out = dir.join("check");
    let (result, printed) = train::run_script(
        &script,
        &[&checkpoint, "updates=5", "every=2", "episodes=1"],
        &out,
    )
    .unwrap();
    assert!(
        printed.contains("5 behavior updates: eval return"),
        "{printed}"
    );
    let result = result.cast::<rhai::Map>();
    // Before, after 2, 4 and 5 updates.
    let returns = result["returns"].clone().into_array().unwrap();
    assert_eq!(returns.len(), 4);
    assert!(returns.iter().all(|r| r.as_float().unwrap().is_finite()));
    let table = std::fs::read_to_string(out.join("frozen_model_check.md")).unwrap();
    for row in ["| 0 | ", "| 2 | ", "| 4 | ", "| 5 | "] {
        assert!(table.contains(row), "{row} missing from\n{table}");
    }
    let err = train::run_script(&script, &[&checkpoint, "every=0"], &out).unwrap_err();
    assert!(
        err.contains("needs updates, every and episodes >= 1"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

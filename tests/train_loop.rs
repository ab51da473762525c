//! The real training loop (stdlib/train.rhai through scripts/*.rhai) at tiny
//! sizes: it collects, learns, evaluates, checkpoints and plots; `--set`
//! reaches it; the risk scripts change the utility; NaN stops it cleanly.

mod train;

use serde_json::Value;
use train::{kind, metrics, repo, run_with, scratch, tiny_with};

#[test]
fn tiny_end_to_end_run_through_the_stdlib_loop_and_set_overrides() {
    let dir = scratch("e2e");
    let run = dir.join("run");
    let (value, _) = run_with(&repo().join("scripts/quick.rhai"), &tiny_with(&[]), &run).unwrap();
    let _ = value;
    let m = metrics(&run);
    let episodes = kind(&m, "episode");
    let trains = kind(&m, "train");
    let evals = kind(&m, "eval");
    // 400 env steps in episodes of 100 (50 agent steps with action repeat 2).
    assert_eq!(episodes.len(), 4, "{m:?}");
    assert!(episodes.iter().all(|r| r["length"] == 100));
    // Prefill 100, then 3 updates per 100 env steps: at 100, 200, 300, 400.
    assert_eq!(trains.len(), 4, "{trains:?}");
    assert_eq!(trains.last().unwrap()["updates"], 12);
    for key in [
        "wm_loss",
        "wm_kl",
        "wm_recon_log_lik",
        "j_u",
        "kl1",
        "kl2",
        "value_loss",
        "policy_loss",
        "u_mean",
        "spi",
    ] {
        assert!(
            trains[0]
                .get(key)
                .and_then(Value::as_f64)
                .is_some_and(f64::is_finite),
            "no finite {key} in {:?}",
            trains[0]
        );
    }
    // Evals at 200 and 400, one episode each.
    assert_eq!(evals.len(), 2, "{evals:?}");
    assert!(evals[0]["eval_return"].is_number() && evals[0]["return_std"].is_number());
    // --set reached the loop and is recorded in config.json.
    let config: Value =
        serde_json::from_slice(&std::fs::read(run.join("config.json")).unwrap()).unwrap();
    let s = &config["settings"];
    assert_eq!(s["task"], "cartpole-balance");
    assert_eq!(s["train_steps"], 3);
    assert_eq!(s["wm"]["belief"], 8);
    assert_eq!(s["agent"]["horizon"], 3);
    assert_eq!(s["utility"], "exp");
    // Plots and checkpoints.
    for f in [
        "plots/learning_curve.png",
        "plots/terms.png",
        "plots/return_dist_200.png",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let ck = drive::run::checkpoint::Checkpoint::open(run.join("checkpoints/ckpt-000001")).unwrap();
    assert_eq!(ck.meta()["env_steps"], 400);
    for part in [
        "world_model.ckpt",
        "agent.ckpt",
        "state.json",
        "config.json",
        "replay/replay.json",
    ] {
        assert!(
            ck.parts().iter().any(|p| p == part),
            "checkpoint lacks {part}: {:?}",
            ck.parts()
        );
    }
    // A --set of the wrong type names the key.
    let err = run_with(
        &repo().join("scripts/quick.rhai"),
        &tiny_with(&["train_steps=many"]),
        &dir.join("bad"),
    )
    .unwrap_err();
    assert!(err.contains("train_steps"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tiny_pixel_run_writes_the_eval_video() {
    let dir = scratch("pixels");
    let run = dir.join("run");
    let settings = tiny_with(&[
        "task=walker-walk",
        "pixels=true",
        "steps=40",
        "episode_steps=20",
        "prefill=20",
        "train_every=20",
        "train_steps=1",
        "batch=2",
        "length=4",
        "eval_every=40",
        "checkpoint_every=40",
        "video_frames=4",
        "wm.units=16",
    ]);
    let _ = run_with(&repo().join("scripts/walker.rhai"), &settings, &run).unwrap();
    let m = metrics(&run);
    assert_eq!(kind(&m, "train").len(), 2, "{m:?}");
    assert!(run.join("videos/eval_40.gif").is_file(), "no eval video");
    // scripts/eval.rhai evaluates the saved agent and writes its video.
    let out = dir.join("eval");
    let checkpoint = format!("checkpoint={}", run.display());
    let (_, printed) = train::run_script(
        &repo().join("scripts/eval.rhai"),
        &[&checkpoint, "episodes=1"],
        &out,
    )
    .unwrap();
    assert!(printed.contains("return distribution over"), "{printed}");
    assert!(out.join("eval.gif").is_file() && out.join("return_dist.png").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The risk scripts run the same loop with another utility: on the same
/// data the world model's terms match the default run while J_U (the mean
/// log-utility of the returns) differs.
#[test]
fn risk_scripts_change_the_utility_used() {
    let dir = scratch("risk");
    let set = tiny_with(&["steps=100", "eval_every=1000", "checkpoint_every=1000"]);
    let first_train = |script: &str, tag: &str| {
        let run = dir.join(tag);
        let _ = run_with(&repo().join(script), &set, &run).unwrap();
        let config: Value =
            serde_json::from_slice(&std::fs::read(run.join("config.json")).unwrap()).unwrap();
        let m = metrics(&run);
        let t = kind(&m, "train")[0].clone();
        (config["settings"]["utility"].clone(), t)
    };
    let (u0, base) = first_train("scripts/dmc.rhai", "base");
    let (u1, averse) = first_train("scripts/risk_averse.rhai", "averse");
    let (u2, seeking) = first_train("scripts/risk_seeking.rhai", "seeking");
    assert_eq!(u0, "exp");
    assert_eq!(u1, "logistic");
    assert!(u2.as_str().unwrap().starts_with("custom"), "{u2}");
    for other in [&averse, &seeking] {
        assert_eq!(
            base["wm_loss"], other["wm_loss"],
            "the same data and seed give the same world-model step"
        );
        assert_ne!(base["j_u"], other["j_u"], "the utility did not change J_U");
    }
    // Risk averse: log sigmoid(k (U - c)) < 0; risk seeking: t exp(U / t) > 0.
    assert!(averse["j_u"].as_f64().unwrap() < 0.0, "{averse:?}");
    assert!(seeking["j_u"].as_f64().unwrap() > 0.0, "{seeking:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A NaN in a loss term stops the run with a message naming the term; the
/// checkpoint written before it stays intact.
#[test]
fn nan_in_a_loss_stops_the_run_and_keeps_the_last_checkpoint() {
    let dir = scratch("nan");
    let script = dir.join("nan.rhai");
    std::fs::write(
        &script,
        r#"
        import "train" as train;
        let calls = 0;
        let cfg = train::config(#{
            behavior: |wm, ag, starts| {
                calls += 1;
                let t = ag.behavior_step(wm, starts);
                if calls > 6 { t.value_loss = 0.0 / 0.0; }
                t
            },
        });
        train::run(cfg);
        "#,
    )
    .unwrap();
    let run = dir.join("run");
    let err = run_with(&script, &tiny_with(&[]), &run).unwrap_err();
    assert!(
        err.contains("behavior: loss term `value_loss` is NaN"),
        "{err}"
    );
    assert!(err.contains("ckpt-000000 is kept"), "{err}");
    let ck = drive::run::checkpoint::Checkpoint::open(run.join("checkpoints/ckpt-000000")).unwrap();
    assert_eq!(ck.meta()["env_steps"], 200);
    assert!(
        !run.join("checkpoints/ckpt-000001").exists(),
        "no checkpoint after the NaN"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

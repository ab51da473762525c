//! The Dreamer v1 control through the real training loop
//! (scripts/dreamer.rhai -> stdlib/train.rhai) at tiny sizes: it trains,
//! logs its own terms, evaluates without a return distribution, records the
//! behavior, resumes bitwise from a checkpoint, and refuses a resume with
//! the other behavior.

mod train;

use serde_json::Value;
use train::{kind, metrics, repo, reproducible, run_with, scratch, tiny_with};

#[test]
fn dreamer_control_trains_and_resumes_bitwise() {
    let dir = scratch("dreamer");
    let script = repo().join("scripts/dreamer.rhai");
    let full = tiny_with(&[]);
    let reference = dir.join("reference");
    let _ = run_with(&script, &full, &reference).unwrap();
    let m = metrics(&reference);
    let trains = kind(&m, "train");
    // Prefill 100, then 3 updates per 100 env steps: at 100, 200, 300, 400.
    assert_eq!(trains.len(), 4, "{trains:?}");
    for key in [
        "wm_loss",
        "policy_loss",
        "value_loss",
        "policy_entropy",
        "lambda_return",
        "value_mean",
        "imagined_reward",
        "actor_grad_norm",
        "value_grad_norm",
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
    for drive_only in ["j_u", "kl1", "kl2", "u_mean"] {
        assert!(
            !trains[0].contains_key(drive_only),
            "{drive_only} in {:?}",
            trains[0]
        );
    }
    // Evaluation runs; there is no return distribution to report or plot.
    let evals = kind(&m, "eval");
    assert_eq!(evals.len(), 2, "{evals:?}");
    assert!(evals[0]["eval_return"].is_number());
    assert!(!evals[0].contains_key("return_mean"), "{:?}", evals[0]);
    assert!(!reference.join("plots/return_dist_200.png").exists());
    assert!(reference.join("plots/terms.png").is_file());
    // The behavior and its exploration noise are recorded.
    let config: Value =
        serde_json::from_slice(&std::fs::read(reference.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["settings"]["behavior"], "dreamer");
    assert_eq!(config["settings"]["expl_noise"], 0.3);
    let ck = drive::run::checkpoint::Checkpoint::open(reference.join("checkpoints/ckpt-000001"))
        .unwrap();
    assert_eq!(ck.meta()["behavior"], "dreamer");

    // scripts/eval.rhai loads and evaluates the Dreamer agent.
    let out = dir.join("eval");
    let checkpoint = format!("checkpoint={}", reference.display());
    let (_, printed) = train::run_script(
        &repo().join("scripts/eval.rhai"),
        &[&checkpoint, "episodes=1"],
        &out,
    )
    .unwrap();
    assert!(printed.contains("no return distribution"), "{printed}");

    // Stop at 200 env steps, then continue to 400: the same records, bitwise.
    let want = reproducible(&m);
    let split = dir.join("split");
    let _ = run_with(&script, &tiny_with(&["steps=200"]), &split).unwrap();
    let _ = run_with(&script, &full, &split).unwrap();
    assert_eq!(
        reproducible(&metrics(&split)),
        want,
        "continued run differs"
    );

    // The exploration noise reaches collection: without it the episodes differ.
    let quiet = dir.join("no_noise");
    let _ = run_with(&script, &tiny_with(&["steps=200", "expl_noise=0"]), &quiet).unwrap();
    let noisy: Vec<_> = kind(&m, "episode")
        .iter()
        .map(|r| r["train_return"].clone())
        .collect();
    let plain: Vec<_> = kind(&metrics(&quiet), "episode")
        .iter()
        .map(|r| r["train_return"].clone())
        .collect();
    assert_eq!(noisy[0], plain[0], "the random prefill episode is the same");
    assert_ne!(noisy[1], plain[1], "expl_noise did not change collection");

    // Resuming the Dreamer run as DRIVE is refused by its config.json.
    let err = run_with(&script, &tiny_with(&["behavior=drive"]), &reference).unwrap_err();
    assert!(
        err.contains("other settings") && err.contains(r#"behavior: "dreamer" -> "drive""#),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--set behavior=dreamer` turns a DRIVE script into its control; a
/// DRIVE-only setting changed from its default is an error with dreamer.
#[test]
fn set_behavior_selects_the_control_and_drive_settings_are_refused() {
    let dir = scratch("dreamer-set");
    let quick = repo().join("scripts/quick.rhai");
    let run = dir.join("run");
    let _ = run_with(
        &quick,
        &tiny_with(&[
            "behavior=dreamer",
            "agent.lambda=0.5",
            "steps=100",
            "eval_every=1000",
            "checkpoint_every=1000",
        ]),
        &run,
    )
    .unwrap();
    let m = metrics(&run);
    assert!(kind(&m, "train")[0].contains_key("lambda_return"), "{m:?}");
    // The control's own keys are settings like DRIVE's: --set reaches them.
    let config: Value =
        serde_json::from_slice(&std::fs::read(run.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["settings"]["agent"]["lambda"], 0.5, "{config}");
    // Left open, resolved by the actor's distribution: v1's 5 for the tanh-Normal.
    assert_eq!(config["settings"]["agent"]["init_std"], 5.0, "{config}");
    assert_eq!(
        config["settings"]["agent"]["actor_dist"], "tanh_normal",
        "{config}"
    );
    // With config.json made to read DRIVE's, the checkpoint's meta still
    // refuses to restore a Dreamer agent's run as DRIVE.
    let config_path = run.join("config.json");
    let mut config: Value = serde_json::from_slice(&std::fs::read(&config_path).unwrap()).unwrap();
    config["settings"]["behavior"] = Value::Null;
    config["settings"]["expl_noise"] = serde_json::json!(0.0);
    let agent = config["settings"]["agent"].as_object_mut().unwrap();
    for dreamer_only in [
        "lambda",
        "init_std",
        "mean_scale",
        "min_std",
        "eval_action",
        "actor_dist",
        "actor_entropy",
    ] {
        agent.remove(dreamer_only);
    }
    // ... and DRIVE's own agent settings at their defaults.
    for (key, value) in serde_json::json!({ "n": 1, "value_min_std": 0.001, "branching": true,
        "regularizer": true, "sample_rewards": true, "value_loss": "closed_form" })
    .as_object()
    .unwrap()
    {
        agent.insert(key.clone(), value.clone());
    }
    std::fs::write(&config_path, serde_json::to_vec(&config).unwrap()).unwrap();
    let err = run_with(
        &quick,
        &tiny_with(&["steps=200", "eval_every=1000", "checkpoint_every=1000"]),
        &run,
    )
    .unwrap_err();
    assert!(
        err.contains(r#"behavior: checkpoint has "dreamer", this run has "drive""#),
        "{err}"
    );
    let err = run_with(
        &quick,
        &tiny_with(&["behavior=dreamer", "agent.n=4"]),
        &dir.join("bad"),
    )
    .unwrap_err();
    assert!(err.contains("agent.n") && err.contains("dreamer"), "{err}");
    let err = run_with(&quick, &tiny_with(&["behavior=dreamr"]), &dir.join("typo")).unwrap_err();
    assert!(err.contains("dreamr"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

//! `scripts/bandit.rhai` end to end, and the learner's registrations are
//! documented. The learner's script fixtures (`tests/scripts/learner/*.rhai`)
//! run in the shared harness, `tests/script_fixtures.rs`.
//!
//! The runs reseed libtorch's global generator, so they hold one lock.

use drive::runtime::{Runtime, RuntimeOptions};
use std::path::PathBuf;
use std::sync::Mutex;

static RNG: Mutex<()> = Mutex::new(());

fn run_script(rel: &str, settings: &[&str], run_dir: &std::path::Path) -> rhai::Dynamic {
    drive::device::set_default_device(tch::Device::Cpu);
    drive::device::set_seed(0);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let rt = Runtime::new(RuntimeOptions {
        run_dir: Some(run_dir.to_path_buf()),
        settings: drive::settings::Settings::parse(settings).unwrap(),
        script_stem: Some("bandit".into()),
        ..Default::default()
    });
    rt.run_file(&root.join(rel))
        .unwrap_or_else(|e| panic!("{rel} failed:\n{e}"))
}

/// `scripts/bandit.rhai` at a small size: it runs and writes its plot.
#[test]
fn bandit_script_small() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("drive-bandit-small-{}", std::process::id()));
    let out = run_script("scripts/bandit.rhai", &["seeds=2", "steps=30"], &dir);
    let map = out.cast::<rhai::Map>();
    assert!(map.contains_key("drive") && map.contains_key("greedy"));
    assert!(dir.join("bandit.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The full Fig. 3 run (50 seeds x 1000 steps); not a test, run on demand:
/// `DRIVE_BANDIT_DIR=runs/bandit DRIVE_BANDIT_SET="critic=adam critic_lr=0.2" cargo test --test learner_scripts -- --ignored bandit_script_full --nocapture`.
#[test]
#[ignore]
fn bandit_script_full() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::var("DRIVE_BANDIT_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| std::env::temp_dir().join("drive-bandit"));
    let sets = std::env::var("DRIVE_BANDIT_SET").unwrap_or_default();
    let sets: Vec<&str> = sets.split_whitespace().collect();
    let _ = run_script("scripts/bandit.rhai", &sets, &dir);
}

/// Eq. 28 end to end: the experiment's average adjusted regret is, for both
/// methods, the mean over seeds of the environment's own `rho(T) / T` for the
/// arms each seed pulled, at every step.
#[test]
fn bandit_average_regret_is_eq_28() {
    use drive::behavior::bandit::experiment::{run, ExperimentConfig, Method};
    use drive::env::bandit::Bandit;
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    for method in [Method::Drive, Method::Greedy] {
        let cfg = ExperimentConfig {
            method,
            seeds: 3,
            first_seed: 5,
            steps: 40,
            ..Default::default()
        };
        let r = run(&cfg, &drive::behavior::utility::Utility::Exp).unwrap();
        for t in [0, 9, 39] {
            let want: f64 = r
                .arms
                .iter()
                .map(|pulls| {
                    Bandit::paper(0).cumulative_regret(&pulls[..=t]).unwrap() / (t + 1) as f64
                })
                .sum::<f64>()
                / 3.0;
            let got = r.average_regret[t];
            assert!(
                (got - want).abs() < 1e-9,
                "{method:?} step {t}: {got} vs {want}"
            );
        }
        let visits: f64 = r.visitation.iter().map(|v| v[39]).sum();
        assert!((visits - 1.0).abs() < 1e-9);
    }
}

/// A short DRIVE run concentrates on the optimal arm a_4: over 10 seeds x 300
/// steps, a_4 takes the majority of the last 100 pulls (uniform play gives
/// 1/6; the earlier learner, whose p_psi started at N(0, 1) and followed
/// eq. 13 by Adam, put 0.0002 of the last 100 of 1000 pulls there). Ten
/// disjoint seed sets (first_seed 0, 10, .., 90) gave 0.66 to 0.96, so the
/// bound 0.5 is not tuned to this seed set.
#[test]
fn bandit_drive_short_run_prefers_the_optimal_arm() {
    use drive::behavior::bandit::experiment::{run, ExperimentConfig, ExperimentResult, Method};
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = ExperimentConfig {
        method: Method::Drive,
        seeds: 10,
        steps: 300,
        ..Default::default()
    };
    let r = run(&cfg, &drive::behavior::utility::Utility::Exp).unwrap();
    let share = ExperimentResult::tail_mean(&r.optimal_action, 100);
    assert!(share > 0.5, "a_4 share of the last 100 pulls: {share}");
    // The same seeds give the same run.
    let again = run(&cfg, &drive::behavior::utility::Utility::Exp).unwrap();
    assert_eq!(r.arms, again.arms);
}

/// `drive doc` documents every learner function, and says for each utility
/// transform whether it is a likelihood or a risk functional.
#[test]
fn learner_functions_are_documented() {
    let rt = Runtime::new(RuntimeOptions::default());
    let docs = drive::script::docs::functions(rt.engine());
    let ours = [
        "world_model",
        "train_step",
        "evaluate",
        "last_posterior",
        "observe",
        "init_state",
        "filter",
        "decode",
        "agent",
        "behavior_step",
        "act",
        "return_dist",
        "set_utility",
        "utility",
        "log_u",
        "criterion",
        "entropic_risk",
        "bandit_experiment",
        "bandit_plot",
        "latent",
        "parameters",
    ];
    for name in ours {
        let found: Vec<_> = docs.iter().filter(|f| f.name == name).collect();
        assert!(!found.is_empty(), "{name} is not registered");
        for f in found {
            assert!(
                !f.doc_comments.is_empty(),
                "{} has no doc comment",
                f.signature
            );
        }
    }
    let text = |name: &str| -> String {
        docs.iter()
            .filter(|f| f.name == name)
            .flat_map(|f| f.doc_comments.clone())
            .collect::<Vec<_>>()
            .join(" ")
    };
    for f in docs.iter().filter(|f| f.name == "utility") {
        assert!(
            f.doc_comments.join(" ").contains("likelihood"),
            "{} does not say it is a likelihood",
            f.signature
        );
    }
    assert!(text("criterion").contains("risk functional"));
    assert!(text("entropic_risk").contains("risk functional"));
}

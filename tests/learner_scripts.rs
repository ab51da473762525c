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
        settings: drive::script::context::Settings::parse(settings).unwrap(),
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
/// `DRIVE_BANDIT_DIR=runs/bandit DRIVE_BANDIT_SET="critic_lr=0.5" cargo test --test learner_scripts -- --ignored bandit_script_full --nocapture`.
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

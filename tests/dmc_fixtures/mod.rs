//! What `dmc_parity` and `dmc_reset` share: the 15 tasks, and the fixtures
//! `tools/gen_dmc_golden.py` wrote from dm_control into `tests/fixtures/dmc/`.

#![allow(dead_code, unused_macros)]

use std::path::PathBuf;

use serde_json::Value;

/// The folder of the dm_control fixtures.
pub fn fixture_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dmc")
}

/// The fixture `<task>.json`, parsed.
pub fn read_fixture(task: &str) -> anyhow::Result<Value> {
    use anyhow::Context;
    let path = fixture_dir().join(format!("{task}.json"));
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Calls `$make! { test_name => "task", ... }` with every task of the suite,
/// so each test file makes one test per task from its own macro.
macro_rules! for_every_task {
    ($make:ident) => {
        $make! {
            walker_stand => "walker-stand",
            walker_walk => "walker-walk",
            walker_run => "walker-run",
            cheetah_run => "cheetah-run",
            cartpole_balance => "cartpole-balance",
            cartpole_swingup => "cartpole-swingup",
            pendulum_swingup => "pendulum-swingup",
            reacher_easy => "reacher-easy",
            reacher_hard => "reacher-hard",
            finger_spin => "finger-spin",
            finger_turn_easy => "finger-turn_easy",
            finger_turn_hard => "finger-turn_hard",
            ball_in_cup_catch => "ball_in_cup-catch",
            quadruped_walk => "quadruped-walk",
            quadruped_run => "quadruped-run",
        }
    };
}

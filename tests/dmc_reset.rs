//! Reset distributions match dm_control's definitions.
//!
//! The fixtures of `tools/gen_dmc_golden.py` hold statistics of 200
//! dm_control resets per task (mean, std, min, max of every qpos and qvel
//! entry and of the model fields a reset draws). Our generator is not
//! numpy's stream, so draws differ one by one; their laws must not. Here
//! many Rust resets are sampled and, entry by entry:
//! - constant entries must equal dm_control's constant;
//! - means must agree within 5 standard errors of the difference;
//! - stds must agree within 35% (about 5 standard errors at these sizes);
//! - the Rust range must sit inside dm_control's observed range widened by
//!   a quarter of its span plus 1.5 stds (normal tails, and the skewed
//!   laws left by physics at reset, reach a little further with more
//!   samples; hard bounds are checked exactly below).
//!
//! Besides, the domains' own definitions are checked exactly where they
//! give hard bounds (uniform ranges, unit quaternions, contact-free starts).

use std::path::Path;

use drive::env::dmc::{make, DmcEnv, DmcOptions, ObsMode};
use drive::env::Env;
use serde_json::Value;

const SAMPLES: usize = 300;

fn fixture(task: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/fixtures/dmc/{task}.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn env(task: &str, seed: u64) -> DmcEnv {
    make(
        task,
        DmcOptions {
            obs: ObsMode::Dict,
            seed,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Rows of (qpos, qvel, model fields...) per reset, keyed as in the fixture.
fn sample(task: &str, keys: &[String], n: usize) -> Vec<Vec<Vec<f64>>> {
    let mut e = env(task, 12345);
    let mut rows = vec![Vec::new(); keys.len()];
    for _ in 0..n {
        e.reset().unwrap();
        let p = e.physics();
        for (k, key) in keys.iter().enumerate() {
            let v = match key.as_str() {
                "qpos" => p.qpos().to_vec(),
                "qvel" => p.qvel().to_vec(),
                other => {
                    let (field, name) = other.split_once(':').unwrap();
                    p.model_field(field, name).unwrap()
                }
            };
            rows[k].push(v);
        }
    }
    rows
}

struct Stats {
    mean: f64,
    std: f64,
    min: f64,
    max: f64,
}

fn stats(values: impl Iterator<Item = f64>) -> Stats {
    let v: Vec<f64> = values.collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    Stats {
        mean,
        std: var.sqrt(),
        min: v.iter().cloned().fold(f64::INFINITY, f64::min),
        max: v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Compares every entry with dm_control's statistics; returns the largest
/// mean difference in standard errors, for the log.
fn compare(task: &str) -> f64 {
    let fx = fixture(task);
    let rs = &fx["reset_stats"];
    let dm_n = rs["samples"].as_f64().unwrap();
    let fields = rs["fields"].as_object().unwrap();
    let keys: Vec<String> = fields.keys().cloned().collect();
    let rows = sample(task, &keys, SAMPLES);
    let mut worst_z: f64 = 0.0;
    for (k, key) in keys.iter().enumerate() {
        let f = &fields[key];
        let (dm_mean, dm_std, dm_min, dm_max) =
            (floats(&f["mean"]), floats(&f["std"]), floats(&f["min"]), floats(&f["max"]));
        assert_eq!(rows[k][0].len(), dm_mean.len(), "{task}: size of {key}");
        for d in 0..dm_mean.len() {
            let s = stats(rows[k].iter().map(|r| r[d]));
            let what = format!(
                "{task}: {key}[{d}] rust mean {:.5} std {:.5} [{:.4}, {:.4}] vs dm_control mean {:.5} std {:.5} [{:.4}, {:.4}]",
                s.mean, s.std, s.min, s.max, dm_mean[d], dm_std[d], dm_min[d], dm_max[d]
            );
            if dm_std[d] < 1e-9 {
                assert!((s.mean - dm_mean[d]).abs() < 1e-6 && s.std < 1e-6, "constant entry differs: {what}");
                continue;
            }
            let se = (dm_std[d].powi(2) / dm_n + s.std.powi(2) / SAMPLES as f64).sqrt();
            let z = (s.mean - dm_mean[d]).abs() / se;
            worst_z = worst_z.max(z);
            assert!(z < 5.0, "mean differs by {z:.1} standard errors: {what}");
            let ratio = s.std / dm_std[d];
            assert!((0.65..1.35).contains(&ratio), "std ratio {ratio:.2}: {what}");
            // Tails after physics (cheetah settles for 200 steps) reach a
            // little further than dm_control's 200 draws did.
            let slack = 0.25 * (dm_max[d] - dm_min[d]) + 1.5 * dm_std[d];
            assert!(
                s.min >= dm_min[d] - slack && s.max <= dm_max[d] + slack,
                "range outside dm_control's: {what}"
            );
        }
    }
    println!("{task}: {} entries compared over {SAMPLES} resets, worst mean difference {worst_z:.2} SE", {
        rows.iter().map(|r| r[0].len()).sum::<usize>()
    });
    worst_z
}

macro_rules! distribution {
    ($($test:ident => $task:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                compare($task);
            }
        )*
    };
}

distribution! {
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

/// The hard bounds of the definitions, on many resets.
#[test]
fn definitions_hold_exactly() {
    let pi = std::f64::consts::PI;
    // cartpole-balance: cart U(-0.1, 0.1), pole U(-0.034, 0.034).
    let mut e = env("cartpole-balance", 1);
    for _ in 0..500 {
        e.reset().unwrap();
        let q = e.physics().qpos();
        assert!((-0.1..0.1).contains(&q[0]) && (-0.034..0.034).contains(&q[1]), "{q:?}");
    }
    // pendulum: angle U(-pi, pi).
    let mut e = env("pendulum-swingup", 1);
    for _ in 0..500 {
        e.reset().unwrap();
        assert!((-pi..pi).contains(&e.physics().qpos()[0]));
    }
    // walker: every limited joint inside its range, rooty in [-pi, pi].
    let mut e = env("walker-walk", 1);
    for _ in 0..200 {
        e.reset().unwrap();
        let p = e.physics();
        let m = p.model();
        for j in 0..m.ffi().njnt as usize {
            let v = p.joint_qpos(j)[0];
            if m.jnt_limited()[j] {
                let [lo, hi] = m.jnt_range()[j];
                assert!(v >= lo && v <= hi, "joint {j} = {v} outside [{lo}, {hi}]");
            } else {
                assert!((-pi..=pi).contains(&v) || v == 0.0, "joint {j} = {v}");
            }
        }
    }
    // reacher: target at radius U(0.05, 0.2), size 0.05 (easy) / 0.015 (hard).
    for (task, size) in [("reacher-easy", 0.05), ("reacher-hard", 0.015)] {
        let mut e = env(task, 1);
        for _ in 0..200 {
            e.reset().unwrap();
            let p = e.physics();
            let pos = p.model_field("geom_pos", "target").unwrap();
            let r = (pos[0] * pos[0] + pos[1] * pos[1]).sqrt();
            assert!((0.05 - 1e-12..=0.2 + 1e-12).contains(&r), "{task}: radius {r}");
            assert_eq!(p.model_field("geom_size", "target").unwrap()[0], size);
        }
    }
    // ball_in_cup: ball x U(-0.2, 0.2), z U(0.2, 0.5), no contacts.
    let mut e = env("ball_in_cup-catch", 1);
    for _ in 0..200 {
        e.reset().unwrap();
        let p = e.physics();
        let q = p.qpos();
        assert!((-0.2..0.2).contains(&q[2]) && (0.2..0.5).contains(&q[3]), "{q:?}");
        assert_eq!(p.data().ncon(), 0);
    }
    // quadruped: unit root quaternion, no contacts at the start, and the
    // orientation uniform: E[q_i^2] = 1/4 for every component.
    let mut e = env("quadruped-walk", 1);
    let mut sq = [0.0; 4];
    let n = 400;
    for _ in 0..n {
        e.reset().unwrap();
        let p = e.physics();
        let quat = &p.qpos()[3..7];
        let norm: f64 = quat.iter().map(|x| x * x).sum();
        assert!((norm - 1.0).abs() < 1e-9);
        for (s, q) in sq.iter_mut().zip(quat) {
            *s += q * q / n as f64;
        }
        assert_eq!(p.data().ncon(), 0);
    }
    for s in sq {
        // Var(q_i^2) = E[q^4] - 1/16 = 1/8 - 1/16 for a uniform unit 4-vector: SE 0.0125.
        assert!((s - 0.25).abs() < 0.06, "E[q^2] = {s}");
    }
}

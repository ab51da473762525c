//! Reset distributions match dm_control's definitions.
//!
//! The fixtures of `tools/gen_dmc_golden.py` hold statistics of 200
//! dm_control resets per task (mean, std, min, max of every qpos and qvel
//! entry and of the model fields a reset draws), and the 200 resets
//! themselves (`resets/<task>.json`). Our generator is not numpy's stream,
//! so draws differ one by one; their laws must not. Here many Rust resets
//! are sampled and, entry by entry:
//! - constant entries must equal dm_control's constant;
//! - means must agree within 5 standard errors of the difference;
//! - the two samples must pass a two-sample Kolmogorov-Smirnov test (the
//!   whole law, tails and range included) and a bootstrap test of their
//!   std ratio (the spread, where KS has little power at 200 draws), each
//!   at level `ALPHA / entries`.
//!
//! False alarms: the tests are Bonferroni-corrected, so a task whose laws
//! do match fails them with probability below `2 * ALPHA` (2e-4), whatever
//! the reset seed, heavy-tailed entries included (cheetah-run's joints
//! after 200 settling steps). The fixed tolerances these tests replace (a
//! std ratio within 35%, a range widened by a heuristic slack) had no
//! stated rate and failed on some seeds. Hard bounds are checked exactly
//! below.
//!
//! Besides, the domains' own definitions are checked exactly where they
//! give hard bounds (uniform ranges, unit quaternions, contact-free starts).

#[macro_use]
mod dmc_fixtures;

use std::path::Path;

use drive::env::dmc::{make, DmcEnv, DmcOptions, ObsMode};
use drive::env::Env;
use serde_json::Value;

const SAMPLES: usize = 300;
/// The false-alarm rate of each test (KS, std ratio) over all the entries
/// of one task.
const ALPHA: f64 = 1e-4;
/// Bootstrap resamples for the std ratio's standard error.
const BOOTSTRAP: usize = 400;
/// The seed of the Rust resets the task tests draw.
const RESET_SEED: u64 = 12345;

fn fixture(task: &str) -> Value {
    dmc_fixtures::read_fixture(task).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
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

/// dm_control's resets: per key of the fixture, one row per reset.
fn dm_resets(task: &str) -> serde_json::Map<String, Value> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/fixtures/dmc/resets/{task}.json"));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v["fields"].as_object().unwrap().clone()
}

/// Entry `d` of every row of `rows` (a fixture's list of rows).
fn column(rows: &Value, d: usize) -> Vec<f64> {
    rows.as_array()
        .unwrap()
        .iter()
        .map(|r| r[d].as_f64().unwrap())
        .collect()
}

/// The two-sample Kolmogorov-Smirnov statistic: the largest gap between
/// the two empirical distribution functions (ties stepped together).
fn ks_statistic(a: &[f64], b: &[f64]) -> f64 {
    let mut a = a.to_vec();
    let mut b = b.to_vec();
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (n, m) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / n - j as f64 / m).abs());
    }
    d
}

/// P(D >= d) for samples of sizes `n` and `m` of one law: the Kolmogorov
/// distribution with Stephens' small-sample correction (conservative with
/// ties, as atoms at joint limits make).
fn ks_p_value(d: f64, n: usize, m: usize) -> f64 {
    let ne = (n * m) as f64 / (n + m) as f64;
    let lambda = (ne.sqrt() + 0.12 + 0.11 / ne.sqrt()) * d;
    if lambda < 0.2 {
        return 1.0;
    }
    let q: f64 = (1..=100)
        .map(|k| {
            let k = k as f64;
            let sign = if k as i64 % 2 == 1 { 1.0 } else { -1.0 };
            sign * (-2.0 * k * k * lambda * lambda).exp()
        })
        .sum();
    (2.0 * q).clamp(0.0, 1.0)
}

fn std_of(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt()
}

/// The two-sided p-value of `log(std(a) / std(b)) = 0`, its standard error
/// from `BOOTSTRAP` resamples of each sample (valid under heavy tails,
/// unlike a fixed ratio or an F test), by the normal approximation.
fn std_ratio_p_value(a: &[f64], b: &[f64], rng: &mut rand::rngs::StdRng) -> f64 {
    use rand::Rng;
    let observed = (std_of(a) / std_of(b)).ln();
    let mut resample = |v: &[f64]| -> Vec<f64> {
        (0..v.len())
            .map(|_| v[rng.random_range(0..v.len())])
            .collect()
    };
    let logs: Vec<f64> = (0..BOOTSTRAP)
        .map(|_| (std_of(&resample(a)) / std_of(&resample(b))).ln())
        .filter(|x| x.is_finite())
        .collect();
    let se = std_of(&logs);
    if se.is_nan() || se <= 0.0 {
        return if observed == 0.0 { 1.0 } else { 0.0 };
    }
    2.0 * normal_tail(observed.abs() / se)
}

/// P(Z > z) for a standard Normal (Abramowitz-Stegun 7.1.26 erfc, error < 1.5e-7).
fn normal_tail(z: f64) -> f64 {
    let x = z / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    0.5 * poly * (-x * x).exp()
}

/// Rows of (qpos, qvel, model fields...) per reset, keyed as in the fixture.
fn sample(task: &str, keys: &[String], n: usize, seed: u64) -> Vec<Vec<Vec<f64>>> {
    let mut e = env(task, seed);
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
fn compare(task: &str, seed: u64) -> f64 {
    use rand::SeedableRng;
    let fx = fixture(task);
    let rs = &fx["reset_stats"];
    let dm_n = rs["samples"].as_f64().unwrap();
    let fields = rs["fields"].as_object().unwrap();
    let dm_rows = dm_resets(task);
    let keys: Vec<String> = fields.keys().cloned().collect();
    let rows = sample(task, &keys, SAMPLES, seed);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    // Bonferroni: the level of each entry's test.
    let entries: usize = keys.iter().map(|k| floats(&fields[k]["std"]).len()).sum();
    let level = ALPHA / entries as f64;
    let mut worst_z: f64 = 0.0;
    for (k, key) in keys.iter().enumerate() {
        let f = &fields[key];
        let (dm_mean, dm_std, dm_min, dm_max) = (
            floats(&f["mean"]),
            floats(&f["std"]),
            floats(&f["min"]),
            floats(&f["max"]),
        );
        assert_eq!(rows[k][0].len(), dm_mean.len(), "{task}: size of {key}");
        for d in 0..dm_mean.len() {
            let s = stats(rows[k].iter().map(|r| r[d]));
            let what = format!(
                "{task}: {key}[{d}] rust mean {:.5} std {:.5} [{:.4}, {:.4}] vs dm_control mean {:.5} std {:.5} [{:.4}, {:.4}]",
                s.mean, s.std, s.min, s.max, dm_mean[d], dm_std[d], dm_min[d], dm_max[d]
            );
            if dm_std[d] < 1e-9 {
                assert!(
                    (s.mean - dm_mean[d]).abs() < 1e-6 && s.std < 1e-6,
                    "constant entry differs: {what}"
                );
                continue;
            }
            let se = (dm_std[d].powi(2) / dm_n + s.std.powi(2) / SAMPLES as f64).sqrt();
            let z = (s.mean - dm_mean[d]).abs() / se;
            worst_z = worst_z.max(z);
            assert!(z < 5.0, "mean differs by {z:.1} standard errors: {what}");
            let ours: Vec<f64> = rows[k].iter().map(|r| r[d]).collect();
            let theirs = column(&dm_rows[key], d);
            let ks = ks_statistic(&ours, &theirs);
            let p = ks_p_value(ks, ours.len(), theirs.len());
            assert!(
                p >= level,
                "two-sample KS test fails (D = {ks:.3}, p = {p:.2e} < {level:.1e}): {what}"
            );
            let p = std_ratio_p_value(&ours, &theirs, &mut rng);
            assert!(
                p >= level,
                "std ratio {:.2} differs from 1 (bootstrap p = {p:.2e} < {level:.1e}): {what}",
                s.std / dm_std[d]
            );
        }
    }
    println!(
        "{task}: {} entries compared over {SAMPLES} resets, worst mean difference {worst_z:.2} SE",
        { rows.iter().map(|r| r[0].len()).sum::<usize>() }
    );
    worst_z
}

macro_rules! distribution {
    ($($test:ident => $task:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                compare($task, RESET_SEED);
            }
        )*
    };
}

for_every_task!(distribution);

/// The tests at their stated level: on two samples of one heavy-tailed law
/// they reject at about that rate, and they catch a 1.6x wider law.
#[test]
fn two_sample_tests_hold_their_level_and_have_power() {
    use rand::SeedableRng;
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    // Student-t with 3 degrees of freedom: heavy tails, as cheetah's qpos[6].
    let mut t3 = |scale: f64, n: usize| -> Vec<f64> {
        (0..n)
            .map(|_| {
                let z: f64 =
                    rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
                let chi2: f64 = (0..3)
                    .map(|_| {
                        let g: f64 =
                            rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
                        g * g
                    })
                    .sum();
                scale * z / (chi2 / 3.0).sqrt()
            })
            .collect()
    };
    let trials = 300;
    let (mut ks_alarms, mut ratio_alarms, mut ks_hits, mut ratio_hits) = (0, 0, 0, 0);
    let mut boot = rand::rngs::StdRng::seed_from_u64(6);
    for _ in 0..trials {
        let (a, b) = (t3(1.0, SAMPLES), t3(1.0, 200));
        ks_alarms += (ks_p_value(ks_statistic(&a, &b), a.len(), b.len()) < 0.05) as usize;
        ratio_alarms += (std_ratio_p_value(&a, &b, &mut boot) < 0.05) as usize;
        let wide = t3(1.6, SAMPLES);
        ks_hits += (ks_p_value(ks_statistic(&wide, &b), wide.len(), b.len()) < 0.05) as usize;
        ratio_hits += (std_ratio_p_value(&wide, &b, &mut boot) < 0.05) as usize;
    }
    let rate = |k: usize| k as f64 / trials as f64;
    println!(
        "at level 0.05: false alarms KS {:.3}, std ratio {:.3}; power against 1.6x: KS {:.3}, std ratio {:.3}",
        rate(ks_alarms), rate(ratio_alarms), rate(ks_hits), rate(ratio_hits)
    );
    // Binomial(300, 0.05) stays in [0.01, 0.10] but with probability < 1e-4.
    assert!(
        rate(ks_alarms) <= 0.10,
        "KS false alarms {}",
        rate(ks_alarms)
    );
    assert!(
        (0.01..=0.10).contains(&rate(ratio_alarms)),
        "std-ratio false alarms {}",
        rate(ratio_alarms)
    );
    assert!(rate(ks_hits) > 0.5 && rate(ratio_hits) > 0.5, "no power");
    // Identical samples, a shifted one.
    let a = t3(1.0, 100);
    assert_eq!(ks_statistic(&a, &a), 0.0);
    let shifted: Vec<f64> = a.iter().map(|x| x + 100.0).collect();
    assert_eq!(ks_statistic(&a, &shifted), 1.0);
    assert!(ks_p_value(1.0, 100, 100) < 1e-20);
}

/// cheetah-run's heavy-tailed joints pass on other reset seeds too: the
/// fixed range slack failed on these (`qvel[6]` at seeds 2, 24 and 30,
/// `qvel[4]` at 30; of seeds 1..=45, all of which these tests pass).
#[test]
fn cheetah_run_passes_for_other_reset_seeds() {
    for seed in [2, 24, 30] {
        compare("cheetah-run", seed);
    }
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
        assert!(
            (-0.1..0.1).contains(&q[0]) && (-0.034..0.034).contains(&q[1]),
            "{q:?}"
        );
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
            assert!(
                (0.05 - 1e-12..=0.2 + 1e-12).contains(&r),
                "{task}: radius {r}"
            );
            assert_eq!(p.model_field("geom_size", "target").unwrap()[0], size);
        }
    }
    // ball_in_cup: ball x U(-0.2, 0.2), z U(0.2, 0.5), no contacts.
    let mut e = env("ball_in_cup-catch", 1);
    for _ in 0..200 {
        e.reset().unwrap();
        let p = e.physics();
        let q = p.qpos();
        assert!(
            (-0.2..0.2).contains(&q[2]) && (0.2..0.5).contains(&q[3]),
            "{q:?}"
        );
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

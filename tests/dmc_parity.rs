//! Parity with dm_control 1.0.50: replays the golden fixtures written by
//! `tools/gen_dmc_golden.py` (dm_control's own reset state, a fixed action
//! sequence partly outside the action bounds, per-step rewards, discounts,
//! observations and 64x64 frames) and checks the specs, rewards and
//! observations within 1e-6 at every step and the frames pixel for pixel.
//!
//! Run `cargo test --test dmc_parity -- --nocapture` to see the maxima.

#[macro_use]
mod dmc_fixtures;

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use dmc_fixtures::fixture_dir;
use drive::env::dmc::physics::PhysicsState;
use drive::env::dmc::{make, DmcOptions, ObsMode};
use drive::env::{Env, Frame, TimeStep};
use serde_json::Value;

const TOLERANCE: f64 = 1e-6;

fn floats(v: &Value) -> Result<Vec<f64>> {
    v.as_array()
        .ok_or_else(|| anyhow!("expected an array, got {v}"))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| anyhow!("expected a number, got {x}"))
        })
        .collect()
}

fn field<'a>(v: &'a Value, key: &str) -> Result<&'a Value> {
    v.get(key).ok_or_else(|| anyhow!("fixture has no {key:?}"))
}

/// Largest absolute differences seen in one replay.
#[derive(Debug, Default)]
struct Maxima {
    reward: f64,
    obs: f64,
    /// Time steps whose observations were compared.
    obs_steps: usize,
    frames: usize,
    differing_pixels: usize,
}

/// The largest absolute difference, NaN when any difference is NaN (a NaN
/// on either side), so that `d <= TOLERANCE` fails on it: `f64::max` would
/// drop the NaN and report 0.
fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, |m, d| {
            if d.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.max(d)
            }
        })
}

/// Whether a difference passes (what the replay asserts).
fn within_tolerance(d: f64) -> bool {
    d <= TOLERANCE
}

#[test]
fn a_nan_observation_is_a_difference() {
    assert!(!within_tolerance(max_abs(
        &[0.5, f64::NAN, 0.1],
        &[0.5, 0.2, 0.1]
    )));
    assert!(!within_tolerance(max_abs(&[0.5, 0.2], &[f64::NAN, 0.2])));
    assert!(!within_tolerance(max_abs(&[f64::NAN], &[f64::NAN])));
    assert!(within_tolerance(max_abs(&[0.5, 0.2], &[0.5, 0.2])));
    assert_eq!(max_abs(&[1.0, 2.0], &[1.5, 2.0]), 0.5);
}

fn compare_obs(step: usize, ts: &TimeStep, want: &Value, maxima: &mut Maxima) -> Result<()> {
    let want = want
        .as_array()
        .ok_or_else(|| anyhow!("observations[{step}] is not a list"))?;
    let got = &ts.observation.fields;
    assert_eq!(
        got.len(),
        want.len(),
        "step {step}: number of observation fields"
    );
    for ((name, arr), w) in got.iter().zip(want) {
        let wname = w[0].as_str().unwrap_or_default();
        assert_eq!(name, wname, "step {step}: observation order");
        let wdata = floats(&w[1])?;
        if name == &got[0].0 {
            maxima.obs_steps += 1;
        }
        assert_eq!(arr.data.len(), wdata.len(), "step {step}: size of {name}");
        let d = max_abs(&arr.data, &wdata);
        maxima.obs = if d.is_nan() { d } else { maxima.obs.max(d) };
        assert!(
            within_tolerance(d),
            "step {step}: observation {name} differs by {d:e}\n  rust {:?}\n  dm_control {:?}",
            arr.data,
            wdata
        );
    }
    Ok(())
}

fn compare_frame(step: usize, got: &Frame, path: &Path, maxima: &mut Maxima) -> Result<()> {
    let want = Frame::load_png(path)?;
    assert_eq!(
        (got.width, got.height),
        (want.width, want.height),
        "frame size"
    );
    let differing = got
        .rgb
        .chunks(3)
        .zip(want.rgb.chunks(3))
        .filter(|(a, b)| a != b)
        .count();
    maxima.frames += 1;
    maxima.differing_pixels = maxima.differing_pixels.max(differing);
    if differing > 0 {
        let out = std::env::temp_dir().join(format!(
            "drive-parity-{}",
            path.file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("frame.png")
        ));
        got.save_png(&out)?;
        panic!(
            "step {step}: {differing} of {} pixels differ from {} (ours written to {})",
            got.width * got.height,
            path.display(),
            out.display()
        );
    }
    Ok(())
}

fn replay(task: &str) -> Result<Maxima> {
    let path = fixture_dir().join(format!("{task}.json"));
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading {}; run tools/gen_dmc_golden.py", path.display()))?;
    let fx: Value = serde_json::from_str(&text)?;
    let seed = field(&fx, "seed")?.as_u64().unwrap_or(0);
    let mut env = make(
        task,
        DmcOptions {
            obs: ObsMode::Dict,
            action_repeat: 1,
            seed,
            ..Default::default()
        },
    )?;

    // Specs: timing, episode length, action bounds, observation layout, camera.
    let ct = field(&fx, "control_timestep")?.as_f64().unwrap();
    assert!(
        (env.control_timestep() - ct).abs() < 1e-12,
        "control timestep"
    );
    assert_eq!(
        env.step_limit(),
        field(&fx, "step_limit")?.as_f64().unwrap(),
        "step limit"
    );
    let spec = env.action_spec();
    assert_eq!(
        spec.minimum,
        floats(field(&fx, "action_minimum")?)?,
        "action minimum"
    );
    assert_eq!(
        spec.maximum,
        floats(field(&fx, "action_maximum")?)?,
        "action maximum"
    );
    let want_obs: Vec<(String, Vec<usize>)> = field(&fx, "observation_spec")?
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let shape = e[1]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize);
            (e[0].as_str().unwrap().to_string(), shape.collect())
        })
        .collect();
    assert_eq!(env.observation_fields(), want_obs, "observation spec");
    let camera = field(&fx, "pixel_camera")?.as_i64().unwrap();
    assert_eq!(env.pixel_camera(), camera, "pixel camera");

    // dm_control's reset state and the model fields it drew.
    let s = field(&fx, "state")?;
    let state = PhysicsState {
        time: field(s, "time")?.as_f64().unwrap(),
        qpos: floats(field(s, "qpos")?)?,
        qvel: floats(field(s, "qvel")?)?,
        act: floats(field(s, "act")?)?,
        qacc_warmstart: floats(field(s, "qacc_warmstart")?)?,
    };
    let model_fields: Vec<(String, String, Vec<f64>)> = field(&fx, "model_fields")?
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            Ok((
                e[0].as_str().unwrap().to_string(),
                e[1].as_str().unwrap().to_string(),
                floats(&e[2])?,
            ))
        })
        .collect::<Result<_>>()?;

    let mut maxima = Maxima::default();
    let observations = field(&fx, "observations")?;
    let frames = field(&fx, "frames")?;
    let check = |step: usize,
                 ts: &TimeStep,
                 env: &mut drive::env::dmc::DmcEnv,
                 maxima: &mut Maxima|
     -> Result<()> {
        if let Some(want) = observations.get(step.to_string()) {
            compare_obs(step, ts, want, maxima)?;
        }
        if let Some(file) = frames.get(step.to_string()).and_then(|f| f.as_str()) {
            let frame = env.render(64, 64, camera)?;
            compare_frame(step, &frame, &fixture_dir().join(file), maxima)?;
        }
        Ok(())
    };

    let ts = env.reset_to_state(&state, &model_fields)?;
    check(0, &ts, &mut env, &mut maxima)?;
    let actions = field(&fx, "actions")?.as_array().unwrap();
    let rewards = floats(field(&fx, "rewards")?)?;
    let discounts = floats(field(&fx, "discounts")?)?;
    let lasts = field(&fx, "last")?.as_array().unwrap();
    assert!(actions.len() >= 200, "fixture too short");
    for (i, a) in actions.iter().enumerate() {
        let step = i + 1;
        let ts = env.step(&floats(a)?)?;
        let r = ts.reward.expect("a step has a reward");
        let d = (r - rewards[i]).abs();
        maxima.reward = maxima.reward.max(d);
        assert!(
            d <= TOLERANCE,
            "step {step}: reward {r} vs dm_control {}",
            rewards[i]
        );
        assert_eq!(ts.discount, discounts[i], "step {step}: discount");
        assert_eq!(ts.last(), lasts[i].as_bool().unwrap(), "step {step}: last");
        check(step, &ts, &mut env, &mut maxima)?;
    }
    // Every step's observations, and a few frames, must have been compared.
    assert_eq!(
        maxima.obs_steps,
        actions.len() + 1,
        "observations compared at every step"
    );
    assert!(maxima.frames >= 3, "at least 3 frames compared");
    println!(
        "{task}: {} steps (reward sum {:.3}), max |reward diff| {:.3e}, max |obs diff| {:.3e} ({} steps), {} frames, max differing pixels {}",
        actions.len(), rewards.iter().sum::<f64>(), maxima.reward, maxima.obs, maxima.obs_steps, maxima.frames, maxima.differing_pixels
    );
    Ok(maxima)
}

macro_rules! parity {
    ($($test:ident => $task:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                replay($task).unwrap();
            }
        )*
    };
}

for_every_task!(parity);

/// The fixtures hold Python's shortest round-trip floats (17 digits); the
/// replay starts from them, so they must parse to the same bits. serde_json's
/// default parser is one ulp off on some of them (its `float_roundtrip`
/// feature is on for this): that ulp in the start state, amplified over 240
/// steps, was the quadruped's whole ~1e-11 parity gap.
#[test]
fn fixture_floats_parse_exactly() {
    let mut checked = 0;
    for task in [
        "walker-walk",
        "quadruped-walk",
        "cheetah-run",
        "cartpole-balance",
    ] {
        let path = fixture_dir().join(format!("{task}.json"));
        let text = std::fs::read_to_string(&path).unwrap();
        let fx: Value = serde_json::from_str(&text).unwrap();
        for key in ["qpos", "qvel", "qacc_warmstart"] {
            // The array's source text: the first `"key":[...]` (in "state").
            let open = format!("\"{key}\":[");
            let start = text.find(&open).unwrap() + open.len();
            let raw = &text[start..start + text[start..].find(']').unwrap()];
            let parsed = floats(&fx["state"][key]).unwrap();
            let tokens: Vec<&str> = raw.split(',').filter(|t| !t.is_empty()).collect();
            assert_eq!(tokens.len(), parsed.len(), "{task} {key}");
            for (tok, got) in tokens.iter().zip(parsed) {
                let exact: f64 = tok.parse().unwrap();
                assert_eq!(
                    got.to_bits(),
                    exact.to_bits(),
                    "{task} {key}: {tok} read as {got:?}"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 100);
}

/// The modes the agent sees, end to end, against dm_control's own wrappers
/// (`tools/gen_dmc_golden.py --modes`): flat observations under an action
/// repeat of 2 (rewards summed, stopping at the episode's end), through the
/// whole episode and one step past it, where the environment must start a
/// new episode (a first step without reward, discount 1); and 64x64 pixel
/// observations pixel for pixel.
fn replay_modes(task: &str) -> Result<()> {
    let path = fixture_dir().join(format!("modes/{task}.json"));
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {}; run tools/gen_dmc_golden.py --modes",
            path.display()
        )
    })?;
    let fx: Value = serde_json::from_str(&text)?;
    let seed = field(&fx, "seed")?.as_u64().unwrap_or(0);
    let repeat = field(&fx, "action_repeat")?.as_u64().unwrap() as usize;
    let s = field(&fx, "state")?;
    let state = PhysicsState {
        time: field(s, "time")?.as_f64().unwrap(),
        qpos: floats(field(s, "qpos")?)?,
        qvel: floats(field(s, "qvel")?)?,
        act: floats(field(s, "act")?)?,
        qacc_warmstart: floats(field(s, "qacc_warmstart")?)?,
    };
    let model_fields: Vec<(String, String, Vec<f64>)> = field(&fx, "model_fields")?
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            Ok((
                e[0].as_str().unwrap().to_string(),
                e[1].as_str().unwrap().to_string(),
                floats(&e[2])?,
            ))
        })
        .collect::<Result<_>>()?;
    let actions = field(&fx, "actions")?.as_array().unwrap();

    // Flat observations with the action repeat, to the end and past it.
    let mut env = make(
        task,
        DmcOptions {
            obs: ObsMode::Proprio,
            action_repeat: repeat,
            seed,
            ..Default::default()
        },
    )?;
    let want_spec = field(&fx, "observation_spec")?;
    let got_spec: Vec<(String, Vec<usize>)> = env.observation_fields();
    assert_eq!(got_spec.len(), 1, "{task}: one flat field");
    assert_eq!(got_spec[0].0, want_spec[0][0].as_str().unwrap());
    assert_eq!(
        got_spec[0].1[0] as u64,
        want_spec[0][1][0].as_u64().unwrap(),
        "{task}: flat size"
    );
    let observations = field(&fx, "observations")?.as_array().unwrap();
    let rewards = field(&fx, "rewards")?.as_array().unwrap();
    let discounts = field(&fx, "discounts")?.as_array().unwrap();
    let kinds = field(&fx, "step_types")?.as_array().unwrap();
    let flat_obs = |ts: &TimeStep| ts.observation.fields[0].1.data.clone();
    let ts = env.reset_to_state(&state, &model_fields)?;
    let d = max_abs(&flat_obs(&ts), &floats(&observations[0])?);
    assert!(
        within_tolerance(d),
        "{task}: reset observation differs by {d:e}"
    );
    let mut compared = 0;
    for (i, a) in actions.iter().enumerate() {
        let step = i + 1;
        let ts = env.step(&floats(a)?)?;
        let kind = match ts.step_type {
            drive::env::StepType::First => "first",
            drive::env::StepType::Mid => "mid",
            drive::env::StepType::Last => "last",
        };
        assert_eq!(
            kind,
            kinds[i].as_str().unwrap(),
            "{task}: agent step {step}: step type"
        );
        if kind == "first" {
            assert_eq!(
                ts.reward, None,
                "{task}: a new episode's first step has no reward"
            );
            assert_eq!(ts.discount, 1.0, "{task}: first step discount");
            continue;
        }
        assert_eq!(
            Some(ts.discount),
            discounts[i].as_f64(),
            "{task}: agent step {step}: discount"
        );
        if let Some(want) = observations.get(step) {
            let r = ts.reward.expect("a reward");
            let want_r = rewards[i].as_f64().unwrap();
            assert!(
                within_tolerance((r - want_r).abs()),
                "{task}: agent step {step}: reward {r} vs dm_control {want_r} (summed over {repeat})"
            );
            let d = max_abs(&flat_obs(&ts), &floats(want)?);
            assert!(
                within_tolerance(d),
                "{task}: agent step {step}: flat observation differs by {d:e}"
            );
            compared += 1;
        }
    }
    assert_eq!(
        kinds.last().and_then(Value::as_str),
        Some("first"),
        "{task}: past the end"
    );
    assert!(compared >= 100, "{task}: {compared} steps compared");

    // Pixel observations, from the same reset state.
    let mut env = make(
        task,
        DmcOptions {
            obs: ObsMode::Pixels,
            size: 64,
            action_repeat: repeat,
            seed,
            ..Default::default()
        },
    )?;
    assert_eq!(
        env.pixel_camera(),
        field(&fx, "pixel_camera")?.as_i64().unwrap()
    );
    let frames = field(&fx, "frames")?;
    let mut maxima = Maxima::default();
    let mut ts = env.reset_to_state(&state, &model_fields)?;
    let last_frame = frames
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.parse::<usize>().unwrap())
        .max()
        .unwrap();
    for (i, a) in actions.iter().enumerate().take(last_frame + 1) {
        if let Some(file) = frames.get(i.to_string()).and_then(Value::as_str) {
            let frame = ts.observation.pixels.as_ref().expect("pixel observations");
            compare_frame(
                i,
                frame,
                &fixture_dir().join("modes").join(file),
                &mut maxima,
            )?;
        }
        ts = env.step(&floats(a)?)?;
    }
    assert_eq!(
        maxima.frames,
        frames.as_object().unwrap().len(),
        "{task}: frames compared"
    );
    println!(
        "{task}: flat observations and rewards at {compared} agent steps of {repeat}, the episode's end and the reset after it, {} pixel frames",
        maxima.frames
    );
    Ok(())
}

macro_rules! modes_parity {
    ($($test:ident => $task:literal),* $(,)?) => {
        $(
            #[test]
            fn $test() {
                replay_modes($task).unwrap();
            }
        )*
    };
}

modes_parity! {
    modes_cartpole_swingup => "cartpole-swingup",
    modes_walker_walk => "walker-walk",
    modes_quadruped_run => "quadruped-run",
}

//! The wrappers around the suite tasks: pixels, proprio flattening, action
//! repeat, seeding, rendering, bad input, and the vector of environments.

use drive::env::dmc::{flatten, make, DmcEnv, DmcOptions, ObsMode};
use drive::env::vector::VecEnv;
use drive::env::{Env, Frame, StepType, TimeStep};

fn opts(obs: ObsMode, seed: u64) -> DmcOptions {
    DmcOptions {
        obs,
        seed,
        ..Default::default()
    }
}

fn actions(dim: usize, steps: usize, seed: u64) -> Vec<Vec<f64>> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..steps)
        .map(|_| (0..dim).map(|_| rng.random_range(-1.2..1.2)).collect())
        .collect()
}

fn same(a: &TimeStep, b: &TimeStep) {
    assert_eq!(a.step_type, b.step_type);
    assert_eq!(a.reward, b.reward);
    assert_eq!(a.discount, b.discount);
    assert_eq!(a.observation.fields, b.observation.fields);
    assert_eq!(a.observation.pixels, b.observation.pixels);
}

#[test]
fn pixels_come_from_the_task_camera_at_the_chosen_size() {
    let mut e = make(
        "quadruped-run",
        DmcOptions {
            size: 48,
            ..opts(ObsMode::Pixels, 2)
        },
    )
    .unwrap();
    assert_eq!(e.pixel_camera(), 2, "quadruped uses camera 2");
    let ts = e.reset().unwrap();
    let px = ts.observation.pixels.clone().unwrap();
    assert_eq!((px.width, px.height, px.rgb.len()), (48, 48, 48 * 48 * 3));
    assert_eq!(px, e.render(48, 48, 2).unwrap());
    assert_ne!(px, e.render(48, 48, 0).unwrap());
    // The dict stays available beside the pixels.
    assert_eq!(ts.observation.fields.len(), 5);
    let w = make("walker-walk", opts(ObsMode::Pixels, 0)).unwrap();
    assert_eq!(w.pixel_camera(), 0);
    let c = make(
        "walker-walk",
        DmcOptions {
            camera: Some(1),
            ..opts(ObsMode::Pixels, 0)
        },
    )
    .unwrap();
    assert_eq!(c.pixel_camera(), 1);
}

#[test]
fn proprio_is_the_dict_flattened_in_order() {
    let mut d = make("finger-turn_hard", opts(ObsMode::Dict, 3)).unwrap();
    let mut p = make("finger-turn_hard", opts(ObsMode::Proprio, 3)).unwrap();
    let (td, tp) = (d.reset().unwrap(), p.reset().unwrap());
    let names: Vec<&str> = td
        .observation
        .fields
        .iter()
        .map(|(k, _)| k.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "position",
            "velocity",
            "touch",
            "target_position",
            "dist_to_target"
        ]
    );
    let manual: Vec<f64> = td
        .observation
        .fields
        .iter()
        .flat_map(|(_, a)| a.data.clone())
        .collect();
    assert_eq!(tp.observation.fields.len(), 1);
    assert_eq!(tp.observation.fields[0].0, "observations");
    assert_eq!(tp.observation.fields[0].1.data, manual);
    assert_eq!(
        flatten(&td.observation.fields).shape,
        vec![4 + 3 + 2 + 2 + 1]
    );
}

#[test]
fn action_repeat_sums_rewards_and_stops_at_the_episode_end() {
    let mut one = make(
        "cartpole-swingup",
        DmcOptions {
            action_repeat: 1,
            ..opts(ObsMode::Dict, 4)
        },
    )
    .unwrap();
    let mut three = make(
        "cartpole-swingup",
        DmcOptions {
            action_repeat: 3,
            ..opts(ObsMode::Dict, 4)
        },
    )
    .unwrap();
    one.reset().unwrap();
    three.reset().unwrap();
    let acts = actions(1, 334, 9);
    let mut control_steps = 0;
    for (k, a) in acts.iter().enumerate() {
        let t3 = three.step(a).unwrap();
        let mut sum = 0.0;
        let mut last = None;
        for _ in 0..3 {
            let t1 = one.step(a).unwrap();
            control_steps += 1;
            sum += t1.reward.unwrap();
            let done = t1.last();
            last = Some(t1);
            if done {
                break;
            }
        }
        let t1 = last.unwrap();
        assert!((t3.reward.unwrap() - sum).abs() < 1e-12, "agent step {k}");
        assert_eq!(t3.observation.fields, t1.observation.fields);
        assert_eq!(t3.last(), t1.last());
        if k < 333 {
            assert!(!t3.last());
        } else {
            // 1000 control steps = 333 repeats of 3 and a last one of 1.
            assert!(t3.last(), "the episode ends on agent step 334");
            assert_eq!(control_steps, 1000);
            assert_eq!(t3.discount, 1.0);
        }
    }
    // The step after the last starts a new episode.
    let t = three.step(&[0.0]).unwrap();
    assert_eq!(t.step_type, StepType::First);
    assert_eq!(t.reward, None);
}

#[test]
fn seeds_reproduce_and_differ() {
    let run = |seed: u64| {
        let mut e = make("reacher-hard", opts(ObsMode::Dict, seed)).unwrap();
        let mut out = vec![e.reset().unwrap()];
        for a in actions(2, 5, 1) {
            out.push(e.step(&a).unwrap());
        }
        out.push(e.reset().unwrap());
        out
    };
    let (a, b, c) = (run(5), run(5), run(6));
    for (x, y) in a.iter().zip(&b) {
        same(x, y);
    }
    assert_ne!(a[0].observation.fields, c[0].observation.fields);
    // A second episode starts elsewhere than the first.
    assert_ne!(a[0].observation.fields, a[6].observation.fields);
    // Reseeding restarts the stream.
    let mut e = make("reacher-hard", opts(ObsMode::Dict, 0)).unwrap();
    e.seed(5);
    same(&e.reset().unwrap(), &a[0]);
}

#[test]
fn save_frame_writes_the_pixel_view_as_png() {
    let mut e = make(
        "cheetah-run",
        DmcOptions {
            size: 40,
            ..opts(ObsMode::Pixels, 1)
        },
    )
    .unwrap();
    let ts = e.reset().unwrap();
    let path = std::env::temp_dir().join(format!("drive-save-frame-{}.png", std::process::id()));
    e.save_frame(&path).unwrap();
    let back = Frame::load_png(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(Some(back), ts.observation.pixels);
    let err = e
        .save_frame(std::path::Path::new("/nonexistent-dir/x.png"))
        .unwrap_err();
    assert!(format!("{err:#}").contains("writing frame"), "{err:#}");
}

#[test]
fn bad_input_is_rejected_clearly() {
    let err = make("walker-jog", opts(ObsMode::Dict, 0))
        .err()
        .unwrap()
        .to_string();
    for name in [
        "walker-walk",
        "quadruped-run",
        "ball_in_cup-catch",
        "finger-turn_hard",
    ] {
        assert!(err.contains(name), "{err}");
    }
    let mut e = make("walker-walk", opts(ObsMode::Dict, 0)).unwrap();
    e.reset().unwrap();
    let err = e.step(&[0.0; 4]).unwrap_err().to_string();
    assert!(
        err.contains("4 values") && err.contains("expected 6"),
        "{err}"
    );
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = e
            .step(&[0.0, 0.0, bad, 0.0, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("action[2]") && err.contains("not finite"),
            "{err}"
        );
    }
    assert!(e.render(0, 10, 0).is_err());
    assert!(e
        .render(10, 10, 99)
        .unwrap_err()
        .to_string()
        .contains("camera 99"));
    assert!(make(
        "walker-walk",
        DmcOptions {
            action_repeat: 0,
            ..opts(ObsMode::Dict, 0)
        }
    )
    .is_err());
}

/// dm_control writes the action to `data.ctrl` unclipped
/// (`np.copyto(data.ctrl, action)`) and MuJoCo clamps limited actuators to
/// `ctrlrange` inside the step: the dynamics see the clipped value, while
/// `physics.control()` (read by cartpole's small-control term) keeps the
/// raw one. The parity fixtures replay actions up to 15% out of range.
#[test]
fn out_of_range_actions_follow_dm_control() {
    let mut raw = make(
        "cartpole-balance",
        DmcOptions {
            action_repeat: 1,
            ..opts(ObsMode::Dict, 2)
        },
    )
    .unwrap();
    let mut clip = make(
        "cartpole-balance",
        DmcOptions {
            action_repeat: 1,
            ..opts(ObsMode::Dict, 2)
        },
    )
    .unwrap();
    raw.reset().unwrap();
    clip.reset().unwrap();
    let a = raw.step(&[3.0]).unwrap();
    let b = clip.step(&[1.0]).unwrap();
    assert_eq!(raw.physics().ctrl(), &[3.0], "ctrl keeps the raw action");
    assert_eq!(
        raw.physics().qpos(),
        clip.physics().qpos(),
        "dynamics use the clamped control"
    );
    assert_eq!(raw.physics().qvel(), clip.physics().qvel());
    // The small-control term is 0 from |u| = 1 on, so here both agree.
    assert_eq!(a.reward, b.reward);
    assert_eq!(raw.action_spec().minimum, vec![-1.0]);
    assert_eq!(raw.action_spec().maximum, vec![1.0]);
}

fn serial(task: &str, n: usize, o: &DmcOptions, acts: &[Vec<Vec<f64>>]) -> Vec<Vec<TimeStep>> {
    let mut envs: Vec<DmcEnv> = (0..n)
        .map(|i| {
            make(
                task,
                DmcOptions {
                    seed: o.seed + i as u64,
                    ..o.clone()
                },
            )
            .unwrap()
        })
        .collect();
    let mut out = vec![envs
        .iter_mut()
        .map(|e| e.reset().unwrap())
        .collect::<Vec<_>>()];
    for row in acts {
        out.push(
            envs.iter_mut()
                .zip(row)
                .map(|(e, a)| e.step(a).unwrap())
                .collect(),
        );
    }
    out
}

#[test]
fn vector_env_equals_serial_stepping_for_any_thread_count() {
    let n = 3;
    for (task, obs) in [
        ("cartpole-balance", ObsMode::Proprio),
        ("finger-spin", ObsMode::Pixels),
    ] {
        let o = DmcOptions {
            size: 32,
            ..opts(obs, 20)
        };
        let dim = make(task, o.clone()).unwrap().action_spec().dim();
        let acts: Vec<Vec<Vec<f64>>> = (0..6).map(|k| actions(dim, n, k)).collect();
        let want = serial(task, n, &o, &acts);
        for threads in [1, 2] {
            let mut v = VecEnv::dmc(task, n, o.clone(), threads).unwrap();
            assert_eq!(v.threads(), threads);
            assert_eq!(v.len(), n);
            let mut got = vec![v.reset().unwrap()];
            for row in &acts {
                got.push(v.step(row).unwrap());
            }
            for (g, w) in got.iter().zip(&want) {
                for (x, y) in g.iter().zip(w) {
                    same(x, y);
                }
            }
        }
    }
}

#[test]
fn vector_env_runs_episodes_through_their_end() {
    // pendulum: 1000 control steps; at repeat 4 an episode is 250 agent steps.
    let o = DmcOptions {
        action_repeat: 4,
        ..opts(ObsMode::Proprio, 0)
    };
    let mut v = VecEnv::dmc("pendulum-swingup", 3, o, 0).unwrap();
    v.reset().unwrap();
    let zeros = vec![vec![0.0]; 3];
    for k in 1..=251 {
        let steps = v.step(&zeros).unwrap();
        for ts in &steps {
            match k {
                250 => assert!(ts.last(), "step {k}"),
                251 => assert_eq!(ts.step_type, StepType::First, "auto reset"),
                _ => assert_eq!(ts.step_type, StepType::Mid, "step {k}"),
            }
        }
    }
    let frames = v.render(24, 16, -1).unwrap();
    assert_eq!(frames.len(), 3);
    assert!(frames.iter().all(|f| (f.width, f.height) == (24, 16)));
}

/// The sparse/dense classification behind Table 2's kappa
/// (`drive::env::dmc::sparsity`) checked against the reward code itself:
/// under random actions a sparse task pays only 0 or 1 (an indicator, or a
/// tolerance with margin 0) and mostly 0, a dense task pays graded rewards.
#[test]
fn sparse_tasks_pay_only_zero_or_one_and_dense_tasks_pay_graded_rewards() {
    use drive::env::dmc::sparsity::{reward_density, RewardDensity};
    for task in drive::env::dmc::tasks() {
        let mut e = make(
            task,
            DmcOptions {
                action_repeat: 1,
                ..opts(ObsMode::Proprio, 3)
            },
        )
        .unwrap();
        let dim = e.action_spec().dim();
        e.reset().unwrap();
        let rewards: Vec<f64> = actions(dim, 400, 4)
            .iter()
            .map(|a| e.step(a).unwrap().reward.unwrap())
            .collect();
        let zeros = rewards.iter().filter(|r| **r == 0.0).count();
        let graded = rewards.iter().filter(|r| **r > 0.0 && **r < 1.0).count();
        match reward_density(task).unwrap().density {
            RewardDensity::Sparse => assert!(
                graded == 0 && zeros * 2 > rewards.len(),
                "{task} is classified sparse but paid {graded} graded and {zeros} zero rewards of {}",
                rewards.len()
            ),
            RewardDensity::Dense => assert!(
                graded > 0,
                "{task} is classified dense but paid no graded reward in {} random steps",
                rewards.len()
            ),
        }
    }
}

//! The DRIVE agent's behavior learning (Algorithm 1) on a small toy latent
//! dynamics: gradients, ablations, checkpoints and determinism.
//!
//! These tests reseed libtorch's global generator and compare exact draws, so
//! they run one at a time (a shared lock) in this process of their own.

use drive::agent::{ActMode, ActorCriticConfig, Agent, AgentConfig};
use drive::behavior::dynamics::toy::ToyDynamics;
use drive::behavior::dynamics::FrozenParameters;
use drive::behavior::LatentDynamics;
use std::sync::Mutex;
use tch::{Kind, Tensor};

static RNG: Mutex<()> = Mutex::new(());

const BELIEF: i64 = 6;
const STOCH: i64 = 4;
const ACTIONS: i64 = 2;

fn small_config() -> AgentConfig {
    AgentConfig {
        common: ActorCriticConfig {
            feature_size: BELIEF + STOCH,
            action_size: ACTIONS,
            units: 16,
            horizon: 5,
            actor_lr: 1e-3,
            value_lr: 1e-3,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    }
}

fn setup(seed: i64, cfg: AgentConfig) -> (Agent, ToyDynamics) {
    tch::manual_seed(seed);
    let world = ToyDynamics::new(BELIEF, STOCH, ACTIONS);
    let agent = Agent::new(cfg).expect("agent");
    (agent, world)
}

fn grad_abs_sum(t: &Tensor) -> f64 {
    let g = t.grad();
    if g.defined() {
        g.abs().sum(Kind::Double).double_value(&[])
    } else {
        0.0
    }
}

fn group_grad(agent: &Agent, prefix: &str) -> f64 {
    agent
        .named_parameters()
        .iter()
        .filter(|(name, _)| name.starts_with(prefix))
        .map(|(_, t)| grad_abs_sum(t))
        .sum()
}

fn bits(agent: &Agent) -> Vec<(String, Vec<u32>)> {
    agent
        .named_parameters()
        .into_iter()
        .map(|(name, t)| {
            let values: Vec<f32> = Vec::try_from(t.detach().flatten(0, -1)).unwrap();
            (name, values.into_iter().map(f32::to_bits).collect())
        })
        .collect()
}

#[test]
fn behavior_step_gradients_reach_theta_phi_and_psi_but_not_the_world_model() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (mut agent, world) = setup(1, small_config());
    let starts = world.start_states(8);
    let stats = agent.behavior_step(&world, &starts).unwrap();
    assert!(
        group_grad(&agent, "policy.") > 0.0,
        "policy theta got no gradient"
    );
    assert!(
        group_grad(&agent, "posterior.") > 0.0,
        "posterior phi got no gradient"
    );
    assert!(
        group_grad(&agent, "value.") > 0.0,
        "value psi got no gradient"
    );
    for t in world.parameters() {
        assert_eq!(
            grad_abs_sum(&t),
            0.0,
            "a world-model parameter received a gradient"
        );
        assert!(
            t.requires_grad(),
            "the world model was not unfrozen after the step"
        );
    }
    assert!(stats.kl1 > 0.0 && stats.kl2 > 0.0, "{stats:?}");
    assert!(
        stats.actor_grad_norm > 0.0 && stats.value_grad_norm > 0.0,
        "{stats:?}"
    );
    assert!(
        stats.u_std > 0.0
            && stats.policy_entropy.is_finite()
            && stats.posterior_entropy.is_finite()
    );
}

#[test]
fn gradients_pass_through_the_frozen_world_model_into_the_first_action() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (agent, world) = setup(2, small_config());
    let starts = world.start_states(8);
    let _frozen = FrozenParameters::new(world.parameters());
    let rollout = agent.imagine(&world, &starts).unwrap();
    // R_<H depends on the posterior only through the dynamics' img_step.
    rollout.reward_sum.sum(Kind::Float).backward();
    assert!(group_grad(&agent, "posterior.") > 0.0);
    for t in world.parameters() {
        assert_eq!(grad_abs_sum(&t), 0.0);
    }
}

#[test]
fn posterior_equal_to_policy_gives_zero_kl1_and_policy_first_actions() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = AgentConfig {
        branching: false,
        ..small_config()
    };
    let (mut agent, world) = setup(3, cfg);
    let starts = world.start_states(8);
    tch::manual_seed(30);
    let rollout = agent.imagine(&world, &starts).unwrap();
    tch::manual_seed(30);
    let from_policy = agent.policy_dist(&starts.features()).rsample();
    assert!(
        rollout.first_action.equal(&from_policy),
        "first actions differ from pi_theta's"
    );
    assert_eq!(rollout.kl1.abs().sum(Kind::Double).double_value(&[]), 0.0);
    let stats = agent.behavior_step(&world, &starts).unwrap();
    assert_eq!(stats.kl1, 0.0);
    // No branching: the posterior network takes no part.
    assert_eq!(group_grad(&agent, "posterior."), 0.0);
    assert!(group_grad(&agent, "policy.") > 0.0);

    // With the posterior on, the same seed draws a different first action.
    agent.cfg.branching = true;
    tch::manual_seed(30);
    let branched = agent.imagine(&world, &starts).unwrap();
    assert!(!branched.first_action.equal(&from_policy));
    assert!(branched.kl1.min().double_value(&[]) > 0.0);
}

#[test]
fn regularizer_off_gives_zero_kl2() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = AgentConfig {
        regularizer: false,
        ..small_config()
    };
    let (mut agent, world) = setup(4, cfg);
    let starts = world.start_states(8);
    let stats = agent.behavior_step(&world, &starts).unwrap();
    assert_eq!(stats.kl2, 0.0);
    assert!(
        (stats.policy_loss - (-stats.j_u + stats.kl1)).abs() < 1e-5,
        "{stats:?}"
    );
}

#[test]
fn several_trajectories_and_horizons_run_and_widen_q() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = AgentConfig {
        common: ActorCriticConfig {
            horizon: 3,
            ..small_config().common
        },
        trajectories: 4,
        ..small_config()
    };
    let (mut agent, world) = setup(5, cfg);
    let starts = world.start_states(6);
    let rollout = agent.imagine(&world, &starts).unwrap();
    assert_eq!(rollout.reward_sum.size(), vec![4, 6]);
    assert_eq!(rollout.last_features.size(), vec![24, BELIEF + STOCH]);
    assert_eq!(rollout.policy_entropy.size(), vec![3, 24]);
    let stats = agent.behavior_step(&world, &starts).unwrap();
    assert!(stats.u_std > 0.0);
    agent.cfg.trajectories = 0;
    let err = agent.behavior_step(&world, &starts).unwrap_err();
    assert!(err.to_string().contains("trajectories"), "{err}");
}

#[test]
fn mismatched_sizes_are_clear_errors() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: 99,
            ..small_config().common
        },
        ..small_config()
    };
    let (mut agent, world) = setup(6, cfg);
    let starts = world.start_states(2);
    let err = agent.behavior_step(&world, &starts).unwrap_err();
    assert!(err.to_string().contains("features"), "{err}");
    let err = agent
        .act(
            &Tensor::zeros([2, 3], (Kind::Float, tch::Device::Cpu)),
            ActMode::Mean,
        )
        .unwrap_err();
    assert!(err.to_string().contains("[batch, 99]"), "{err}");
}

#[test]
fn save_then_load_reproduces_outputs_and_training() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("drive-agent-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("agent.ckpt");
    let (mut trained, world) = setup(7, small_config());
    let starts = world.start_states(8);
    for _ in 0..3 {
        trained.behavior_step(&world, &starts).unwrap();
    }
    trained.save(&path).unwrap();
    tch::manual_seed(70); // different initial weights
    let mut restored = Agent::new(small_config()).unwrap();
    let features = starts.features();
    assert!(!restored
        .act(&features, ActMode::Mean)
        .unwrap()
        .equal(&trained.act(&features, ActMode::Mean).unwrap()));
    restored.load(&path).unwrap();
    let mean_action = trained.act(&features, ActMode::Mean).unwrap();
    assert!(restored
        .act(&features, ActMode::Mean)
        .unwrap()
        .equal(&mean_action));
    let (a, b) = (
        trained.return_dist(&features, &mean_action).unwrap(),
        restored.return_dist(&features, &mean_action).unwrap(),
    );
    assert!(a.mean.equal(&b.mean) && a.std.equal(&b.std));
    // The optimiser moments came back too: one more update stays identical.
    tch::manual_seed(71);
    let next_a = trained.behavior_step(&world, &starts).unwrap();
    tch::manual_seed(71);
    let next_b = restored.behavior_step(&world, &starts).unwrap();
    assert_eq!(next_a, next_b);
    assert_eq!(bits(&trained), bits(&restored));
    // A wrong-sized agent refuses the file with a message naming it.
    let mut other = Agent::new(AgentConfig {
        common: ActorCriticConfig {
            units: 8,
            ..small_config().common
        },
        ..small_config()
    })
    .unwrap();
    let err = format!("{:#}", other.load(&path).unwrap_err());
    assert!(err.contains("agent.ckpt"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cpu_runs_are_bitwise_reproducible() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let run = || {
        let (mut agent, world) = setup(
            8,
            AgentConfig {
                trajectories: 2,
                ..small_config()
            },
        );
        let starts = world.start_states(8);
        let stats: Vec<_> = (0..3)
            .map(|_| agent.behavior_step(&world, &starts).unwrap())
            .collect();
        let actions = agent.act(&starts.features(), ActMode::Sample).unwrap();
        (stats, bits(&agent), actions)
    };
    let (stats_a, params_a, actions_a) = run();
    let (stats_b, params_b, actions_b) = run();
    assert_eq!(stats_a, stats_b);
    assert_eq!(params_a, params_b);
    assert!(actions_a.equal(&actions_b));
}

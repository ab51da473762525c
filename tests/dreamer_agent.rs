//! The Dreamer v1 control agent: the wiring of its update on a dynamics
//! whose states and rewards are known, gradient paths, learning on a point
//! on a line, bitwise determinism, checkpoints and the checkpoint-kind
//! check against DRIVE's agent.
//!
//! These tests reseed libtorch's global generator and compare exact draws, so
//! they run one at a time (a shared lock) in this process of their own.

use drive::agent::{
    ActMode, ActorCriticConfig, Agent, AgentConfig, BehaviorAgent, DreamerAgent, DreamerConfig,
};
use drive::behavior::dreamer::{discount_weights, lambda_return, ActorDistKind};
use drive::behavior::dynamics::toy::ToyDynamics;
use drive::behavior::{Latent, LatentDynamics};
use std::sync::Mutex;
use tch::{Device, Kind, Tensor};

static RNG: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    RNG.lock().unwrap_or_else(|e| e.into_inner())
}

const BELIEF: i64 = 6;
const STOCH: i64 = 4;
const ACTIONS: i64 = 2;

fn small_config() -> DreamerConfig {
    DreamerConfig {
        common: ActorCriticConfig {
            feature_size: BELIEF + STOCH,
            action_size: ACTIONS,
            units: 16,
            layers: 2,
            horizon: 5,
            actor_lr: 1e-3,
            value_lr: 1e-3,
            ..DreamerConfig::default().common
        },
        ..DreamerConfig::default()
    }
}

fn grad_abs_sum(t: &Tensor) -> f64 {
    let g = t.grad();
    if g.defined() {
        g.abs().sum(Kind::Double).double_value(&[])
    } else {
        0.0
    }
}

fn bits(params: Vec<(String, Tensor)>) -> Vec<(String, Vec<u32>)> {
    params
        .into_iter()
        .map(|(name, t)| {
            let values: Vec<f32> = Vec::try_from(t.detach().flatten(0, -1)).unwrap();
            (name, values.into_iter().map(f32::to_bits).collect())
        })
        .collect()
}

/// `h' = h + 1 + 0 * a` (one belief unit, one stochastic unit kept as is),
/// reward mean `h`: from `h = 0` the imagined states are `h = 1..H`, whatever
/// the actions, so the rewards and the states the value reads are known.
struct Counter;

impl LatentDynamics for Counter {
    fn belief_size(&self) -> i64 {
        1
    }
    fn stoch_size(&self) -> i64 {
        1
    }
    fn action_size(&self) -> i64 {
        1
    }
    fn img_step(&self, state: &Latent, action: &Tensor) -> Latent {
        Latent {
            // The zero-weight action keeps a graph from the loss to the actor.
            belief: &state.belief + 1.0 + action * 0.0,
            stoch: state.stoch.shallow_clone(),
        }
    }
    fn reward(&self, features: &Tensor) -> (Tensor, Tensor) {
        let mean = features.narrow(-1, 0, 1).squeeze_dim(-1);
        let std = mean.ones_like() * 7.0;
        (mean, std)
    }
    fn parameters(&self) -> Vec<Tensor> {
        Vec::new()
    }
    fn device(&self) -> Device {
        Device::Cpu
    }
}

/// The control's shared settings at a size a test trains in milliseconds:
/// 2 features, 1 action, one 8-unit layer, H = 4.
fn tiny_common() -> ActorCriticConfig {
    ActorCriticConfig {
        feature_size: 2,
        action_size: 1,
        units: 8,
        layers: 1,
        horizon: 4,
        ..DreamerConfig::default().common
    }
}

/// The update reads rewards and values at s_{t+1..t+H} (Dreamer v1's
/// indexing), forms the λ-returns of s_{t+1..t+H-1} bootstrapped with
/// v(s_{t+H}), and weights the actor loss by gamma^i.
#[test]
fn the_update_reads_rewards_and_values_after_each_action() {
    let _lock = lock();
    let cfg = DreamerConfig {
        common: ActorCriticConfig {
            gamma: 0.9,
            ..tiny_common()
        },
        lambda: 0.95,
        ..DreamerConfig::default()
    };
    let (horizon, gamma, lambda) = (cfg.common.horizon, cfg.common.gamma, cfg.lambda);
    let mut agent = DreamerAgent::new_seeded(cfg, 11).unwrap();
    let batch = 3;
    let starts = Latent {
        belief: Tensor::zeros([batch, 1], (Kind::Float, Device::Cpu)),
        stoch: Tensor::ones([batch, 1], (Kind::Float, Device::Cpu)),
    };
    // The imagined states s_1..s_H: h = 1..H, stochastic part 1.
    let h = Tensor::arange_start(1, horizon + 1, (Kind::Float, Device::Cpu));
    let states = Tensor::stack(&[h.shallow_clone(), h.ones_like()], -1); // [H, 2]
    let values = tch::no_grad(|| agent.value(&states)); // [H] before the update
    let rewards = h.shallow_clone();
    let targets = horizon - 1;
    let returns = lambda_return(
        &rewards.narrow(0, 0, targets),
        &values.narrow(0, 1, targets),
        gamma,
        lambda,
    );
    let weights = discount_weights(targets, gamma, &returns);
    let expect_loss = -(&returns * &weights).mean(Kind::Float).double_value(&[]);

    let stats = agent.behavior_step(&Counter, &starts).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
    // Rewards of s_1..s_H: mean (H + 1) / 2, not the (H - 1) / 2 of s_0..s_{H-1}.
    assert!(
        close(stats.imagined_reward, (horizon as f64 + 1.0) / 2.0),
        "{stats:?}"
    );
    let value_mean = values.mean(Kind::Float).double_value(&[]);
    assert!(
        close(stats.value_mean, value_mean),
        "{stats:?} vs {value_mean}"
    );
    let return_mean = returns.mean(Kind::Float).double_value(&[]);
    assert!(
        close(stats.lambda_return, return_mean),
        "{stats:?} vs {return_mean}"
    );
    assert!(
        close(stats.policy_loss, expect_loss),
        "{stats:?} vs {expect_loss}"
    );
    // The value loss is 0.5 * weighted MSE against those returns.
    let expect_value_loss = ((&values.narrow(0, 0, targets) - &returns).square() * &weights * 0.5)
        .mean(Kind::Float)
        .double_value(&[]);
    assert!(
        close(stats.value_loss, expect_value_loss),
        "{stats:?} vs {expect_value_loss}"
    );
}

#[test]
fn gradients_reach_actor_and_value_but_not_the_world_model() {
    let _lock = lock();
    tch::manual_seed(1);
    let world = ToyDynamics::new(BELIEF, STOCH, ACTIONS);
    let mut agent = DreamerAgent::new_seeded(small_config(), 1).unwrap();
    let stats = agent.behavior_step(&world, &world.start_states(8)).unwrap();
    let group = |prefix: &str| -> f64 {
        agent
            .named_parameters()
            .iter()
            .filter(|(name, _)| name.starts_with(prefix))
            .map(|(_, t)| grad_abs_sum(t))
            .sum()
    };
    assert!(group("actor.") > 0.0, "the actor got no gradient");
    assert!(group("value.") > 0.0, "the value got no gradient");
    for t in world.parameters() {
        assert_eq!(
            grad_abs_sum(&t),
            0.0,
            "a world-model parameter got a gradient"
        );
        assert!(t.requires_grad(), "the world model was not unfrozen");
    }
    assert!(stats.actor_grad_norm > 0.0 && stats.value_grad_norm > 0.0);
    assert!(stats.policy_entropy.is_finite() && stats.lambda_return.is_finite());
    // The value's parameters are trainable again after the actor's step.
    assert!(agent
        .named_parameters()
        .iter()
        .all(|(_, t)| t.requires_grad()));
}

#[test]
fn seeded_agents_are_bitwise_reproducible_and_resume_from_a_checkpoint() {
    let _lock = lock();
    tch::manual_seed(2);
    let world = ToyDynamics::new(BELIEF, STOCH, ACTIONS);
    let starts = world.start_states(6);
    let mut a = DreamerAgent::new_seeded(small_config(), 5).unwrap();
    let mut b = DreamerAgent::new_seeded(small_config(), 5).unwrap();
    assert_eq!(bits(a.named_parameters()), bits(b.named_parameters()));
    for _ in 0..2 {
        let sa = a.behavior_step(&world, &starts).unwrap();
        let sb = b.behavior_step(&world, &starts).unwrap();
        assert_eq!(sa, sb);
    }
    let x = starts.features();
    assert!(a
        .act(&x, ActMode::Sample)
        .unwrap()
        .equal(&b.act(&x, ActMode::Sample).unwrap()));

    // Save, load into an agent of another seed: the next update and draws match.
    let path = std::env::temp_dir().join(format!("drive-dreamer-{}.ckpt", std::process::id()));
    a.save(&path).unwrap();
    let mut c = DreamerAgent::new_seeded(small_config(), 99).unwrap();
    c.load(&path).unwrap();
    assert_eq!(c.counters(), a.counters());
    assert_eq!(bits(c.named_parameters()), bits(a.named_parameters()));
    let sa = a.behavior_step(&world, &starts).unwrap();
    let sc = c.behavior_step(&world, &starts).unwrap();
    assert_eq!(sa, sc, "the resumed agent's update differs");
    assert_eq!(bits(c.named_parameters()), bits(a.named_parameters()));
    let (na, nc) = (
        a.act(&x, ActMode::Sample).unwrap(),
        c.act(&x, ActMode::Sample).unwrap(),
    );
    assert!(na.equal(&nc));
    // Exploration noise continues the draw's reseeded stream: reproducible.
    let mut wa = BehaviorAgent::Dreamer(a);
    let mut wc = BehaviorAgent::Dreamer(c);
    let (ea, ec) = (
        wa.act(&x, ActMode::Sample, 0.3).unwrap(),
        wc.act(&x, ActMode::Sample, 0.3).unwrap(),
    );
    assert!(ea.equal(&ec), "noisy actions differ");
    assert!(ea.abs().max().double_value(&[]) <= 1.0);
    assert!(
        wa.act(&x, ActMode::Mean, 0.3).is_err(),
        "noise in mean mode"
    );
    std::fs::remove_file(path).ok();
}

#[test]
fn a_drive_checkpoint_is_refused_by_a_dreamer_agent_and_vice_versa() {
    let _lock = lock();
    let dir = std::env::temp_dir();
    let pid = std::process::id();
    let drive_path = dir.join(format!("drive-kind-drive-{pid}.ckpt"));
    let dreamer_path = dir.join(format!("drive-kind-dreamer-{pid}.ckpt"));
    let drive_cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: BELIEF + STOCH,
            action_size: ACTIONS,
            units: 16,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    };
    let mut drive = Agent::new_seeded(drive_cfg, 1).unwrap();
    let mut dreamer = DreamerAgent::new_seeded(small_config(), 1).unwrap();
    drive.save(&drive_path).unwrap();
    dreamer.save(&dreamer_path).unwrap();
    let err = format!("{:#}", dreamer.load(&drive_path).unwrap_err());
    assert!(
        err.contains("Dreamer agent")
            && err.contains("'drive_agent'")
            && err.contains("'dreamer_agent'"),
        "{err}"
    );
    let err = format!("{:#}", drive.load(&dreamer_path).unwrap_err());
    assert!(
        err.contains("'dreamer_agent'") && err.contains("expected 'drive_agent'"),
        "{err}"
    );
    // Through the enum the scripts hold, too; DRIVE-only parts say so.
    let mut either = BehaviorAgent::Dreamer(dreamer);
    assert!(either.load(&drive_path).is_err());
    let err = either.drive("agent.return_dist").unwrap_err().to_string();
    assert!(
        err.contains("DRIVE's") && err.contains("Dreamer agent"),
        "{err}"
    );
    assert_eq!(either.kind(), "dreamer");
    assert!(either.set_horizon(1).is_err(), "H = 1 leaves no target");
    std::fs::remove_file(drive_path).ok();
    std::fs::remove_file(dreamer_path).ok();
}

#[test]
fn bad_settings_are_errors_naming_the_key() {
    for (cfg, key) in [
        (
            DreamerConfig {
                common: ActorCriticConfig {
                    horizon: 1,
                    ..small_config().common
                },
                ..small_config()
            },
            "horizon",
        ),
        (
            DreamerConfig {
                lambda: 1.5,
                ..small_config()
            },
            "lambda",
        ),
        (
            DreamerConfig {
                init_std: Some(0.0),
                ..small_config()
            },
            "init_std",
        ),
        (
            DreamerConfig {
                actor_entropy: -1e-4,
                ..small_config()
            },
            "actor_entropy",
        ),
        (
            DreamerConfig {
                actor_dist: ActorDistKind::TruncNormal,
                min_std: Some(0.0),
                ..small_config()
            },
            "min_std",
        ),
    ] {
        let err = DreamerAgent::new(cfg).unwrap_err().to_string();
        assert!(err.contains(key), "{err}");
    }
}

/// A Dreamer checkpoint whose value-optimiser state is missing is refused,
/// and the agent keeps its own parameters: the load checks every part
/// before it writes any (it shares DRIVE's transactional load).
#[test]
fn a_failed_load_leaves_the_dreamer_agent_untouched() {
    use drive::nn::checkpoint;
    let _lock = lock();
    let dir = std::env::temp_dir().join(format!("drive-dreamer-tx-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let saved = DreamerAgent::new_seeded(small_config(), 1).unwrap();
    saved.save(&dir.join("good.ckpt")).unwrap();
    let what = drive::agent::dreamer::CHECKPOINT_WHAT;
    let mut tensors: Vec<(String, Tensor)> =
        checkpoint::load_tensors(&dir.join("good.ckpt"), what, Device::Cpu)
            .unwrap()
            .into_iter()
            .filter(|(name, _)| !name.starts_with("value_opt"))
            .collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    checkpoint::save_tensors(&dir.join("bad.ckpt"), what, &tensors).unwrap();
    let mut agent = DreamerAgent::new_seeded(small_config(), 2).unwrap();
    let before = bits(agent.named_parameters());
    let counters = agent.counters().clone();
    assert!(agent.load(&dir.join("bad.ckpt")).is_err());
    assert_eq!(
        bits(agent.named_parameters()),
        before,
        "a failed load changed parameters"
    );
    assert_eq!(agent.counters(), &counters);
    agent.load(&dir.join("good.ckpt")).unwrap();
    assert_eq!(
        bits(agent.named_parameters()),
        bits(saved.named_parameters())
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// DreamerV2's actor (`actor_dist: "trunc_normal"`, `actor_entropy`): on
/// the counter dynamics no return depends on the action, so the actor's
/// only gradient is the entropy bonus's. Without it the actor gets none and
/// its entropy stays where it started; with it the entropy rises towards
/// the uniform action's (ln 2 per dimension), and so it does for the
/// tanh-Normal.
#[test]
fn the_entropy_bonus_is_the_actors_only_gradient_when_returns_ignore_actions() {
    let _lock = lock();
    let starts = Latent {
        belief: Tensor::zeros([16, 1], (Kind::Float, Device::Cpu)),
        stoch: Tensor::ones([16, 1], (Kind::Float, Device::Cpu)),
    };
    let run = |dist: ActorDistKind, bonus: f64, init_std: Option<f64>| {
        let cfg = DreamerConfig {
            common: ActorCriticConfig {
                actor_lr: 3e-2,
                ..tiny_common()
            },
            actor_dist: dist,
            actor_entropy: bonus,
            init_std,
            ..DreamerConfig::default()
        };
        let mut agent = DreamerAgent::new_seeded(cfg, 4).unwrap();
        let first = agent.behavior_step(&Counter, &starts).unwrap();
        let mut last = first;
        for _ in 0..60 {
            last = agent.behavior_step(&Counter, &starts).unwrap();
        }
        (first, last)
    };
    // A narrow start (truncated Normal: scale 2 sigmoid(-2) + 0.1 = 0.34;
    // tanh-Normal: v1's std 5, its mass at the bounds), so there is room to rise.
    for (dist, init_std) in [
        (ActorDistKind::TruncNormal, Some(-4.0)),
        (ActorDistKind::TanhNormal, None),
    ] {
        let (first, last) = run(dist, 0.0, init_std);
        assert_eq!(first.actor_grad_norm, 0.0, "{dist:?}: {first:?}");
        assert_eq!(last.actor_grad_norm, 0.0, "{dist:?}: {last:?}");
        let (first_b, last_b) = run(dist, 1.0, init_std);
        assert!(first_b.actor_grad_norm > 0.0, "{dist:?}: {first_b:?}");
        assert!(
            last_b.policy_entropy > first_b.policy_entropy + 0.05,
            "{dist:?}: entropy {} -> {}",
            first_b.policy_entropy,
            last_b.policy_entropy
        );
        assert!(
            last_b.policy_entropy <= std::f64::consts::LN_2 + 0.02,
            "{dist:?}: above the uniform's entropy: {last_b:?}"
        );
    }
    // At their default starts the truncated Normal (scale 1.1 on [-1, 1])
    // is near the uniform's ln 2; the tanh-Normal at v1's initial std 5
    // piles its mass at the bounds, far below it.
    let (trunc, _) = run(ActorDistKind::TruncNormal, 0.0, None);
    let (tanh, _) = run(ActorDistKind::TanhNormal, 0.0, None);
    assert!(trunc.policy_entropy > 0.5, "{trunc:?}");
    assert!(tanh.policy_entropy < -1.0, "{tanh:?}");
}

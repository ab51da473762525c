//! How `Agent::imagine` and `Agent::behavior_step` assemble the terms of
//! Algorithm 1, on a hand-built latent dynamics whose states and rewards are
//! known in closed form.
//!
//! These tests reseed libtorch's global generator and compare exact draws, so
//! they hold one lock.

use drive::agent::{Agent, AgentConfig};
use drive::behavior::{Latent, LatentDynamics};
use std::sync::Mutex;
use tch::{Device, Kind, Tensor};

static RNG: Mutex<()> = Mutex::new(());

/// A counting dynamics: the belief is the number of steps `k` taken since the
/// start, the stochastic part a constant id of the start state. Every step
/// adds one to the count whatever the action, so the state after `k` steps is
/// known exactly. The reward head is `N(mean(k, id), std(k))` with the
/// closures given.
struct Counting {
    mean: fn(&Tensor, &Tensor) -> Tensor,
    std: fn(&Tensor) -> Tensor,
}

impl Counting {
    /// Reward `N(0.5, 0.3^2)` everywhere.
    fn constant() -> Self {
        Counting {
            mean: |k, _| k.zeros_like() + 0.5,
            std: |k| k.zeros_like() + 0.3,
        }
    }
}

impl LatentDynamics for Counting {
    fn belief_size(&self) -> i64 {
        1
    }
    fn stoch_size(&self) -> i64 {
        1
    }
    fn action_size(&self) -> i64 {
        1
    }
    fn img_step(&self, state: &Latent, _action: &Tensor) -> Latent {
        Latent {
            belief: &state.belief + 1.0,
            stoch: state.stoch.shallow_clone(),
        }
    }
    fn reward(&self, features: &Tensor) -> (Tensor, Tensor) {
        let k = features.narrow(-1, 0, 1).squeeze_dim(-1);
        let id = features.narrow(-1, 1, 1).squeeze_dim(-1);
        ((self.mean)(&k, &id), (self.std)(&k))
    }
    fn parameters(&self) -> Vec<Tensor> {
        Vec::new()
    }
    fn device(&self) -> Device {
        Device::Cpu
    }
}

/// `batch` start states at count 0 with ids 0, 1, ..., batch - 1.
fn starts(batch: i64) -> Latent {
    let opts = (Kind::Float, Device::Cpu);
    Latent {
        belief: Tensor::zeros([batch, 1], opts),
        stoch: Tensor::arange(batch, opts).unsqueeze(1),
    }
}

/// The agent's defaults (Table 2, Algorithm 1) at test sizes.
fn small(cfg: AgentConfig) -> AgentConfig {
    AgentConfig {
        feature_size: 2,
        action_size: 1,
        units: 16,
        layers: 2,
        ..cfg
    }
}

fn values(t: &Tensor) -> Vec<f64> {
    Vec::try_from(t.detach().to_kind(Kind::Double).flatten(0, -1)).unwrap()
}

#[test]
fn the_default_imagination_samples_rewards_from_the_reward_head() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = small(AgentConfig::default());
    assert!(cfg.sample_rewards, "Algorithm 1 samples r ~ p(r|x)");
    let (gamma, horizon) = (cfg.gamma, cfg.horizon);
    let agent = Agent::new_seeded(cfg, 3).unwrap();
    let world = Counting::constant();
    tch::manual_seed(5);
    let rollout = agent.imagine(&world, &starts(400)).unwrap();
    // Each imagined reward is 0.5 + 0.3 eps: R_<H has mean 0.5 sum gamma^k
    // and std 0.3 sqrt(sum gamma^2k).
    let mean_sum: f64 = (0..horizon).map(|k| 0.5 * gamma.powi(k as i32)).sum();
    let std_sum = 0.3
        * (0..horizon)
            .map(|k| gamma.powi(2 * k as i32))
            .sum::<f64>()
            .sqrt();
    let z: Vec<f64> = values(&rollout.reward_sum)
        .iter()
        .map(|r| (r - mean_sum) / std_sum)
        .collect();
    let n = z.len() as f64;
    let z_mean = z.iter().sum::<f64>() / n;
    let z_std = (z.iter().map(|v| (v - z_mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(
        z_mean.abs() < 0.2 && (z_std - 1.0).abs() < 0.15,
        "standardised R_<H has mean {z_mean} and std {z_std}; expected about 0 and 1"
    );
}

#[test]
fn the_reward_of_each_action_is_read_at_the_state_it_leads_to() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let cfg = small(AgentConfig {
        horizon: 4,
        gamma: 0.5,
        sample_rewards: false,
        ..AgentConfig::default()
    });
    let agent = Agent::new_seeded(cfg, 4).unwrap();
    // The reward received on arriving at a state is its count k (plus a
    // small id offset that tells the starts apart).
    let world = Counting {
        mean: |k, id| k + id * 0.01,
        std: |k| k.zeros_like() + 1.0,
    };
    let rollout = agent.imagine(&world, &starts(3)).unwrap();
    // a_t leads to x_{t+1} (count 1), ..., a_{t+H-1} to x_{t+H} (count H), so
    // R_<H = sum_{k<H} gamma^k r(x_{t+k+1}) = 1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 4,
    // as Dreamer and the base code index imagined rewards. Reading r(x_t) ..
    // r(x_{t+H-1}) instead gives 0 + 0.5 + 0.5 + 0.375.
    let discounts = 1.0 + 0.5 + 0.25 + 0.125;
    let expect: Vec<f64> = (0..3)
        .map(|id| 1.0 + 0.5 * 2.0 + 0.25 * 3.0 + 0.125 * 4.0 + 0.01 * id as f64 * discounts)
        .collect();
    let got = values(&rollout.reward_sum);
    for (g, e) in got.iter().zip(&expect) {
        assert!((g - e).abs() < 1e-5, "R_<H {got:?}, expected {expect:?}");
    }
    // The bootstrap state is x_{t+H}: count H.
    let last = values(&rollout.last_features.narrow(-1, 0, 1));
    assert_eq!(last, vec![4.0; 3]);
}

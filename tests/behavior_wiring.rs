//! How `Agent::imagine` and `Agent::behavior_step` assemble the terms of
//! Algorithm 1, on a hand-built latent dynamics whose states and rewards are
//! known in closed form.
//!
//! These tests reseed libtorch's global generator and compare exact draws, so
//! they hold one lock.

use drive::agent::{ActorCriticConfig, Agent, AgentConfig, BehaviorTerms, ValueLoss};
use drive::behavior::utility::Utility;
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
        common: ActorCriticConfig {
            feature_size: 2,
            action_size: 1,
            units: 16,
            layers: 2,
            ..cfg.common
        },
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
    let (gamma, horizon) = (cfg.common.gamma, cfg.common.horizon);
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
        common: ActorCriticConfig {
            horizon: 4,
            gamma: 0.5,
            ..AgentConfig::default().common
        },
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

/// The wiring tests' dynamics: reward mean `count + 0.1 id`, std `0.2 + 0.1 count`,
/// so that every step and start has its own reward law.
fn graded() -> Counting {
    Counting {
        mean: |k, id| k + id * 0.1,
        std: |k| k * 0.1 + 0.2,
    }
}

const N: i64 = 2;
const H: i64 = 3;
const B: i64 = 4;
const GAMMA: f64 = 0.9;

fn wiring_config(value_loss: ValueLoss) -> AgentConfig {
    small(AgentConfig {
        common: ActorCriticConfig {
            horizon: H,
            gamma: GAMMA,
            ..AgentConfig::default().common
        },
        trajectories: N,
        value_loss,
        ..AgentConfig::default()
    })
}

/// The features of the states `k` steps after the starts, for the `N * B`
/// trajectory-major rows of imagination.
fn states_after(k: i64) -> Tensor {
    let opts = (Kind::Float, Device::Cpu);
    let ids = Tensor::arange(B, opts).repeat([N]).unsqueeze(1);
    Tensor::cat(&[ids.zeros_like() + k as f64, ids], -1)
}

/// Algorithm 1 replayed by hand from the same seed, with the draws in the
/// order `imagine` and `behavior_terms` make them: the first action from
/// q_phi at x_t; at each step the known next state x_{t+k} and a draw of
/// pi_theta there (k = 1..H, the last one being a_{t+H}); the reward noise
/// of all H steps at once; the bootstrap U_{t+H}.
struct ByHand {
    first_action: Tensor,
    /// a_{t+k} for k = 0..=H, `[N * B, 1]` each.
    actions: Vec<Tensor>,
    /// R_<H `[N, B]` from the sampled rewards r_{t+k} ~ p(r|x_{t+k+1}).
    reward_sum: Vec<f64>,
    /// Mean and std of p_psi at (x_{t+H}, a_{t+H}) and the draw from it, `[N * B]`.
    end_mean: Vec<f64>,
    end_std: Vec<f64>,
    bootstrap: Vec<f64>,
}

fn by_hand(agent: &Agent, world: &Counting, seed: i64) -> ByHand {
    tch::manual_seed(seed);
    let x_t = starts(B).features();
    let first_action = agent.posterior_dist(&x_t).rsample();
    let mut actions = vec![first_action.repeat([N, 1])];
    for k in 1..=H {
        actions.push(agent.policy_dist(&states_after(k)).rsample());
    }
    let (mut means, mut stds) = (Vec::new(), Vec::new());
    for k in 1..=H {
        let (m, s) = world.reward(&states_after(k));
        means.push(m);
        stds.push(s);
    }
    let std = Tensor::stack(&stds, 0);
    let rewards = values(&(Tensor::stack(&means, 0) + &std * std.randn_like())); // [H, N * B]
    let rows = (N * B) as usize;
    let reward_sum = (0..rows)
        .map(|r| {
            (0..H as usize)
                .map(|k| GAMMA.powi(k as i32) * rewards[k * rows + r])
                .sum()
        })
        .collect();
    let end = tch::no_grad(|| agent.value_dist(&states_after(H), &actions[H as usize]));
    let (end_mean, end_std) = (values(&end.mean), values(&end.std));
    let eps = values(&Tensor::randn([N, B], (Kind::Float, Device::Cpu)));
    let bootstrap = (0..rows)
        .map(|r| end_mean[r] + end_std[r] * eps[r])
        .collect();
    ByHand {
        first_action,
        actions,
        reward_sum,
        end_mean,
        end_std,
        bootstrap,
    }
}

fn assert_close(got: &[f64], expect: &[f64], what: &str) {
    assert_eq!(got.len(), expect.len(), "{what}: lengths");
    for (g, e) in got.iter().zip(expect) {
        assert!(
            (g - e).abs() <= 1e-5 * (1.0 + e.abs()),
            "{what}: got {got:?}, expected {expect:?}"
        );
    }
}

/// KL(N(mq, sq^2) || N(mp, sp^2)).
fn normal_kl(mq: f64, sq: f64, mp: f64, sp: f64) -> f64 {
    (sp / sq).ln() + (sq * sq + (mq - mp).powi(2)) / (2.0 * sp * sp) - 0.5
}

/// The moments of q(U|x_t, a_t) by eq. 12 from per-trajectory `[N * B]` inputs.
fn eq12(reward_sum: &[f64], end_mean: &[f64], end_std: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let d = GAMMA.powi(H as i32);
    let b = B as usize;
    let (mut mean, mut std) = (Vec::new(), Vec::new());
    for j in 0..b {
        let shifted: Vec<f64> = (0..N as usize)
            .map(|i| reward_sum[i * b + j] + d * end_mean[i * b + j])
            .collect();
        let m = shifted.iter().sum::<f64>() / N as f64;
        let spread = shifted.iter().map(|v| (v - m).powi(2)).sum::<f64>() / N as f64;
        let sigma2 = (0..N as usize)
            .map(|i| end_std[i * b + j].powi(2))
            .sum::<f64>()
            / N as f64;
        mean.push(m);
        std.push((d * d * sigma2 + spread).sqrt());
    }
    (mean, std)
}

#[test]
fn behavior_terms_sample_rewards_read_the_bootstrap_and_pair_kl2_as_algorithm_1() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let agent = Agent::new_seeded(wiring_config(ValueLoss::ClosedForm), 9).unwrap();
    let world = graded();
    let seed = 17;
    tch::manual_seed(seed);
    let terms: BehaviorTerms = agent
        .behavior_terms(&world, &starts(B), &Utility::Exp)
        .unwrap();
    let hand = by_hand(&agent, &world, seed);
    let rollout = &terms.rollout;

    // The first action comes from q_phi at x_t; the rollout ends at
    // x_{t+H} with the policy's draw there, a_{t+H}.
    assert_close(
        &values(&rollout.first_action),
        &values(&hand.first_action),
        "a_t",
    );
    assert_close(
        &values(&rollout.last_features),
        &values(&states_after(H)),
        "x_{t+H}",
    );
    assert_close(
        &values(&rollout.last_action),
        &values(&hand.actions[H as usize]),
        "a_{t+H}",
    );

    // Sampled rewards: r_{t+k} = mean + std * eps with the law of x_{t+k+1}.
    assert_close(&values(&rollout.reward_sum), &hand.reward_sum, "R_<H");

    // The bootstrap is read at (x_{t+H}, a_{t+H}) ...
    assert_close(&values(&terms.end_value.mean), &hand.end_mean, "mu_{t+H}");
    assert_close(&values(&terms.end_value.std), &hand.end_std, "sigma_{t+H}");
    assert_close(&values(&terms.bootstrap), &hand.bootstrap, "U_{t+H}");
    // ... and not one step early.
    let early =
        tch::no_grad(|| agent.value_dist(&states_after(H - 1), &hand.actions[H as usize - 1]));
    assert!(
        values(&early.mean)
            .iter()
            .zip(&hand.end_mean)
            .any(|(a, b)| (a - b).abs() > 1e-3),
        "the control at (x_{{t+H-1}}, a_{{t+H-1}}) cannot be told apart"
    );
    // U_hat = R_<H + gamma^H U_{t+H} (eq. 10); J_U = mean over trajectories (u = exp).
    let d = GAMMA.powi(H as i32);
    let targets: Vec<f64> = (0..(N * B) as usize)
        .map(|r| hand.reward_sum[r] + d * hand.bootstrap[r])
        .collect();
    assert_close(&values(&terms.targets), &targets, "U_hat");
    let b = B as usize;
    let j_u: Vec<f64> = (0..b)
        .map(|j| (0..N as usize).map(|i| targets[i * b + j]).sum::<f64>() / N as f64)
        .collect();
    assert_close(&values(&terms.j_u), &j_u, "J_U");

    // q(U|x_t, a_t) by eq. 12, then KL2 against p_psi at the same (x_t, a_t).
    let (q_mean, q_std) = eq12(&hand.reward_sum, &hand.end_mean, &hand.end_std);
    assert_close(&values(&terms.bootstrapped.mean), &q_mean, "E[U|x,a]");
    assert_close(&values(&terms.bootstrapped.std), &q_std, "Std[U|x,a]");
    let x_t = starts(B).features();
    let at = |features: &Tensor, action: &Tensor| {
        let p = tch::no_grad(|| agent.value_dist(features, action));
        (values(&p.mean), values(&p.std))
    };
    let (p_mean, p_std) = at(&x_t, &hand.first_action);
    assert_close(
        &values(&terms.start_value.mean),
        &p_mean,
        "p_psi(x_t, a_t) mean",
    );
    let kl2: Vec<f64> = (0..b)
        .map(|j| normal_kl(q_mean[j], q_std[j], p_mean[j], p_std[j]))
        .collect();
    assert_close(&values(&terms.kl2), &kl2, "J_KL2");
    // Pairing q with p_psi at another action (a_{t+1}) or state (x_{t+1}) gives other numbers.
    let a_next = hand.actions[1].narrow(0, 0, B);
    let x_next = states_after(1).narrow(0, 0, B);
    for (what, (m, s)) in [
        ("(x_t, a_{t+1})", at(&x_t, &a_next)),
        ("(x_{t+1}, a_t)", at(&x_next, &hand.first_action)),
    ] {
        let other: Vec<f64> = (0..b)
            .map(|j| normal_kl(q_mean[j], q_std[j], m[j], s[j]))
            .collect();
        assert!(
            other.iter().zip(&kl2).any(|(o, k)| (o - k).abs() > 1e-4),
            "KL2 against p_psi at {what} equals the one at (x_t, a_t): the test cannot see a mispairing"
        );
    }
    // Eq. 14: mean over starts of -J_U + J_KL1 + J_KL2.
    let kl1 = values(&rollout.kl1);
    let loss = (0..b).map(|j| -j_u[j] + kl1[j] + kl2[j]).sum::<f64>() / B as f64;
    assert_close(&values(&terms.policy_loss), &[loss], "eq. 14");

    // Eq. 13 in closed form: E_q[-log p_psi(U|x_t, a_t)].
    let cross_entropy = (0..b)
        .map(|j| {
            (p_std[j] * (2.0 * std::f64::consts::PI).sqrt()).ln()
                + (q_std[j].powi(2) + (q_mean[j] - p_mean[j]).powi(2)) / (2.0 * p_std[j].powi(2))
        })
        .sum::<f64>()
        / B as f64;
    assert_close(
        &values(&agent.value_loss(&terms)),
        &[cross_entropy],
        "closed-form eq. 13",
    );
}

#[test]
fn the_sample_form_of_eq_13_scores_the_h_step_targets() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    let agent = Agent::new_seeded(wiring_config(ValueLoss::Sample), 10).unwrap();
    let world = graded();
    tch::manual_seed(23);
    let terms = agent
        .behavior_terms(&world, &starts(B), &Utility::Exp)
        .unwrap();
    let hand = by_hand(&agent, &world, 23);
    let p = tch::no_grad(|| agent.value_dist(&starts(B).features(), &hand.first_action));
    let (p_mean, p_std) = (values(&p.mean), values(&p.std));
    let d = GAMMA.powi(H as i32);
    let b = B as usize;
    // -log p_psi(U_hat | x_t, a_t), averaged over the N targets of each start, then the starts.
    let nll = (0..(N * B) as usize)
        .map(|r| {
            let j = r % b;
            let target = hand.reward_sum[r] + d * hand.bootstrap[r];
            let z = (target - p_mean[j]) / p_std[j];
            0.5 * z * z + (p_std[j] * (2.0 * std::f64::consts::PI).sqrt()).ln()
        })
        .sum::<f64>()
        / (N * B) as f64;
    assert_close(&values(&agent.value_loss(&terms)), &[nll], "sample eq. 13");
}

/// `behavior_step` reports the terms that `behavior_terms` assembles under
/// the seed of its step counter, and trains on them.
#[test]
fn behavior_step_reports_the_terms_it_assembles() {
    let _lock = RNG.lock().unwrap_or_else(|e| e.into_inner());
    for value_loss in [ValueLoss::ClosedForm, ValueLoss::Sample] {
        let mut agent = Agent::new_seeded(wiring_config(value_loss), 11).unwrap();
        let world = graded();
        let counters = agent.counters().clone();
        drive::nn::seeding::seed_step(counters.seed, "behavior", counters.get("behavior"));
        let terms = agent
            .behavior_terms(&world, &starts(B), &Utility::Exp)
            .unwrap();
        let mean = |t: &Tensor| values(t).iter().sum::<f64>() / values(t).len() as f64;
        let expect = (
            mean(&terms.kl2),
            mean(&terms.j_u),
            mean(&terms.bootstrapped.mean),
            mean(&terms.bootstrapped.std),
            mean(&agent.value_loss(&terms)),
            mean(&terms.policy_loss),
        );
        let stats = agent.behavior_step(&world, &starts(B)).unwrap();
        let got = (
            stats.kl2,
            stats.j_u,
            stats.u_mean,
            stats.u_std,
            stats.value_loss,
            stats.policy_loss,
        );
        let (g, e) = (
            [got.0, got.1, got.2, got.3, got.4, got.5],
            [expect.0, expect.1, expect.2, expect.3, expect.4, expect.5],
        );
        assert_close(&g, &e, &format!("behavior_step stats ({value_loss:?})"));
        assert!(stats.actor_grad_norm > 0.0 && stats.value_grad_norm > 0.0);
    }
}

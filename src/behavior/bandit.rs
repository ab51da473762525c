//! DRIVE's objective on a multi-armed bandit (paper Fig. 3, App. C.3), and
//! the epsilon-greedy baseline it is compared with.
//!
//! A bandit has one state and each pull ends the episode, so the return of
//! an arm is its reward: there is nothing to imagine (the branching step is
//! the whole trajectory). Every term of the bound (eq. 9) stays, in the
//! form a one-state, one-step problem gives it:
//! - posterior `q_phi(a)` and policy `pi_theta(a)` are categoricals (a
//!   table of logits each); `J_KL1 = KL(q_phi || pi_theta)` is exact;
//! - the value distribution `p_psi(U|a)` is one Normal per arm (a table of
//!   means and pre-softplus stds);
//! - `q(U|a)` is the Normal whose moments are those of the rewards observed
//!   on arm `a` (eq. 12 with the pulls as trajectories: the episode ends, so
//!   no bootstrapped `sigma_psi` term). Where the data cannot give a moment
//!   (no pull yet: both; one pull: the spread), it comes from `p_psi`
//!   itself, the zero-horizon bootstrap of eq. 11;
//! - `J_U = E_{q_phi} E_{q(U|a)}[log u(U)]`; the inner expectation uses
//!   fixed Normal quantile nodes, exact for `exp` (log u linear) and a
//!   deterministic quadrature for any other utility;
//! - `J_KL2 = E_{q_phi} KL(q(U|a) || p_psi(U|a))`;
//! - the value loss is the closed-form cross-entropy of eq. 13, weighted by
//!   `q_phi` as the bound's derivative in `psi` weights it.
//!
//! Actions are drawn from the policy `pi_theta`: in Algorithm 1 the
//! posterior only picks the branching action inside imagination, while
//! `pi_theta` is the behaviour that the improvement theorems (5.1, 5.2) are
//! about and that acts after the branch.
//!
//! Many independent runs (seeds) are one batch: every tensor has a leading
//! seed dimension, the losses are summed over it and Adam is elementwise,
//! so each seed's run is exactly what it would be alone.

pub mod experiment;
pub mod plot;

use anyhow::{bail, ensure, Context, Result};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

use super::distributions::{normal_cross_entropy, normal_kl};
use super::utility::LogUtility;

/// Settings of the DRIVE bandit learner.
#[derive(Debug, Clone)]
pub struct DriveBanditConfig {
    /// Adam learning rate of the posterior and policy logits (eq. 14).
    pub actor_lr: f64,
    /// Adam learning rate of the value table `psi` (eq. 13).
    pub critic_lr: f64,
    /// Gradient updates after each pull.
    pub updates_per_step: usize,
    /// Initial mean of every `p_psi(U|a)`.
    pub value_init_mean: f64,
    /// Initial std of every `p_psi(U|a)`.
    pub value_init_std: f64,
    /// Floor on the stds of `p_psi` and of `q(U|a)` (a single-valued arm
    /// would otherwise make the KL infinite).
    pub min_std: f64,
    /// Quantile nodes for `E_{q(U|a)}[log u(U)]`.
    pub quadrature_nodes: i64,
    /// Adam epsilon (the paper's 1e-7).
    pub adam_eps: f64,
    /// Fit `p_psi(U|a)` on every pulled arm with equal weight instead of
    /// weighting each arm by `q_phi(a)` (the bound's own weighting). With the
    /// bound's weighting an arm the posterior has left stops being learnt,
    /// so its stale value keeps `J_KL2` high there (see the notes of Fig. 3).
    pub critic_all_arms: bool,
}

impl Default for DriveBanditConfig {
    fn default() -> Self {
        DriveBanditConfig {
            actor_lr: 0.05,
            critic_lr: 0.05,
            updates_per_step: 1,
            value_init_mean: 0.0,
            value_init_std: 1.0,
            min_std: 0.01,
            quadrature_nodes: 32,
            adam_eps: 1e-7,
            critic_all_arms: false,
        }
    }
}

impl DriveBanditConfig {
    /// Checks that every setting is usable.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr), ("min_std", self.min_std)] {
            ensure!(v.is_finite() && v > 0.0, "drive bandit: {name} must be > 0, got {v}");
        }
        ensure!(
            self.value_init_std.is_finite() && self.value_init_std > self.min_std,
            "drive bandit: value_init_std must exceed min_std ({}), got {}",
            self.min_std,
            self.value_init_std
        );
        ensure!(self.value_init_mean.is_finite(), "drive bandit: value_init_mean must be finite");
        ensure!(self.updates_per_step >= 1, "drive bandit: updates_per_step must be >= 1");
        ensure!(self.quadrature_nodes >= 1, "drive bandit: quadrature_nodes must be >= 1");
        ensure!(self.adam_eps > 0.0, "drive bandit: adam_eps must be > 0");
        Ok(())
    }
}

/// Running count, mean and sum of squared deviations (Welford) of the
/// rewards seen on each arm, for a batch of runs.
#[derive(Debug, Clone)]
pub struct RewardStats {
    arms: usize,
    count: Vec<f64>,
    mean: Vec<f64>,
    sq_dev: Vec<f64>,
}

impl RewardStats {
    pub fn new(runs: usize, arms: usize) -> Self {
        RewardStats { arms, count: vec![0.0; runs * arms], mean: vec![0.0; runs * arms], sq_dev: vec![0.0; runs * arms] }
    }

    /// Adds reward `r` of arm `arm` in run `run`.
    pub fn push(&mut self, run: usize, arm: usize, r: f64) {
        let i = run * self.arms + arm;
        self.count[i] += 1.0;
        let delta = r - self.mean[i];
        self.mean[i] += delta / self.count[i];
        self.sq_dev[i] += delta * (r - self.mean[i]);
    }

    /// Pulls per arm, row-major `[run][arm]`.
    pub fn counts(&self) -> &[f64] {
        &self.count
    }

    /// Sample means per arm (0 where unpulled).
    pub fn means(&self) -> &[f64] {
        &self.mean
    }

    /// Unbiased sample variances (0 where fewer than 2 pulls).
    pub fn variances(&self) -> Vec<f64> {
        self.count.iter().zip(&self.sq_dev).map(|(&n, &s)| if n >= 2.0 { s / (n - 1.0) } else { 0.0 }).collect()
    }
}

/// Every term of the bandit's bound for one update, each a per-run tensor
/// `[runs]` (before summing over runs).
#[derive(Debug)]
pub struct BanditTerms {
    /// `J_KL1 = KL(q_phi || pi_theta)`, exact for categoricals.
    pub kl1: Tensor,
    /// `J_U = E_{q_phi} E_{q(U|a)}[log u(U)]`.
    pub j_u: Tensor,
    /// `J_KL2 = E_{q_phi} KL(q(U|a) || p_psi(U|a))`.
    pub kl2: Tensor,
    /// Posterior and policy loss `-J_U + J_KL1 + J_KL2` (eq. 14).
    pub actor_loss: Tensor,
    /// Value loss, the cross-entropy `E_{q_phi} E_{q(U|a)}[-log p_psi(U|a)]` (eq. 13).
    pub value_loss: Tensor,
}

/// Exact KL between categoricals given by logits, over the last dimension.
pub fn categorical_kl(q_logits: &Tensor, p_logits: &Tensor) -> Tensor {
    let log_q = q_logits.log_softmax(-1, Kind::Float);
    let log_p = p_logits.log_softmax(-1, Kind::Float);
    (log_q.exp() * (&log_q - log_p)).sum_dim_intlist(-1, false, Kind::Float)
}

/// DRIVE on a bandit, for `runs` independent runs at once.
pub struct DriveBandit {
    cfg: DriveBanditConfig,
    runs: usize,
    arms: usize,
    /// `phi`: posterior logits `[runs, arms]`.
    posterior_logits: Tensor,
    /// `theta`: policy logits `[runs, arms]`.
    policy_logits: Tensor,
    /// `psi`: means of `p_psi(U|a)`, `[runs, arms]`.
    value_mean: Tensor,
    /// `psi`: pre-softplus stds of `p_psi(U|a)`, `[runs, arms]`.
    value_raw_std: Tensor,
    actor_opt: nn::Optimizer,
    critic_opt: nn::Optimizer,
    /// Standard Normal quantile nodes `[nodes]` for `E_q[log u(U)]`.
    nodes: Tensor,
    stats: RewardStats,
    rngs: Vec<StdRng>,
    // Kept alive: the optimisers hold their variables.
    _actor_vs: nn::VarStore,
    _critic_vs: nn::VarStore,
}

impl DriveBandit {
    /// A learner per seed; `seeds[i]` seeds run `i`'s action sampling.
    pub fn new(arms: usize, seeds: &[u64], cfg: DriveBanditConfig) -> Result<Self> {
        cfg.validate()?;
        ensure!(arms >= 2, "drive bandit: need at least 2 arms, got {arms}");
        ensure!(!seeds.is_empty(), "drive bandit: need at least one seed");
        let runs = seeds.len();
        let shape = [runs as i64, arms as i64];
        let actor_vs = nn::VarStore::new(Device::Cpu);
        let critic_vs = nn::VarStore::new(Device::Cpu);
        // Uniform posterior and policy: nothing is known yet.
        let posterior_logits = actor_vs.root().zeros("posterior_logits", &shape);
        let policy_logits = actor_vs.root().zeros("policy_logits", &shape);
        let value_mean = critic_vs.root().var_copy("value_mean", &Tensor::full(shape, cfg.value_init_mean, (Kind::Float, Device::Cpu)));
        // softplus(raw) + min_std = init std  =>  raw = log(exp(std - min_std) - 1).
        let raw = ((cfg.value_init_std - cfg.min_std).exp() - 1.0).ln();
        let value_raw_std = critic_vs.root().var_copy("value_raw_std", &Tensor::full(shape, raw, (Kind::Float, Device::Cpu)));
        let adam = nn::Adam { eps: cfg.adam_eps, ..Default::default() };
        let actor_opt = adam.build(&actor_vs, cfg.actor_lr).context("drive bandit: actor optimiser")?;
        let critic_opt = adam.build(&critic_vs, cfg.critic_lr).context("drive bandit: critic optimiser")?;
        // Midpoint quantiles of N(0,1): symmetric, so their mean is exactly 0.
        let k = cfg.quadrature_nodes;
        let probs = (Tensor::arange(k, (Kind::Double, Device::Cpu)) + 0.5) / k as f64;
        let nodes = ((probs * 2.0 - 1.0).erfinv() * std::f64::consts::SQRT_2).to_kind(Kind::Float);
        let rngs = seeds.iter().map(|&s| StdRng::seed_from_u64(s ^ 0x5EED_AC7_0000)).collect();
        Ok(DriveBandit {
            runs,
            arms,
            posterior_logits,
            policy_logits,
            value_mean,
            value_raw_std,
            actor_opt,
            critic_opt,
            nodes,
            stats: RewardStats::new(runs, arms),
            rngs,
            cfg,
            _actor_vs: actor_vs,
            _critic_vs: critic_vs,
        })
    }

    pub fn runs(&self) -> usize {
        self.runs
    }

    /// `pi_theta(a)` per run, `[runs, arms]`.
    pub fn policy_probs(&self) -> Tensor {
        tch::no_grad(|| self.policy_logits.softmax(-1, Kind::Float))
    }

    /// `q_phi(a)` per run, `[runs, arms]`.
    pub fn posterior_probs(&self) -> Tensor {
        tch::no_grad(|| self.posterior_logits.softmax(-1, Kind::Float))
    }

    /// Mean and std of `p_psi(U|a)`, each `[runs, arms]`.
    pub fn value_dist(&self) -> (Tensor, Tensor) {
        tch::no_grad(|| (self.value_mean.copy(), self.value_std()))
    }

    fn value_std(&self) -> Tensor {
        self.value_raw_std.softplus() + self.cfg.min_std
    }

    /// The reward statistics behind `q(U|a)`.
    pub fn stats(&self) -> &RewardStats {
        &self.stats
    }

    /// Draws one arm per run from `pi_theta`.
    pub fn act(&mut self) -> Result<Vec<usize>> {
        let probs = Vec::<f32>::try_from(self.policy_probs().flatten(0, -1)).context("drive bandit: reading pi")?;
        let arms = self.arms;
        Ok(self.rngs.iter_mut().enumerate().map(|(run, rng)| sample_categorical(&probs[run * arms..(run + 1) * arms], rng)).collect())
    }

    /// Records the reward each run got from the arm it pulled.
    pub fn observe(&mut self, arms: &[usize], rewards: &[f64]) -> Result<()> {
        ensure!(
            arms.len() == self.runs && rewards.len() == self.runs,
            "drive bandit: expected {} arms and rewards, got {} and {}",
            self.runs,
            arms.len(),
            rewards.len()
        );
        for (run, (&a, &r)) in arms.iter().zip(rewards).enumerate() {
            ensure!(a < self.arms, "drive bandit: arm {a} out of range 0..{}", self.arms);
            ensure!(r.is_finite(), "drive bandit: reward must be finite, got {r}");
            self.stats.push(run, a, r);
        }
        Ok(())
    }

    /// Moments of `q(U|a)`, each `[runs, arms]`, from the reward statistics;
    /// `p_psi` fills in what the data cannot determine (see the module docs).
    pub fn target_moments(&self) -> (Tensor, Tensor, Tensor) {
        let shape = [self.runs as i64, self.arms as i64];
        let count = Tensor::from_slice(self.stats.counts()).view(shape).to_kind(Kind::Float);
        let mean = Tensor::from_slice(self.stats.means()).view(shape).to_kind(Kind::Float);
        let std = Tensor::from_slice(&self.stats.variances()).view(shape).to_kind(Kind::Float).sqrt().clamp_min(self.cfg.min_std);
        let (p_mean, p_std) = self.value_dist();
        let seen = count.ge(1.0);
        let spread_known = count.ge(2.0);
        // eq. 12: mean and variance of the observed returns of each arm.
        let q_mean = mean.where_self(&seen, &p_mean);
        let q_std = std.where_self(&spread_known, &p_std);
        (q_mean, q_std, seen)
    }

    /// Every term of the bound for the current parameters and data.
    pub fn terms(&self, utility: &dyn LogUtility) -> Result<BanditTerms> {
        let (q_mean, q_std, seen) = self.target_moments();
        let log_q = self.posterior_logits.log_softmax(-1, Kind::Float);
        let q = log_q.exp();
        let kl1 = categorical_kl(&self.posterior_logits, &self.policy_logits); // J_KL1, eq. 9
        // E_{q(U|a)}[log u(U)] on the nodes: U = mean + std * node, [runs, arms, nodes].
        let returns = q_mean.unsqueeze(-1) + q_std.unsqueeze(-1) * self.nodes.view([1, 1, -1]);
        let log_u = utility.log_utility(&returns).with_context(|| format!("drive bandit: utility {}", utility.name()))?;
        ensure!(
            log_u.size() == returns.size(),
            "drive bandit: utility {} changed the shape {:?} of the returns to {:?}",
            utility.name(),
            returns.size(),
            log_u.size()
        );
        let arm_utility = log_u.mean_dim(-1, false, Kind::Float).detach();
        let j_u = (&q * arm_utility).sum_dim_intlist(-1, false, Kind::Float); // J_U, eq. 9
        let p_std = self.value_std();
        let arm_kl2 = normal_kl(&q_mean, &q_std, &self.value_mean.detach(), &p_std.detach());
        let kl2 = (&q * arm_kl2).sum_dim_intlist(-1, false, Kind::Float); // J_KL2, eq. 9
        let actor_loss = -&j_u + &kl1 + &kl2; // eq. 14
        let seen = seen.to_kind(Kind::Float);
        let weight = if self.cfg.critic_all_arms { seen } else { q.detach() * seen };
        let value_loss = (weight * normal_cross_entropy(&q_mean, &q_std, &self.value_mean, &p_std)).sum_dim_intlist(
            -1,
            false,
            Kind::Float,
        ); // eq. 13
        Ok(BanditTerms { kl1, j_u, kl2, actor_loss, value_loss })
    }

    /// `updates_per_step` Adam steps on eq. 14 (phi, theta) and eq. 13 (psi);
    /// returns the terms of the last one, averaged over runs.
    pub fn update(&mut self, utility: &dyn LogUtility) -> Result<[f64; 5]> {
        let mut last = [0.0; 5];
        for _ in 0..self.cfg.updates_per_step {
            let t = self.terms(utility)?;
            self.actor_opt.zero_grad();
            self.critic_opt.zero_grad();
            // Summed over runs: each run gets its own gradient, unscaled.
            (t.actor_loss.sum(Kind::Float) + t.value_loss.sum(Kind::Float)).backward();
            self.actor_opt.step();
            self.critic_opt.step();
            let avg = |x: &Tensor| x.mean(Kind::Float).double_value(&[]);
            last = [avg(&t.kl1), avg(&t.j_u), avg(&t.kl2), avg(&t.actor_loss), avg(&t.value_loss)];
        }
        if last.iter().any(|v| !v.is_finite()) {
            bail!("drive bandit: a loss term became non-finite: [kl1, j_u, kl2, actor, value] = {last:?}");
        }
        Ok(last)
    }

    /// The parameters, for gradient checks: `(phi, theta, psi_mean, psi_raw_std)`.
    pub fn parameters(&self) -> [&Tensor; 4] {
        [&self.posterior_logits, &self.policy_logits, &self.value_mean, &self.value_raw_std]
    }

    /// Overwrites the logits (tests and analysis).
    pub fn set_logits(&mut self, posterior: &Tensor, policy: &Tensor) -> Result<()> {
        let shape = self.posterior_logits.size();
        ensure!(posterior.size() == shape && policy.size() == shape, "drive bandit: logits must have shape {shape:?}");
        tch::no_grad(|| {
            self.posterior_logits.copy_(posterior);
            self.policy_logits.copy_(policy);
        });
        Ok(())
    }
}

/// Draws an index with the given (unnormalised, non-negative) weights.
fn sample_categorical(weights: &[f32], rng: &mut StdRng) -> usize {
    let total: f64 = weights.iter().map(|&w| w as f64).sum();
    let mut u = rng.random::<f64>() * total;
    for (i, &w) in weights.iter().enumerate() {
        u -= w as f64;
        if u < 0.0 {
            return i;
        }
    }
    weights.len() - 1
}

/// The baseline: epsilon-greedy over sample-mean estimates (initialised at
/// 0, updated incrementally, ties broken at random), one per run.
pub struct EpsilonGreedy {
    epsilon: f64,
    arms: usize,
    stats: RewardStats,
    rngs: Vec<StdRng>,
}

impl EpsilonGreedy {
    pub fn new(arms: usize, seeds: &[u64], epsilon: f64) -> Result<Self> {
        ensure!((0.0..=1.0).contains(&epsilon), "greedy: epsilon must be in [0, 1], got {epsilon}");
        ensure!(arms >= 2, "greedy: need at least 2 arms, got {arms}");
        let rngs = seeds.iter().map(|&s| StdRng::seed_from_u64(s ^ 0x6EED_AC7_0000)).collect();
        Ok(EpsilonGreedy { epsilon, arms, stats: RewardStats::new(seeds.len(), arms), rngs })
    }

    /// One arm per run.
    pub fn act(&mut self) -> Vec<usize> {
        let arms = self.arms;
        let means = self.stats.means();
        self.rngs
            .iter_mut()
            .enumerate()
            .map(|(run, rng)| {
                if rng.random::<f64>() < self.epsilon {
                    return rng.random_range(0..arms);
                }
                let row = &means[run * arms..(run + 1) * arms];
                let best = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let ties: Vec<usize> = (0..arms).filter(|&a| row[a] == best).collect();
                ties[rng.random_range(0..ties.len())]
            })
            .collect()
    }

    pub fn observe(&mut self, arms: &[usize], rewards: &[f64]) {
        for (run, (&a, &r)) in arms.iter().zip(rewards).enumerate() {
            self.stats.push(run, a, r);
        }
    }

    /// The sample-mean estimates, row-major `[run][arm]`.
    pub fn estimates(&self) -> &[f64] {
        self.stats.means()
    }
}

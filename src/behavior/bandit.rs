//! DRIVE's objective on a multi-armed bandit (paper Fig. 3, App. C.3), and
//! the epsilon-greedy baseline it is compared with.
//!
//! App. C.3 gives the bandit but not the agent, so this module is the
//! bound of eq. 9 specialised to one state and one-step episodes; every
//! choice the paper leaves open is named here and in [`DriveBanditConfig`].
//!
//! - Posterior `q_phi(a|O=1)` and policy `pi_theta(a)` are categoricals, a
//!   table of logits each, both uniform at the start; `J_KL1 = KL(q_phi ||
//!   pi_theta)` is the exact categorical KL ([`categorical_kl`]).
//! - The value distribution `p_psi(U|a)` is one Normal per arm (a table of
//!   means and log-stds). Before any data it is the Normal with the moments
//!   of the uniform law on the reward range `[m, M]` (the bound only assumes
//!   bounded rewards, Assumption 3.1, and `[m, M]` is all App. C.3 says).
//! - `q(U|a)`: each pull ends the episode, so in eq. 11 the H-step sum is
//!   the one reward and there is no bootstrap term. Its rewards come from the
//!   "model" of the one-state world, the Normal fitted by maximum likelihood
//!   to the rewards observed on arm `a` (what the world model's Normal reward
//!   head is in the full algorithm): eq. 12 with the sample mean and the
//!   maximum-likelihood variance (the population variance, as eq. 12's
//!   variance over trajectories in `objective.rs`). Where the data cannot give a moment (no pull yet: both;
//!   one pull: the spread) it comes from `p_psi` itself, the zero-step
//!   bootstrap of eq. 11.
//! - `J_U = E_{q_phi} E_{q(U|a)}[log u(U)]` (eqs. 9-10), on fixed Normal
//!   quantile nodes: exact for `u = exp` (log u linear), a deterministic
//!   quadrature for any other utility. Like the main agent it leaves out the
//!   constant `-U_max` of eq. 9 (`U_max = M`), which has no gradient.
//! - `J_KL2 = E_{q_phi} KL(q(U|a) || p_psi(U|a))`, the Normal KL (eq. 9),
//!   with `p_psi` from before this step's value update (Algorithm 1 updates
//!   the posterior and policy first, then the value distribution).
//! - The posterior and policy descend eq. 14 with Adam. The expectations over
//!   `q_phi` are exact sums over the arms (one state: nothing to sample).
//! - The value loss is the cross-entropy of eq. 13, weighted by `q_phi(a)`
//!   as the bound's derivative in `psi` weights it (Algorithm 1 fits the
//!   value at the posterior's actions). [`CriticUpdate`] says how `psi`
//!   follows it: by default its exact minimiser, the table `p_psi = q`.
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

use anyhow::{bail, ensure, Context, Result};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

use super::distributions::{normal_cross_entropy, normal_kl};
use super::utility::LogUtility;
use crate::env::bandit::{PAPER_HIGH, PAPER_LOW};

/// How `psi` follows the value loss (eq. 13) after each posterior and
/// policy update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CriticUpdate {
    /// Set `p_psi(U|a) = q(U|a)` on every pulled arm: the exact minimiser of
    /// eq. 13 over a table, for any positive weight `q_phi(a)`, i.e. the
    /// value optimiser run to convergence. `J_KL2` is then the divergence
    /// of the new target from the fit made before the last reward came in.
    ///
    /// The default because a slow critic turns `J_KL2` against the optimal
    /// arm: `KL(q || p)` grows like `ln(std_p / std_q)` while `p_psi` is
    /// wider than the target, and a_4's target std is 0.06 against the
    /// prior's 2.6, so the posterior leaves a_4 before an Adam critic has
    /// shrunk its std (measured, 50 seeds x 1000 steps: Adam at 0.05 puts
    /// 0.0 of the last 100 pulls on a_4, at 0.2 about half).
    Exact,
    /// One Adam step on eq. 13 per update (learning rate `critic_lr`), the
    /// log-stds projected back onto `std >= min_std` after each step.
    Adam,
}

impl CriticUpdate {
    /// Parses `"exact"` or `"adam"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "exact" => Ok(CriticUpdate::Exact),
            "adam" => Ok(CriticUpdate::Adam),
            other => {
                bail!("drive bandit: unknown critic {other:?}; valid critics: \"exact\", \"adam\"")
            }
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            CriticUpdate::Exact => "exact",
            CriticUpdate::Adam => "adam",
        }
    }
}

/// Mean and std of the uniform law on `[low, high]`, `((low + high) / 2,
/// (high - low) / sqrt(12))`: the least-informed Normal prior for a reward
/// known only to lie in that range.
pub fn reward_range_prior(low: f64, high: f64) -> (f64, f64) {
    ((low + high) / 2.0, (high - low) / 12f64.sqrt())
}

/// Settings of the DRIVE bandit learner. The paper's networks use Adam at
/// 8e-5 (Table 2); over a 1000-step run a table of logits at that rate
/// would stay uniform, so the rates here are the bandit's own.
#[derive(Debug, Clone)]
pub struct DriveBanditConfig {
    /// Adam learning rate of the posterior and policy logits (eq. 14). Adam
    /// moves a logit by at most about this much per update, so 0.05 lets a
    /// log-odds gap of ln(1000) ~ 7 open within ~150 of the 1000 steps.
    pub actor_lr: f64,
    /// How `psi` follows eq. 13.
    pub critic: CriticUpdate,
    /// Adam learning rate of the value table `psi` (eq. 13), for
    /// [`CriticUpdate::Adam`] only.
    pub critic_lr: f64,
    /// Updates (eq. 14, then eq. 13) after each pull; one by default, the
    /// pull being the only new data (there is no replay to resample).
    pub updates_per_step: usize,
    /// Initial mean of every `p_psi(U|a)`; by default the middle of the
    /// paper's reward range (see [`reward_range_prior`]).
    pub value_init_mean: f64,
    /// Initial std of every `p_psi(U|a)`; by default the uniform law's std.
    pub value_init_std: f64,
    /// Floor on the stds of `p_psi` and of `q(U|a)` (a single-valued arm
    /// would otherwise make the KL infinite).
    pub min_std: f64,
    /// Quantile nodes for `E_{q(U|a)}[log u(U)]`.
    pub quadrature_nodes: i64,
    /// Adam epsilon (the paper's 1e-7).
    pub adam_eps: f64,
    /// With [`CriticUpdate::Adam`]: fit `p_psi(U|a)` on every pulled arm
    /// with equal weight instead of weighting each arm by `q_phi(a)` (the
    /// bound's own weighting), under which an arm the posterior has left
    /// stops being learnt. No effect on the exact critic.
    pub critic_all_arms: bool,
    /// Keep `J_KL2` in eq. 14 (false: the "no regularizer" ablation of
    /// Fig. 4a; the value distribution is still fitted).
    pub regularizer: bool,
}

impl Default for DriveBanditConfig {
    fn default() -> Self {
        let (value_init_mean, value_init_std) = reward_range_prior(PAPER_LOW, PAPER_HIGH);
        DriveBanditConfig {
            actor_lr: 0.05,
            critic: CriticUpdate::Exact,
            critic_lr: 0.05,
            updates_per_step: 1,
            value_init_mean,
            value_init_std,
            min_std: 0.01,
            quadrature_nodes: 32,
            adam_eps: 1e-7,
            critic_all_arms: false,
            regularizer: true,
        }
    }
}

impl DriveBanditConfig {
    /// Checks that every setting is usable.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("min_std", self.min_std),
        ] {
            ensure!(
                v.is_finite() && v > 0.0,
                "drive bandit: {name} must be > 0, got {v}"
            );
        }
        ensure!(
            self.value_init_std.is_finite() && self.value_init_std >= self.min_std,
            "drive bandit: value_init_std must be at least min_std ({}), got {}",
            self.min_std,
            self.value_init_std
        );
        ensure!(
            self.value_init_mean.is_finite(),
            "drive bandit: value_init_mean must be finite"
        );
        ensure!(
            self.updates_per_step >= 1,
            "drive bandit: updates_per_step must be >= 1"
        );
        ensure!(
            self.quadrature_nodes >= 1,
            "drive bandit: quadrature_nodes must be >= 1"
        );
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
        RewardStats {
            arms,
            count: vec![0.0; runs * arms],
            mean: vec![0.0; runs * arms],
            sq_dev: vec![0.0; runs * arms],
        }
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

    /// Maximum-likelihood (population) variances, `sum (r - mean)^2 / n`:
    /// the variance of the Normal reward model fitted to the arm's rewards
    /// (0 where fewer than 2 pulls).
    pub fn variances(&self) -> Vec<f64> {
        self.count
            .iter()
            .zip(&self.sq_dev)
            .map(|(&n, &s)| if n >= 2.0 { s / n } else { 0.0 })
            .collect()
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
    /// `J_KL2 = E_{q_phi} KL(q(U|a) || p_psi(U|a))` (0 when the regularizer
    /// is switched off).
    pub kl2: Tensor,
    /// Posterior and policy loss `-J_U + J_KL1 + J_KL2` (eq. 14).
    pub actor_loss: Tensor,
    /// Value loss, the cross-entropy `E_{q_phi} E_{q(U|a)}[-log p_psi(U|a)]`
    /// (eq. 13), over the pulled arms.
    pub value_loss: Tensor,
}

/// Exact KL between categoricals given by logits, over the last dimension:
/// `sum_a q(a) (log q(a) - log p(a))`.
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
    /// `psi`: log-stds of `p_psi(U|a)`, `[runs, arms]`. The log makes an
    /// Adam step a relative change of the std, whose scale differs by a
    /// factor ~30 between the arms (0.06 to 1.7).
    value_log_std: Tensor,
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
        let value_mean = critic_vs.root().var_copy(
            "value_mean",
            &Tensor::full(shape, cfg.value_init_mean, (Kind::Float, Device::Cpu)),
        );
        let value_log_std = critic_vs.root().var_copy(
            "value_log_std",
            &Tensor::full(shape, cfg.value_init_std.ln(), (Kind::Float, Device::Cpu)),
        );
        let adam = nn::Adam {
            eps: cfg.adam_eps,
            ..Default::default()
        };
        let actor_opt = adam
            .build(&actor_vs, cfg.actor_lr)
            .context("drive bandit: actor optimiser")?;
        let critic_opt = adam
            .build(&critic_vs, cfg.critic_lr)
            .context("drive bandit: critic optimiser")?;
        // Midpoint quantiles of N(0,1): symmetric, so their mean is exactly 0.
        let k = cfg.quadrature_nodes;
        let probs = (Tensor::arange(k, (Kind::Double, Device::Cpu)) + 0.5) / k as f64;
        let nodes = ((probs * 2.0 - 1.0).erfinv() * std::f64::consts::SQRT_2).to_kind(Kind::Float);
        let rngs = seeds
            .iter()
            .map(|&s| StdRng::seed_from_u64(s ^ 0x05EE_DAC7_0000))
            .collect();
        Ok(DriveBandit {
            runs,
            arms,
            posterior_logits,
            policy_logits,
            value_mean,
            value_log_std,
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

    pub fn config(&self) -> &DriveBanditConfig {
        &self.cfg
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
        self.value_log_std.exp()
    }

    /// The reward statistics behind `q(U|a)`.
    pub fn stats(&self) -> &RewardStats {
        &self.stats
    }

    /// Draws one arm per run from `pi_theta`.
    pub fn act(&mut self) -> Result<Vec<usize>> {
        let probs = Vec::<f32>::try_from(self.policy_probs().flatten(0, -1))
            .context("drive bandit: reading pi")?;
        let arms = self.arms;
        Ok(self
            .rngs
            .iter_mut()
            .enumerate()
            .map(|(run, rng)| sample_categorical(&probs[run * arms..(run + 1) * arms], rng))
            .collect())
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
        for (&a, &r) in arms.iter().zip(rewards) {
            ensure!(
                a < self.arms,
                "drive bandit: arm {a} out of range 0..{}",
                self.arms
            );
            ensure!(
                r.is_finite(),
                "drive bandit: reward must be finite, got {r}"
            );
        }
        for (run, (&a, &r)) in arms.iter().zip(rewards).enumerate() {
            self.stats.push(run, a, r);
        }
        Ok(())
    }

    /// Moments of `q(U|a)` and the mask of pulled arms, each `[runs, arms]`,
    /// from the reward statistics; `p_psi` fills in what the data cannot
    /// determine (see the module docs).
    pub fn target_moments(&self) -> (Tensor, Tensor, Tensor) {
        let shape = [self.runs as i64, self.arms as i64];
        let count = Tensor::from_slice(self.stats.counts())
            .view(shape)
            .to_kind(Kind::Float);
        let mean = Tensor::from_slice(self.stats.means())
            .view(shape)
            .to_kind(Kind::Float);
        let std = Tensor::from_slice(&self.stats.variances())
            .view(shape)
            .to_kind(Kind::Float)
            .sqrt()
            .clamp_min(self.cfg.min_std);
        let (p_mean, p_std) = self.value_dist();
        let seen = count.ge(1.0);
        let spread_known = count.ge(2.0);
        // eq. 12 with one-step episodes: the moments of the arm's reward model.
        let q_mean = mean.where_self(&seen, &p_mean);
        let q_std = std.where_self(&spread_known, &p_std);
        (q_mean, q_std, seen)
    }

    /// Every term of the bound for the current parameters and data.
    pub fn terms(&self, utility: &dyn LogUtility) -> Result<BanditTerms> {
        let (q_mean, q_std, seen) = self.target_moments();
        let q = self.posterior_logits.softmax(-1, Kind::Float);
        // J_KL1, eq. 9.
        let kl1 = categorical_kl(&self.posterior_logits, &self.policy_logits);
        // E_{q(U|a)}[log u(U)] on the nodes: U = mean + std * node, [runs, arms, nodes].
        let returns = q_mean.unsqueeze(-1) + q_std.unsqueeze(-1) * self.nodes.view([1, 1, -1]);
        let log_u = utility
            .log_utility(&returns)
            .with_context(|| format!("drive bandit: utility {}", utility.name()))?;
        ensure!(
            log_u.size() == returns.size(),
            "drive bandit: utility {} changed the shape {:?} of the returns to {:?}",
            utility.name(),
            returns.size(),
            log_u.size()
        );
        // q(U|a) does not depend on phi here (no imagined actions after the
        // pull), so J_U's gradient is the score of q_phi alone.
        let arm_utility = log_u.mean_dim(-1, false, Kind::Float).detach();
        let j_u = (&q * arm_utility).sum_dim_intlist(-1, false, Kind::Float); // J_U, eq. 9
        let p_std = self.value_std();
        let kl2 = if self.cfg.regularizer {
            let arm_kl2 = normal_kl(&q_mean, &q_std, &self.value_mean.detach(), &p_std.detach());
            (&q * arm_kl2).sum_dim_intlist(-1, false, Kind::Float) // J_KL2, eq. 9
        } else {
            Tensor::zeros([self.runs as i64], (Kind::Float, Device::Cpu))
        };
        let actor_loss = -&j_u + &kl1 + &kl2; // eq. 14
        let seen = seen.to_kind(Kind::Float);
        let weight = if self.cfg.critic_all_arms {
            seen
        } else {
            q.detach() * seen
        };
        let value_loss = (weight * normal_cross_entropy(&q_mean, &q_std, &self.value_mean, &p_std))
            .sum_dim_intlist(-1, false, Kind::Float); // eq. 13
        Ok(BanditTerms {
            kl1,
            j_u,
            kl2,
            actor_loss,
            value_loss,
        })
    }

    /// `updates_per_step` updates, each an Adam step on eq. 14 (phi, theta)
    /// followed by the value update of eq. 13 (psi), in Algorithm 1's order;
    /// returns the terms of the last one, averaged over runs:
    /// `[kl1, j_u, kl2, actor_loss, value_loss]`.
    pub fn update(&mut self, utility: &dyn LogUtility) -> Result<[f64; 5]> {
        let mut last = [0.0; 5];
        for _ in 0..self.cfg.updates_per_step {
            let t = self.terms(utility)?;
            self.actor_opt.zero_grad();
            self.critic_opt.zero_grad();
            // Summed over runs: each run gets its own gradient, unscaled.
            match self.cfg.critic {
                CriticUpdate::Exact => t.actor_loss.sum(Kind::Float).backward(),
                CriticUpdate::Adam => {
                    (t.actor_loss.sum(Kind::Float) + t.value_loss.sum(Kind::Float)).backward()
                }
            }
            self.actor_opt.step();
            match self.cfg.critic {
                CriticUpdate::Exact => self.fit_value_exactly(),
                CriticUpdate::Adam => {
                    self.critic_opt.step();
                    let floor = self.cfg.min_std.ln();
                    tch::no_grad(|| {
                        let _ = self.value_log_std.clamp_min_(floor);
                    });
                }
            }
            let avg = |x: &Tensor| x.mean(Kind::Float).double_value(&[]);
            last = [
                avg(&t.kl1),
                avg(&t.j_u),
                avg(&t.kl2),
                avg(&t.actor_loss),
                avg(&t.value_loss),
            ];
        }
        if last.iter().any(|v| !v.is_finite()) {
            bail!("drive bandit: a loss term became non-finite: [kl1, j_u, kl2, actor, value] = {last:?}");
        }
        Ok(last)
    }

    /// `p_psi(U|a) = q(U|a)` on the pulled arms: the minimiser of eq. 13,
    /// whose per-arm cross-entropy `H(q, p) = H(q) + KL(q || p)` is least at
    /// `p = q` whatever the weight `q_phi(a) > 0`.
    fn fit_value_exactly(&mut self) {
        let (q_mean, q_std, seen) = self.target_moments();
        // Arms with one pull take their spread from p_psi: leave it bit-exact.
        let spread_known = Tensor::from_slice(self.stats.counts())
            .view([self.runs as i64, self.arms as i64])
            .ge(2.0);
        tch::no_grad(|| {
            let mean = q_mean.where_self(&seen, &self.value_mean);
            let log_std = q_std.log().where_self(&spread_known, &self.value_log_std);
            self.value_mean.copy_(&mean);
            self.value_log_std.copy_(&log_std);
        });
    }

    /// The parameters, for gradient checks: `(phi, theta, psi_mean, psi_log_std)`.
    pub fn parameters(&self) -> [&Tensor; 4] {
        [
            &self.posterior_logits,
            &self.policy_logits,
            &self.value_mean,
            &self.value_log_std,
        ]
    }

    /// Overwrites the logits (tests and analysis).
    pub fn set_logits(&mut self, posterior: &Tensor, policy: &Tensor) -> Result<()> {
        let shape = self.posterior_logits.size();
        ensure!(
            posterior.size() == shape && policy.size() == shape,
            "drive bandit: logits must have shape {shape:?}"
        );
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
        ensure!(
            (0.0..=1.0).contains(&epsilon),
            "greedy: epsilon must be in [0, 1], got {epsilon}"
        );
        ensure!(arms >= 2, "greedy: need at least 2 arms, got {arms}");
        let rngs = seeds
            .iter()
            .map(|&s| StdRng::seed_from_u64(s ^ 0x06EE_DAC7_0000))
            .collect();
        Ok(EpsilonGreedy {
            epsilon,
            arms,
            stats: RewardStats::new(seeds.len(), arms),
            rngs,
        })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::utility::Utility;

    const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

    fn values(t: &Tensor) -> Vec<f64> {
        Vec::<f64>::try_from(t.to_kind(Kind::Double).flatten(0, -1)).unwrap()
    }

    fn softmax(x: &[f64]) -> Vec<f64> {
        let m = x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = x.iter().map(|v| (v - m).exp()).collect();
        let z: f64 = e.iter().sum();
        e.iter().map(|v| v / z).collect()
    }

    fn normal_kl_f64(mq: f64, sq: f64, mp: f64, sp: f64) -> f64 {
        (sp / sq).ln() + (sq * sq + (mq - mp).powi(2)) / (2.0 * sp * sp) - 0.5
    }

    fn logits(x: &[f64]) -> Tensor {
        Tensor::from_slice(x).to_kind(Kind::Float).view([1, -1])
    }

    #[test]
    fn categorical_kl_is_the_closed_form() {
        let (a, b) = ([0.3, -1.2, 2.0, 0.0], [1.0, 0.0, -0.5, 0.7]);
        let (q, p) = (softmax(&a), softmax(&b));
        let want: f64 = q.iter().zip(&p).map(|(q, p)| q * (q / p).ln()).sum();
        let got = values(&categorical_kl(&logits(&a), &logits(&b)));
        assert_eq!(got.len(), 1);
        assert!((got[0] - want).abs() < 1e-6, "{got:?} vs {want}");
        // KL(q || q) = 0; logits shifted by a constant are the same law.
        let shifted: Vec<f64> = a.iter().map(|v| v + 3.0).collect();
        let zero = values(&categorical_kl(&logits(&a), &logits(&shifted)));
        assert!(zero[0].abs() < 1e-6);
    }

    /// One run, three arms: arm 0 pulled twice (rewards 1, 3), arm 1 once
    /// (5), arm 2 never.
    fn learner(cfg: DriveBanditConfig) -> DriveBandit {
        let mut d = DriveBandit::new(3, &[7], cfg).unwrap();
        for (arm, r) in [(0, 1.0), (1, 5.0), (0, 3.0)] {
            d.observe(&[arm], &[r]).unwrap();
        }
        d
    }

    const PHI: [f64; 3] = [0.4, -0.3, 1.1];
    const THETA: [f64; 3] = [-0.2, 0.5, 0.0];

    #[test]
    fn terms_match_the_closed_forms() {
        let cfg = DriveBanditConfig::default();
        let (m0, s0) = (cfg.value_init_mean, cfg.value_init_std);
        let mut d = learner(cfg);
        d.set_logits(&logits(&PHI), &logits(&THETA)).unwrap();
        let t = d.terms(&Utility::Exp).unwrap();
        let (q, p) = (softmax(&PHI), softmax(&THETA));
        // q(U|a): arm 0 the ML Normal of {1, 3} = N(2, 1); arm 1 N(5, s0)
        // (spread from p_psi); arm 2 p_psi itself.
        let (qm, qs) = ([2.0, 5.0, m0], [1.0, s0, s0]);
        let kl1: f64 = (0..3).map(|a| q[a] * (q[a] / p[a]).ln()).sum();
        let j_u: f64 = (0..3).map(|a| q[a] * qm[a]).sum(); // u = exp: E_q[U]
        let kl2: f64 = (0..3)
            .map(|a| q[a] * normal_kl_f64(qm[a], qs[a], m0, s0))
            .sum();
        // eq. 13 over the pulled arms 0 and 1.
        let ce: f64 = (0..2)
            .map(|a| {
                q[a] * (s0.ln()
                    + HALF_LN_2PI
                    + (qs[a].powi(2) + (qm[a] - m0).powi(2)) / (2.0 * s0 * s0))
            })
            .sum();
        let close = |got: &Tensor, want: f64, what: &str| {
            let g = values(got)[0];
            assert!(
                (g - want).abs() < 1e-4 * (1.0 + want.abs()),
                "{what}: {g} vs {want}"
            );
        };
        close(&t.kl1, kl1, "kl1");
        close(&t.j_u, j_u, "j_u");
        close(&t.kl2, kl2, "kl2");
        close(&t.value_loss, ce, "value loss");
        close(&t.actor_loss, -j_u + kl1 + kl2, "eq. 14");
        // The unseen arm contributes no KL2: q(U|a) = p_psi there.
        assert!(normal_kl_f64(m0, s0, m0, s0).abs() < 1e-12);
    }

    /// d(eq. 14)/d phi = q (h - E_q h) with h = KL2_a - E[U|a] + log q/pi,
    /// and d/d theta = pi - q.
    #[test]
    fn actor_gradients_match_the_analytic_ones() {
        let cfg = DriveBanditConfig::default();
        let (m0, s0) = (cfg.value_init_mean, cfg.value_init_std);
        let mut d = learner(cfg);
        d.set_logits(&logits(&PHI), &logits(&THETA)).unwrap();
        let t = d.terms(&Utility::Exp).unwrap();
        t.actor_loss.sum(Kind::Float).backward();
        let [phi, theta, mean, log_std] = d.parameters();
        let (q, p) = (softmax(&PHI), softmax(&THETA));
        let (qm, qs) = ([2.0, 5.0, m0], [1.0, s0, s0]);
        let h: Vec<f64> = (0..3)
            .map(|a| normal_kl_f64(qm[a], qs[a], m0, s0) - qm[a] + (q[a] / p[a]).ln())
            .collect();
        let mean_h: f64 = (0..3).map(|a| q[a] * h[a]).sum();
        let (g_phi, g_theta) = (values(&phi.grad()), values(&theta.grad()));
        for a in 0..3 {
            let want = q[a] * (h[a] - mean_h);
            assert!(
                (g_phi[a] - want).abs() < 1e-4,
                "phi[{a}]: {} vs {want}",
                g_phi[a]
            );
            assert!((g_theta[a] - (p[a] - q[a])).abs() < 1e-5, "theta[{a}]");
        }
        // p_psi is held fixed in eq. 14: only eq. 13 moves it.
        for g in [mean.grad(), log_std.grad()] {
            assert!(!g.defined() || values(&g).iter().all(|v| *v == 0.0));
        }
    }

    #[test]
    fn exact_critic_is_the_minimiser_of_eq_13() {
        let cfg = DriveBanditConfig::default();
        let (m0, s0) = (cfg.value_init_mean, cfg.value_init_std);
        let mut d = learner(cfg);
        d.update(&Utility::Exp).unwrap();
        let (mean, std) = d.value_dist();
        let (mean, std) = (values(&mean), values(&std));
        for (a, (m, s)) in [(2.0, 1.0), (5.0, s0), (m0, s0)].iter().enumerate() {
            assert!(
                (mean[a] - m).abs() < 1e-5 && (std[a] - s).abs() < 1e-5,
                "arm {a}"
            );
        }
        // At the minimiser the value loss has no gradient and KL2 vanishes.
        let t = d.terms(&Utility::Exp).unwrap();
        assert!(values(&t.kl2)[0].abs() < 1e-6);
        t.value_loss.sum(Kind::Float).backward();
        let [_, _, mean, log_std] = d.parameters();
        for g in [mean.grad(), log_std.grad()] {
            assert!(
                values(&g).iter().all(|v| v.abs() < 1e-5),
                "{:?}",
                values(&g)
            );
        }
    }

    #[test]
    fn adam_critic_descends_eq_13_and_keeps_the_std_floor() {
        let cfg = DriveBanditConfig {
            critic: CriticUpdate::Adam,
            critic_lr: 0.1,
            ..Default::default()
        };
        let mut d = DriveBandit::new(2, &[1], cfg).unwrap();
        // Arm 0 always pays 4: its q(U|a) has the floor std 0.01.
        for _ in 0..3 {
            d.observe(&[0], &[4.0]).unwrap();
        }
        let first = d.update(&Utility::Exp).unwrap()[4];
        for _ in 0..300 {
            d.update(&Utility::Exp).unwrap();
        }
        let last = d.update(&Utility::Exp).unwrap()[4];
        assert!(last < first, "value loss {first} -> {last}");
        let (mean, std) = d.value_dist();
        let (mean, std) = (values(&mean), values(&std));
        assert!((mean[0] - 4.0).abs() < 0.5, "mean {}", mean[0]);
        assert!(std.iter().all(|s| *s >= 0.01 * (1.0 - 1e-6)), "{std:?}");
    }

    #[test]
    fn regularizer_off_drops_kl2_only() {
        let cfg = DriveBanditConfig {
            regularizer: false,
            ..Default::default()
        };
        let mut off = learner(cfg);
        let mut on = learner(DriveBanditConfig::default());
        off.set_logits(&logits(&PHI), &logits(&THETA)).unwrap();
        on.set_logits(&logits(&PHI), &logits(&THETA)).unwrap();
        let (a, b) = (
            off.terms(&Utility::Exp).unwrap(),
            on.terms(&Utility::Exp).unwrap(),
        );
        assert_eq!(values(&a.kl2), vec![0.0]);
        assert!(values(&b.kl2)[0] > 0.0);
        assert_eq!(values(&a.j_u), values(&b.j_u));
        assert_eq!(values(&a.value_loss), values(&b.value_loss));
    }

    #[test]
    fn reward_stats_are_the_ml_moments() {
        let mut s = RewardStats::new(1, 2);
        let xs = [2.0, 4.5, 3.0, 9.0];
        for x in xs {
            s.push(0, 1, x);
        }
        let mean = xs.iter().sum::<f64>() / 4.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert_eq!(s.counts(), &[0.0, 4.0]);
        assert!((s.means()[1] - mean).abs() < 1e-12);
        assert!((s.variances()[1] - var).abs() < 1e-12);
        assert_eq!(s.variances()[0], 0.0);
        let (m, sd) = reward_range_prior(1.0, 10.0);
        assert_eq!(m, 5.5);
        assert!((sd * sd - 81.0 / 12.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut d = DriveBandit::new(3, &[0], DriveBanditConfig::default()).unwrap();
        assert!(d.observe(&[3], &[1.0]).is_err());
        assert!(d.observe(&[0], &[f64::NAN]).is_err());
        assert!(d.observe(&[0, 1], &[1.0, 2.0]).is_err());
        assert_eq!(
            d.stats().counts(),
            &[0.0; 3],
            "a rejected batch records nothing"
        );
        assert!(DriveBandit::new(1, &[0], DriveBanditConfig::default()).is_err());
        let bad = DriveBanditConfig {
            value_init_std: 0.001,
            ..Default::default()
        };
        assert!(DriveBandit::new(3, &[0], bad).is_err());
        assert!(CriticUpdate::parse("sgd").is_err());
        assert_eq!(CriticUpdate::parse("adam").unwrap(), CriticUpdate::Adam);
    }
}

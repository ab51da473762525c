//! The DRIVE agent: variational posterior q_phi(a|O=1,x), policy
//! pi_theta(a|x) and value distribution p_psi(U|x,a), with behavior learning
//! as in Algorithm 1 of the paper.

pub mod actor_critic;
pub mod behavior_agent;
pub mod config;
pub mod dreamer;

pub use behavior_agent::BehaviorAgent;
pub use config::{ActorCriticConfig, AgentConfig, ValueLoss};
pub use dreamer::{DreamerAgent, DreamerConfig, DreamerStats, EvalAction};

use crate::behavior::distributions::{Beta, Normal};
use crate::behavior::dynamics::{FrozenParameters, Latent, LatentDynamics};
use crate::behavior::objective;
use crate::behavior::utility::{LogUtility, Utility};
use crate::nn::{profile, LayerNormAt, Mlp, MlpConfig, StepCounters};
use actor_critic::{check_features, ActorCritic, Optimisers};
use anyhow::{bail, Result};
use std::path::Path;
use tch::nn::Module;
use tch::{Kind, Tensor};

/// What one behavior update measured (all means over the start states).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BehaviorStats {
    /// J_KL1, the Beta KL between posterior and policy at the start states.
    pub kl1: f64,
    /// J_U, the mean log-utility of the H-step targets.
    pub j_u: f64,
    /// J_KL2, the KL between q(U|x,a) and p_psi(U|x,a) (0 when switched off).
    pub kl2: f64,
    /// The posterior-and-policy loss of eq. 14.
    pub policy_loss: f64,
    /// The value loss of eq. 13.
    pub value_loss: f64,
    /// Entropy of pi_theta (summed over action dimensions) at the imagined
    /// states where it acts.
    pub policy_entropy: f64,
    /// Entropy of the distribution the first action is drawn from (q_phi,
    /// or pi_theta under the posterior=policy ablation) at the start states.
    pub posterior_entropy: f64,
    /// Mean of q(U|x,a) (eq. 12), averaged over start states.
    pub u_mean: f64,
    /// Standard deviation of q(U|x,a) (eq. 12), averaged over start states.
    pub u_std: f64,
    /// Global gradient norm of the posterior and policy before clipping.
    pub actor_grad_norm: f64,
    /// Global gradient norm of the value distribution before clipping.
    pub value_grad_norm: f64,
}

impl BehaviorStats {
    /// The statistics as `(name, value)` pairs, in a fixed order.
    pub fn entries(&self) -> [(&'static str, f64); 11] {
        [
            ("kl1", self.kl1),
            ("j_u", self.j_u),
            ("kl2", self.kl2),
            ("policy_loss", self.policy_loss),
            ("value_loss", self.value_loss),
            ("policy_entropy", self.policy_entropy),
            ("posterior_entropy", self.posterior_entropy),
            ("u_mean", self.u_mean),
            ("u_std", self.u_std),
            ("actor_grad_norm", self.actor_grad_norm),
            ("value_grad_norm", self.value_grad_norm),
        ]
    }
}

/// One imagination of Algorithm 1, graph attached.
#[derive(Debug)]
pub struct Imagination {
    /// Features of the start states x_t `[B, F]` (detached data).
    pub start_features: Tensor,
    /// The first action a_t `[B, A]`.
    pub first_action: Tensor,
    /// J_KL1 per start `[B]` (zeros under the posterior=policy ablation).
    pub kl1: Tensor,
    /// Entropy of the first action's distribution per start `[B]` (no graph).
    pub first_entropy: Tensor,
    /// Entropy of pi_theta at each imagined state `[H, N * B]` (no graph).
    pub policy_entropy: Tensor,
    /// R_<H = sum_{k<H} gamma^k r_{t+k} per trajectory `[N, B]` (eq. 10),
    /// where r_{t+k}, the reward of action a_{t+k}, is read at x_{t+k+1}.
    pub reward_sum: Tensor,
    /// Features x_{t+H} `[N * B, F]`, trajectory-major.
    pub last_features: Tensor,
    /// The action a_{t+H} `[N * B, A]`.
    pub last_action: Tensor,
}

/// The terms of one behavior update (Algorithm 1), graph attached, as
/// [`Agent::behavior_terms`] assembles them. `B` start states, `N`
/// trajectories each.
#[derive(Debug)]
pub struct BehaviorTerms {
    /// The imagination they come from.
    pub rollout: Imagination,
    /// p_psi(U|x_{t+H}, a_{t+H}) per trajectory `[N, B]`.
    pub end_value: Normal,
    /// The bootstrap `U_{t+H}` drawn from `end_value` `[N, B]` (eq. 10).
    pub bootstrap: Tensor,
    /// The H-step targets `U_hat = R_<H + gamma^H U_{t+H}` `[N, B]` (eq. 10).
    pub targets: Tensor,
    /// q(U|x_t, a_t) from the N trajectories `[B]` (eq. 12).
    pub bootstrapped: Normal,
    /// p_psi(U|x_t, a_t) at the start states and first actions `[B]`.
    pub start_value: Normal,
    /// J_U per start `[B]` (eqs. 9-10).
    pub j_u: Tensor,
    /// J_KL2 = KL(q || p_psi) per start `[B]` (zeros without the regularizer).
    pub kl2: Tensor,
    /// The posterior-and-policy loss of eq. 14 (a scalar).
    pub policy_loss: Tensor,
}

/// How `act` picks an action from the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActMode {
    /// A draw from pi_theta (collection: the paper adds no other noise).
    Sample,
    /// The mean of pi_theta (evaluation).
    Mean,
}

impl ActMode {
    /// Parses `"sample"` or `"mean"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "sample" => Ok(ActMode::Sample),
            "mean" => Ok(ActMode::Mean),
            other => bail!("unknown act mode '{other}' (expected sample or mean)"),
        }
    }
}

/// The entropy of an action distribution summed over action dimensions,
/// for reporting only: computed on detached concentrations without
/// autograd, so it adds no graph to the behavior step.
fn summed_entropy(dist: &Beta) -> Tensor {
    tch::no_grad(|| {
        Beta::new(dist.alpha.detach(), dist.beta.detach())
            .entropy()
            .sum_dim_intlist(-1, false, None)
    })
}

/// The checkpoint tag of agent files.
const CHECKPOINT_WHAT: &str = "drive_agent";

/// The DRIVE agent.
pub struct Agent {
    /// The settings it was built with; ablation switches and `horizon`,
    /// `trajectories`, `gamma` may be changed between updates.
    pub cfg: AgentConfig,
    /// The likelihood model `p(O=1|U) ∝ u(U)` used in J_U.
    pub utility: Utility,
    policy: Mlp,
    posterior: Mlp,
    value: Mlp,
    /// The var stores of posterior+policy (`actor`) and value, their Adams
    /// and the step counters (behavior updates and sampled actions, each
    /// reseeding libtorch first; see [`crate::nn::seeding`]).
    params: ActorCritic,
}

impl std::fmt::Debug for Agent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agent")
            .field("cfg", &self.cfg)
            .field("utility", &self.utility)
            .finish_non_exhaustive()
    }
}

impl Agent {
    /// Builds the three heads (paper App. B.1): posterior and policy Beta
    /// heads with LayerNorm on every hidden layer, the Normal value head with
    /// LayerNorm on the first only; one Adam for posterior+policy, one for
    /// the value distribution.
    pub fn new(cfg: AgentConfig) -> Result<Self> {
        Self::build(cfg, crate::device::seed())
    }

    /// Like [`Agent::new`], with the initial weights and every later
    /// sampling step derived from `seed` alone (bitwise reproducible on the CPU).
    pub fn new_seeded(cfg: AgentConfig, seed: u64) -> Result<Self> {
        crate::nn::seeding::seed_step(seed, "agent_init", 0);
        Self::build(cfg, seed)
    }

    /// The seed and step counters behind every sampling step.
    pub fn counters(&self) -> &StepCounters {
        &self.params.counters
    }

    fn build(cfg: AgentConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let beta_head = MlpConfig {
            layers: cfg.common.layers,
            units: cfg.common.units,
            layer_norm: LayerNormAt::All,
        };
        let value_head = MlpConfig {
            layers: cfg.common.layers,
            units: cfg.common.units,
            layer_norm: LayerNormAt::First,
        };
        let (features, actions) = (cfg.common.feature_size, cfg.common.action_size);
        let optimisers = Optimisers {
            actor: (cfg.common.actor_lr, cfg.common.actor_clip),
            value: (cfg.common.value_lr, cfg.common.value_clip),
            eps: cfg.common.adam_eps,
        };
        let (params, (policy, posterior, value)) =
            ActorCritic::build(cfg.common.device, optimisers, seed, |actor, value| {
                (
                    Mlp::new(&actor / "policy", features, 2 * actions, &beta_head),
                    Mlp::new(&actor / "posterior", features, 2 * actions, &beta_head),
                    Mlp::new(value / "value", features + actions, 2, &value_head),
                )
            });
        Ok(Agent {
            cfg,
            utility: Utility::Exp,
            policy,
            posterior,
            value,
            params,
        })
    }

    /// The policy pi_theta(a|x) on features `[.., feature_size]`.
    pub fn policy_dist(&self, features: &Tensor) -> Beta {
        Beta::from_raw(&self.policy.forward(features))
    }

    /// The variational posterior q_phi(a|O=1,x).
    pub fn posterior_dist(&self, features: &Tensor) -> Beta {
        Beta::from_raw(&self.posterior.forward(features))
    }

    /// The value distribution p_psi(U|x,a) (std = softplus + `value_min_std`).
    pub fn value_dist(&self, features: &Tensor, action: &Tensor) -> Normal {
        let input = Tensor::cat(&[features, action], -1);
        Normal::from_raw(&self.value.forward(&input), self.cfg.value_min_std)
    }

    fn check_features(&self, features: &Tensor, what: &str) -> Result<()> {
        check_features(
            features,
            self.cfg.common.feature_size,
            self.cfg.common.device,
            what,
        )
    }

    fn check_action(&self, action: &Tensor, features: &Tensor, what: &str) -> Result<()> {
        let mut expect = features.size();
        let last = expect.len() - 1;
        expect[last] = self.cfg.common.action_size;
        if action.size() != expect {
            bail!(
                "{what}: expected actions of shape {expect:?}, got {:?}",
                action.size()
            );
        }
        Ok(())
    }

    /// An action for each row of `features`, without gradients. Sampling
    /// reseeds libtorch from the agent's `act` counter first.
    pub fn act(&mut self, features: &Tensor, mode: ActMode) -> Result<Tensor> {
        self.check_features(features, "agent.act")?;
        let features = features.to_kind(Kind::Float);
        if mode == ActMode::Sample {
            self.params.counters.seed_next("act");
        }
        Ok(tch::no_grad(|| {
            let dist = self.policy_dist(&features);
            match mode {
                ActMode::Sample => dist.rsample(),
                ActMode::Mean => dist.mean(),
            }
        }))
    }

    /// Mean and std of p_psi(U|x,a) for each row, without gradients.
    pub fn return_dist(&self, features: &Tensor, action: &Tensor) -> Result<Normal> {
        self.check_features(features, "agent.return_dist")?;
        self.check_action(action, features, "agent.return_dist")?;
        let (features, action) = (features.to_kind(Kind::Float), action.to_kind(Kind::Float));
        Ok(tch::no_grad(|| self.value_dist(&features, &action)))
    }

    /// One behavior update with the agent's own built-in utility.
    pub fn behavior_step(
        &mut self,
        world: &dyn LatentDynamics,
        starts: &Latent,
    ) -> Result<BehaviorStats> {
        let utility = self.utility;
        self.behavior_step_with(world, starts, &utility)
    }

    /// Imagination of Algorithm 1 with the current networks, keeping the
    /// autograd graph: from every start state draw the first action from
    /// q_phi (or pi_theta under the posterior=policy ablation), then roll
    /// `N` trajectories of `H` steps through the world model with actions
    /// from pi_theta, summing the rewards of the reward head at the states
    /// x_{t+1} .. x_{t+H} that the actions lead to (sampled from it by
    /// default, Algorithm 1).
    pub fn imagine(&self, world: &dyn LatentDynamics, starts: &Latent) -> Result<Imagination> {
        let cfg = &self.cfg;
        cfg.validate()?;
        if world.feature_size() != cfg.common.feature_size
            || world.action_size() != cfg.common.action_size
        {
            bail!(
                "agent: the agent expects features {} and actions {}, the world model has {} and {}",
                cfg.common.feature_size,
                cfg.common.action_size,
                world.feature_size(),
                world.action_size()
            );
        }
        if world.device() != cfg.common.device {
            bail!(
                "agent: the world model is on {:?}, the agent on {:?}",
                world.device(),
                cfg.common.device
            );
        }
        let starts = starts.detach();
        let start_features = starts.features();
        self.check_features(&start_features, "agent: start states")?;
        let (batch, n, horizon) = (starts.batch_size(), cfg.trajectories, cfg.common.horizon);

        let first_policy = self.policy_dist(&start_features);
        let (first_action, kl1, first_entropy) = if !cfg.branching {
            let entropy = summed_entropy(&first_policy);
            (first_policy.rsample(), entropy.zeros_like(), entropy)
        } else {
            let posterior = self.posterior_dist(&start_features);
            let kl1 = objective::complexity_kl(&posterior, &first_policy); // eq. 9, J_KL1
            let entropy = summed_entropy(&posterior);
            (posterior.rsample(), kl1, entropy)
        };

        let mut state = starts.repeat(n);
        let mut action = first_action.repeat([n, 1]);
        // The reward of action a_{t+k} is the one received on arriving at
        // x_{t+k+1}: the reward head is trained on rewards[t] beside obs[t],
        // which came after actions[t - 1]. So R_<H sums r(x_{t+1}) ..
        // r(x_{t+H}), as the base code and Dreamer index imagined rewards
        // (the states after each action), and U_{t+H} starts where it ends.
        // The reward head runs on each step's [N * B, F] features: measured
        // faster than one pass over all H steps stacked, whose
        // [H * N * B, 300] activations fall out of cache (and the stack is a copy).
        let mut reward_means = Vec::with_capacity(horizon as usize);
        let mut reward_stds = Vec::with_capacity(horizon as usize);
        let mut features = state.features();
        // The policy's concentrations at each imagined state, detached: the
        // entropy is only reported, so it is computed once after the loop,
        // without autograd, on all steps at once.
        let (mut alphas, mut betas) = (
            Vec::with_capacity(horizon as usize),
            Vec::with_capacity(horizon as usize),
        );
        for _ in 0..horizon {
            state = world.img_step(&state, &action);
            features = state.features();
            let (reward_mean, reward_std) = world.reward(&features);
            reward_means.push(reward_mean);
            if cfg.sample_rewards {
                reward_stds.push(reward_std);
            }
            let policy = self.policy_dist(&features);
            alphas.push(policy.alpha.detach());
            betas.push(policy.beta.detach());
            action = policy.rsample();
        }
        let reward_mean = Tensor::stack(&reward_means, 0);
        // The reward noise is drawn after the rollout, for all steps at once.
        let rewards = if cfg.sample_rewards {
            let reward_std = Tensor::stack(&reward_stds, 0);
            &reward_mean + &reward_std * reward_std.randn_like()
        } else {
            reward_mean
        };
        let reward_sum =
            objective::discounted_reward_sum(&rewards, cfg.common.gamma).reshape([n, batch]);
        let policy_entropy = summed_entropy(&Beta::new(
            Tensor::stack(&alphas, 0),
            Tensor::stack(&betas, 0),
        ));
        Ok(Imagination {
            start_features,
            first_action,
            kl1,
            first_entropy,
            policy_entropy,
            reward_sum,
            last_features: features,
            last_action: action,
        })
    }

    /// The terms of one behavior update (Algorithm 1) with the current
    /// networks, graph attached: imagine (see [`Agent::imagine`]), read the
    /// bootstrap `U_{t+H} ~ p_psi(U|x_{t+H}, a_{t+H})`, form the H-step
    /// targets (eq. 10) and q(U|x_t, a_t) (eq. 12), and from them J_U, J_KL2
    /// against p_psi at the same (x_t, a_t), and the loss of eq. 14. It
    /// draws from libtorch's generator (the caller seeds it) and updates
    /// nothing; [`Agent::behavior_step_with`] differentiates these terms.
    pub fn behavior_terms(
        &self,
        world: &dyn LatentDynamics,
        starts: &Latent,
        utility: &dyn LogUtility,
    ) -> Result<BehaviorTerms> {
        let rollout = self.imagine(world, starts)?;
        let (gamma, horizon, n) = (
            self.cfg.common.gamma,
            self.cfg.common.horizon,
            self.cfg.trajectories,
        );
        let batch = rollout.start_features.size()[0];
        let end = self.value_dist(&rollout.last_features, &rollout.last_action);
        let end_value = Normal::new(end.mean.reshape([n, batch]), end.std.reshape([n, batch]));
        let bootstrap = end_value.rsample();
        let targets = objective::h_step_target(&rollout.reward_sum, gamma, horizon, &bootstrap); // eq. 10
        let bootstrapped = objective::bootstrapped_return(
            &rollout.reward_sum,
            &end_value.mean,
            &end_value.std,
            gamma,
            horizon,
        ); // eq. 12
        let j_u = objective::return_utility(&targets, utility)?; // eq. 9-10, J_U
        let start_value = self.value_dist(&rollout.start_features, &rollout.first_action);
        let kl2 = if self.cfg.regularizer {
            objective::regularizer_kl(&bootstrapped, &start_value) // eq. 9, J_KL2
        } else {
            j_u.zeros_like()
        };
        let policy_loss = objective::policy_posterior_loss(&j_u, &rollout.kl1, &kl2); // eq. 14
        Ok(BehaviorTerms {
            rollout,
            end_value,
            bootstrap,
            targets,
            bootstrapped,
            start_value,
            j_u,
            kl2,
            policy_loss,
        })
    }

    /// The value loss of eq. 13 for `terms`, averaged over start states:
    /// p_psi at (x_t, a_t), with a_t and the target q detached so that only
    /// psi learns, fitted in closed form to q(U|x_t, a_t) or, with
    /// `value_loss: sample`, to the H-step targets U_hat (Algorithm 1's
    /// "update value distribution with U_hat").
    pub fn value_loss(&self, terms: &BehaviorTerms) -> Tensor {
        let rollout = &terms.rollout;
        let start_value = self.value_dist(&rollout.start_features, &rollout.first_action.detach());
        match self.cfg.value_loss {
            ValueLoss::ClosedForm => {
                objective::value_cross_entropy(&terms.bootstrapped, &start_value)
            }
            ValueLoss::Sample => objective::value_sample_nll(&terms.targets, &start_value),
        }
        .mean(Kind::Float)
    }

    /// One behavior update (Algorithm 1) with any likelihood model: the
    /// terms of [`Agent::behavior_terms`], then posterior and policy by
    /// eq. 14 and the value distribution by eq. 13 ([`Agent::value_loss`]).
    /// The world model's parameters are frozen throughout: gradients pass
    /// through it into the actions and never reach its parameters.
    pub fn behavior_step_with(
        &mut self,
        world: &dyn LatentDynamics,
        starts: &Latent,
        utility: &dyn LogUtility,
    ) -> Result<BehaviorStats> {
        let precision = self.cfg.common.precision;
        let stats = crate::nn::precision::with(precision, || {
            self.behavior_step_in_precision(world, starts, utility)
        });
        crate::nn::memory::release_free_heap();
        stats
    }

    /// [`Agent::behavior_step_with`] with the matmuls' precision set.
    fn behavior_step_in_precision(
        &mut self,
        world: &dyn LatentDynamics,
        starts: &Latent,
        utility: &dyn LogUtility,
    ) -> Result<BehaviorStats> {
        self.params.counters.seed_next("behavior");
        let frozen_world = FrozenParameters::new(world.parameters());
        // psi is frozen for the actor's loss: gradients pass through p_psi into the actions.
        let frozen_value = FrozenParameters::new(self.params.value_vars.trainable_variables());
        let terms = profile::time("behavior/imagine+terms", || {
            self.behavior_terms(world, starts, utility)
        })?;
        let actor_grad_norm = self
            .params
            .actor_opt
            .backward_step_as(&terms.policy_loss, ["actor/backward", "actor/adam"]);
        drop(frozen_value);
        drop(frozen_world);

        // The value distribution fits q(U|x_t, a_t) at the action taken (eq. 13).
        let value_loss = profile::time("value/loss", || self.value_loss(&terms));
        let value_grad_norm = self
            .params
            .value_opt
            .backward_step_as(&value_loss, ["value/backward", "value/adam"]);
        let BehaviorTerms {
            rollout,
            bootstrapped,
            j_u,
            kl2,
            policy_loss,
            ..
        } = terms;

        let mean = |t: &Tensor| {
            t.detach()
                .to_kind(Kind::Double)
                .mean(Kind::Double)
                .double_value(&[])
        };
        let stats = BehaviorStats {
            kl1: mean(&rollout.kl1),
            j_u: mean(&j_u),
            kl2: mean(&kl2),
            policy_loss: mean(&policy_loss),
            value_loss: mean(&value_loss),
            policy_entropy: mean(&rollout.policy_entropy),
            posterior_entropy: mean(&rollout.first_entropy),
            u_mean: mean(&bootstrapped.mean),
            u_std: mean(&bootstrapped.std),
            actor_grad_norm,
            value_grad_norm,
        };
        for (name, value) in stats.entries() {
            if !value.is_finite() {
                bail!("agent.behavior_step: {name} is not finite ({value}); the update diverged");
            }
        }
        Ok(stats)
    }

    /// All parameters and both optimisers' states as named tensors.
    /// Writes parameters and optimiser states to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.params.save(path, CHECKPOINT_WHAT, "agent")
    }

    /// Restores parameters and optimiser states written by [`Agent::save`]
    /// for an agent of the same sizes; a failed load leaves it as it was.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        self.params
            .load(path, CHECKPOINT_WHAT, "agent", self.cfg.common.device)
    }

    /// The trainable parameters of posterior and policy (names `policy.*`,
    /// `posterior.*`) and of the value distribution (`value.*`).
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        self.params.named_parameters()
    }
}

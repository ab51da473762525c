//! The Dreamer v1 agent (Hafner et al. 2020), the control experiment of
//! DRIVE: a tanh-Normal actor and a value network, learned in imagination
//! on the same world model. The actor maximises the λ-return (eq. 6) by
//! backpropagating it through the frozen dynamics (eq. 7); the value
//! regresses on the stop-gradient λ-returns (eq. 8). Everything outside the
//! behavior (world model, replay, schedule, evaluation) is shared with DRIVE,
//! so a comparison of the two isolates behavior learning.
//!
//! Where the control differs from Dreamer v1, each a setting that `--set`
//! turns back to v1's value (DESIGN.md, "The Dreamer control"):
//! - reward noise: the shared world model adds Table 2's kappa to the
//!   reward targets of sparse tasks (0.3) for both behaviors; v1 adds none
//!   (`--set wm.kappa=0`);
//! - gradient clip of the shared world model: 150 (Table 2); v1's is 100
//!   (`--set wm.clip=100`);
//! - evaluation action: `tanh(mean)`; v1 takes the most likely of 100 draws
//!   (`--set agent.eval_action=sample_mode`);
//! - sizes: the DRIVE agent's `layers` x `units` (3 x 300); v1's actor has
//!   4 x 400 and its value 3 x 400 ELU layers (`--set agent.layers=4
//!   --set agent.units=400` gives both 4 x 400).
//!
//! With `actor_dist: "trunc_normal"` and `actor_entropy: 1e-4` the actor is
//! DreamerV2's continuous one (a Normal truncated to [-1, 1], an entropy
//! bonus), the comparison of the paper's Fig. 5; the rest stays v1's
//! (λ-return backpropagated through the dynamics, as DreamerV2 does on DMC).

use super::actor_critic::{check_features, check_positive_finite, ActorCritic, Optimisers};
use super::config::ActorCriticConfig;
use super::ActMode;
use crate::behavior::dreamer::{
    self as terms, mean_value, ActorDist, ActorDistKind, TanhNormal, TruncNormal,
};
use crate::behavior::dynamics::{FrozenParameters, Latent, LatentDynamics};
use crate::nn::{LayerNormAt, Mlp, MlpConfig, StepCounters};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::nn::Module;
use tch::{Kind, Tensor};

/// Everything that shapes a Dreamer agent. Defaults are Dreamer v1's
/// (its `define_config`), with the network sizes of this project's DRIVE
/// agent (the shared [`ActorCriticConfig`]'s `layers` x `units`) so both
/// behaviors get the same capacity. A script's `dreamer_agent(wm, #{..})` map has these
/// fields' names as keys; `dreamer_defaults()` shows them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DreamerConfig {
    /// The sizes and optimisation shared with the DRIVE agent (its
    /// defaults: 3 x 300 ELU, H 15, gamma 0.99, lrs 8e-5, clips 100).
    #[serde(flatten)]
    pub common: ActorCriticConfig,
    /// λ of the λ-return (0.95, `disclam`).
    pub lambda: f64,
    /// The actor's action distribution: `"tanh_normal"`, Dreamer v1's
    /// (the default), or `"trunc_normal"`, DreamerV2's Normal truncated to
    /// [-1, 1] (location `tanh(raw)`, scale `2 sigmoid((raw + init_std) / 2)
    /// + min_std`).
    pub actor_dist: ActorDistKind,
    /// DreamerV2's entropy bonus `actor_ent`: the actor maximises
    /// `V_λ + actor_entropy * H(pi)` (0, Dreamer v1's; DreamerV2 uses 1e-4 on DMC).
    pub actor_entropy: f64,
    /// The actor's std offset. `()`: the distribution's own, 5 for the
    /// tanh-Normal (v1's `action_init_std`, the std at a raw output of 0,
    /// before the tanh) and 0 for the truncated Normal (DreamerV2's `init_std`).
    pub init_std: Option<f64>,
    /// Added to the actor's std. `()`: 1e-4 for the tanh-Normal (v1), 0.1
    /// for the truncated Normal (DreamerV2's `min_std`).
    pub min_std: Option<f64>,
    /// Bound of the tanh-Normal's pre-tanh mean, `mean_scale * tanh(mu / mean_scale)` (5).
    pub mean_scale: f64,
    /// The action of `act` in mode "mean" (evaluation): `"tanh_mean"`, the
    /// squashed Normal's median `tanh(mean)` (drive's default, the same
    /// deterministic rule as DRIVE's policy mean), or `"sample_mode"`,
    /// Dreamer v1's `mode()` of its tanh-Normal: the most likely of 100 draws.
    pub eval_action: EvalAction,
}

/// How the Dreamer control picks its evaluation action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum EvalAction {
    /// `tanh(mean)`: deterministic, the median of the tanh-Normal.
    #[default]
    TanhMean,
    /// Dreamer v1's `SampleDist.mode()`: of 100 draws, the one of highest
    /// log density.
    SampleMode,
}

/// Draws Dreamer v1's `mode()` takes the best of.
pub const MODE_SAMPLES: i64 = 100;

impl Default for DreamerConfig {
    fn default() -> Self {
        DreamerConfig {
            common: ActorCriticConfig::default(),
            lambda: 0.95,
            actor_dist: ActorDistKind::default(),
            actor_entropy: 0.0,
            init_std: None,
            min_std: None,
            mean_scale: 5.0,
            eval_action: EvalAction::default(),
        }
    }
}

impl DreamerConfig {
    /// The actor's std offset, resolved by the distribution when left open.
    pub fn init_std(&self) -> f64 {
        self.init_std.unwrap_or(match self.actor_dist {
            ActorDistKind::TanhNormal => 5.0,
            ActorDistKind::TruncNormal => 0.0,
        })
    }

    /// The actor's std floor, resolved by the distribution when left open.
    pub fn min_std(&self) -> f64 {
        self.min_std.unwrap_or(match self.actor_dist {
            ActorDistKind::TanhNormal => 1e-4,
            ActorDistKind::TruncNormal => 0.1,
        })
    }

    /// Rejects settings that cannot work, naming the key.
    pub fn validate(&self) -> Result<()> {
        // At least 2, as H - 1 states get a target.
        self.common.validate("dreamer agent config", 2)?;
        if !(0.0..=1.0).contains(&self.lambda) {
            bail!(
                "dreamer agent config: lambda must be in [0, 1], got {}",
                self.lambda
            );
        }
        check_positive_finite(
            "dreamer agent config",
            &[("min_std", self.min_std()), ("mean_scale", self.mean_scale)],
        )?;
        // The tanh-Normal's init_std is a std (softplus inverse), the
        // truncated Normal's an offset inside a sigmoid.
        let init_std = self.init_std();
        match self.actor_dist {
            ActorDistKind::TanhNormal => {
                check_positive_finite("dreamer agent config", &[("init_std", init_std)])?
            }
            ActorDistKind::TruncNormal if !init_std.is_finite() => {
                bail!("dreamer agent config: init_std must be finite, got {init_std}")
            }
            ActorDistKind::TruncNormal => {}
        }
        if !(self.actor_entropy >= 0.0 && self.actor_entropy.is_finite()) {
            bail!(
                "dreamer agent config: actor_entropy must be finite and at least 0, got {}",
                self.actor_entropy
            );
        }
        Ok(())
    }
}

/// What one Dreamer update measured (means over the imagined states).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DreamerStats {
    /// The actor loss, `-mean(w V_λ)` (eq. 7).
    pub policy_loss: f64,
    /// The value loss, `mean(w (v - sg(V_λ))^2 / 2)` (eq. 8).
    pub value_loss: f64,
    /// The actor's entropy in action space (summed over action dimensions)
    /// at the imagined states where it acts, in the same units as DRIVE's
    /// `policy_entropy`: the one-sample estimate `-log p(a)` of the actions
    /// taken for the tanh-Normal, the exact entropy for the truncated Normal.
    pub policy_entropy: f64,
    /// Mean λ-return V_λ over the H - 1 target states.
    pub lambda_return: f64,
    /// Mean value v(s) over the H imagined states.
    pub value_mean: f64,
    /// Mean imagined reward (the reward head's mean) over the H states.
    pub imagined_reward: f64,
    /// Global gradient norm of the actor before clipping.
    pub actor_grad_norm: f64,
    /// Global gradient norm of the value before clipping.
    pub value_grad_norm: f64,
}

impl DreamerStats {
    /// The statistics as `(name, value)` pairs, in a fixed order. Names that
    /// mean the same as DRIVE's (`BehaviorStats`) are shared.
    pub fn entries(&self) -> [(&'static str, f64); 8] {
        [
            ("policy_loss", self.policy_loss),
            ("value_loss", self.value_loss),
            ("policy_entropy", self.policy_entropy),
            ("lambda_return", self.lambda_return),
            ("value_mean", self.value_mean),
            ("imagined_reward", self.imagined_reward),
            ("actor_grad_norm", self.actor_grad_norm),
            ("value_grad_norm", self.value_grad_norm),
        ]
    }
}

/// The checkpoint tag of Dreamer agent files (DRIVE's is `drive_agent`).
pub const CHECKPOINT_WHAT: &str = "dreamer_agent";

/// The Dreamer v1 agent.
pub struct DreamerAgent {
    /// The settings it was built with; `horizon`, `gamma` and `lambda` may
    /// be changed between updates.
    pub cfg: DreamerConfig,
    actor: Mlp,
    value: Mlp,
    /// The var stores of actor and value, their Adams and the step counters
    /// (each sampling step reseeds libtorch first, as the DRIVE agent does).
    params: ActorCritic,
}

impl std::fmt::Debug for DreamerAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DreamerAgent")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl DreamerAgent {
    /// Builds the actor (features -> 2A: the tanh-Normal's mean and std) and
    /// the value (features -> 1), `layers` x `units` ELU MLPs without
    /// LayerNorm as in Dreamer v1, each with its own Adam.
    pub fn new(cfg: DreamerConfig) -> Result<Self> {
        Self::build(cfg, crate::device::seed())
    }

    /// Like [`DreamerAgent::new`], with the initial weights and every later
    /// sampling step derived from `seed` alone (bitwise reproducible on the CPU).
    pub fn new_seeded(cfg: DreamerConfig, seed: u64) -> Result<Self> {
        crate::nn::seeding::seed_step(seed, "dreamer_init", 0);
        Self::build(cfg, seed)
    }

    /// The seed and step counters behind every sampling step.
    pub fn counters(&self) -> &StepCounters {
        &self.params.counters
    }

    fn build(cfg: DreamerConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mlp = MlpConfig {
            layers: cfg.common.layers,
            units: cfg.common.units,
            layer_norm: LayerNormAt::None,
        };
        let (features, actions) = (cfg.common.feature_size, cfg.common.action_size);
        let optimisers = Optimisers {
            actor: (cfg.common.actor_lr, cfg.common.actor_clip),
            value: (cfg.common.value_lr, cfg.common.value_clip),
            eps: cfg.common.adam_eps,
        };
        let (params, (actor, value)) =
            ActorCritic::build(cfg.common.device, optimisers, seed, |actor, value| {
                (
                    Mlp::new(actor / "actor", features, 2 * actions, &mlp),
                    Mlp::new(value / "value", features, 1, &mlp),
                )
            });
        Ok(DreamerAgent {
            cfg,
            actor,
            value,
            params,
        })
    }

    /// The actor's action distribution on features `[.., feature_size]`.
    pub fn actor_dist(&self, features: &Tensor) -> ActorDist {
        let c = &self.cfg;
        let raw = self.actor.forward(features);
        match c.actor_dist {
            ActorDistKind::TanhNormal => ActorDist::TanhNormal(TanhNormal::from_raw(
                &raw,
                c.mean_scale,
                c.init_std(),
                c.min_std(),
            )),
            ActorDistKind::TruncNormal => {
                ActorDist::TruncNormal(TruncNormal::from_raw(&raw, c.init_std(), c.min_std()))
            }
        }
    }

    /// The value v(x) on features `[.., feature_size]`, last dimension squeezed.
    pub fn value(&self, features: &Tensor) -> Tensor {
        self.value.forward(features).squeeze_dim(-1)
    }

    fn check_features(&self, features: &Tensor, what: &str) -> Result<()> {
        check_features(
            features,
            self.cfg.common.feature_size,
            self.cfg.common.device,
            what,
        )
    }

    /// An action for each row of `features`, in [-1, 1], without gradients:
    /// `Sample` draws from the tanh-Normal (reseeding libtorch from the
    /// agent's `act` counter first), `Mean` takes `tanh(mean)`.
    pub fn act(&mut self, features: &Tensor, mode: ActMode) -> Result<Tensor> {
        self.check_features(features, "dreamer agent.act")?;
        let features = features.to_kind(Kind::Float);
        if mode == ActMode::Sample {
            self.params.counters.seed_next("act");
        }
        if mode == ActMode::Mean && self.cfg.eval_action == EvalAction::SampleMode {
            // Draws seeded from the act counter without advancing it, so
            // evaluation leaves collection's random stream as it was.
            let seed = self.params.counters.seed;
            crate::nn::seeding::seed_step(seed, "eval_mode", self.params.counters.get("act"));
        }
        Ok(tch::no_grad(|| {
            let dist = self.actor_dist(&features);
            match (mode, self.cfg.eval_action) {
                (ActMode::Sample, _) => dist.rsample(),
                (ActMode::Mean, EvalAction::TanhMean) => dist.mean_action(),
                (ActMode::Mean, EvalAction::SampleMode) => dist.sample_mode(MODE_SAMPLES),
            }
        }))
    }

    /// One behavior update of Dreamer v1 from the start states `starts`:
    /// imagine H steps with actions drawn from the actor (on stop-gradient
    /// features, as Dreamer v1 does), read the reward head's mean and the
    /// value at the imagined states s_{t+1..t+H}, form the λ-returns of
    /// s_{t+1..t+H-1} bootstrapped with v(s_{t+H}), step the actor on the
    /// discount-weighted λ-return (gradients through the frozen world model
    /// and the frozen value into the actions), then the value on the
    /// stop-gradient λ-returns.
    pub fn behavior_step(
        &mut self,
        world: &dyn LatentDynamics,
        starts: &Latent,
    ) -> Result<DreamerStats> {
        let precision = self.cfg.common.precision;
        let stats = crate::nn::precision::with(precision, || {
            self.behavior_step_in_precision(world, starts)
        });
        crate::nn::memory::release_free_heap();
        stats
    }

    /// [`DreamerAgent::behavior_step`] with the matmuls' precision set.
    fn behavior_step_in_precision(
        &mut self,
        world: &dyn LatentDynamics,
        starts: &Latent,
    ) -> Result<DreamerStats> {
        let cfg = self.cfg.clone();
        cfg.validate()?;
        if world.feature_size() != cfg.common.feature_size
            || world.action_size() != cfg.common.action_size
        {
            bail!(
                "dreamer agent: the agent expects features {} and actions {}, the world model has {} and {}",
                cfg.common.feature_size,
                cfg.common.action_size,
                world.feature_size(),
                world.action_size()
            );
        }
        if world.device() != cfg.common.device {
            bail!(
                "dreamer agent: the world model is on {:?}, the agent on {:?}",
                world.device(),
                cfg.common.device
            );
        }
        let starts = starts.detach();
        self.check_features(&starts.features(), "dreamer agent: start states")?;
        self.params.counters.seed_next("behavior");
        let frozen_world = FrozenParameters::new(world.parameters());

        let horizon = cfg.common.horizon;
        let mut state = starts;
        let mut features = Vec::with_capacity(horizon as usize);
        let mut rewards = Vec::with_capacity(horizon as usize);
        // The entropy of each action's distribution, summed over its
        // dimensions: with its graph for the bonus, detached for the report.
        let with_bonus = cfg.actor_entropy > 0.0;
        let mut entropies = Vec::with_capacity(horizon as usize);
        for _ in 0..horizon {
            let dist = self.actor_dist(&state.features().detach());
            let (action, entropy) = dist.rsample_with_entropy();
            entropies.push(if with_bonus {
                entropy
            } else {
                entropy.detach()
            });
            state = world.img_step(&state, &action);
            let next = state.features();
            rewards.push(world.reward(&next).0); // r(s_{k+1}), the head's mean
            features.push(next);
        }
        let features = Tensor::stack(&features, 0); // [H, B, F]: s_{t+1..t+H}
        let rewards = Tensor::stack(&rewards, 0); // [H, B]

        // The value's parameters are frozen for the actor's loss: gradients
        // pass through v into the imagined states.
        let frozen_value = FrozenParameters::new(self.params.value_vars.trainable_variables());
        let values = self.value(&features); // [H, B]
        let targets = horizon - 1;
        let returns = terms::lambda_return(
            &rewards.narrow(0, 0, targets),
            &values.narrow(0, 1, targets),
            cfg.common.gamma,
            cfg.lambda,
        ); // eq. 6
        let weights = terms::discount_weights(targets, cfg.common.gamma, &returns);
        let entropy = Tensor::stack(&entropies, 0); // [H, B]: of a_t..a_{t+H-1}
        let mut policy_loss = terms::actor_loss(&returns, &weights); // eq. 7
        if with_bonus {
            // DreamerV2: the entropy of the actions into the target states.
            policy_loss +=
                terms::entropy_bonus(&entropy.narrow(0, 0, targets), &weights, cfg.actor_entropy);
        }
        let actor_grad_norm = self.params.actor_opt.backward_step(&policy_loss);
        drop(frozen_value);
        drop(frozen_world);

        let predicted = self.value(&features.narrow(0, 0, targets).detach());
        let value_loss = terms::value_loss(&predicted, &returns, &weights); // eq. 8
        let value_grad_norm = self.params.value_opt.backward_step(&value_loss);

        let policy_entropy = entropy.detach();
        let stats = DreamerStats {
            policy_loss: mean_value(&policy_loss),
            value_loss: mean_value(&value_loss),
            policy_entropy: mean_value(&policy_entropy),
            lambda_return: mean_value(&returns),
            value_mean: mean_value(&values),
            imagined_reward: mean_value(&rewards),
            actor_grad_norm,
            value_grad_norm,
        };
        for (name, value) in stats.entries() {
            if !value.is_finite() {
                bail!(
                    "dreamer agent.behavior_step: {name} is not finite ({value}); the update diverged"
                );
            }
        }
        Ok(stats)
    }

    /// All parameters, both optimisers' states and the step counters as named tensors.
    /// Writes parameters, optimiser states and counters to `path` (tag
    /// `dreamer_agent`, so a DRIVE agent refuses the file).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.params.save(path, CHECKPOINT_WHAT, "Dreamer agent")
    }

    /// Restores what [`DreamerAgent::save`] wrote for an agent of the same
    /// sizes; a DRIVE agent's file is an error naming both kinds, and a
    /// failed load leaves the agent as it was.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        self.params.load(
            path,
            CHECKPOINT_WHAT,
            "Dreamer agent",
            self.cfg.common.device,
        )
    }

    /// The trainable parameters of the actor (`actor.*`) and the value (`value.*`).
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        self.params.named_parameters()
    }
}

//! Settings of the DRIVE agent: network sizes, the behavior hyperparameters
//! of Table 2, and the ablation switches of Fig. 4.

use crate::nn::Precision;
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use tch::Device;

/// How the value distribution p_psi(U|x,a) is fitted (eq. 13).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ValueLoss {
    /// The exact cross-entropy `E_q[-log p_psi]` for the Normal q of eq. 12.
    #[default]
    ClosedForm,
    /// `-log p_psi(U_hat)` at the sampled H-step targets, as the reference
    /// PyTorch code does (a one-sample estimate of the same expectation).
    Sample,
}

/// What the DRIVE agent and the Dreamer control share: the sizes of their
/// actor and value networks and the optimisation of both (Table 2, App.
/// B.1). Both configs flatten it (`#[serde(flatten)]`), so a script's map
/// has these keys at its top level, as before.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorCriticConfig {
    /// Width of the latent features `x = [h, s]` the heads read.
    #[serde(skip)]
    pub feature_size: i64,
    /// Width of the action.
    #[serde(skip)]
    pub action_size: i64,
    /// Hidden layers of each head (3).
    pub layers: usize,
    /// Units of each hidden layer (300).
    pub units: i64,
    /// Imagination horizon H (15).
    pub horizon: i64,
    /// Discount gamma (0.99).
    pub gamma: f64,
    /// Learning rate of the actor (DRIVE: the posterior and the policy) (8e-5).
    pub actor_lr: f64,
    /// Learning rate of the value (distribution) (8e-5).
    pub value_lr: f64,
    /// Gradient-norm clip of the actor (100).
    pub actor_clip: f64,
    /// Gradient-norm clip of the value (100).
    pub value_clip: f64,
    /// Adam epsilon (1e-7).
    pub adam_eps: f64,
    /// Where the networks live.
    #[serde(skip, default = "cpu")]
    pub device: Device,
    /// Number format of the behavior update's matmuls and those of the
    /// dynamics it imagines through (a script's `precision` key, resolved
    /// against the hardware).
    #[serde(skip)]
    pub precision: Precision,
}

impl Default for ActorCriticConfig {
    fn default() -> Self {
        ActorCriticConfig {
            feature_size: 230,
            action_size: 6,
            layers: 3,
            units: 300,
            horizon: 15,
            gamma: 0.99,
            actor_lr: 8e-5,
            value_lr: 8e-5,
            actor_clip: 100.0,
            value_clip: 100.0,
            adam_eps: 1e-7,
            device: Device::Cpu,
            precision: Precision::Fp32,
        }
    }
}

impl ActorCriticConfig {
    /// Rejects shared settings that cannot work, naming the key; `what`
    /// names the config, `min_horizon` is the agent's shortest horizon.
    pub fn validate(&self, what: &str, min_horizon: i64) -> Result<()> {
        for (key, v) in [
            ("feature_size", self.feature_size),
            ("action_size", self.action_size),
            ("units", self.units),
        ] {
            if v < 1 {
                bail!("{what}: {key} must be at least 1, got {v}");
            }
        }
        if self.layers < 1 {
            bail!("{what}: layers must be at least 1, got {}", self.layers);
        }
        if self.horizon < min_horizon {
            let why = if min_horizon > 1 {
                " (the last imagined state only bootstraps)"
            } else {
                ""
            };
            bail!(
                "{what}: horizon must be at least {min_horizon}{why}, got {}",
                self.horizon
            );
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            bail!("{what}: gamma must be in (0, 1], got {}", self.gamma);
        }
        super::actor_critic::check_positive_finite(
            what,
            &[
                ("actor_lr", self.actor_lr),
                ("value_lr", self.value_lr),
                ("actor_clip", self.actor_clip),
                ("value_clip", self.value_clip),
                ("adam_eps", self.adam_eps),
            ],
        )
    }
}

/// Everything that shapes a DRIVE agent. Defaults are the paper's (Table 2,
/// App. B.1), written here only: a script's `agent(wm, #{..})` map has the
/// serde names of these fields as keys, and `agent_defaults()` shows them.
/// The feature and action widths come from the world model. (Unknown keys
/// are refused by the script layer's reader, which lists the valid ones.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// The sizes and optimisation shared with the Dreamer control.
    #[serde(flatten)]
    pub common: ActorCriticConfig,
    /// Trajectories per start state N (1).
    #[serde(rename = "n")]
    pub trajectories: i64,
    /// Added to softplus of the value head's std output (1e-3).
    pub value_min_std: f64,
    /// Branching (true): the first action of each imagined trajectory is
    /// drawn from the posterior q_phi(a|O=1,x). The ablation `false` draws
    /// it from the policy (posterior = policy, J_KL1 = 0; Fig. 4).
    pub branching: bool,
    /// Ablation: keep the regularizer J_KL2 in the loss (`false` sets it to 0).
    pub regularizer: bool,
    /// Sample imagined rewards from the reward head's Normal, `r ~ p(r|x)`
    /// (Algorithm 1: "Sample rewards"; the default). `false` uses the head's
    /// mean, as Dreamer and the base code's Dreamer-style learner do. The
    /// reward noise kappa reaches imagination only through these samples.
    pub sample_rewards: bool,
    /// How the value distribution is fitted.
    pub value_loss: ValueLoss,
}

/// The device a deserialised config starts on (the caller sets the run's).
pub(crate) fn cpu() -> Device {
    Device::Cpu
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            common: ActorCriticConfig::default(),
            trajectories: 1,
            value_min_std: 1e-3,
            branching: true,
            regularizer: true,
            sample_rewards: true,
            value_loss: ValueLoss::ClosedForm,
        }
    }
}

impl AgentConfig {
    /// Rejects settings that cannot work, naming the key.
    pub fn validate(&self) -> Result<()> {
        const WHAT: &str = "agent config";
        self.common.validate(WHAT, 1)?;
        if self.trajectories < 1 {
            bail!(
                "{WHAT}: trajectories must be at least 1, got {}",
                self.trajectories
            );
        }
        super::actor_critic::check_positive_finite(WHAT, &[("value_min_std", self.value_min_std)])
    }
}

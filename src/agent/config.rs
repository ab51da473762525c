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

/// Everything that shapes a DRIVE agent. Defaults are the paper's (Table 2,
/// App. B.1), written here only: a script's `agent(wm, #{..})` map has the
/// serde names of these fields as keys, and `agent_defaults()` shows them.
/// The feature and action widths come from the world model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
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
    /// Trajectories per start state N (1).
    #[serde(rename = "n")]
    pub trajectories: i64,
    /// Discount gamma (0.99).
    pub gamma: f64,
    /// Learning rate of the posterior and the policy (8e-5).
    pub actor_lr: f64,
    /// Learning rate of the value distribution (8e-5).
    pub value_lr: f64,
    /// Gradient-norm clip of the posterior and policy (100).
    pub actor_clip: f64,
    /// Gradient-norm clip of the value distribution (100).
    pub value_clip: f64,
    /// Adam epsilon (1e-7).
    pub adam_eps: f64,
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
    /// Where the networks live.
    #[serde(skip, default = "cpu")]
    pub device: Device,
    /// Number format of the behavior update's matmuls and those of the
    /// dynamics it imagines through (a script's `precision` key, resolved
    /// against the hardware).
    #[serde(skip)]
    pub precision: Precision,
}

/// The device a deserialised config starts on (the caller sets the run's).
pub(crate) fn cpu() -> Device {
    Device::Cpu
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            feature_size: 230,
            action_size: 6,
            layers: 3,
            units: 300,
            horizon: 15,
            trajectories: 1,
            gamma: 0.99,
            actor_lr: 8e-5,
            value_lr: 8e-5,
            actor_clip: 100.0,
            value_clip: 100.0,
            adam_eps: 1e-7,
            value_min_std: 1e-3,
            branching: true,
            regularizer: true,
            sample_rewards: true,
            value_loss: ValueLoss::ClosedForm,
            device: Device::Cpu,
            precision: Precision::Fp32,
        }
    }
}

impl AgentConfig {
    /// Rejects settings that cannot work, naming the key.
    pub fn validate(&self) -> Result<()> {
        let positive_int = |key: &str, v: i64| -> Result<()> {
            if v < 1 {
                bail!("agent config: {key} must be at least 1, got {v}");
            }
            Ok(())
        };
        positive_int("feature_size", self.feature_size)?;
        positive_int("action_size", self.action_size)?;
        positive_int("units", self.units)?;
        positive_int("horizon", self.horizon)?;
        positive_int("trajectories", self.trajectories)?;
        if self.layers < 1 {
            bail!(
                "agent config: layers must be at least 1, got {}",
                self.layers
            );
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            bail!("agent config: gamma must be in (0, 1], got {}", self.gamma);
        }
        super::actor_critic::check_positive_finite(
            "agent config",
            &[
                ("actor_lr", self.actor_lr),
                ("value_lr", self.value_lr),
                ("actor_clip", self.actor_clip),
                ("value_clip", self.value_clip),
                ("adam_eps", self.adam_eps),
                ("value_min_std", self.value_min_std),
            ],
        )
    }
}

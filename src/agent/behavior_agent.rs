//! Either behavior learner on the same world model: the DRIVE agent or the
//! Dreamer v1 control. Scripts hold one handle type over this, so the
//! training loop calls both the same way; what only DRIVE has (the return
//! distribution, the likelihood model, the ablation switches) is reached
//! through [`BehaviorAgent::drive`], a clear error on a Dreamer agent.

use super::dreamer::DreamerAgent;
use super::{ActMode, Agent};
use anyhow::{bail, Result};
use std::path::Path;
use tch::Tensor;

/// A DRIVE agent or a Dreamer agent.
#[derive(Debug)]
pub enum BehaviorAgent {
    /// DRIVE (Algorithm 1 of the paper).
    Drive(Agent),
    /// Dreamer v1's actor-critic, the control.
    Dreamer(DreamerAgent),
}

impl BehaviorAgent {
    /// `"drive"` or `"dreamer"`.
    pub fn kind(&self) -> &'static str {
        match self {
            BehaviorAgent::Drive(_) => "drive",
            BehaviorAgent::Dreamer(_) => "dreamer",
        }
    }

    /// The DRIVE agent, or an error saying that `what` is DRIVE's.
    pub fn drive(&self, what: &str) -> Result<&Agent> {
        match self {
            BehaviorAgent::Drive(agent) => Ok(agent),
            BehaviorAgent::Dreamer(_) => bail!("{}", Self::not_drive(what)),
        }
    }

    /// The DRIVE agent mutably (see [`BehaviorAgent::drive`]).
    pub fn drive_mut(&mut self, what: &str) -> Result<&mut Agent> {
        match self {
            BehaviorAgent::Drive(agent) => Ok(agent),
            BehaviorAgent::Dreamer(_) => bail!("{}", Self::not_drive(what)),
        }
    }

    fn not_drive(what: &str) -> String {
        format!(
            "{what} is DRIVE's; this is a Dreamer agent (it has no return distribution p(U|x,a), \
             likelihood model, posterior or trajectories N)"
        )
    }

    /// An action per row of `features` in [-1, 1], without gradients (see
    /// [`Agent::act`] and [`DreamerAgent::act`]). With `noise > 0` (only in
    /// `Sample` mode), Normal(0, noise) exploration noise is added to the
    /// draw and the result clipped to [-1, 1], as Dreamer v1 collects. The
    /// noise continues the generator that the draw reseeded from the agent's
    /// `act` counter, so it is as reproducible as the draw itself.
    pub fn act(&mut self, features: &Tensor, mode: ActMode, noise: f64) -> Result<Tensor> {
        if !(noise.is_finite() && noise >= 0.0) {
            bail!("agent.act: noise must be a finite number >= 0, got {noise}");
        }
        if noise > 0.0 && mode != ActMode::Sample {
            bail!("agent.act: exploration noise is for collection (mode \"sample\"), not mode \"mean\"");
        }
        let action = match self {
            BehaviorAgent::Drive(agent) => agent.act(features, mode)?,
            BehaviorAgent::Dreamer(agent) => agent.act(features, mode)?,
        };
        if noise == 0.0 {
            return Ok(action);
        }
        Ok(tch::no_grad(|| {
            (&action + action.randn_like() * noise).clamp(-1.0, 1.0)
        }))
    }

    /// Writes the agent's checkpoint (each kind with its own tag).
    pub fn save(&self, path: &Path) -> Result<()> {
        match self {
            BehaviorAgent::Drive(agent) => agent.save(path),
            BehaviorAgent::Dreamer(agent) => agent.save(path),
        }
    }

    /// Restores a checkpoint of the same kind and sizes; the other kind's
    /// file is an error naming both.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        match self {
            BehaviorAgent::Drive(agent) => agent.load(path),
            BehaviorAgent::Dreamer(agent) => agent.load(path),
        }
    }

    /// Every trainable parameter by name.
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        match self {
            BehaviorAgent::Drive(agent) => agent.named_parameters(),
            BehaviorAgent::Dreamer(agent) => agent.named_parameters(),
        }
    }

    /// The imagination horizon H.
    pub fn horizon(&self) -> i64 {
        match self {
            BehaviorAgent::Drive(agent) => agent.cfg.common.horizon,
            BehaviorAgent::Dreamer(agent) => agent.cfg.common.horizon,
        }
    }

    /// Sets H (DRIVE: >= 1; Dreamer: >= 2, since the last state only bootstraps).
    pub fn set_horizon(&mut self, horizon: i64) -> Result<()> {
        let least = match self {
            BehaviorAgent::Drive(_) => 1,
            BehaviorAgent::Dreamer(_) => 2,
        };
        if horizon < least {
            bail!(
                "agent.horizon must be at least {least} for a {} agent, got {horizon}",
                self.kind()
            );
        }
        match self {
            BehaviorAgent::Drive(agent) => agent.cfg.common.horizon = horizon,
            BehaviorAgent::Dreamer(agent) => agent.cfg.common.horizon = horizon,
        }
        Ok(())
    }

    /// The discount gamma.
    pub fn gamma(&self) -> f64 {
        match self {
            BehaviorAgent::Drive(agent) => agent.cfg.common.gamma,
            BehaviorAgent::Dreamer(agent) => agent.cfg.common.gamma,
        }
    }
}

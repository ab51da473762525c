//! What the two behavior learners (DRIVE's [`super::Agent`] and the Dreamer
//! control) own alike: an actor's and a value's parameters, each in its own
//! var store with its own Adam, and the step counters behind every sampling
//! step. They are checkpointed under the same names (`actor.*`, `value.*`,
//! `actor_opt`, `value_opt`, `counter`) and restored transactionally.

use crate::nn::checkpoint;
use crate::nn::{Adam, AdamConfig, StepCounters};
use anyhow::{bail, Context, Result};
use std::path::Path;
use tch::nn::{Path as VarPath, VarStore};
use tch::{Device, Tensor};

/// The step kinds of both learners' counters.
const STEP_KINDS: [&str; 2] = ["behavior", "act"];

/// Learning rates, gradient clips and the Adam epsilon of an actor and a value.
#[derive(Debug, Clone, Copy)]
pub struct Optimisers {
    /// Learning rate and gradient-norm clip of the actor's Adam.
    pub actor: (f64, f64),
    /// Learning rate and gradient-norm clip of the value's Adam.
    pub value: (f64, f64),
    /// Adam's epsilon, for both.
    pub eps: f64,
}

/// An actor's and a value's trainable state.
pub struct ActorCritic {
    /// The actor's parameters (DRIVE: posterior and policy; Dreamer: the actor).
    pub actor_vars: VarStore,
    /// The value's parameters.
    pub value_vars: VarStore,
    /// Adam over `actor_vars`.
    pub actor_opt: Adam,
    /// Adam over `value_vars`.
    pub value_opt: Adam,
    /// The seed and step counters behind every sampling step.
    pub counters: StepCounters,
}

impl ActorCritic {
    /// Builds the networks with `heads(actor_root, value_root)` on `device`,
    /// then an Adam for each var store (Adam takes the variables as they are
    /// once the networks exist).
    pub fn build<N>(
        device: Device,
        optimisers: Optimisers,
        seed: u64,
        heads: impl FnOnce(VarPath, VarPath) -> N,
    ) -> (Self, N) {
        let actor_vars = VarStore::new(device);
        let value_vars = VarStore::new(device);
        let nets = heads(actor_vars.root(), value_vars.root());
        let adam = |(lr, clip)| AdamConfig {
            lr,
            eps: optimisers.eps,
            clip_norm: Some(clip),
            ..Default::default()
        };
        let actor_opt = Adam::new(&actor_vars, adam(optimisers.actor));
        let value_opt = Adam::new(&value_vars, adam(optimisers.value));
        let state = ActorCritic {
            actor_vars,
            value_vars,
            actor_opt,
            value_opt,
            counters: StepCounters::new(seed, &STEP_KINDS),
        };
        (state, nets)
    }

    /// Everything a checkpoint holds, by name.
    fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = checkpoint::var_store_tensors(&self.actor_vars, "actor.");
        out.extend(checkpoint::var_store_tensors(&self.value_vars, "value."));
        out.extend(self.actor_opt.state_tensors("actor_opt"));
        out.extend(self.value_opt.state_tensors("value_opt"));
        out.extend(self.counters.state_tensors("counter"));
        out
    }

    /// Writes parameters, optimiser states and counters to `path`, tagged
    /// `tag` so that the other kind of agent refuses the file; `label` names
    /// the agent in errors.
    pub fn save(&self, path: &Path, tag: &str, label: &str) -> Result<()> {
        checkpoint::save_tensors(path, tag, &self.state_tensors())
            .with_context(|| format!("saving the {label} to {}", path.display()))
    }

    /// Restores what [`ActorCritic::save`] wrote with `tag`, for the same
    /// sizes. Every part is validated before any is written, so a failed
    /// load leaves the agent as it was.
    pub fn load(&mut self, path: &Path, tag: &str, label: &str, device: Device) -> Result<()> {
        let ctx = || format!("loading the {label} from {}", path.display());
        let tensors = checkpoint::load_tensors(path, tag, device).with_context(ctx)?;
        let mut counters = self.counters.clone();
        counters.load_state(&tensors, "counter").with_context(ctx)?;
        checkpoint::check_var_store(&self.actor_vars, &tensors, "actor.").with_context(ctx)?;
        checkpoint::check_var_store(&self.value_vars, &tensors, "value.").with_context(ctx)?;
        let actor_opt = self
            .actor_opt
            .stage_state(&tensors, "actor_opt")
            .with_context(ctx)?;
        let value_opt = self
            .value_opt
            .stage_state(&tensors, "value_opt")
            .with_context(ctx)?;
        checkpoint::copy_into_var_store(&self.actor_vars, &tensors, "actor.").with_context(ctx)?;
        checkpoint::copy_into_var_store(&self.value_vars, &tensors, "value.").with_context(ctx)?;
        self.actor_opt.apply_state(actor_opt);
        self.value_opt.apply_state(value_opt);
        self.counters = counters;
        Ok(())
    }

    /// The trainable parameters of the actor and the value, by their paths.
    pub fn named_parameters(&self) -> Vec<(String, Tensor)> {
        let mut out = checkpoint::var_store_tensors(&self.actor_vars, "");
        out.extend(checkpoint::var_store_tensors(&self.value_vars, ""));
        out
    }
}

/// Errors unless `features` is `[batch.., feature_size]` on `device`.
pub fn check_features(
    features: &Tensor,
    feature_size: i64,
    device: Device,
    what: &str,
) -> Result<()> {
    let size = features.size();
    if size.len() < 2 || size[size.len() - 1] != feature_size {
        bail!("{what}: expected features of shape [batch, {feature_size}], got {size:?}");
    }
    if features.device() != device {
        bail!(
            "{what}: features are on {:?}, the agent on {device:?}",
            features.device()
        );
    }
    Ok(())
}

/// Errors naming the first of `values` that is not a positive finite number.
pub fn check_positive_finite(config: &str, values: &[(&str, f64)]) -> Result<()> {
    for (key, v) in values {
        if !(v.is_finite() && *v > 0.0) {
            bail!("{config}: {key} must be a positive finite number, got {v}");
        }
    }
    Ok(())
}

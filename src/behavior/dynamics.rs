//! The world model as behavior learning sees it: a latent transition and a
//! reward head, frozen while the policy learns through them.
//!
//! The RSSM of `crate::world_model` implements [`LatentDynamics`]; behavior
//! code depends on this trait only, so it can be tested against any small
//! differentiable dynamics.

use tch::{Device, Tensor};

/// A latent state `x = (h, s)`: the RSSM's deterministic belief `h` and its
/// stochastic state `s`, each `[batch, size]`.
#[derive(Debug)]
pub struct Latent {
    /// The deterministic belief `h`.
    pub belief: Tensor,
    /// The stochastic state `s`.
    pub stoch: Tensor,
}

impl Clone for Latent {
    fn clone(&self) -> Self {
        Latent {
            belief: self.belief.shallow_clone(),
            stoch: self.stoch.shallow_clone(),
        }
    }
}

impl Latent {
    /// The features the heads read: `cat([h, s], -1)`.
    pub fn features(&self) -> Tensor {
        Tensor::cat(&[&self.belief, &self.stoch], -1)
    }

    /// Splits features `[.., belief + stoch]` back into a latent state.
    pub fn from_features(features: &Tensor, belief_size: i64) -> anyhow::Result<Latent> {
        let width = *features
            .size()
            .last()
            .ok_or_else(|| anyhow::anyhow!("latent features must have at least one dimension"))?;
        if width <= belief_size {
            anyhow::bail!(
                "latent features have width {width}, which leaves no stochastic part after the belief of {belief_size}"
            );
        }
        Ok(Latent {
            belief: features.narrow(-1, 0, belief_size),
            stoch: features.narrow(-1, belief_size, width - belief_size),
        })
    }

    /// Both parts cut from the autograd graph (start states are data).
    pub fn detach(&self) -> Latent {
        Latent {
            belief: self.belief.detach(),
            stoch: self.stoch.detach(),
        }
    }

    /// The batch repeated `n` times along dimension 0 (copy-major: rows
    /// `k * batch .. (k + 1) * batch` are copy `k`).
    pub fn repeat(&self, n: i64) -> Latent {
        Latent {
            belief: self.belief.repeat([n, 1]),
            stoch: self.stoch.repeat([n, 1]),
        }
    }

    /// Number of states in the batch.
    pub fn batch_size(&self) -> i64 {
        self.belief.size()[0]
    }
}

/// The world model interface behavior learning needs (Algorithm 1).
pub trait LatentDynamics {
    /// Width of the deterministic belief `h`.
    fn belief_size(&self) -> i64;
    /// Width of the stochastic state `s`.
    fn stoch_size(&self) -> i64;
    /// Width of the action.
    fn action_size(&self) -> i64;
    /// One prior step: `h' = GRU(h, [s, a])`, `s' ~ p(s'|h')` sampled with the
    /// reparameterisation trick so gradients reach the action.
    fn img_step(&self, state: &Latent, action: &Tensor) -> Latent;
    /// The reward head on features `[.., h + s]`: mean and std of the Normal
    /// `p(r|x)`, each with the last dimension squeezed.
    fn reward(&self, features: &Tensor) -> (Tensor, Tensor);
    /// Every trainable parameter. Behavior learning turns their
    /// `requires_grad` off for the step and restores it afterwards.
    fn parameters(&self) -> Vec<Tensor>;
    /// Where the model lives.
    fn device(&self) -> Device;

    /// Width of the features `[h, s]`.
    fn feature_size(&self) -> i64 {
        self.belief_size() + self.stoch_size()
    }
}

/// Turns `requires_grad` off for a set of parameters while it lives, and
/// back on for those that had it, so gradients pass through a frozen model
/// into its inputs but never accumulate in its parameters.
pub struct FrozenParameters {
    restore: Vec<Tensor>,
}

impl FrozenParameters {
    /// Freezes `params`.
    pub fn new(params: Vec<Tensor>) -> Self {
        let restore: Vec<Tensor> = params.into_iter().filter(|p| p.requires_grad()).collect();
        for p in &restore {
            let _ = p.set_requires_grad(false);
        }
        FrozenParameters { restore }
    }
}

impl Drop for FrozenParameters {
    fn drop(&mut self) {
        for p in &self.restore {
            let _ = p.set_requires_grad(true);
        }
    }
}

/// A small differentiable latent dynamics with learnable weights, for tests
/// and examples that exercise behavior learning without training a world
/// model: `h' = tanh(W [h, s, a])`, `s' = mu(h') + sigma(h') eps` with
/// `sigma = softplus + 0.1`, reward mean `w . [h, s]` with std 1.
pub mod toy {
    use super::*;
    use tch::nn::{self, Module};
    use tch::Kind;

    /// See the module docs.
    pub struct ToyDynamics {
        /// The weights (public so tests can inspect their gradients).
        pub vars: nn::VarStore,
        transition: nn::Linear,
        prior: nn::Linear,
        reward_head: nn::Linear,
        belief: i64,
        stoch: i64,
        action: i64,
    }

    impl ToyDynamics {
        /// Random weights (from libtorch's global generator) of the given sizes.
        pub fn new(belief: i64, stoch: i64, action: i64) -> Self {
            let vars = nn::VarStore::new(Device::Cpu);
            let root = vars.root();
            let transition = nn::linear(
                &root / "transition",
                belief + stoch + action,
                belief,
                Default::default(),
            );
            let prior = nn::linear(&root / "prior", belief, 2 * stoch, Default::default());
            let reward_head = nn::linear(&root / "reward", belief + stoch, 1, Default::default());
            ToyDynamics {
                vars,
                transition,
                prior,
                reward_head,
                belief,
                stoch,
                action,
            }
        }

        /// `batch` start states drawn from a standard Normal.
        pub fn start_states(&self, batch: i64) -> Latent {
            Latent {
                belief: Tensor::randn([batch, self.belief], (Kind::Float, Device::Cpu)),
                stoch: Tensor::randn([batch, self.stoch], (Kind::Float, Device::Cpu)),
            }
        }
    }

    impl LatentDynamics for ToyDynamics {
        fn belief_size(&self) -> i64 {
            self.belief
        }
        fn stoch_size(&self) -> i64 {
            self.stoch
        }
        fn action_size(&self) -> i64 {
            self.action
        }
        fn img_step(&self, state: &Latent, action: &Tensor) -> Latent {
            let input = Tensor::cat(&[&state.belief, &state.stoch, action], -1);
            let belief = self.transition.forward(&input).tanh();
            let stats = self.prior.forward(&belief).chunk(2, -1);
            let std = stats[1].softplus() + 0.1;
            let stoch = &stats[0] + std.randn_like() * std;
            Latent { belief, stoch }
        }
        fn reward(&self, features: &Tensor) -> (Tensor, Tensor) {
            let mean = self.reward_head.forward(features).squeeze_dim(-1);
            let std = mean.ones_like();
            (mean, std)
        }
        fn parameters(&self) -> Vec<Tensor> {
            self.vars.trainable_variables()
        }
        fn device(&self) -> Device {
            Device::Cpu
        }
    }
}

//! Behavior learning of DRIVE (paper sections 3-4, Algorithm 1): the
//! distributions, the variational objective's terms, the utility
//! transforms (likelihood models) that shape risk, and the world-model
//! interface the imagination runs on; and Dreamer v1's actor-critic
//! (`dreamer`), the control experiment on the same world model.

pub mod bandit;
pub mod criterion_analysis;
pub mod distributions;
pub mod dreamer;
pub mod dynamics;
pub mod objective;
pub mod utility;

pub use dynamics::{Latent, LatentDynamics};

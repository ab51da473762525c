//! Shared neural-network building blocks: the MLP, Adam with exportable
//! state, Normal closed forms, and named-tensor checkpoints.

pub mod adam;
pub mod checkpoint;
pub mod dist;
pub mod memory;
pub mod mlp;
pub mod precision;
pub mod profile;
pub mod seeding;

pub use adam::{Adam, AdamConfig};
pub use mlp::{linear, LayerNormAt, Mlp, MlpConfig};
pub use precision::Precision;
pub use seeding::StepCounters;

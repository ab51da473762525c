//! Dreamer's recurrent state-space world model (paper eq. 16): a pixel or
//! state encoder, the RSSM, a decoder and a Normal reward head, trained with
//! free nats and Adam. Behavior learning sees it through
//! [`crate::behavior::LatentDynamics`].

pub mod codec;
pub mod config;
pub mod model;
pub mod rssm;

pub use config::{ObservationConfig, ReconstructionLoss, WorldModelConfig, WorldModelSettings};
pub use model::{Batch, OpenLoop, TrainOutput, TrainStats, WorldModel};
pub use rssm::{NormalStats, Observed, Rssm};

//! Sizes and hyperparameters of the world model, paper values by default
//! (Table 2 and Dreamer's RSSM).

use crate::nn::{AdamConfig, MlpConfig, Precision};
use serde::{Deserialize, Serialize};

/// What the world model observes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum ObservationConfig {
    /// Images `[3, size, size]` as uint8; conv encoder and deconv decoder.
    /// Only `size = 64` fits the paper's conv stack.
    Pixels {
        /// Image height and width (64).
        size: i64,
        /// Convolution depth `d` of the encoder (`d, 2d, 4d, 8d` channels)
        /// and the decoder (Dreamer's `cnn_depth`; 32, the paper's).
        #[serde(default = "paper_cnn_depth")]
        depth: i64,
    },
    /// State vectors of `dim` floats; MLP encoder and decoder.
    Proprio {
        /// Width of the observation vector.
        dim: i64,
        /// Width of the embedding the encoder hands to the posterior.
        embed: i64,
        /// Hidden layers of the encoder and decoder MLPs.
        mlp: MlpConfig,
    },
}

/// The decoder's sigma when a script leaves `obs_std` open, by observation
/// kind: 1 on pixels (the base code's and Dreamer's), 0.1 on state vectors,
/// where it weighs the Normal scorings of a few values (DESIGN.md, decision
/// 6: over 5 values sigma 1 lets the KL outweigh the observation). Every
/// entry point resolves it through [`WorldModelSettings::scoring`]:
/// `world_model()`, `train::config` and the settings structs.
pub fn default_obs_std(pixels: bool) -> f64 {
    if pixels {
        1.0
    } else {
        0.1
    }
}

/// How the reconstruction is scored when a script leaves `reconstruction`
/// open, by observation kind: the Normal log-likelihood on pixels (the base
/// code's and Dreamer's), DreamerV3's `symlog_mse` on state vectors
/// (DESIGN.md, decision 6: on walker-walk every raw-value Normal stays at
/// the random level, symlog learns). Resolved in the same places as
/// [`default_obs_std`].
pub fn default_reconstruction(pixels: bool) -> ReconstructionLoss {
    if pixels {
        ReconstructionLoss::NormalLogLik
    } else {
        ReconstructionLoss::SymlogMse
    }
}

fn paper_cnn_depth() -> i64 {
    crate::world_model::codec::PAPER_CNN_DEPTH
}

/// How the reconstruction term of eq. 16 is scored (`obs_std` is the
/// decoder Normal's sigma).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReconstructionLoss {
    /// `-sum (x - mu)^2 / sigma^2`: twice the log-likelihood, without its
    /// constant, which weights reconstruction double against the KL and
    /// reward terms. The convention of the project's timing script
    /// `ref_drive_torch.py`, not of the paper's base code.
    SquaredError,
    /// The exact `sum log N(x; mu, 1) = -0.5 sum (x - mu)^2 - 0.5 log(2 pi)`
    /// per dimension, as the base code (denoised_mdp's `ObservationLoss`,
    /// `Normal(mean, 1).log_prob(x)` summed over pixels) and Dreamer score it.
    NormalLogLik,
    /// DreamerV3's `symlog_mse`, for state vectors: the encoder reads and
    /// the decoder predicts `symlog(x)`, and the term is
    /// `-sum (mu - symlog(x))^2`, with `symlog(x) = sign(x) ln(1 + |x|)`,
    /// which compresses large entries (walker's and cheetah's velocities)
    /// instead of weighing every raw value alike. `obs_std` does not apply.
    /// Decoded observations (`wm.decode`, the open loop) are mapped back with
    /// `symexp`, so they are in the observation's own units. (DreamerV3
    /// scores images with the plain squared error, so pixels refuse it.)
    SymlogMse,
    /// The Normal log-likelihood of `normal_log_lik` in symlog space:
    /// `sum log N(symlog(x); mu, sigma)` with sigma = `obs_std`, the encoder
    /// and decoder in symlog space as under `symlog_mse`. It keeps symlog's
    /// compression of large entries and lets `obs_std` weigh the term
    /// against the KL (`symlog_mse` is it at sigma = 1/sqrt(2), without the
    /// constant). State vectors only.
    SymlogNormalLogLik,
}

impl ReconstructionLoss {
    /// Whether the encoder reads, and the decoder predicts, `symlog(x)`.
    pub fn in_symlog_space(self) -> bool {
        matches!(
            self,
            ReconstructionLoss::SymlogMse | ReconstructionLoss::SymlogNormalLogLik
        )
    }
}

/// `sign(x) ln(1 + |x|)` (DreamerV3, eq. 1).
pub fn symlog(x: &tch::Tensor) -> tch::Tensor {
    x.sign() * x.abs().log1p()
}

/// `sign(x) (exp(|x|) - 1)`, the inverse of [`symlog`].
pub fn symexp(x: &tch::Tensor) -> tch::Tensor {
    x.sign() * x.abs().expm1()
}

/// Every size and hyperparameter of [`crate::world_model::WorldModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldModelConfig {
    /// Observation space and the encoder/decoder that go with it.
    pub observation: ObservationConfig,
    /// Width of the action vector.
    pub action_dim: i64,
    /// Width of the stochastic state `s` (30).
    pub stoch: i64,
    /// Width of the deterministic belief `h` (200).
    pub belief: i64,
    /// Hidden units of the RSSM's transition, prior and posterior nets (200).
    pub hidden: i64,
    /// Minimum std of the prior and posterior (0.1).
    pub min_std: f64,
    /// Reward head shape (3 x 300 ELU).
    pub reward_mlp: MlpConfig,
    /// Free nats: the mean KL is clamped below at this value (3).
    pub free_nats: f64,
    /// Floor of the reward head's learned std (0.1; its softplus output is
    /// added to it). The std is learned, not fixed at 1 as in the base code,
    /// because kappa reaches imagination through it: trained on targets with
    /// N(0, kappa^2) noise it grows to about sqrt(error^2 + kappa^2), and the
    /// imagined rewards are drawn with it (Algorithm 1). With a fixed std the
    /// noise would leave the head unchanged, and sampling would add std-1
    /// noise to every task, dense ones included. On a task the model fits
    /// well, a kappa at or below this floor (walker-stand's 0.1) changes the
    /// imagined noise little.
    pub reward_min_std: f64,
    /// Std kappa of the Normal noise added to the reward targets (App. B.1).
    /// `train::config` takes Table 2's value for the task unless given:
    /// see `crate::env::dmc::sparsity::table2_kappa`. (Read from the
    /// `reward_noise` of older checkpoints too.)
    #[serde(alias = "reward_noise")]
    pub kappa: f64,
    /// Scoring of the reconstruction term ([`default_reconstruction`]: the
    /// Normal log-likelihood on pixels, `symlog_mse` on state vectors).
    pub reconstruction: ReconstructionLoss,
    /// Std sigma of the decoder's Normal ([`default_obs_std`]: 1 on pixels,
    /// as the base code and Dreamer; 0.1 on state vectors, where it applies
    /// to the Normal scorings). The reconstruction term scales as 1/sigma^2
    /// against the KL: on a 64x64x3 image the sum over 12288 values makes
    /// sigma 1 weigh enough, while a state vector of 5-24 raw values needs a
    /// smaller sigma, or the posterior carries little more than the free
    /// nats of information and the model blurs the state (measured on
    /// cartpole-balance: DESIGN.md, decision 6).
    pub obs_std: f64,
    /// Adam for all world-model parameters (lr 6e-4, eps 1e-7, clip 150).
    pub optimizer: AdamConfig,
    /// Number format of the update's matmuls and convolutions (fp32).
    pub precision: Precision,
}

impl Default for WorldModelConfig {
    /// [`WorldModelSettings::default`] for 64x64 pixels and 6 actions.
    fn default() -> Self {
        WorldModelSettings::default().config(
            ObservationConfig::Pixels {
                size: 64,
                depth: paper_cnn_depth(),
            },
            6,
        )
    }
}

/// The world model's hyperparameters as a script gives them: one flat map
/// (`world_model(#{stoch: 16, lr: 3e-4, ..})`, `train::defaults().wm`),
/// whose keys are these fields. Its `Default` is the one home of the
/// paper's values (Table 2, Dreamer's RSSM); `world_model_defaults()` shows
/// them to scripts and `drive doc` lists them. The observation kind and the
/// action width come from the environment, not from here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldModelSettings {
    /// Width of the stochastic state `s` (30).
    pub stoch: i64,
    /// Width of the deterministic belief `h` (200).
    pub belief: i64,
    /// Hidden units of the RSSM's transition, prior and posterior nets (200).
    pub hidden: i64,
    /// Units of each hidden layer of the reward head, and of the encoder and
    /// decoder MLPs of state vectors (300).
    pub units: i64,
    /// Hidden layers of those MLPs (3).
    pub layers: usize,
    /// Width of a state vector's embedding (`()`: `units`).
    pub embed: Option<i64>,
    /// Minimum std of the prior and posterior (0.1).
    pub min_std: f64,
    /// Floor of the reward head's learned std (0.1).
    pub reward_min_std: f64,
    /// Free nats: the mean KL is clamped below at this value (3).
    pub free_nats: f64,
    /// Std kappa of the reward-target noise (App. B.1). `None` (a script's
    /// `()`): Table 2's value for the task where the task is known
    /// (`train::config`, [`crate::env::dmc::sparsity::table2_kappa`]), and
    /// no noise for a model built without one (`world_model()`).
    pub kappa: Option<f64>,
    /// Adam's learning rate (6e-4).
    pub lr: f64,
    /// Adam's epsilon (1e-7).
    pub eps: f64,
    /// Gradient-norm clip (150; 0 turns clipping off).
    pub clip: f64,
    /// Scoring of the reconstruction term; `None` (a script's `()`) takes
    /// the observation kind's default, [`default_reconstruction`]:
    /// `"normal_log_lik"` on pixels, `"symlog_mse"` on state vectors.
    pub reconstruction: Option<ReconstructionLoss>,
    /// Std of the decoder's Normal; `None` (a script's `()`) takes the
    /// observation kind's default, [`default_obs_std`]: 1 on pixels, 0.1 on
    /// state vectors (smaller weighs the observation more against the KL,
    /// see [`WorldModelConfig::obs_std`]).
    pub obs_std: Option<f64>,
    /// Convolution depth of the pixel encoder and decoder (32, the paper's;
    /// Dreamer's `cnn_depth`): channels `d, 2d, 4d, 8d`, embedding `32 d`.
    /// State vectors ignore it.
    pub cnn_depth: i64,
}

impl Default for WorldModelSettings {
    fn default() -> Self {
        Self {
            stoch: 30,
            belief: 200,
            hidden: 200,
            units: 300,
            layers: 3,
            embed: None,
            min_std: 0.1,
            reward_min_std: 0.1,
            free_nats: 3.0,
            kappa: None,
            lr: 6e-4,
            eps: 1e-7,
            clip: 150.0,
            reconstruction: None,
            obs_std: None,
            cnn_depth: paper_cnn_depth(),
        }
    }
}

impl WorldModelSettings {
    /// The reconstruction scoring and the decoder's sigma, what is left open
    /// taken by observation kind ([`default_reconstruction`],
    /// [`default_obs_std`]): the one rule `config` and `train::config` use.
    pub fn scoring(&self, pixels: bool) -> (ReconstructionLoss, f64) {
        (
            self.reconstruction
                .unwrap_or_else(|| default_reconstruction(pixels)),
            self.obs_std.unwrap_or_else(|| default_obs_std(pixels)),
        )
    }

    /// The full config for an observation space and an action width. A
    /// state vector's `Proprio` is rebuilt with these MLP sizes and `embed`.
    pub fn config(&self, observation: ObservationConfig, action_dim: i64) -> WorldModelConfig {
        let mlp = MlpConfig {
            layers: self.layers,
            units: self.units,
            ..MlpConfig::default()
        };
        let observation = match observation {
            ObservationConfig::Proprio { dim, .. } => ObservationConfig::Proprio {
                dim,
                embed: self.embed.unwrap_or(self.units),
                mlp,
            },
            ObservationConfig::Pixels { size, .. } => ObservationConfig::Pixels {
                size,
                depth: self.cnn_depth,
            },
        };
        let (reconstruction, obs_std) =
            self.scoring(matches!(observation, ObservationConfig::Pixels { .. }));
        WorldModelConfig {
            observation,
            action_dim,
            stoch: self.stoch,
            belief: self.belief,
            hidden: self.hidden,
            min_std: self.min_std,
            reward_min_std: self.reward_min_std,
            reward_mlp: mlp,
            free_nats: self.free_nats,
            kappa: self.kappa.unwrap_or(0.0),
            reconstruction,
            obs_std,
            optimizer: AdamConfig {
                lr: self.lr,
                eps: self.eps,
                clip_norm: (self.clip > 0.0).then_some(self.clip),
                ..AdamConfig::default()
            },
            precision: Precision::Fp32,
        }
    }
}

impl WorldModelConfig {
    /// Checks the sizes, naming the offending key.
    pub fn validate(&self) -> anyhow::Result<()> {
        let positive = [
            ("action_dim", self.action_dim),
            ("stoch", self.stoch),
            ("belief", self.belief),
            ("hidden", self.hidden),
            ("reward_mlp.units", self.reward_mlp.units),
        ];
        for (key, v) in positive {
            anyhow::ensure!(
                v > 0,
                "world model config: '{key}' must be positive, got {v}"
            );
        }
        match &self.observation {
            ObservationConfig::Pixels { size, depth } => {
                anyhow::ensure!(
                    !self.reconstruction.in_symlog_space(),
                    "world model config: reconstruction \"symlog_mse\" and \"symlog_normal_log_lik\" are for state vectors (DreamerV3 scores images with the squared error); use \"normal_log_lik\" on pixels"
                );
                anyhow::ensure!(
                    *size == 64,
                    "world model config: pixel observations must be 64x64 for the paper's conv stack, got {size}"
                );
                anyhow::ensure!(
                    (1..=256).contains(depth),
                    "world model config: 'cnn_depth' must be in 1..=256, got {depth}"
                );
            }
            ObservationConfig::Proprio { dim, embed, mlp } => {
                anyhow::ensure!(
                    *dim > 0,
                    "world model config: 'obs_dim' must be positive, got {dim}"
                );
                anyhow::ensure!(
                    *embed > 0,
                    "world model config: 'embed' must be positive, got {embed}"
                );
                anyhow::ensure!(
                    mlp.units > 0,
                    "world model config: 'proprio_mlp.units' must be positive"
                );
            }
        }
        anyhow::ensure!(
            self.min_std >= 0.0,
            "world model config: 'min_std' must be >= 0"
        );
        anyhow::ensure!(
            self.reward_min_std > 0.0,
            "world model config: 'reward_min_std' must be > 0"
        );
        anyhow::ensure!(
            self.obs_std > 0.0 && self.obs_std.is_finite(),
            "world model config: 'obs_std' must be a positive number, got {}",
            self.obs_std
        );
        anyhow::ensure!(
            self.kappa >= 0.0,
            "world model config: 'kappa' (the reward noise) must be >= 0"
        );
        anyhow::ensure!(
            self.optimizer.lr > 0.0,
            "world model config: 'lr' must be positive"
        );
        Ok(())
    }

    /// Width of the features `[h, s]` the heads read.
    pub fn feature_size(&self) -> i64 {
        self.belief + self.stoch
    }
}

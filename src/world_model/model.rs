//! The world model: encoder, RSSM, decoder and reward head, trained together
//! by maximising the ELBO of Dreamer (eq. 16) with free nats.

use super::codec::{
    channels_last, pixel_embed, PixelDecoder, PixelEncoder, ProprioDecoder, ProprioEncoder,
};
use super::config::{symexp, symlog, ObservationConfig, ReconstructionLoss, WorldModelConfig};
use super::rssm::{NormalStats, Observed, Rssm};
use crate::behavior::dynamics::{FrozenParameters, Latent, LatentDynamics};
use crate::nn::{checkpoint, dist, profile, Adam, Mlp, StepCounters};
use anyhow::{bail, ensure, Context, Result};
use std::path::Path;
use tch::nn::{Module, VarStore};
use tch::{Device, Kind, Reduction, Tensor};

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;
/// The `what` tag of world-model checkpoints.
const CHECKPOINT_KIND: &str = "world_model";
/// The sampling steps the model counts, each reseeding libtorch (see
/// [`crate::nn::seeding`]): updates, posterior rollouts and acting filters.
const STEP_KINDS: [&str; 3] = ["wm_train", "wm_observe", "wm_filter"];

/// The batch type: replay's, batch-major `[B, L, ..]`, pixels uint8 (or
/// floats already mapped to `x / 255 - 0.5`) or state vectors; `action[:, t]`
/// led to `obs[:, t]` and `reward[:, t]` came with it.
pub use crate::replay::Batch;

/// Every loss term of one update, as plain numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainStats {
    /// Reconstruction log-likelihood per sequence step (summed over pixels or dims).
    pub recon_log_lik: f64,
    /// Reward log-likelihood per step.
    pub reward_log_lik: f64,
    /// Mean KL(posterior || prior) per step, summed over the state.
    pub kl: f64,
    /// The KL after the free-nats clamp (what the loss uses).
    pub kl_clamped: f64,
    /// The loss `-(recon + reward) + kl_clamped`.
    pub loss: f64,
    /// Global gradient norm before clipping (0 for evaluation without an update).
    pub grad_norm: f64,
}

/// The result of [`WorldModel::open_loop`], batch-major `[B, L - context, ..]`.
#[derive(Debug)]
pub struct OpenLoop {
    /// Reward means predicted by prior steps under the batch's actions.
    pub reward_pred: Tensor,
    /// The batch's rewards for the same steps.
    pub reward: Tensor,
    /// Decoded observations of the prior states.
    pub obs_pred: Tensor,
    /// The batch's (preprocessed) observations for the same steps.
    pub obs: Tensor,
}

/// The result of [`WorldModel::train_step`].
#[derive(Debug)]
pub struct TrainOutput {
    /// The loss terms.
    pub stats: TrainStats,
    /// Posterior states of every step, detached, flattened batch-major to
    /// `[B * L, ..]`: the start states of behavior learning.
    pub posterior: Latent,
}

/// The loss tensors of one batch (kept for the gradient step).
struct Losses {
    recon: Tensor,
    reward: Tensor,
    kl: Tensor,
    kl_clamped: Tensor,
    total: Tensor,
}

enum Encoder {
    Pixels(PixelEncoder),
    Proprio(ProprioEncoder),
}

enum Decoder {
    Pixels(PixelDecoder),
    Proprio(ProprioDecoder),
}

/// Dreamer's world model with its own Adam optimiser.
pub struct WorldModel {
    cfg: WorldModelConfig,
    device: Device,
    vs: VarStore,
    encoder: Encoder,
    decoder: Decoder,
    rssm: Rssm,
    reward_head: Mlp,
    opt: Adam,
    counters: StepCounters,
}

impl std::fmt::Debug for WorldModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldModel")
            .field("cfg", &self.cfg)
            .field("device", &self.device)
            .finish()
    }
}

impl WorldModel {
    /// Builds a model whose initial weights and every later sampling step
    /// derive from `seed` alone (bitwise reproducible on the CPU).
    pub fn new_seeded(cfg: WorldModelConfig, device: Device, seed: u64) -> Result<Self> {
        crate::nn::seeding::seed_step(seed, "wm_init", 0);
        let mut model = Self::new(cfg, device)?;
        model.counters.seed = seed;
        Ok(model)
    }

    /// Builds a freshly initialised model on `device` (uses the global
    /// libtorch RNG: call `tch::manual_seed` first for a reproducible start;
    /// later steps are seeded from the run seed, [`crate::device::seed`]).
    pub fn new(cfg: WorldModelConfig, device: Device) -> Result<Self> {
        cfg.validate()?;
        let vs = VarStore::new(device);
        let root = vs.root();
        let features = cfg.feature_size();
        let (encoder, decoder, embed) = match &cfg.observation {
            ObservationConfig::Pixels { depth, .. } => (
                Encoder::Pixels(PixelEncoder::new(&root / "encoder", *depth)),
                Decoder::Pixels(PixelDecoder::new(&root / "decoder", features, *depth)),
                pixel_embed(*depth),
            ),
            ObservationConfig::Proprio { dim, embed, mlp } => (
                Encoder::Proprio(ProprioEncoder::new(&root / "encoder", *dim, *embed, mlp)),
                Decoder::Proprio(ProprioDecoder::new(&root / "decoder", features, *dim, mlp)),
                *embed,
            ),
        };
        let rssm = Rssm::new(
            &root / "rssm",
            cfg.stoch,
            cfg.belief,
            cfg.hidden,
            cfg.action_dim,
            embed,
            cfg.min_std,
        );
        let reward_head = Mlp::new(&root / "reward", features, 2, &cfg.reward_mlp);
        let opt = Adam::new(&vs, cfg.optimizer);
        let counters = StepCounters::new(crate::device::seed(), &STEP_KINDS);
        Ok(Self {
            cfg,
            device,
            vs,
            encoder,
            decoder,
            rssm,
            reward_head,
            opt,
            counters,
        })
    }

    /// The configuration the model was built with.
    pub fn config(&self) -> &WorldModelConfig {
        &self.cfg
    }

    /// Where the parameters live.
    pub fn device(&self) -> Device {
        self.device
    }

    /// The parameters (read-only use: gradients, counts, copies).
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// Number of scalar parameters.
    pub fn parameter_count(&self) -> i64 {
        self.vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum()
    }

    /// Updates taken so far.
    pub fn updates(&self) -> i64 {
        self.opt.step_count()
    }

    /// The seed and step counters behind every sampling step.
    pub fn counters(&self) -> &StepCounters {
        &self.counters
    }

    /// Sets the std kappa of the noise added to the reward targets (App. B.1).
    pub fn set_kappa(&mut self, kappa: f64) -> Result<()> {
        ensure!(
            kappa.is_finite() && kappa >= 0.0,
            "world model: kappa (reward noise) must be >= 0, got {kappa}"
        );
        self.cfg.kappa = kappa;
        Ok(())
    }

    /// Sets the learning rate of the model's Adam.
    pub fn set_lr(&mut self, lr: f64) -> Result<()> {
        ensure!(
            lr.is_finite() && lr > 0.0,
            "world model: lr must be positive, got {lr}"
        );
        self.cfg.optimizer.lr = lr;
        self.opt.cfg.lr = lr;
        Ok(())
    }

    /// Width of the features `[h, s]`.
    pub fn feature_size(&self) -> i64 {
        self.cfg.feature_size()
    }

    /// Checks a batch's observations against the config and converts them to
    /// floats on the model's device: pixels `x / 255 - 0.5`, once per batch.
    /// Takes and returns `[B, L, ..]` (or any two leading dimensions).
    pub fn preprocess(&self, obs: &Tensor) -> Result<Tensor> {
        let size = obs.size();
        match &self.cfg.observation {
            ObservationConfig::Pixels { size: side, .. } => {
                ensure!(
                    size.len() == 5 && size[2..] == [3, *side, *side],
                    "pixel observations must be [B, L, 3, {side}, {side}], got {size:?}"
                );
                if obs.is_floating_point() {
                    // Replay already mapped the pixels to x / 255 - 0.5.
                    return Ok(obs.to_device(self.device).to_kind(Kind::Float));
                }
                ensure!(
                    obs.kind() == Kind::Uint8,
                    "pixel observations must be uint8 or already-normalised floats, got {:?}",
                    obs.kind()
                );
                // Channels-last, as the encoder takes it, so that the encoder's
                // input and the loss's target are one tensor; the layout
                // change is made on the uint8 bytes, and the in-place maps
                // keep it.
                let frames = channels_last(&obs.to_device(self.device).flatten(0, 1));
                let mut x = frames.to_kind(Kind::Float);
                let _ = x.g_div_scalar_(255.0).g_sub_scalar_(0.5);
                Ok(x.unflatten(0, [size[0], size[1]]))
            }
            ObservationConfig::Proprio { dim, .. } => {
                ensure!(
                    size.len() == 3 && size[2] == *dim,
                    "state observations must be [B, L, {dim}], got {size:?}"
                );
                ensure!(
                    obs.is_floating_point(),
                    "state observations must be floats, got {:?}",
                    obs.kind()
                );
                let x = obs.to_device(self.device).to_kind(Kind::Float);
                // DreamerV3: the encoder reads and the decoder predicts symlog(x).
                Ok(if self.cfg.reconstruction.in_symlog_space() {
                    symlog(&x)
                } else {
                    x
                })
            }
        }
    }

    /// Checks batch-major observations `[B, L, ..]` against actions
    /// `[B, L, A]`; returns `(B, L)`.
    fn check_sequence(&self, obs: &Tensor, actions: &Tensor) -> Result<(i64, i64)> {
        let (o, a) = (obs.size(), actions.size());
        ensure!(o.len() >= 2, "observations must be [B, L, ..], got {o:?}");
        ensure!(
            a == [o[0], o[1], self.cfg.action_dim],
            "actions must be [B, L, {}] = {:?}, got {a:?}",
            self.cfg.action_dim,
            [o[0], o[1], self.cfg.action_dim]
        );
        ensure!(
            actions.is_floating_point(),
            "actions must be floats, got {:?}",
            actions.kind()
        );
        Ok((o[0], o[1]))
    }

    /// Encodes preprocessed observations `[B, L, ..]` to `[B, L, E]`.
    fn embed(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        let flat = x.flatten(0, 1);
        let e = match &self.encoder {
            Encoder::Pixels(enc) => enc.forward(&flat),
            Encoder::Proprio(enc) => enc.forward(&flat),
        };
        e.unflatten(0, [size[0], size[1]])
    }

    /// Decodes features `[B, L, F]` to observation means `[B, L, ..]` (any two leading dimensions).
    fn decode_sequence(&self, features: &Tensor) -> Tensor {
        self.to_observation_space(self.decode_sequence_in_place(features).contiguous())
    }

    /// The decoder's mean in the observation's units: `symexp` of it under
    /// `reconstruction: "symlog_mse"` or `"symlog_normal_log_lik"`, whose
    /// decoder predicts `symlog(x)`.
    fn to_observation_space(&self, decoded: Tensor) -> Tensor {
        if self.cfg.reconstruction.in_symlog_space() {
            symexp(&decoded)
        } else {
            decoded
        }
    }

    /// [`WorldModel::decode_sequence`] in the layout the decoder leaves
    /// (channels-last for pixels, like the preprocessed targets).
    fn decode_sequence_in_place(&self, features: &Tensor) -> Tensor {
        let size = features.size();
        let flat = features.flatten(0, 1);
        let out = match &self.decoder {
            Decoder::Pixels(dec) => dec.forward_channels_last(&flat),
            Decoder::Proprio(dec) => dec.forward(&flat),
        };
        out.unflatten(0, [size[0], size[1]])
    }

    /// The posterior rollout over observations (uint8 or normalised pixels,
    /// or float states) `[B, L, ..]` and actions `[B, L, A]`, from the zero
    /// state, without gradients; every tensor of the result is batch-major
    /// `[B, L, ..]`. A sampling step: it reseeds libtorch from its own counter.
    pub fn observe(&mut self, obs: &Tensor, actions: &Tensor) -> Result<Observed> {
        let (batch, _) = self.check_sequence(obs, actions)?;
        let x = self.preprocess(obs)?;
        let actions = actions.to_device(self.device).to_kind(Kind::Float);
        self.counters.seed_next("wm_observe");
        Ok(tch::no_grad(|| {
            self.observe_preprocessed(&x, &actions, batch)
        }))
    }

    /// The zero latent state of `n` environments (before the first step).
    pub fn init_state(&self, n: i64) -> Result<Latent> {
        ensure!(
            n >= 1,
            "world model: init_state needs at least one state, got {n}"
        );
        let opts = (Kind::Float, self.device);
        Ok(Latent {
            belief: Tensor::zeros([n, self.cfg.belief], opts),
            stoch: Tensor::zeros([n, self.cfg.stoch], opts),
        })
    }

    /// One posterior step for acting (no gradients): from `state` `[n, ..]`,
    /// the action taken `prev_action` `[n, A]` and the observation it led to,
    /// `obs` `[n, ..]` (uint8 or normalised pixels, or float states), gives
    /// `h' = GRU(h, [s, a])` and `s' ~ q(s'|h', o)`. Reseeds libtorch from
    /// its own counter.
    pub fn filter(&mut self, state: &Latent, prev_action: &Tensor, obs: &Tensor) -> Result<Latent> {
        self.check_latent(state)?;
        let n = state.batch_size();
        ensure!(
            state.belief.dim() == 2 && state.stoch.dim() == 2,
            "world model filter: the latent state must be [n, ..], got {:?} and {:?}",
            state.belief.size(),
            state.stoch.size()
        );
        ensure!(
            prev_action.size() == [n, self.cfg.action_dim],
            "world model filter: prev_action must be [{n}, {}], got {:?}",
            self.cfg.action_dim,
            prev_action.size()
        );
        ensure!(
            prev_action.is_floating_point(),
            "world model filter: prev_action must be floats"
        );
        ensure!(
            obs.dim() >= 1 && obs.size()[0] == n,
            "world model filter: obs must have {n} rows (one per state), got {:?}",
            obs.size()
        );
        let x = self
            .preprocess(&obs.unsqueeze(0))
            .context("world model filter")?
            .squeeze_dim(0);
        let action = prev_action.to_device(self.device).to_kind(Kind::Float);
        self.counters.seed_next("wm_filter");
        Ok(tch::no_grad(|| {
            let embed = match &self.encoder {
                Encoder::Pixels(enc) => enc.forward(&x),
                Encoder::Proprio(enc) => enc.forward(&x),
            };
            let (belief, stoch, _) =
                self.rssm
                    .obs_step(&state.belief, &state.stoch, &action, &embed);
            Latent { belief, stoch }
        }))
    }

    /// The decoder's mean observation for latent states `[n, ..]` (no
    /// gradients): pixels `[n, 3, 64, 64]` in the normalised `x / 255 - 0.5`
    /// space, or state vectors `[n, dim]`.
    pub fn decode(&self, state: &Latent) -> Result<Tensor> {
        self.check_latent(state)?;
        let features = state.features().to_device(self.device).to_kind(Kind::Float);
        ensure!(
            features.dim() == 2,
            "world model decode: the latent state must be [n, ..], got {:?}",
            features.size()
        );
        Ok(tch::no_grad(|| {
            self.to_observation_space(match &self.decoder {
                Decoder::Pixels(dec) => dec.forward(&features),
                Decoder::Proprio(dec) => dec.forward(&features),
            })
        }))
    }

    /// Encodes `x` `[B, L, ..]` and runs the posterior over it under
    /// `actions` `[B, L, A]`. The RSSM's scan over time is the one
    /// time-major place: it takes `[L, B, ..]` views, and its outputs come
    /// back here, the one place, as batch-major `[B, L, ..]` views.
    fn observe_preprocessed(&self, x: &Tensor, actions: &Tensor, batch: i64) -> Observed {
        let embed = profile::time("wm/encode", || self.embed(x));
        let opts = (Kind::Float, self.device);
        let h0 = Tensor::zeros([batch, self.cfg.belief], opts);
        let s0 = Tensor::zeros([batch, self.cfg.stoch], opts);
        profile::time("wm/rssm observe", || {
            self.rssm
                .observe(&embed.transpose(0, 1), &actions.transpose(0, 1), &h0, &s0)
                .batch_major()
        })
    }

    /// The reward head's Normal on features `[.., F]`: mean and std `[..]`,
    /// the std learned above the floor `reward_min_std` (see its doc for why).
    pub fn reward_dist(&self, features: &Tensor) -> (Tensor, Tensor) {
        let out = self.reward_head.forward(features);
        let parts = out.chunk(2, -1);
        (
            parts[0].squeeze_dim(-1),
            parts[1].squeeze_dim(-1).softplus() + self.cfg.reward_min_std,
        )
    }

    /// The mean reward predicted from features `[.., F]`.
    pub fn reward_mean(&self, features: &Tensor) -> Tensor {
        self.reward_dist(features).0
    }

    /// One prior step from `(h, s)` under `action`, sampled by
    /// reparameterisation: returns `(h', s', prior mean, prior std)`.
    pub fn img_step(
        &self,
        h: &Tensor,
        s: &Tensor,
        action: &Tensor,
    ) -> (Tensor, Tensor, Tensor, Tensor) {
        let (h, s, NormalStats { mean, std }) = self.rssm.img_step(h, s, action);
        (h, s, mean, std)
    }

    /// Prior rollout of `horizon` steps from `start` under `policy`, which
    /// maps features `[B, F]` to actions `[B, A]`. Returns the `horizon`
    /// imagined states after `start` and the actions taken, stacked `[H, B, ..]`.
    pub fn imagine(
        &self,
        start: &Latent,
        horizon: i64,
        mut policy: impl FnMut(&Tensor) -> Result<Tensor>,
    ) -> Result<(Latent, Tensor)> {
        let (mut h, mut s) = (start.belief.shallow_clone(), start.stoch.shallow_clone());
        let (mut hs, mut ss, mut acts) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..horizon {
            let features = Tensor::cat(&[&h, &s], -1);
            let a = policy(&features).with_context(|| format!("policy at imagination step {k}"))?;
            ensure!(
                a.size() == [h.size()[0], self.cfg.action_dim],
                "policy returned actions {:?}, expected [{}, {}]",
                a.size(),
                h.size()[0],
                self.cfg.action_dim
            );
            (h, s, _) = self.rssm.img_step(&h, &s, &a);
            hs.push(h.shallow_clone());
            ss.push(s.shallow_clone());
            acts.push(a);
        }
        ensure!(
            horizon > 0,
            "imagination horizon must be positive, got {horizon}"
        );
        Ok((
            Latent {
                belief: Tensor::stack(&hs, 0),
                stoch: Tensor::stack(&ss, 0),
            },
            Tensor::stack(&acts, 0),
        ))
    }

    /// Open-loop prediction, the usual check of what imagination sees: the
    /// posterior over the first `context` steps of `batch`, then prior steps
    /// under the batch's own actions for the rest. Returns the predicted
    /// reward means `[B, L - context]` and decoded observations `[B, L -
    /// context, ..]` (normalised space for pixels), beside the batch's rewards
    /// and preprocessed observations for those steps. No gradients; reseeds
    /// libtorch from its own counter.
    pub fn open_loop(&mut self, batch: &Batch, context: i64) -> Result<OpenLoop> {
        let (size, steps) = self.check_sequence(&batch.obs, &batch.action)?;
        ensure!(
            context >= 1 && context < steps,
            "world model open_loop: context must be in 1..{steps} (the sequence length), got {context}"
        );
        let x = self.preprocess(&batch.obs)?;
        let actions = batch.action.to_device(self.device).to_kind(Kind::Float);
        self.counters.seed_next("wm_observe");
        Ok(tch::no_grad(|| {
            let obs = self.observe_preprocessed(
                &x.narrow(1, 0, context),
                &actions.narrow(1, 0, context),
                size,
            );
            let (mut h, mut s) = (
                obs.beliefs.select(1, context - 1),
                obs.stochs.select(1, context - 1),
            );
            let mut features = Vec::new();
            for t in context..steps {
                (h, s, _) = self.rssm.img_step(&h, &s, &actions.select(1, t));
                features.push(Tensor::cat(&[&h, &s], -1));
            }
            let features = Tensor::stack(&features, 1);
            OpenLoop {
                reward_pred: self.reward_mean(&features),
                reward: batch
                    .reward
                    .to_device(self.device)
                    .to_kind(Kind::Float)
                    .narrow(1, context, steps - context),
                obs_pred: self.decode_sequence(&features),
                obs: self.to_observation_space(x.narrow(1, context, steps - context).contiguous()),
            }
        }))
    }

    fn losses(&self, batch: &Batch) -> Result<(Losses, Observed)> {
        let (size, steps) = self.check_sequence(&batch.obs, &batch.action)?;
        ensure!(
            batch.reward.size() == [size, steps],
            "rewards must be [B, L] = [{size}, {steps}], got {:?}",
            batch.reward.size()
        );
        let x = profile::time("wm/preprocess", || self.preprocess(&batch.obs))?;
        let actions = batch.action.to_device(self.device).to_kind(Kind::Float);
        let obs = self.observe_preprocessed(&x, &actions, size);
        // The heads read [B, L, F], the batch's layout.
        let features = Tensor::cat(&[&obs.beliefs, &obs.stochs], -1);
        let per_step = 1.0 / (steps * size) as f64;
        // Decoder: on pixels the Normal of std `obs_std` (1), the exact
        // log-likelihood as the base code and Dreamer; on state vectors by default
        // DreamerV3's symlog error. Summed over the observation, mean over steps (eq. 16).
        let decoded = profile::time("wm/decode", || self.decode_sequence_in_place(&features));
        let recon = reconstruction_log_lik(&self.cfg, &decoded, &x, per_step);
        // Reward head: Normal log-likelihood of the targets plus N(0, kappa^2) noise.
        let rewards = batch.reward.to_device(self.device).to_kind(Kind::Float);
        let targets = if self.cfg.kappa > 0.0 {
            &rewards + rewards.randn_like() * self.cfg.kappa
        } else {
            rewards
        };
        let (r_mean, r_std) = profile::time("wm/reward head", || self.reward_dist(&features));
        let reward = dist::normal_log_prob(&targets, &r_mean, &r_std).mean(Kind::Float);
        // KL(q || p) summed over the state, mean over steps, then clamped at the free nats.
        let kl = dist::normal_kl(
            &obs.posterior.mean,
            &obs.posterior.std,
            &obs.prior.mean,
            &obs.prior.std,
        )
        .sum_dim_intlist(-1, false, Kind::Float)
        .mean(Kind::Float);
        let kl_clamped = kl.clamp_min(self.cfg.free_nats);
        let total = -(&recon + &reward) + &kl_clamped;
        Ok((
            Losses {
                recon,
                reward,
                kl,
                kl_clamped,
                total,
            },
            obs,
        ))
    }

    fn stats(losses: &Losses, grad_norm: f64) -> TrainStats {
        let v = |t: &Tensor| t.double_value(&[]);
        TrainStats {
            recon_log_lik: v(&losses.recon),
            reward_log_lik: v(&losses.reward),
            kl: v(&losses.kl),
            kl_clamped: v(&losses.kl_clamped),
            loss: v(&losses.total),
            grad_norm,
        }
    }

    /// One Adam update on `batch`. Returns every loss term and the posterior
    /// states (detached) for behavior learning.
    pub fn train_step(&mut self, batch: &Batch) -> Result<TrainOutput> {
        let precision = self.cfg.precision;
        let out = crate::nn::precision::with(precision, || self.train_step_in_precision(batch));
        crate::nn::memory::release_free_heap();
        out
    }

    /// [`WorldModel::train_step`] with the matmuls' precision set.
    fn train_step_in_precision(&mut self, batch: &Batch) -> Result<TrainOutput> {
        self.counters.seed_next("wm_train");
        let (losses, obs) = self.losses(batch)?;
        let grad_norm = self
            .opt
            .backward_step_as(&losses.total, ["wm/backward", "wm/adam"]);
        // Batch-major rows (window b, step t at b * L + t), as `observe` gives them.
        let posterior = Latent {
            belief: obs.beliefs.detach().flatten(0, 1),
            stoch: obs.stochs.detach().flatten(0, 1),
        };
        Ok(TrainOutput {
            stats: Self::stats(&losses, grad_norm),
            posterior,
        })
    }

    /// The loss terms on `batch` without an update (no gradients). It
    /// reseeds libtorch from the seed and the update count, so the same
    /// model scores the same batch identically.
    pub fn evaluate(&self, batch: &Batch) -> Result<TrainStats> {
        crate::nn::seeding::seed_step(self.counters.seed, "wm_evaluate", self.updates() as u64);
        tch::no_grad(|| Ok(Self::stats(&self.losses(batch)?.0, 0.0)))
    }

    /// Turns `requires_grad` off for every parameter while the guard lives,
    /// so gradients flow through the model into its inputs (the actions) but
    /// never into its parameters.
    pub fn freeze(&self) -> FrozenParameters {
        FrozenParameters::new(self.vs.trainable_variables())
    }

    /// Writes the parameters and the optimiser state (step, moments) to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut tensors = checkpoint::var_store_tensors(&self.vs, "model.");
        tensors.extend(self.opt.state_tensors("opt"));
        tensors.extend(self.counters.state_tensors("counter"));
        checkpoint::save_tensors(path, CHECKPOINT_KIND, &tensors)
    }

    /// Restores parameters and optimiser state from `path`. The file must
    /// match this model's sizes; on error the model is left unchanged.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        let tensors = checkpoint::load_tensors(path, CHECKPOINT_KIND, self.device)?;
        let ctx = || format!("loading world model from {}", path.display());
        // Every part is validated before any is written: a failed load
        // leaves the model as it was.
        let mut counters = self.counters.clone();
        counters.load_state(&tensors, "counter").with_context(ctx)?;
        checkpoint::check_var_store(&self.vs, &tensors, "model.").with_context(ctx)?;
        let opt = self.opt.stage_state(&tensors, "opt").with_context(ctx)?;
        checkpoint::copy_into_var_store(&self.vs, &tensors, "model.").with_context(ctx)?;
        self.opt.apply_state(opt);
        self.counters = counters;
        Ok(())
    }

    /// Checks a latent state's widths.
    pub fn check_latent(&self, latent: &Latent) -> Result<()> {
        let (h, s) = (latent.belief.size(), latent.stoch.size());
        if h.last() != Some(&self.cfg.belief) || s.last() != Some(&self.cfg.stoch) {
            bail!(
                "latent state must have belief width {} and stoch width {}, got {h:?} and {s:?}",
                self.cfg.belief,
                self.cfg.stoch
            );
        }
        Ok(())
    }
}

impl LatentDynamics for WorldModel {
    fn belief_size(&self) -> i64 {
        self.cfg.belief
    }
    fn stoch_size(&self) -> i64 {
        self.cfg.stoch
    }
    fn action_size(&self) -> i64 {
        self.cfg.action_dim
    }
    fn img_step(&self, state: &Latent, action: &Tensor) -> Latent {
        let (belief, stoch, _) = self.rssm.img_step(&state.belief, &state.stoch, action);
        Latent { belief, stoch }
    }
    fn reward(&self, features: &Tensor) -> (Tensor, Tensor) {
        self.reward_dist(features)
    }
    fn parameters(&self) -> Vec<Tensor> {
        self.vs.trainable_variables()
    }
    fn device(&self) -> Device {
        self.device
    }
}

/// The reconstruction term of eq. 16, per step (`per_step` = 1 / (B L)),
/// summed over the observation: `decoded` is the decoder's output and `x`
/// the preprocessed observation, in one layout.
/// - `normal_log_lik`: `sum log N(x; mu, sigma)` with sigma = `obs_std`,
///   `-0.5 SSE / sigma^2 - (0.5 ln 2 pi + ln sigma) D` (the base code, Dreamer);
/// - `squared_error`: `-SSE / sigma^2`, twice the first without its constant;
/// - `symlog_mse`: `-sum (mu - symlog(x))^2` (DreamerV3; `x` arrives as
///   `symlog(x)` from `preprocess`);
/// - `symlog_normal_log_lik`: the first with `symlog(x)` for `x`.
fn reconstruction_log_lik(
    cfg: &WorldModelConfig,
    decoded: &Tensor,
    x: &Tensor,
    per_step: f64,
) -> Tensor {
    let variance = cfg.obs_std * cfg.obs_std;
    match cfg.reconstruction {
        ReconstructionLoss::SquaredError => {
            -(decoded.mse_loss(x, Reduction::Sum) * (per_step / variance))
        }
        // Under symlog_normal_log_lik `x` is symlog(observation), as below.
        ReconstructionLoss::NormalLogLik | ReconstructionLoss::SymlogNormalLogLik => {
            let squared = decoded.mse_loss(x, Reduction::Sum) * (per_step / variance);
            let dims = x.numel() as f64 * per_step;
            -(squared * 0.5) - (HALF_LOG_2PI + cfg.obs_std.ln()) * dims
        }
        // `x` is already symlog(observation): `preprocess` maps it.
        ReconstructionLoss::SymlogMse => -(decoded.mse_loss(x, Reduction::Sum) * per_step),
    }
}

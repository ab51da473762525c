//! The world model (Dreamer's RSSM, eq. 16) for scripts.
//!
//! ```rhai
//! let wm = world_model(#{obs: "pixels", action_dim: 6});      // paper sizes
//! let out = wm.train_step(rb.sample(50, 50));                 // every loss term
//! let starts = out.starts;                                    // posterior states (Latent)
//! let x = wm.init_state(1);
//! x = wm.filter(x, prev_action, step.obs);                    // acting
//! ```
//!
//! Batches are replay's own `Batch` (from `rb.sample`, or `batch(#{obs, action, reward})`):
//! `obs [B,L,..], action [B,L,A], reward [B,L], ..` (batch-major, the one layout
//! from replay to the model, passed through without a copy; `action[t]` is the
//! action that led to `obs[t]`); pixels are uint8 as replay gives them, or
//! floats already mapped to `x / 255 - 0.5`.

use super::args::{
    anyhow_err, err, precision_named, settings_beside, settings_map, take_deprecated, ApiResult,
};
use super::handles::{BatchHandle, LatentHandle, WorldModelHandle};
use super::tensor::{from_dynamic, Tensor};
use crate::behavior::Latent;
use crate::nn::MlpConfig;
use crate::world_model::{ObservationConfig, WorldModel, WorldModelConfig, WorldModelSettings};
use rhai::plugin::*;
use rhai::{Dynamic, Map};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

/// The keys of `world_model` that describe the environment and the run
/// rather than the model (the rest are [`WorldModelSettings`]'s): read by
/// serde like the model's, each struct's keys the other's "other keys".
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EnvironmentKeys {
    /// "pixels" (64x64 images) or "vector" (state vectors).
    obs: String,
    /// Width of a state vector (required for "vector").
    obs_dim: Option<i64>,
    /// Image width and height (64).
    size: i64,
    /// Width of the action (required).
    action_dim: Option<i64>,
    /// The model's seed; () is the run's.
    seed: Option<i64>,
    /// "fp32", "bf16" or "bf16_emulated".
    precision: String,
}

impl Default for EnvironmentKeys {
    fn default() -> Self {
        EnvironmentKeys {
            obs: "pixels".into(),
            obs_dim: None,
            size: 64,
            action_dim: None,
            seed: None,
            precision: "fp32".into(),
        }
    }
}

/// The world-model config of a script map (paper sizes by default).
pub fn config_from_map(map: &Map) -> ApiResult<(WorldModelConfig, u64)> {
    const WHAT: &str = "world_model";
    let mut map = map.clone();
    take_deprecated(&mut map, WHAT, "reward_noise", "kappa")?;
    let settings: WorldModelSettings = settings_beside(
        &map,
        WHAT,
        &WorldModelSettings::default(),
        &EnvironmentKeys::default(),
        &[],
    )?;
    let env: EnvironmentKeys = settings_beside(
        &map,
        WHAT,
        &EnvironmentKeys::default(),
        &WorldModelSettings::default(),
        &[],
    )?;
    if settings.layers == 0 {
        return Err(err("world_model: `layers` must be at least 1"));
    }
    let observation = match env.obs.as_str() {
        "pixels" => {
            if env.obs_dim.is_some() || settings.embed.is_some() {
                return Err(err(
                    "world_model: `obs_dim` and `embed` are for obs: \"vector\"; pixels are [3, 64, 64]",
                ));
            }
            ObservationConfig::Pixels {
                size: env.size,
                depth: settings.cnn_depth, // `settings.config` sets it again
            }
        }
        "vector" | "proprio" => ObservationConfig::Proprio {
            dim: env
                .obs_dim
                .ok_or_else(|| err("world_model: `obs_dim` is required for obs: \"vector\""))?,
            embed: 0, // `settings.config` fills in `embed`
            mlp: MlpConfig::default(),
        },
        other => {
            return Err(err(format!(
                "world_model: `obs` must be \"pixels\" or \"vector\", got \"{other}\""
            )))
        }
    };
    let action_dim = env
        .action_dim
        .ok_or_else(|| err("world_model: `action_dim` is required"))?;
    let mut cfg = settings.config(observation, action_dim);
    cfg.precision = precision_named(WHAT, &env.precision)?;
    let seed = env.seed.unwrap_or(crate::device::seed() as i64) as u64;
    let mut widths = vec![
        ("action_dim", cfg.action_dim),
        ("stoch", cfg.stoch),
        ("belief", cfg.belief),
        ("hidden", cfg.hidden),
        ("units", cfg.reward_mlp.units),
    ];
    if let ObservationConfig::Proprio { dim, embed, .. } = &cfg.observation {
        widths.extend([("obs_dim", *dim), ("embed", *embed)]);
    }
    crate::script::sizes::check_network("world_model", &widths, cfg.reward_mlp.layers as i64)?;
    cfg.validate().map_err(anyhow_err)?;
    Ok((cfg, seed))
}

/// Accepts a single row (`[A]`, one obs) for a one-state latent by adding the batch dimension.
fn rows(t: tch::Tensor, rank: usize) -> tch::Tensor {
    if t.dim() == rank {
        t.unsqueeze(0)
    } else {
        t
    }
}

/// The world-model loss terms of one batch as a script map (eq. 16's
/// reconstruction, reward and KL parts, and their total).
fn loss_terms(s: &crate::world_model::TrainStats) -> Map {
    let mut map = Map::new();
    for (k, v) in [
        ("loss", s.loss),
        ("recon_log_lik", s.recon_log_lik),
        ("reward_log_lik", s.reward_log_lik),
        ("kl", s.kl),
        ("kl_clamped", s.kl_clamped),
    ] {
        map.insert(k.into(), Dynamic::from_float(v));
    }
    map
}

#[export_module]
pub mod world_model_module {
    use super::*;
    use rhai::{FLOAT, INT};

    /// The world model's hyperparameters with their defaults (the paper's sizes): the keys
    /// `world_model` takes besides the environment's, as `train::defaults().wm` uses them.
    #[rhai_fn(return_raw)]
    pub fn world_model_defaults() -> ApiResult<Map> {
        settings_map(&WorldModelSettings::default())
    }
    /// The decoder's sigma `world_model()` takes when `obs_std` is left open (`()`): 1 on
    /// pixels (the base code's, Dreamer's), 0.1 on state vectors (DESIGN.md, decision 6).
    pub fn default_obs_std(pixels: bool) -> f64 {
        crate::world_model::config::default_obs_std(pixels)
    }
    /// How `world_model()` scores the reconstruction when `reconstruction` is left open
    /// (`()`): "normal_log_lik" on pixels (the base code's, Dreamer's), "symlog_mse" on state
    /// vectors (DreamerV3's; DESIGN.md, decision 6).
    #[rhai_fn(return_raw)]
    pub fn default_reconstruction(pixels: bool) -> ApiResult<Dynamic> {
        let loss = crate::world_model::config::default_reconstruction(pixels);
        rhai::serde::to_dynamic(loss)
    }
    /// A world model (Dreamer's RSSM, eq. 16) with the paper's sizes unless given.
    /// Environment keys: `obs` ("pixels" for 64x64 images with the conv encoder / deconv
    /// decoder, or "vector" with MLPs; then `obs_dim` is required), `action_dim` (required),
    /// `seed` (default: the run's seed), `precision` ("fp32", or "bf16" for the update's matmuls
    /// and convolutions with fp32 weights; fp32 with a warning where the hardware has no bf16
    /// units; "bf16_emulated" runs bf16 anyway, slowly, to check its numerics). Every other key is a hyperparameter of
    /// `world_model_defaults()`, whose values are the defaults (listed under "Option maps"):
    /// `stoch`, `belief`, `hidden`, `units` and `layers` (reward head and vector codecs, ELU),
    /// `embed` (a state vector's embedding; () is `units`), `min_std`, `reward_min_std` (the
    /// floor of the reward head's learned std), `free_nats`, `kappa` (the std of
    /// the Normal noise added to the reward targets, App. B.1; `train::config` sets Table 2's
    /// value for the task, see `task_kappa`; `reward_noise` is its deprecated spelling), `lr`, `eps`, `clip` (0
    /// disables), `reconstruction` (() takes `default_reconstruction(pixels)`: "normal_log_lik" on
    /// pixels, "symlog_mse" on state vectors; "normal_log_lik", the Normal log-likelihood with
    /// sigma `obs_std`, as the base code and Dreamer; "squared_error", `-sum (x - mu)^2 / sigma^2`, twice it; or
    /// "symlog_mse", DreamerV3's `-sum (mu - symlog x)^2`, whose decoded values are mapped
    /// back with symexp; or "symlog_normal_log_lik", the Normal log-likelihood of `symlog x`
    /// with sigma `obs_std`), `obs_std` (the decoder Normal's sigma; () takes
    /// `default_obs_std(pixels)`: 1 on pixels, 0.1 on state vectors, where a raw-value Normal's
    /// term, which scales as 1/sigma^2, must outweigh the KL), `cnn_depth` (the pixel encoder's and
    /// decoder's convolution depth d: channels d, 2d, 4d, 8d, embedding 32d; 32, the paper's). Every
    /// sampling step reseeds from (seed, step counter), so runs are reproducible.
    #[rhai_fn(return_raw)]
    pub fn world_model(cfg: Map) -> ApiResult<WorldModelHandle> {
        let (cfg, seed) = config_from_map(&cfg)?;
        let model = WorldModel::new_seeded(cfg, crate::device::default_device(), seed)
            .map_err(anyhow_err)?;
        Ok(WorldModelHandle {
            model: Rc::new(RefCell::new(model)),
            last_posterior: Rc::new(RefCell::new(None)),
        })
    }
    /// One Adam update on a replay Batch (`rb.sample(b, l)`, or `batch(#{obs, action, reward})`).
    /// Returns every loss term: `loss` (= -(recon_log_lik + reward_log_lik) + kl_clamped),
    /// `recon_log_lik` (per step, summed over the observation), `reward_log_lik`, `kl`
    /// (KL(posterior || prior) per step), `kl_clamped` (after free nats), `grad_norm` (before
    /// clipping), `updates`, and `starts`: the detached posterior states of every step (a
    /// Latent of B*L rows), the start states of behavior learning.
    #[rhai_fn(return_raw)]
    pub fn train_step(wm: &mut WorldModelHandle, batch: BatchHandle) -> ApiResult<Map> {
        let batch = &batch.0;
        let (out, updates) = {
            let mut model = wm.borrow_mut()?;
            let out = model.train_step(batch).map_err(anyhow_err)?;
            (out, model.updates())
        };
        let mut map = loss_terms(&out.stats);
        map.insert("grad_norm".into(), Dynamic::from_float(out.stats.grad_norm));
        map.insert("updates".into(), Dynamic::from_int(updates));
        map.insert(
            "starts".into(),
            Dynamic::from(LatentHandle(out.posterior.clone())),
        );
        *wm.last_posterior.borrow_mut() = Some(out.posterior);
        Ok(map)
    }
    /// The loss terms of `train_step` on a batch without an update (no gradients, no `starts`).
    #[rhai_fn(return_raw)]
    pub fn evaluate(wm: &mut WorldModelHandle, batch: BatchHandle) -> ApiResult<Map> {
        let batch = &batch.0;
        let s = wm.borrow()?.evaluate(batch).map_err(anyhow_err)?;
        Ok(loss_terms(&s))
    }
    /// The posterior states (a Latent) of the latest `train_step`, or `()` before the first.
    #[rhai_fn(pure)]
    pub fn last_posterior(wm: &mut WorldModelHandle) -> Dynamic {
        match &*wm.last_posterior.borrow() {
            Some(l) => Dynamic::from(LatentHandle(l.clone())),
            None => Dynamic::UNIT,
        }
    }
    /// The posterior rollout over a replay batch, without gradients: `#{states}` (a Latent of
    /// B*L rows, batch-major), and Tensors `belief` [B,L,belief], `stoch` [B,L,stoch],
    /// `post_mean`, `post_std`, `prior_mean`, `prior_std` [B,L,stoch].
    #[rhai_fn(return_raw)]
    pub fn observe(wm: &mut WorldModelHandle, batch: BatchHandle) -> ApiResult<Map> {
        let batch = &batch.0;
        let o = wm
            .borrow_mut()?
            .observe(&batch.obs, &batch.action)
            .map_err(anyhow_err)?;
        // The model returns them batch-major [B, L, ..]; scripts get contiguous copies.
        let out = |t: &tch::Tensor| Tensor(t.contiguous());
        let (belief, stoch) = (out(&o.beliefs), out(&o.stochs));
        let states = Latent {
            belief: belief.0.flatten(0, 1),
            stoch: stoch.0.flatten(0, 1),
        };
        let mut map = Map::new();
        map.insert("states".into(), Dynamic::from(LatentHandle(states)));
        map.insert("belief".into(), Dynamic::from(belief));
        map.insert("stoch".into(), Dynamic::from(stoch));
        map.insert("post_mean".into(), Dynamic::from(out(&o.posterior.mean)));
        map.insert("post_std".into(), Dynamic::from(out(&o.posterior.std)));
        map.insert("prior_mean".into(), Dynamic::from(out(&o.prior.mean)));
        map.insert("prior_std".into(), Dynamic::from(out(&o.prior.std)));
        Ok(map)
    }
    /// Open-loop prediction on a replay batch (what imagination sees): the posterior over the
    /// first `context` steps, then prior steps under the batch's own actions. Returns Tensors
    /// `reward_pred` and `reward` [B, L-context], `obs_pred` and `obs` [B, L-context, ..]
    /// (pixels in the normalised space `x / 255 - 0.5`), and floats `reward_mse` (mean squared
    /// reward error) and `obs_mse` (squared error summed over the observation, mean over steps),
    /// also per open-loop step `k` as the arrays `reward_mse_by_step` and `obs_mse_by_step`.
    #[rhai_fn(return_raw)]
    pub fn open_loop(
        wm: &mut WorldModelHandle,
        batch: BatchHandle,
        context: INT,
    ) -> ApiResult<Map> {
        let batch = &batch.0;
        let o = wm
            .borrow_mut()?
            .open_loop(batch, context)
            .map_err(anyhow_err)?;
        let reward_err = (&o.reward_pred - &o.reward).square(); // [B, K]
        let obs_err = (&o.obs_pred - &o.obs)
            .square()
            .flatten(2, -1)
            .sum_dim_intlist(-1, false, None); // [B, K]
        let by_step = |t: &tch::Tensor| -> rhai::Array {
            Vec::<f64>::try_from(t.mean_dim(0, false, tch::Kind::Double))
                .unwrap_or_default()
                .into_iter()
                .map(Dynamic::from_float)
                .collect()
        };
        let scalar = |t: &tch::Tensor| t.mean(tch::Kind::Double).double_value(&[]);
        let mut map = Map::new();
        map.insert(
            "reward_mse".into(),
            Dynamic::from_float(scalar(&reward_err)),
        );
        map.insert("obs_mse".into(), Dynamic::from_float(scalar(&obs_err)));
        map.insert(
            "reward_mse_by_step".into(),
            Dynamic::from_array(by_step(&reward_err)),
        );
        map.insert(
            "obs_mse_by_step".into(),
            Dynamic::from_array(by_step(&obs_err)),
        );
        map.insert("reward_pred".into(), Dynamic::from(Tensor(o.reward_pred)));
        map.insert("reward".into(), Dynamic::from(Tensor(o.reward)));
        map.insert("obs_pred".into(), Dynamic::from(Tensor(o.obs_pred)));
        map.insert("obs".into(), Dynamic::from(Tensor(o.obs)));
        Ok(map)
    }
    /// The zero latent state of `n` environments (before their first observation).
    #[rhai_fn(return_raw)]
    pub fn init_state(wm: &mut WorldModelHandle, n: INT) -> ApiResult<LatentHandle> {
        let belief = wm.borrow()?.config().belief;
        crate::script::sizes::check_shape("wm.init_state", &[n.max(0), belief])?;
        wm.borrow()?
            .init_state(n)
            .map(LatentHandle)
            .map_err(anyhow_err)
    }
    /// One posterior step for acting (no gradients): from `latent` (n rows), the action taken
    /// `prev_action` ([n, A] or [A] when n = 1; a Tensor or an array) and the observation it led
    /// to, `obs` ([n, ..] or one unbatched observation: uint8 pixels [3,64,64] or a float
    /// vector), gives the next latent state `h' = GRU(h, [s, a])`, `s' ~ q(s'|h', o)`.
    #[rhai_fn(return_raw)]
    pub fn filter(
        wm: &mut WorldModelHandle,
        latent: LatentHandle,
        prev_action: Dynamic,
        obs: Tensor,
    ) -> ApiResult<LatentHandle> {
        let action = rows(from_dynamic(&prev_action)?, 1).to_kind(tch::Kind::Float);
        let mut model = wm.borrow_mut()?;
        let rank = match &model.config().observation {
            ObservationConfig::Pixels { .. } => 3,
            ObservationConfig::Proprio { .. } => 1,
        };
        let obs = rows(obs.0, rank);
        model
            .filter(&latent.0, &action, &obs)
            .map(LatentHandle)
            .map_err(anyhow_err)
    }
    /// The decoder's mean observation for each latent state (for videos): pixels [n,3,64,64] in
    /// the normalised space `x / 255 - 0.5` (add 0.5, times 255 for pixel values), or vectors [n, dim].
    #[rhai_fn(return_raw)]
    pub fn decode(wm: &mut WorldModelHandle, latent: LatentHandle) -> ApiResult<Tensor> {
        wm.borrow()?
            .decode(&latent.0)
            .map(Tensor)
            .map_err(anyhow_err)
    }
    /// Writes the parameters, Adam's state and the step counters to `path`.
    #[rhai_fn(return_raw)]
    pub fn save(wm: &mut WorldModelHandle, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_write("wm.save", Path::new(path))?;
        let wm = wm.borrow()?;
        granted.with_write(|io| wm.save(io))
    }
    /// Restores what `save` wrote (same sizes required; on error the model is unchanged).
    #[rhai_fn(return_raw)]
    pub fn load(wm: &mut WorldModelHandle, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_read("wm.load", Path::new(path))?;
        let mut wm = wm.borrow_mut()?;
        granted.with_read(|io| wm.load(io))
    }
    /// Updates taken so far.
    #[rhai_fn(get = "updates", pure, return_raw)]
    pub fn updates(wm: &mut WorldModelHandle) -> ApiResult<INT> {
        Ok(wm.borrow()?.updates())
    }
    /// Width of the action vector.
    #[rhai_fn(get = "action_dim", pure, return_raw)]
    pub fn action_dim(wm: &mut WorldModelHandle) -> ApiResult<INT> {
        Ok(wm.borrow()?.config().action_dim)
    }
    /// Width of the latent features [h, s].
    #[rhai_fn(get = "feature_size", pure, return_raw)]
    pub fn feature_size(wm: &mut WorldModelHandle) -> ApiResult<INT> {
        Ok(wm.borrow()?.feature_size())
    }
    /// Number of scalar parameters.
    #[rhai_fn(get = "parameter_count", pure, return_raw)]
    pub fn parameter_count(wm: &mut WorldModelHandle) -> ApiResult<INT> {
        Ok(wm.borrow()?.parameter_count())
    }
    /// The number format of the update's matmuls and convolutions in effect: "fp32", or "bf16"
    /// (a requested "bf16" reads "fp32" where the hardware has no bf16 units).
    #[rhai_fn(get = "precision", pure, return_raw)]
    pub fn precision(wm: &mut WorldModelHandle) -> ApiResult<String> {
        Ok(wm.borrow()?.config().precision.name().to_string())
    }
    /// The std kappa of the noise added to the reward targets (App. B.1).
    #[rhai_fn(get = "kappa", pure, return_raw)]
    pub fn kappa(wm: &mut WorldModelHandle) -> ApiResult<FLOAT> {
        Ok(wm.borrow()?.config().kappa)
    }
    /// Sets the reward-noise std kappa (an ablation switch: 0 for dense tasks, 0.3 sparse).
    #[rhai_fn(set = "kappa", return_raw)]
    pub fn set_kappa(wm: &mut WorldModelHandle, kappa: FLOAT) -> ApiResult<()> {
        wm.borrow_mut()?.set_kappa(kappa).map_err(anyhow_err)
    }
    /// The world model's settings as a map (sizes, free nats, kappa, optimiser).
    #[rhai_fn(get = "config", pure, return_raw)]
    pub fn config(wm: &mut WorldModelHandle) -> ApiResult<Dynamic> {
        let cfg = wm.borrow()?.config().clone();
        rhai::serde::to_dynamic(&cfg)
    }

    /// The features [h, s] of every state, [n, belief + stoch].
    #[rhai_fn(get = "features", pure)]
    pub fn features(l: &mut LatentHandle) -> Tensor {
        Tensor(l.0.features())
    }
    /// The deterministic beliefs h, [n, belief].
    #[rhai_fn(get = "belief", pure)]
    pub fn belief(l: &mut LatentHandle) -> Tensor {
        Tensor(l.0.belief.shallow_clone())
    }
    /// The stochastic states s, [n, stoch].
    #[rhai_fn(get = "stoch", pure)]
    pub fn stoch(l: &mut LatentHandle) -> Tensor {
        Tensor(l.0.stoch.shallow_clone())
    }
    /// Number of states.
    #[rhai_fn(get = "len", pure)]
    pub fn len(l: &mut LatentHandle) -> INT {
        l.0.batch_size()
    }
    /// A latent state from a belief [n, belief] and a stochastic state [n, stoch].
    #[rhai_fn(return_raw)]
    pub fn latent(belief: Tensor, stoch: Tensor) -> ApiResult<LatentHandle> {
        if belief.0.dim() != 2 || stoch.0.dim() != 2 || belief.0.size()[0] != stoch.0.size()[0] {
            return Err(err(format!(
                "latent: belief and stoch must be [n, ..] with the same n, got {:?} and {:?}",
                belief.0.size(),
                stoch.0.size()
            )));
        }
        Ok(LatentHandle(Latent {
            belief: belief.0,
            stoch: stoch.0,
        }))
    }
    /// `Latent(n=.., belief=.., stoch=..)`.
    #[rhai_fn(name = "to_string", pure)]
    pub fn latent_to_string(l: &mut LatentHandle) -> String {
        format!(
            "Latent(n={}, belief={}, stoch={})",
            l.0.batch_size(),
            l.0.belief.size().last().copied().unwrap_or(0),
            l.0.stoch.size().last().copied().unwrap_or(0)
        )
    }
}

/// Registers `world_model(...)`, the `WorldModel` and `Latent` types.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<WorldModelHandle>();
    engine.build_type::<LatentHandle>();
    engine.register_global_module(rhai::exported_module!(world_model_module).into());
}

//! The behavior learners for scripts: the DRIVE agent (Algorithm 1) and the
//! Dreamer v1 control, behind one `Agent` type that the training loop calls
//! the same way for both.
//!
//! ```rhai
//! let ag = agent(wm, #{utility: utility("exp"), horizon: 15, n: 1});
//! let stats = ag.behavior_step(wm, out.starts);   // kl1, j_u, kl2, value_loss, ...
//! let a = ag.act(x, #{mode: "sample"});            // [n, A] in [-1, 1]
//! let dr = agent(wm, #{kind: "dreamer"});          // or dreamer_agent(wm, #{})
//! let t = dr.behavior_step(wm, out.starts);       // policy_loss, value_loss, lambda_return, ...
//! ```

use super::args::{
    anyhow_err, err, precision_named, settings_beside, settings_from_map, settings_keys,
    settings_map, ApiResult, Options,
};
use super::handles::{builtin, LatentHandle, UtilityHandle, WorldModelHandle};
use super::tensor::{from_dynamic, Tensor};
use crate::agent::{ActMode, Agent, AgentConfig, BehaviorAgent, DreamerAgent, DreamerConfig};
use rhai::plugin::*;
use rhai::{CustomType, Dynamic, Map, NativeCallContext};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;

/// A behavior learner on a world model, `kind` "drive" or "dreamer". DRIVE: Beta posterior
/// q_phi(a|O=1,x) and policy pi_theta(a|x), Normal value distribution p_psi(U|x,a), their Adams,
/// and the likelihood model of J_U (`agent(wm, cfg)`). Dreamer v1, the control: tanh-Normal
/// actor and value learned on λ-returns (`agent(wm, #{kind: "dreamer"})`, `dreamer_agent`).
/// Both take `act`, `behavior_step`, `imagine`, `save`, `load`, `parameters`, `horizon`, `gamma`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Agent")]
pub struct AgentHandle {
    /// The agent.
    #[rhai_type(skip)]
    pub agent: Rc<RefCell<BehaviorAgent>>,
    /// The likelihood model `p(O=1|U) ∝ u(U)` of J_U (unused by a Dreamer agent).
    #[rhai_type(skip)]
    pub utility: Rc<RefCell<UtilityHandle>>,
}

impl AgentHandle {
    fn borrow(&self) -> ApiResult<std::cell::Ref<'_, BehaviorAgent>> {
        self.agent
            .try_borrow()
            .map_err(|_| err("the agent is busy (used from inside its own behavior step)"))
    }

    fn borrow_mut(&self) -> ApiResult<std::cell::RefMut<'_, BehaviorAgent>> {
        self.agent
            .try_borrow_mut()
            .map_err(|_| err("the agent is busy (used from inside its own behavior step)"))
    }

    fn new(agent: BehaviorAgent, utility: UtilityHandle) -> Self {
        AgentHandle {
            agent: Rc::new(RefCell::new(agent)),
            utility: Rc::new(RefCell::new(utility)),
        }
    }

    /// Errors unless this is a DRIVE agent: `what` is DRIVE's.
    fn require_drive(&self, what: &str) -> ApiResult<()> {
        self.borrow()?.drive(what).map(|_| ()).map_err(anyhow_err)
    }
}

/// The keys of `agent` and `dreamer_agent` that bind an agent to its world
/// model and run rather than shape its behavior, read by serde beside the
/// behavior's settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct BindingKeys {
    /// The agent's seed; () is the run's.
    seed: Option<i64>,
    /// Must match the world model's feature width when given.
    feature_size: Option<i64>,
    /// Must match the world model's action width when given.
    action_size: Option<i64>,
    /// "fp32", "bf16" or "bf16_emulated" (as `world_model`'s).
    precision: String,
}

impl Default for BindingKeys {
    fn default() -> Self {
        BindingKeys {
            seed: None,
            feature_size: None,
            action_size: None,
            precision: "fp32".into(),
        }
    }
}

/// `agent`'s keys besides [`AgentConfig`]'s: the binding, the kind, and
/// kappa's deprecated place (the world model's). `utility`, a handle or a
/// closure that serde cannot carry, is the one key read by hand.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct DriveKeys {
    #[serde(flatten)]
    binding: BindingKeys,
    /// "drive" (or "dreamer", which hands the map to `dreamer_agent`).
    kind: String,
    /// Deprecated: the world model's reward-noise std.
    kappa: Option<f64>,
}

impl Default for DriveKeys {
    fn default() -> Self {
        DriveKeys {
            binding: BindingKeys::default(),
            kind: "drive".into(),
            kappa: None,
        }
    }
}

/// The key of `agent` outside every struct (see [`DriveKeys`]).
const UTILITY_KEY: &str = "utility";

/// The feature and action sizes of `wm`, checked against `feature_size` and
/// `action_size` when the options give them.
fn world_sizes(wm: &WorldModelHandle, b: &BindingKeys, what: &str) -> ApiResult<(i64, i64)> {
    let (features, actions) = {
        let model = wm.borrow()?;
        (model.feature_size(), model.config().action_dim)
    };
    if b.feature_size.is_some_and(|f| f != features) {
        return Err(err(format!(
            "{what}: feature_size must match the world model's {features}"
        )));
    }
    if b.action_size.is_some_and(|a| a != actions) {
        return Err(err(format!(
            "{what}: action_size must match the world model's {actions}"
        )));
    }
    Ok((features, actions))
}

/// A Dreamer v1 agent for `wm` from the keys of [`DreamerConfig`]; a DRIVE-only
/// key is an error saying so.
fn dreamer_from_map(wm: &WorldModelHandle, cfg: &Map) -> ApiResult<AgentHandle> {
    const WHAT: &str = "dreamer_agent";
    let dreamer_keys = settings_keys(&DreamerConfig::default())?;
    let binding_keys = settings_keys(&BindingKeys::default())?;
    let mut drive_keys = settings_keys(&AgentConfig::default())?;
    drive_keys.extend(settings_keys(&DriveKeys::default())?);
    drive_keys.push(UTILITY_KEY.into());
    for key in cfg.keys() {
        let key = key.as_str();
        let is = |keys: &[String]| keys.iter().any(|k| k == key);
        if is(&drive_keys) && !is(&dreamer_keys) && !is(&binding_keys) && key != "kind" {
            let mut takes = dreamer_keys.clone();
            takes.extend(binding_keys.iter().cloned());
            return Err(err(format!(
                "{WHAT}: `{key}` is a DRIVE setting; the Dreamer agent takes {}",
                takes.join(", ")
            )));
        }
    }
    check_layers(&Options::checked(cfg, WHAT))?;
    let defaults = (DreamerConfig::default(), BindingKeys::default());
    let mut dreamer = settings_beside(cfg, WHAT, &defaults.0, &defaults.1, &[])?;
    let binding = settings_beside(cfg, WHAT, &defaults.1, &defaults.0, &[])?;
    (dreamer.common.feature_size, dreamer.common.action_size) = world_sizes(wm, &binding, WHAT)?;
    dreamer.common.device = crate::device::default_device();
    dreamer.common.precision = precision_named(WHAT, &binding.precision)?;
    let seed = binding.seed.unwrap_or(crate::device::seed() as i64) as u64;
    let agent = DreamerAgent::new_seeded(dreamer, seed).map_err(anyhow_err)?;
    Ok(AgentHandle::new(
        BehaviorAgent::Dreamer(agent),
        UtilityHandle::Builtin(crate::behavior::utility::Utility::Exp),
    ))
}

/// `layers` must be at least 1 (checked before serde turns it into a usize).
fn check_layers(o: &Options) -> ApiResult<()> {
    match o.opt_int("layers") {
        Ok(Some(layers)) if layers < 1 => Err(err(format!(
            "{}: `layers` must be at least 1, got {layers}",
            o.what()
        ))),
        _ => Ok(()),
    }
}

fn utility_arg(value: &Dynamic) -> ApiResult<UtilityHandle> {
    if let Some(u) = value.clone().try_cast::<UtilityHandle>() {
        return Ok(u);
    }
    if let Ok(name) = value.clone().into_string() {
        return builtin(&name, &Map::new()).map(UtilityHandle::Builtin);
    }
    if let Some(f) = value.clone().try_cast::<rhai::FnPtr>() {
        let name = format!("script:{}", f.fn_name());
        return Ok(UtilityHandle::Script { f, name });
    }
    Err(err(format!(
        "agent: `utility` must be a Utility, a built-in name or a function, got {}",
        value.type_name()
    )))
}

fn stats_map(entries: &[(&'static str, f64)]) -> Map {
    entries
        .iter()
        .map(|(k, v)| ((*k).into(), Dynamic::from_float(*v)))
        .collect()
}

/// Checks the activations of imagining `horizon` (default the agent's H)
/// steps from `starts`, N trajectories each: `[H, N * rows, widest]`.
fn check_imagination(
    ag: &AgentHandle,
    op: &str,
    starts: &crate::behavior::Latent,
    horizon: Option<i64>,
) -> ApiResult<()> {
    let agent = ag.borrow()?;
    // (H, N, units, feature width) of either kind; Dreamer imagines one trajectory per start.
    let (cfg_h, cfg_n, units, features) = match &*agent {
        BehaviorAgent::Drive(d) => (
            d.cfg.common.horizon,
            d.cfg.trajectories,
            d.cfg.common.units,
            d.cfg.common.feature_size,
        ),
        BehaviorAgent::Dreamer(d) => (
            d.cfg.common.horizon,
            1,
            d.cfg.common.units,
            d.cfg.common.feature_size,
        ),
    };
    let (h, n) = match horizon {
        Some(h) => (h, 1),
        None => (cfg_h, cfg_n),
    };
    let rows = starts.belief.size().first().copied().unwrap_or(1);
    let widest = units.max(features);
    crate::script::sizes::check_elements(
        op,
        crate::script::sizes::numel(&[h.max(0), n.max(0), rows, widest]),
        &format!("imagining H={h} steps of N={n} trajectories from {rows} states ({widest} wide)"),
    )
    .map(|_| ())
}

/// The options of `ag.act(latent, opts)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ActOptions {
    /// "sample" (collection, the default) or "mean" (evaluation).
    mode: String,
    /// The std of Normal exploration noise added to a draw (0).
    noise: f64,
}

impl Default for ActOptions {
    fn default() -> Self {
        ActOptions {
            mode: "sample".into(),
            noise: 0.0,
        }
    }
}

/// The options of `ag.imagine(wm, starts, horizon, opts)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ImagineOptions {
    /// "mean" (the default) or "sample": how each imagined action is chosen.
    mode: String,
}

impl Default for ImagineOptions {
    fn default() -> Self {
        ImagineOptions {
            mode: "mean".into(),
        }
    }
}

fn features_of(x: &Dynamic, what: &str) -> ApiResult<tch::Tensor> {
    if let Some(l) = x.clone().try_cast::<LatentHandle>() {
        return Ok(l.0.features());
    }
    if let Some(t) = x.clone().try_cast::<Tensor>() {
        return Ok(t.0);
    }
    Err(err(format!(
        "{what}: expected a Latent (or a Tensor of features), got {}",
        x.type_name()
    )))
}

#[export_module]
pub mod agent_module {
    use super::*;
    use rhai::{FLOAT, INT};

    /// An agent for the world model `wm` (feature and action sizes come from it): DRIVE, or with
    /// `kind: "dreamer"` the Dreamer v1 control (the keys of `dreamer_agent`). DRIVE's keys are
    /// `agent_defaults()`'s, whose values are the defaults (the paper's; listed under "Option maps"
    /// below): `horizon` H, `n` trajectories per start N, `gamma`, `branching` (false: the
    /// posterior = policy ablation, first action from pi_theta and KL1 = 0), `regularizer`
    /// (false: KL2 = 0), `layers` x `units` of each head, `actor_lr`, `value_lr`, `actor_clip`,
    /// `value_clip`, `adam_eps`, `value_min_std`, `sample_rewards` (Algorithm 1: imagined rewards
    /// are drawn from the reward head's Normal; false: its mean), `value_loss` "closed_form"
    /// (eq. 13) or "sample". Besides them: `utility` (a Utility, a built-in name, or a function
    /// returning log u; default "exp"), `kappa` (deprecated, with a warning: the world
    /// model's reward-noise std, so this sets `wm.kappa`), `seed` (default: the run's seed),
    /// `precision` ("fp32" or "bf16", as `world_model`'s, for the behavior update).
    #[rhai_fn(return_raw)]
    pub fn agent(wm: WorldModelHandle, cfg: Map) -> ApiResult<AgentHandle> {
        let kind = match cfg.get("kind") {
            None => "drive".to_string(),
            Some(v) => v
                .clone()
                .into_string()
                .map_err(|t| err(format!("agent: `kind` must be a string, got {t}")))?,
        };
        match kind.as_str() {
            "drive" => {}
            "dreamer" => {
                let mut rest = cfg.clone();
                rest.remove("kind");
                return dreamer_from_map(&wm, &rest);
            }
            other => {
                return Err(err(format!(
                    "agent: unknown kind \"{other}\" (expected \"drive\" or \"dreamer\")"
                )))
            }
        }
        check_layers(&Options::checked(&cfg, "agent"))?;
        let defaults = (AgentConfig::default(), DriveKeys::default());
        let mut drive = settings_beside(&cfg, "agent", &defaults.0, &defaults.1, &[UTILITY_KEY])?;
        let keys = settings_beside(&cfg, "agent", &defaults.1, &defaults.0, &[UTILITY_KEY])?;
        (drive.common.feature_size, drive.common.action_size) =
            world_sizes(&wm, &keys.binding, "agent")?;
        drive.common.device = crate::device::default_device();
        drive.common.precision = precision_named("agent", &keys.binding.precision)?;
        let utility = match cfg.get(UTILITY_KEY) {
            Some(v) => utility_arg(v)?,
            None => UtilityHandle::Builtin(crate::behavior::utility::Utility::Exp),
        };
        if let Some(kappa) = keys.kappa {
            // The world model's setting, still reached from here for old scripts.
            tracing::warn!(
                "agent: `kappa` is the world model's setting (world_model(#{{kappa: ..}}) or `wm.kappa = ..`); giving it to agent() is deprecated"
            );
            wm.borrow_mut()?.set_kappa(kappa).map_err(anyhow_err)?;
        }
        let seed = keys.binding.seed.unwrap_or(crate::device::seed() as i64) as u64;
        crate::script::sizes::check_network(
            "agent",
            &[
                ("feature_size", drive.common.feature_size),
                ("action_size", drive.common.action_size),
                ("units", drive.common.units),
            ],
            drive.common.layers as i64,
        )?;
        let agent = Agent::new_seeded(drive, seed).map_err(anyhow_err)?;
        Ok(AgentHandle::new(BehaviorAgent::Drive(agent), utility))
    }
    /// DRIVE's behavior settings with their defaults (Table 2, App. B.1): the keys `agent`
    /// takes besides `kind`, `utility`, `kappa`, `seed` and the sizes, as
    /// `train::defaults().agent` uses them.
    #[rhai_fn(return_raw)]
    pub fn agent_defaults() -> ApiResult<Map> {
        settings_map(&AgentConfig::default())
    }
    /// `#{init_std, min_std}`: what the control's actor takes for those keys left open (`()`)
    /// under `actor_dist` ("tanh_normal": Dreamer v1's 5 and 1e-4; "trunc_normal": DreamerV2's
    /// 0 and 0.1). `train::config` writes them into the settings, so config.json shows them.
    #[rhai_fn(return_raw)]
    pub fn dreamer_actor_std(actor_dist: &str) -> ApiResult<Map> {
        let cfg: DreamerConfig = settings_from_map(
            &Map::from_iter([("actor_dist".into(), Dynamic::from(actor_dist.to_string()))]),
            "dreamer_actor_std",
            &DreamerConfig::default(),
            &[],
        )?;
        let mut out = Map::new();
        out.insert("init_std".into(), Dynamic::from_float(cfg.init_std()));
        out.insert("min_std".into(), Dynamic::from_float(cfg.min_std()));
        Ok(out)
    }
    /// The Dreamer v1 control's settings with their defaults (Dreamer's `define_config`, with
    /// DRIVE's network sizes): the keys `dreamer_agent` takes besides `seed` and the sizes.
    #[rhai_fn(return_raw)]
    pub fn dreamer_defaults() -> ApiResult<Map> {
        settings_map(&DreamerConfig::default())
    }
    /// A Dreamer v1 agent (Hafner et al. 2020), the control beside DRIVE on the same world model
    /// `wm`: a tanh-Normal actor (mean `mean_scale tanh(mu / mean_scale)`, std
    /// `softplus(raw + c) + min_std` starting at `init_std`, squashed by tanh) and a value,
    /// `layers` x `units` ELU MLPs, trained in imagination on the λ-return. With
    /// `actor_dist: "trunc_normal"` and `actor_entropy: 1e-4` the actor is DreamerV2's (a Normal
    /// truncated to [-1, 1], scale `2 sigmoid((raw + init_std) / 2) + min_std`, and an entropy
    /// bonus); `init_std` and `min_std` left at () take the distribution's own. Keys: those of
    /// `dreamer_defaults()` (Dreamer v1's values, the project's network sizes; `horizon` >= 2),
    /// `seed` (default: the run's seed) and `precision` (as `agent`'s). DRIVE's keys
    /// (`utility`, `n`, ...) are an error.
    /// Same as `agent(wm, #{kind: "dreamer", ...})`.
    #[rhai_fn(return_raw)]
    pub fn dreamer_agent(wm: WorldModelHandle, cfg: Map) -> ApiResult<AgentHandle> {
        dreamer_from_map(&wm, &cfg)
    }
    /// `"drive"` or `"dreamer"`: which behavior learner this agent is.
    #[rhai_fn(get = "kind", pure, return_raw)]
    pub fn kind(ag: &mut AgentHandle) -> ApiResult<String> {
        Ok(ag.borrow()?.kind().to_string())
    }
    /// One behavior update from the start states `starts` (a Latent, e.g.
    /// `wm.train_step(batch).starts`), returning its terms as a map.
    /// DRIVE (Algorithm 1): imagine H steps (N trajectories per start) through the
    /// frozen world model, first action from q_phi (pi_theta without branching), then update
    /// posterior and policy by eq. 14 and the value distribution by eq. 13. Gradients pass through
    /// the world model into the actions and never into its parameters. Returns `kl1` (J_KL1),
    /// `j_u` (J_U = E[log u(U_hat)]), `kl2` (J_KL2), `policy_loss` (eq. 14), `value_loss` (eq. 13),
    /// `policy_entropy`, `posterior_entropy`, `u_mean` and `u_std` (the moments of q(U|x,a),
    /// eq. 12), `actor_grad_norm`, `value_grad_norm`.
    /// Dreamer v1: imagine H steps with the actor, form the λ-returns (λ 0.95) of the imagined
    /// states s_{t+1..t+H-1} bootstrapped with v(s_{t+H}), step the actor on their discount-weighted
    /// mean through the frozen world model (eq. 7) and the value on 0.5 MSE to them (eq. 8).
    /// Returns `policy_loss`, `value_loss`, `policy_entropy`, `actor_grad_norm`, `value_grad_norm`
    /// (the names DRIVE shares), `lambda_return`, `value_mean` and `imagined_reward` (means).
    #[rhai_fn(return_raw)]
    pub fn behavior_step(
        context: NativeCallContext,
        ag: &mut AgentHandle,
        wm: WorldModelHandle,
        starts: LatentHandle,
    ) -> ApiResult<Map> {
        let utility = ag.utility.borrow().clone();
        let model = wm.borrow()?;
        model.check_latent(&starts.0).map_err(anyhow_err)?;
        check_imagination(ag, "agent.behavior_step", &starts.0, None)?;
        let mut agent = ag.borrow_mut()?;
        match &mut *agent {
            BehaviorAgent::Drive(drive) => {
                let bound = utility.bind(&context);
                let stats = drive
                    .behavior_step_with(&*model, &starts.0, &bound)
                    .map_err(anyhow_err)?;
                Ok(stats_map(&stats.entries()))
            }
            BehaviorAgent::Dreamer(dreamer) => {
                let stats = dreamer
                    .behavior_step(&*model, &starts.0)
                    .map_err(anyhow_err)?;
                Ok(stats_map(&stats.entries()))
            }
        }
    }
    /// A prior rollout ("dreaming") of `horizon` steps from latent states `starts` under the
    /// agent's policy (DRIVE's pi_theta, or the Dreamer actor), without gradients (the world
    /// model's `imagine`, for inspection):
    /// `#{states, actions, reward_mean, reward_std}` with `states` a Latent of H*n rows (step-major),
    /// `actions` [H, n, A] and the reward head's mean and std [H, n]. `#{mode: "mean"}` (default)
    /// takes the policy mean, `"sample"` draws.
    #[rhai_fn(return_raw)]
    pub fn imagine(
        ag: &mut AgentHandle,
        wm: WorldModelHandle,
        starts: LatentHandle,
        horizon: INT,
        opts: Map,
    ) -> ApiResult<Map> {
        let o: ImagineOptions =
            settings_from_map(&opts, "agent.imagine", &ImagineOptions::default(), &[])?;
        let mode = ActMode::parse(&o.mode).map_err(anyhow_err)?;
        let model = wm.borrow()?;
        model.check_latent(&starts.0).map_err(anyhow_err)?;
        check_imagination(ag, "agent.imagine", &starts.0, Some(horizon))?;
        let mut agent = ag.borrow_mut()?;
        let (states, actions) = tch::no_grad(|| {
            model.imagine(&starts.0, horizon, |features| {
                agent.act(features, mode, 0.0)
            })
        })
        .map_err(anyhow_err)?;
        let (h, n) = (states.belief.size()[0], states.belief.size()[1]);
        let flat = crate::behavior::Latent {
            belief: states.belief.reshape([h * n, -1]),
            stoch: states.stoch.reshape([h * n, -1]),
        };
        let (mean, std) = tch::no_grad(|| model.reward_dist(&flat.features()));
        let mut out = Map::new();
        out.insert(
            "reward_mean".into(),
            Dynamic::from(Tensor(mean.reshape([h, n]))),
        );
        out.insert(
            "reward_std".into(),
            Dynamic::from(Tensor(std.reshape([h, n]))),
        );
        out.insert("actions".into(), Dynamic::from(Tensor(actions)));
        out.insert("states".into(), Dynamic::from(LatentHandle(flat)));
        Ok(out)
    }
    /// `imagine(wm, starts, horizon, #{mode: "mean"})`.
    #[rhai_fn(name = "imagine", return_raw)]
    pub fn imagine_mean(
        ag: &mut AgentHandle,
        wm: WorldModelHandle,
        starts: LatentHandle,
        horizon: INT,
    ) -> ApiResult<Map> {
        imagine(ag, wm, starts, horizon, Map::new())
    }
    /// An action per latent state, [n, A] in [-1, 1], from the policy without gradients:
    /// `#{mode: "sample"}` draws (collection: DRIVE's paper adds no other noise), `"mean"` takes the
    /// mean (evaluation; DRIVE's Beta mean, the Dreamer actor's `tanh(mean)`). `noise: s` (mode
    /// "sample" only, default 0) adds Normal(0, s) exploration noise to the draw and clips to
    /// [-1, 1], as Dreamer v1 collects (s = 0.3); it is seeded with the draw, so reproducible.
    #[rhai_fn(return_raw)]
    pub fn act(ag: &mut AgentHandle, latent: Dynamic, opts: Map) -> ApiResult<Tensor> {
        let o: ActOptions = settings_from_map(&opts, "agent.act", &ActOptions::default(), &[])?;
        let mode = ActMode::parse(&o.mode).map_err(anyhow_err)?;
        let noise = o.noise;
        let features = features_of(&latent, "agent.act")?;
        ag.borrow_mut()?
            .act(&features, mode, noise)
            .map(Tensor)
            .map_err(anyhow_err)
    }
    /// `act(latent, #{mode: "sample"})`.
    #[rhai_fn(name = "act", return_raw)]
    pub fn act_sample(ag: &mut AgentHandle, latent: Dynamic) -> ApiResult<Tensor> {
        act(ag, latent, Map::new())
    }
    /// The value distribution p_psi(U|x,a) at latent states and actions ([n, A]):
    /// `#{mean, std}` Tensors [n] (no gradients). Feed it to `criterion` or `entropic_risk`.
    /// DRIVE only: a Dreamer agent has no return distribution (an error says so).
    #[rhai_fn(return_raw)]
    pub fn return_dist(ag: &mut AgentHandle, latent: Dynamic, action: Dynamic) -> ApiResult<Map> {
        let features = features_of(&latent, "agent.return_dist")?;
        let action = from_dynamic(&action)?.to_kind(tch::Kind::Float);
        let dist = ag
            .borrow()?
            .drive("agent.return_dist")
            .and_then(|drive| drive.return_dist(&features, &action))
            .map_err(anyhow_err)?;
        let mut map = Map::new();
        map.insert("mean".into(), Dynamic::from(Tensor(dist.mean)));
        map.insert("std".into(), Dynamic::from(Tensor(dist.std)));
        Ok(map)
    }
    /// Replaces the likelihood model of J_U (a Utility, a built-in name or a function). DRIVE only.
    #[rhai_fn(return_raw)]
    pub fn set_utility(ag: &mut AgentHandle, u: Dynamic) -> ApiResult<()> {
        ag.require_drive("agent.set_utility")?;
        let u = utility_arg(&u)?;
        *ag.utility
            .try_borrow_mut()
            .map_err(|_| err("the agent's utility is in use"))? = u;
        Ok(())
    }
    /// The likelihood model of J_U. DRIVE only.
    #[rhai_fn(get = "utility", pure, return_raw)]
    pub fn utility(ag: &mut AgentHandle) -> ApiResult<UtilityHandle> {
        ag.require_drive("agent.utility")?;
        Ok(ag.utility.borrow().clone())
    }
    /// The name of the likelihood model of J_U. DRIVE only.
    #[rhai_fn(get = "utility_name", pure, return_raw)]
    pub fn utility_name(ag: &mut AgentHandle) -> ApiResult<String> {
        ag.require_drive("agent.utility_name")?;
        Ok(ag.utility.borrow().name())
    }
    /// Writes the parameters (DRIVE: q_phi, pi_theta, p_psi; Dreamer: actor and value), both
    /// Adams' states and the step counters to `path`, tagged with the agent's kind.
    #[rhai_fn(return_raw)]
    pub fn save(ag: &mut AgentHandle, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_write("ag.save", Path::new(path))?;
        let ag = ag.borrow()?;
        granted.with_write(|io| ag.save(io))
    }
    /// Restores what `save` wrote (same kind and sizes required: a DRIVE file into a Dreamer agent,
    /// or the reverse, is an error naming both).
    #[rhai_fn(return_raw)]
    pub fn load(ag: &mut AgentHandle, path: &str) -> ApiResult<()> {
        let granted = crate::script::permissions::grant_read("ag.load", Path::new(path))?;
        let mut ag = ag.borrow_mut()?;
        granted.with_read(|io| ag.load(io))
    }
    /// Every parameter as a map from name (DRIVE: `policy.*`, `posterior.*`, `value.*`; Dreamer:
    /// `actor.*`, `value.*`) to a detached copy.
    #[rhai_fn(return_raw)]
    pub fn parameters(ag: &mut AgentHandle) -> ApiResult<Map> {
        Ok(ag
            .borrow()?
            .named_parameters()
            .into_iter()
            .map(|(k, t)| (k.into(), Dynamic::from(Tensor(t.detach().copy()))))
            .collect())
    }
    /// The number format of the behavior update's matmuls in effect: "fp32" or "bf16" (a
    /// requested "bf16" reads "fp32" where the hardware has no bf16 units).
    #[rhai_fn(get = "precision", pure, return_raw)]
    pub fn precision(ag: &mut AgentHandle) -> ApiResult<String> {
        let precision = match &*ag.borrow()? {
            BehaviorAgent::Drive(d) => d.cfg.common.precision,
            BehaviorAgent::Dreamer(d) => d.cfg.common.precision,
        };
        Ok(precision.name().to_string())
    }
    /// The imagination horizon H.
    #[rhai_fn(get = "horizon", pure, return_raw)]
    pub fn horizon(ag: &mut AgentHandle) -> ApiResult<INT> {
        Ok(ag.borrow()?.horizon())
    }
    /// Sets the horizon H (an ablation of Fig. 5b; DRIVE >= 1, Dreamer >= 2).
    #[rhai_fn(set = "horizon", return_raw)]
    pub fn set_horizon(ag: &mut AgentHandle, h: INT) -> ApiResult<()> {
        ag.borrow_mut()?.set_horizon(h).map_err(anyhow_err)
    }
    /// Trajectories per start state N. DRIVE only.
    #[rhai_fn(get = "n", pure, return_raw)]
    pub fn n(ag: &mut AgentHandle) -> ApiResult<INT> {
        let agent = ag.borrow()?;
        Ok(agent.drive("agent.n").map_err(anyhow_err)?.cfg.trajectories)
    }
    /// Sets N (>= 1; the ablation of Fig. 4b). DRIVE only.
    #[rhai_fn(set = "n", return_raw)]
    pub fn set_n(ag: &mut AgentHandle, n: INT) -> ApiResult<()> {
        let mut agent = ag.borrow_mut()?;
        let drive = agent.drive_mut("agent.n").map_err(anyhow_err)?;
        if n < 1 {
            return Err(err(format!("agent.n must be at least 1, got {n}")));
        }
        drive.cfg.trajectories = n;
        Ok(())
    }
    /// The discount gamma.
    #[rhai_fn(get = "gamma", pure, return_raw)]
    pub fn gamma(ag: &mut AgentHandle) -> ApiResult<FLOAT> {
        Ok(ag.borrow()?.gamma())
    }
    /// Whether the first action branches off through the posterior q_phi (false: posterior = policy,
    /// KL1 = 0). DRIVE only.
    #[rhai_fn(get = "branching", pure, return_raw)]
    pub fn branching(ag: &mut AgentHandle) -> ApiResult<bool> {
        let agent = ag.borrow()?;
        Ok(agent
            .drive("agent.branching")
            .map_err(anyhow_err)?
            .cfg
            .branching)
    }
    /// Switches branching on or off (the posterior = policy ablation of Fig. 4a). DRIVE only.
    #[rhai_fn(set = "branching", return_raw)]
    pub fn set_branching(ag: &mut AgentHandle, on: bool) -> ApiResult<()> {
        let mut agent = ag.borrow_mut()?;
        agent
            .drive_mut("agent.branching")
            .map_err(anyhow_err)?
            .cfg
            .branching = on;
        Ok(())
    }
    /// Whether the regularizer J_KL2 is in the loss. DRIVE only.
    #[rhai_fn(get = "regularizer", pure, return_raw)]
    pub fn regularizer(ag: &mut AgentHandle) -> ApiResult<bool> {
        let agent = ag.borrow()?;
        Ok(agent
            .drive("agent.regularizer")
            .map_err(anyhow_err)?
            .cfg
            .regularizer)
    }
    /// Switches the regularizer on or off (off: KL2 = 0, the ablation of Fig. 4a). DRIVE only.
    #[rhai_fn(set = "regularizer", return_raw)]
    pub fn set_regularizer(ag: &mut AgentHandle, on: bool) -> ApiResult<()> {
        let mut agent = ag.borrow_mut()?;
        agent
            .drive_mut("agent.regularizer")
            .map_err(anyhow_err)?
            .cfg
            .regularizer = on;
        Ok(())
    }
}

/// Registers `agent(...)`, `dreamer_agent(...)` and the `Agent` type.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<AgentHandle>();
    engine.register_global_module(rhai::exported_module!(agent_module).into());
}

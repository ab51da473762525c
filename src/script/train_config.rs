//! The training loop's settings (`stdlib/train.rhai`), typed: one serde
//! struct per part, each default written once, `--set` applied here.
//!
//! `train::config(overrides)` is [`resolve`]: the defaults, then the
//! script's map, then `--set`, then the values left open (`()`) resolved by
//! task and observation kind (kappa, the decoder's sigma, the Dreamer
//! actor's std), every part read through its struct so a wrong key or type
//! names itself. It returns the map the loop reads and a script may change;
//! the script values (a utility closure, a behavior closure, an
//! `after_phase` hook) travel in it untouched.

use crate::agent::{AgentConfig, DreamerConfig};
use crate::script::args::{err, settings_from_map, settings_map, take_deprecated, ApiResult};
use crate::script::context::RunContext;
use crate::world_model::config::WorldModelSettings;
use rhai::{Dynamic, Engine, FuncRegistration, Map, INT};
use serde::{Deserialize, Serialize};
use std::rc::Rc;

/// The loop's own settings: the task, the environment, the replay and the
/// schedule (the model's and the behavior's are [`WorldModelSettings`] and
/// [`AgentConfig`]/[`DreamerConfig`]). The environment's and the replay's
/// defaults are theirs (`env_defaults()`, `replay_defaults()`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopSettings {
    /// Any `tasks()` name.
    pub task: String,
    /// 64x64 camera images (true), else the state vector.
    pub pixels: bool,
    /// Image width and height (64).
    pub size: i64,
    /// A camera id; -1 takes the task's default camera.
    pub camera: i64,
    /// "exact": dm_control's pixels; "fast": no shadows or multisampling,
    /// about 10x faster on a CPU renderer (`drive bench render`).
    pub render: String,
    /// Control steps per agent step (2, Table 2).
    pub action_repeat: i64,
    /// The run's seed (`--seed`).
    pub seed: i64,
    /// Env steps to train for.
    pub steps: i64,
    /// Env steps per episode (1000, DMC's time limit).
    pub episode_steps: i64,
    /// Random env steps before the first update.
    pub prefill: i64,
    /// World-model-only updates after the prefill, before behavior learning.
    pub pretrain: i64,
    /// Env steps between training phases ...
    pub train_every: i64,
    /// ... of this many updates.
    pub train_steps: i64,
    /// B sequences ...
    pub batch: i64,
    /// ... of L steps per update.
    pub length: i64,
    /// Replay steps (FIFO, 1e6).
    pub capacity: i64,
    /// Keep replay pixels in files under the run folder.
    pub replay_disk: bool,
    /// Env steps between evaluations (0: never) ...
    pub eval_every: i64,
    /// ... of this many episodes with the policy mean.
    pub eval_episodes: i64,
    /// An eval GIF of pixels beside the reconstruction.
    pub video: bool,
    /// Frames of that GIF.
    pub video_frames: i64,
    /// Replay windows of the open-loop video and image error at each eval (pixels).
    pub openl_windows: i64,
    /// States of an eval episode whose return distribution is plotted.
    pub dist_states: i64,
    /// Env steps between checkpoints (0: only at the end and on interrupt).
    pub checkpoint_every: i64,
    /// No per-episode lines.
    pub quiet: bool,
    /// libtorch CPU threads (0: libtorch's default).
    pub threads: i64,
    /// "fp32"; "bf16": the updates' matmuls and convolutions in bfloat16
    /// (fp32 weights), fp32 with a warning without bf16 units;
    /// "bf16_emulated": bf16 on any CPU (slow).
    pub precision: String,
    /// The std of Normal exploration noise on the collected actions.
    /// `None`: the behavior's own, 0.3 for "dreamer" (v1's `expl_amount`),
    /// 0 for DRIVE (the paper adds none).
    pub expl_noise: Option<f64>,
}

impl Default for LoopSettings {
    /// The paper's configuration (Table 2) and schedule.
    fn default() -> Self {
        let env = crate::script::env_api::EnvSettings::default();
        LoopSettings {
            task: "walker-walk".into(),
            pixels: env.pixels,
            size: env.size,
            camera: env.camera,
            render: env.render,
            action_repeat: env.action_repeat,
            seed: 0,
            steps: 1_000_000,
            episode_steps: 1000,
            prefill: 5000,
            pretrain: 0,
            train_every: 1000,
            train_steps: 100,
            batch: 50,
            length: 50,
            capacity: crate::replay::DEFAULT_CAPACITY as i64,
            replay_disk: false,
            eval_every: 10_000,
            eval_episodes: 10,
            video: true,
            video_frames: 100,
            openl_windows: 4,
            dist_states: 16,
            checkpoint_every: 10_000,
            quiet: false,
            threads: 0,
            precision: "fp32".into(),
            expl_noise: None,
        }
    }
}

/// The keys of the config that hold script values rather than settings:
/// a utility by name, handle or closure with its options, a behavior by
/// name or closure, and the `after_phase` hook. (`wm` and `agent` are the
/// model's and the behavior's structs.)
const SCRIPT_VALUES: [&str; 6] = [
    "utility",
    "utility_opts",
    "behavior",
    "after_phase",
    "wm",
    "agent",
];

/// Which behavior learner a config's `behavior` selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BehaviorKind {
    /// DRIVE's agent (`()`, `"drive"`, or a closure replacing its update).
    Drive,
    /// The Dreamer control.
    Dreamer,
}

impl BehaviorKind {
    /// The kind `behavior` selects, or an error saying what it may be.
    pub fn of(behavior: &Dynamic) -> ApiResult<Self> {
        if behavior.is_unit() || behavior.is::<rhai::FnPtr>() {
            return Ok(BehaviorKind::Drive);
        }
        match behavior.clone().into_string() {
            Ok(name) if name == "drive" => Ok(BehaviorKind::Drive),
            Ok(name) if name == "dreamer" => Ok(BehaviorKind::Dreamer),
            Ok(name) => Err(err(format!(
                "train: behavior \"{name}\" is neither \"drive\" nor \"dreamer\" (nor () or a closure |wm, ag, starts|)"
            ))),
            Err(t) => Err(err(format!(
                "train: behavior must be (), \"drive\", \"dreamer\" or a closure |wm, ag, starts|, got {t}"
            ))),
        }
    }

    /// `"drive"` or `"dreamer"`.
    pub fn name(self) -> &'static str {
        match self {
            BehaviorKind::Drive => "drive",
            BehaviorKind::Dreamer => "dreamer",
        }
    }

    /// The std of the exploration noise the behavior collects with when
    /// `expl_noise` is not given: Dreamer v1's `expl_amount` 0.3; none for
    /// DRIVE, as in the paper.
    fn expl_noise(self) -> f64 {
        match self {
            BehaviorKind::Dreamer => 0.3,
            BehaviorKind::Drive => 0.0,
        }
    }

    /// The behavior's settings at their defaults, as a map.
    fn agent_defaults(self) -> ApiResult<Map> {
        match self {
            BehaviorKind::Drive => settings_map(&AgentConfig::default()),
            BehaviorKind::Dreamer => settings_map(&DreamerConfig::default()),
        }
    }
}

/// The defaults as the loop reads them: [`LoopSettings`] with the run's
/// seed, `wm` and `agent` (DRIVE's, or the control's for `kind`), and the
/// script values at theirs (the utility "exp", no behavior closure, no hook).
pub fn defaults(seed: u64, kind: BehaviorKind) -> ApiResult<Map> {
    let mut map = settings_map(&LoopSettings {
        seed: seed as i64,
        ..LoopSettings::default()
    })?;
    map.remove("expl_noise"); // the behavior's own, unless given
    map.insert(
        "wm".into(),
        settings_map(&WorldModelSettings::default())?.into(),
    );
    map.insert("agent".into(), kind.agent_defaults()?.into());
    map.insert("utility".into(), Dynamic::from("exp".to_string()));
    map.insert("utility_opts".into(), Map::new().into());
    map.insert("behavior".into(), Dynamic::UNIT);
    map.insert("after_phase".into(), Dynamic::UNIT);
    Ok(map)
}

/// Whether `--set` can give `v`: a bool, number, string or char.
fn is_plain(v: &Dynamic) -> bool {
    v.is::<bool>() || v.is::<INT>() || v.is::<rhai::FLOAT>() || v.is_string() || v.is_char()
}

/// `train::config(overrides)`: the defaults, then the script's `overrides`
/// (a map merges into the map it replaces), then `--set`, then what is left
/// open resolved: kappa by task (Table 2), the decoder's sigma by
/// observation kind, the exploration noise by behavior and the Dreamer
/// actor's std by its distribution. Every part is read through its struct.
pub fn resolve(ctx: &RunContext, overrides: &Map) -> ApiResult<Map> {
    // The behavior first: it decides which agent settings exist.
    let behavior = if ctx.has_setting("behavior") {
        ctx.setting("behavior", Dynamic::from("drive".to_string()))?
    } else {
        overrides.get("behavior").cloned().unwrap_or(Dynamic::UNIT)
    };
    let kind = BehaviorKind::of(&behavior)?;
    let mut cfg = defaults(ctx.seed(), kind)?;
    for (key, value) in overrides {
        let merged = match (cfg.get(key).and_then(as_map), as_map(value)) {
            (Some(mut old), Some(new)) => {
                old.extend(new);
                old.into()
            }
            _ => value.clone(),
        };
        cfg.insert(key.clone(), merged);
    }
    cfg.insert("behavior".into(), behavior);
    // The behavior's own exploration noise, before --set so that it reaches it.
    if cfg.get("expl_noise").is_none_or(Dynamic::is_unit) {
        cfg.insert("expl_noise".into(), Dynamic::from_float(kind.expl_noise()));
    }
    apply_settings(ctx, &mut cfg)?;
    typed(cfg, kind)
}

/// A copy of `v`'s map, if it is one.
fn as_map(v: &Dynamic) -> Option<Map> {
    v.read_lock::<Map>().map(|m| m.clone())
}

/// `--set key=value` on every plain value of `cfg` and of its maps
/// (`--set wm.belief=100`), and on a default left open (`()`), which takes
/// the value as given; `--set utility=name` replaces a closure or handle.
fn apply_settings(ctx: &RunContext, cfg: &mut Map) -> ApiResult<()> {
    for key in ctx.settings().keys() {
        let Some((part, sub)) = key.split_once('.') else {
            continue;
        };
        let Some(map) = cfg.get(part).and_then(as_map) else {
            continue;
        };
        if (part == "wm" || part == "agent") && !map.contains_key(sub) {
            ctx.mark_read(key); // answered here, not also as "never read"
            let whose = match cfg.get("behavior").map(BehaviorKind::of) {
                Some(Ok(BehaviorKind::Dreamer)) if part == "agent" => "behavior \"dreamer\"'s ",
                _ => "",
            };
            let valid: Vec<&str> = map.keys().map(|k| k.as_str()).collect();
            return Err(err(format!(
                "--set {key}: unknown key `{key}`: {whose}`{part}` has no setting `{sub}` (valid: {})",
                valid.join(", ")
            )));
        }
    }
    for (key, value) in cfg.iter_mut() {
        if let Some(mut sub) = as_map(value) {
            for (j, v) in sub.iter_mut() {
                let full = format!("{key}.{j}");
                if is_plain(v) {
                    *v = ctx.setting(&full, v.clone())?;
                } else if v.is_unit() && ctx.has_setting(&full) {
                    *v = ctx.setting(&full, Dynamic::UNIT)?;
                }
            }
            *value = sub.into();
        } else if is_plain(value) {
            *value = ctx.setting(key, value.clone())?;
        } else if key == "utility" && ctx.has_setting("utility") {
            *value = ctx.setting("utility", Dynamic::from("exp".to_string()))?;
        }
    }
    Ok(())
}

/// Reads each part of `cfg` through its struct (naming a wrong key or
/// type), resolves what is left open, and writes the typed values back.
fn typed(mut cfg: Map, kind: BehaviorKind) -> ApiResult<Map> {
    let mut plain = cfg.clone();
    for key in SCRIPT_VALUES {
        plain.remove(key);
    }
    check_schedule(&plain)?;
    let run: LoopSettings =
        settings_from_map(&plain, "train::config", &LoopSettings::default(), &[])?;
    let part = |key: &str| -> Map { cfg.get(key).and_then(as_map).unwrap_or_default() };
    let what = |key: &str| format!("train::config: {key}");
    let mut wm_map = part("wm");
    // kappa left open is no kappa given: the deprecated spelling may fill it.
    if wm_map.get("kappa").is_some_and(Dynamic::is_unit) {
        wm_map.remove("kappa");
    }
    take_deprecated(&mut wm_map, &what("wm"), "reward_noise", "kappa")?;
    let mut wm: WorldModelSettings =
        settings_from_map(&wm_map, &what("wm"), &WorldModelSettings::default(), &[])?;
    if wm.kappa.is_none() {
        let kappa = crate::env::dmc::sparsity::table2_kappa(&run.task)
            .map_err(crate::script::args::anyhow_err)?;
        wm.kappa = Some(kappa);
    }
    let (reconstruction, obs_std) = wm.scoring(run.pixels);
    wm.reconstruction = Some(reconstruction);
    wm.obs_std = Some(obs_std);
    // A key of the other behavior's settings (a Dreamer script run with
    // `--set behavior=drive`) is carried as given: a resumed run's folder
    // then names the behavior that differs, and a new run's agent refuses it.
    let (agent_map, foreign) = split_foreign(part("agent"), kind)?;
    let mut agent = match kind {
        BehaviorKind::Drive => settings_map(&settings_from_map(
            &agent_map,
            &what("agent"),
            &AgentConfig::default(),
            &[],
        )?)?,
        BehaviorKind::Dreamer => {
            check_dreamer_utility(&cfg)?;
            let mut d: DreamerConfig = settings_from_map(
                &agent_map,
                &format!("{} (behavior \"dreamer\")", what("agent")),
                &DreamerConfig::default(),
                &[],
            )?;
            (d.init_std, d.min_std) = (Some(d.init_std()), Some(d.min_std()));
            settings_map(&d)?
        }
    };
    agent.extend(foreign);
    for (key, value) in settings_map(&run)? {
        cfg.insert(key, value);
    }
    cfg.insert("wm".into(), settings_map(&wm)?.into());
    cfg.insert("agent".into(), agent.into());
    Ok(cfg)
}

/// `agent` split into the keys the behavior `kind` may take and those that
/// only the other behavior has.
fn split_foreign(agent: Map, kind: BehaviorKind) -> ApiResult<(Map, Map)> {
    let other = match kind {
        BehaviorKind::Drive => BehaviorKind::Dreamer,
        BehaviorKind::Dreamer => BehaviorKind::Drive,
    };
    let (own, other) = (kind.agent_defaults()?, other.agent_defaults()?);
    Ok(agent
        .into_iter()
        .partition(|(k, _)| own.contains_key(k) || !other.contains_key(k)))
}

/// Sizes and periods the loop cannot follow, refused before anything is
/// written: a 0 that would hang it or fail later with an unrelated message.
/// `eval_every` and `checkpoint_every` may be 0: never.
pub fn check_schedule(cfg: &Map) -> ApiResult<()> {
    const AT_LEAST_ONE: [&str; 7] = [
        "train_every",
        "eval_episodes",
        "dist_states",
        "batch",
        "length",
        "action_repeat",
        "episode_steps",
    ];
    const AT_LEAST_ZERO: [&str; 6] = [
        "steps",
        "prefill",
        "pretrain",
        "train_steps",
        "eval_every",
        "checkpoint_every",
    ];
    for (keys, least) in [(&AT_LEAST_ONE[..], 1), (&AT_LEAST_ZERO[..], 0)] {
        for key in keys {
            let v = cfg.get(*key).cloned().unwrap_or(Dynamic::UNIT);
            if v.as_int().is_ok_and(|v| v >= least) {
                continue;
            }
            let hint = if *key == "eval_episodes" {
                " (eval_every = 0 turns evaluation off)"
            } else {
                ""
            };
            return Err(err(format!(
                "train: \"{key}\" must be an int of at least {least}, got {v}{hint}"
            )));
        }
    }
    Ok(())
}

/// The Dreamer control maximises the λ-return: a likelihood model other
/// than DRIVE's default would silently do nothing.
fn check_dreamer_utility(cfg: &Map) -> ApiResult<()> {
    let is_exp = cfg
        .get("utility")
        .and_then(|u| u.clone().into_string().ok())
        .is_some_and(|u| u == "exp");
    if is_exp {
        Ok(())
    } else {
        Err(err(
            "train: utility is DRIVE's likelihood model; behavior \"dreamer\" maximises the λ-return (leave utility at \"exp\")",
        ))
    }
}

/// Registers `train_defaults()` and `train_config(overrides)`, which
/// `stdlib/train.rhai`'s `defaults()` and `config()` are.
pub fn register(engine: &mut Engine, ctx: Rc<RunContext>) {
    let c = ctx.clone();
    FuncRegistration::new("train_defaults")
        .with_params_info(["Map"])
        .with_comments([
            "/// The training loop's settings at their defaults (`train::defaults()`): the paper's",
            "/// configuration (Table 2) and schedule, `wm` as `world_model_defaults()`, `agent` as",
            "/// `agent_defaults()`, `seed` the run's. kappa, obs_std and reconstruction left open (`()`)",
            "/// are resolved",
            "/// by `train_config`.",
        ])
        .register_into_engine(engine, move || defaults(c.seed(), BehaviorKind::Drive));
    FuncRegistration::new("check_train_schedule")
        .with_params_info(["cfg: Map", "()"])
        .with_comments([
            "/// Refuses a schedule the training loop cannot follow, before anything is written: the",
            "/// sizes and periods `train_every`, `eval_episodes`, `dist_states`, `batch`, `length`,",
            "/// `action_repeat`, `episode_steps` must be ints of at least 1; `steps`, `prefill`,",
            "/// `pretrain`, `train_steps`, `eval_every`, `checkpoint_every` at least 0 (0: never).",
        ])
        .register_into_engine(engine, |cfg: Map| check_schedule(&cfg));
    FuncRegistration::new("behavior_name")
        .with_params_info(["behavior: Dynamic", "String"])
        .with_comments([
            "/// The behavior learner a config's `behavior` selects: \"drive\" for (), \"drive\" and a",
            "/// closure (which replaces DRIVE's update), or \"dreamer\"; anything else is an error.",
        ])
        .register_into_engine(engine, |behavior: Dynamic| {
            BehaviorKind::of(&behavior).map(|k| k.name().to_string())
        });
    let c = ctx;
    FuncRegistration::new("train_config")
        .with_params_info(["overrides: Map", "Map"])
        .with_comments([
            "/// The training loop's settings (`train::config`): `train_defaults()`, then `overrides`",
            "/// (a map merges into the map it replaces), then `--set key=value` (`--set wm.belief=100`).",
            "/// Then what is left open is resolved: `wm.kappa` by task (Table 2, `task_kappa`),",
            "/// `wm.obs_std` and `wm.reconstruction` by observation (`default_obs_std(pixels)`,",
            "/// `default_reconstruction(pixels)`), `expl_noise` by behavior",
            "/// (0.3 for \"dreamer\", 0 for DRIVE) and the control's `init_std`/`min_std` by",
            "/// `actor_dist`. With `behavior: \"dreamer\"`, `agent` holds `dreamer_defaults()`'s keys.",
            "/// A key or a type that no part takes is an error naming it.",
        ])
        .register_into_engine(engine, move |overrides: Map| resolve(&c, &overrides));
}

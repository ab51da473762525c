//! The bandit of Fig. 3 (App. C.3) for scripts: the environment handle
//! (`bandit(opts)`, `b.pull(arm)`, its closed-form regrets) beside the
//! experiment over seeds and its figure.
//!
//! ```rhai
//! let b = bandit(#{seed: 0}); let r = b.pull(3);
//! let d = bandit_experiment(#{method: "drive", seeds: 50, steps: 1000});
//! let g = bandit_experiment(#{method: "greedy", epsilon: 0.1});
//! print(d.summary);
//! bandit_plot([d, g], `${run_dir()}/bandit.png`);
//! ```

use super::args::{anyhow_err, err, settings_from_map, ApiResult};
use super::handles::UtilityHandle;
use super::steps::{action_values, floats_array, obs_tensor, step_map};
use crate::behavior::bandit::experiment::{self, ExperimentConfig, ExperimentResult, Method};
use crate::behavior::bandit::{CriticUpdate, DriveBanditConfig};
use crate::behavior::utility::Utility;
use crate::env::bandit::Bandit;
use crate::env::Env as _;
use crate::plot::bandit::BanditCurves;
use crate::plot::Rendering;
use rhai::plugin::*;
use rhai::{Array, CustomType, Dynamic, Map, NativeCallContext, INT};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::rc::Rc;

/// The six-armed truncated-Normal bandit of the paper's Fig. 3 / App. C.3, made by `bandit(opts)`.
#[derive(Clone, CustomType)]
#[rhai_type(name = "Bandit")]
pub struct ScriptBandit(#[rhai_type(skip)] Rc<RefCell<Bandit>>);

fn arm_index(b: &Bandit, arm: INT) -> ApiResult<usize> {
    if arm < 0 || arm as usize >= b.num_arms() {
        return Err(err(format!(
            "bandit: arm {arm} out of range, the bandit has arms 0..={}",
            b.num_arms() - 1
        )));
    }
    Ok(arm as usize)
}

/// The options of `bandit(opts)`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct BanditEnvSettings {
    /// The seed of its reward draws; () is the run's.
    seed: Option<i64>,
}

/// The curves of one bandit experiment (Fig. 3): per-step averages over seeds.
#[derive(Clone, CustomType)]
#[rhai_type(name = "BanditResult")]
pub struct BanditResult(#[rhai_type(skip)] pub Rc<ExperimentResult>);

/// The options of `bandit_experiment`, read through the settings' serde
/// reader; every default is the native configs' ([`ExperimentConfig`],
/// [`DriveBanditConfig`]), written once there. `utility` is read apart (a
/// Utility handle).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentSettings {
    method: String,
    seeds: i64,
    first_seed: i64,
    steps: i64,
    epsilon: f64,
    actor_lr: f64,
    critic: String,
    critic_lr: f64,
    updates_per_step: i64,
    value_init_mean: f64,
    value_init_std: f64,
    min_std: f64,
    quadrature_nodes: i64,
    critic_all_arms: bool,
    regularizer: bool,
}

impl Default for ExperimentSettings {
    fn default() -> Self {
        let (d, dd) = (ExperimentConfig::default(), DriveBanditConfig::default());
        ExperimentSettings {
            method: d.method.name().to_string(),
            seeds: d.seeds as i64,
            first_seed: d.first_seed as i64,
            steps: d.steps as i64,
            epsilon: d.epsilon,
            actor_lr: dd.actor_lr,
            critic: dd.critic.name().to_string(),
            critic_lr: dd.critic_lr,
            updates_per_step: dd.updates_per_step as i64,
            value_init_mean: dd.value_init_mean,
            value_init_std: dd.value_init_std,
            min_std: dd.min_std,
            quadrature_nodes: dd.quadrature_nodes,
            critic_all_arms: dd.critic_all_arms,
            regularizer: dd.regularizer,
        }
    }
}

impl ExperimentSettings {
    /// The native config, each count checked to be at least 1.
    fn config(&self) -> ApiResult<ExperimentConfig> {
        let count = |key: &str, v: i64| -> ApiResult<usize> {
            if v < 1 {
                return Err(err(format!(
                    "bandit_experiment: `{key}` must be at least 1, got {v}"
                )));
            }
            Ok(v as usize)
        };
        Ok(ExperimentConfig {
            method: Method::parse(&self.method).map_err(anyhow_err)?,
            seeds: count("seeds", self.seeds)?,
            first_seed: self.first_seed.max(0) as u64,
            steps: count("steps", self.steps)?,
            epsilon: self.epsilon,
            drive: DriveBanditConfig {
                actor_lr: self.actor_lr,
                critic: CriticUpdate::parse(&self.critic).map_err(anyhow_err)?,
                critic_lr: self.critic_lr,
                updates_per_step: count("updates_per_step", self.updates_per_step)?,
                value_init_mean: self.value_init_mean,
                value_init_std: self.value_init_std,
                min_std: self.min_std,
                quadrature_nodes: self.quadrature_nodes,
                critic_all_arms: self.critic_all_arms,
                regularizer: self.regularizer,
                ..DriveBanditConfig::default()
            },
        })
    }
}

fn floats(xs: &[f64]) -> Array {
    xs.iter().map(|&x| Dynamic::from_float(x)).collect()
}

/// The curves Fig. 3 draws, as plain series.
fn figure_curves(r: &ExperimentResult) -> BanditCurves {
    BanditCurves {
        label: r.method.name().to_string(),
        average_regret: r.average_regret.clone(),
        optimal_action: r.optimal_action.clone(),
        visitation: r.visitation.clone(),
    }
}

fn tail(xs: &[f64], window: usize) -> f64 {
    ExperimentResult::tail_mean(xs, window)
}

#[export_module]
pub mod bandit_module {
    use super::*;
    use rhai::INT;

    /// Runs the 6-armed truncated-Normal bandit of App. C.3 for many seeds at once.
    /// Keys: `method` "drive" (DRIVE's bound with categorical posterior and policy, a Normal
    /// p_psi(U|a) per arm, q(U|a) the Normal fitted to the arm's observed rewards) or "greedy"
    /// (epsilon-greedy over sample means); `seeds` 50, `first_seed` 0, `steps` 1000, `epsilon`
    /// 0.1 (greedy), `utility` (the likelihood model of J_U, default exp), and DRIVE's
    /// `actor_lr` 0.05 (Adam on the logits, eq. 14), `critic` "exact" (p_psi set to the
    /// minimiser of eq. 13, q(U|a), after each update) or "adam" (one Adam step on eq. 13 at
    /// `critic_lr` 0.05), `updates_per_step` 1, `value_init_mean` 5.5 and `value_init_std`
    /// 2.598 (the uniform law on the reward range [1, 10]), `min_std` 0.01,
    /// `quadrature_nodes` 32, `regularizer` true (false: drop J_KL2 from eq. 14, the ablation
    /// of Fig. 4a), `critic_all_arms` false (adam critic only; true: fit p_psi on every
    /// pulled arm equally instead of weighting by q_phi as the bound does).
    #[rhai_fn(return_raw)]
    pub fn bandit_experiment(context: NativeCallContext, cfg: Map) -> ApiResult<BanditResult> {
        let settings: ExperimentSettings = settings_from_map(
            &cfg,
            "bandit_experiment",
            &ExperimentSettings::default(),
            &["utility"],
        )?;
        let config = settings.config()?;
        let utility = match cfg.get("utility") {
            None => UtilityHandle::Builtin(Utility::Exp),
            Some(v) => v.clone().try_cast::<UtilityHandle>().ok_or_else(|| {
                err("bandit_experiment: `utility` must be a Utility (see `utility(...)`)")
            })?,
        };
        let result = experiment::run(&config, &utility.bind(&context)).map_err(anyhow_err)?;
        Ok(BanditResult(Rc::new(result)))
    }
    /// Writes the PNG of Fig. 3 for one or more results: average adjusted regret per step
    /// (eq. 28), proportion of the optimal arm, and arm visitation. Returns "with_text", or
    /// "without_text" when no font could be loaded (curves only).
    #[rhai_fn(return_raw)]
    pub fn bandit_plot(results: Array, path: &str) -> ApiResult<String> {
        let curves = results
            .iter()
            .map(|r| {
                r.clone()
                    .try_cast::<BanditResult>()
                    .map(|b| figure_curves(&b.0))
                    .ok_or_else(|| {
                        err(format!(
                            "bandit_plot: expected BanditResults, got {}",
                            r.type_name()
                        ))
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let granted =
            crate::script::permissions::grant_write("bandit_plot", std::path::Path::new(path))?;
        match granted.with_write(|io| crate::plot::bandit::plot(&curves, io))? {
            Rendering::WithText => Ok("with_text".into()),
            Rendering::WithoutText => Ok("without_text".into()),
        }
    }
    /// The method, "drive" or "greedy".
    #[rhai_fn(get = "method", pure)]
    pub fn method(r: &mut BanditResult) -> String {
        r.0.method.name().into()
    }
    /// The 0-based index of the optimal arm under eq. 28 (3: the paper's a_4).
    #[rhai_fn(get = "optimal_arm", pure)]
    pub fn optimal_arm(r: &mut BanditResult) -> INT {
        r.0.optimal_arm as INT
    }
    /// rho(t) / t per step: the average adjusted regret so far (eq. 28), averaged over seeds.
    #[rhai_fn(get = "average_regret", pure)]
    pub fn average_regret(r: &mut BanditResult) -> Array {
        floats(&r.0.average_regret)
    }
    /// Fraction of seeds that pulled the optimal arm at each step.
    #[rhai_fn(get = "optimal_action", pure)]
    pub fn optimal_action(r: &mut BanditResult) -> Array {
        floats(&r.0.optimal_action)
    }
    /// `visitation[a][t]`: fraction of the pulls up to step t that went to arm a (0-based).
    #[rhai_fn(get = "visitation", pure)]
    pub fn visitation(r: &mut BanditResult) -> Array {
        r.0.visitation
            .iter()
            .map(|v| Dynamic::from_array(floats(v)))
            .collect()
    }
    /// The headline figures: `final_average_regret` (rho(T)/T), `optimal_action_last100`
    /// (share of seeds on arm 4 over the last 100 steps), `visitation_arm4`, `visitation_arm5`
    /// (share of all pulls, paper numbering), `pick_rate_last100` (per arm), `seeds`, `steps`, `seconds`.
    #[rhai_fn(get = "summary", pure)]
    pub fn summary(r: &mut BanditResult) -> Map {
        let r = &r.0;
        let last = |v: &Vec<f64>| v.last().copied().unwrap_or(0.0);
        let mut m = Map::new();
        m.insert("method".into(), Dynamic::from(r.method.name().to_string()));
        m.insert(
            "final_average_regret".into(),
            Dynamic::from_float(r.final_average_regret()),
        );
        m.insert(
            "optimal_action_last100".into(),
            Dynamic::from_float(tail(&r.optimal_action, 100)),
        );
        m.insert(
            "visitation_arm4".into(),
            Dynamic::from_float(last(&r.visitation[3])),
        );
        m.insert(
            "visitation_arm5".into(),
            Dynamic::from_float(last(&r.visitation[4])),
        );
        let picks: Array = r
            .pick_rate
            .iter()
            .map(|p| Dynamic::from_float(tail(p, 100)))
            .collect();
        m.insert("pick_rate_last100".into(), Dynamic::from_array(picks));
        m.insert("seeds".into(), Dynamic::from_int(r.seeds as INT));
        m.insert("steps".into(), Dynamic::from_int(r.steps as INT));
        m.insert("seconds".into(), Dynamic::from_float(r.seconds));
        m
    }

    // ---- the bandit as an environment (App. C.3) ----

    /// The paper's bandit (App. C.3) seeded with the run's seed.
    #[rhai_fn(name = "bandit")]
    pub fn bandit_default() -> ScriptBandit {
        ScriptBandit(Rc::new(RefCell::new(Bandit::paper(crate::device::seed()))))
    }

    /// The paper's bandit (App. C.3): six arms (0-based) with truncated
    /// Normal rewards on [1, 10]; `#{seed}` seeds its reward draws.
    #[rhai_fn(return_raw)]
    pub fn bandit(opts: Map) -> ApiResult<ScriptBandit> {
        let o: BanditEnvSettings =
            settings_from_map(&opts, "bandit", &BanditEnvSettings::default(), &[])?;
        let seed = match o.seed {
            None => crate::device::seed(),
            Some(s) if s >= 0 => s as u64,
            Some(s) => return Err(err(format!("bandit: option `seed` must be >= 0, got {s}"))),
        };
        Ok(ScriptBandit(Rc::new(RefCell::new(Bandit::paper(seed)))))
    }

    /// Pulls an arm (0-based) and returns its reward, drawn exactly from
    /// the arm's truncated Normal.
    #[rhai_fn(return_raw, pure)]
    pub fn pull(b: &mut ScriptBandit, arm: INT) -> ApiResult<f64> {
        let mut bandit = b.0.borrow_mut();
        let arm = arm_index(&bandit, arm)?;
        bandit.pull(arm).map_err(anyhow_err)
    }

    /// The number of arms.
    #[rhai_fn(get = "arms", pure)]
    pub fn arms(b: &mut ScriptBandit) -> INT {
        b.0.borrow().num_arms() as INT
    }

    /// The arm with the lowest adjusted regret (eq. 28), 0-based.
    #[rhai_fn(get = "optimal_arm", pure)]
    pub fn bandit_optimal_arm(b: &mut ScriptBandit) -> INT {
        b.0.borrow().optimal_arm() as INT
    }

    /// The closed-form mean of each arm's truncated reward law.
    #[rhai_fn(pure)]
    pub fn true_means(b: &mut ScriptBandit) -> Array {
        floats_array(&b.0.borrow().true_means())
    }

    /// The closed-form std of each arm's truncated reward law.
    #[rhai_fn(pure)]
    pub fn true_stds(b: &mut ScriptBandit) -> Array {
        floats_array(&b.0.borrow().true_stds())
    }

    /// `lambda(mu(a))` of eq. 28 per arm: the mean rescaled to [0, 1].
    #[rhai_fn(pure)]
    pub fn lambdas(b: &mut ScriptBandit) -> Array {
        floats_array(&b.0.borrow().lambdas())
    }

    /// The per-pull adjusted regret of `arm`, `mu* - mu(a) + lambda(mu(a)) sigma(a)`
    /// (eq. 28); 0 for the optimal arm.
    #[rhai_fn(return_raw, pure)]
    pub fn adjusted_regret(b: &mut ScriptBandit, arm: INT) -> ApiResult<f64> {
        let bandit = b.0.borrow();
        let arm = arm_index(&bandit, arm)?;
        Ok(bandit.adjusted_regrets()[arm])
    }

    /// `rho(T)` of eq. 28: the adjusted regret summed over an array of pulled arms.
    #[rhai_fn(return_raw, pure)]
    pub fn cumulative_regret(b: &mut ScriptBandit, pulls: Array) -> ApiResult<f64> {
        let bandit = b.0.borrow();
        let arms = pulls
            .iter()
            .map(|a| {
                let a = a
                    .as_int()
                    .map_err(|t| err(format!("cumulative_regret: arms are ints, got {t}")))?;
                arm_index(&bandit, a)
            })
            .collect::<ApiResult<Vec<_>>>()?;
        bandit.cumulative_regret(&arms).map_err(anyhow_err)
    }

    /// Marks a new (one-step) episode: `#{obs [1], reward: 0.0, discount: 1.0, last: false, first: true}`.
    #[rhai_fn(name = "reset", return_raw, pure)]
    pub fn bandit_reset(b: &mut ScriptBandit) -> ApiResult<Map> {
        let ts = b.0.borrow_mut().reset().map_err(anyhow_err)?;
        Ok(step_map(obs_tensor(&ts.observation, false)?, &ts))
    }

    /// Pulls `arm` as an environment step: a terminal step (`last`,
    /// discount 0) whose reward is the draw.
    #[rhai_fn(name = "step", return_raw, pure)]
    pub fn bandit_step(b: &mut ScriptBandit, arm: Dynamic) -> ApiResult<Map> {
        let a = action_values(&arm, 1, "bandit: step")?;
        let ts = b.0.borrow_mut().step(&a).map_err(anyhow_err)?;
        Ok(step_map(obs_tensor(&ts.observation, false)?, &ts))
    }
}

/// Registers `bandit_experiment`, `bandit_plot` and the `BanditResult` type.
pub fn register(engine: &mut rhai::Engine) {
    engine.build_type::<ScriptBandit>();
    engine.build_type::<BanditResult>();
    engine.register_global_module(rhai::exported_module!(bandit_module).into());
}

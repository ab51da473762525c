//! The suite's task table for scripts: the task names and how each task's
//! reward covers the state space, with Table 2's reward noise kappa that
//! follows from it (`env/dmc/sparsity.rs` holds the table itself).
//!
//! ```rhai
//! print(tasks());                          // ["acrobot-swingup", ...]
//! task_kappa("reacher-easy")               // 0.3: a sparse reward
//! reward_density("walker-walk").reason     // why it is dense
//! ```

use super::args::{anyhow_err, ApiResult};
use crate::env::dmc;
use rhai::plugin::*;
use rhai::{Array, Dynamic, Map};

#[export_module]
pub mod task_module {
    use super::*;

    /// The names of all available suite tasks, `"domain-task"`.
    pub fn tasks() -> Array {
        dmc::tasks()
            .into_iter()
            .map(|t| Dynamic::from(t.to_string()))
            .collect()
    }

    /// The reward noise kappa that Table 2 of the paper gives `task`: 0.3 on
    /// sparse-reward tasks, 0.1 on walker-stand, 0 on the other dense ones
    /// (`reward_density(task)` says why). `train::config` uses it when the
    /// script and `--set` leave `wm.kappa` unset.
    #[rhai_fn(return_raw)]
    pub fn task_kappa(task: &str) -> ApiResult<f64> {
        dmc::sparsity::table2_kappa(task).map_err(anyhow_err)
    }

    /// How `task`'s reward covers the state space, read off dm_control's
    /// reward definition: `#{sparse, kappa, reason}`.
    #[rhai_fn(return_raw)]
    pub fn reward_density(task: &str) -> ApiResult<Map> {
        let row = dmc::sparsity::reward_density(task).map_err(anyhow_err)?;
        let mut out = Map::new();
        out.insert(
            "sparse".into(),
            Dynamic::from_bool(row.density == dmc::sparsity::RewardDensity::Sparse),
        );
        out.insert("kappa".into(), Dynamic::from_float(task_kappa(task)?));
        out.insert("reason".into(), Dynamic::from(row.reason.to_string()));
        Ok(out)
    }
}

/// Registers `tasks`, `task_kappa` and `reward_density`.
pub fn register(engine: &mut rhai::Engine) {
    engine.register_global_module(rhai::exported_module!(task_module).into());
}

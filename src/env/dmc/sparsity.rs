//! Which suite tasks have sparse rewards, read off dm_control's reward
//! definitions (the `get_reward` of each domain file here and in
//! dm_control 1.0.50), and the reward noise kappa that Table 2 of the paper
//! gives each: 0.3 on sparse tasks, 0.1 on walker-stand, 0 otherwise.
//!
//! Sparse means the reward is an indicator, or a `tolerance` with margin 0
//! (which is 1 inside its bounds and 0 everywhere outside), so that it is
//! zero in most of the state space and a random policy rarely sees it.
//! Dense means a `tolerance` with a positive margin, or a product of such
//! smooth terms, that grades every state.

use anyhow::{bail, Result};

/// How a task's reward covers the state space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RewardDensity {
    /// Zero outside a small target set.
    Sparse,
    /// Graded everywhere (or over a large region).
    Dense,
}

/// One row of the classification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskRewardDensity {
    /// The task name, `"domain-task"`.
    pub task: &'static str,
    /// Sparse or dense.
    pub density: RewardDensity,
    /// Why, from the task's reward definition.
    pub reason: &'static str,
}

use RewardDensity::{Dense, Sparse};

/// Every task of [`super::tasks`], classified.
pub const TASK_REWARD_DENSITY: [TaskRewardDensity; 17] = [
    TaskRewardDensity {
        task: "walker-stand",
        density: Dense,
        reason: "(3 standing + upright) / 4: tolerance of the torso height with margin \
                 stand_height / 2, plus the torso's uprightness, graded everywhere",
    },
    TaskRewardDensity {
        task: "walker-walk",
        density: Dense,
        reason: "the stand reward times (5 move + 1) / 6, move a linear tolerance of the \
                 speed with margin move_speed / 2",
    },
    TaskRewardDensity {
        task: "walker-run",
        density: Dense,
        reason: "as walker-walk with move_speed 8",
    },
    TaskRewardDensity {
        task: "cheetah-run",
        density: Dense,
        reason: "linear tolerance of the forward speed, bounds [10, inf), margin 10: \
                 positive at any forward speed",
    },
    TaskRewardDensity {
        task: "cartpole-balance",
        density: Dense,
        reason: "smooth: upright * centered * small_control * small_velocity, tolerances \
                 with margins 2, 1 and 5",
    },
    TaskRewardDensity {
        task: "cartpole-balance_sparse",
        density: Sparse,
        reason: "tolerances with margin 0: 1 while the cart is within +-0.25 and the pole's \
                 cosine above 0.995, else 0",
    },
    TaskRewardDensity {
        task: "cartpole-swingup",
        density: Dense,
        reason: "the smooth cartpole reward, from the pole hanging down",
    },
    TaskRewardDensity {
        task: "cartpole-swingup_sparse",
        density: Sparse,
        reason: "the sparse cartpole reward (margin 0), from the pole hanging down",
    },
    TaskRewardDensity {
        task: "pendulum-swingup",
        density: Sparse,
        reason: "tolerance of the pole's vertical cosine, bounds (cos 8 deg, 1), margin 0: \
                 1 within 8 degrees of upright, else 0",
    },
    TaskRewardDensity {
        task: "reacher-easy",
        density: Sparse,
        reason: "tolerance of the finger-target distance, bounds (0, radii), margin 0: \
                 1 when the finger touches the target, else 0",
    },
    TaskRewardDensity {
        task: "reacher-hard",
        density: Sparse,
        reason: "as reacher-easy with a smaller target",
    },
    TaskRewardDensity {
        task: "finger-spin",
        density: Sparse,
        reason: "indicator: hinge velocity <= -15",
    },
    TaskRewardDensity {
        task: "finger-turn_easy",
        density: Sparse,
        reason: "indicator: the tip is inside the target (dist_to_target <= 0)",
    },
    TaskRewardDensity {
        task: "finger-turn_hard",
        density: Sparse,
        reason: "as finger-turn_easy with a smaller target",
    },
    TaskRewardDensity {
        task: "ball_in_cup-catch",
        density: Sparse,
        reason: "indicator: the ball is inside the cup (in_target)",
    },
    TaskRewardDensity {
        task: "quadruped-walk",
        density: Dense,
        reason: "upright reward times a linear tolerance of the torso speed with margin \
                 desired_speed and value 0.5 at the margin",
    },
    TaskRewardDensity {
        task: "quadruped-run",
        density: Dense,
        reason: "as quadruped-walk with desired_speed 5",
    },
];

/// The classification of `task`; an unknown name is an error naming it.
pub fn reward_density(task: &str) -> Result<&'static TaskRewardDensity> {
    match TASK_REWARD_DENSITY.iter().find(|row| row.task == task) {
        Some(row) => Ok(row),
        None => bail!(
            "no reward-density classification for task {task:?} (known: {}); \
             give the reward noise kappa explicitly",
            TASK_REWARD_DENSITY
                .iter()
                .map(|row| row.task)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The reward noise kappa of Table 2 for `task`: 0.3 on sparse-reward tasks,
/// 0.1 on walker-stand, 0 on the other dense ones.
pub fn table2_kappa(task: &str) -> Result<f64> {
    let row = reward_density(task)?;
    Ok(match (row.density, row.task) {
        (Sparse, _) => 0.3,
        (Dense, "walker-stand") => 0.1,
        (Dense, _) => 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_is_classified_once() {
        let tasks = super::super::tasks();
        assert_eq!(tasks.len(), TASK_REWARD_DENSITY.len());
        for task in &tasks {
            let rows = TASK_REWARD_DENSITY
                .iter()
                .filter(|row| row.task == *task)
                .count();
            assert_eq!(rows, 1, "{task} is classified {rows} times");
        }
    }

    #[test]
    fn kappa_follows_table_2() {
        assert_eq!(table2_kappa("walker-stand").unwrap(), 0.1);
        assert_eq!(table2_kappa("walker-walk").unwrap(), 0.0);
        assert_eq!(table2_kappa("cheetah-run").unwrap(), 0.0);
        assert_eq!(table2_kappa("ball_in_cup-catch").unwrap(), 0.3);
        assert_eq!(table2_kappa("finger-spin").unwrap(), 0.3);
        assert_eq!(table2_kappa("reacher-easy").unwrap(), 0.3);
        let err = table2_kappa("walker-fly").unwrap_err().to_string();
        assert!(err.contains("walker-fly") && err.contains("kappa"), "{err}");
    }
}

//! Half cheetah (dm_control `suite/cheetah.py`): run.

use std::path::Path;

use anyhow::Result;

use super::physics::{ObjKind, Physics};
use super::rewards::{Sigmoid, Tolerance};
use super::{load_model, obs, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;
use rand::Rng;

const TIME_LIMIT: f64 = 10.0;
/// Running speed above which the reward is 1.
const RUN_SPEED: f64 = 10.0;
/// Physics steps taken at reset so the cheetah settles on the floor.
const SETTLE_STEPS: usize = 200;

/// The cheetah task: run.
pub fn tasks() -> Vec<TaskDef> {
    vec![TaskDef {
        name: "cheetah-run",
        build,
    }]
}

fn build(dir: &Path) -> Result<TaskParts> {
    let physics = load_model(dir, "cheetah.xml")?;
    let task = Cheetah {
        subtree_linvel: physics.id(ObjKind::Sensor, "torso_subtreelinvel")?,
    };
    Ok(TaskParts {
        physics,
        task: Box::new(task),
        time_limit: TIME_LIMIT,
        // dm_control passes no control timestep: one physics step (0.01 s).
        timing: Timing::SubSteps(1),
        pixel_camera: 0,
    })
}

/// dm_control's `Cheetah` task.
pub struct Cheetah {
    subtree_linvel: usize,
}

impl DmcTask for Cheetah {
    /// Limited joints uniform in their ranges, then 200 steps to settle,
    /// then the clock back to 0.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let njnt = physics.model().ffi().njnt as usize;
        // dm_control asserts nq == njnt (all hinges and slides), so joint
        // index = qpos index; draws go in joint order.
        for joint in 0..njnt {
            if physics.model().jnt_limited()[joint] {
                let [lo, hi] = physics.model().jnt_range()[joint];
                let adr = physics.joint_qpos_range(joint).start;
                physics.qpos_mut()[adr] = lo + (hi - lo) * rng.random::<f64>();
            }
        }
        physics.step(SETTLE_STEPS)?;
        physics.data_mut().set_time(0.0);
        Ok(())
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let position = physics.qpos()[1..].to_vec();
        vec![
            obs("position", &[position.len()], position),
            obs("velocity", &[physics.qvel().len()], physics.qvel().to_vec()),
        ]
    }

    fn get_reward(&self, physics: &Physics) -> f64 {
        Tolerance::bounds(RUN_SPEED, f64::INFINITY)
            .margin(RUN_SPEED)
            .value_at_margin(0.0)
            .sigmoid(Sigmoid::Linear)
            .eval(physics.sensor(self.subtree_linvel)[0])
    }
}

//! Pendulum (dm_control `suite/pendulum.py`): swingup.

use std::path::Path;

use anyhow::Result;
use rand::Rng;

use super::physics::{ObjKind, Physics};
use super::rewards::Tolerance;
use super::{load_model, obs, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

const TIME_LIMIT: f64 = 20.0;
/// The pole counts as up within this many degrees of vertical.
const ANGLE_BOUND_DEG: f64 = 8.0;

/// pendulum-swingup.
pub fn tasks() -> Vec<TaskDef> {
    vec![TaskDef {
        name: "pendulum-swingup",
        build,
    }]
}

fn build(dir: &Path) -> Result<TaskParts> {
    let physics = load_model(dir, "pendulum.xml")?;
    let task = SwingUp {
        pole: physics.id(ObjKind::Body, "pole")?,
        hinge: physics.id(ObjKind::Joint, "hinge")?,
    };
    Ok(TaskParts {
        physics,
        task: Box::new(task),
        time_limit: TIME_LIMIT,
        // No control timestep in dm_control: one physics step (0.02 s).
        timing: Timing::SubSteps(1),
        pixel_camera: 0,
    })
}

/// dm_control's pendulum `SwingUp` task.
pub struct SwingUp {
    pole: usize,
    hinge: usize,
}

impl DmcTask for SwingUp {
    /// The pole starts at an angle uniform in [-pi, pi).
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let pi = std::f64::consts::PI;
        let angle = -pi + 2.0 * pi * rng.random::<f64>();
        physics.set_joint_qpos(self.hinge, &[angle]);
        Ok(())
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let m = physics.body_xmat(self.pole);
        vec![
            obs("orientation", &[2], vec![m[8], m[2]]),
            obs("velocity", &[1], physics.joint_qvel(self.hinge).to_vec()),
        ]
    }

    fn get_reward(&self, physics: &Physics) -> f64 {
        let cosine_bound = ANGLE_BOUND_DEG.to_radians().cos();
        Tolerance::bounds(cosine_bound, 1.0).eval(physics.body_xmat(self.pole)[8])
    }
}

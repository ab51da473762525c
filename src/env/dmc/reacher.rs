//! Two-link reacher (dm_control `suite/reacher.py`): easy and hard.

use std::path::Path;

use anyhow::Result;
use rand::Rng;

use super::physics::{ObjKind, Physics};
use super::randomizers::randomize_limited_and_rotational_joints;
use super::rewards::Tolerance;
use super::{load_model, obs, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

const TIME_LIMIT: f64 = 20.0;
/// Target radius of reacher-easy.
const BIG_TARGET: f64 = 0.05;
/// Target radius of reacher-hard.
const SMALL_TARGET: f64 = 0.015;

/// reacher-easy and reacher-hard.
pub fn tasks() -> Vec<TaskDef> {
    vec![
        TaskDef {
            name: "reacher-easy",
            build: |dir| build(dir, BIG_TARGET),
        },
        TaskDef {
            name: "reacher-hard",
            build: |dir| build(dir, SMALL_TARGET),
        },
    ]
}

fn build(dir: &Path, target_size: f64) -> Result<TaskParts> {
    let physics = load_model(dir, "reacher.xml")?;
    let task = Reacher {
        target_size,
        target: physics.id(ObjKind::Geom, "target")?,
        finger: physics.id(ObjKind::Geom, "finger")?,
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

/// dm_control's `Reacher` task.
pub struct Reacher {
    target_size: f64,
    target: usize,
    finger: usize,
}

impl Reacher {
    /// Target minus finger position in the plane.
    fn finger_to_target(&self, physics: &Physics) -> [f64; 2] {
        let t = physics.geom_xpos(self.target);
        let f = physics.geom_xpos(self.finger);
        [t[0] - f[0], t[1] - f[1]]
    }
}

impl DmcTask for Reacher {
    /// Sets the target size, random joint angles, then a target at a
    /// uniform angle and a radius uniform in [0.05, 0.20].
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let mut size = physics.model_field("geom_size", "target")?;
        size[0] = self.target_size;
        physics.set_model_field("geom_size", "target", &size)?;
        randomize_limited_and_rotational_joints(physics, rng);
        let angle = 2.0 * std::f64::consts::PI * rng.random::<f64>();
        let radius = 0.05 + 0.15 * rng.random::<f64>();
        let mut pos = physics.model_field("geom_pos", "target")?;
        pos[0] = radius * angle.sin();
        pos[1] = radius * angle.cos();
        physics.set_model_field("geom_pos", "target", &pos)
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let to_target = self.finger_to_target(physics);
        vec![
            obs("position", &[physics.qpos().len()], physics.qpos().to_vec()),
            obs("to_target", &[2], to_target.to_vec()),
            obs("velocity", &[physics.qvel().len()], physics.qvel().to_vec()),
        ]
    }

    fn get_reward(&self, physics: &Physics) -> f64 {
        let sizes = physics.model().geom_size();
        let radii = sizes[self.target][0] + sizes[self.finger][0];
        let [dx, dy] = self.finger_to_target(physics);
        let distance = (dx * dx + dy * dy).sqrt();
        Tolerance::bounds(0.0, radii).eval(distance)
    }
}

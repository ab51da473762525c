//! Planar walker (dm_control `suite/walker.py`): stand, walk, run.

use std::path::Path;

use anyhow::Result;

use super::physics::{ObjKind, Physics};
use super::randomizers::randomize_limited_and_rotational_joints;
use super::rewards::{Sigmoid, Tolerance};
use super::{load_model, obs, obs_scalar, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

const TIME_LIMIT: f64 = 25.0;
const CONTROL_TIMESTEP: f64 = 0.025;
/// Minimal torso height to count as standing.
const STAND_HEIGHT: f64 = 1.2;
const WALK_SPEED: f64 = 1.0;
const RUN_SPEED: f64 = 8.0;

/// The walker tasks: stand (speed 0), walk (1 m/s), run (8 m/s).
pub fn tasks() -> Vec<TaskDef> {
    vec![
        TaskDef {
            name: "walker-stand",
            build: |dir| build(dir, 0.0),
        },
        TaskDef {
            name: "walker-walk",
            build: |dir| build(dir, WALK_SPEED),
        },
        TaskDef {
            name: "walker-run",
            build: |dir| build(dir, RUN_SPEED),
        },
    ]
}

fn build(dir: &Path, move_speed: f64) -> Result<TaskParts> {
    let physics = load_model(dir, "walker.xml")?;
    let task = PlanarWalker::new(&physics, move_speed)?;
    Ok(TaskParts {
        physics,
        task: Box::new(task),
        time_limit: TIME_LIMIT,
        timing: Timing::ControlTimestep(CONTROL_TIMESTEP),
        pixel_camera: 0,
    })
}

/// dm_control's `PlanarWalker`.
pub struct PlanarWalker {
    move_speed: f64,
    torso: usize,
    subtree_linvel: usize,
}

impl PlanarWalker {
    pub fn new(physics: &Physics, move_speed: f64) -> Result<Self> {
        Ok(PlanarWalker {
            move_speed,
            torso: physics.id(ObjKind::Body, "torso")?,
            subtree_linvel: physics.id(ObjKind::Sensor, "torso_subtreelinvel")?,
        })
    }

    /// z-component of the torso's z-axis (`xmat['torso', 'zz']`).
    fn torso_upright(&self, physics: &Physics) -> f64 {
        physics.body_xmat(self.torso)[8]
    }

    fn torso_height(&self, physics: &Physics) -> f64 {
        physics.body_xpos(self.torso)[2]
    }

    /// Horizontal velocity of the centre of mass.
    fn horizontal_velocity(&self, physics: &Physics) -> f64 {
        physics.sensor(self.subtree_linvel)[0]
    }

    /// `xmat[1:, ['xx', 'xz']]` raveled: planar orientation of each body.
    fn orientations(physics: &Physics) -> Vec<f64> {
        let xmat = physics.data().xmat();
        xmat[1..].iter().flat_map(|m| [m[0], m[2]]).collect()
    }
}

impl DmcTask for PlanarWalker {
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        randomize_limited_and_rotational_joints(physics, rng);
        Ok(())
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let orientations = Self::orientations(physics);
        vec![
            obs("orientations", &[orientations.len()], orientations),
            obs_scalar("height", self.torso_height(physics)),
            obs("velocity", &[physics.qvel().len()], physics.qvel().to_vec()),
        ]
    }

    fn get_reward(&self, physics: &Physics) -> f64 {
        let standing = Tolerance::bounds(STAND_HEIGHT, f64::INFINITY)
            .margin(STAND_HEIGHT / 2.0)
            .eval(self.torso_height(physics));
        let upright = (1.0 + self.torso_upright(physics)) / 2.0;
        let stand_reward = (3.0 * standing + upright) / 4.0;
        if self.move_speed == 0.0 {
            return stand_reward;
        }
        let move_reward = Tolerance::bounds(self.move_speed, f64::INFINITY)
            .margin(self.move_speed / 2.0)
            .value_at_margin(0.5)
            .sigmoid(Sigmoid::Linear)
            .eval(self.horizontal_velocity(physics));
        stand_reward * (5.0 * move_reward + 1.0) / 6.0
    }
}

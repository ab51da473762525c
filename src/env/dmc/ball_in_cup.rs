//! The ball-in-cup domain of dm_control 1.0.50 (`suite/ball_in_cup.py`):
//! a planar cup on two actuated slides, with a ball tied to it by a
//! string. The one task, `catch`, pays 1 while the ball is in the cup.
//!
//! Physics runs at MuJoCo's default 0.002 s with a 0.02 s control step
//! (10 substeps) for 20 s (1000 control steps).

use std::path::Path;

use anyhow::{bail, Result};

use super::physics::{ObjKind, Physics};
use super::randomizers::uniform;
use super::{load_model, obs, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

/// dm_control's `_CONTROL_TIMESTEP` for ball_in_cup (seconds).
pub const CONTROL_TIMESTEP: f64 = 0.02;
/// dm_control's `_DEFAULT_TIME_LIMIT` (seconds).
pub const TIME_LIMIT: f64 = 20.0;
/// Range of the ball's initial x position.
pub const BALL_X_RANGE: (f64, f64) = (-0.2, 0.2);
/// Range of the ball's initial z position.
pub const BALL_Z_RANGE: (f64, f64) = (0.2, 0.5);
/// dm_control retries without bound; a bound turns a broken model into an
/// error instead of a hang. Almost every draw is contact-free.
const MAX_POSE_ATTEMPTS: usize = 10_000;

/// Ids of the named model elements the task reads.
#[derive(Debug, Clone)]
pub struct BallInCupIds {
    ball_x_qpos: usize,
    ball_z_qpos: usize,
    target_site: usize,
    ball_body: usize,
    ball_geom: usize,
}

impl BallInCupIds {
    /// Looks up every element; fails with the missing name when the model
    /// is not dm_control's `ball_in_cup.xml`.
    pub fn new(physics: &Physics) -> Result<Self> {
        let qpos_of = |joint: &str| -> Result<usize> {
            let id = physics.id(ObjKind::Joint, joint)?;
            Ok(physics.joint_qpos_range(id).start)
        };
        Ok(BallInCupIds {
            ball_x_qpos: qpos_of("ball_x")?,
            ball_z_qpos: qpos_of("ball_z")?,
            target_site: physics.id(ObjKind::Site, "target")?,
            ball_body: physics.id(ObjKind::Body, "ball")?,
            ball_geom: physics.id(ObjKind::Geom, "ball")?,
        })
    }
}

/// (x, z) from the ball's centre to the centre of the cup's target box.
pub fn ball_to_target(physics: &Physics, ids: &BallInCupIds) -> [f64; 2] {
    let target = physics.site_xpos(ids.target_site);
    let ball = physics.body_xpos(ids.ball_body);
    [target[0] - ball[0], target[2] - ball[2]]
}

/// 1 when the whole ball lies inside the target box (in x and z), else 0.
pub fn in_target(physics: &Physics, ids: &BallInCupIds) -> f64 {
    let offset = ball_to_target(physics, ids);
    let half = physics.model().site_size()[ids.target_site];
    let ball_radius = physics.model().geom_size()[ids.ball_geom][0];
    let inside = offset[0].abs() < half[0] - ball_radius && offset[1].abs() < half[2] - ball_radius;
    if inside {
        1.0
    } else {
        0.0
    }
}

/// The one ball_in_cup task.
pub fn tasks() -> Vec<TaskDef> {
    vec![TaskDef {
        name: "ball_in_cup-catch",
        build,
    }]
}

fn build(dir: &Path) -> Result<TaskParts> {
    let physics = load_model(dir, "ball_in_cup.xml")?;
    let ids = BallInCupIds::new(&physics)?;
    Ok(TaskParts {
        physics,
        task: Box::new(BallInCup { ids }),
        time_limit: TIME_LIMIT,
        timing: Timing::ControlTimestep(CONTROL_TIMESTEP),
        pixel_camera: 0,
    })
}

/// dm_control's `BallInCup` task.
pub struct BallInCup {
    ids: BallInCupIds,
}

impl DmcTask for BallInCup {
    /// Places the ball uniformly in x in [-0.2, 0.2], z in [0.2, 0.5]
    /// (the cup stays at its rest pose) until it touches nothing.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        for _ in 0..MAX_POSE_ATTEMPTS {
            let x = uniform(rng, BALL_X_RANGE.0, BALL_X_RANGE.1);
            let z = uniform(rng, BALL_Z_RANGE.0, BALL_Z_RANGE.1);
            let qpos = physics.qpos_mut();
            qpos[self.ids.ball_x_qpos] = x;
            qpos[self.ids.ball_z_qpos] = z;
            physics.after_reset()?;
            if physics.data().ncon() == 0 {
                return Ok(());
            }
        }
        bail!("ball_in_cup: no contact-free ball position after {MAX_POSE_ATTEMPTS} attempts")
    }

    /// The full `qpos` (cup x, cup z, ball x, ball z) and `qvel`.
    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        vec![
            obs("position", &[physics.qpos().len()], physics.qpos().to_vec()),
            obs("velocity", &[physics.qvel().len()], physics.qvel().to_vec()),
        ]
    }

    /// Sparse: 1 while the ball is in the cup.
    fn get_reward(&self, physics: &Physics) -> f64 {
        in_target(physics, &self.ids)
    }
}

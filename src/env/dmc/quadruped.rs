//! The quadruped domain of dm_control 1.0.50 (`suite/quadruped.py`): a
//! four-legged body with filtered position actuators (3 per leg) and a
//! free root. This file has the two locomotion tasks, `walk` (0.5 m/s) and
//! `run` (5 m/s); the reward is the product of an uprightness term and a
//! forward-speed term.
//!
//! Physics runs at 0.005 s with a 0.02 s control step (4 substeps) for
//! 20 s (1000 control steps). Pixels come from camera 2 (the torso-tracking
//! `y` camera), as in the Dreamer family's setup.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use mujoco_rs::prelude::*;
use rand::Rng;
use rand_distr::StandardNormal;

use super::physics::{ObjKind, Physics};
use super::randomizers::normalized;
use super::rewards::{Sigmoid, Tolerance};
use super::{obs, obs_scalar, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

/// dm_control's `_CONTROL_TIMESTEP` for the quadruped (seconds).
pub const CONTROL_TIMESTEP: f64 = 0.02;
/// dm_control's `_DEFAULT_TIME_LIMIT` (seconds).
pub const TIME_LIMIT: f64 = 20.0;
/// Forward speed from which the walk task's move reward is 1 (m/s).
pub const WALK_SPEED: f64 = 0.5;
/// Forward speed from which the run task's move reward is 1 (m/s).
pub const RUN_SPEED: f64 = 5.0;
/// The camera of pixel observations (`y`, tracking the torso).
pub const PIXEL_CAMERA: i64 = 2;
/// Height step of the search for a contact-free start (metres).
pub const HEIGHT_STEP: f64 = 0.01;
/// Search steps before the reset gives up (dm_control's limit).
const MAX_HEIGHT_ATTEMPTS: usize = 10_000;

/// Model elements that `make_model` removes for the locomotion tasks.
const WALLS: [&str; 4] = ["wall_px", "wall_py", "wall_nx", "wall_ny"];
/// Toe bodies, in dm_control's `_TOES` order.
const TOES: [&str; 4] = [
    "toe_front_left",
    "toe_back_left",
    "toe_back_right",
    "toe_front_right",
];

/// The quadruped locomotion tasks.
pub fn tasks() -> Vec<TaskDef> {
    vec![
        TaskDef {
            name: "quadruped-walk",
            build: |dir| build(dir, WALK_SPEED),
        },
        TaskDef {
            name: "quadruped-run",
            build: |dir| build(dir, RUN_SPEED),
        },
    ]
}

fn build(dir: &Path, desired_speed: f64) -> Result<TaskParts> {
    // dm_control sizes the floor to the distance covered at full speed.
    let physics = load_locomotion_model(dir, TIME_LIMIT * desired_speed)?;
    let task = Move::new(&physics, desired_speed)?;
    Ok(TaskParts {
        physics,
        task: Box::new(task),
        time_limit: TIME_LIMIT,
        timing: Timing::ControlTimestep(CONTROL_TIMESTEP),
        pixel_camera: PIXEL_CAMERA,
    })
}

/// dm_control's `make_model(floor_size)` without terrain, rangefinders,
/// walls or ball: loads `quadruped.xml`, removes the walls, the ball, the
/// target site, the terrain geom and every rangefinder sensor, and sets the
/// floor's size to `floor_size floor_size .5`. The edits go through
/// MuJoCo's model-editing API, which compiles to the same model as
/// dm_control's XML surgery.
pub fn load_locomotion_model(dir: &Path, floor_size: f64) -> Result<Physics> {
    let path = dir.join("quadruped.xml");
    if !path.is_file() {
        bail!("suite model {} is missing", path.display());
    }
    let context = || format!("editing the MuJoCo model {}", path.display());
    let mut spec = MjSpec::from_xml(&path)
        .map_err(|e| anyhow!("{e}"))
        .with_context(context)?;
    let rangefinders: Vec<String> = spec
        .sensor_iter()
        .filter(|s| s.type_() == MjtSensor::mjSENS_RANGEFINDER)
        .map(|s| s.name().to_string())
        .collect();
    for name in WALLS.iter().copied().chain(["terrain"]) {
        let geom = spec
            .geom_mut(name)
            .ok_or_else(|| anyhow!("the model has no geom {name:?}"))
            .with_context(context)?;
        // SAFETY: each element is looked up afresh and deleted once; no
        // handle outlives its deletion.
        unsafe { geom.delete() }
            .map_err(|e| anyhow!("{e}"))
            .with_context(context)?;
    }
    let ball = spec
        .body_mut("ball")
        .ok_or_else(|| anyhow!("the model has no body \"ball\""))
        .with_context(context)?;
    // SAFETY: as above.
    unsafe { ball.delete() }
        .map_err(|e| anyhow!("{e}"))
        .with_context(context)?;
    let target = spec
        .site_mut("target")
        .ok_or_else(|| anyhow!("the model has no site \"target\""))
        .with_context(context)?;
    // SAFETY: as above.
    unsafe { target.delete() }
        .map_err(|e| anyhow!("{e}"))
        .with_context(context)?;
    for name in &rangefinders {
        let sensor = spec
            .sensor_mut(name)
            .ok_or_else(|| anyhow!("the model has no sensor {name:?}"))
            .with_context(context)?;
        // SAFETY: as above.
        unsafe { sensor.delete() }
            .map_err(|e| anyhow!("{e}"))
            .with_context(context)?;
    }
    let floor = spec
        .geom_mut("floor")
        .ok_or_else(|| anyhow!("the model has no geom \"floor\""))
        .with_context(context)?;
    *floor.size_mut() = [floor_size, floor_size, 0.5];
    let model = spec
        .compile()
        .map_err(|e| anyhow!("{e}"))
        .with_context(context)?;
    Ok(Physics::from_model(model))
}

/// Ids and addresses of the model elements the tasks read.
#[derive(Debug, Clone)]
pub struct QuadrupedIds {
    torso: usize,
    root_qpos: usize,
    /// qpos / qvel addresses of the hinge joints, in joint order.
    hinge_qpos: Vec<usize>,
    hinge_qvel: Vec<usize>,
    velocimeter: usize,
    /// Gyro and accelerometer sensors, in sensor order.
    imu: Vec<usize>,
    /// Force and torque sensors, in sensor order.
    force_torque: Vec<usize>,
    toes: [usize; 4],
}

impl QuadrupedIds {
    /// Looks up every element; fails with the missing name when the model
    /// is not dm_control's `quadruped.xml`.
    pub fn new(physics: &Physics) -> Result<Self> {
        let model = physics.model();
        let root = physics.id(ObjKind::Joint, "root")?;
        let njnt = model.ffi().njnt as usize;
        let hinges: Vec<usize> = (0..njnt)
            .filter(|&j| model.jnt_type()[j] == MjtJoint::mjJNT_HINGE)
            .collect();
        let sensors_of = |kinds: &[MjtSensor]| -> Vec<usize> {
            let nsensor = model.ffi().nsensor as usize;
            (0..nsensor)
                .filter(|&s| kinds.contains(&model.sensor_type()[s]))
                .collect()
        };
        let mut toes = [0; 4];
        for (slot, name) in toes.iter_mut().zip(TOES) {
            *slot = physics.id(ObjKind::Body, name)?;
        }
        Ok(QuadrupedIds {
            torso: physics.id(ObjKind::Body, "torso")?,
            root_qpos: model.jnt_qposadr()[root] as usize,
            hinge_qpos: hinges
                .iter()
                .map(|&j| model.jnt_qposadr()[j] as usize)
                .collect(),
            hinge_qvel: hinges
                .iter()
                .map(|&j| model.jnt_dofadr()[j] as usize)
                .collect(),
            velocimeter: physics.id(ObjKind::Sensor, "velocimeter")?,
            imu: sensors_of(&[MjtSensor::mjSENS_GYRO, MjtSensor::mjSENS_ACCELEROMETER]),
            force_torque: sensors_of(&[MjtSensor::mjSENS_FORCE, MjtSensor::mjSENS_TORQUE]),
            toes,
        })
    }
}

/// The quadruped's derived quantities (dm_control's `quadruped.Physics`).
pub struct QuadrupedView<'a> {
    pub physics: &'a Physics,
    pub ids: &'a QuadrupedIds,
}

impl QuadrupedView<'_> {
    /// z-component of the torso's z-axis: 1 upright, -1 upside down.
    pub fn torso_upright(&self) -> f64 {
        self.physics.body_xmat(self.ids.torso)[8]
    }

    /// Velocity of the torso in its own frame (velocimeter).
    pub fn torso_velocity(&self) -> [f64; 3] {
        let v = self.physics.sensor(self.ids.velocimeter);
        [v[0], v[1], v[2]]
    }

    /// Hinge positions, hinge velocities and actuator activations: the
    /// state without the root's global position and orientation.
    pub fn egocentric_state(&self) -> Vec<f64> {
        let (qpos, qvel) = (self.physics.qpos(), self.physics.qvel());
        let mut state: Vec<f64> = self.ids.hinge_qpos.iter().map(|&a| qpos[a]).collect();
        state.extend(self.ids.hinge_qvel.iter().map(|&a| qvel[a]));
        state.extend_from_slice(self.physics.act());
        state
    }

    /// Toe positions relative to the torso, in the torso's frame (4x3).
    pub fn toe_positions(&self) -> [[f64; 3]; 4] {
        let frame = self.physics.body_xmat(self.ids.torso);
        let torso = self.physics.body_xpos(self.ids.torso);
        self.ids.toes.map(|toe| {
            let p = self.physics.body_xpos(toe);
            let d = [p[0] - torso[0], p[1] - torso[1], p[2] - torso[2]];
            // (row vector d) . R, with R row-major.
            std::array::from_fn(|c| d[0] * frame[c] + d[1] * frame[3 + c] + d[2] * frame[6 + c])
        })
    }

    /// Readings of a sensor group, concatenated in sensor order.
    fn readings(&self, sensors: &[usize]) -> Vec<f64> {
        sensors
            .iter()
            .flat_map(|&s| self.physics.sensor(s).iter().copied())
            .collect()
    }

    /// The accelerometer and gyro readings, in sensor order (accel first).
    pub fn imu(&self) -> Vec<f64> {
        self.readings(&self.ids.imu)
    }

    /// The toes' force and torque readings, squashed with `asinh`.
    pub fn force_torque(&self) -> Vec<f64> {
        let mut values = self.readings(&self.ids.force_torque);
        for v in &mut values {
            *v = v.asinh();
        }
        values
    }
}

/// dm_control's `Move` task.
pub struct Move {
    desired_speed: f64,
    ids: QuadrupedIds,
}

impl Move {
    pub fn new(physics: &Physics, desired_speed: f64) -> Result<Self> {
        Ok(Move {
            desired_speed,
            ids: QuadrupedIds::new(physics)?,
        })
    }

    fn view<'a>(&'a self, physics: &'a Physics) -> QuadrupedView<'a> {
        QuadrupedView {
            physics,
            ids: &self.ids,
        }
    }
}

/// 1 when the torso is upright, falling linearly to 0 upside down
/// (`_upright_reward` with `deviation_angle = 0`).
pub fn upright_reward(torso_upright: f64) -> f64 {
    let deviation = 0.0f64.to_radians().cos();
    Tolerance::bounds(deviation, f64::INFINITY)
        .sigmoid(Sigmoid::Linear)
        .margin(1.0 + deviation)
        .value_at_margin(0.0)
        .eval(torso_upright)
}

/// Places the root at `(x, y)` with `orientation` at the lowest height,
/// on a 1 cm grid from 0 (embedded in the floor), with no contacts
/// (dm_control's `_find_non_contacting_height`). Each try starts from a
/// fresh `mj_resetData`.
pub fn find_non_contacting_height(
    physics: &mut Physics,
    root_qpos: usize,
    orientation: [f64; 4],
    x: f64,
    y: f64,
) -> Result<()> {
    let mut z = 0.0;
    let mut num_contacts = 1;
    let mut attempts = 0;
    while num_contacts > 0 {
        // dm_control ignores a PhysicsError here: deep in the floor the
        // contact buffer can fill up, and the search simply goes higher.
        let _ = physics.reset();
        let qpos = physics.qpos_mut();
        qpos[root_qpos..root_qpos + 3].copy_from_slice(&[x, y, z]);
        qpos[root_qpos + 3..root_qpos + 7].copy_from_slice(&orientation);
        let _ = physics.after_reset();
        num_contacts = physics.data().ncon();
        z += HEIGHT_STEP;
        attempts += 1;
        if attempts > MAX_HEIGHT_ATTEMPTS {
            bail!("quadruped: no contact-free height after {MAX_HEIGHT_ATTEMPTS} attempts");
        }
    }
    Ok(())
}

impl DmcTask for Move {
    /// A uniformly random orientation (normalised Gaussian quaternion),
    /// dropped in at the lowest contact-free height above the origin.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let quat: [f64; 4] = std::array::from_fn(|_| rng.sample(StandardNormal));
        find_non_contacting_height(physics, self.ids.root_qpos, normalized(quat), 0.0, 0.0)
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let view = self.view(physics);
        let ego = view.egocentric_state();
        let imu = view.imu();
        let force_torque = view.force_torque();
        vec![
            obs("egocentric_state", &[ego.len()], ego),
            obs("torso_velocity", &[3], view.torso_velocity().to_vec()),
            obs_scalar("torso_upright", view.torso_upright()),
            obs("imu", &[imu.len()], imu),
            obs("force_torque", &[force_torque.len()], force_torque),
        ]
    }

    /// Uprightness times a forward-speed term: linear from 0.5 at rest to
    /// 1 at the desired speed.
    fn get_reward(&self, physics: &Physics) -> f64 {
        let view = self.view(physics);
        let move_reward = Tolerance::bounds(self.desired_speed, f64::INFINITY)
            .margin(self.desired_speed)
            .value_at_margin(0.5)
            .sigmoid(Sigmoid::Linear)
            .eval(view.torso_velocity()[0]);
        upright_reward(view.torso_upright()) * move_reward
    }
}

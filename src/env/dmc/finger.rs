//! The finger domain of dm_control 1.0.50 (`suite/finger.py`): a two-link
//! planar finger flicks a free-spinning body. Three tasks:
//! - `spin`: keep the body spinning (hinge velocity at most -15 rad/s);
//! - `turn_easy` / `turn_hard`: bring the body's tip into a target circle of
//!   radius 0.07 / 0.03 placed at a random angle.
//!
//! Physics runs at 0.01 s with a 0.02 s control step (2 substeps) for
//! 20 s (1000 control steps). Every observation is a function of sensors.

use std::path::Path;

use anyhow::{bail, Result};

use super::physics::{ObjKind, Physics};
use super::randomizers::{randomize_limited_and_rotational_joints, uniform};
use super::{load_model, obs, obs_scalar, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

/// dm_control's `_CONTROL_TIMESTEP` for the finger domain (seconds).
pub const CONTROL_TIMESTEP: f64 = 0.02;
/// dm_control's `_DEFAULT_TIME_LIMIT` (seconds).
pub const TIME_LIMIT: f64 = 20.0;
/// Radius of the target circle for `turn_easy`.
pub const EASY_TARGET_SIZE: f64 = 0.07;
/// Radius of the target circle for `turn_hard`.
pub const HARD_TARGET_SIZE: f64 = 0.03;
/// Spinning faster than this (rad/s, clockwise) earns the spin reward.
const SPIN_VELOCITY: f64 = 15.0;
/// Hinge damping that `spin` sets at every reset (the XML says 0.5).
const SPIN_HINGE_DAMPING: f64 = 0.03;
/// Attempts at a collision-free random pose before giving up.
const MAX_POSE_ATTEMPTS: usize = 1000;

/// Which finger task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FingerTask {
    Spin,
    /// Turn the body until its tip lies inside a target of this radius.
    Turn {
        target_radius: f64,
    },
}

/// Ids of the named model elements the tasks read, looked up once.
#[derive(Debug, Clone)]
pub struct FingerIds {
    proximal: usize,
    distal: usize,
    proximal_velocity: usize,
    distal_velocity: usize,
    hinge_velocity: usize,
    tip: usize,
    target: usize,
    spinner: usize,
    touchtop: usize,
    touchbottom: usize,
    /// The spinner's hinge joint, and its degree of freedom.
    hinge_joint: usize,
    hinge_dof: usize,
    target_site: usize,
    tip_site: usize,
    cap1_geom: usize,
}

impl FingerIds {
    /// Looks up every element; fails with the missing name when the model
    /// is not dm_control's `finger.xml`.
    pub fn new(physics: &Physics) -> Result<Self> {
        let sensor = |name: &str| physics.id(ObjKind::Sensor, name);
        let hinge_joint = physics.id(ObjKind::Joint, "hinge")?;
        Ok(FingerIds {
            proximal: sensor("proximal")?,
            distal: sensor("distal")?,
            proximal_velocity: sensor("proximal_velocity")?,
            distal_velocity: sensor("distal_velocity")?,
            hinge_velocity: sensor("hinge_velocity")?,
            tip: sensor("tip")?,
            target: sensor("target")?,
            spinner: sensor("spinner")?,
            touchtop: sensor("touchtop")?,
            touchbottom: sensor("touchbottom")?,
            hinge_joint,
            hinge_dof: physics.model().jnt_dofadr()[hinge_joint] as usize,
            target_site: physics.id(ObjKind::Site, "target")?,
            tip_site: physics.id(ObjKind::Site, "tip")?,
            cap1_geom: physics.id(ObjKind::Geom, "cap1")?,
        })
    }
}

/// The finger domain's derived quantities (dm_control's `finger.Physics`).
pub struct FingerView<'a> {
    pub physics: &'a Physics,
    pub ids: &'a FingerIds,
}

impl FingerView<'_> {
    fn scalar(&self, sensor: usize) -> f64 {
        self.physics.sensor(sensor)[0]
    }

    /// (x, z) of a frame-position sensor relative to the spinner's hinge.
    fn relative_xz(&self, sensor: usize) -> [f64; 2] {
        let p = self.physics.sensor(sensor);
        let s = self.physics.sensor(self.ids.spinner);
        [p[0] - s[0], p[2] - s[2]]
    }

    /// Log-scaled readings of the two touch sensors.
    pub fn touch(&self) -> [f64; 2] {
        [
            self.scalar(self.ids.touchtop).ln_1p(),
            self.scalar(self.ids.touchbottom).ln_1p(),
        ]
    }

    /// Angular velocity of the spinning body.
    pub fn hinge_velocity(&self) -> f64 {
        self.scalar(self.ids.hinge_velocity)
    }

    /// (x, z) of the body's tip relative to its hinge.
    pub fn tip_position(&self) -> [f64; 2] {
        self.relative_xz(self.ids.tip)
    }

    /// Finger joint angles, then the tip position in place of the hinge
    /// angle (so the observation is bounded).
    pub fn bounded_position(&self) -> [f64; 4] {
        let tip = self.tip_position();
        [
            self.scalar(self.ids.proximal),
            self.scalar(self.ids.distal),
            tip[0],
            tip[1],
        ]
    }

    /// Velocities of the two finger joints and of the hinge.
    pub fn velocity(&self) -> [f64; 3] {
        [
            self.scalar(self.ids.proximal_velocity),
            self.scalar(self.ids.distal_velocity),
            self.hinge_velocity(),
        ]
    }

    /// (x, z) of the target relative to the hinge.
    pub fn target_position(&self) -> [f64; 2] {
        self.relative_xz(self.ids.target)
    }

    /// Signed distance from the tip to the target's surface (negative
    /// inside).
    pub fn dist_to_target(&self) -> f64 {
        let target = self.target_position();
        let tip = self.tip_position();
        let (dx, dz) = (target[0] - tip[0], target[1] - tip[1]);
        let radius = self.physics.model().site_size()[self.ids.target_site][0];
        dx.hypot(dz) - radius
    }
}

/// The finger tasks: spin, turn_easy, turn_hard.
pub fn tasks() -> Vec<TaskDef> {
    vec![
        TaskDef {
            name: "finger-spin",
            build: |dir| build(dir, FingerTask::Spin),
        },
        TaskDef {
            name: "finger-turn_easy",
            build: |dir| {
                let target_radius = EASY_TARGET_SIZE;
                build(dir, FingerTask::Turn { target_radius })
            },
        },
        TaskDef {
            name: "finger-turn_hard",
            build: |dir| {
                let target_radius = HARD_TARGET_SIZE;
                build(dir, FingerTask::Turn { target_radius })
            },
        },
    ]
}

fn build(dir: &Path, task: FingerTask) -> Result<TaskParts> {
    let physics = load_model(dir, "finger.xml")?;
    let ids = FingerIds::new(&physics)?;
    Ok(TaskParts {
        physics,
        task: Box::new(Finger { task, ids }),
        time_limit: TIME_LIMIT,
        timing: Timing::ControlTimestep(CONTROL_TIMESTEP),
        pixel_camera: 0,
    })
}

/// dm_control's `Spin` and `Turn` tasks.
pub struct Finger {
    task: FingerTask,
    ids: FingerIds,
}

impl Finger {
    fn view<'a>(&'a self, physics: &'a Physics) -> FingerView<'a> {
        FingerView {
            physics,
            ids: &self.ids,
        }
    }
}

impl DmcTask for Finger {
    /// `Spin` hides the target and lowers the hinge damping; `Turn` puts
    /// the target on the tip's circle at an angle uniform in [-pi, pi] and
    /// sets its radius. Both then draw a collision-free pose. The model
    /// edits persist across episodes, as in dm_control.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let ids = &self.ids;
        match self.task {
            FingerTask::Spin => {
                // SAFETY: value edits of existing fields only; the model is not replaced.
                let model = unsafe { physics.model_mut() };
                model.site_rgba_mut()[ids.target_site][3] = 0.0;
                model.site_rgba_mut()[ids.tip_site][3] = 0.0;
                model.dof_damping_mut()[ids.hinge_dof] = SPIN_HINGE_DAMPING;
            }
            FingerTask::Turn { target_radius } => {
                let target_angle = uniform(rng, -std::f64::consts::PI, std::f64::consts::PI);
                let anchor = physics.data().xanchor()[ids.hinge_joint];
                // The tip's circle: the capsule's radius plus half-length.
                let radius: f64 = physics.model().geom_size()[ids.cap1_geom].iter().sum();
                // SAFETY: value edits of existing fields only; the model is not replaced.
                let model = unsafe { physics.model_mut() };
                let site_pos = &mut model.site_pos_mut()[ids.target_site];
                site_pos[0] = anchor[0] + radius * target_angle.sin();
                site_pos[2] = anchor[2] + radius * target_angle.cos();
                model.site_size_mut()[ids.target_site][0] = target_radius;
            }
        }
        set_random_joint_angles(physics, rng)
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        let view = self.view(physics);
        let mut fields = vec![
            obs("position", &[4], view.bounded_position().to_vec()),
            obs("velocity", &[3], view.velocity().to_vec()),
            obs("touch", &[2], view.touch().to_vec()),
        ];
        if let FingerTask::Turn { .. } = self.task {
            fields.push(obs(
                "target_position",
                &[2],
                view.target_position().to_vec(),
            ));
            fields.push(obs_scalar("dist_to_target", view.dist_to_target()));
        }
        fields
    }

    /// Sparse: spinning fast enough clockwise, or the tip in the target.
    fn get_reward(&self, physics: &Physics) -> f64 {
        let view = self.view(physics);
        let success = match self.task {
            FingerTask::Spin => view.hinge_velocity() <= -SPIN_VELOCITY,
            FingerTask::Turn { .. } => view.dist_to_target() <= 0.0,
        };
        if success {
            1.0
        } else {
            0.0
        }
    }
}

/// Draws joint angles until the pose has no contacts (dm_control's
/// `_set_random_joint_angles`).
fn set_random_joint_angles(physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
    for _ in 0..MAX_POSE_ATTEMPTS {
        randomize_limited_and_rotational_joints(physics, rng);
        physics.after_reset()?;
        if physics.data().ncon() == 0 {
            return Ok(());
        }
    }
    bail!("finger: no collision-free pose after {MAX_POSE_ATTEMPTS} attempts")
}

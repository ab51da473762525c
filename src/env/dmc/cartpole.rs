//! Cart-pole (dm_control `suite/cartpole.py`): balance and swingup, with
//! one pole (the suite's benchmark tasks).

use std::path::Path;

use anyhow::Result;
use rand::Rng;
use rand_distr::StandardNormal;

use super::physics::{ObjKind, Physics};
use super::rewards::{Sigmoid, Tolerance};
use super::{load_model, obs, DmcTask, TaskDef, TaskParts, TaskRng, Timing};
use crate::env::ObsArray;

const TIME_LIMIT: f64 = 10.0;
/// Sparse-reward bounds on the cart position and the pole's cos(angle).
const CART_RANGE: (f64, f64) = (-0.25, 0.25);
const ANGLE_COSINE_RANGE: (f64, f64) = (0.995, 1.0);

/// cartpole-balance and cartpole-swingup (smooth rewards).
pub fn tasks() -> Vec<TaskDef> {
    vec![
        TaskDef {
            name: "cartpole-balance",
            build: |dir| build(dir, false, false),
        },
        TaskDef {
            name: "cartpole-balance_sparse",
            build: |dir| build(dir, false, true),
        },
        TaskDef {
            name: "cartpole-swingup",
            build: |dir| build(dir, true, false),
        },
        TaskDef {
            name: "cartpole-swingup_sparse",
            build: |dir| build(dir, true, true),
        },
    ]
}

fn build(dir: &Path, swing_up: bool, sparse: bool) -> Result<TaskParts> {
    let physics = load_model(dir, "cartpole.xml")?;
    let task = Balance {
        swing_up,
        sparse,
        slider: physics.id(ObjKind::Joint, "slider")?,
        hinge: physics.id(ObjKind::Joint, "hinge_1")?,
    };
    Ok(TaskParts {
        physics,
        task: Box::new(task),
        time_limit: TIME_LIMIT,
        // No control timestep in dm_control: one physics step (0.01 s).
        timing: Timing::SubSteps(1),
        pixel_camera: 0,
    })
}

/// dm_control's `Balance` task.
pub struct Balance {
    swing_up: bool,
    sparse: bool,
    slider: usize,
    hinge: usize,
}

impl Balance {
    fn cart_position(&self, physics: &Physics) -> f64 {
        physics.joint_qpos(self.slider)[0]
    }

    /// `xmat[2:, 'zz']`: cos of each pole's angle from vertical.
    fn pole_angle_cosine(physics: &Physics) -> Vec<f64> {
        physics.data().xmat()[2..].iter().map(|m| m[8]).collect()
    }
}

impl DmcTask for Balance {
    /// Swingup: cart near the middle, pole hanging down; balance: cart and
    /// pole near upright. Both add small random velocities.
    fn initialize_episode(&mut self, physics: &mut Physics, rng: &mut TaskRng) -> Result<()> {
        let nv = physics.model().ffi().nv as usize;
        let slider = physics.joint_qpos_range(self.slider).start;
        let hinge = physics.joint_qpos_range(self.hinge).start;
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        let qpos = physics.qpos_mut();
        if self.swing_up {
            qpos[slider] = 0.01 * normal();
            qpos[hinge] = std::f64::consts::PI + 0.01 * normal();
            for q in qpos[2..].iter_mut() {
                *q = 0.1 * normal();
            }
        } else {
            qpos[slider] = rng.random_range(-0.1..0.1);
            for q in qpos[1..].iter_mut() {
                *q = rng.random_range(-0.034..0.034);
            }
        }
        for v in physics.qvel_mut()[..nv].iter_mut() {
            *v = 0.01 * rng.sample::<f64, _>(StandardNormal);
        }
        Ok(())
    }

    fn get_observation(&self, physics: &Physics) -> Vec<(String, ObsArray)> {
        // bounded_position: cart position, then (zz, xz) of each pole.
        let mut position = vec![self.cart_position(physics)];
        for m in &physics.data().xmat()[2..] {
            position.extend([m[8], m[2]]);
        }
        vec![
            obs("position", &[position.len()], position),
            obs("velocity", &[physics.qvel().len()], physics.qvel().to_vec()),
        ]
    }

    fn get_reward(&self, physics: &Physics) -> f64 {
        let cosines = Self::pole_angle_cosine(physics);
        if self.sparse {
            let cart =
                Tolerance::bounds(CART_RANGE.0, CART_RANGE.1).eval(self.cart_position(physics));
            let angle: f64 = cosines
                .iter()
                .map(|&c| Tolerance::bounds(ANGLE_COSINE_RANGE.0, ANGLE_COSINE_RANGE.1).eval(c))
                .product();
            return cart * angle;
        }
        let upright = cosines.iter().map(|c| (c + 1.0) / 2.0).sum::<f64>() / cosines.len() as f64;
        let centered = Tolerance::default()
            .margin(2.0)
            .eval(self.cart_position(physics));
        let centered = (1.0 + centered) / 2.0;
        // dm_control reads data.ctrl, i.e. the action as given (unclipped).
        let small_control = Tolerance::default()
            .margin(1.0)
            .value_at_margin(0.0)
            .sigmoid(Sigmoid::Quadratic)
            .eval(physics.ctrl()[0]);
        let small_control = (4.0 + small_control) / 5.0;
        let small_velocity = physics.qvel()[1..]
            .iter()
            .map(|&w| Tolerance::default().margin(5.0).eval(w))
            .fold(f64::INFINITY, f64::min);
        let small_velocity = (1.0 + small_velocity) / 2.0;
        upright * small_control * small_velocity * centered
    }
}

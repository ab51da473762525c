//! dm_control's `suite/utils/randomizers.py`: random joint configurations
//! used by several domains' resets (finger, walker, cheetah, reacher, ...).
//!
//! The random numbers come from the task's own seeded generator, so the
//! distributions match dm_control's definitions while the exact draws
//! differ from numpy's `RandomState` stream.

use mujoco_rs::prelude::MjtJoint;
use rand::Rng;
use rand_distr::StandardNormal;

use super::physics::Physics;

/// Sets every joint of the model to a random position
/// (`randomize_limited_and_rotational_joints`):
/// - limited hinges and slides: uniform within their range;
/// - unlimited hinges: uniform in [-pi, pi];
/// - unlimited ball joints: a uniform random unit quaternion;
/// - limited ball joints: a random axis, rotated by an angle uniform in
///   [0, range max];
/// - free joints: only the orientation, from `rand(4)` normalised
///   (dm_control keeps this non-uniform draw for benchmark stability);
///   the position is left as it is.
///
/// Joints are visited in id order and each draws in dm_control's order.
pub fn randomize_limited_and_rotational_joints<R: Rng + ?Sized>(
    physics: &mut Physics,
    rng: &mut R,
) {
    let njnt = physics.model().ffi().njnt as usize;
    for joint in 0..njnt {
        let model = physics.model();
        let kind = model.jnt_type()[joint];
        let limited = model.jnt_limited()[joint];
        let [low, high] = model.jnt_range()[joint];
        let qpos = physics.joint_qpos_range(joint);
        let values = &mut physics.qpos_mut()[qpos];
        match (kind, limited) {
            (MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE, true) => {
                values[0] = uniform(rng, low, high);
            }
            (MjtJoint::mjJNT_HINGE, false) => {
                values[0] = uniform(rng, -std::f64::consts::PI, std::f64::consts::PI);
            }
            (MjtJoint::mjJNT_BALL, true) => {
                values.copy_from_slice(&random_limited_quaternion(rng, high));
            }
            (MjtJoint::mjJNT_BALL, false) => {
                let quat: [f64; 4] = std::array::from_fn(|_| rng.sample(StandardNormal));
                values.copy_from_slice(&normalized(quat));
            }
            (MjtJoint::mjJNT_FREE, _) => {
                let quat: [f64; 4] = std::array::from_fn(|_| rng.random::<f64>());
                values[3..7].copy_from_slice(&normalized(quat));
            }
            // Unlimited slides (and limited free joints, which MuJoCo
            // does not have) are left alone, as in dm_control.
            _ => {}
        }
    }
}

/// A rotation about a uniformly random axis by an angle uniform in
/// `[0, limit]` (`random_limited_quaternion`).
pub fn random_limited_quaternion<R: Rng + ?Sized>(rng: &mut R, limit: f64) -> [f64; 4] {
    let axis: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
    let norm = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
    let angle = rng.random::<f64>() * limit;
    // mju_axisAngle2Quat of the normalised axis.
    let (s, c) = (angle / 2.0).sin_cos();
    [
        c,
        s * axis[0] / norm,
        s * axis[1] / norm,
        s * axis[2] / norm,
    ]
}

/// numpy's `RandomState.uniform(low, high)`: `low + (high - low) * U[0, 1)`.
pub fn uniform<R: Rng + ?Sized>(rng: &mut R, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

/// `q / |q|`.
pub fn normalized(q: [f64; 4]) -> [f64; 4] {
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn limited_quaternion_is_a_unit_rotation_within_the_limit() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..200 {
            let q = random_limited_quaternion(&mut rng, 0.5);
            let norm: f64 = q.iter().map(|x| x * x).sum();
            assert!((norm - 1.0).abs() < 1e-12);
            // rotation angle = 2 acos(w) <= limit
            assert!(2.0 * q[0].clamp(-1.0, 1.0).acos() <= 0.5 + 1e-12);
        }
    }

    #[test]
    fn uniform_stays_in_range() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        for _ in 0..1000 {
            let x = uniform(&mut rng, -0.2, 0.7);
            assert!((-0.2..0.7).contains(&x));
        }
    }
}

//! The terms of DRIVE's variational objective (paper eqs. 9-14), each a
//! small function on whole batches.
//!
//! Shapes: `B` start states, `N` imagined trajectories per start, `H` steps.
//! Per-trajectory quantities are `[N, B]` (trajectory-major); per-start
//! quantities are `[B]`.

use super::distributions::{Beta, Normal};
use super::utility::LogUtility;
use anyhow::{bail, Result};
use tch::Tensor;

/// The discounted reward sum `R_<H = sum_{k<H} gamma^k r_{t+k}` over
/// rewards stacked along dimension 0 (`[H, ..]`), the first term of eq. 10.
pub fn discounted_reward_sum(rewards: &Tensor, gamma: f64) -> Tensor {
    let horizon = rewards.size()[0];
    let discounts: Vec<f64> = (0..horizon).map(|k| gamma.powi(k as i32)).collect();
    let mut shape = vec![horizon];
    shape.extend(std::iter::repeat_n(1, rewards.dim() - 1));
    let discounts = Tensor::from_slice(&discounts)
        .to_kind(rewards.kind())
        .to_device(rewards.device())
        .reshape(shape.as_slice());
    (rewards * discounts).sum_dim_intlist(0, false, None)
}

/// The H-step target `U_hat = R_<H + gamma^H U_{t+H}` (eq. 10), with
/// `U_{t+H} ~ p_psi(U|x_{t+H}, a_{t+H})` already sampled (reparameterised).
pub fn h_step_target(reward_sum: &Tensor, gamma: f64, horizon: i64, bootstrap: &Tensor) -> Tensor {
    reward_sum + bootstrap * gamma.powi(horizon as i32)
}

/// The bootstrapped return distribution q(U|x_t, a_t) as a Normal from `N`
/// trajectories per start (eq. 12): mean `E[R_<H + gamma^H mu]`, variance
/// `gamma^{2H} E[sigma^2] + Var[R_<H + gamma^H mu]`, expectations over the
/// trajectory dimension 0 of the `[N, B]` inputs. The variance across
/// trajectories is the population variance (zero when N = 1).
pub fn bootstrapped_return(
    reward_sum: &Tensor,
    value_mean: &Tensor,
    value_std: &Tensor,
    gamma: f64,
    horizon: i64,
) -> Normal {
    let discount = gamma.powi(horizon as i32);
    let shifted = reward_sum + value_mean * discount; // R_<H + gamma^H mu, per trajectory
    let mean = shifted.mean_dim(0, false, None); // eq. 12, mean
    let spread = (&shifted - mean.unsqueeze(0))
        .square()
        .mean_dim(0, false, None);
    let variance = value_std.square().mean_dim(0, false, None) * (discount * discount) + spread; // eq. 12, variance
    Normal::new(mean, variance.sqrt())
}

/// The complexity term `J_KL1 = KL(q_phi(a|O=1,x) || pi_theta(a|x))` (eq. 9),
/// analytic for Betas, summed over action dimensions: `[B]`.
pub fn complexity_kl(posterior: &Beta, policy: &Beta) -> Tensor {
    posterior.kl(policy).sum_dim_intlist(-1, false, None)
}

/// The reparameterised return term `J_U = E[log u(U_hat)]` (eqs. 9-10) for
/// a likelihood `p(O=1|U) ∝ u(U)`, averaged over the `N` trajectories of
/// each start: `[N, B] -> [B]`. With `u = exp` this is `E[U_hat]`.
pub fn return_utility(targets: &Tensor, utility: &dyn LogUtility) -> Result<Tensor> {
    let log_u = utility.log_utility(targets)?;
    if log_u.size() != targets.size() {
        bail!(
            "utility {} returned shape {:?} for returns of shape {:?}; it must act elementwise",
            utility.name(),
            log_u.size(),
            targets.size()
        );
    }
    Ok(log_u.mean_dim(0, false, None))
}

/// The regularizer `J_KL2 = KL(q(U|x,a) || p_psi(U|x,a))` (eq. 9), Normal
/// KL in closed form: `[B]`.
pub fn regularizer_kl(bootstrapped: &Normal, value: &Normal) -> Tensor {
    bootstrapped.kl(value)
}

/// The value loss `J(psi) = E_q[-log p_psi(U|x,a)]` (eq. 13) in closed form
/// for a Normal q: `[B]`. The target q is detached: only psi learns here.
pub fn value_cross_entropy(bootstrapped: &Normal, value: &Normal) -> Tensor {
    let target = Normal::new(bootstrapped.mean.detach(), bootstrapped.std.detach());
    target.cross_entropy(value)
}

/// The value loss estimated with the H-step targets themselves,
/// `-log p_psi(U_hat|x,a)` averaged over trajectories (the single-sample
/// form of eq. 13 that the reference code uses): `[N, B] -> [B]`.
pub fn value_sample_nll(targets: &Tensor, value: &Normal) -> Tensor {
    (-value.log_prob(&targets.detach())).mean_dim(0, false, None)
}

/// The posterior-and-policy loss `J(theta, phi) = -J_U + J_KL1 + J_KL2`
/// (eq. 14), averaged over start states.
pub fn policy_posterior_loss(j_u: &Tensor, kl1: &Tensor, kl2: &Tensor) -> Tensor {
    (-j_u + kl1 + kl2).mean(j_u.kind())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::behavior::utility::Utility;
    use tch::{Device, Kind};

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    #[test]
    fn discounted_sum_and_target_by_hand() {
        let rewards = Tensor::from_slice(&[1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0]).reshape([3, 2]);
        let sum = discounted_reward_sum(&rewards, 0.5);
        // column 0: 1 + 0.5*3 + 0.25*5, column 1: 2 + 0.5*4 + 0.25*6
        let expect = Tensor::from_slice(&[3.75f64, 5.5]);
        assert!(max_abs(&(&sum - &expect)) < 1e-12);
        let target = h_step_target(&sum, 0.5, 3, &Tensor::from_slice(&[8.0f64, -8.0]));
        assert!(max_abs(&(target - Tensor::from_slice(&[4.75f64, 4.5]))) < 1e-12);
    }

    #[test]
    fn eq12_moments_match_monte_carlo_of_the_mixture() {
        // N trajectories per start define the mixture of eq. 11; sampling it
        // (pick a trajectory, then U_hat from its Normal) must reproduce the
        // mean and variance of eq. 12.
        tch::manual_seed(20);
        let (n, batch, gamma, horizon) = (5, 3, 0.9, 4);
        let opts = (Kind::Double, Device::Cpu);
        let reward_sum = Tensor::randn([n, batch], opts) * 2.0;
        let value_mean = Tensor::randn([n, batch], opts);
        let value_std = Tensor::rand([n, batch], opts) + 0.2;
        let q = bootstrapped_return(&reward_sum, &value_mean, &value_std, gamma, horizon);
        let draws = 100_000;
        let pick = Tensor::randint(n, [draws, batch], (Kind::Int64, Device::Cpu));
        let gather = |t: &Tensor| {
            t.unsqueeze(0)
                .expand([draws, n, batch], false)
                .gather(1, &pick.unsqueeze(1), false)
                .squeeze_dim(1)
        };
        let bootstrap =
            gather(&value_mean) + gather(&value_std) * Tensor::randn([draws, batch], opts);
        let samples = h_step_target(&gather(&reward_sum), gamma, horizon, &bootstrap);
        let mc_mean = samples.mean_dim(0, false, None);
        let mc_std = samples.std_dim(0, false, false);
        assert!(
            max_abs(&(&mc_mean - &q.mean)) < 0.03,
            "{mc_mean:?} vs {:?}",
            q.mean
        );
        assert!(
            max_abs(&(&mc_std - &q.std)) < 0.03,
            "{mc_std:?} vs {:?}",
            q.std
        );
    }

    #[test]
    fn eq12_with_one_trajectory_is_the_shifted_value() {
        let reward_sum = Tensor::from_slice(&[1.0f64, 2.0]).reshape([1, 2]);
        let mean = Tensor::from_slice(&[10.0f64, 20.0]).reshape([1, 2]);
        let std = Tensor::from_slice(&[1.0f64, 2.0]).reshape([1, 2]);
        let q = bootstrapped_return(&reward_sum, &mean, &std, 0.5, 2);
        assert!(max_abs(&(&q.mean - Tensor::from_slice(&[3.5f64, 7.0]))) < 1e-12);
        assert!(max_abs(&(&q.std - Tensor::from_slice(&[0.25f64, 0.5]))) < 1e-12);
    }

    #[test]
    fn kl2_is_zero_when_q_equals_p() {
        let q = Normal::new(
            Tensor::from_slice(&[0.3f64, -2.0]),
            Tensor::from_slice(&[0.5f64, 3.0]),
        );
        let p = q.clone();
        assert!(max_abs(&regularizer_kl(&q, &p)) < 1e-12);
        let other = Normal::new(
            Tensor::from_slice(&[0.0f64, -2.0]),
            Tensor::from_slice(&[0.5f64, 1.0]),
        );
        assert!(regularizer_kl(&q, &other).min().double_value(&[]) > 0.0);
    }

    #[test]
    fn value_loss_is_the_closed_form_cross_entropy() {
        let q = Normal::new(Tensor::from_slice(&[1.0f64]), Tensor::from_slice(&[0.5f64]));
        let p = Normal::new(Tensor::from_slice(&[0.2f64]), Tensor::from_slice(&[2.0f64]));
        let loss = value_cross_entropy(&q, &p).double_value(&[0]);
        // ln 2 + ln(2 pi)/2 + (0.25 + 0.64) / 8
        let expect = 2f64.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln() + 0.89 / 8.0;
        assert!((loss - expect).abs() < 1e-12, "{loss} vs {expect}");
        // The sample form averages to it.
        tch::manual_seed(21);
        let targets = q.rsample_n(200_000);
        let sampled = value_sample_nll(&targets, &p).double_value(&[0]);
        assert!((sampled - expect).abs() < 0.01, "{sampled} vs {expect}");
    }

    #[test]
    fn return_utility_with_exp_is_the_mean_target() {
        let targets = Tensor::from_slice(&[1.0f64, 2.0, 3.0, 6.0]).reshape([2, 2]);
        let j_u = return_utility(&targets, &Utility::Exp).unwrap();
        assert!(max_abs(&(j_u - Tensor::from_slice(&[2.0f64, 4.0]))) < 1e-12);
    }

    #[test]
    fn loss_combines_terms_as_eq14() {
        let j_u = Tensor::from_slice(&[1.0f64, 3.0]);
        let kl1 = Tensor::from_slice(&[0.5f64, 0.5]);
        let kl2 = Tensor::from_slice(&[0.25f64, 0.75]);
        let loss = policy_posterior_loss(&j_u, &kl1, &kl2).double_value(&[]);
        assert!((loss - (-2.0 + 0.5 + 0.5)).abs() < 1e-12);
    }
}

//! Behavior learning of Dreamer v1 (Hafner et al. 2020, "Dream to Control",
//! section 3 and Algorithm 1), the control experiment beside DRIVE on the
//! same world model: the tanh-Normal action distribution, the λ-return
//! V_λ (eq. 6) and the discount-weighted actor and value losses (eqs. 7-8).
//!
//! Shapes: `B` start states, `T` imagined states that get a target (Dreamer
//! v1 uses `T = H - 1` of its `H` imagined states, bootstrapping from the
//! last). Per-step quantities are `[T, B]` (step-major).

use tch::{Kind, Tensor};

/// ln(2 pi) / 2, the Normal's normalising constant in log space.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Dreamer v1's action distribution: a diagonal Normal over pre-squash
/// values `u`, squashed by `a = tanh(u)` into [-1, 1].
#[derive(Debug)]
pub struct TanhNormal {
    /// The Normal's mean (before the tanh).
    pub mean: Tensor,
    /// The Normal's standard deviation (before the tanh).
    pub std: Tensor,
}

impl Clone for TanhNormal {
    fn clone(&self) -> Self {
        TanhNormal {
            mean: self.mean.shallow_clone(),
            std: self.std.shallow_clone(),
        }
    }
}

impl TanhNormal {
    /// A tanh-Normal with the given pre-squash mean and std.
    pub fn new(mean: Tensor, std: Tensor) -> Self {
        TanhNormal { mean, std }
    }

    /// Dreamer v1's parameterisation of the actor's raw output (mean half
    /// first, then the std half, along the last dimension): mean
    /// `mean_scale * tanh(raw / mean_scale)`, std `softplus(raw + c) + min_std`
    /// with `c = ln(exp(init_std) - 1)`, so that a raw output of 0 gives the
    /// std `init_std` (plus `min_std`).
    pub fn from_raw(raw: &Tensor, mean_scale: f64, init_std: f64, min_std: f64) -> Self {
        let halves = raw.chunk(2, -1);
        let raw_init_std = init_std.exp_m1().ln();
        let mean = (&halves[0] / mean_scale).tanh() * mean_scale;
        let std = (&halves[1] + raw_init_std).softplus() + min_std;
        TanhNormal::new(mean, std)
    }

    /// A reparameterised draw: the pre-squash `u = mean + std * eps` and the
    /// action `tanh(u)`.
    pub fn rsample(&self) -> (Tensor, Tensor) {
        let pre = &self.mean + &self.std * self.std.randn_like();
        let action = pre.tanh();
        (pre, action)
    }

    /// The deterministic action `tanh(mean)` (the squashed Normal's median),
    /// used for evaluation.
    pub fn mean_action(&self) -> Tensor {
        self.mean.tanh()
    }

    /// Dreamer v1's `SampleDist.mode()`: of `n` draws per row, the action
    /// of highest log density (`[.., A]` like the mean; the density is of
    /// the whole action, summed over its dimensions).
    pub fn sample_mode(&self, n: i64) -> Tensor {
        let expand = |t: &Tensor| t.unsqueeze(0).expand([&[n], &t.size()[..]].concat(), false);
        let draws = TanhNormal::new(expand(&self.mean), expand(&self.std));
        let (pre, action) = draws.rsample();
        let log_prob = draws
            .log_prob_pre(&pre)
            .sum_dim_intlist(-1, true, Kind::Float); // [n, .., 1]
        let best = log_prob.argmax(0, true).expand_as(&action.narrow(0, 0, 1)); // [1, .., A]
        action.gather(0, &best, false).squeeze_dim(0)
    }

    /// Log density of the action `tanh(u)`, given the pre-squash value `u`,
    /// elementwise: `log N(u; mean, std) - log(1 - tanh(u)^2)`, with the
    /// Jacobian in the stable form `2 (ln 2 - u - softplus(-2 u))`.
    pub fn log_prob_pre(&self, pre: &Tensor) -> Tensor {
        let z = (pre - &self.mean) / &self.std;
        let normal = z.square() * -0.5 - self.std.log() - HALF_LN_2PI;
        let log_jacobian = (-pre - (pre * -2.0).softplus() + std::f64::consts::LN_2) * 2.0;
        normal - log_jacobian
    }
}

/// The λ-return V_λ of Dreamer v1 (eq. 6),
/// `V_λ(s_τ) = (1 - λ) Σ_{n=1}^{H-1} λ^{n-1} V_N^n(s_τ) + λ^{H-1} V_N^H(s_τ)`,
/// an exponentially weighted average of the n-step returns
/// `V_N^n(s_τ) = Σ_{k=τ}^{h-1} γ^{k-τ} r_k + γ^{h-τ} v(s_h)`, `h = min(τ + n, t + H)`.
/// Computed by the backward recursion
/// `V_λ,i = r_i + γ ((1 - λ) v_{i+1} + λ V_λ,i+1)`, with `V_λ,T = v_T`:
/// the n-step returns are truncated at the horizon, so the last step
/// bootstraps from the value there alone.
///
/// `rewards[i]` is `r_i` and `next_values[i]` is `v(s_{i+1})`, both
/// `[T, ..]`; the last row of `next_values` is the bootstrap `v(s_T)`.
/// Returns `[T, ..]`, row `i` the target of state `s_i`. λ = 1 gives the
/// discounted reward sum plus `γ^{T-i} v(s_T)`; λ = 0 the one-step TD
/// targets `r_i + γ v(s_{i+1})`.
pub fn lambda_return(rewards: &Tensor, next_values: &Tensor, gamma: f64, lambda: f64) -> Tensor {
    let steps = rewards.size()[0];
    let mut returns = Vec::with_capacity(steps as usize);
    let mut next_return = next_values.get(steps - 1); // V_λ,T = v_T
    for i in (0..steps).rev() {
        let next_value = next_values.get(i);
        let blended = &next_value * (1.0 - lambda) + &next_return * lambda;
        next_return = rewards.get(i) + blended * gamma;
        returns.push(next_return.shallow_clone());
    }
    returns.reverse();
    Tensor::stack(&returns, 0)
}

/// The weights `γ^i` of the imagined step `i = 0..T` in the actor and value
/// losses of Dreamer v1 (the cumulative product of the discounts before
/// each step, `[1, γ, γ^2, ..]`): a target further into the imagination
/// counts less, as it would in the return from the start state. `[T]`.
pub fn discount_weights(steps: i64, gamma: f64, like: &Tensor) -> Tensor {
    let weights: Vec<f64> = (0..steps).map(|i| gamma.powi(i as i32)).collect();
    Tensor::from_slice(&weights)
        .to_kind(like.kind())
        .to_device(like.device())
}

/// Broadcasts `[T]` weights over the trailing dimensions of a `[T, ..]` tensor.
fn per_step(weights: &Tensor, like: &Tensor) -> Tensor {
    let mut shape = vec![weights.size()[0]];
    shape.extend(std::iter::repeat_n(1, like.dim() - 1));
    weights.reshape(shape.as_slice())
}

/// The actor loss of Dreamer v1 (eq. 7, maximise `E[Σ_τ V_λ(s_τ)]`):
/// `-mean(w_i V_λ,i)` over steps and starts, with the discount weights
/// `w_i` of [`discount_weights`]. The λ-returns keep their graph: the
/// gradient runs back through the values, rewards and dynamics into the
/// actions.
pub fn actor_loss(returns: &Tensor, weights: &Tensor) -> Tensor {
    -(returns * per_step(weights, returns)).mean(returns.kind())
}

/// The value loss of Dreamer v1 (eq. 8, regress `v(s_τ)` on the
/// stop-gradient λ-return): `mean(w_i (v_i - sg(V_λ,i))^2 / 2)`, the negative
/// log-likelihood of a unit-variance Normal without its constant.
pub fn value_loss(predicted: &Tensor, returns: &Tensor, weights: &Tensor) -> Tensor {
    let error = predicted - returns.detach();
    (error.square() * per_step(weights, predicted) * 0.5).mean(predicted.kind())
}

/// A scalar tensor's mean as f64 (for reports), detached.
pub(crate) fn mean_value(t: &Tensor) -> f64 {
    t.detach()
        .to_kind(Kind::Double)
        .mean(Kind::Double)
        .double_value(&[])
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn t(values: &[f64]) -> Tensor {
        Tensor::from_slice(values)
    }

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    #[test]
    fn sample_mode_is_the_most_likely_of_its_draws() {
        tch::manual_seed(3);
        // A narrow Normal: the mode of the tanh-Normal is near tanh(mean).
        let mean = Tensor::from_slice(&[0.3f32, -0.8, 1.2, 0.0, 0.5, -0.2]).view([3, 2]);
        let narrow = TanhNormal::new(mean.shallow_clone(), mean.ones_like() * 0.05);
        let mode = narrow.sample_mode(100);
        assert_eq!(mode.size(), vec![3, 2]);
        assert!(max_abs(&(&mode - mean.tanh())) < 0.05, "{mode}");
        // A wide Normal piles its mass at +-1 after the tanh: the most likely
        // draw sits near a bound, far from tanh(mean), and no other of the
        // 100 draws with the same seed has a higher density.
        let wide = TanhNormal::new(mean.zeros_like(), mean.ones_like() * 5.0);
        tch::manual_seed(4);
        let mode = wide.sample_mode(100);
        assert!(mode.abs().min().double_value(&[]) > 0.9, "{mode}");
        tch::manual_seed(4);
        let n = 100;
        let expand = |t: &Tensor| t.unsqueeze(0).expand([n, 3, 2], false);
        let draws = TanhNormal::new(expand(&wide.mean), expand(&wide.std));
        let (pre, action) = draws.rsample();
        let lp = draws
            .log_prob_pre(&pre)
            .sum_dim_intlist(-1, false, Kind::Float); // [n, 3]
        let best = lp.argmax(0, false);
        for row in 0..3 {
            let k = best.int64_value(&[row]);
            assert!(max_abs(&(action.get(k).get(row) - mode.get(row))) < 1e-6);
        }
    }

    /// Random `[T, B]` rewards and next values in double precision.
    fn random_inputs(steps: i64, batch: i64, seed: i64) -> (Tensor, Tensor) {
        tch::manual_seed(seed);
        let opts = (Kind::Double, Device::Cpu);
        (
            Tensor::randn([steps, batch], opts),
            Tensor::randn([steps, batch], opts) * 3.0,
        )
    }

    #[test]
    fn lambda_one_is_the_discounted_sum_with_a_gamma_power_bootstrap() {
        let (steps, gamma) = (5, 0.9);
        let (rewards, next_values) = random_inputs(steps, 3, 30);
        let returns = lambda_return(&rewards, &next_values, gamma, 1.0);
        assert_eq!(returns.size(), vec![steps, 3]);
        let bootstrap = next_values.get(steps - 1);
        for i in 0..steps {
            let mut expect = bootstrap.shallow_clone() * gamma.powi((steps - i) as i32);
            for k in i..steps {
                expect += rewards.get(k) * gamma.powi((k - i) as i32);
            }
            assert!(
                max_abs(&(returns.get(i) - expect)) < 1e-12,
                "row {i}: {returns:?}"
            );
        }
    }

    #[test]
    fn lambda_zero_is_the_one_step_td_target() {
        let gamma = 0.99;
        let (rewards, next_values) = random_inputs(4, 2, 31);
        let returns = lambda_return(&rewards, &next_values, gamma, 0.0);
        let expect = &rewards + &next_values * gamma;
        assert!(max_abs(&(returns - expect)) < 1e-12);
    }

    #[test]
    fn three_steps_with_lambda_095_by_hand() {
        // r_0..r_2 = [1, 2, 3], v(s_1..s_3) = [10, 20, 30], gamma 0.9, lambda 0.95:
        // V_2 = 3 + 0.9 * 30                                = 30
        // V_1 = 2 + 0.9 * (0.05 * 20 + 0.95 * 30)           = 28.55
        // V_0 = 1 + 0.9 * (0.05 * 10 + 0.95 * 28.55)        = 25.86025
        let rewards = t(&[1.0, 2.0, 3.0]).reshape([3, 1]);
        let next_values = t(&[10.0, 20.0, 30.0]).reshape([3, 1]);
        let returns = lambda_return(&rewards, &next_values, 0.9, 0.95);
        let expect = t(&[25.86025, 28.55, 30.0]).reshape([3, 1]);
        assert!(max_abs(&(&returns - &expect)) < 1e-12, "{returns:?}");
    }

    /// The recursion equals eq. 6 written out: the λ-weighted average of the
    /// n-step returns, truncated at the horizon.
    #[test]
    fn recursion_equals_eq6_weighted_n_step_returns() {
        let (steps, gamma, lambda) = (6i64, 0.95, 0.7);
        let (rewards, next_values) = random_inputs(steps, 4, 32);
        let returns = lambda_return(&rewards, &next_values, gamma, lambda);
        for tau in 0..steps {
            let left = steps - tau; // the states after tau up to the horizon: V_N^n for n = 1..left
            let n_step = |n: i64| {
                let h = tau + n; // bootstrap at s_h
                let mut sum = next_values.get(h - 1) * gamma.powi(n as i32);
                for k in tau..h {
                    sum += rewards.get(k) * gamma.powi((k - tau) as i32);
                }
                sum
            };
            let mut expect = n_step(left) * lambda.powi((left - 1) as i32);
            for n in 1..left {
                expect += n_step(n) * ((1.0 - lambda) * lambda.powi((n - 1) as i32));
            }
            assert!(max_abs(&(returns.get(tau) - expect)) < 1e-10, "tau {tau}");
        }
    }

    #[test]
    fn actor_loss_weights_steps_by_discount_powers() {
        let returns = t(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).reshape([3, 2]);
        let weights = discount_weights(3, 0.5, &returns);
        assert!(max_abs(&(&weights - t(&[1.0, 0.5, 0.25]))) < 1e-15);
        // -(1 + 2 + 0.5 * (3 + 4) + 0.25 * (5 + 6)) / 6
        let loss = actor_loss(&returns, &weights).double_value(&[]);
        assert!((loss + 9.25 / 6.0).abs() < 1e-12, "{loss}");
        // Its gradient w.r.t. each return is -w_i / (T B): a later step pulls less.
        let leaf = returns.set_requires_grad(true);
        actor_loss(&leaf, &weights).backward();
        let expect = t(&[1.0, 1.0, 0.5, 0.5, 0.25, 0.25]).reshape([3, 2]) / -6.0;
        assert!(max_abs(&(leaf.grad() - expect)) < 1e-15);
    }

    #[test]
    fn value_loss_is_half_weighted_mse_against_detached_targets() {
        let predicted = t(&[0.0, 1.0, 2.0, 4.0])
            .reshape([2, 2])
            .set_requires_grad(true);
        let targets = t(&[1.0, 1.0, 0.0, 1.0])
            .reshape([2, 2])
            .set_requires_grad(true);
        let weights = discount_weights(2, 0.9, &predicted);
        let loss = value_loss(&predicted, &targets, &weights);
        // (0.5 * (1 + 0) + 0.9 * 0.5 * (4 + 9)) / 4
        let expect = (0.5 + 0.9 * 6.5) / 4.0;
        assert!((loss.double_value(&[]) - expect).abs() < 1e-12);
        loss.backward();
        assert!(!targets.grad().defined(), "the targets are stop-gradient");
        assert!(predicted.grad().defined());
    }

    #[test]
    fn tanh_normal_starts_at_init_std_and_squashes() {
        let raw = Tensor::zeros([4, 6], (Kind::Double, Device::Cpu));
        let dist = TanhNormal::from_raw(&raw, 5.0, 5.0, 1e-4);
        assert!(max_abs(&dist.mean) < 1e-15);
        assert!(
            max_abs(&(&dist.std - (5.0 + 1e-4))) < 1e-12,
            "{:?}",
            dist.std
        );
        // The mean is bounded by mean_scale.
        let big = Tensor::full([1, 2], 1e3, (Kind::Double, Device::Cpu));
        let bounded = TanhNormal::from_raw(&big, 5.0, 5.0, 1e-4);
        assert!(max_abs(&bounded.mean) <= 5.0);
        tch::manual_seed(33);
        let (pre, action) = dist.rsample();
        assert!(max_abs(&action) <= 1.0);
        assert!(max_abs(&(pre.tanh() - &action)) < 1e-15);
        assert!(max_abs(&dist.mean_action()) < 1e-15);
    }

    /// The density of the squashed action integrates to one over (-1, 1):
    /// the change of variables is right.
    #[test]
    fn tanh_normal_density_integrates_to_one() {
        let dist = TanhNormal::new(t(&[0.7]), t(&[1.3]));
        let n = 200_000;
        let a = Tensor::linspace(-1.0 + 1e-9, 1.0 - 1e-9, n, (Kind::Double, Device::Cpu));
        let pre = a.atanh();
        let density = dist.log_prob_pre(&pre).exp();
        let da = 2.0 / (n - 1) as f64;
        let integral = density.sum(Kind::Double).double_value(&[]) * da;
        assert!((integral - 1.0).abs() < 1e-3, "{integral}");
        // Far in the tails the stable Jacobian stays finite.
        let tails = dist.log_prob_pre(&t(&[-40.0, 40.0]));
        assert!(tails.isfinite().all().int64_value(&[]) == 1, "{tails:?}");
    }
}

//! Behavior learning of Dreamer v1 (Hafner et al. 2020, "Dream to Control",
//! section 3 and Algorithm 1), the control experiment beside DRIVE on the
//! same world model: the tanh-Normal action distribution, the λ-return
//! V_λ (eq. 6) and the discount-weighted actor and value losses (eqs. 7-8);
//! and, for the Fig. 5 comparison, DreamerV2's continuous actor (Hafner et
//! al. 2021): the truncated-Normal action distribution and the entropy bonus.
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
        let draws = TanhNormal::new(repeat_draws(&self.mean, n), repeat_draws(&self.std, n));
        let (pre, action) = draws.rsample();
        most_likely(&action, &draws.log_prob_pre(&pre))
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

/// A distribution parameter `[.., A]` repeated along a new leading
/// dimension of `n` draws.
fn repeat_draws(t: &Tensor, n: i64) -> Tensor {
    t.unsqueeze(0).expand([&[n], &t.size()[..]].concat(), false)
}

/// Of `n` draws `[n, .., A]` with elementwise log densities, the draw of
/// highest density of the whole action (summed over its dimensions), `[.., A]`.
fn most_likely(action: &Tensor, log_prob: &Tensor) -> Tensor {
    let log_prob = log_prob.sum_dim_intlist(-1, true, Kind::Float); // [n, .., 1]
    let best = log_prob.argmax(0, true).expand_as(&action.narrow(0, 0, 1)); // [1, .., A]
    action.gather(0, &best, false).squeeze_dim(0)
}

/// DreamerV2's continuous action distribution (its `trunc_normal` actor,
/// Hafner et al. 2021): a Normal with location `tanh(raw)` truncated to
/// [-1, 1]. Its density, entropy and mode are those of the truncated
/// Normal in action space, so no mass piles up at the bounds as under a tanh.
#[derive(Debug)]
pub struct TruncNormal {
    /// The location, inside (-1, 1).
    pub loc: Tensor,
    /// The scale of the untruncated Normal.
    pub scale: Tensor,
}

impl Clone for TruncNormal {
    fn clone(&self) -> Self {
        TruncNormal {
            loc: self.loc.shallow_clone(),
            scale: self.scale.shallow_clone(),
        }
    }
}

/// Keeps the inverse-CDF draw off the bounds, where `erfinv` is infinite
/// (DreamerV2 clips its draws 1e-6 inside the bounds too).
const TRUNC_EPS: f64 = 1e-6;

/// The standard Normal's CDF, `(1 + erf(x / sqrt 2)) / 2`.
fn std_normal_cdf(x: &Tensor) -> Tensor {
    ((x * std::f64::consts::FRAC_1_SQRT_2).erf() + 1.0) * 0.5
}

/// The standard Normal's density.
fn std_normal_pdf(x: &Tensor) -> Tensor {
    (x.square() * -0.5 - HALF_LN_2PI).exp()
}

impl TruncNormal {
    /// A truncated Normal on [-1, 1] with the given location and scale.
    pub fn new(loc: Tensor, scale: Tensor) -> Self {
        TruncNormal { loc, scale }
    }

    /// DreamerV2's parameterisation of the actor's raw output (location half
    /// first, then the scale half): location `tanh(raw)`, scale
    /// `2 sigmoid((raw + init_std) / 2) + min_std` (DreamerV2: `init_std` 0,
    /// `min_std` 0.1, so the scale starts at 1.1 and stays in (0.1, 2.1)).
    pub fn from_raw(raw: &Tensor, init_std: f64, min_std: f64) -> Self {
        let halves = raw.chunk(2, -1);
        let loc = halves[0].tanh();
        let scale = ((&halves[1] + init_std) / 2.0).sigmoid() * 2.0 + min_std;
        TruncNormal::new(loc, scale)
    }

    /// The standardised bounds `alpha = (-1 - loc) / scale`, `beta = (1 - loc) / scale`
    /// and the mass `Z = Phi(beta) - Phi(alpha)` the truncation keeps.
    fn standard_bounds(&self) -> (Tensor, Tensor, Tensor) {
        let alpha = (-&self.loc - 1.0) / &self.scale;
        let beta = (-&self.loc + 1.0) / &self.scale;
        let mass = std_normal_cdf(&beta) - std_normal_cdf(&alpha);
        (alpha, beta, mass)
    }

    /// A reparameterised draw in [-1, 1] by the inverse CDF,
    /// `loc + scale Phi^-1(Phi(alpha) + u Z)`, u ~ U(0, 1): the gradient
    /// flows into the location and the scale.
    pub fn rsample(&self) -> Tensor {
        let (alpha, _, mass) = self.standard_bounds();
        let u = self.loc.rand_like();
        let p = (std_normal_cdf(&alpha) + u * mass).clamp(TRUNC_EPS, 1.0 - TRUNC_EPS);
        let z = (p * 2.0 - 1.0).erfinv() * std::f64::consts::SQRT_2;
        (&self.loc + &self.scale * z).clamp(-1.0 + TRUNC_EPS, 1.0 - TRUNC_EPS)
    }

    /// The mode, the location (inside the bounds): DreamerV2's evaluation action.
    pub fn mode(&self) -> Tensor {
        self.loc.shallow_clone()
    }

    /// Log density of an action in [-1, 1], elementwise:
    /// `log N(a; loc, scale) - ln Z`.
    pub fn log_prob(&self, action: &Tensor) -> Tensor {
        let (_, _, mass) = self.standard_bounds();
        let z = (action - &self.loc) / &self.scale;
        z.square() * -0.5 - self.scale.log() - HALF_LN_2PI - mass.log()
    }

    /// Differential entropy in action space, elementwise:
    /// `ln(sqrt(2 pi e) scale Z) + (alpha phi(alpha) - beta phi(beta)) / (2 Z)`.
    pub fn entropy(&self) -> Tensor {
        let (alpha, beta, mass) = self.standard_bounds();
        let tails = &alpha * std_normal_pdf(&alpha) - &beta * std_normal_pdf(&beta);
        (&self.scale * &mass).log() + HALF_LN_2PI + 0.5 + tails / (&mass * 2.0)
    }
}

/// Which action distribution the control's actor has (`agent.actor_dist`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorDistKind {
    /// Dreamer v1's tanh-squashed Normal.
    #[default]
    TanhNormal,
    /// DreamerV2's Normal truncated to [-1, 1].
    TruncNormal,
}

/// The control's action distribution on a batch of features: one of the two families.
#[derive(Debug, Clone)]
pub enum ActorDist {
    /// Dreamer v1's.
    TanhNormal(TanhNormal),
    /// DreamerV2's.
    TruncNormal(TruncNormal),
}

impl ActorDist {
    /// A reparameterised action in [-1, 1] alone (acting needs no entropy).
    pub fn rsample(&self) -> Tensor {
        match self {
            ActorDist::TanhNormal(d) => d.rsample().1,
            ActorDist::TruncNormal(d) => d.rsample(),
        }
    }

    /// A reparameterised action in [-1, 1] and the entropy of the
    /// distribution it came from, summed over the action dimensions (both
    /// with their graphs): analytic for the truncated Normal, the
    /// one-sample estimate `-log p(a)` of the drawn action for the
    /// tanh-Normal (whose entropy has no closed form; DreamerV2 estimates
    /// it from samples too). Both are in action space, in nats.
    pub fn rsample_with_entropy(&self) -> (Tensor, Tensor) {
        match self {
            ActorDist::TanhNormal(d) => {
                let (pre, action) = d.rsample();
                let entropy = -d.log_prob_pre(&pre).sum_dim_intlist(-1, false, None);
                (action, entropy)
            }
            ActorDist::TruncNormal(d) => {
                let action = d.rsample();
                (action, d.entropy().sum_dim_intlist(-1, false, None))
            }
        }
    }

    /// The deterministic action: `tanh(mean)` (the tanh-Normal's median) or
    /// the truncated Normal's mode, its location.
    pub fn mean_action(&self) -> Tensor {
        match self {
            ActorDist::TanhNormal(d) => d.mean_action(),
            ActorDist::TruncNormal(d) => d.mode(),
        }
    }

    /// Of `n` draws per row, the one of highest density (Dreamer v1's
    /// `SampleDist.mode()`).
    pub fn sample_mode(&self, n: i64) -> Tensor {
        match self {
            ActorDist::TanhNormal(d) => d.sample_mode(n),
            ActorDist::TruncNormal(d) => {
                let draws = TruncNormal::new(repeat_draws(&d.loc, n), repeat_draws(&d.scale, n));
                let action = draws.rsample();
                most_likely(&action, &draws.log_prob(&action))
            }
        }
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

/// DreamerV2's entropy bonus on the actor (`actor_ent`, 1e-4 on DMC):
/// `-scale mean(w_i H_i)`, added to [`actor_loss`]. `entropy[i]` is the
/// entropy of the action taken into target state i, summed over action
/// dimensions; the discount weights are the actor loss's.
pub fn entropy_bonus(entropy: &Tensor, weights: &Tensor, scale: f64) -> Tensor {
    -(entropy * per_step(weights, entropy)).mean(entropy.kind()) * scale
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

    /// The truncated Normal is a density on [-1, 1], its entropy is
    /// `-E[log p]`, its draws stay inside the bounds with the analytic mean
    /// `loc + scale (phi(alpha) - phi(beta)) / Z`, and they carry gradients
    /// into the location and the scale.
    #[test]
    fn trunc_normal_density_entropy_and_draws_agree() {
        let opts = (Kind::Double, Device::Cpu);
        for (loc, scale) in [(0.0, 1.1), (0.8, 0.3), (-0.95, 0.1), (0.3, 2.1)] {
            let dist = TruncNormal::new(t(&[loc]), t(&[scale]));
            let n = 400_001;
            let a = Tensor::linspace(-1.0, 1.0, n, opts);
            let log_p = dist.log_prob(&a);
            let p = log_p.exp();
            let da = 2.0 / (n - 1) as f64;
            let mass = p.sum(Kind::Double).double_value(&[]) * da;
            assert!((mass - 1.0).abs() < 1e-3, "({loc}, {scale}): mass {mass}");
            let entropy = -(&p * &log_p).sum(Kind::Double).double_value(&[]) * da;
            let exact = dist.entropy().double_value(&[0]);
            assert!(
                (entropy - exact).abs() < 1e-3,
                "({loc}, {scale}): {entropy} vs {exact}"
            );

            tch::manual_seed(7);
            let leaf_loc = t(&[loc])
                .expand([200_000], false)
                .copy()
                .set_requires_grad(true);
            let leaf_scale = t(&[scale])
                .expand([200_000], false)
                .copy()
                .set_requires_grad(true);
            let draws =
                TruncNormal::new(leaf_loc.shallow_clone(), leaf_scale.shallow_clone()).rsample();
            assert!(max_abs(&draws) < 1.0, "({loc}, {scale}): a draw on a bound");
            let (alpha, beta) = ((-1.0 - loc) / scale, (1.0 - loc) / scale);
            let pdf = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
            let cdf = |x: f64| std_normal_cdf(&t(&[x])).double_value(&[0]);
            let expect = loc + scale * (pdf(alpha) - pdf(beta)) / (cdf(beta) - cdf(alpha));
            let mean = draws.mean(Kind::Double).double_value(&[]);
            assert!(
                (mean - expect).abs() < 0.01,
                "({loc}, {scale}): mean {mean} vs {expect}"
            );
            draws.sum(Kind::Double).backward();
            assert!(leaf_loc.grad().abs().sum(Kind::Double).double_value(&[]) > 0.0);
            assert!(leaf_scale.grad().abs().sum(Kind::Double).double_value(&[]) > 0.0);
        }
        // DreamerV2's parameterisation: a raw output of 0 is location 0, scale 1.1.
        let start = TruncNormal::from_raw(&Tensor::zeros([2, 4], opts), 0.0, 0.1);
        assert!(max_abs(&start.loc) < 1e-15);
        assert!(max_abs(&(&start.scale - 1.1)) < 1e-12);
        assert!(max_abs(&ActorDist::TruncNormal(start).mean_action()) < 1e-15);
    }

    #[test]
    fn entropy_bonus_is_the_weighted_mean_entropy_times_the_scale() {
        let entropy = t(&[1.0, 2.0, 3.0, 4.0]).reshape([2, 2]);
        let weights = discount_weights(2, 0.5, &entropy);
        // -0.1 * (1 + 2 + 0.5 * (3 + 4)) / 4
        let bonus = entropy_bonus(&entropy, &weights, 0.1).double_value(&[]);
        assert!((bonus + 0.1 * 6.5 / 4.0).abs() < 1e-12, "{bonus}");
    }
}

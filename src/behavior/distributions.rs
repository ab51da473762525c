//! The two distribution families of DRIVE (paper App. B.1): a Beta for the
//! posterior and the policy over bounded actions, and a Normal for the value
//! distribution and the bootstrapped return distribution q(U|x,a).
//!
//! Every quantity is elementwise (no reduction over the action dimension):
//! callers sum over the event dimension where they need a joint density.
//! Sampling is reparameterised, so gradients flow from a sample into the
//! distribution's parameters.

use tch::Tensor;

/// ln(2 pi) / 2, the Normal's normalising constant in log space.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Keeps Beta samples off the boundary before taking logs.
const BETA_SUPPORT_EPS: f64 = 1e-6;

/// A Beta distribution on [0, 1], exposed as an action distribution on
/// [-1, 1] through `a = 2 x - 1` (App. B.1, following Chou et al. 2017).
#[derive(Debug)]
pub struct Beta {
    /// The first concentration, alpha > 0.
    pub alpha: Tensor,
    /// The second concentration, beta > 0.
    pub beta: Tensor,
}

impl Clone for Beta {
    fn clone(&self) -> Self {
        Beta {
            alpha: self.alpha.shallow_clone(),
            beta: self.beta.shallow_clone(),
        }
    }
}

/// ln B(alpha, beta), the log of the Beta function.
fn log_beta_fn(alpha: &Tensor, beta: &Tensor) -> Tensor {
    alpha.lgamma() + beta.lgamma() - (alpha + beta).lgamma()
}

impl Beta {
    /// A Beta with the given concentrations (broadcast to a common shape).
    pub fn new(alpha: Tensor, beta: Tensor) -> Self {
        Beta { alpha, beta }
    }

    /// The parameterisation of the reference code: both concentrations are
    /// `softplus(raw) + 1`, so the density is unimodal. `raw` holds the alpha
    /// half first, then the beta half, along the last dimension.
    pub fn from_raw(raw: &Tensor) -> Self {
        let params = raw.softplus() + 1.0;
        let halves = params.chunk(2, -1);
        Beta::new(halves[0].shallow_clone(), halves[1].shallow_clone())
    }

    /// A reparameterised sample on [0, 1], as `X / (X + Y)` with
    /// `X ~ Gamma(alpha)`, `Y ~ Gamma(beta)`. libtorch's `_standard_gamma`
    /// carries the implicit reparameterisation gradient into each
    /// concentration (its `_sample_dirichlet` has no derivative in C++).
    pub fn rsample_unit(&self) -> Tensor {
        let shape = self.alpha.broadcast_to(self.beta.size()).size();
        let x = self
            .alpha
            .broadcast_to(shape.as_slice())
            .internal_standard_gamma();
        let y = self
            .beta
            .broadcast_to(shape.as_slice())
            .internal_standard_gamma();
        let sum = &x + &y;
        x / sum
    }

    /// A reparameterised action on [-1, 1].
    pub fn rsample(&self) -> Tensor {
        self.rsample_unit() * 2.0 - 1.0
    }

    /// The mean action on [-1, 1]: `2 alpha / (alpha + beta) - 1`.
    pub fn mean(&self) -> Tensor {
        &self.alpha / (&self.alpha + &self.beta) * 2.0 - 1.0
    }

    /// Log density of a unit-interval value `x` in [0, 1].
    pub fn log_prob_unit(&self, x: &Tensor) -> Tensor {
        let x = x.clamp(BETA_SUPPORT_EPS, 1.0 - BETA_SUPPORT_EPS);
        (&self.alpha - 1.0) * x.log() + (&self.beta - 1.0) * (-&x + 1.0).log()
            - log_beta_fn(&self.alpha, &self.beta)
    }

    /// Log density of an action `a` in [-1, 1] (includes the ln 1/2 Jacobian).
    pub fn log_prob(&self, action: &Tensor) -> Tensor {
        self.log_prob_unit(&((action + 1.0) / 2.0)) - std::f64::consts::LN_2
    }

    /// Differential entropy on [0, 1].
    pub fn entropy_unit(&self) -> Tensor {
        let total = &self.alpha + &self.beta;
        log_beta_fn(&self.alpha, &self.beta)
            - (&self.alpha - 1.0) * self.alpha.digamma()
            - (&self.beta - 1.0) * self.beta.digamma()
            + (&total - 2.0) * total.digamma()
    }

    /// Differential entropy of the action on [-1, 1] (unit entropy + ln 2).
    pub fn entropy(&self) -> Tensor {
        self.entropy_unit() + std::f64::consts::LN_2
    }

    /// Analytic KL(self || other). The affine map to [-1, 1] leaves it
    /// unchanged, so this is also the KL between the action distributions.
    pub fn kl(&self, other: &Beta) -> Tensor {
        let (a1, b1, a2, b2) = (&self.alpha, &self.beta, &other.alpha, &other.beta);
        log_beta_fn(a2, b2) - log_beta_fn(a1, b1)
            + (a1 - a2) * a1.digamma()
            + (b1 - b2) * b1.digamma()
            + (a2 - a1 + b2 - b1) * (a1 + b1).digamma()
    }
}

/// A Normal distribution N(mean, std^2), elementwise.
#[derive(Debug)]
pub struct Normal {
    /// The mean.
    pub mean: Tensor,
    /// The standard deviation (> 0).
    pub std: Tensor,
}

impl Clone for Normal {
    fn clone(&self) -> Self {
        Normal {
            mean: self.mean.shallow_clone(),
            std: self.std.shallow_clone(),
        }
    }
}

impl Normal {
    /// A Normal with the given mean and standard deviation.
    pub fn new(mean: Tensor, std: Tensor) -> Self {
        Normal { mean, std }
    }

    /// The value head's parameterisation in the reference code: the raw last
    /// dimension holds (mean, pre-std); std = softplus(pre-std) + `min_std`.
    /// Both outputs have the last dimension squeezed away.
    pub fn from_raw(raw: &Tensor, min_std: f64) -> Self {
        let halves = raw.chunk(2, -1);
        Normal::new(
            halves[0].squeeze_dim(-1),
            halves[1].squeeze_dim(-1).softplus() + min_std,
        )
    }

    /// A reparameterised sample `mean + std * eps`, eps ~ N(0, 1).
    pub fn rsample(&self) -> Tensor {
        &self.mean + &self.std * self.std.randn_like()
    }

    /// `n` reparameterised samples stacked along a new leading dimension.
    pub fn rsample_n(&self, n: i64) -> Tensor {
        let mut shape = vec![n];
        shape.extend(self.mean.size());
        let noise = Tensor::randn(shape.as_slice(), (self.mean.kind(), self.mean.device()));
        &self.mean + &self.std * noise
    }

    /// Log density of `x`.
    pub fn log_prob(&self, x: &Tensor) -> Tensor {
        let z = (x - &self.mean) / &self.std;
        z.square() * -0.5 - self.std.log() - HALF_LN_2PI
    }

    /// Differential entropy, `1/2 + ln(2 pi)/2 + ln std`.
    pub fn entropy(&self) -> Tensor {
        self.std.log() + 0.5 + HALF_LN_2PI
    }

    /// Analytic KL(self || other).
    pub fn kl(&self, other: &Normal) -> Tensor {
        normal_kl(&self.mean, &self.std, &other.mean, &other.std)
    }

    /// Closed-form cross-entropy `E_self[-log other(U)]`.
    pub fn cross_entropy(&self, other: &Normal) -> Tensor {
        normal_cross_entropy(&self.mean, &self.std, &other.mean, &other.std)
    }
}

/// KL(N(mu_q, std_q^2) || N(mu_p, std_p^2)), elementwise:
/// `ln(std_p / std_q) + (std_q^2 + (mu_q - mu_p)^2) / (2 std_p^2) - 1/2`.
pub fn normal_kl(mu_q: &Tensor, std_q: &Tensor, mu_p: &Tensor, std_p: &Tensor) -> Tensor {
    let var_ratio = (std_q / std_p).square();
    let mean_term = ((mu_q - mu_p) / std_p).square();
    (var_ratio.log() * -0.5) + (var_ratio + mean_term) * 0.5 - 0.5
}

/// Cross-entropy `E_{N(mu_q, std_q^2)}[-log N(U; mu_p, std_p^2)]`, elementwise:
/// `ln std_p + ln(2 pi)/2 + (std_q^2 + (mu_q - mu_p)^2) / (2 std_p^2)`.
pub fn normal_cross_entropy(
    mu_q: &Tensor,
    std_q: &Tensor,
    mu_p: &Tensor,
    std_p: &Tensor,
) -> Tensor {
    let spread = (std_q / std_p).square() + ((mu_q - mu_p) / std_p).square();
    std_p.log() + HALF_LN_2PI + spread * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn t(values: &[f64]) -> Tensor {
        Tensor::from_slice(values).to_kind(Kind::Double)
    }

    fn close(a: &Tensor, b: &Tensor, tol: f64) -> bool {
        let diff = (a - b).abs().max().double_value(&[]);
        diff <= tol
    }

    #[test]
    fn beta_kl_matches_monte_carlo() {
        tch::manual_seed(0);
        let q = Beta::new(t(&[2.0, 1.5, 5.0]), t(&[3.0, 4.0, 1.2]));
        let p = Beta::new(t(&[1.2, 2.5, 3.0]), t(&[1.8, 1.1, 2.0]));
        let n = 200_000;
        let samples = Beta::new(
            q.alpha.unsqueeze(0).expand([n, 3], false),
            q.beta.unsqueeze(0).expand([n, 3], false),
        )
        .rsample_unit();
        let mc = (q.log_prob_unit(&samples) - p.log_prob_unit(&samples)).mean_dim(0, false, None);
        let exact = q.kl(&p);
        assert!(close(&mc, &exact, 0.02), "mc {mc:?} exact {exact:?}");
        // KL with itself is zero; KL is non-negative.
        assert!(close(&q.kl(&q), &t(&[0.0, 0.0, 0.0]), 1e-12));
        assert!(exact.min().double_value(&[]) > 0.0);
    }

    #[test]
    fn beta_moments_and_entropy_match_samples() {
        tch::manual_seed(1);
        let n = 200_000;
        let dist = Beta::new(
            Tensor::full([n], 2.5, (Kind::Double, Device::Cpu)),
            Tensor::full([n], 1.5, (Kind::Double, Device::Cpu)),
        );
        let actions = dist.rsample();
        assert!(actions.min().double_value(&[]) >= -1.0);
        assert!(actions.max().double_value(&[]) <= 1.0);
        let mean = actions.mean(Kind::Double).double_value(&[]);
        assert!((mean - (2.0 * 2.5 / 4.0 - 1.0)).abs() < 0.01, "mean {mean}");
        let entropy_mc = -dist.log_prob(&actions).mean(Kind::Double).double_value(&[]);
        let entropy = dist.entropy().double_value(&[0]);
        assert!(
            (entropy_mc - entropy).abs() < 0.01,
            "{entropy_mc} vs {entropy}"
        );
    }

    #[test]
    fn beta_rsample_carries_gradients() {
        tch::manual_seed(2);
        let raw = Tensor::from_slice(&[0.3f32, -0.2, 0.5, 1.0])
            .reshape([1, 4])
            .set_requires_grad(true);
        let dist = Beta::from_raw(&raw);
        let action = dist.rsample();
        action.sum(Kind::Float).backward();
        let grad = raw.grad();
        assert!(grad.defined());
        assert!(grad.abs().sum(Kind::Float).double_value(&[]) > 0.0);
        assert!(grad.isfinite().all().int64_value(&[]) == 1);
    }

    #[test]
    fn beta_rsample_gradient_is_unbiased() {
        // d/d alpha E[x] = beta / (alpha + beta)^2, d/d beta E[x] = -alpha / (alpha + beta)^2.
        tch::manual_seed(4);
        let n = 200_000;
        let alpha = Tensor::from_slice(&[2.0f64]).set_requires_grad(true);
        let beta = Tensor::from_slice(&[3.0f64]).set_requires_grad(true);
        let dist = Beta::new(alpha.expand([n], false), beta.expand([n], false));
        dist.rsample_unit().mean(Kind::Double).backward();
        let (ga, gb) = (
            alpha.grad().double_value(&[0]),
            beta.grad().double_value(&[0]),
        );
        assert!((ga - 3.0 / 25.0).abs() < 0.005, "d/dalpha {ga}");
        assert!((gb + 2.0 / 25.0).abs() < 0.005, "d/dbeta {gb}");
    }

    #[test]
    fn normal_kl_cross_entropy_and_entropy_agree() {
        let q = Normal::new(t(&[0.5, -1.0]), t(&[0.7, 2.0]));
        let p = Normal::new(t(&[0.0, 1.0]), t(&[1.3, 0.4]));
        // H(q, p) = H(q) + KL(q || p)
        assert!(close(
            &q.cross_entropy(&p),
            &(q.entropy() + q.kl(&p)),
            1e-12
        ));
        assert!(close(&q.kl(&q), &t(&[0.0, 0.0]), 1e-12));
        // Monte Carlo cross-entropy.
        tch::manual_seed(3);
        let samples = q.rsample_n(400_000);
        let mc = (-p.log_prob(&samples)).mean_dim(0, false, None);
        assert!(close(&mc, &q.cross_entropy(&p), 0.05), "{mc:?}");
    }
}

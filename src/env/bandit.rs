//! The 6-armed truncated-Normal bandit of the paper's Fig. 3 / App. C.3.
//!
//! Arm `i` pays a reward drawn from `T(mu_i, sigma_i^2, m, M)`: a Normal with
//! mean `mu_i` and variance `sigma_i^2`, truncated to `[m, M] = [1, 10]`.
//! Sampling is exact (rejection from the untruncated Normal, never clipping),
//! and every arm knows the closed-form mean and std of its truncated law.
//!
//! # Episodes
//! A bandit has one state. Each pull is a one-step episode that ends in a
//! terminal state (`StepType::Last`, discount 0), so the return `U` of the
//! pair (state, arm) is the reward itself. Because there is only one state,
//! `step` may follow a `Last` directly; `reset` only marks a new episode.
//!
//! # Actions
//! The action is a single number: the arm's index, 0-based (`0.0..=5.0`),
//! as dm_env's scalar `DiscreteArray`. The paper's arm `a_k` is index `k-1`.
//!
//! # Adjusted regret (eq. 28)
//! `rho(T) = T mu* - sum_t mu(a_t) + sum_t lambda(mu(a_t)) sigma(a_t)` with
//! `lambda(mu) = (mu - min_i mu_i) / (max_i mu_i - min_i mu_i)`. We take
//! `mu(a)` and `sigma(a)` to be the moments of the TRUNCATED reward law: they
//! are the arm's true mean and std, the quantities a learner can estimate.
//! `mu*` is read as the best adjusted value `max_a [mu(a) - lambda(mu(a))
//! sigma(a)]`, so that the regret of always pulling the optimal arm is 0
//! (with `mu* = max_a mu(a)` the optimal arm would pay `sigma(a_4) > 0` per
//! step). Under this reading arm 4 (index 3) is optimal and arm 6 is second,
//! as App. C.3 states; the untruncated moments give the same ranking.

use anyhow::{bail, ensure, Context};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::{ActionSpec, Env, ObsArray, Observation, StepType, TimeStep};

/// Lower reward bound `m` of App. C.3.
pub const PAPER_LOW: f64 = 1.0;
/// Upper reward bound `M` of App. C.3.
pub const PAPER_HIGH: f64 = 10.0;
/// `(mu, sigma^2)` of the six arms of App. C.3 (the untruncated Normal's
/// mean and variance), in the paper's order `a_1 .. a_6`.
pub const PAPER_ARMS: [(f64, f64); 6] = [
    (1.0, 1.0),
    (1.0, 3.0),
    (5.0, 3.0),
    (10.0, 0.01),
    (10.0, 2.0),
    (9.9, 0.1),
];
/// The arm that is optimal under eq. 28 (the paper's `a_4`), 0-based.
pub const PAPER_OPTIMAL_ARM: usize = 3;

/// Rejection sampling needs this much mass inside `[low, high]`; below it
/// the expected number of draws per sample (`1 / mass`) would exceed 100.
const MIN_ACCEPTANCE: f64 = 0.01;

/// Standard Normal density.
pub fn std_normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Upper tail `Q(x) = P(Z > x)` of the standard Normal, to about 1e-15
/// relative accuracy: the Taylor series of `Phi` near 0, and the continued
/// fraction `Q(x) = phi(x) / (x + 1/(x + 2/(x + 3/(x + ...))))` in the tails.
pub fn std_normal_sf(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x.abs() <= 3.0 {
        // Phi(x) = 1/2 + phi(x) * sum_n x^(2n+1) / (1*3*...*(2n+1))
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= x * x / (2.0 * n + 1.0);
            sum += term;
        }
        0.5 - std_normal_pdf(x) * sum
    } else if x > 0.0 {
        // Evaluated from the tail end; 300 levels converge for x > 3.
        let mut denom = x;
        for k in (1..=300).rev() {
            denom = x + k as f64 / denom;
        }
        std_normal_pdf(x) / denom
    } else {
        1.0 - std_normal_sf(-x)
    }
}

/// Standard Normal CDF `Phi(x)`.
pub fn std_normal_cdf(x: f64) -> f64 {
    std_normal_sf(-x)
}

/// A Normal with mean `mu` and std `sigma`, truncated to `[low, high]`.
#[derive(Debug, Clone)]
pub struct TruncatedNormal {
    /// Mean of the untruncated Normal.
    pub mu: f64,
    /// Std of the untruncated Normal.
    pub sigma: f64,
    pub low: f64,
    pub high: f64,
    normal: Normal<f64>,
}

impl TruncatedNormal {
    /// Errors when the parameters are not finite, `sigma <= 0`, `low >= high`,
    /// or when `[low, high]` holds under 1% of the Normal's mass.
    pub fn new(mu: f64, sigma: f64, low: f64, high: f64) -> anyhow::Result<Self> {
        ensure!(
            mu.is_finite() && sigma.is_finite() && low.is_finite() && high.is_finite(),
            "truncated Normal: parameters must be finite (mu {mu}, sigma {sigma}, bounds [{low}, {high}])"
        );
        ensure!(
            sigma > 0.0,
            "truncated Normal: sigma must be > 0, got {sigma}"
        );
        ensure!(
            low < high,
            "truncated Normal: need low < high, got [{low}, {high}]"
        );
        let normal = Normal::new(mu, sigma).context("truncated Normal: building the Normal")?;
        let dist = TruncatedNormal {
            mu,
            sigma,
            low,
            high,
            normal,
        };
        let mass = dist.mass();
        ensure!(
            mass >= MIN_ACCEPTANCE,
            "truncated Normal N({mu}, {sigma}^2) keeps only {mass:.2e} of its mass in [{low}, {high}]; \
             exact rejection sampling needs at least {MIN_ACCEPTANCE}"
        );
        Ok(dist)
    }

    /// Standardised bounds `(alpha, beta) = ((low - mu)/sigma, (high - mu)/sigma)`.
    fn standard_bounds(&self) -> (f64, f64) {
        (
            (self.low - self.mu) / self.sigma,
            (self.high - self.mu) / self.sigma,
        )
    }

    /// `Z = Phi(beta) - Phi(alpha)`, the mass the truncation keeps; computed
    /// on the upper tail when both bounds lie above the mean, so that no
    /// digits cancel.
    pub fn mass(&self) -> f64 {
        let (alpha, beta) = self.standard_bounds();
        if alpha > 0.0 {
            std_normal_sf(alpha) - std_normal_sf(beta)
        } else {
            std_normal_cdf(beta) - std_normal_cdf(alpha)
        }
    }

    /// Closed-form mean `mu + sigma (phi(alpha) - phi(beta)) / Z`.
    pub fn mean(&self) -> f64 {
        let (alpha, beta) = self.standard_bounds();
        self.mu + self.sigma * (std_normal_pdf(alpha) - std_normal_pdf(beta)) / self.mass()
    }

    /// Closed-form variance
    /// `sigma^2 [1 + (alpha phi(alpha) - beta phi(beta))/Z - ((phi(alpha) - phi(beta))/Z)^2]`.
    pub fn variance(&self) -> f64 {
        let (alpha, beta) = self.standard_bounds();
        let z = self.mass();
        let (pa, pb) = (std_normal_pdf(alpha), std_normal_pdf(beta));
        // alpha * phi(alpha) is 0 * finite when phi underflows; keep it 0.
        let edge = |x: f64, p: f64| if p == 0.0 { 0.0 } else { x * p };
        let shift = (pa - pb) / z;
        self.sigma * self.sigma * (1.0 + (edge(alpha, pa) - edge(beta, pb)) / z - shift * shift)
    }

    /// Closed-form std of the truncated law.
    pub fn std(&self) -> f64 {
        self.variance().max(0.0).sqrt()
    }

    /// One exact sample: draw from the Normal until it lands in `[low, high]`.
    pub fn sample<R: rand::Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        loop {
            let x = self.normal.sample(rng);
            if x >= self.low && x <= self.high {
                return x;
            }
        }
    }
}

/// The bandit environment. Seeded: the same seed gives the same rewards.
#[derive(Debug, Clone)]
pub struct Bandit {
    arms: Vec<TruncatedNormal>,
    rng: StdRng,
    seed: u64,
}

impl Bandit {
    /// The bandit of App. C.3: six arms on `[1, 10]`.
    pub fn paper(seed: u64) -> Self {
        Self::new(&PAPER_ARMS, PAPER_LOW, PAPER_HIGH, seed)
            .expect("the paper's arms are valid truncated Normals")
    }

    /// A bandit whose arm `i` is `T(mu_i, variance_i, low, high)`; `arms`
    /// holds `(mu_i, variance_i)` of the untruncated Normals.
    pub fn new(arms: &[(f64, f64)], low: f64, high: f64, seed: u64) -> anyhow::Result<Self> {
        ensure!(
            arms.len() >= 2,
            "bandit: need at least 2 arms, got {}",
            arms.len()
        );
        let arms = arms
            .iter()
            .enumerate()
            .map(|(i, &(mu, var))| {
                ensure!(var > 0.0, "bandit arm {i}: variance must be > 0, got {var}");
                TruncatedNormal::new(mu, var.sqrt(), low, high)
                    .with_context(|| format!("bandit arm {i}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Bandit {
            arms,
            rng: StdRng::seed_from_u64(seed),
            seed,
        })
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn num_arms(&self) -> usize {
        self.arms.len()
    }

    /// The arms' reward laws, in order.
    pub fn arms(&self) -> &[TruncatedNormal] {
        &self.arms
    }

    /// Closed-form mean of each arm's truncated reward law.
    pub fn true_means(&self) -> Vec<f64> {
        self.arms.iter().map(TruncatedNormal::mean).collect()
    }

    /// Closed-form std of each arm's truncated reward law.
    pub fn true_stds(&self) -> Vec<f64> {
        self.arms.iter().map(TruncatedNormal::std).collect()
    }

    /// `lambda(mu(a)) = (mu(a) - min mu) / (max mu - min mu)` per arm (eq. 28).
    pub fn lambdas(&self) -> Vec<f64> {
        let means = self.true_means();
        let lo = means.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = means.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        // All means equal: no arm is "high", so no std is charged.
        let span = hi - lo;
        means
            .iter()
            .map(|m| if span > 0.0 { (m - lo) / span } else { 0.0 })
            .collect()
    }

    /// The adjusted value `mu(a) - lambda(mu(a)) sigma(a)` whose maximum is
    /// `mu*` of eq. 28.
    pub fn adjusted_values(&self) -> Vec<f64> {
        let (means, stds) = (self.true_means(), self.true_stds());
        self.lambdas()
            .iter()
            .zip(means.iter().zip(&stds))
            .map(|(l, (m, s))| m - l * s)
            .collect()
    }

    /// Per-step adjusted regret of each arm, `mu* - mu(a) + lambda(mu(a)) sigma(a)`
    /// (eq. 28); summing it over the pulls gives `rho(T)`.
    pub fn adjusted_regrets(&self) -> Vec<f64> {
        let values = self.adjusted_values();
        let best = values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        values.iter().map(|v| best - v).collect()
    }

    /// The arm with the lowest adjusted regret (0-based).
    pub fn optimal_arm(&self) -> usize {
        let regrets = self.adjusted_regrets();
        (0..regrets.len())
            .min_by(|&a, &b| regrets[a].total_cmp(&regrets[b]))
            .unwrap_or(0)
    }

    /// `rho(T)` of eq. 28 for a sequence of pulled arms.
    pub fn cumulative_regret(&self, pulls: &[usize]) -> anyhow::Result<f64> {
        let regrets = self.adjusted_regrets();
        pulls
            .iter()
            .map(|&a| regrets.get(a).copied().with_context(|| self.arm_error(a)))
            .sum()
    }

    fn arm_error(&self, arm: usize) -> String {
        format!(
            "bandit: arm {arm} out of range, the bandit has arms 0..={}",
            self.arms.len() - 1
        )
    }

    /// Pulls one arm (0-based) and returns its reward.
    pub fn pull(&mut self, arm: usize) -> anyhow::Result<f64> {
        let Some(dist) = self.arms.get(arm) else {
            bail!(self.arm_error(arm))
        };
        Ok(dist.sample(&mut self.rng))
    }

    fn observation() -> Observation {
        Observation {
            fields: vec![(
                "state".to_string(),
                ObsArray {
                    shape: vec![1],
                    data: vec![0.0],
                },
            )],
            pixels: None,
        }
    }
}

impl Env for Bandit {
    fn name(&self) -> &str {
        "bandit"
    }

    /// One number, the arm index in `0..=num_arms-1`.
    fn action_spec(&self) -> ActionSpec {
        ActionSpec {
            minimum: vec![0.0],
            maximum: vec![(self.arms.len() - 1) as f64],
        }
    }

    /// The single state, as a constant `state: [1]` field (bsuite's bandit
    /// shows a constant observation too).
    fn observation_fields(&self) -> Vec<(String, Vec<usize>)> {
        vec![("state".to_string(), vec![1])]
    }

    fn reset(&mut self) -> anyhow::Result<TimeStep> {
        Ok(TimeStep {
            step_type: StepType::First,
            reward: None,
            discount: 1.0,
            observation: Self::observation(),
        })
    }

    /// Pulls arm `action[0]`; a one-step episode (see the module docs).
    fn step(&mut self, action: &[f64]) -> anyhow::Result<TimeStep> {
        ensure!(
            action.len() == 1,
            "bandit: action must have 1 element (the arm index), got {}",
            action.len()
        );
        let a = action[0];
        ensure!(a.is_finite(), "bandit: action must be finite, got {a}");
        ensure!(
            a.fract() == 0.0 && a >= 0.0 && (a as usize) < self.arms.len(),
            "bandit: action must be an arm index 0..={}, got {a}",
            self.arms.len() - 1
        );
        let reward = self.pull(a as usize)?;
        Ok(TimeStep {
            step_type: StepType::Last,
            reward: Some(reward),
            discount: 0.0,
            observation: Self::observation(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_matches_reference_values() {
        // Reference values from scipy.stats.norm.cdf.
        let cases = [
            (0.0, 0.5),
            (1.0, 0.8413447460685429),
            (-1.0, 0.15865525393145707),
            (0.5, 0.6914624612740131),
            (-3.0, 0.0013498980316300933),
            (-5.0, 2.866515718791933e-7),
            (-10.0, 7.61985302416047e-24),
        ];
        for (x, want) in cases {
            let got = std_normal_cdf(x);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "Phi({x}) = {got}, want {want}"
            );
        }
    }

    #[test]
    fn truncated_moments_of_half_normal() {
        // N(0,1) truncated to [0, inf-ish): mean sqrt(2/pi), var 1 - 2/pi.
        let d = TruncatedNormal::new(0.0, 1.0, 0.0, 40.0).unwrap();
        let pi = std::f64::consts::PI;
        assert!((d.mean() - (2.0 / pi).sqrt()).abs() < 1e-12);
        assert!((d.variance() - (1.0 - 2.0 / pi)).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_arms_and_actions() {
        assert!(TruncatedNormal::new(0.0, 0.0, 0.0, 1.0).is_err());
        assert!(TruncatedNormal::new(0.0, 1.0, 1.0, 1.0).is_err());
        assert!(TruncatedNormal::new(0.0, 1.0, 50.0, 60.0).is_err());
        let mut b = Bandit::paper(0);
        for bad in [
            vec![],
            vec![0.0, 1.0],
            vec![6.0],
            vec![-1.0],
            vec![1.5],
            vec![f64::NAN],
        ] {
            let err = b.step(&bad).unwrap_err().to_string();
            assert!(err.contains("bandit"), "{err}");
        }
        assert!(b.pull(6).unwrap_err().to_string().contains("0..=5"));
    }
}

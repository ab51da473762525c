//! Likelihood models (utility transforms) and risk functionals.
//!
//! In the bound of eq. 9 the optimality likelihood is `p(O=1|U) ∝ u(U)` for a
//! positive, increasing `u`. Jensen's inequality turns the return term into
//! `J_U = E_q[log u(U_hat)]` over reparameterised H-step returns, so a
//! likelihood model enters the loss only through `log u`. The paper's choice
//! `u = exp` gives `J_U = E[U]` (up to the constant `U_max`).
//!
//! Two roles are kept apart:
//! - a **likelihood** ([`Utility`], or any [`LogUtility`]) is what the policy
//!   optimises through `J_U`;
//! - a **risk functional** maps a whole return distribution to a number, for
//!   analysis and the REPL: the exact criterion `log E_p[u(U)]` (eq. 18,
//!   Fig. 2) of a likelihood, and the entropic risk
//!   `(1/beta) log E[exp(beta U)]`.

use super::distributions::Normal;
use anyhow::{bail, Result};
use tch::Tensor;

/// Anything that gives `log u(U)` elementwise for a batch of returns, with
/// autograd. Built-in utilities implement it; so does the script layer's
/// wrapper around a Rhai closure.
pub trait LogUtility {
    /// `log u(U)`, elementwise, differentiable in `returns`.
    fn log_utility(&self, returns: &Tensor) -> Result<Tensor>;
    /// A short human-readable name, e.g. `logistic(k=1, c=0)`.
    fn name(&self) -> String;
}

/// The built-in likelihood models `p(O=1|U) ∝ u(U)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Utility {
    /// `u(U) = exp(U)`, the paper's eq. 8: `log u = U`, so `J_U = E[U]`.
    /// Its exact criterion `log E[exp U]` is risk-seeking (mean + var/2 for
    /// a Normal); through the Jensen bound the policy sees the mean only.
    Exp,
    /// `u(U) = exp(U / temperature)`: `log u = U / temperature`. A low
    /// temperature weights returns more strongly against both KL terms.
    ExpTemperature {
        /// Temperature (> 0).
        temperature: f64,
    },
    /// `u(U) = sigmoid(k (U - c))`: bounded by 1, so `p(O=1|U)` is a proper
    /// probability. `log u = -softplus(-k (U - c))` is concave, so by Jensen
    /// a spread of returns lowers `J_U`: the agent avoids risk. Far below
    /// `c` it behaves like `exp` with temperature `1/k`; far above it
    /// saturates (returns beyond `c` stop paying).
    Logistic {
        /// Slope (> 0).
        k: f64,
        /// Midpoint: the return at which `u = 1/2`.
        c: f64,
    },
    /// `u(U) = softplus(k (U - c)) / k`, a smooth "hockey stick". Far below
    /// `c` it is `exp(k (U - c)) / k` (the paper's likelihood at temperature
    /// `1/k`); far above it is linear, `U - c`, so `log u = log(U - c)` is
    /// the log (Kelly, CRRA with relative risk aversion 1) utility: risk
    /// neutral in the log domain below the reference point `c` and risk
    /// averse above it, without the hard saturation of `logistic`.
    Softplus {
        /// Sharpness (> 0).
        k: f64,
        /// Reference point.
        c: f64,
    },
}

impl Utility {
    /// Checks the parameters (positive slopes and temperatures).
    pub fn validate(&self) -> Result<()> {
        let positive = |what: &str, v: f64| -> Result<()> {
            if !(v.is_finite() && v > 0.0) {
                bail!(
                    "utility {}: {what} must be a positive finite number, got {v}",
                    self.name()
                );
            }
            Ok(())
        };
        match *self {
            Utility::Exp => Ok(()),
            Utility::ExpTemperature { temperature } => positive("temperature", temperature),
            Utility::Logistic { k, c } | Utility::Softplus { k, c } => {
                positive("k", k)?;
                if !c.is_finite() {
                    bail!("utility {}: c must be finite, got {c}", self.name());
                }
                Ok(())
            }
        }
    }

    /// `log u(U)` for the built-in transforms (eq. 9).
    pub fn log_u(&self, returns: &Tensor) -> Tensor {
        match *self {
            Utility::Exp => returns.shallow_clone(),
            Utility::ExpTemperature { temperature } => returns / temperature,
            // log sigmoid(z) = -softplus(-z), stable for large |z|.
            Utility::Logistic { k, c } => -((returns - c) * -k).softplus(),
            // log(softplus(z) / k); softplus(z) > 0 always, but underflows to
            // 0 for z << 0, where log softplus(z) ~ z: use that branch there.
            Utility::Softplus { k, c } => {
                let z = (returns - c) * k;
                let small = z.lt(-20.0);
                let safe = z.clamp_min(-20.0).softplus().log();
                z.where_self(&small, &safe) - k.ln()
            }
        }
    }

    /// The closed form of the exact criterion `log E_p[u(U)]` for a Normal
    /// `p`, where one exists: `mu/T + sigma^2 / (2 T^2)` for `exp` with
    /// temperature `T` (T = 1 for `exp`).
    pub fn criterion_closed_form(&self, dist: &Normal) -> Option<Tensor> {
        let temperature = match *self {
            Utility::Exp => 1.0,
            Utility::ExpTemperature { temperature } => temperature,
            _ => return None,
        };
        Some(&dist.mean / temperature + dist.std.square() / (2.0 * temperature * temperature))
    }

    /// What this transform is, for the script docs: every built-in is a
    /// likelihood model used inside `J_U`.
    pub fn role(&self) -> &'static str {
        "likelihood"
    }
}

impl LogUtility for Utility {
    fn log_utility(&self, returns: &Tensor) -> Result<Tensor> {
        Ok(self.log_u(returns))
    }

    fn name(&self) -> String {
        match *self {
            Utility::Exp => "exp".to_string(),
            Utility::ExpTemperature { temperature } => format!("exp(temperature={temperature})"),
            Utility::Logistic { k, c } => format!("logistic(k={k}, c={c})"),
            Utility::Softplus { k, c } => format!("softplus(k={k}, c={c})"),
        }
    }
}

/// Monte Carlo estimate of `log E_p[u(U)]` from samples of `U` stacked
/// along dimension 0: `logsumexp_n(log u(U_n)) - log n` (eq. 18).
pub fn criterion_from_samples(samples: &Tensor, utility: &dyn LogUtility) -> Result<Tensor> {
    let n = samples.size().first().copied().unwrap_or(0);
    if n < 1 {
        bail!(
            "criterion: need at least one return sample, got shape {:?}",
            samples.size()
        );
    }
    let log_u = utility.log_utility(samples)?;
    if log_u.size() != samples.size() {
        bail!(
            "utility {} returned shape {:?} for returns of shape {:?}; it must be elementwise",
            utility.name(),
            log_u.size(),
            samples.size()
        );
    }
    Ok(log_u.logsumexp([0], false) - (n as f64).ln())
}

/// The exact optimality criterion `log E_p[u(U)]` (eq. 18, Fig. 2) of a
/// built-in utility under a Normal return distribution: the closed form
/// where one exists, else a Monte Carlo estimate with `samples` draws.
pub fn exact_criterion(dist: &Normal, utility: &Utility, samples: i64) -> Result<Tensor> {
    utility.validate()?;
    match utility.criterion_closed_form(dist) {
        Some(closed) => Ok(closed),
        None => criterion_monte_carlo(dist, utility, samples),
    }
}

/// The Monte Carlo criterion `log E_p[u(U)]` for any utility (a script
/// closure included) with `samples` draws from `dist`.
pub fn criterion_monte_carlo(
    dist: &Normal,
    utility: &dyn LogUtility,
    samples: i64,
) -> Result<Tensor> {
    if samples < 1 {
        bail!("criterion: samples must be at least 1, got {samples}");
    }
    criterion_from_samples(&dist.rsample_n(samples), utility)
}

/// The entropic risk `(1/beta) log E_p[exp(beta U)]` of a Normal, in closed
/// form `mu + beta sigma^2 / 2`. `beta > 0` seeks risk, `beta < 0` avoids it,
/// and `beta = 0` is the mean (the limit). A risk functional, not a
/// likelihood: for `beta < 0`, `exp(beta U)` is decreasing.
pub fn entropic_risk(dist: &Normal, beta: f64) -> Result<Tensor> {
    if !beta.is_finite() {
        bail!("entropic risk: beta must be finite, got {beta}");
    }
    Ok(&dist.mean + dist.std.square() * (beta / 2.0))
}

/// The entropic risk estimated from return samples along dimension 0, for
/// distributions without a closed form.
pub fn entropic_risk_from_samples(samples: &Tensor, beta: f64) -> Result<Tensor> {
    if !beta.is_finite() {
        bail!("entropic risk: beta must be finite, got {beta}");
    }
    let n = samples.size().first().copied().unwrap_or(0);
    if n < 1 {
        bail!(
            "entropic risk: need at least one sample, got shape {:?}",
            samples.size()
        );
    }
    if beta == 0.0 {
        return Ok(samples.mean_dim(0, false, None));
    }
    Ok(((samples * beta).logsumexp([0], false) - (n as f64).ln()) / beta)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normal(mean: &[f64], std: &[f64]) -> Normal {
        Normal::new(Tensor::from_slice(mean), Tensor::from_slice(std))
    }

    fn max_abs(t: &Tensor) -> f64 {
        t.abs().max().double_value(&[])
    }

    #[test]
    fn exact_criterion_exp_closed_form_matches_monte_carlo() {
        tch::manual_seed(10);
        let dist = normal(&[0.5, -1.0, 2.0], &[0.3, 1.0, 0.7]);
        for utility in [Utility::Exp, Utility::ExpTemperature { temperature: 2.0 }] {
            let closed = exact_criterion(&dist, &utility, 0).unwrap();
            let mc = criterion_monte_carlo(&dist, &utility, 400_000).unwrap();
            assert!(
                max_abs(&(&closed - &mc)) < 0.02,
                "{}: {closed:?} vs {mc:?}",
                utility.name()
            );
        }
        // mu + sigma^2 / 2 by hand
        let closed = exact_criterion(&dist, &Utility::Exp, 0).unwrap();
        assert!((closed.double_value(&[1]) - (-1.0 + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn logistic_criterion_is_below_its_mean_utility() {
        // Concave log u: Jensen puts E[log u] below log E[u]; and the exact
        // criterion of a wider distribution with the same mean is lower.
        tch::manual_seed(11);
        let utility = Utility::Logistic { k: 1.0, c: 0.0 };
        let narrow = exact_criterion(&normal(&[1.0], &[0.1]), &utility, 200_000).unwrap();
        let wide = exact_criterion(&normal(&[1.0], &[3.0]), &utility, 200_000).unwrap();
        assert!(wide.double_value(&[0]) < narrow.double_value(&[0]));
        let samples = normal(&[1.0], &[3.0]).rsample_n(200_000);
        let jensen = utility.log_u(&samples).mean_dim(0, false, None);
        assert!(jensen.double_value(&[0]) < wide.double_value(&[0]));
    }

    #[test]
    fn log_u_values_and_stability() {
        let u = Tensor::from_slice(&[-100.0f64, -1.0, 0.0, 2.0, 100.0]);
        let logistic = Utility::Logistic { k: 2.0, c: 0.5 }.log_u(&u);
        let expect = ((&u - 0.5) * 2.0).sigmoid().log();
        // the direct formula underflows at -100; compare where it is finite
        assert!(max_abs(&(logistic.narrow(0, 1, 4) - expect.narrow(0, 1, 4))) < 1e-9);
        assert!(logistic.isfinite().all().int64_value(&[]) == 1);
        let softplus = Utility::Softplus { k: 1.5, c: 1.0 }.log_u(&u);
        let direct = ((&u - 1.0) * 1.5).softplus().log() - 1.5f64.ln();
        assert!(max_abs(&(softplus.narrow(0, 1, 4) - direct.narrow(0, 1, 4))) < 1e-9);
        assert!(softplus.isfinite().all().int64_value(&[]) == 1);
        // far above c: log(U - c)
        assert!((softplus.double_value(&[4]) - 99.0f64.ln()).abs() < 1e-9);
        assert_eq!(Utility::Exp.log_u(&u).double_value(&[3]), 2.0);
        // every built-in is increasing
        for utility in [
            Utility::Exp,
            Utility::ExpTemperature { temperature: 0.5 },
            Utility::Logistic { k: 1.0, c: 0.0 },
            Utility::Softplus { k: 1.0, c: 0.0 },
        ] {
            let log_u = utility.log_u(&u);
            let steps = log_u.narrow(0, 1, 4) - log_u.narrow(0, 0, 4);
            assert!(
                steps.min().double_value(&[]) > 0.0,
                "{} not increasing",
                utility.name()
            );
        }
    }

    #[test]
    fn entropic_risk_both_signs_match_monte_carlo() {
        tch::manual_seed(12);
        let dist = normal(&[1.0, -0.5], &[0.5, 1.2]);
        let samples = dist.rsample_n(400_000);
        for beta in [-1.0, -0.3, 0.0, 0.4, 1.0] {
            let closed = entropic_risk(&dist, beta).unwrap();
            let mc = entropic_risk_from_samples(&samples, beta).unwrap();
            assert!(
                max_abs(&(&closed - &mc)) < 0.03,
                "beta {beta}: {closed:?} vs {mc:?}"
            );
        }
        let averse = entropic_risk(&dist, -1.0).unwrap();
        assert!(max_abs(&(&averse - (&dist.mean - dist.std.square() / 2.0))) < 1e-12);
        assert!(entropic_risk(&dist, f64::NAN).is_err());
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(Utility::Logistic { k: 0.0, c: 0.0 }.validate().is_err());
        assert!(Utility::ExpTemperature { temperature: -1.0 }
            .validate()
            .is_err());
        assert!(Utility::Softplus {
            k: 1.0,
            c: f64::INFINITY
        }
        .validate()
        .is_err());
        let dist = normal(&[0.0], &[1.0]);
        let err = exact_criterion(&dist, &Utility::Logistic { k: 1.0, c: 0.0 }, 0).unwrap_err();
        assert!(err.to_string().contains("samples"), "{err}");
    }
}

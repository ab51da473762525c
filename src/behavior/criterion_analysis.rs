//! The criterion analysis of the paper's Fig. 2 (App. C.1).
//!
//! At a batch of points (x, a), with the return distribution p_psi(U|x,a):
//! - the optimality criterion `E_p[exp U]` (eq. 18 with u = exp), estimated
//!   from `samples` draws per point as App. C.1 does;
//! - the transformed mean `exp Q(x,a)`, with `Q = E_p[U]`;
//!
//! both normalised by `exp U_max` so they lie in [0, 1]. Points are sorted
//! by the transformed mean (Fig. 2, top). Then, in consecutive bins of
//! `bin` points of that order (similar means, varying std), the Pearson
//! correlation of the std with each criterion (Fig. 2, bottom).

use anyhow::{ensure, Result};
use tch::{Kind, Tensor};

/// One evaluation of the analysis on a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct CriterionAnalysis {
    /// `exp(Q - U_max)` per point, ascending.
    pub transformed_mean: Vec<f64>,
    /// `E_p[exp(U - U_max)]` per point, in the same order.
    pub criterion: Vec<f64>,
    /// The std of p_psi(U|x,a) per point, in the same order.
    pub std: Vec<f64>,
    /// `r(std, criterion)` in each bin that has a defined correlation.
    pub r_std_criterion: Vec<f64>,
    /// `r(std, transformed mean)` in each bin that has a defined correlation.
    pub r_std_mean: Vec<f64>,
}

/// Runs the analysis on Normal return distributions `mean`, `std` (any
/// shape, flattened), drawing `samples` returns per point from libtorch's
/// current generator. `U_max` is the largest log-criterion of the batch,
/// so the best point's criterion is 1.
pub fn analyse(mean: &Tensor, std: &Tensor, samples: i64, bin: usize) -> Result<CriterionAnalysis> {
    let mean = mean.to_kind(Kind::Double).reshape([-1]);
    let std = std.to_kind(Kind::Double).reshape([-1]);
    let n = mean.size()[0];
    ensure!(n > 0, "criterion analysis: the batch is empty");
    ensure!(
        std.size()[0] == n,
        "criterion analysis: {n} means but {} stds",
        std.size()[0]
    );
    ensure!(
        samples > 0,
        "criterion analysis: samples must be positive, got {samples}"
    );
    ensure!(
        bin >= 3,
        "criterion analysis: bins need at least 3 points, got {bin}"
    );
    let draws = &mean + &std * Tensor::randn([samples, n], (Kind::Double, mean.device()));
    // log E_p[exp U] per point, computed as a log-mean-exp (no overflow).
    let log_criterion = draws.logsumexp([0], false) - (samples as f64).ln();
    let u_max = log_criterion.max().double_value(&[]);
    let order = mean.argsort(0, false);
    let pick = |t: &Tensor| -> Vec<f64> {
        Vec::<f64>::try_from(t.index_select(0, &order)).expect("a 1-d double tensor")
    };
    let (log_c, mu, sigma) = (pick(&log_criterion), pick(&mean), pick(&std));
    let mut r_std_criterion = Vec::new();
    let mut r_std_mean = Vec::new();
    for start in (0..mu.len()).step_by(bin) {
        let end = start + bin;
        if end > mu.len() {
            break;
        }
        // Pearson's r is invariant to a positive scale, so each bin is
        // normalised by its own maximum: the same r as normalising by
        // exp U_max, without underflow far below the batch's best point.
        let scaled = |logs: &[f64]| -> Vec<f64> {
            let top = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            logs.iter().map(|l| (l - top).exp()).collect()
        };
        let s = &sigma[start..end];
        if let Some(r) = pearson(s, &scaled(&log_c[start..end])) {
            r_std_criterion.push(r);
        }
        if let Some(r) = pearson(s, &scaled(&mu[start..end])) {
            r_std_mean.push(r);
        }
    }
    Ok(CriterionAnalysis {
        transformed_mean: mu.iter().map(|m| (m - u_max).exp()).collect(),
        criterion: log_c.iter().map(|l| (l - u_max).exp()).collect(),
        std: sigma,
        r_std_criterion,
        r_std_mean,
    })
}

/// Pearson's correlation of `x` and `y`, or None when either is constant.
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let mean = |v: &[f64]| v[..n].iter().sum::<f64>() / n as f64;
    let (mx, my) = (mean(x), mean(y));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (dx, dy) = (x[i] - mx, y[i] - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some(sxy / (sxx * syy).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pearson_matches_known_values() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((pearson(&x, &[2.0, 4.0, 6.0, 8.0, 10.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&x, &[5.0, 4.0, 3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        // numpy.corrcoef([1,2,3,4,5], [2,1,4,3,5])[0,1] = 0.8
        assert!((pearson(&x, &[2.0, 1.0, 4.0, 3.0, 5.0]).unwrap() - 0.8).abs() < 1e-12);
        assert_eq!(pearson(&x, &[1.0; 5]), None);
    }

    /// Equal means, growing std: the criterion (mu + sigma^2/2 in log) rises
    /// with the std, the transformed mean does not move at all.
    #[test]
    fn criterion_tracks_the_std_at_equal_means() {
        tch::manual_seed(0);
        let n = 200;
        let mean = Tensor::full([n], 2.0, (Kind::Double, tch::Device::Cpu))
            + Tensor::arange(n, (Kind::Double, tch::Device::Cpu)) * 1e-6;
        let std = Tensor::linspace(0.1, 1.5, n, (Kind::Double, tch::Device::Cpu))
            .index_select(0, &Tensor::randperm(n, (Kind::Int64, tch::Device::Cpu)));
        let a = analyse(&mean, &std, 4000, 100).unwrap();
        assert_eq!(a.criterion.len(), n as usize);
        assert!(a.transformed_mean.windows(2).all(|w| w[0] <= w[1]));
        assert!(a.criterion.iter().all(|c| (0.0..=1.0 + 1e-12).contains(c)));
        assert_eq!(a.r_std_criterion.len(), 2);
        assert!(
            a.r_std_criterion.iter().all(|r| *r > 0.9),
            "{:?}",
            a.r_std_criterion
        );
        // The means differ by 1e-6 only: their correlation with the std is noise.
        assert!(
            a.r_std_mean.iter().all(|r| r.abs() < 0.5),
            "{:?}",
            a.r_std_mean
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let t = Tensor::zeros([4], (Kind::Double, tch::Device::Cpu));
        assert!(analyse(&t, &t.ones_like(), 0, 3).is_err());
        assert!(analyse(&t, &t.ones_like(), 10, 2).is_err());
        assert!(analyse(
            &t,
            &Tensor::ones([3], (Kind::Double, tch::Device::Cpu)),
            10,
            3
        )
        .is_err());
    }
}

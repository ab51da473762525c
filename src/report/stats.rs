//! The statistics of a report, following rliable (Agarwal et al. 2021,
//! "Deep RL at the edge of the statistical precipice"):
//!
//! - per task: the mean over seeds with a 95% percentile-bootstrap CI;
//! - over tasks: the mean and the median of the per-task means, and the
//!   interquartile mean (IQM) of every run's score, each with a stratified
//!   bootstrap CI (runs resampled within each task).
//!
//! Percentiles interpolate linearly between order statistics (numpy's
//! default), and the IQM trims as `scipy.stats.trim_mean(x, 0.25)` does,
//! which rliable calls: `floor(0.25 n)` values off each end. The bootstrap's
//! generator is seeded (SplitMix64), so a report is reproducible.

use anyhow::{ensure, Result};

/// The arithmetic mean (NaN for no values).
pub fn mean(xs: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let sum = xs.iter().sum::<f64>();
    if sum.is_finite() || xs.iter().any(|x| !x.is_finite()) {
        return sum / n;
    }
    // Finite values whose sum overflows (returns near f64::MAX): the mean
    // of the values scaled into [-1, 1], scaled back.
    let scale = xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    xs.iter().map(|x| x / scale).sum::<f64>() / n * scale
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut s = xs.to_vec();
    s.sort_by(f64::total_cmp);
    s
}

/// The `q`-th percentile (0..=100) of `xs`, interpolating linearly between
/// the closest ranks (numpy's default method).
pub fn percentile(xs: &[f64], q: f64) -> f64 {
    percentile_sorted(&sorted(xs), q)
}

fn percentile_sorted(s: &[f64], q: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let pos = (q / 100.0).clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let t = pos - lo as f64;
    let value = s[lo] + (s[hi] - s[lo]) * t;
    if value.is_finite() || !s[lo].is_finite() || !s[hi].is_finite() {
        return value;
    }
    // `s[hi] - s[lo]` overflowed between two finite values: weigh each end.
    s[lo] * (1.0 - t) + s[hi] * t
}

/// The median (the mean of the two middle values for an even count).
pub fn median(xs: &[f64]) -> f64 {
    percentile(xs, 50.0)
}

/// The mean after cutting `floor(proportion * n)` values off each end of the
/// sorted values, as `scipy.stats.trim_mean(xs, proportion)`.
pub fn trim_mean(xs: &[f64], proportion: f64) -> Result<f64> {
    ensure!(!xs.is_empty(), "trim_mean of no values");
    ensure!(
        (0.0..0.5).contains(&proportion),
        "trim_mean: the proportion {proportion} must be in [0, 0.5)"
    );
    let s = sorted(xs);
    let cut = (proportion * s.len() as f64).floor() as usize;
    Ok(mean(&s[cut..s.len() - cut]))
}

/// The interquartile mean: [`trim_mean`] with 25% off each end.
pub fn iqm(xs: &[f64]) -> f64 {
    trim_mean(xs, 0.25).unwrap_or(f64::NAN)
}

/// A small seeded generator (SplitMix64): the same seed, the same resamples,
/// on every machine.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform index in `0..n` (`n` > 0), by rejection so every index is
    /// equally likely.
    pub fn below(&mut self, n: usize) -> usize {
        let n = n as u64;
        let zone = u64::MAX - u64::MAX % n;
        loop {
            let x = self.next_u64();
            if x < zone {
                return (x % n) as usize;
            }
        }
    }
}

/// A confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

/// The point estimate with its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub value: f64,
    pub ci: Interval,
}

/// The central 95% of the bootstrap replicates.
fn interval_95(mut replicates: Vec<f64>) -> Interval {
    replicates.sort_by(f64::total_cmp);
    Interval {
        lo: percentile_sorted(&replicates, 2.5),
        hi: percentile_sorted(&replicates, 97.5),
    }
}

/// `statistic` of `xs` with a 95% percentile-bootstrap CI from `resamples`
/// resamples of `xs` with replacement.
pub fn bootstrap(
    xs: &[f64],
    statistic: impl Fn(&[f64]) -> f64,
    resamples: usize,
    seed: u64,
) -> Result<Estimate> {
    ensure!(!xs.is_empty(), "bootstrap of no values");
    ensure!(resamples > 0, "bootstrap with no resamples");
    let mut rng = SplitMix64::new(seed);
    let mut sample = vec![0.0; xs.len()];
    let replicates = (0..resamples)
        .map(|_| {
            for v in sample.iter_mut() {
                *v = xs[rng.below(xs.len())];
            }
            statistic(&sample)
        })
        .collect();
    Ok(Estimate {
        value: statistic(xs),
        ci: interval_95(replicates),
    })
}

/// An aggregate over tasks: `scores[task]` holds that task's runs.
pub type Aggregate = fn(&[Vec<f64>]) -> f64;

/// The mean over tasks of each task's mean score (rliable's `aggregate_mean`).
pub fn aggregate_mean(scores: &[Vec<f64>]) -> f64 {
    mean(&scores.iter().map(|t| mean(t)).collect::<Vec<_>>())
}

/// The median over tasks of each task's mean score (rliable's `aggregate_median`).
pub fn aggregate_median(scores: &[Vec<f64>]) -> f64 {
    median(&scores.iter().map(|t| mean(t)).collect::<Vec<_>>())
}

/// The IQM of every run's score over all tasks (rliable's `aggregate_iqm`).
pub fn aggregate_iqm(scores: &[Vec<f64>]) -> f64 {
    iqm(&scores.iter().flatten().copied().collect::<Vec<_>>())
}

/// `aggregate` of `scores` with a 95% stratified-bootstrap CI: each
/// resample draws, within every task, as many runs as it has, with
/// replacement (rliable's `StratifiedBootstrap`).
pub fn stratified_bootstrap(
    scores: &[Vec<f64>],
    aggregate: Aggregate,
    resamples: usize,
    seed: u64,
) -> Result<Estimate> {
    ensure!(
        !scores.is_empty() && scores.iter().all(|t| !t.is_empty()),
        "stratified bootstrap: every task needs at least one run"
    );
    ensure!(resamples > 0, "bootstrap with no resamples");
    let mut rng = SplitMix64::new(seed);
    let mut sample: Vec<Vec<f64>> = scores.iter().map(|t| vec![0.0; t.len()]).collect();
    let replicates = (0..resamples)
        .map(|_| {
            for (task, out) in scores.iter().zip(sample.iter_mut()) {
                for v in out.iter_mut() {
                    *v = task[rng.below(task.len())];
                }
            }
            aggregate(&sample)
        })
        .collect();
    Ok(Estimate {
        value: aggregate(scores),
        ci: interval_95(replicates),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const X: [f64; 11] = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, 5.0, 3.0, 5.0];

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    // The reference values are numpy's and scipy's for the same inputs
    // (np.mean, np.median, np.percentile, scipy.stats.trim_mean).
    #[test]
    fn mean_median_and_percentiles_match_numpy() {
        assert!(close(mean(&X), 4.0));
        assert!(close(median(&X), 4.0));
        assert!(close(percentile(&X, 2.5), 1.0));
        assert!(close(percentile(&X, 97.5), 8.25));
        assert!(close(percentile(&X, 25.0), 2.5));
        let four = [1.0, 2.0, 3.0, 4.0];
        assert!(close(percentile(&four, 2.5), 1.075));
        assert!(close(median(&four), 2.5));
        assert!(close(percentile(&four, 97.5), 3.925));
    }

    #[test]
    fn iqm_trims_as_scipy_trim_mean() {
        // Finite values whose sum overflows still have a finite mean.
        assert_eq!(mean(&[1.7e308, 1.7e308]), 1.7e308);
        assert_eq!(mean(&[1.7e308, -1.7e308]), 0.0);
        assert_eq!(percentile(&[-1.7e308, 1.7e308], 50.0), 0.0);
        // n = 11: floor(2.75) = 2 off each end.
        assert!(close(iqm(&X), 27.0 / 7.0));
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        assert!(close(iqm(&ten), 5.5));
        assert!(close(iqm(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]), 4.5));
        let twelve = [
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 1000.0,
        ];
        assert!(close(iqm(&twelve), 6.5));
        // Under 4 values nothing is cut.
        assert!(close(iqm(&[5.0, 1.0, 3.0]), 3.0));
        assert!(trim_mean(&[], 0.25).is_err());
        assert!(trim_mean(&X, 0.5).is_err());
    }

    #[test]
    fn the_generator_is_splitmix64() {
        // The first outputs of SplitMix64 from seed 0 (Vigna's reference).
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut r = SplitMix64::new(7);
        let mut counts = [0usize; 3];
        for _ in 0..30_000 {
            counts[r.below(3)] += 1;
        }
        assert!(
            counts.iter().all(|&c| (9_500..10_500).contains(&c)),
            "{counts:?}"
        );
    }

    #[test]
    fn bootstrap_ci_of_the_mean() {
        // Constant data: every replicate is the constant.
        let c = bootstrap(&[7.0; 5], mean, 500, 1).unwrap();
        assert_eq!((c.value, c.ci.lo, c.ci.hi), (7.0, 7.0, 7.0));
        // Reproducible from its seed, and another seed differs.
        let a = bootstrap(&X, mean, 2000, 3).unwrap();
        assert_eq!(a, bootstrap(&X, mean, 2000, 3).unwrap());
        assert_ne!(a.ci, bootstrap(&X, mean, 2000, 4).unwrap().ci);
        // A large Normal-ish sample: the CI is mean +- 1.96 sd/sqrt(n).
        let mut rng = SplitMix64::new(11);
        let xs: Vec<f64> = (0..400)
            .map(|_| {
                (0..12)
                    .map(|_| rng.next_u64() as f64 / u64::MAX as f64)
                    .sum::<f64>()
                    - 6.0
            })
            .collect();
        let m = mean(&xs);
        let sd = (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt();
        let half = 1.96 * sd / (xs.len() as f64).sqrt();
        let b = bootstrap(&xs, mean, 4000, 5).unwrap();
        assert!(
            (b.ci.lo - (m - half)).abs() < 0.15 * half,
            "{b:?} vs {m} +- {half}"
        );
        assert!(
            (b.ci.hi - (m + half)).abs() < 0.15 * half,
            "{b:?} vs {m} +- {half}"
        );
        assert!(bootstrap(&[], mean, 10, 0).is_err());
    }

    #[test]
    fn aggregates_over_tasks() {
        let scores = vec![vec![1.0, 3.0], vec![10.0, 20.0, 30.0], vec![5.0]];
        assert!(close(aggregate_mean(&scores), (2.0 + 20.0 + 5.0) / 3.0));
        assert!(close(aggregate_median(&scores), 5.0));
        // All six runs: floor(1.5) = 1 off each end of [1, 3, 5, 10, 20, 30].
        assert!(close(aggregate_iqm(&scores), 38.0 / 4.0));
    }

    #[test]
    fn stratified_bootstrap_resamples_within_tasks() {
        // Each task constant: every replicate equals the estimate.
        let flat = vec![vec![2.0, 2.0], vec![4.0, 4.0, 4.0]];
        let e = stratified_bootstrap(&flat, aggregate_mean, 300, 0).unwrap();
        assert_eq!((e.value, e.ci.lo, e.ci.hi), (3.0, 3.0, 3.0));
        // Within-task resampling never mixes tasks: the mean stays inside the
        // range the per-task extremes allow.
        let scores = vec![vec![0.0, 1.0], vec![100.0, 101.0]];
        let e = stratified_bootstrap(&scores, aggregate_mean, 2000, 9).unwrap();
        assert!(close(e.value, 50.5));
        assert!(
            e.ci.lo >= 50.0 && e.ci.hi <= 51.0 && e.ci.lo < e.ci.hi,
            "{e:?}"
        );
        // An unstratified bootstrap of the pooled runs would spread far wider.
        let pooled = bootstrap(&[0.0, 1.0, 100.0, 101.0], mean, 2000, 9).unwrap();
        assert!(pooled.ci.hi - pooled.ci.lo > 10.0 * (e.ci.hi - e.ci.lo));
        assert_eq!(
            e,
            stratified_bootstrap(&scores, aggregate_mean, 2000, 9).unwrap()
        );
        assert!(stratified_bootstrap(&[vec![]], aggregate_iqm, 10, 0).is_err());
    }
}

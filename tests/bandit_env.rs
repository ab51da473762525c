//! The bandit of App. C.3 matches its definition: exact truncated sampling,
//! closed-form truncated moments, and the adjusted regret of eq. 28.

use drive::env::bandit::{Bandit, PAPER_OPTIMAL_ARM};
use drive::env::{Env, StepType};

/// Truncated means and stds of the six arms from scipy.stats.truncnorm.
const SCIPY_MEANS: [f64; 6] = [
    1.7978845608028653,
    2.381974984422326,
    5.0377678513974455,
    9.920211543919713,
    8.871620834493935,
    9.70771231537567,
];
const SCIPY_STDS: [f64; 6] = [
    0.6028102749890869,
    1.0440919934215933,
    1.658274431848361,
    0.06028102749890869,
    0.8525024589701108,
    0.20927655836089434,
];

#[test]
fn closed_form_moments_match_scipy() {
    let bandit = Bandit::paper(0);
    for (arm, (m, s)) in bandit
        .true_means()
        .iter()
        .zip(bandit.true_stds())
        .enumerate()
    {
        assert!(
            (m - SCIPY_MEANS[arm]).abs() < 1e-10,
            "arm {arm}: mean {m} vs {}",
            SCIPY_MEANS[arm]
        );
        assert!(
            (s - SCIPY_STDS[arm]).abs() < 1e-10,
            "arm {arm}: std {s} vs {}",
            SCIPY_STDS[arm]
        );
    }
}

#[test]
fn samples_stay_in_bounds_and_match_truncated_moments() {
    let mut bandit = Bandit::paper(7);
    let n = 40_000;
    let (means, stds) = (bandit.true_means(), bandit.true_stds());
    for arm in 0..bandit.num_arms() {
        let xs: Vec<f64> = (0..n).map(|_| bandit.pull(arm).unwrap()).collect();
        assert!(
            xs.iter().all(|x| (1.0..=10.0).contains(x)),
            "arm {arm}: a sample left [1, 10]"
        );
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        // 5 standard errors of the mean; the std within 3%.
        let se = stds[arm] / (n as f64).sqrt();
        assert!(
            (mean - means[arm]).abs() < 5.0 * se,
            "arm {arm}: sample mean {mean} vs {}",
            means[arm]
        );
        assert!(
            (var.sqrt() / stds[arm] - 1.0).abs() < 0.03,
            "arm {arm}: sample std {} vs {}",
            var.sqrt(),
            stds[arm]
        );
        // Clipping would pile mass on the bounds; exact truncation never hits them.
        assert!(
            xs.iter().all(|&x| x != 1.0 && x != 10.0),
            "arm {arm}: samples sit on a bound"
        );
    }
}

#[test]
fn arm_four_is_optimal_and_has_zero_regret() {
    let bandit = Bandit::paper(0);
    let regrets = bandit.adjusted_regrets();
    assert_eq!(bandit.optimal_arm(), PAPER_OPTIMAL_ARM);
    assert_eq!(regrets[PAPER_OPTIMAL_ARM], 0.0);
    for (arm, r) in regrets.iter().enumerate() {
        if arm != PAPER_OPTIMAL_ARM {
            assert!(
                *r > 0.05,
                "arm {arm}: regret {r} should be clearly positive"
            );
        }
    }
    // App. C.3: arm 6 is the second best, arm 5 (same untruncated mean as
    // arm 4, larger variance) is worse than both.
    let mut order: Vec<usize> = (0..6).collect();
    order.sort_by(|&a, &b| regrets[a].total_cmp(&regrets[b]));
    assert_eq!(&order[..3], &[3, 5, 4]);
    assert_eq!(
        bandit
            .cumulative_regret(&[PAPER_OPTIMAL_ARM; 1000])
            .unwrap(),
        0.0
    );
    let lambdas = bandit.lambdas();
    assert_eq!(lambdas[0], 0.0);
    assert_eq!(lambdas[3], 1.0);
    // eq. 28 by hand for arm 5.
    let (m, s) = (bandit.true_means(), bandit.true_stds());
    let best = m[3] - s[3];
    let want = best - m[4] + (m[4] - m[0]) / (m[3] - m[0]) * s[4];
    assert!((regrets[4] - want).abs() < 1e-12);
    assert!(bandit.cumulative_regret(&[9]).is_err());
}

#[test]
fn env_interface_and_seeding() {
    let mut a = Bandit::paper(3);
    let mut b = Bandit::paper(3);
    let mut c = Bandit::paper(4);
    assert_eq!(a.action_spec().dim(), 1);
    assert_eq!(a.action_spec().maximum, vec![5.0]);
    assert_eq!(a.reset().unwrap().step_type, StepType::First);
    let ra: Vec<f64> = (0..20)
        .map(|i| a.step(&[(i % 6) as f64]).unwrap().reward.unwrap())
        .collect();
    let rb: Vec<f64> = (0..20)
        .map(|i| b.step(&[(i % 6) as f64]).unwrap().reward.unwrap())
        .collect();
    let rc: Vec<f64> = (0..20)
        .map(|i| c.step(&[(i % 6) as f64]).unwrap().reward.unwrap())
        .collect();
    assert_eq!(ra, rb);
    assert_ne!(ra, rc);
    let ts = a.step(&[3.0]).unwrap();
    assert!(ts.last());
    assert_eq!(ts.discount, 0.0);
    assert_eq!(ts.observation.fields[0].0, "state");
}

// The bandit of Fig. 3 / App. C.3 matches its definition.
let b = bandit(#{seed: 11});
assert(b.arms == 6, "six arms");
let means = b.true_means();
let stds = b.true_stds();
// scipy.stats.truncnorm moments of the six arms on [1, 10].
let want_means = [1.7978845608028653, 2.381974984422326, 5.0377678513974455,
                  9.920211543919713, 8.871620834493935, 9.70771231537567];
let want_stds = [0.6028102749890869, 1.0440919934215933, 1.658274431848361,
                 0.06028102749890869, 0.8525024589701108, 0.20927655836089434];
for i in 0..6 {
    assert_close(means[i], want_means[i], 1e-9);
    assert_close(stds[i], want_stds[i], 1e-9);
}
// Sample moments within 5 standard errors; rewards inside [1, 10].
let n = 4000;
for arm in 0..6 {
    let s = 0.0; let s2 = 0.0;
    for i in 0..n {
        let r = b.pull(arm);
        assert(r >= 1.0 && r <= 10.0, `arm ${arm}: reward ${r} outside [1, 10]`);
        s += r; s2 += r * r;
    }
    let m = s / n;
    let sd = (s2 / n - m * m).sqrt();
    let se = stds[arm] / n.to_float().sqrt();
    assert(abs(m - means[arm]) < 5.0 * se, `arm ${arm}: sample mean ${m} vs ${means[arm]}`);
    assert(abs(sd - stds[arm]) < 0.1 * stds[arm], `arm ${arm}: sample std ${sd} vs ${stds[arm]}`);
}
// Eq. 28: the optimal arm is a_4 (index 3) with zero regret; a_6 is second.
assert(b.optimal_arm == 3, "optimal arm");
assert(b.adjusted_regret(3) == 0.0, "zero regret for the optimal arm");
let lam = b.lambdas();
for i in 0..6 {
    let best = means[3] - lam[3] * stds[3];
    assert_close(b.adjusted_regret(i), best - (means[i] - lam[i] * stds[i]), 1e-12);
}
let second = 0; let low = 1e9;
for i in 0..6 { if i != 3 && b.adjusted_regret(i) < low { low = b.adjusted_regret(i); second = i; } }
assert(second == 5, `second-best arm is a_6, got index ${second}`);
assert_close(b.cumulative_regret([3, 5, 0]), b.adjusted_regret(5) + b.adjusted_regret(0), 1e-12);
// Seeded: the same seed, the same draws.
let x = bandit(#{seed: 2}); let y = bandit(#{seed: 2});
for i in 0..10 { assert(x.pull(i % 6) == y.pull(i % 6), "same seed, same rewards"); }
// As an environment: one-step episodes.
let t = x.reset();
assert(t.first && t.obs.shape == [1], "bandit reset");
let t = x.step(3);
assert(t.last && t.discount == 0.0 && t.reward >= 1.0 && t.reward <= 10.0, "bandit step");
assert_err(|| x.pull(6), "out of range");
assert_err(|| x.pull(-1), "out of range");
assert_err(|| x.step(2.5), "arm index");
assert_err(|| bandit(#{sed: 1}), "unknown option");

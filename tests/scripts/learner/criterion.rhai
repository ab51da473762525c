// Risk functionals: the exact criterion log E_p[u(U)] (eq. 18) in closed form
// for exp matches Monte Carlo (through a script utility, which has no closed
// form); the entropic risk for both signs of beta.
let d = #{mean: 1.0, std: 0.5};
let exact = criterion(d, utility("exp"));
assert_close(exact, 1.0 + 0.25 / 2.0, 1e-12);
let mc = criterion(d, utility(|u| u), 200000);
assert_close(mc, exact, 0.01);
// with temperature T: mu/T + sigma^2 / (2 T^2)
assert_close(criterion(d, utility("exp", #{temperature: 2.0})), 0.5 + 0.25 / 8.0, 1e-12);
// tensors in, tensor out
let dt = #{mean: tensor([0.0, 1.0]), std: tensor([1.0, 2.0])};
assert_close(criterion(dt, utility("exp")), tensor([0.5, 3.0]), 1e-6);
// the logistic criterion is risk averse: wider is lower at the same mean
let lo = utility("logistic", #{k: 1.0, c: 0.0});
assert(criterion(#{mean: 1.0, std: 3.0}, lo) < criterion(#{mean: 1.0, std: 0.1}, lo), "risk averse");

// Entropic risk: mu + beta sigma^2 / 2, either sign.
assert_close(entropic_risk(d, 1.0), 1.125, 1e-12);
assert_close(entropic_risk(d, -1.0), 0.875, 1e-12);
assert_close(entropic_risk(d, 0.0), 1.0, 1e-12);
let samples = randn([200000]) * 0.5 + 1.0;
assert_close(entropic_risk(samples, -1.0), 0.875, 0.01);
assert_close(entropic_risk(samples, 1.0), 1.125, 0.01);
assert_err(|| criterion(#{mean: 1.0}, utility("exp")), "std");
assert_err(|| entropic_risk(#{mean: 1.0, std: -1.0}, 1.0), "non-negative");

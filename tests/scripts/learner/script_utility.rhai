// A script-defined likelihood gives the same loss AND gradients as the
// built-in it imitates: log u values and d log u / dU directly, then a whole
// behavior step (same seed, same starts) with each.
import "_tiny" as t;

// exp with temperature 2 vs |u| u / 2.
let builtin = utility("exp", #{temperature: 2.0});
let scripted = utility(|u| u / 2.0, "half");
assert_eq(scripted.name, "half");
assert_eq(scripted.role, "likelihood");
let x = randn([7]).requires_grad(true);
builtin.log_u(x).sum().backward();
let g_builtin = x.grad;
x.zero_grad();
scripted.log_u(x).sum().backward();
assert_close(x.grad, g_builtin, 0.0);
assert_close(scripted.log_u(x), builtin.log_u(x), 0.0);

// logistic(k, c): log sigmoid(k (U - c)) = -softplus(-k (U - c)).
let k = 1.5; let c = 0.2;
let lb = utility("logistic", #{k: k, c: c});
let ls = utility(|u| -softplus((u - c) * (-k)));
let y = (randn([9]) * 3.0).requires_grad(true);
lb.log_u(y).sum().backward();
let gy = y.grad;
y.zero_grad();
ls.log_u(y).sum().backward();
assert_close(y.grad, gy, 1e-6);
assert_close(ls.log_u(y), lb.log_u(y), 1e-6);

// Whole behavior steps: identical terms, gradient norms and parameters.
let wm = t::tiny_wm(4);
let starts = wm.train_step(t::tiny_batch(3, 4)).starts;
let a = t::tiny_agent(wm, #{utility: builtin, n: 2});
let b = t::tiny_agent(wm, #{utility: scripted, n: 2});
assert_eq(b.utility_name, "half");
for i in 0..2 {
    let sa = a.behavior_step(wm, starts);
    let sb = b.behavior_step(wm, starts);
    for key in sa.keys() { assert_close(sa[key], sb[key], 1e-6); }
}
let pa = a.parameters();
let pb = b.parameters();
for key in pa.keys() { assert_close(pa[key], pb[key], 1e-6); }

// set_utility switches the likelihood; a bad closure is a clear error.
a.set_utility(|u| u.sum());
assert_err(|| a.behavior_step(wm, starts), "elementwise");
a.set_utility(|u| 1.0);
assert_err(|| a.behavior_step(wm, starts), "Tensor");
a.set_utility("logistic");
assert_eq(a.utility_name, "logistic(k=1, c=0)");
assert_err(|| utility("cubic"), "unknown utility");
assert_err(|| utility("logistic", #{k: -1.0}), "k");
assert_err(|| utility("exp", #{temperature: 1.0, k: 2.0}), "k");

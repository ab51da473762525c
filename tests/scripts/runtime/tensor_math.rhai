// Elementwise math matches the same formulas on plain floats.
let xs = [-2.0, -0.5, 0.0, 0.5, 2.0];
let x = tensor(xs);

assert_close(x.exp(), xs.map(|v| exp(v)), 1e-5);
assert_close(x.sigmoid(), xs.map(|v| 1.0 / (1.0 + exp(-v))), 1e-6);
assert_close(x.tanh(), xs.map(|v| tanh(v)), 1e-6);
assert_close(x.softplus(), xs.map(|v| ln(1.0 + exp(v))), 1e-6);
assert_close(x.abs(), [2.0, 0.5, 0.0, 0.5, 2.0], 0.0);
assert_close(x.clamp(-1.0, 1.0), [-1.0, -0.5, 0.0, 0.5, 1.0], 0.0);
assert_close(x.clamp(-1, 1), [-1.0, -0.5, 0.0, 0.5, 1.0], 0.0);
assert_close(x.clamp_min(0.0), [0.0, 0.0, 0.0, 0.5, 2.0], 0.0);
assert_close(x.relu(), x.clamp_min(0.0), 0.0);
assert_close(x.square(), xs.map(|v| v * v), 1e-6);

let p = tensor([1.0, 4.0, 9.0]);
assert_close(p.sqrt(), [1.0, 2.0, 3.0], 1e-6);
assert_close(p.log(), [0.0, ln(4.0), ln(9.0)], 1e-6);
assert_close(p.pow(0.5), [1.0, 2.0, 3.0], 1e-6);
assert_close(p.pow(2), [1.0, 16.0, 81.0], 1e-4);
assert_close(p.pow(tensor([0.0, 1.0, 2.0])), [1.0, 4.0, 81.0], 1e-4);
assert_close(p.softmax(0), p.exp() / p.exp().sum(), 1e-6);
assert_close(p.log_softmax(0), p.softmax(0).log(), 1e-5);

// Stable where the naive formula overflows.
assert_close(tensor([100.0]).softplus(), [100.0], 1e-4);
assert_close(tensor([-100.0]).sigmoid(), [0.0], 1e-30);
// log(0) is -inf, not an error.
let log0 = tensor([0.0]).log();
assert_eq(log0.to_string(), "tensor([-inf], shape=[1], dtype=float32)");
assert_close(log0.exp(), [0.0], 0.0);

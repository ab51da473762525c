// Reductions over everything and along dims (sum, mean, std, min, max,
// logsumexp), with keepdim and negative dims.
let a = tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 9.0]]);

assert_close(a.sum(), 24.0, 1e-5);
assert_close(a.sum(0), [5.0, 7.0, 12.0], 1e-5);
assert_close(a.sum(1), [6.0, 18.0], 1e-5);
assert_close(a.sum([0, 1]), 24.0, 1e-5);
assert_eq(a.sum(1, true).shape, [2, 1]);

assert_close(a.mean(), 4.0, 1e-6);
assert_close(a.mean(0), [2.5, 3.5, 6.0], 1e-6);
assert_close(a.mean(-1), [2.0, 6.0], 1e-6);
assert_eq(a.mean(0, true).shape, [1, 3]);

// Unbiased (n - 1) standard deviations, worked by hand.
assert_close(a.std(1), [1.0, sqrt(7.0)], 1e-5);
assert_close(a.std(0), [sqrt(4.5), sqrt(4.5), sqrt(18.0)], 1e-5);
assert_close(a.std(), sqrt(8.0), 1e-5);
assert_eq(a.std(1, true).shape, [2, 1]);

assert_close(a.min(), 1.0, 0.0);
assert_close(a.max(), 9.0, 0.0);
assert_close(a.min(1), [1.0, 4.0], 0.0);
assert_close(a.max(0), [4.0, 5.0, 9.0], 0.0);
assert_close(a.max(-1), [3.0, 9.0], 0.0);
assert_eq(a.max(1, true).shape, [2, 1]);
assert_eq(a.argmax(1).to_array(), [2, 2]);
assert_eq(a.argmin(0).to_array(), [0, 0, 0]);
assert_close(maximum(a, tensor([2.0, 2.0, 2.0])), [[2.0, 2.0, 3.0], [4.0, 5.0, 9.0]], 0.0);

let lse0 = ln(exp(1.0) + exp(2.0) + exp(3.0));
let lse1 = ln(exp(4.0) + exp(5.0) + exp(9.0));
assert_close(a.logsumexp(1), [lse0, lse1], 1e-5);
assert_close(a.logsumexp(), ln(exp(lse0) + exp(lse1)), 1e-4);
assert_eq(a.logsumexp(0, true).shape, [1, 3]);
// Stable for values whose exp overflows float32.
assert_close(tensor([1000.0, 1000.0]).logsumexp(0), 1000.0 + ln(2.0), 1e-3);

assert_err(|| a.min(5), "out of range");
assert_err(|| a.sum(2));

// Gradients of script-defined functions match their analytic values.

// f(x) = sum(x^3 sigmoid(x) + log(1 + x^2))
// f'(x) = 3x^2 s + x^3 s (1 - s) + 2x / (1 + x^2), s = sigmoid(x)
fn f(x) {
    (x.pow(3) * x.sigmoid() + (x * x + 1.0).log()).sum()
}
let xs = [-1.5, -0.2, 0.0, 0.7, 2.0];
let x = tensor(xs, "float64").requires_grad(true);
assert(x.requires_grad, "requires_grad is on");
assert(x.grad == (), "no gradient before backward");
let y = f(x);
assert_eq(y.numel(), 1);
y.backward();
let expected = xs.map(|v| {
    let s = 1.0 / (1.0 + exp(-v));
    3.0 * v * v * s + v * v * v * s * (1.0 - s) + 2.0 * v / (1.0 + v * v)
});
assert_close(x.grad, expected, 1e-9);

// A closure (as a script utility would be): mean(exp(2 x)) -> 2 exp(2 x) / n.
let g = |t| (t * 2.0).exp().mean();
let z = tensor([0.1, -0.3, 0.5], "float64").requires_grad(true);
g.call(z).backward();
assert_close(z.grad, [0.1, -0.3, 0.5].map(|v| 2.0 * exp(2.0 * v) / 3.0), 1e-12);

// Gradients accumulate until cleared.
g.call(z).backward();
assert_close(z.grad, [0.1, -0.3, 0.5].map(|v| 4.0 * exp(2.0 * v) / 3.0), 1e-12);
z.zero_grad();
assert_close(z.grad, [0.0, 0.0, 0.0], 0.0);

// Through matmul and reductions: L = sum((W v)^2), dL/dW = 2 (W v) v^T.
let w = tensor([[1.0, 2.0], [3.0, 4.0]]).requires_grad(true);
let v = tensor([1.0, -1.0]);
w.matmul(v).square().sum().backward();
assert_close(w.grad, [[-2.0, 2.0], [-2.0, 2.0]], 1e-6);

// logsumexp along a dim: the gradient is the softmax.
let q = tensor([[0.5, 1.5, -1.0]], "float64").requires_grad(true);
q.logsumexp(1).sum().backward();
assert_close(q.grad, q.detach().softmax(1), 1e-12);

// detach and no_grad cut the graph.
assert(!x.detach().requires_grad, "detach drops requires_grad");
let inside = no_grad(|| (x * 2.0).requires_grad);
assert(!inside, "no_grad records nothing");

// Misuse is a clear error.
assert_err(|| tensor([1.0, 2.0]).requires_grad(true).backward(), "one-element");
assert_err(|| tensor([1.0]).sum().backward(), "does not depend");
assert_err(|| arange(3).requires_grad(true), "floating-point");

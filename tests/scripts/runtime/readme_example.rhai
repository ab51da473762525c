// The minimal script of README.md, kept here so that it keeps working.
import "util" as util;                      // stdlib/util.rhai, embedded in the binary

let lr = setting("lr", 0.06);
let steps = setting("steps", 2000);
let x = tensor([[1.0, 2.0], [3.0, 4.0]]);
let y = tensor([5.0, 11.0]);
let w = zeros(2).requires_grad(true);

let losses = [];
for step in 0..steps {
    let loss = (x.matmul(w) - y).square().mean();
    loss.backward();
    w = (w.detach() - w.grad * lr).requires_grad(true);
    losses.push(loss.item());
}
print(`w = ${w}; mean loss ${util::mean(losses)}`);
assert_close(w, [1.0, 2.0], 1e-3);

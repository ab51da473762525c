// Printing shows shape, dtype and small contents.
let t = tensor([[1.0, 2.5], [3.0, 4.0]]);
let s = t.to_string();
assert_eq(s, "tensor([[1.0, 2.5000], [3.0, 4.0]], shape=[2, 2], dtype=float32)");
assert_eq(`${t}`, s);
assert_eq(tensor([1, 2]).to_string(), "tensor([1, 2], shape=[2], dtype=int64)");
assert_eq(tensor([true, false]).to_string(), "tensor([true, false], shape=[2], dtype=bool)");
assert_eq(tensor(0.5).to_string(), "tensor(0.5000, shape=[], dtype=float32)");
assert(zeros(2).requires_grad(true).to_string().contains("requires_grad=true"), "grad flag shown");

// Large tensors are summarised.
let big = arange(1000).to_string();
assert(big.contains("[0, 1, 2, ..., 997, 998, 999]"), big);
assert(big.contains("shape=[1000]"), big);
assert(!big.contains("500"), big);
print(t);

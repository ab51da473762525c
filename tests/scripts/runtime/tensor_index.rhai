// Creation, queries, matmul, indexing and slicing, item and to_array.
let m = tensor([[1.0, 2.0], [3.0, 4.0]]);

// Queries.
assert_eq(m.shape, [2, 2]);
assert_eq(m.ndim, 2);
assert_eq(m.numel(), 4);
assert_eq(m.size(-1), 2);
assert_eq(m.dtype, "float32");
assert_eq(m.device, "cpu");
assert_eq(m.requires_grad, false);

// Creation.
assert_eq(zeros([2, 3]).shape, [2, 3]);
assert_eq(zeros(3, "int64").dtype, "int64");
assert_close(ones(4).sum(), 4.0, 0.0);
assert_eq(randn([3, 4]).shape, [3, 4]);
assert_eq(arange(2, 8, 2).to_array(), [2, 4, 6]);
assert_close(linspace(0.0, 1.0, 5), [0.0, 0.25, 0.5, 0.75, 1.0], 1e-7);
assert_eq(full([2], 7).dtype, "int64");
assert_close(full([2], 0.5), [0.5, 0.5], 0.0);
assert_eq(tensor([1, 2]).dtype, "int64");
assert_eq(tensor([true, false]).dtype, "bool");
assert_eq(tensor([1, 2.5]).dtype, "float32");
assert_eq(tensor(0.1, "float64").item(), 0.1);
assert_eq(tensor([m, m]).shape, [2, 2, 2]);
assert_eq(arange(6).reshape([2, -1]).shape, [2, 3]);
assert_err(|| tensor([[1.0], [1.0, 2.0]]), "ragged");
assert_err(|| zeros([2], "complex"), "unknown dtype");
// randn is seeded by the run's seed: reseeding repeats it.
assert_eq(randn([2]).shape, [2]);

// Matmul.
let v = tensor([1.0, -1.0]);
assert_close(m.matmul(v), [-1.0, -1.0], 1e-6);
assert_close(matmul(m, m), [[7.0, 10.0], [15.0, 22.0]], 1e-5);
assert_close(m.matmul(eye(2)), m, 0.0);
let batch = stack([m, m * 2.0], 0);
assert_eq(batch.matmul(v).shape, [2, 2]);
assert_close(batch.matmul(v), [[-1.0, -1.0], [-2.0, -2.0]], 1e-6);
assert_err(|| m.matmul(tensor([1.0, 2.0, 3.0])), "Tensor.matmul");

// Indexing and slicing.
assert_close(m[1], [3.0, 4.0], 0.0);
assert_close(m[-1], [3.0, 4.0], 0.0);
assert_eq(m[0][1].item(), 2.0);
assert_eq(m.select(1, 0).to_array(), [1.0, 3.0]);
assert_err(|| m[2], "out of range");
let r = arange(10);
assert_eq(r.slice(0, 2, 5).to_array(), [2, 3, 4]);
assert_eq(r.slice(0, 1, 10, 3).to_array(), [1, 4, 7]);
assert_eq(r.slice(0, -3, 10).to_array(), [7, 8, 9]);
assert_eq(r.index_select(0, [0, 9, 9]).to_array(), [0, 9, 9]);
assert_eq(m.transpose(0, 1).to_array(), [[1.0, 3.0], [2.0, 4.0]]);
assert_eq(cat([m, m], 1).shape, [2, 4]);
assert_eq(m.unsqueeze(0).shape, [1, 2, 2]);
assert_eq(m.unsqueeze(0).squeeze(0).shape, [2, 2]);
assert_eq(m.flatten().to_array(), [1.0, 2.0, 3.0, 4.0]);

// item and to_array.
assert_eq(tensor(3.5).item(), 3.5);
assert_eq(type_of(tensor(3).item()), "i64");
assert_eq(tensor([true]).item(), true);
assert_eq(m.sum().item(), 10.0);
assert_err(|| m.item(), "exactly one element");
assert_eq(m.to_array(), [[1.0, 2.0], [3.0, 4.0]]);
assert_eq(tensor(2.0).to_array(), 2.0);
assert_eq(tensor([[true], [false]]).to_array(), [[true], [false]]);

// Tensor arithmetic: tensors with tensors and numbers (ints and floats on
// either side), broadcasting, dtype promotion, and clear shape errors.
let a = tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
let b = tensor([10.0, 20.0, 30.0]);
assert_eq(a.shape, [2, 3]);
assert_eq(a.dtype, "float32");

// Row broadcast: [2, 3] with [3].
assert_close(a + b, [[11.0, 22.0, 33.0], [14.0, 25.0, 36.0]], 1e-6);
assert_close(a - b, [[-9.0, -18.0, -27.0], [-6.0, -15.0, -24.0]], 1e-6);
assert_close(a * b, [[10.0, 40.0, 90.0], [40.0, 100.0, 180.0]], 1e-5);
assert_close(b / a, [[10.0, 10.0, 10.0], [2.5, 4.0, 5.0]], 1e-6);

// Column broadcast: [2, 3] with [2, 1].
let c = tensor([[1.0], [2.0]]);
assert_close(a * c, [[1.0, 2.0, 3.0], [8.0, 10.0, 12.0]], 1e-6);
assert_eq((a * c).shape, [2, 3]);
// Outer sum: [2, 1] with [3].
assert_close(c + b, [[11.0, 21.0, 31.0], [12.0, 22.0, 32.0]], 1e-6);

// Numbers on either side.
assert_close(a * 2, [[2.0, 4.0, 6.0], [8.0, 10.0, 12.0]], 1e-6);
assert_close(2 * a, a * 2.0, 0.0);
assert_close(1.5 + a, [[2.5, 3.5, 4.5], [5.5, 6.5, 7.5]], 1e-6);
assert_close(10 - a, [[9.0, 8.0, 7.0], [6.0, 5.0, 4.0]], 1e-6);
assert_close(a - 0.5, [[0.5, 1.5, 2.5], [3.5, 4.5, 5.5]], 1e-6);
assert_close(1.0 / tensor([2.0, 4.0]), [0.5, 0.25], 1e-7);
assert_close(a / 4, [[0.25, 0.5, 0.75], [1.0, 1.25, 1.5]], 1e-7);
assert_close(-a, [[-1.0, -2.0, -3.0], [-4.0, -5.0, -6.0]], 0.0);
assert_close(a ** 2, [[1.0, 4.0, 9.0], [16.0, 25.0, 36.0]], 1e-5);

// A number keeps the tensor's float dtype; int tensors stay int under
// int arithmetic and become float under true division or float numbers.
assert_eq((tensor([1.0], "float64") * 3.0).dtype, "float64");
let i = arange(5);
assert_eq(i.dtype, "int64");
assert_eq((i * 2).dtype, "int64");
assert_eq((i * 2 + 1).to_array(), [1, 3, 5, 7, 9]);
assert_eq((i / 2).dtype, "float32");
assert_close(i / 2, [0.0, 0.5, 1.0, 1.5, 2.0], 1e-7);
assert_close(i * 0.5, [0.0, 0.5, 1.0, 1.5, 2.0], 1e-7);

// Comparisons give bool masks; `where` picks by mask.
let mask = a > 2.5;
assert_eq(mask.dtype, "bool");
assert_eq(mask.to_array(), [[false, false, true], [true, true, true]]);
assert_eq((i >= 3).to_array(), [false, false, false, true, true]);
assert_close(where(a > 3, a, zeros_like(a)), [[0.0, 0.0, 0.0], [4.0, 5.0, 6.0]], 0.0);

// Shapes that do not broadcast are script errors naming the operation.
assert_err(|| a + tensor([1.0, 2.0]), "Tensor.add");
assert_err(|| a * ones([4, 3]), "Tensor.mul");

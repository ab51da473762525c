// The assertions scripts use, and how they fail.
assert(true, "true holds");
assert_eq([1, 2], [1, 2]);
assert_close(1.0, 1.05, 0.1);
assert_close(tensor([1.0, 2.0]), [1.0, 2.0], 0.0);

let msg = assert_err(|| assert(false, "inner"));
assert(msg.contains("assertion failed: inner"), msg);
assert_err(|| assert_eq([1, 2], [1, 3]), "assertion failed");
assert_err(|| assert_close(1.0, 1.1, 0.01), "assert_close failed");
assert_err(|| assert_close(tensor([0.0]).log() * 0.0, 0.0, 1.0), "NaN");
assert_err(|| assert_close(tensor([1.0, 2.0]), tensor([1.0, 2.0, 3.0]), 1.0), "shapes differ");
assert_err(|| throw "boom", "boom");
assert_err(|| assert_err(|| 1 + 1), "expected an error");
assert_err(|| assert_err(|| throw "x", "y"), "does not contain");

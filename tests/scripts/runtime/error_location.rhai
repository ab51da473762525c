// expect-error: --> tests/scripts/runtime/error_location.rhai:7:7
// expect-error: Tensor.add
// expect-error: 7 |     x + b
// expect-error: in function `combine`, called at tests/scripts/runtime/error_location.rhai:9:1
fn combine(a, b) {
    let x = a * 2.0;
    x + b
}
combine(zeros([2, 3]), ones([4]));

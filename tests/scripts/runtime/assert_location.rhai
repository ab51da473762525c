// expect-error: assertion failed: two plus two
// expect-error: --> tests/scripts/runtime/assert_location.rhai:4:1
let two = 2;
assert(two + two == 5, "two plus two");

// `import` finds modules next to the script and in the embedded stdlib.
import "_helper" as h;
import "util" as util;

assert_eq(h::triple(4), 12);
assert_eq(h::SCALE, 3);
assert_close(h::norm(tensor([3.0, 4.0])), 5.0, 1e-6);
assert_close(util::mean([1.0, 2.0, 6.0]), 3.0, 1e-12);
assert_close(util::linear_schedule(0.0, 10.0, 0.25), 2.5, 1e-12);

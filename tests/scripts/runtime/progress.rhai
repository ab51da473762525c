// The progress API runs quietly when stderr is not a terminal.
let p = progress(10, "fixture");
for i in 0..10 {
    p.inc();
    p.set_message(`step ${i}`);
}
assert_eq(p.position, 10);
p.finish();
// Without counts: the caller's message carries the step count and ETA.
let q = progress(100, "fixture", #{ counts: false });
q.set(40, "update 3/10 | 40/100 env steps | ETA 5s");
assert_eq(q.position, 40);
q.finish();
assert_err(|| progress(10, "x", #{ count: false }), "count");


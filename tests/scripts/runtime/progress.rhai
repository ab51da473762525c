// The progress API runs quietly when stderr is not a terminal.
let p = progress(10, "fixture");
for i in 0..10 {
    p.inc();
    p.set_message(`step ${i}`);
}
assert_eq(p.position, 10);
p.finish();

// set: k=5 i=9 x=1.5
// A `--set` constant is the script's outer binding: a loop variable, a
// `let` or a function parameter of the same name hides it inside its scope,
// as any Rhai binding would (the optimiser must not fold the constant in).
let seen = [];
for k in 0..3 { seen.push(k); }
assert_eq(seen, [0, 1, 2]);
let pairs = [];
for (v, i) in ["a", "b"] { pairs.push(`${v}${i}`); }
assert_eq(pairs, ["a0", "b1"]);
fn twice(k) { k * 2 }
assert_eq(twice(21), 42);
let sum = 0;
for k in 10..12 {
    let x = k * 2;
    sum += x;
}
assert_eq(sum, 42);
{
    let k = "local";
    assert_eq(k, "local");
}
// Outside those scopes the constants are the --set values.
assert_eq(k, 5);
assert_eq(i, 9);
assert_eq(x, 1.5);

// set: steps=5 lr=1 name=walker flag=true env.task=cheetah-run
// `--set` values reach the script as typed constants and through setting().
assert_eq(steps, 5);
assert_eq(type_of(steps), "i64");
assert_eq(flag, true);
assert_eq(setting("lr", 0.5), 1.0);
assert_eq(type_of(setting("lr", 0.5)), "f64");
assert_eq(setting("name", "x"), "walker");
assert_eq(setting("env.task", ""), "cheetah-run");
assert_eq(setting("absent", 7), 7);
assert(has_setting("steps"), "steps was given");
assert(!has_setting("absent"), "absent was not");
assert_eq(settings()["name"], "walker");
assert_err(|| setting("required_key"), "--set required_key=VALUE");
assert_err(|| setting("name", 3), "expected");

// The rest of the run context.
assert_eq(seed(), 0);
assert_eq(device(), "cpu");
assert(run_dir().len() > 0, "a run dir");
let r = random();
assert(r >= 0.0 && r < 1.0, "random in [0, 1)");
let k = random_int(3, 5);
assert(k == 3 || k == 4, "random_int in range");
assert_err(|| random_int(2, 2), "empty range");

// Bad input gives clear errors.
let msg = assert_err(|| env("walker-walkk", #{}), "unknown task");
assert(msg.contains("walker-walk") && msg.contains("quadruped-run"), `lists the valid names: ${msg}`);
assert_err(|| env("walker-walk", #{pixel: true}), "unknown option `pixel`");
assert_err(|| env("walker-walk", #{size: 0}), "size");
assert_err(|| env("walker-walk", #{action_repeat: 0}), "action_repeat");
assert_err(|| env("walker-walk", #{seed: -1}), "seed");
assert_err(|| env("walker-walk", #{pixels: 1}), "must be a bool");

let e = env("walker-walk", #{pixels: false, seed: 0});
assert_err(|| e.obs_map(), "before the first reset");
e.reset();
let msg = assert_err(|| e.step([0.0, 0.0]), "expected 6");
assert(msg.contains("2 values"), `received size: ${msg}`);
assert_err(|| e.step(zeros([7])), "expected 6");
assert_err(|| e.step(zeros([2, 3])), "expected 6");
assert_err(|| e.step([0.0, 0.0, 0.0, 0.0, 0.0, "x"]), "must be a number");
let nan = zeros([6]) / 0.0;
assert_err(|| e.step(nan), "not finite");
let inf = ones([6]) / 0.0;
assert_err(|| e.step(inf), "not finite");
assert_err(|| e.render(0, 64, 0), "at least 1");
assert_err(|| e.render(64, 64, 9), "camera 9 does not exist");
assert_err(|| e.render(5000, 64, 0), "offscreen buffer");
assert_err(|| save_frame(zeros([4, 4]), "/tmp/x.png"), "uint8");
assert_err(|| save_frame(zeros([4, 4], "uint8"), "/tmp/x.png"), "shape");
// The environment still works after the errors.
let t = e.step(zeros([6]));
assert(!t.first, "still mid-episode");

// Out-of-range actions behave as in dm_control: MuJoCo clamps limited
// controls to ctrlrange, so 5.0 acts like 1.0 on the dynamics.
let a = env("walker-walk", #{pixels: false, seed: 4, action_repeat: 1});
let b = env("walker-walk", #{pixels: false, seed: 4, action_repeat: 1});
a.reset(); b.reset();
let big = a.step([5.0, -5.0, 5.0, 2.0, -3.0, 1.5]);
let clipped = b.step([1.0, -1.0, 1.0, 1.0, -1.0, 1.0]);
assert_close(big.obs, clipped.obs, 0.0);
assert(e.action_spec.minimum == [-1.0, -1.0, -1.0, -1.0, -1.0, -1.0], "bounds");

assert_err(|| envs("walker-walk", 0, #{}), "at least 1");
let v = envs("cartpole-balance", 2, #{pixels: false});
v.reset();
assert_err(|| v.step(zeros([3, 1])), "expected [2, 1]");
assert_err(|| v.step([[0.0], [0.0, 1.0]]), "expected 1");
assert_err(|| v.step(zeros([2, 1]) / 0.0), "not finite");

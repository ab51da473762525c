// Sizes, cameras, action repeat, obs_map, render and save_frame.
let e = env("cartpole-swingup", #{pixels: true, size: 32, action_repeat: 1, seed: 5});
let t = e.reset();
assert(t.obs.shape == [3, 32, 32], "size option");
let m = e.obs_map();
assert(m.keys().contains("position") && m.keys().contains("velocity") && m.keys().contains("pixels"),
       `obs_map keys ${m.keys()}`);
assert(m.position.shape == [3] && m.velocity.shape == [2], "dict shapes (dm_control's)");
assert_close(m.pixels, t.obs, 0.0);

// A proprio observation is the dict flattened in order.
let f = env("walker-walk", #{pixels: false, seed: 2});
let t = f.reset();
let m = f.obs_map();
assert(m.keys().len() == 3, `walker fields ${m.keys()}`);
assert(f.obs_spec.orientations == [14] && f.obs_spec.height == [] && f.obs_spec.velocity == [9], `${f.obs_spec}`);
assert_close(t.obs.slice(0, 0, 14), m.orientations, 0.0);
assert_close(t.obs.slice(0, 14, 15).reshape([]), m.height, 0.0);
assert_close(t.obs.slice(0, 15, 24), m.velocity, 0.0);

// Action repeat sums rewards: repeat 2 = two single steps.
let a = env("cartpole-balance", #{pixels: false, action_repeat: 1, seed: 9});
let b = env("cartpole-balance", #{pixels: false, action_repeat: 2, seed: 9});
a.reset(); b.reset();
let r1 = a.step([0.3]).reward;
let ta = a.step([0.3]);
let tb = b.step([0.3]);
assert_close(tb.reward, r1 + ta.reward, 1e-12);
assert_close(tb.obs, ta.obs, 0.0);

// Action repeat stops at the episode's end: cartpole has 1000 control steps.
let c = env("cartpole-balance", #{pixels: false, action_repeat: 3, seed: 1});
c.reset();
let n = 0;
let t = c.step([0.0]);
n += 1;
while !t.last { t = c.step([0.0]); n += 1; }
assert(n == 334, `1000 control steps at repeat 3 take 334 agent steps, got ${n}`);
assert(t.discount == 1.0, "a time limit keeps discount 1");
let t = c.step([0.0]);
assert(t.first && t.reward == 0.0, "the step after last starts a new episode");

// Rendering any size and camera; the quadruped's pixel camera is 2.
let q = env("quadruped-walk", #{pixels: true, seed: 0});
let t = q.reset();
let frame = q.render(64, 64, 2);
assert(frame.shape == [64, 64, 3] && frame.dtype == "uint8", "render shape");
assert_close(frame.permute([2, 0, 1]), t.obs, 0.0);
let other = q.render(64, 64, 0);
assert((other.float() - frame.float()).abs().max().item() > 0.0, "camera 0 differs from camera 2");
let big = q.render(120, 90, -1);
assert(big.shape == [90, 120, 3], "free camera at another size");
// The pixel camera can be chosen.
let q0 = env("quadruped-walk", #{pixels: true, seed: 0, camera: 0});
assert_close(q0.reset().obs, other.permute([2, 0, 1]), 0.0);

// save_frame writes PNG files (the frame and the pixel view).
let dir = run_dir();
save_frame(frame, `${dir}/q.png`);
save_frame(t.obs, `${dir}/q_chw.png`);
q.save_frame(`${dir}/q_env.png`);

// Reseeding.
let s = env("reacher-easy", #{pixels: false, seed: 3});
let first = s.reset().obs;
s.seed(3);
assert_close(s.reset().obs, first, 0.0);
s.seed(4);
assert((s.reset().obs - first).abs().max().item() > 0.0, "another seed, another start");

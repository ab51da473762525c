// A vector of environments equals its members stepped one by one.
let n = 3;
let v = envs("walker-walk", n, #{pixels: true, size: 48, seed: 10, threads: 2});
assert(v.n == n && v.action_dim == 6 && v.obs_shape == [3, 48, 48], "vector shape");
let singles = [];
for i in 0..n { singles.push(env("walker-walk", #{pixels: true, size: 48, seed: 10 + i})); }
let t = v.reset();
assert(t.obs.shape == [n, 3, 48, 48] && t.obs.dtype == "uint8", `stacked obs ${t.obs.shape}`);
assert(t.reward.shape == [n] && t.discount.shape == [n], "stacked reward/discount");
assert(t.first == [true, true, true] && t.last == [false, false, false], "flags");
for i in 0..n { assert_close(t.obs.select(0, i), singles[i].reset().obs, 0.0); }
for k in 0..4 {
    let actions = rand([n, 6]) * 2.0 - 1.0;
    let t = v.step(actions);
    for i in 0..n {
        let s = singles[i].step(actions.select(0, i));
        assert_close(t.obs.select(0, i), s.obs, 0.0);
        assert_close(t.reward.select(0, i), s.reward, 1e-6);
        assert(t.steps[i].reward == s.reward, "per-env step maps keep the f64 reward");
        assert_close(t.steps[i].obs, s.obs, 0.0);
    }
}
let frames = v.render(32, 24, 0);
assert(frames.shape == [n, 24, 32, 3], "vector render");
assert_close(frames.select(0, 1), singles[1].render(32, 24, 0), 0.0);

// Proprio vectors, actions as arrays.
let p = envs("pendulum-swingup", 2, #{pixels: false, seed: 0, action_repeat: 4});
let t = p.reset();
assert(t.obs.shape == [2, 3], "proprio stacked");
let t = p.step([[0.5], [-0.5]]);
assert(t.obs.dtype == "float32", "float obs");

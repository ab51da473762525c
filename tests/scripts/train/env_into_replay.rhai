// Real environment steps go into the replay as e.reset()/e.step() return
// them; walker-walk pixels cost 64*64*3 bytes plus 4*(A + 2) per step.
let e = env("walker-walk", #{ pixels: true, size: 64, action_repeat: 2, seed: 1 });
let rb = replay(#{ capacity: 1000, seed: 1 });
let g = rng(1);
for ep in 0..2 {
    e.seed(100 + ep);
    let ts = e.reset();
    rb.add(ts, zeros([e.action_dim]));
    for t in 0..10 {
        let a = g.uniform([e.action_dim], -1.0, 1.0);
        ts = e.step(a);
        if t == 9 { ts.last = true; }
        rb.add(ts, a);
    }
}
assert(rb.len == 22 && rb.episodes == 2, `${rb}`);
assert(rb.bytes_per_step == 64 * 64 * 3 + 4 * (6 + 2), `bytes per step ${rb.bytes_per_step}`);
assert(rb.memory_bytes == 22 * rb.bytes_per_step, `memory ${rb.memory_bytes}`);
let b = rb.sample(3, 11);
assert(b.obs.shape == [3, 11, 3, 64, 64], `${b.obs.shape}`);
assert(b.obs.dtype == "uint8", "replay hands out the stored uint8 pixels");
let f = b.first.to_array();
for row in f { assert(row[0] > 0.5, "an 11-step window of an 11-step episode starts at its reset"); }

// Proprio: the flat dm_control vector, 4 bytes per float.
let c = env("cartpole-balance", #{ pixels: false, seed: 1 });
let rp = replay(#{ capacity: 1000, seed: 1 });
let ts = c.reset();
rp.add(ts, zeros([c.action_dim]));
ts = c.step([0.3]);
rp.add(ts, [0.3]);
assert(rp.bytes_per_step == 4 * (c.obs_shape[0] + c.action_dim + 2), `${rp.bytes_per_step}`);

// A sample is the replay's own Batch handle, which the world model takes as
// it is; `batch(#{..})` builds one from tensors (discount 1 and `first` at
// each window's start unless given).
assert_eq(type_of(b), "Batch");
assert_eq(b.shape, [3, 11]);
assert_eq(b.proprio, ());
let d = batch(#{ obs: b.obs, action: b.action, reward: b.reward });
assert_eq(d.discount.to_array(), ones([3, 11]).to_array());
assert_eq(d.first.select(1, 0).to_array(), [1.0, 1.0, 1.0]);
assert_eq(d.first.select(1, 1).to_array(), [0.0, 0.0, 0.0]);
assert_err(|| batch(#{ obs: b.obs, action: b.action, reward: b.reward, first: zeros([3]) }), "`first` must be [B, L]");
assert_err(|| batch(#{ obs: b.obs, action: b.action, reward: b.reward, bogus: 1 }), "bogus");
assert_err(|| batch(#{ obs: b.obs, action: b.action }), "needs `reward`");

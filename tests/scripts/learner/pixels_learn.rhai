// A small pixel world model learns real rendered frames: 3 episodes of
// cartpole-swingup under random actions (378 frames of 64x64), then a
// bounded number of updates of a cnn_depth-8 model on B 8 x L 16 windows.
// On a fixed held-out batch (drawn with its own seed): the model's own
// per-frame squared reconstruction error (from its loss terms) must fall at
// least 10x; so must the error of its decoded posterior against the frames
// as the script itself maps them (x / 255 - 0.5), which must also end within
// 2x of the best constant image's (the mean frame); and the reward
// log-likelihood must rise. The second check is the one that catches a
// pixel path whose target differs from its input (value range, channel
// order): such a model learns its own target, not the frames (see the
// closing note of issue 19). At this budget the model gets about as far as
// the mean frame (most of a frame is background), so a blind encoder would
// still pass; learning the pole takes far more updates (scripts/pixels.rhai).
let e = env("cartpole-swingup", #{ pixels: true, action_repeat: 8, seed: 3, render: "fast" });
let rb = replay(#{ capacity: 10000, seed: 1 });
let r = rng(5);
for episode in 0..3 {
    e.seed(100 + episode);
    let ts = e.reset();
    rb.add(ts, zeros([1]));
    while !ts.last {
        let a = r.uniform([1], -1.0, 1.0);
        ts = e.step(a);
        rb.add(ts, a);
    }
}
assert_eq(rb.len, 378);
assert_eq(rb.sample(1, 2).obs.dtype, "uint8");

let wm = world_model(#{ obs: "pixels", action_dim: 1, cnn_depth: 8, stoch: 8, belief: 32,
                        hidden: 32, units: 32, layers: 1, seed: 2 });
// The 32 d = 256-wide embedding of a depth-8 encoder, and its decoder's output.
assert_eq(wm.config.observation.depth, 8);
let held_out = rb.sample(8, 16, 424242);
// sum log N(x; mu, 1) over 12288 values = -SSE / 2 - 12288 ln(2 pi) / 2.
let sse = |terms| -2.0 * terms.recon_log_lik - 12288.0 * 1.8378770664093453;
// The per-frame error of the best constant image: the variance around the mean frame.
let x = held_out.obs.float() / 255.0 - 0.5;
let mean_frame = x.mean(0).mean(0);
let constant = (x - mean_frame).square().sum().item() / (8.0 * 16.0);
// The decoded posterior's per-frame error against the true frames.
let frame_error = |m| {
    let decoded = m.decode(m.observe(held_out).states).reshape([8, 16, 3, 64, 64]);
    (decoded - x).square().sum().item() / (8.0 * 16.0)
};
let r0 = frame_error.call(wm);
let before = wm.evaluate(held_out);
for i in 0..120 { wm.train_step(rb.sample(8, 16)); }
let after = wm.evaluate(held_out);
let r1 = frame_error.call(wm);
let e0 = sse.call(before);
let e1 = sse.call(after);
print(`per-frame squared error ${e0} -> ${e1} (constant image ${constant}); reward log-lik ${before.reward_log_lik} -> ${after.reward_log_lik}`);
print(`decoded against the true frames ${r0} -> ${r1}`);
assert(e1 * 10.0 <= e0, `the reconstruction error must fall 10x: ${e0} -> ${e1}`);
assert(r1 * 10.0 <= r0 && r1 <= 2.0 * constant,
    `the decoded frames must approach the true ones: ${r0} -> ${r1} (mean frame ${constant})`);
assert(after.reward_log_lik > before.reward_log_lik,
    `the reward log-likelihood must rise: ${before.reward_log_lik} -> ${after.reward_log_lik}`);

// A small pixel world model learns real rendered frames: 3 episodes of
// cartpole-swingup under random actions (378 frames of 64x64), then a
// bounded number of updates of a cnn_depth-8 model on B 8 x L 16 windows.
// On a fixed held-out batch (drawn with its own seed), the per-frame squared
// reconstruction error must fall at least 10x, and below half the error of
// the best constant image (the batch's mean frame: a model that ignores its
// input can learn that much, since most of a frame is background), and the
// reward log-likelihood must rise. A pixel path that loses the observation
// on the way to the encoder fails (see the closing note of issue 19).
let e = env("cartpole-swingup", #{ pixels: true, action_repeat: 8, seed: 3 });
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
let before = wm.evaluate(held_out);
for i in 0..120 { wm.train_step(rb.sample(8, 16)); }
let after = wm.evaluate(held_out);
let e0 = sse.call(before);
let e1 = sse.call(after);
print(`per-frame squared error ${e0} -> ${e1} (constant image ${constant}); reward log-lik ${before.reward_log_lik} -> ${after.reward_log_lik}`);
assert(e1 * 10.0 <= e0, `the reconstruction error must fall 10x: ${e0} -> ${e1}`);
assert(e1 * 2.0 <= constant, `the model must see its frames: error ${e1} against ${constant} for the mean frame`);
assert(after.reward_log_lik > before.reward_log_lik,
    `the reward log-likelihood must rise: ${before.reward_log_lik} -> ${after.reward_log_lik}`);

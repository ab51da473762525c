// The pixel path (conv encoder, deconv decoder for 64x64) through the script
// API, with floats already mapped to x/255 - 0.5 and with uint8 frames (as replay gives them).
let wm = world_model(#{obs: "pixels", action_dim: 2, stoch: 4, belief: 8, hidden: 16, units: 16, layers: 1});
let b = batch(#{obs: rand([2, 2, 3, 64, 64]) - 0.5, action: zeros([2, 2, 2]), reward: zeros([2, 2])});
let out = wm.train_step(b);
assert(out.recon_log_lik < 0.0, "the log-likelihood of 12288 pixels under sigma 1 is negative");
assert_eq(out.starts.len, 4);
let x = wm.filter(wm.init_state(1), zeros([2]), zeros([3, 64, 64], "uint8"));
assert_eq(wm.decode(x).shape, [1, 3, 64, 64]);
assert_err(|| world_model(#{obs: "pixels", size: 32, action_dim: 2}), "64");
assert_err(|| world_model(#{obs: "pixels", obs_dim: 5, action_dim: 2}), "vector");

// world_model(cfg): train_step reports every loss term and the start states;
// observe / init_state / filter / decode shapes; save / load; clear errors.
import "_tiny" as t;

let wm = t::tiny_wm(1);
let batch = t::tiny_batch(3, 4);
let out = wm.train_step(batch);
for k in ["loss", "recon_log_lik", "reward_log_lik", "kl", "kl_clamped", "grad_norm", "updates", "starts"] {
    assert(k in out, `train_step lacks ${k}`);
}
assert_close(out.loss, -(out.recon_log_lik + out.reward_log_lik) + out.kl_clamped, 1e-3);
assert(out.kl_clamped >= 3.0, "free nats 3 by default");
assert_eq(out.starts.len, 12);
assert_eq(out.starts.features.shape, [12, 12]);
assert_eq(wm.last_posterior().len, 12);
assert_eq(wm.updates, 1);
assert_eq(wm.feature_size, 12);

let o = wm.observe(batch);
assert_eq(o.belief.shape, [3, 4, 8]);
assert_eq(o.stoch.shape, [3, 4, 4]);
assert_eq(o.prior_std.shape, [3, 4, 4]);
assert(o.post_std.min().item() >= 0.1 - 1e-6, "min std 0.1");
assert_eq(o.states.len, 12);

let x = wm.init_state(3);
assert_close(x.features.abs().sum(), 0.0, 0.0);
x = wm.filter(x, zeros([3, 2]), randn([3, 5]));
assert_eq(x.belief.shape, [3, 8]);
assert_eq(wm.decode(x).shape, [3, 5]);
// One environment: unbatched action and observation.
let one = wm.filter(wm.init_state(1), [0.5, -0.5], randn([5]));
assert_eq(one.len, 1);

// kappa: the reward-noise std of the reward targets.
assert_eq(wm.kappa, 0.0);
wm.kappa = 0.3;
assert_eq(wm.kappa, 0.3);
assert_err(|| wm.kappa = -1.0, "kappa");
// The reward head's std is learned above a floor (it carries kappa into imagination).
assert_eq(wm.config.reward_min_std, 0.1);
assert_err(|| world_model(#{obs: "vector", obs_dim: 3, action_dim: 2, reward_min_std: 0.0}), "reward_min_std");

// save / load: a fresh model with another seed becomes the same model.
let path = `${run_dir()}/wm.ckpt`;
wm.save(path);
let other = t::tiny_wm(2);
other.load(path);
other.kappa = wm.kappa;   // kappa is a setting, not a parameter: the file does not carry it
let fixed = wm.init_state(2);
assert_close(other.decode(fixed), wm.decode(fixed), 0.0);
assert_eq(other.evaluate(batch), wm.evaluate(batch));

// Errors name what is wrong.
assert_err(|| world_model(#{obs: "vector", action_dim: 2}), "obs_dim");
assert_err(|| world_model(#{obs: "vector", obs_dim: 3, action_dim: 2, bogus: 1}), "bogus");
assert_err(|| world_model(#{obs: "vector", obs_dim: 3}), "action_dim");
assert_err(|| wm.train_step(batch(#{obs: randn([3, 4, 5]), action: randn([3, 4, 2])})), "reward");
assert_err(|| wm.train_step(batch(#{obs: randn([3, 4, 6]), action: randn([3, 4, 2]), reward: rand([3, 4])})), "[B, L, 5]");
assert_err(|| wm.filter(wm.init_state(2), zeros([3, 2]), randn([2, 5])), "prev_action");
assert_err(|| other.load(`${run_dir()}/missing.ckpt`));
let small = world_model(#{obs: "vector", obs_dim: 5, action_dim: 2, stoch: 4, belief: 6, hidden: 16, units: 32, layers: 2});
assert_err(|| small.load(path), "shape");

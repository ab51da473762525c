// Option maps of world_model, agent and dreamer_agent are read through serde
// from their settings structs: the defaults come from one place (the
// `*_defaults()` functions, which train::defaults() uses), an unknown key
// lists the valid ones, an int is taken for a number, and a wrong type or
// value names its key.
import "train" as train;
import "_tiny" as t;

// One home for each default: the functions, train::defaults() and the models agree.
let wd = world_model_defaults();
assert_eq(wd.belief, 200);
assert_eq(wd.stoch, 30);
assert_eq(wd.lr, 6e-4);
assert_eq(wd.reconstruction, ()); // by observation: default_reconstruction(pixels)
assert_eq(wd.obs_std, ());      // by observation: default_obs_std(pixels)
assert_eq(wd.cnn_depth, 32);
let ad = agent_defaults();
assert_eq(ad.horizon, 15);
assert_eq(ad.n, 1);
assert_eq(ad.gamma, 0.99);
assert_eq(ad.branching, true);
assert_eq(ad.sample_rewards, true);
assert_eq(ad.value_loss, "closed_form");
assert_eq(dreamer_defaults().lambda, 0.95);
let d = train::defaults();
for k in ad.keys() { assert_eq(d.agent[k], ad[k]); }
for k in wd.keys() {
    if k != "kappa" { assert_eq(d.wm[k], wd[k]); }
}
assert_eq(d.wm.kappa, ());   // Table 2 by task, resolved in config()
assert_eq(d.wm.obs_std, ()); // by observation, resolved in config() with the world model's rule
assert_eq(train::config(#{ pixels: true }).wm.obs_std, 1.0);
assert_eq(train::config(#{ pixels: false }).wm.obs_std, 0.1);
assert_eq(train::config(#{ pixels: false, wm: #{ obs_std: 1 } }).wm.obs_std, 1.0);
assert_eq(d.wm.reconstruction, ()); // by observation too (DESIGN.md, decision 6)
assert_eq(train::config(#{ pixels: true }).wm.reconstruction, "normal_log_lik");
assert_eq(train::config(#{ pixels: false }).wm.reconstruction, "symlog_mse");
assert_eq(train::config(#{ pixels: false, wm: #{ reconstruction: "normal_log_lik" } }).wm.reconstruction, "normal_log_lik");
assert(!("lambda" in train::config(#{}).agent), "DRIVE's agent settings have no lambda");

let base = #{obs: "vector", obs_dim: 3, action_dim: 1, stoch: 4, belief: 8, hidden: 8, units: 8, layers: 1};
// A direct world_model() resolves an open obs_std by observation as train::config does.
assert_eq(default_obs_std(true), 1.0);
assert_eq(default_obs_std(false), 0.1);
assert_eq(world_model(base).config.obs_std, 0.1);
assert_eq(world_model(base + #{obs_std: ()}).config.obs_std, 0.1);
assert_eq(world_model(base + #{obs_std: 0.3}).config.obs_std, 0.3);
let px = #{obs: "pixels", action_dim: 1, stoch: 4, belief: 8, hidden: 8, units: 8, layers: 1, cnn_depth: 4};
assert_eq(world_model(px).config.obs_std, 1.0);
// ... and an open reconstruction: symlog on state vectors, the Normal on pixels.
assert_eq(default_reconstruction(true), "normal_log_lik");
assert_eq(default_reconstruction(false), "symlog_mse");
assert_eq(world_model(base).config.reconstruction, "symlog_mse");
assert_eq(world_model(base + #{reconstruction: ()}).config.reconstruction, "symlog_mse");
assert_eq(world_model(base + #{reconstruction: "normal_log_lik"}).config.reconstruction, "normal_log_lik");
assert_eq(world_model(px).config.reconstruction, "normal_log_lik");
assert_eq(world_model(px).config.observation.depth, 4);
assert_eq(world_model(base + #{reconstruction: "symlog_mse"}).config.reconstruction, "symlog_mse");
assert_err(|| world_model(px + #{cnn_depth: 0}), "'cnn_depth' must be in 1..=256, got 0");
// Ints are numbers; () keeps the default.
let wm = world_model(base + #{kappa: 1, lr: 1, embed: ()});
assert_eq(wm.kappa, 1.0);
// Unknown keys list every valid one, the environment's included.
let e = assert_err(|| world_model(base + #{beleif: 8}), "world_model: unknown option `beleif` (valid: ");
for k in ["belief", "free_nats", "reconstruction", "obs_dim", "action_dim", "seed"] {
    assert(e.contains(k), `the valid keys include ${k}: ${e}`);
}
assert_err(|| world_model(base + #{stoch: "4"}), "world_model: option `stoch` must be an int, got string");
assert_err(|| world_model(base + #{lr: true}), "world_model: option `lr` must be a number, got bool");
assert_err(|| world_model(base + #{reconstruction: "l1"}), "world_model: option `reconstruction`: ");
assert_err(|| world_model(base + #{layers: 0}), "`layers` must be at least 1");
assert_err(|| world_model(base + #{obs_std: 0}), "'obs_std' must be a positive number, got 0");
assert_err(|| world_model(base + #{kappa: 0.1, reward_noise: 0.1}), "not both");
assert_eq(world_model(base + #{reward_noise: 0.2}).kappa, 0.2);
assert_err(|| world_model(#{obs: "pixels", action_dim: 1, embed: 8}), "are for obs: \"vector\"");

let a = agent(wm, #{units: 8, layers: 1, gamma: 1, horizon: 3, n: 2, branching: false});
assert_eq(a.gamma, 1.0);
assert_eq(a.horizon, 3);
assert_eq(a.branching, false);
let e = assert_err(|| agent(wm, #{horizn: 3}), "agent: unknown option `horizn` (valid: ");
for k in ["horizon", "n", "utility", "kappa", "value_loss"] {
    assert(e.contains(k), `the valid keys include ${k}: ${e}`);
}
assert_err(|| agent(wm, #{n: 2.5}), "agent: option `n` must be an int, got f64");
assert_err(|| agent(wm, #{value_loss: "l2"}), "agent: option `value_loss`: ");
assert_err(|| agent(wm, #{layers: -1}), "agent: `layers` must be at least 1, got -1");
assert_err(|| dreamer_agent(wm, #{lambda: "high"}), "dreamer_agent: option `lambda` must be a number");
assert_err(|| dreamer_agent(wm, #{branching: false}), "`branching` is a DRIVE setting");
assert_err(|| dreamer_agent(wm, #{lamda: 0.9}), "dreamer_agent: unknown option `lamda`");

// precision: "fp32" by default; "bf16" runs where the hardware has bf16 units
// and reads "fp32" (with a warning) where it has none.
assert_eq(wm.precision, "fp32");
assert_eq(a.precision, "fp32");
let units = bf16_units();
let expect = if units { "bf16" } else { "fp32" };
assert_eq(world_model(base + #{precision: "bf16"}).precision, expect);
assert_eq(agent(wm, #{units: 8, layers: 1, precision: "bf16"}).precision, expect);
assert_eq(dreamer_agent(wm, #{units: 8, layers: 1, precision: "bf16"}).precision, expect);
// "bf16_emulated" runs the bf16 kernels on any hardware (to check numerics).
assert_eq(world_model(base + #{precision: "bf16_emulated"}).precision, "bf16");
assert_eq(agent(wm, #{units: 8, layers: 1, precision: "bf16_emulated"}).precision, "bf16");
assert_err(|| world_model(base + #{precision: "fp16"}), "`precision` must be \"fp32\", \"bf16\" or \"bf16_emulated\", got \"fp16\"");
assert_eq(train::defaults().precision, "fp32");

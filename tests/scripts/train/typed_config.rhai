// set: agent.horizon=7 wm.obs_std=0.3 expl_noise=0.2 steps=1234
// train::config is one typed config (script/train_config.rs): the structs'
// defaults, the script's map, then --set applied in Rust; every part is read
// through its struct, so a wrong key or type names itself before any run.
import "train" as train;

// --set reaches the loop's keys and both parts' keys, after the script's map.
let c = train::config(#{ task: "walker-walk", pixels: false, steps: 10, agent: #{ horizon: 3 } });
assert_eq(c.steps, 1234);
assert_eq(c.agent.horizon, 7);
assert_eq(c.wm.obs_std, 0.3);
assert_eq(c.expl_noise, 0.2);
// The defaults are the structs': the same map as train_defaults() and the *_defaults().
let d = train::defaults();
assert_eq(d, train_defaults());
for k in agent_defaults().keys() { assert(k in d.agent, k); }
assert_eq(d.capacity, replay_defaults().capacity);
assert_eq(d.action_repeat, env_defaults().action_repeat);

// The control's agent settings are its own: none of DRIVE's is added and filtered.
let r = train::config(#{ behavior: "dreamer" });
assert_eq(r.agent.lambda, 0.95);
assert_eq(r.agent.horizon, 7);
for k in ["n", "branching", "regularizer", "sample_rewards", "value_loss", "value_min_std"] {
    assert(!(k in r.agent), `the control's agent has DRIVE's ${k}`);
}
assert_eq(r.agent.keys(), dreamer_defaults().keys());

// A key or type that no part takes is an error naming it.
assert_err(|| train::config(#{ stpes: 10 }), "unknown option `stpes`");
assert_err(|| train::config(#{ wm: #{ belif: 10 } }), "train::config: wm: unknown option `belif`");
assert_err(|| train::config(#{ agent: #{ horizon: "long" } }), "option `horizon` must be an int");
assert_err(|| train::config(#{ video: 3 }), "option `video` must be a bool");
assert_err(|| train::config(#{ behavior: "dreamer", agent: #{ lambda: "x" } }), "option `lambda` must be a number");
assert_err(|| train::config(#{ behavior: "dreamer", utility: "logistic" }), "utility is DRIVE's likelihood model");
assert_err(|| train::config(#{ behavior: "dreamr" }), "\"dreamr\" is neither");
// The schedule is checked in the same place, before the types.
assert_err(|| train::config(#{ batch: 0 }), "\"batch\" must be an int of at least 1, got 0");

// The deprecated spelling of kappa in the wm map still works, as kappa.
assert_eq(train::config(#{ wm: #{ reward_noise: 0.2 } }).wm.kappa, 0.2);
assert(!("reward_noise" in train::config(#{ wm: #{ reward_noise: 0.2 } }).wm), "reward_noise is kappa");

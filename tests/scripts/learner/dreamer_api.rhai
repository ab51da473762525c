// The Dreamer control through the script API: the same calls as DRIVE's
// agent (act, behavior_step, imagine, save, load), its own terms, DRIVE-only
// methods and keys as clear errors, and checkpoints that refuse the other kind.
import "_tiny" as t;

let wm = t::tiny_wm(1);
let starts = wm.train_step(t::tiny_batch(3, 4)).starts;
let opts = #{units: 16, layers: 2, horizon: 4, actor_lr: 1e-3, value_lr: 1e-3, seed: 3};
let dr = dreamer_agent(wm, opts);
assert_eq(dr.kind, "dreamer");
assert_eq(t::tiny_agent(wm, #{}).kind, "drive");
// agent(wm, #{kind: "dreamer"}) is the same constructor: the same weights.
let same = agent(wm, opts + #{kind: "dreamer"});
let pa = dr.parameters();
let pb = same.parameters();
assert(pa.keys().len() > 0, "parameters");
for k in pa.keys() {
    assert(k.starts_with("actor.") || k.starts_with("value."), k);
    assert_close(pa[k], pb[k], 0.0);
}
assert_err(|| agent(wm, #{kind: "ppo"}), "ppo");
assert_eq(agent(wm, #{kind: "dreamer", lambda: 0.9, units: 8, layers: 1}).kind, "dreamer");

// behavior_step: the shared names and Dreamer's own.
let s = dr.behavior_step(wm, starts);
for k in ["policy_loss", "value_loss", "policy_entropy", "actor_grad_norm", "value_grad_norm",
          "lambda_return", "value_mean", "imagined_reward"] {
    assert(k in s, `behavior_step lacks ${k}`);
}
assert(!("j_u" in s) && !("kl1" in s), "no DRIVE terms");
assert(s.actor_grad_norm > 0.0 && s.value_grad_norm > 0.0, `${s}`);
assert(s.value_loss >= 0.0, "0.5 weighted MSE");

// act: [n, A] in [-1, 1]; mean is deterministic; noise only for sampling.
let x = wm.filter(wm.init_state(5), zeros([5, 2]), randn([5, 5]));
let a = dr.act(x, #{mode: "sample"});
assert_eq(a.shape, [5, 2]);
assert(a.abs().max().item() <= 1.0, "actions in [-1, 1]");
let m = dr.act(x, #{mode: "mean"});
assert_close(m, dr.act(x, #{mode: "mean"}), 0.0);
let noisy = dr.act(x, #{mode: "sample", noise: 0.3});
assert(noisy.abs().max().item() <= 1.0, "noisy actions are clipped");
assert_err(|| dr.act(x, #{mode: "mean", noise: 0.3}), "collection");
assert_err(|| dr.act(x, #{mode: "sample", noise: -1.0}), "noise");
assert_eq(dr.imagine(wm, x, 3).actions.shape, [3, 5, 2]);

// DRIVE-only methods and keys say so.
assert_err(|| dr.return_dist(x, m), "DRIVE's");
assert_err(|| dr.n, "DRIVE's");
assert_err(|| dr.branching = false, "DRIVE's");
assert_err(|| dr.utility_name, "DRIVE's");
assert_err(|| dr.set_utility("logistic"), "DRIVE's");
assert_err(|| dreamer_agent(wm, #{n: 4}), "`n` is a DRIVE setting");
assert_err(|| dreamer_agent(wm, #{utility: "exp"}), "`utility` is a DRIVE setting");
assert_err(|| dreamer_agent(wm, #{lamda: 0.9}), "lamda");
assert_err(|| dreamer_agent(wm, #{horizon: 1}), "horizon");
assert_err(|| dr.horizon = 1, "at least 2");
dr.horizon = 3;
assert_eq(dr.horizon, 3);
assert_close(dr.gamma, 0.99, 1e-12);

// save / load reproduces outputs and the next update; the other kind is refused.
let path = `${run_dir()}/dreamer.ckpt`;
dr.save(path);
let other = dreamer_agent(wm, opts + #{seed: 99, horizon: 3});
other.load(path);
assert_close(other.act(x, #{mode: "mean"}), dr.act(x, #{mode: "mean"}), 0.0);
assert_eq(dr.behavior_step(wm, starts), other.behavior_step(wm, starts));
let drive = t::tiny_agent(wm, #{});
let drive_path = `${run_dir()}/drive.ckpt`;
drive.save(drive_path);
assert_err(|| drive.load(path), "'dreamer_agent' checkpoint, expected 'drive_agent'");
assert_err(|| dr.load(drive_path), "'drive_agent' checkpoint, expected 'dreamer_agent'");

// The evaluation action: tanh(mean) by default; Dreamer v1's mode of 100
// draws with eval_action "sample_mode", the same on every call (its draws are
// seeded from the act counter, which evaluation does not advance).
let x = starts;
let v1 = dreamer_agent(wm, opts + #{ eval_action: "sample_mode" });
assert_eq(dreamer_defaults().eval_action, "tanh_mean");
let m1 = v1.act(x, #{ mode: "mean" });
let m2 = v1.act(x, #{ mode: "mean" });
assert_close(m1, m2, 0.0);
let median = dr.act(x, #{ mode: "mean" });
assert((m1 - median).abs().max().item() > 1e-4, "the mode of 100 draws is not tanh(mean)");
assert(m1.abs().max().item() <= 1.0, "actions stay in [-1, 1]");
assert_err(|| dreamer_agent(wm, opts + #{ eval_action: "median" }), "eval_action");


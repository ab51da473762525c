// agent(wm, cfg): behavior_step reports every term; ablations change them as
// specified; act / return_dist shapes; kappa, N, H switches; save / load.
import "_tiny" as t;

let wm = t::tiny_wm(1);
let starts = wm.train_step(t::tiny_batch(3, 4)).starts;
let ag = t::tiny_agent(wm, #{});
let s = ag.behavior_step(wm, starts);
for k in ["kl1", "j_u", "kl2", "value_loss", "policy_loss", "policy_entropy",
          "posterior_entropy", "u_mean", "u_std", "actor_grad_norm", "value_grad_norm"] {
    assert(k in s, `behavior_step lacks ${k}`);
}
assert(s.kl1 > 0.0, "branching: KL1 > 0");
assert(s.kl2 > 0.0, "regularizer on: KL2 > 0");
// eq. 14, and with exp J_U is the mean H-step target.
assert_close(s.policy_loss, -s.j_u + s.kl1 + s.kl2, 1e-4);
assert(s.u_std > 0.0, "q(U|x,a) has spread");
assert_eq(ag.utility_name, "exp");

// Posterior = policy: KL1 is exactly 0; regularizer off: KL2 is exactly 0.
let nb = t::tiny_agent(wm, #{branching: false});
let s2 = nb.behavior_step(wm, starts);
assert_eq(s2.kl1, 0.0);
assert(s2.kl2 > 0.0, "KL2 stays");
let nr = t::tiny_agent(wm, #{regularizer: false});
let s3 = nr.behavior_step(wm, starts);
assert_eq(s3.kl2, 0.0);
assert_close(s3.policy_loss, -s3.j_u + s3.kl1, 1e-4);
// The switches are also properties.
nr.regularizer = true;
nr.branching = false;
let s4 = nr.behavior_step(wm, starts);
assert(s4.kl2 > 0.0 && s4.kl1 == 0.0, "switched at run time");

// N and H: more trajectories per start widen q(U|x,a) through Var[R + gamma^H mu].
let many = t::tiny_agent(wm, #{n: 4, horizon: 2});
assert_eq(many.n, 4);
assert_eq(many.horizon, 2);
let s5 = many.behavior_step(wm, starts);
assert(s5.u_std > 0.0, "N > 1 runs");
assert_err(|| many.n = 0, "at least 1");
assert_err(|| t::tiny_agent(wm, #{horizon: 0}), "horizon");
assert_err(|| t::tiny_agent(wm, #{nope: 1}), "nope");

// kappa is the world model's reward noise.
let _k = t::tiny_agent(wm, #{kappa: 0.3});
assert_eq(wm.kappa, 0.3);

// act and return_dist.
let x = wm.filter(wm.init_state(5), zeros([5, 2]), randn([5, 5]));
let a = ag.act(x, #{mode: "sample"});
assert_eq(a.shape, [5, 2]);
assert(a.abs().max().item() <= 1.0, "actions in [-1, 1]");
let m = ag.act(x, #{mode: "mean"});
assert_close(m, ag.act(x, #{mode: "mean"}), 0.0);
assert_err(|| ag.act(x, #{mode: "greedy"}), "mode");
let d = ag.return_dist(x, m);
assert_eq(d.mean.shape, [5]);
assert(d.std.min().item() > 0.0, "std > 0");
assert_err(|| ag.return_dist(x, zeros([4, 2])), "actions");

// save / load reproduces outputs and the next update.
let path = `${run_dir()}/agent.ckpt`;
ag.save(path);
let other = t::tiny_agent(wm, #{seed: 99});
other.load(path);
assert_close(other.act(x, #{mode: "mean"}), m, 0.0);
let next_a = ag.behavior_step(wm, starts);
let next_b = other.behavior_step(wm, starts);
assert_eq(next_a, next_b);
let pa = ag.parameters();
let pb = other.parameters();
for k in pa.keys() { assert_close(pa[k], pb[k], 0.0); }

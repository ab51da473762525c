// ag.imagine(wm, starts, H): a prior rollout under pi_theta from posterior
// states, with the reward head's prediction at every imagined state.
import "_tiny" as t;

let wm = t::tiny_wm(2);
let starts = wm.train_step(t::tiny_batch(3, 4)).starts;   // 12 posterior states
let ag = t::tiny_agent(wm, #{});
let d = ag.imagine(wm, starts, 5);
assert_eq(d.actions.shape, [5, 12, 2]);
assert_eq(d.reward_mean.shape, [5, 12]);
assert_eq(d.reward_std.shape, [5, 12]);
assert_eq(d.states.len, 60);
assert(d.reward_std.min().item() > 0.0, "the reward head's std is positive");
assert(d.actions.abs().max().item() <= 1.0, "actions lie in [-1, 1]");
// The mean policy is deterministic, so dreaming twice gives the same rollout
// up to the prior's sampled stochastic states; the first action depends only on the start.
let again = ag.imagine(wm, starts, 5);
assert_close(again.actions.select(0, 0), d.actions.select(0, 0), 0.0);
// Sampling draws different actions.
let s = ag.imagine(wm, starts, 5, #{mode: "sample"});
assert((s.actions.select(0, 0) - d.actions.select(0, 0)).abs().sum().item() > 0.0, "sampled actions differ from the mean");
assert_err(|| ag.imagine(wm, starts, 0), "horizon");
assert_err(|| ag.imagine(wm, starts, 3, #{mode: "greedy"}), "mode");

// wm.open_loop: the posterior over a context, then prior steps under the
// batch's actions; the errors it reports are those of the tensors it returns,
// and training on a fixed batch makes the open-loop reward prediction better.
import "_tiny" as t;

let wm = t::tiny_wm(11);
let batch = t::tiny_batch(4, 12);
let ol = wm.open_loop(batch, 5);
assert(ol.reward_pred.shape == [4, 7], `reward_pred ${ol.reward_pred.shape}`);
assert(ol.reward.shape == [4, 7], "reward");
assert(ol.obs_pred.shape == [4, 7, 5], `obs_pred ${ol.obs_pred.shape}`);
// The targets are the batch's own last 7 steps.
assert_close((ol.reward - batch.reward.slice(1, 5, 12)).abs().max().item(), 0.0, 1e-7);
assert_close((ol.obs - batch.obs.slice(1, 5, 12)).abs().max().item(), 0.0, 1e-6);
let mse = (ol.reward_pred - ol.reward).square().mean().item();
assert_close(ol.reward_mse, mse, 1e-6);
let obs_mse = (ol.obs_pred - ol.obs).square().sum(-1).mean().item();
assert_close(ol.obs_mse, obs_mse, 1e-5);
assert(ol.reward_mse_by_step.len() == 7, "one error per open-loop step");

let before = ol.reward_mse;
for i in 0..150 { wm.train_step(batch); }
let after = wm.open_loop(batch, 5).reward_mse;
assert(after < before * 0.5, `open-loop reward error ${before} -> ${after}`);

assert_err(|| wm.open_loop(batch, 0), "context must be in 1..12");
assert_err(|| wm.open_loop(batch, 12), "context must be in 1..12");

// Table 2's reward noise kappa comes from the task (0.3 sparse, 0.1
// walker-stand, 0 dense) unless the script or --set gives a number.
import "train" as train;

assert_eq(type_of(train::defaults().wm.kappa), "()");
assert_eq(train::config(#{ task: "ball_in_cup-catch" }).wm.kappa, 0.3);
assert_eq(train::config(#{ task: "finger-turn_hard" }).wm.kappa, 0.3);
assert_eq(train::config(#{ task: "cartpole-swingup_sparse" }).wm.kappa, 0.3);
assert_eq(train::config(#{ task: "walker-stand" }).wm.kappa, 0.1);
assert_eq(train::config(#{ task: "walker-walk" }).wm.kappa, 0.0);
assert_eq(train::config(#{ task: "cartpole-swingup" }).wm.kappa, 0.0);

// The script's own number wins, 0 included; config.json records the number.
assert_eq(train::config(#{ task: "finger-spin", wm: #{ kappa: 0.0 } }).wm.kappa, 0.0);
assert_eq(train::config(#{ task: "walker-walk", wm: #{ kappa: 0.2 } }).wm.kappa, 0.2);
assert_eq(train::resolved(train::config(#{ task: "reacher-hard" })).wm.kappa, 0.3);

// Every task is classified, with the reason from its reward definition.
for t in tasks() {
    let d = reward_density(t);
    assert_eq(d.kappa, task_kappa(t));
    assert(d.reason.len() > 10, `${t}: ${d.reason}`);
}
assert(reward_density("reacher-easy").sparse, "reacher-easy is sparse");
assert(!reward_density("cheetah-run").sparse, "cheetah-run is dense");
assert_err(|| task_kappa("walker-fly"), "walker-fly");

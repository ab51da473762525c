// set: wm.kappa=0.05
// `--set wm.kappa=...` overrides Table 2's value for the task.
import "train" as train;

let cfg = train::config(#{ task: "ball_in_cup-catch" });
assert_eq(cfg.wm.kappa, 0.05);
assert_eq(train::config(#{ task: "walker-walk", wm: #{ kappa: 0.2 } }).wm.kappa, 0.05);

// set: wm.kappa=0
// An integer --set is taken as the number it is: kappa 0 on a sparse task.
import "train" as train;

let cfg = train::config(#{ task: "ball_in_cup-catch" });
assert_eq(type_of(cfg.wm.kappa), "f64");
assert_eq(cfg.wm.kappa, 0.0);

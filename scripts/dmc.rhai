// DRIVE on any DeepMind Control task, from pixels by default:
//
//   drive run scripts/dmc.rhai --set task=cheetah-run
//   drive run scripts/dmc.rhai --set task=cartpole-swingup --set pixels=false
//   drive run scripts/dmc.rhai --set task=ball_in_cup-catch   # sparse: kappa 0.3 by default (Table 2)
//   drive run scripts/dmc.rhai --set task=finger-spin --set wm.kappa=0   # without the reward noise
//
// `tasks()` lists the names. Every key of train::config() can be --set.
import "train" as train;

let task = setting("task", "walker-walk");
if !tasks().contains(task) {
    throw `unknown task ${task}; available: ${tasks()}`;
}
let result = train::run(train::config(#{ task: task }));
print(`${task}: ${result.env_steps} env steps, last eval return ${result.last_eval}`);

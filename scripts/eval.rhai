// Evaluates a saved agent (DRIVE or the Dreamer control) and writes a video
// of the pixels beside the world model's reconstruction, and for DRIVE its
// return distribution:
//
//   drive run scripts/eval.rhai --set checkpoint=runs/walker/20261213-101500
//
// `checkpoint` is a run folder (its newest good checkpoint) or one
// checkpoint folder. The outputs go to this run's folder (--run-dir).
import "train" as train;

let path = setting("checkpoint");
let episodes = setting("episodes", 3);
let m = train::load_agent(path);
let out = run_dir();
let report = train::evaluate_agent(m, episodes, out);
print(`evaluated ${path}: return ${report.mean} +- ${report.std} over ${episodes} episode(s)`);
if report.dist == () {
    print("a Dreamer agent has no return distribution p(U|x,a)");
} else {
    print(return_histogram(report.dist, 15));
}
print(`wrote ${report.files}`);

// DRIVE on walker-walk from 64x64 pixels: the paper's configuration.
//
//   drive run scripts/walker.rhai                      # train (resumes an existing --run-dir)
//   drive run scripts/walker.rhai --set steps=200000   # any number can be changed
//
// Everything not given here is the paper's default (Table 2 and the
// schedule of DESIGN.md): replay 1e6, batch 50 x 50, RSSM 30/200/200,
// H = 15, N = 1, gamma 0.99, action repeat 2, 5000 random prefill steps,
// 100 updates every 1000 env steps, 10 eval episodes every 10k env steps.
import "train" as train;

let cfg = train::config(#{
    task: "walker-walk",
    pixels: true,
    utility: "exp",      // the paper's likelihood model u(U) = exp(U)
});
let result = train::run(cfg);
print(`walker-walk: ${result.env_steps} env steps, ${result.updates} updates, run folder ${result.run_dir}`);

// A quick run that visibly learns on a small CPU in about 15 minutes:
// cartpole-balance from its 5-d state vector with small networks and a
// faster schedule. Watch `eval` in the progress line climb from the random
// policy's return; plots/learning_curve.png shows it at the end.
//
//   drive run scripts/quick.rhai --run-dir runs/quick
import "train" as train;

let cfg = train::config(#{
    task: "cartpole-balance",
    pixels: false,            // the state vector, no rendering
    steps: 30000,
    prefill: 2000,            // the paper's 100 updates every 1000 env steps
    train_every: 1000,
    train_steps: 100,
    batch: 16,
    length: 32,
    eval_every: 5000,
    eval_episodes: 3,
    checkpoint_every: 10000,
    wm: #{ stoch: 16, belief: 64, hidden: 64, units: 64, layers: 2, free_nats: 3.0 },
    agent: #{ horizon: 10, units: 64, layers: 2, actor_lr: 2e-4, value_lr: 2e-4 },
});
let result = train::run(cfg);
print(`quick: ${result.env_steps} env steps, last eval return ${result.last_eval} (run folder ${result.run_dir})`);

// A quick run that visibly learns on a small CPU in about 15 minutes:
// cartpole-balance from its 5-d state vector with small networks and a
// faster schedule. Watch `eval` in the progress line climb from the random
// policy's return (about 270-410); plots/learning_curve.png shows it at the end.
//
//   drive run scripts/quick.rhai --run-dir runs/quick
//
// What differs from the paper's pixel configuration, and why:
// - free_nats 0.5: a 5-d state needs far fewer than the 3 nats of a 64x64
//   image, and under 3 nats the clamp leaves the prior untrained, so
//   imagination drifts (the open-loop reward error, `wm_openl_reward_mse` in
//   metrics.jsonl, stays near the reward variance);
// - the state scored by the Normal log-likelihood of its raw values at
//   sigma 0.1 (`obs_std`, train::config's value for state vectors; pixels
//   keep 1), not the state-vector default symlog_mse: on cartpole-balance
//   it reached 982 at 50k env steps where symlog_mse reached 724, and over
//   5 values sigma 1 lets the KL win and the model blurs the pole's angle
//   (DESIGN.md, decision 6);
// - pretrain 2000: world-model-only updates on the random prefill, so that
//   behavior learning starts on a model that predicts rewards open loop;
// - value_lr 1e-3, actor_lr 3e-4: with few updates, an 8e-5 Adam step moves
//   the value's mean too slowly to reach returns of order 100.
import "train" as train;

let cfg = train::config(#{
    task: "cartpole-balance",
    pixels: false,            // the state vector, no rendering
    steps: 30000,
    prefill: 5000,
    pretrain: 2000,
    train_every: 1000,        // the paper's 100 updates every 1000 env steps
    train_steps: 100,
    batch: 16,
    length: 32,
    eval_every: 5000,
    eval_episodes: 3,
    checkpoint_every: 10000,
    threads: 1,               // small networks: one thread wastes less on synchronisation
    wm: #{ stoch: 16, belief: 64, hidden: 64, units: 64, layers: 2, free_nats: 0.5,
           reconstruction: "normal_log_lik" },
    agent: #{ horizon: 15, units: 64, layers: 2, actor_lr: 3e-4, value_lr: 1e-3 },
});
let result = train::run(cfg);
print(`quick: ${result.env_steps} env steps, last eval return ${result.last_eval} (run folder ${result.run_dir})`);

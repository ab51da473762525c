// The mini suite's single run: DRIVE (or the Dreamer control) on a DMC task
// from its state vector, sized for a small CPU.
//
//   drive run scripts/mini.rhai --set task=cartpole-swingup --set behavior=dreamer --seed 1
//   drive sweep scripts/mini.rhai --grid task=cartpole-balance,cartpole-swingup,reacher-easy,walker-walk \
//       --grid behavior=drive,dreamer --seeds 0..2 -j 2      # the whole mini suite (README)
//
// Behavior learning keeps the paper's algorithm (Table 2, App. B): H = 15,
// N = 1, gamma 0.99, clip 100, Adam eps 1e-7, branching and the regularizer
// on, sampled imagined rewards, kappa by task (Table 2, `task_kappa`: 0.3 on the sparse reacher, finger and ball_in_cup).
// The Dreamer control keeps Dreamer's (lambda 0.95, exploration noise 0.3).
// What differs from the paper, and why:
// - the state vector instead of 64x64 pixels, and small networks (RSSM
//   16/64/64, heads 2x64): a 2-core CPU trains them in minutes;
// - batch 16 x 32 instead of 50 x 50: the same reason;
// - free nats 0.5 instead of 3: a low-dimensional state needs far fewer nats,
//   and under 3 nats the clamp leaves the prior untrained (measured, see
//   quick.rhai and `wm_openl_reward_mse` in the records);
// - the state vector's reconstruction: the world model's default for state
//   vectors, DreamerV3's symlog_mse, except on cartpole-balance, which keeps
//   the Normal log-likelihood of the raw values at sigma 0.1 (DESIGN.md,
//   decision 6). The paper scores pixels only. Measured at 50k env steps
//   (mean of 10 eval episodes): on walker-walk the raw-value Normal stays
//   at the random level at sigma 0.1 and 1 (33.5, 31.7) and symlog_mse
//   learns (203.3 and 175.6, seeds 0 and 1); on cartpole-balance sigma 0.1
//   reaches 982.3 and symlog_mse 724.2 (seed 0). At sigma 1 on balance the
//   model blurs the pole (KL at the free nats) and both methods plateau at
//   550-660;
// - 1000 world-model-only updates after the prefill (`pretrain`), shared by
//   both methods, so behavior learning starts on a model that predicts rewards;
// - actor lr 3e-4 and value lr 1e-3 for both methods, not 8e-5: Adam's step
//   moves a 64-unit head's output far less per update than a 300-unit one's,
//   and the value must reach returns of order 100 within a few thousand
//   updates. Measured: with 8e-5, DRIVE on cartpole-balance stayed at the
//   random policy's return (eval 359 at 50k env steps; random 146-412);
// - 50k env steps on cartpole-balance (the target's budget), 20k on the
//   others, 3 eval episodes every 5000 env steps instead of 10 every 10k.
import "train" as train;

let task = setting("task", "cartpole-balance");
let behavior = setting("behavior", "drive");
let cfg = train::config(#{
    task: task,
    behavior: behavior,
    pixels: false,
    steps: if task == "cartpole-balance" { 50000 } else { 20000 },
    prefill: 5000,
    pretrain: 1000,
    batch: 16,
    length: 32,
    eval_every: 5000,
    eval_episodes: 3,
    checkpoint_every: 10000,
    video: false,
    threads: 1,
    wm: #{ stoch: 16, belief: 64, hidden: 64, units: 64, layers: 2, free_nats: 0.5, kappa: (),
           reconstruction: if task == "cartpole-balance" { "normal_log_lik" } else { () },
           obs_std: 0.1 },
    agent: if behavior == "dreamer" {
        #{ units: 64, layers: 2, actor_lr: 3e-4, value_lr: 1e-3 }
    } else {
        #{ units: 64, layers: 2, actor_lr: 3e-4, value_lr: 1e-3, sample_rewards: true }
    },
});
let result = train::run(cfg);
print(`mini: ${task} ${behavior}: ${result.env_steps} env steps, last eval return ${result.last_eval} (${result.run_dir})`);

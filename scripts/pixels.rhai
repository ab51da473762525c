// The pixel suite's single run: DRIVE (or the Dreamer control) on a DMC task
// from 64x64 pixels, with the DMControl-100k conventions, sized for a 2-core CPU.
//
//   drive run scripts/pixels.rhai --set task=cartpole-swingup --set behavior=dreamer --seed 1
//   drive sweep scripts/pixels.rhai --grid task=cartpole-swingup,reacher-easy,ball_in_cup-catch,cheetah-run \
//       --grid behavior=drive,dreamer --seeds 0..3 -j 2 --threads 1 --root ~/drive-runs   # the suite (README)
//
// The DMControl-100k conventions (PlaNet's, then CURL's table):
// - 100k env steps (simulator steps), counted as train.rhai counts them;
// - PlaNet's action repeat by domain: cartpole 8, reacher 4, cheetah 4,
//   ball_in_cup 4, finger 2, walker 2 (other domains: Table 2's 2);
// - the score is the final eval: the mean return of 10 policy-mean episodes.
//
// Behavior learning keeps the paper's algorithm (Table 2, App. B): H = 15,
// N = 1, gamma 0.99, clip 100, Adam eps 1e-7, branching and the regularizer
// on, sampled imagined rewards, kappa by task (Table 2: 0.3 on the sparse
// reacher, ball_in_cup and finger), free nats 3, the decoder's sigma 1. The
// Dreamer control keeps Dreamer's (lambda 0.95, exploration noise 0.3). What
// differs from the paper's configuration, and why:
// - convolution depth 16 instead of 32 (`cnn_depth`: channels 16-32-64-128,
//   embedding 512), RSSM 30/128/128 instead of 30/200/200, reward head and
//   behavior MLPs 2 x 128 instead of 3 x 300, batch 8 x 32 instead of
//   50 x 50: the paper's model takes about 6 s per update on this 2-core
//   CPU; these sizes take 0.75 s (measured with one thread, beside a second
//   job; the README's cost table);
// - 40 updates every 1000 env steps instead of 100 (4000 in all instead of
//   10,000), and 200 world-model-only updates after the prefill (`pretrain`,
//   shared by both methods, as mini.rhai) so that behavior learning starts
//   on a model whose rewards are not noise: a run then fits in about an hour;
// - actor lr 3e-4 and value lr 1e-3 for both methods instead of 8e-5, as
//   mini.rhai measured for small heads (with 8e-5 a 64-unit DRIVE stayed at
//   the random policy's return on cartpole-balance);
// - frames drawn with `render: "fast"` (no shadow map, no multisampling):
//   13-22x faster than dm_control's exact pixels on the software renderer,
//   which differ by 8-16 of 255 per value on average (`drive bench render`);
//   `--set render=exact` gives dm_control's pixels;
// - eval every 20k env steps instead of 10k (10 episodes each, so the last
//   one is the DMControl-100k score), with an eval GIF and the open-loop
//   video (`videos/openl_*.gif`) at each.
import "train" as train;

let task = setting("task", "cartpole-swingup");
let behavior = setting("behavior", "drive");
let domain = task.split("-")[0];
let repeat = switch domain {
    "cartpole" => 8,
    "reacher" => 4,
    "cheetah" => 4,
    "ball_in_cup" => 4,
    "finger" => 2,
    "walker" => 2,
    _ => 2,
};
let agent_sizes = #{ units: 128, layers: 2, actor_lr: 3e-4, value_lr: 1e-3 };
let cfg = train::config(#{
    task: task,
    behavior: behavior,
    pixels: true,
    render: "fast",
    action_repeat: repeat,
    steps: 100000,
    prefill: 5000,
    pretrain: 200,
    train_every: 1000,
    train_steps: 40,
    batch: 8,
    length: 32,
    eval_every: 20000,
    eval_episodes: 10,
    checkpoint_every: 10000,
    video: true,
    video_frames: 100,
    threads: 1,
    wm: #{ cnn_depth: 16, stoch: 30, belief: 128, hidden: 128, units: 128, layers: 2 },
    agent: if behavior == "dreamer" { agent_sizes } else { agent_sizes + #{ sample_rewards: true } },
});
let result = train::run(cfg);
print(`pixels: ${task} ${behavior}: ${result.env_steps} env steps, last eval return ${result.last_eval} (${result.run_dir})`);

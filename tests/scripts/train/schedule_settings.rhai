// Schedule settings of 0: periods that would hang the loop or sizes that would
// fail later with an unrelated message are clear errors before anything is
// written; eval_every = 0 and checkpoint_every = 0 mean never.
import "train" as train;

let tiny = #{
    task: "cartpole-balance", pixels: false, steps: 200, episode_steps: 100,
    prefill: 100, train_every: 100, train_steps: 2, batch: 4, length: 8,
    eval_every: 100, eval_episodes: 1, checkpoint_every: 100, dist_states: 2,
    quiet: true, video: false,
    wm: #{ stoch: 4, belief: 8, hidden: 8, units: 16, layers: 1 },
    agent: #{ horizon: 3, units: 16, layers: 1 },
};
fn tiny_with(base, key, value) {
    let cfg = base;
    cfg[key] = value;
    train::config(cfg)
}
assert_err(|| train::run(tiny_with(tiny, "train_every", 0)), `"train_every" must be an int of at least 1, got 0`);
assert_err(|| train::run(tiny_with(tiny, "eval_episodes", 0)), "eval_every = 0 turns evaluation off");
assert_err(|| train::run(tiny_with(tiny, "dist_states", 0)), `"dist_states" must be an int of at least 1`);
assert_err(|| train::run(tiny_with(tiny, "batch", 0)), `"batch" must be`);
assert_err(|| train::run(tiny_with(tiny, "eval_every", -5)), `"eval_every" must be an int of at least 0, got -5`);
assert_err(|| train::run(tiny_with(tiny, "checkpoint_every", "often")), `"checkpoint_every" must be an int`);

// Never evaluate, never checkpoint on the way: the run ends with one checkpoint.
let cfg = tiny_with(tiny, "eval_every", 0);
cfg.checkpoint_every = 0;
let c = train::run(cfg);
assert(c.env_steps == 200, `env steps ${c.env_steps}`);
assert(c.evals == 0, `evals ${c.evals}`);
let kinds = read_metrics(c.run_dir + "/metrics.jsonl").map(|r| r.kind);
assert(!("eval" in kinds), `records ${kinds}`);
assert("train" in kinds, `records ${kinds}`);
let run = open_run(c.run_dir, train::resolved(cfg));
let cks = run.checkpoints();
assert(cks.len() == 1, `checkpoints ${cks}`);

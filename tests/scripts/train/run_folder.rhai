// The run folder: config.json, metrics.jsonl, checkpoints with the replay,
// NaN detection naming the term, and a savable RNG.
let dir = run_dir() + "/run";
let run = open_run(dir, #{ task: "walker-walk", steps: 100, lr: 6e-4 });
assert(!run.resumed, "a new folder is not resumed");
run.log(#{ kind: "train", env_steps: 10, loss: 1.5, terms: [1, 2] });
assert_err(|| run.log(#{ env_steps: 20, loss: 0.0 / 0.0 }), "`loss` is NaN");

// NaN/inf in a loss map stops the run, naming the term.
run.check_finite(#{ loss: 1.0, kl: 2.0 }, "world model");
let msg = assert_err(|| run.check_finite(#{ loss: 1.0, kl: 1.0 / 0.0 }, "world model"), "loss term `kl` is inf");
assert(msg.contains("no checkpoint was written yet"), msg);

// A checkpoint holding a JSON part, a file written by a part itself, and the replay.
let rb = replay(#{ capacity: 100, seed: 5 });
for t in 0..8 {
    rb.add(#{ obs: full([3], t * 1.0), reward: t * 1.0, discount: 1.0, first: t == 0, last: t == 7 }, [0.1]);
}
let w = run.begin_checkpoint(#{ env_steps: 10, task: "walker-walk" });
w.put_json("state.json", #{ env_steps: 10, rng_state: 123456789012345, x: 0.1 });
rb.save(w.path("extra/rb"));
w.put_replay(rb);
let ck = w.commit();
assert(ck.sequence == 0, `sequence ${ck.sequence}`);
assert_err(|| w.commit(), "already committed");
let msg2 = assert_err(|| run.check_finite(#{ value_loss: 0.0 / 0.0 }, "behavior"), "`value_loss` is NaN");
assert(msg2.contains("ckpt-000000"), msg2);

// One writer at a time: while `run` holds the folder, a second open is refused.
let held = assert_err(|| open_run(dir, #{ task: "walker-walk", steps: 500, lr: 6e-4 }), "is in use by another drive process (pid ");
run = ();
// Reopening the folder resumes it; other settings are refused.
assert_err(|| open_run(dir, #{ task: "cheetah-run", steps: 100, lr: 6e-4 }), "task");
let again = open_run(dir, #{ task: "walker-walk", steps: 500, lr: 6e-4 });
assert(again.resumed, "reopened folder is resumed");
let back = again.resume_point();
assert(back != (), "a checkpoint was found");
assert(back.json("state.json").rng_state == 123456789012345, "ints survive exactly");
assert(back.meta.env_steps == 10, `${back.meta}`);
back.check_meta(#{ task: "walker-walk" });
assert_err(|| back.check_meta(#{ task: "cheetah-run" }), "task");
assert_err(|| back.file("missing.pt"), "no part");
let rb2 = back.replay();
assert(rb2.len == 8, `${rb2}`);
assert_eq(rb2.sample_windows(5, 3).map(|w| w.start), rb.sample_windows(5, 3).map(|w| w.start));
assert(again.metrics().len() == 1, "metrics cut back to the checkpoint");
assert(open_checkpoint(dir).sequence == 0, "a run folder opens at its newest checkpoint");
// A run whose training completed marks its folder done (what drive sweep reads).
let done = again.mark_done(#{ env_steps: 10, steps: 500 });
assert(done.ends_with("/done.json"), done);
assert_err(|| again.mark_done(#{ env_steps: 0.0 / 0.0 }), "`env_steps` is NaN");

run = again;

// A savable RNG.
let g = rng(42);
let s = g.state;
let a = g.uniform([2, 3], -1.0, 1.0);
g.set_state(s);
assert_close(a, g.uniform([2, 3], -1.0, 1.0), 0.0);
assert(a.max().item() < 1.0 && a.min().item() >= -1.0, "in range");
let i = g.int(3, 5);
assert(i >= 3 && i < 5, `${i}`);

// Text histograms and plots.
let h = histogram([1.0, 2.0, 2.0, 3.0], 3);
assert(h.contains("4 samples"), h);
let d = #{ mean: tensor([0.0, 1.0]), std: tensor([1.0, 0.5]) };
assert(return_histogram(d, 10).contains("2 state(s)"), "return histogram");
plot_return_dist(run.plot_path("dist.png"), d, "test");
run.log(#{ env_steps: 20, eval_return: 3.0 });
run.log(#{ env_steps: 30, eval_return: 5.0 });
plot_learning_curve(run.metrics_path, run.plot_path("curve.png"), "env_steps", "eval_return", "test");
write_video(run.video_path("v.gif"), zeros([2, 3, 8, 8]).to("uint8"), zeros([2, 3, 8, 8]), 10);
assert(process_memory().rss_mib > 0.0, "memory is read");

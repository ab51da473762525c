// Does behavior learning still improve on this world model? From a saved
// agent (DRIVE or the Dreamer control), more behavior updates on the frozen
// world model and the saved replay, no new data, evaluating the policy mean
// as they go. A return that stays flat says the policy has converged on
// what the model imagines, so a plateau comes from the model (or the data),
// not from behavior learning; see also scripts/imagination_check.rhai.
//
//   drive run scripts/frozen_model_check.rhai --set checkpoint=runs/mini/RUN/seed-0 --set updates=3000
//
// Writes `frozen_model_check.md` (one row per block of `every` updates) to
// this run's folder; the checkpoint is only read.
import "train" as train;

let path = setting("checkpoint");
let n = setting("updates", 3000);
let every = setting("every", 500);
let episodes = setting("episodes", 5);
if n < 1 || every < 1 || episodes < 1 {
    throw `frozen_model_check: needs updates, every and episodes >= 1 (got ${n}, ${every}, ${episodes})`;
}
let m = train::load_agent(path);
let rb = m.ck.replay();
let e = train::make_env(m.cfg);
let before = train::eval_episodes(m, e, 0, episodes, "", "");
let keys = if m.ag.kind == "drive" { ["u_mean", "policy_entropy", "value_loss"] } else { ["value_mean", "policy_entropy", "value_loss"] };
let rows = `| behavior updates | eval return (mean of ${episodes}) | ${keys[0]} | ${keys[1]} | ${keys[2]} |` + "\n|---|---|---|---|---|\n";
rows += `| 0 | ${before.mean} | | | |` + "\n";
let returns = [before.mean];
let sums = #{};
for i in 0..n {
    let batch = rb.sample(m.cfg.batch, m.cfg.length);
    // The posterior states of the batch start imagination; the model is not updated.
    let b = m.ag.behavior_step(m.wm, m.wm.observe(batch).states);
    for k in keys { sums[k] = if k in sums { sums[k] + b[k] } else { 0.0 + b[k] }; }
    if (i + 1) % every == 0 || i + 1 == n {
        let done = (i % every) + 1;
        let r = train::eval_episodes(m, e, 0, episodes, "", "");
        returns.push(r.mean);
        rows += `| ${i + 1} | ${r.mean} | ${sums[keys[0]] / done} | ${sums[keys[1]] / done} | ${sums[keys[2]] / done} |` + "\n";
        print(`${i + 1} behavior updates: eval return ${r.mean}`);
        sums = #{};
    }
}
let md = `${run_dir()}/frozen_model_check.md`;
write_text(md, `# More behavior updates on the frozen world model of ${path}` + "\n\n"
    + `${m.cfg.task}, ${m.ag.kind}; the same ${episodes} eval episodes each time.` + "\n\n" + rows);
print(`frozen_model_check: ${md}`);
#{ returns: returns, table: md }

// Fig. 5 of the paper: (a) the policy entropy of DRIVE against DreamerV2's
// actor over training, and the returns they reach; (b) the imagination
// horizon H.
//
//   drive run scripts/fig5_entropy.rhai                     # CPU preset (state-based, small)
//   drive run scripts/fig5_entropy.rhai --set control=v1    # against the Dreamer v1 control
//   drive run scripts/fig5_entropy.rhai --set preset=paper  # walker-walk from pixels, 5 seeds, 1M steps
//
// DRIVE adds no exploration noise: its exploration comes from the
// distributional objective (the criterion rewards spread, J_KL2 keeps the
// policy near the posterior). The control is the one the paper compares
// with, DreamerV2's continuous actor (`--set control=v2`, the default): a
// Normal truncated to [-1, 1] with the entropy bonus 1e-4 (`agent.actor_dist:
// "trunc_normal"`, `agent.actor_entropy: 1e-4`), learning on lambda-returns
// through the same world model and collecting with noise 0.3. `--set
// control=v1` gives the Dreamer v1 control (tanh-Normal, no bonus) instead.
// The entropy is the one both agents log per update, `policy_entropy`, in
// action space, summed over the action's dimensions, at the imagined states:
// exact for DRIVE's Beta and the truncated Normal, the one-sample estimate
// -log p(a) for the tanh-Normal. The table gives it at initialisation (the
// run's first update, `first_update` in metrics.jsonl), at the first
// training phase and at the end. Every run is one process of a sweep, so a
// rerun resumes; `--set task=T` picks the task and any other `--set` goes to
// every run. Writes fig5_entropy.png and fig5_entropy.md into the run folder.
import "figures" as figures;

let preset = setting("preset", "cpu");
let p = switch preset {
    "cpu" => #{ script: "mini.rhai", task: "cartpole-balance", seeds: [0, 1], horizons: [5, 15, 30],
                set: #{ steps: 15000 } },
    "paper" => #{ script: "dmc.rhai", task: "walker-walk", seeds: [0, 1, 2, 3, 4], horizons: [5, 10, 15, 25],
                  set: #{} },
    _ => { throw `unknown preset '${preset}' (cpu or paper)`; }
};
let control = setting("control", "v2");
let control_set = switch control {
    "v2" => #{ "agent.actor_dist": "trunc_normal", "agent.actor_entropy": 1e-4 },
    "v1" => #{},
    _ => { throw `unknown control '${control}' (v2: DreamerV2's actor, v1: Dreamer v1's)`; }
};
let control_name = if control == "v2" { "DreamerV2 actor (control)" } else { "Dreamer v1 (control)" };
let jobs = setting("jobs", 2);
// `--set task=...` runs the figure on that task (the grid's, not passed on as a setting).
if has_setting("task") { p.task = setting("task", ""); }
let passed = p.set;
for k in settings().keys() {
    if !["preset", "jobs", "task", "behavior", "control"].contains(k) { passed[k] = settings()[k]; }
}
let script = `${script_dir()}/${p.script}`;
let out = run_dir();

// (a) DRIVE and the control on the same world model and schedule: two
// sweeps, as only the control takes its actor's keys.
let drive_runs = sweep(script, #{ dir: `${out}/a/drive`, grid: #{ task: [p.task], behavior: ["drive"] },
                                  seeds: p.seeds, set: passed, jobs: jobs });
let control_runs = sweep(script, #{ dir: `${out}/a/dreamer-${control}`,
                                    grid: #{ task: [p.task], behavior: ["dreamer"] },
                                    seeds: p.seeds, set: passed + control_set, jobs: jobs });
let entropy = [];
let returns = [];
let rows = "| method | final eval return | policy entropy at initialisation | first training phase | final |\n|---|---|---|---|---|\n";
for m in [#{ name: "DRIVE", runs: drive_runs }, #{ name: control_name, runs: control_runs }] {
    let dirs = figures::select(m.runs, #{});
    let e = figures::curve(dirs, "train", "policy_entropy");
    entropy.push(#{ name: m.name, x: e.x, y: e.y, lo: e.lo, hi: e.hi });
    let r = figures::curve(dirs, "eval", "eval_return");
    returns.push(#{ name: m.name, x: r.x, y: r.y, lo: r.lo, hi: r.hi });
    let init = figures::record_summary(dirs, "first_update", "policy_entropy", "first");
    let first = figures::record_summary(dirs, "train", "policy_entropy", "first");
    let last = figures::record_summary(dirs, "train", "policy_entropy", "last");
    rows += `| ${m.name} | ${figures::ci_text(figures::final_summary(dirs))} | ${figures::ci_text_digits(init, 3)} | ${figures::ci_text_digits(first, 3)} | ${figures::ci_text_digits(last, 3)} |` + "\n";
}
// (b) The horizon H of DRIVE's imagination.
let horizons = [];
let rows_b = "| H | final eval return |\n|---|---|\n";
for h in p.horizons {
    // H = 15 is the default: (a)'s DRIVE runs are those runs already.
    let dirs = if h == 15 && !("agent.horizon" in passed) {
        figures::select(drive_runs, #{})
    } else {
        let set = passed;
        set["agent.horizon"] = h;
        let runs = sweep(script, #{ dir: `${out}/b/h-${h}`, grid: #{ task: [p.task] }, seeds: p.seeds,
                                    set: set, jobs: jobs });
        figures::select(runs, #{})
    };
    let c = figures::curve(dirs, "eval", "eval_return");
    horizons.push(#{ name: `H = ${h}`, x: c.x, y: c.y, lo: c.lo, hi: c.hi });
    rows_b += `| ${h} | ${figures::ci_text(figures::final_summary(dirs))} |` + "\n";
}

let png = `${out}/fig5_entropy.png`;
plot_figure(png, #{
    title: `Fig. 5 on ${p.task} (${p.seeds.len()} seeds, 95% bootstrap CIs)`,
    columns: 3,
    panels: [
        #{ title: "(a) policy entropy", x_label: "env steps", y_label: "entropy (nats)", series: entropy },
        #{ title: "(a) eval return", x_label: "env steps", y_label: "eval return", series: returns },
        #{ title: "(b) horizon H (DRIVE)", x_label: "env steps", y_label: "eval return", series: horizons },
    ],
});
let md = `${out}/fig5_entropy.md`;
write_text(md, `# Fig. 5 on ${p.task} (preset ${preset}; mean [95% CI] over seeds ${p.seeds})`
    + "\n\n## (a) DRIVE against the " + control_name + "\n\n" + rows
    + "\nPolicy entropy in action space, nats, summed over the action's dimensions (a uniform action on [-1, 1]: ln 2 = 0.693 per dimension).\n"
    + "\n## (b) the horizon H\n\n" + rows_b);
print(`fig5: ${png}, ${md}`);
#{ png: png, table: md }

// Fig. 5 of the paper: (a) the policy entropy of DRIVE against the Dreamer
// control over training, and the returns they reach; (b) the imagination
// horizon H.
//
//   drive run scripts/fig5_entropy.rhai                     # CPU preset (state-based, small)
//   drive run scripts/fig5_entropy.rhai --set preset=paper  # walker-walk from pixels, 5 seeds, 1M steps
//
// DRIVE adds no exploration noise: its exploration comes from the
// distributional objective (the criterion rewards spread, J_KL2 keeps the
// policy near the posterior). Dreamer collects with noise 0.3 and learns on
// lambda-returns. The entropy is the one both agents log per update,
// `policy_entropy` (the policy's, summed over action dimensions, at the
// imagined states). Every run is one process of a sweep, so a rerun resumes;
// `--set task=T` picks the task and any other `--set` goes to every run. Writes fig5_entropy.png and
// fig5_entropy.md into the run folder.
import "figures" as figures;

let preset = setting("preset", "cpu");
let p = switch preset {
    "cpu" => #{ script: "mini.rhai", task: "cartpole-balance", seeds: [0, 1], horizons: [5, 15, 30],
                set: #{ steps: 15000 } },
    "paper" => #{ script: "dmc.rhai", task: "walker-walk", seeds: [0, 1, 2, 3, 4], horizons: [5, 10, 15, 25],
                  set: #{} },
    _ => { throw `unknown preset '${preset}' (cpu or paper)`; }
};
let jobs = setting("jobs", 2);
// `--set task=...` runs the figure on that task (the grid's, not passed on as a setting).
if has_setting("task") { p.task = setting("task", ""); }
let passed = p.set;
for k in settings().keys() {
    if !["preset", "jobs", "task", "behavior"].contains(k) { passed[k] = settings()[k]; }
}
let script = `${script_dir()}/${p.script}`;
let out = run_dir();

// (a) DRIVE and the Dreamer control on the same world model and schedule.
let methods = sweep(script, #{ dir: `${out}/a`, grid: #{ task: [p.task], behavior: ["drive", "dreamer"] },
                               seeds: p.seeds, set: passed, jobs: jobs });
let entropy = [];
let returns = [];
// The entropy at the first training phase (the mean over its updates, the
// nearest record to initialisation) beside the last, so that a reader sees
// where each method starts: a tanh-Normal at Dreamer's initial std piles its
// mass at +-1 and already scores far below a uniform action (0 nats per
// dimension on [-1, 1] is ln 2; see README "Fig. 5").
let rows = "| method | final eval return | policy entropy, first training phase | final policy entropy |\n|---|---|---|---|\n";
for m in ["drive", "dreamer"] {
    let dirs = figures::select(methods, #{ behavior: m });
    let name = if m == "drive" { "DRIVE" } else { "Dreamer (control)" };
    let e = figures::curve(dirs, "train", "policy_entropy");
    entropy.push(#{ name: name, x: e.x, y: e.y, lo: e.lo, hi: e.hi });
    let r = figures::curve(dirs, "eval", "eval_return");
    returns.push(#{ name: name, x: r.x, y: r.y, lo: r.lo, hi: r.hi });
    let first = if e.y.is_empty() { () } else { e.y[0] };
    let last = if e.y.is_empty() { () } else { e.y[e.y.len() - 1] };
    rows += `| ${name} | ${figures::ci_text(figures::final_summary(dirs))} | ${figures::num(first, 3)} | ${figures::num(last, 3)} |` + "\n";
}

// (b) The horizon H of DRIVE's imagination.
let horizons = [];
let rows_b = "| H | final eval return |\n|---|---|\n";
for h in p.horizons {
    // H = 15 is the default: (a)'s DRIVE runs are those runs already.
    let dirs = if h == 15 && !("agent.horizon" in passed) {
        figures::select(methods, #{ behavior: "drive" })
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
    + "\n\n## (a) DRIVE against the Dreamer control\n\n" + rows + "\n## (b) the horizon H\n\n" + rows_b);
print(`fig5: ${png}, ${md}`);
#{ png: png, table: md }

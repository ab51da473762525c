// Fig. 4 of the paper (App. C.2): what each part of DRIVE's objective does.
// (a) full DRIVE against posterior = policy (no branching, J_KL1 = 0) and
//     against no regularizer (J_KL2 = 0), aggregated over tasks;
// (b) the number N of imagined trajectories per start state, on one task;
// (c) seconds per iteration for each N, from the runs' own records.
//
//   drive run scripts/fig4_ablations.rhai                     # CPU preset (state-based, small)
//   drive run scripts/fig4_ablations.rhai --set preset=paper  # 5 pixel tasks x 5 seeds, 1M steps
//   drive run scripts/fig4_ablations.rhai --set jobs=4        # concurrent runs
//
// Every run is one `drive run` process of a sweep (see `drive doc sweep`);
// rerunning the script skips the finished runs and resumes the others.
// `--set task=T` runs it on T alone; any other `--set` (e.g. `--set steps=20000`)
// is passed on to every run.
// Writes fig4_ablations.png and fig4_ablations.md into the run folder.
import "figures" as figures;

let preset = setting("preset", "cpu");
let p = switch preset {
    // The mini suite's run script (state vector, small networks) on one task.
    "cpu" => #{ script: "mini.rhai", tasks: ["cartpole-balance"], seeds: [0, 1], ns: [1, 3, 5],
                set: #{ steps: 15000 } },
    // App. C.2: walker-walk, cheetah-run, quadruped-run, ball_in_cup-catch and
    // finger-spin from pixels with the paper's defaults; N on walker-walk.
    "paper" => #{ script: "dmc.rhai",
                  tasks: ["walker-walk", "cheetah-run", "quadruped-run", "ball_in_cup-catch", "finger-spin"],
                  seeds: [0, 1, 2, 3, 4], ns: [1, 3, 5], set: #{} },
    _ => { throw `unknown preset '${preset}' (cpu or paper)`; }
};
let jobs = setting("jobs", 2);
// `--set task=...` runs the figure on that one task (the grid's, not passed on as a setting).
if has_setting("task") { p.tasks = [setting("task", "")]; }
// Everything else given with --set goes to every run (later keys win).
let passed = p.set;
for k in settings().keys() {
    if !["preset", "jobs", "task"].contains(k) { passed[k] = settings()[k]; }
}
let script = `${script_dir()}/${p.script}`;
let out = run_dir();

// (a) The three variants, each a sweep over the tasks and seeds.
let variants = [
    #{ name: "DRIVE", dir: "drive", set: #{} },
    #{ name: "posterior = policy", dir: "posterior_is_policy", set: #{ "agent.branching": false } },
    #{ name: "no regularizer", dir: "no_regularizer", set: #{ "agent.regularizer": false } },
];
let curves_a = [];
let drive_runs = [];
// "all tasks" is the paper's aggregate (App. C.2): the task mean with the
// mean of the per-task 95% CIs; "pooled" bootstraps every task x seed run together.
let rows = "| variant | " + p.tasks.reduce(|s, t| s + t + " | ", "") + "all tasks: mean of task CIs | all tasks: pooled bootstrap |\n";
rows += "|---|" + p.tasks.reduce(|s, t| s + "---|", "") + "---|---|\n";
for v in variants {
    let set = passed;
    set.mixin(v.set);
    let runs = sweep(script, #{ dir: `${out}/a/${v.dir}`,
                                grid: #{ task: p.tasks }, seeds: p.seeds, set: set, jobs: jobs });
    if v.dir == "drive" { drive_runs = runs; }
    let dirs = [];
    let row = `| ${v.name} | `;
    for t in p.tasks {
        let d = figures::select(runs, #{ task: t });
        dirs += d;
        row += figures::ci_text(figures::final_summary(d)) + " | ";
    }
    rows += row + figures::ci_text(figures::mean_of_task_cis(runs, p.tasks)) + " | "
        + figures::ci_text(figures::final_summary(dirs)) + " |\n";
    let c = figures::curve(dirs, "eval", "eval_return");
    curves_a.push(#{ name: v.name, x: c.x, y: c.y, lo: c.lo, hi: c.hi });
}

// (b) N on the first task, the other settings DRIVE's.
let curves_b = [];
let rows_b = "| N | final eval return | seconds per iteration |\n|---|---|---|\n";
let spis = [];
for n in p.ns {
    // N = 1 is the default: (a)'s DRIVE runs on the first task are those runs already.
    let dirs = if n == 1 && !("agent.n" in passed) {
        figures::select(drive_runs, #{ task: p.tasks[0] })
    } else {
        let set = passed;
        set["agent.n"] = n;
        let runs = sweep(script, #{ dir: `${out}/b/n-${n}`, grid: #{ task: [p.tasks[0]] }, seeds: p.seeds,
                                    set: set, jobs: jobs });
        figures::select(runs, #{})
    };
    let spi = figures::spi_summary(dirs);
    spis.push(spi);
    rows_b += `| ${n} | ${figures::ci_text(figures::final_summary(dirs))} | ${figures::num(spi.mean, 3)} [${figures::num(spi.lo, 3)}, ${figures::num(spi.hi, 3)}] |` + "\n";
    let c = figures::curve(dirs, "eval", "eval_return");
    curves_b.push(#{ name: `N = ${n}`, x: c.x, y: c.y, lo: c.lo, hi: c.hi });
}
// (c) seconds per iteration against N, from the runs' own "train" records.
let curve_c = #{ name: "DRIVE", x: [], y: [], lo: [], hi: [] };
for i in 0..p.ns.len() {
    if spis[i].mean == () { continue; }
    curve_c.x.push(p.ns[i].to_float());
    curve_c.y.push(spis[i].mean);
    curve_c.lo.push(spis[i].lo);
    curve_c.hi.push(spis[i].hi);
}

let png = `${out}/fig4_ablations.png`;
plot_figure(png, #{
    title: `Fig. 4: ablations (${p.seeds.len()} seeds, 95% bootstrap CIs)`,
    columns: 3,
    panels: [
        #{ title: `(a) mean over ${p.tasks.len()} task(s)`, x_label: "env steps", y_label: "eval return", series: curves_a },
        #{ title: `(b) trajectories N on ${p.tasks[0]}`, x_label: "env steps", y_label: "eval return", series: curves_b },
        #{ title: `(c) seconds per iteration on ${p.tasks[0]}`, x_label: "N", y_label: "seconds per iteration", series: [curve_c] },
    ],
});
let md = `${out}/fig4_ablations.md`;
write_text(md, `# Fig. 4: ablations (preset ${preset}; final eval return, mean [95% CI] over seeds ${p.seeds})`
    + "\n\n## (a) branching and the regularizer\n\n" + rows + "\n## (b), (c) the number of trajectories N on " + p.tasks[0] + ": final return and seconds per iteration\n\n" + rows_b);
print(`fig4: ${png}, ${md}`);
#{ png: png, table: md }

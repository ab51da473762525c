// Fig. 2 of the paper (App. C.1): DRIVE's optimality criterion against the
// mean of the return distribution, across training.
//
//   drive run scripts/fig2_criterion.rhai                     # CPU preset, minutes
//   drive run scripts/fig2_criterion.rhai --set preset=paper  # walker-walk from pixels, 1M steps
//
// After every training phase, on the start states of its last update (the
// posterior states of a replay batch) and the policy's mean action there,
// it evaluates p_psi(U|x,a) and records (criterion_analysis, see `drive doc`):
// - the criterion E_p[exp U] from 1000 draws per point and the transformed
//   mean exp E_p[U], both normalised by exp U_max (Fig. 2, top);
// - in bins of 100 points ordered by the transformed mean, the correlation
//   of the std with each (Fig. 2, bottom).
// Writes fig2_criterion.png and fig2_criterion.md (the numbers) into the run folder.
//
// The CPU preset is quick.rhai's cartpole-balance from the state vector:
// small networks, so p_psi trains in minutes; its settings are explained there.
import "train" as train;

let preset = setting("preset", "cpu");
let base = switch preset {
    "cpu" => #{
        task: "cartpole-balance", pixels: false, steps: 20000, prefill: 5000, pretrain: 1000,
        batch: 16, length: 32, eval_every: 5000, eval_episodes: 3, checkpoint_every: 10000,
        threads: 1, video: false,
        wm: #{ stoch: 16, belief: 64, hidden: 64, units: 64, layers: 2, free_nats: 0.5,
               reconstruction: "normal_log_lik" },
        agent: #{ units: 64, layers: 2 },
    },
    "paper" => #{ task: "walker-walk", pixels: true },
    _ => { throw `unknown preset '${preset}' (cpu or paper)`; }
};
let samples = setting("samples", 1000);
let bin = setting("bin", 100);

base.after_phase = |wm, ag, starts| {
    let a = ag.act(starts, #{ mode: "mean" });
    let d = ag.return_dist(starts, a);
    let r = criterion_analysis(d, #{ samples: samples, bin: bin, seed: 0 });
    // Mean correlation over the bins (() when no bin has a defined one).
    let means = [];
    for xs in [r.r_std_criterion, r.r_std_mean] {
        let s = 0.0;
        for x in xs { s += x; }
        means.push(if xs.is_empty() { () } else { s / xs.len() });
    }
    #{
        kind: "criterion",
        r_std_criterion: means[0],
        r_std_mean: means[1],
        bins: r.r_std_criterion.len(),
        criterion: r.criterion,
        transformed_mean: r.transformed_mean,
    }
};
let cfg = train::config(base);
let result = train::run(cfg);

// ---- the figure and the table, from the run's records ----
let recs = [];
for r in read_metrics(`${result.run_dir}/metrics.jsonl`) {
    if r.kind == "criterion" { recs.push(r); }
}
if recs.is_empty() { throw "fig2: no training phase ran, so there is nothing to analyse"; }

// Top: three snapshots (first, middle, last phase), each point by its rank.
let top = [];
let picks = [0, recs.len() / 2, recs.len() - 1];
let seen = [];
for i in picks {
    if seen.contains(i) { continue; }
    seen.push(i);
    let r = recs[i];
    let ranks = [];
    for k in 0..r.criterion.len() { ranks.push(k.to_float()); }
    top.push(#{ name: `criterion, ${r.env_steps} steps`, x: ranks, y: r.criterion, points: true });
    top.push(#{ name: `exp(mean), ${r.env_steps} steps`, x: ranks, y: r.transformed_mean });
}
// Bottom: the correlations with the std over training.
let steps = [];
let rc = [];
let rm = [];
let rows = "| env steps | updates | bins | r(std, criterion) | r(std, exp mean) |\n|---|---|---|---|---|\n";
for r in recs {
    let c = if r.r_std_criterion == () { "-" } else { `${(r.r_std_criterion * 1000.0).round() / 1000.0}` };
    let m = if r.r_std_mean == () { "-" } else { `${(r.r_std_mean * 1000.0).round() / 1000.0}` };
    rows += `| ${r.env_steps} | ${r.updates} | ${r.bins} | ${c} | ${m} |` + "\n";
    if r.r_std_criterion != () && r.r_std_mean != () {
        steps.push(r.env_steps.to_float());
        rc.push(r.r_std_criterion);
        rm.push(r.r_std_mean);
    }
}
let panels = [#{ title: "criterion and transformed mean, sorted (normalised by exp U_max)",
                 x_label: "rank by transformed mean", y_label: "value", series: top }];
if !steps.is_empty() {
    panels.push(#{ title: "correlation with the std of p(U|x,a), per bin of similar mean",
                   x_label: "env steps", y_label: "Pearson r",
                   series: [#{ name: "r(std, criterion)", x: steps, y: rc },
                            #{ name: "r(std, exp mean)", x: steps, y: rm }] });
}
let png = `${result.run_dir}/fig2_criterion.png`;
plot_figure(png, #{ title: `Fig. 2: criterion vs mean on ${cfg.task}`, panels: panels });
let md = `${result.run_dir}/fig2_criterion.md`;
write_text(md, `# Fig. 2: criterion analysis, ${cfg.task} (preset ${preset})` + "\n\n" + rows);
print(`fig2: ${recs.len()} analyses; ${png}, ${md}`);
#{ analyses: recs.len(), png: png, table: md }

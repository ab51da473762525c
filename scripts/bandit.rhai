// Fig. 3 of the paper (App. C.3): DRIVE against epsilon-greedy on the
// 6-armed truncated-Normal bandit, over many seeds.
//
//   drive run scripts/bandit.rhai                       # 50 seeds x 1000 steps
//   drive run scripts/bandit.rhai --set seeds=5 --set steps=200
//   drive run scripts/bandit.rhai --set critic=adam --set critic_lr=0.2
//   drive run scripts/bandit.rhai --set regularizer=false   # J_KL2 off (Fig. 4a's ablation)
//
// Writes bandit.png (average adjusted regret per step, eq. 28; proportion of
// the optimal arm a_4; visitation of every arm) into the run directory and
// prints the headline figures of both methods.

let seeds = setting("seeds", 50);
let steps = setting("steps", 1000);
let epsilon = setting("epsilon", 0.1);
let first_seed = setting("first_seed", 0);

// DRIVE's learner settings: only those given with --set are passed, the rest
// keep the defaults of `bandit_experiment` (see `drive doc`).
let cfg = #{method: "drive", seeds: seeds, steps: steps, first_seed: first_seed,
            utility: utility("exp")};
for key in ["actor_lr", "critic", "critic_lr", "updates_per_step", "value_init_mean",
            "value_init_std", "min_std", "quadrature_nodes", "regularizer", "critic_all_arms"] {
    let v = setting(key, ());
    if v != () { cfg[key] = v; }
}
let drive = bandit_experiment(cfg);
let greedy = bandit_experiment(#{method: "greedy", seeds: seeds, steps: steps, first_seed: first_seed,
                                epsilon: epsilon});

fn report(r) {
    let s = r.summary;
    let picks = [];
    for p in s.pick_rate_last100 { picks.push(p.to_string()); }
    print(`${s.method}: ${s.seeds} seeds x ${s.steps} steps, ${s.seconds} s`);
    print(`  adjusted regret per step rho(T)/T (eq. 28): ${s.final_average_regret}`);
    print(`  optimal arm a_4 over the last 100 steps:    ${s.optimal_action_last100}`);
    print(`  share of all pulls on a_4 / a_5:            ${s.visitation_arm4} / ${s.visitation_arm5}`);
    print(`  pick rate per arm a_1..a_6, last 100 steps: ${picks}`);
    s
}

let sd = report(drive);
let sg = report(greedy);
let png = `${run_dir()}/bandit.png`;
let how = bandit_plot([drive, greedy], png);
print(`plot: ${png} (${how})`);
#{drive: sd, greedy: sg, plot: png}

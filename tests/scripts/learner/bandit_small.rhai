// The bandit experiment of Fig. 3 at a small size: curves, summary, plot.
let d = bandit_experiment(#{method: "drive", seeds: 3, steps: 40});
let g = bandit_experiment(#{method: "greedy", seeds: 3, steps: 40, epsilon: 0.1});
assert_eq(d.method, "drive");
assert_eq(d.optimal_arm, 3);
assert_eq(d.average_regret.len(), 40);
assert_eq(d.visitation.len(), 6);
let s = d.summary;
for k in ["final_average_regret", "optimal_action_last100", "visitation_arm4", "visitation_arm5", "pick_rate_last100"] {
    assert(k in s, `summary lacks ${k}`);
}
assert(s.final_average_regret >= 0.0, "regret is non-negative");
let total = 0.0;
for v in d.visitation { total += v[39]; }
assert_close(total, 1.0, 1e-9);
let r = bandit_plot([d, g], `${run_dir()}/bandit.png`);
assert(r == "with_text" || r == "without_text", r);
// a script utility goes through the same objective
let u = bandit_experiment(#{method: "drive", seeds: 2, steps: 10, utility: utility(|x| x)});
assert_eq(u.average_regret.len(), 10);
assert_err(|| bandit_experiment(#{method: "ucb"}), "unknown method");
assert_err(|| bandit_experiment(#{seeds: 0}), "seeds");
// the Adam critic (also fitting every pulled arm) and the no-regularizer
// ablation run the same curves
let all = bandit_experiment(#{method: "drive", seeds: 2, steps: 10, critic: "adam", critic_lr: 0.1,
                              critic_all_arms: true});
assert_eq(all.visitation.len(), 6);
let plain = bandit_experiment(#{method: "drive", seeds: 2, steps: 10, regularizer: false});
assert_eq(plain.average_regret.len(), 10);
assert_err(|| bandit_experiment(#{critic: "sgd"}), "unknown critic");
assert_err(|| bandit_experiment(#{critic: "exact", value_init_std: 0.0}), "value_init_std");
assert_err(|| bandit_experiment(#{regularizer: 1}), "bool");

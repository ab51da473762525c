// The Dreamer v1 control (Hafner et al. 2020) on walker-walk from 64x64
// pixels: the settings of scripts/walker.rhai with Dreamer's behavior
// learning in place of DRIVE's, so that the two runs differ only there.
//
//   drive run scripts/dreamer.rhai                       # pairs with scripts/walker.rhai
//   drive run scripts/dreamer.rhai --set steps=200000    # any number can be changed
//   drive run scripts/walker.rhai --set behavior=dreamer # the same control from walker.rhai
//   drive run scripts/quick.rhai --set behavior=dreamer  # the CPU preset: quick.rhai's
//                                                        # cartpole-balance from states
//
// Shared with DRIVE (stdlib/train.rhai): the world model and its updates,
// the replay, the schedule (prefill, 100 updates every 1000 env steps), the
// evaluation with the policy mean and the network sizes (3 x 300 ELU).
// Dreamer's own (its define_config): a tanh-Normal actor (init std 5),
// a value regressed on λ-returns (λ = 0.95, H = 15, gamma 0.99), Adam lr
// 8e-5 for both, clip 100, and Normal(0, 0.3) exploration noise on the
// collected actions (`expl_noise`; DRIVE adds none). Evaluation skips the
// return-distribution plot: Dreamer has no p(U|x,a).
import "train" as train;

let cfg = train::config(#{
    task: "walker-walk",
    pixels: true,
    behavior: "dreamer",
    agent: #{ lambda: 0.95 },   // listed so that `--set agent.lambda=...` reaches it
});
let result = train::run(cfg);
print(`dreamer control on ${cfg.task}: ${result.env_steps} env steps, ${result.updates} updates, run folder ${result.run_dir}`);

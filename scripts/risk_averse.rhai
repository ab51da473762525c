// A risk-averse DRIVE agent: the same loop with a bounded likelihood model,
// u(U) = sigmoid(k (U - c)). Its log is concave, so in J_U = E[log u(U)]
// spread in the return costs more than it gains: the agent prefers
// reliable returns. Change the shape with --set utility_opts.k=... / .c=...
import "train" as train;

let cfg = train::config(#{
    task: "walker-walk",
    utility: "logistic",
    utility_opts: #{ k: 0.1, c: 50.0 },
});
train::run(cfg);

// A risk-seeking DRIVE agent: a script-defined likelihood model whose log is
// convex, log u(U) = t * exp(U / t). Jensen's bound E[log u(U)] then rewards
// spread in the return. The closure runs natively on whole batches with
// autograd, like a built-in transform.
import "train" as train;

let t = setting("temperature", 50.0);
let cfg = train::config(#{
    task: "walker-walk",
    utility: |u| (u / t).exp() * t,
});
train::run(cfg);

// Helpers for the learner fixtures: a tiny vector world model and a batch.

fn tiny_wm(seed) {
    world_model(#{obs: "vector", obs_dim: 5, action_dim: 2, stoch: 4, belief: 8,
                  hidden: 16, units: 32, layers: 2, seed: seed})
}

fn tiny_batch(b, l) {
    batch(#{
        obs: randn([b, l, 5]),
        action: rand([b, l, 2]) * 2.0 - 1.0,
        reward: rand([b, l]),
        discount: ones([b, l]),
        first: zeros([b, l]),
    })
}

fn tiny_agent(wm, opts) {
    let cfg = #{units: 16, layers: 2, horizon: 4, actor_lr: 1e-3, value_lr: 1e-3, seed: 3};
    for k in opts.keys() { cfg[k] = opts[k]; }
    agent(wm, cfg)
}

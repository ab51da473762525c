// Every suite task runs from a script, with pixels and without.
let names = tasks();
assert(names.len() >= 15, `expected at least 15 tasks, got ${names.len()}`);
for want in ["ball_in_cup-catch", "cheetah-run", "finger-spin", "finger-turn_easy",
             "finger-turn_hard", "quadruped-walk", "quadruped-run", "reacher-easy",
             "walker-stand", "walker-walk", "walker-run", "cartpole-balance",
             "cartpole-swingup", "pendulum-swingup", "reacher-hard"] {
    assert(names.contains(want), `tasks() lacks ${want}`);
}
for name in ["ball_in_cup-catch", "cheetah-run", "finger-spin", "finger-turn_easy",
             "finger-turn_hard", "quadruped-walk", "quadruped-run", "reacher-easy",
             "walker-stand", "walker-walk", "walker-run", "cartpole-balance",
             "cartpole-swingup", "pendulum-swingup", "reacher-hard"] {
    // Proprioceptive: a float32 vector in dm_control's order.
    let e = env(name, #{pixels: false, seed: 1});
    assert(e.name == name, "name");
    let t = e.reset();
    let start = t.obs;
    assert(t.first && !t.last, `${name}: reset is a first step`);
    assert(t.reward == 0.0 && t.discount == 1.0, `${name}: reset reward/discount`);
    assert(t.obs.dtype == "float32", `${name}: proprio dtype ${t.obs.dtype}`);
    assert(t.obs.shape == e.obs_shape, `${name}: obs shape ${t.obs.shape} vs ${e.obs_shape}`);
    let d = 0;
    for k in e.obs_spec.keys() {
        let n = 1;
        for s in e.obs_spec[k] { n *= s; }
        d += n;
    }
    assert(e.obs_shape == [d], `${name}: flat size ${e.obs_shape} vs spec total ${d}`);
    for i in 0..3 {
        t = e.step(rand([e.action_dim]) * 2.0 - 1.0);
        assert(!t.first, `${name}: step is not first`);
        assert(t.reward >= 0.0 && t.reward <= 2.0, `${name}: reward ${t.reward} (two repeats)`);
    }
    // Pixels: uint8 [3, 64, 64].
    let p = env(name, #{pixels: true, size: 64, seed: 1});
    let t = p.reset();
    assert(t.obs.dtype == "uint8", `${name}: pixel dtype`);
    assert(t.obs.shape == [3, 64, 64], `${name}: pixel shape ${t.obs.shape}`);
    assert(p.obs_shape == [3, 64, 64], `${name}: pixel obs_shape`);
    assert(p.obs_spec.pixels == [3, 64, 64], `${name}: obs_spec.pixels`);
    for i in 0..2 { t = p.step(zeros([p.action_dim])); }
    assert(t.obs.shape == [3, 64, 64], `${name}: pixel shape after steps`);
    // Not a blank frame.
    assert(t.obs.float().std().item() > 1.0, `${name}: frame is flat`);
    // The same seed gives the same episode start.
    let q = env(name, #{pixels: false, seed: 1});
    assert_close(q.reset().obs, start, 0.0);
}

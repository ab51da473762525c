// A fixed seed gives bitwise identical world-model and behavior steps, acting
// included, whatever else drew from libtorch's generator in between.
import "_tiny" as t;

let batch = t::tiny_batch(3, 4);
fn run(batch) {
    let wm = t::tiny_wm(11);
    wm.kappa = 0.3;
    let ag = t::tiny_agent(wm, #{seed: 11, n: 2});
    let log = [];
    for i in 0..2 {
        let out = wm.train_step(batch);
        let _noise = randn([5]);
        let s = ag.behavior_step(wm, out.starts);
        out.remove("starts");
        log.push(out);
        log.push(s);
    }
    let x = wm.filter(wm.init_state(3), zeros([3, 2]), batch.obs.select(1, 0));
    #{log: log, action: ag.act(x), params: ag.parameters()}
}
let a = run(batch);
let _more = randn([17]);
let b = run(batch);
assert_eq(a.log, b.log);
assert_close(a.action, b.action, 0.0);
for k in a.params.keys() { assert_close(a.params[k], b.params[k], 0.0); }

// Is the world model right where the policy goes? Runs one policy-mean
// episode of a saved agent (DRIVE or the Dreamer control), and from the
// filtered state at agent step `t` imagines `k` steps `draws` times under
// the same policy (its mean), as behavior learning does. Writes, into this
// run's folder, the decoded imagined state against the real one (a
// state-vector run: value by value, mean and the band of the draws; a pixel
// run: imagination_check.gif, real | imagined mean | |error| frame by
// frame), the squared error per step and the imagined reward against the
// real reward.
//
//   drive run scripts/imagination_check.rhai --set checkpoint=runs/mini/RUN/seed-0
//   drive run scripts/imagination_check.rhai --set checkpoint=... --set t=100 --set k=40
//
// How the README's cartpole-balance plateau was found: at obs_std 1 the
// imagined pole falls within 40-50 steps while the real one stays up; at
// obs_std 0.1 the two agree (DESIGN.md, decision 6).
import "train" as train;

let path = setting("checkpoint");
let t_start = setting("t", 20);
let k_steps = setting("k", 60);
let draws = setting("draws", 32);
let shown = setting("dims", 6);
if t_start < 0 || k_steps < 1 || draws < 2 || shown < 1 {
    throw `imagination_check: needs t >= 0, k >= 1, draws >= 2 and dims >= 1 (got t ${t_start}, k ${k_steps}, draws ${draws}, dims ${shown})`;
}
let m = train::load_agent(path);
let cfg = m.cfg;
// The observation in the decoder's space: pixels as x / 255 - 0.5.
let as_model_input = |obs| if cfg.pixels { obs.float() / 255.0 - 0.5 } else { obs };

// The real episode, far enough to cover t + k.
let e = train::make_env(cfg);
let a_dim = e.action_dim;
let ts = train::reset_episode(e, cfg, 0, true);
let latent = m.wm.init_state(1);
let prev = zeros([1, a_dim]);
let real_obs = [];
let real_rewards = [];
let start = ();
let steps = 0;
while !ts.last && real_obs.len() <= t_start + k_steps {
    latent = m.wm.filter(latent, prev, ts.obs);
    real_obs.push(as_model_input.call(ts.obs).reshape([-1]));
    if real_obs.len() == t_start + 1 { start = latent; }
    let a = m.ag.act(latent, #{ mode: "mean" });
    ts = e.step(a.reshape([a_dim]));
    steps += cfg.action_repeat;
    if steps >= cfg.episode_steps { ts.last = true; }
    real_rewards.push(ts.reward);
    prev = a;
}
if real_obs.len() <= t_start + k_steps {
    throw `imagination_check: the episode has ${real_obs.len()} agent steps, fewer than t + k + 1 = ${t_start + k_steps + 1}`;
}

// `draws` copies of the start state, imagined k steps ahead.
let beliefs = [];
let stochs = [];
for i in 0..draws { beliefs.push(start.belief); stochs.push(start.stoch); }
let im = m.ag.imagine(m.wm, latent(cat(beliefs, 0), cat(stochs, 0)), k_steps, #{ mode: "mean" });
let decoded = m.wm.decode(im.states).reshape([k_steps, draws, -1]);
let dim = decoded.shape[2];

let shown = if cfg.pixels { 0 } else if shown < dim { shown } else { dim };
let out = run_dir();
let files = [];
if cfg.pixels {
    // Frame by frame: the real frames, the mean of the imagined ones, |error|
    // (shifted by -0.5 so that 0 shows black).
    let size = cfg.size;
    let real = stack(real_obs.extract(t_start + 1, k_steps), 0).reshape([k_steps, 3, size, size]);
    let imagined = decoded.mean(1).reshape([k_steps, 3, size, size]).clamp(-0.5, 0.5);
    let gif = `${out}/imagination_check.gif`;
    write_video_panels(gif, [real, imagined, (imagined - real).abs() - 0.5], 10);
    files.push(gif);
}

let xs = [];
for k in 1..=k_steps { xs.push(k.to_float()); }
let panels = [];
for d in 0..shown {
    let mean = []; let lo = []; let hi = []; let real = [];
    for k in 0..k_steps {
        let v = decoded[k].index_select(1, arange(d, d + 1)).reshape([-1]);
        let mu = v.mean().item();
        let sd = v.std().item();
        mean.push(mu); lo.push(mu - sd); hi.push(mu + sd);
        real.push(real_obs[t_start + k + 1][d].item());
    }
    panels.push(#{ title: `state value ${d}`, x_label: "steps ahead", y_label: "value", series: [
        #{ name: "imagined (mean +- std of the draws)", x: xs, y: mean, lo: lo, hi: hi },
        #{ name: "real", x: xs, y: real },
    ] });
}
let err = [];
let img_reward = [];
let real_reward = [];
let rows = `| steps ahead | squared error of the imagined mean ${if cfg.pixels { "image (x/255 - 0.5)" } else { "state" }} | imagined reward | real reward |` + "\n|---|---|---|---|\n";
for k in 0..k_steps {
    let d = decoded[k].mean(0) - real_obs[t_start + k + 1];
    let se = (d * d).sum().item();
    let ir = im.reward_mean[k].mean().item();
    let rr = real_rewards[t_start + k];
    err.push(se); img_reward.push(ir); real_reward.push(rr);
    rows += `| ${k + 1} | ${se} | ${ir} | ${rr} |` + "\n";
}
panels.push(#{ title: if cfg.pixels { "squared error, summed over the image" } else { "squared error, summed over the state" }, x_label: "steps ahead", y_label: "error", series: [
    #{ name: "imagined mean vs real", x: xs, y: err },
] });
panels.push(#{ title: "reward", x_label: "steps ahead", y_label: "reward", series: [
    #{ name: "imagined (mean of the draws)", x: xs, y: img_reward },
    #{ name: "real", x: xs, y: real_reward },
] });
let png = `${out}/imagination_check.png`;
plot_figure(png, #{
    title: `${cfg.task}: ${draws} imagined rollouts from agent step ${t_start} against the real episode (${m.ag.kind})`,
    columns: 3,
    panels: panels,
});
let md = `${out}/imagination_check.md`;
write_text(md, `# Imagination against the real episode: ${cfg.task}, ${path}` + "\n\n"
    + `From agent step ${t_start}, ${draws} draws, the policy mean (${m.ag.kind}).` + "\n\n" + rows);
files += [png, md];
print(`imagination_check: ${files}`);
#{ png: png, table: md, files: files, squared_error: err, imagined_reward: img_reward, real_reward: real_reward }

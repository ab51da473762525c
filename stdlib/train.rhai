//! The DRIVE training loop: `import "train" as train;`
//!
//! ```rhai
//! import "train" as train;
//! let cfg = train::config(#{task: "walker-walk"});   // defaults <- the script <- --set
//! train::run(cfg);
//! ```
//!
//! The schedule of the code the paper built on is the default (DESIGN.md):
//! `prefill` random env steps, then collection with the policy (no
//! exploration noise), `train_steps` updates every `train_every` env steps,
//! and `eval_episodes` episodes with the policy mean every `eval_every` env
//! steps. Env steps count simulator control steps, so one agent step is
//! `action_repeat` env steps. `eval_every = 0` and `checkpoint_every = 0`
//! mean never (a run still checkpoints at its end and when interrupted);
//! `train_every`, `eval_episodes`, `dist_states`, `batch`, `length`,
//! `action_repeat` and `episode_steps` must be at least 1 (see
//! `check_schedule`).
//!
//! Every value of `config()` can be given by the script and then by
//! `--set key=value` (`--set wm.belief=100`, `--set agent.horizon=5` for the
//! nested maps). The script can also swap, in the map it passes:
//! - `utility`: a name (`"exp"`, `"logistic"`, ...) with `utility_opts`, a
//!   `utility(...)` handle, or a closure `|u| log_u` over a Tensor;
//! - `behavior`: `()` or `"drive"` (DRIVE's agent), `"dreamer"` (the
//!   Dreamer v1 control: `dreamer_agent`, with `agent.lambda` and the
//!   other Dreamer keys; `--set behavior=dreamer` works too), or a closure
//!   `|wm, ag, starts| terms_map` replacing `ag.behavior_step(wm, starts)`
//!   of a DRIVE agent (the behavior objective). World model, replay,
//!   schedule and evaluation are the same for all, so a comparison isolates
//!   behavior learning;
//! - `expl_noise`: the std of Normal exploration noise added to the
//!   collected actions and clipped to [-1, 1]. Not in `defaults()`: when
//!   the script does not give it, `config()` sets the behavior's own, 0.3
//!   for "dreamer" (Dreamer v1's `expl_amount`) and 0 for DRIVE (the paper
//!   adds none); `--set expl_noise=...` changes it;
//! - the ablation switches in `agent` (`branching`, `regularizer`, `n`, `horizon`).
//!
//! Run folder: `config.json`, `metrics.jsonl` (records with `kind` =
//! "train", "episode" or "eval"), `checkpoints/`, `plots/`, `videos/`, and
//! `done.json` once training completed (not after an interrupt).
//! Running the same script on an existing run folder resumes it from its last
//! good checkpoint; Ctrl-C / SIGTERM finishes the current episode (or update),
//! saves a checkpoint and stops. On the CPU a resumed run is bitwise identical
//! to an uninterrupted one: the checkpoint holds the models and optimisers,
//! the replay buffer, the random generators' states and the counters, and
//! episodes are seeded by their index.
//!
//! Inspection, e.g. in `drive repl`:
//!
//! ```rhai
//! let m = train::load_agent("runs/walker/20261213-101500");   // a run folder or a checkpoint
//! let d = train::return_dist_at(m, 50);      // p(U|x,a) at 50 states of an episode
//! print(return_histogram(d, 20));            // as a terminal histogram
//! plot_return_dist("dist.png", d, "walker"); // or a PNG
//! criterion(d, utility("logistic"));         // log E[u(U)] under another utility
//! ```

/// Keys of metrics records that measure time or memory, so differ between
/// two runs of the same settings (everything else is reproducible).
fn timing_keys() {
    ["wall_s", "spi", "env_sps", "update_s", "rss_mib", "peak_mib", "eval_s"]
}

/// The defaults: the paper's configuration (Table 2) and schedule, each
/// written once in Rust (`train_defaults()`, which `drive doc` lists with
/// every key): the loop's own keys (task, environment, replay, schedule,
/// `quiet`, `threads`, `precision`), `wm` (`world_model_defaults()`) and
/// `agent` (`agent_defaults()`), the utility "exp" and no behavior closure.
/// kappa () takes Table 2's reward noise for the task (`task_kappa(task)`:
/// 0.3 sparse, 0.1 walker-stand, 0 dense); obs_std () is the decoder's sigma
/// by observation (`default_obs_std(pixels)`, the world model's own rule);
/// `config()` writes the resolved numbers, so config.json shows them.
fn defaults() {
    train_defaults()
}

/// Is `v` a plain value that `--set` can give?
private fn is_plain(v) {
    let t = type_of(v);
    t == "i64" || t == "f64" || t == "bool" || t == "string" || t == "char"
}

/// `defaults()`, then the script's `overrides` (a map merges into the map
/// it replaces), then `--set`; what is left open is resolved there, and a
/// key or type no part takes is an error naming it (`train_config`).
/// With `behavior: "dreamer"` (or `--set behavior=dreamer`), `agent` holds
/// the control's keys (`dreamer_defaults()`), so `--set agent.lambda=...`
/// reaches them.
fn config(overrides) {
    train_config(overrides)
}

/// The settings as plain values, for config.json and checkpoint checks.
fn resolved(cfg) {
    let out = #{};
    for k in cfg.keys() {
        let v = cfg[k];
        if type_of(v) == "map" {
            let sub = #{};
            for j in v.keys() {
                if is_plain(v[j]) { sub[j] = v[j]; }
            }
            out[k] = sub;
        } else if is_plain(v) {
            out[k] = v;
        } else if v == () {
            out[k] = ();
        } else {
            out[k] = `custom ${type_of(v)}`;
        }
    }
    out
}

/// Refuses a schedule the loop cannot follow, before anything is written
/// (`check_schedule`, in Rust): sizes and periods of 0 that would hang it or
/// fail later with an unrelated message. `eval_every` and `checkpoint_every`
/// may be 0: never.
fn check_schedule(cfg) {
    check_train_schedule(cfg)
}

/// The behavior learner `cfg.behavior` selects: "drive" (for `()`,
/// `"drive"` and a closure, which replaces DRIVE's update) or "dreamer".
fn behavior_kind(cfg) {
    behavior_name(cfg.behavior)
}

/// An environment of the run's task (training and evaluation each get one).
fn make_env(cfg) {
    env(cfg.task, #{
        pixels: cfg.pixels,
        size: cfg.size,
        action_repeat: cfg.action_repeat,
        camera: cfg.camera,
        render: cfg.render,
        seed: cfg.seed,
    })
}

/// Starts episode `index` of `e`: seeding each episode by its index (eval
/// episodes on another stream) makes a resumed run meet the same episodes
/// as an uninterrupted one.
fn reset_episode(e, cfg, index, for_eval) {
    let stream = if for_eval { 500009 } else { 0 };
    e.seed(cfg.seed * 1000003 + stream + index);
    e.reset()
}

/// The utility transform `cfg.utility` names or holds.
fn make_utility(cfg) {
    let u = cfg.utility;
    switch type_of(u) {
        "string" => utility(u, cfg.utility_opts),
        "Fn" => utility(u),
        _ => u,
    }
}

/// Builds the world model and the agent for `cfg` and an env `e`.
fn make_models(cfg, e) {
    let w = cfg.wm;
    let wm_opts = #{};
    wm_opts.mixin(w);
    wm_opts.action_dim = e.action_dim;
    wm_opts.seed = cfg.seed;
    wm_opts.precision = cfg.precision;
    if cfg.pixels {
        wm_opts.obs = "pixels";
    } else {
        wm_opts.obs = "vector";
        wm_opts.obs_dim = e.obs_shape[0];
    }
    let wm = world_model(wm_opts);
    if behavior_kind(cfg) == "dreamer" {
        let opts = #{};
        opts.mixin(cfg.agent);
        opts.seed = cfg.seed;
        opts.precision = cfg.precision;
        return #{ wm: wm, ag: dreamer_agent(wm, opts) };
    }
    let ag_opts = #{};
    ag_opts.mixin(cfg.agent);
    ag_opts.utility = make_utility(cfg);
    ag_opts.seed = cfg.seed;
    ag_opts.precision = cfg.precision;
    let ag = agent(wm, ag_opts);
    #{ wm: wm, ag: ag }
}

/// The counters a checkpoint stores (everything the loop's future depends on).
private fn fresh_counters(cfg) {
    #{
        env_steps: 0,
        episodes: 0,
        updates: 0,
        pending_updates: 0,
        pretrain_left: cfg.pretrain,
        next_train: cfg.prefill,
        next_eval: cfg.eval_every,
        next_checkpoint: cfg.checkpoint_every,
        evals: 0,
        last_return: 0.0,
        last_eval: (),
        rng_state: 0,
        wall_s: 0.0,
        phase: (),           // sums of the training phase under way
    }
}

/// Writes a checkpoint of everything: models with their optimisers and
/// step counters, the replay buffer, the RNG state and the counters.
fn save_checkpoint() {
    // Nothing happened since the last checkpoint (or the one resumed from):
    // writing the same step again would only prune an older, distinct one.
    let mark = [this.c.env_steps, this.c.updates, this.c.episodes, this.c.evals];
    if this.saved == mark { return (); }
    this.saved = mark;
    this.activity = "checkpoint";
    this.show();
    this.c.rng_state = this.rng.state;
    this.c.wall_s = this.wall_before + this.started.elapsed;
    let w = this.run.begin_checkpoint(#{
        env_steps: this.c.env_steps,
        task: this.cfg.task,
        pixels: this.cfg.pixels,
        seed: this.cfg.seed,
        behavior: behavior_kind(this.cfg),
    });
    this.wm.save(w.path("world_model.ckpt"));
    this.ag.save(w.path("agent.ckpt"));
    w.put_replay(this.rb);
    w.put_json("state.json", this.c);
    w.put_json("config.json", resolved(this.cfg));
    let ck = w.commit();
    this.activity = ();
    if !this.cfg.quiet {
        info(`checkpoint ${ck.path} at ${this.c.env_steps} env steps`);
    }
    ck
}

/// Restores the loop from checkpoint `ck` (made by `save_checkpoint`). It
/// throws on a checkpoint of other settings or with a part that does not
/// restore, and then `run.resume` falls back to the previous checkpoint.
fn restore(ck) {
    let expect = #{ task: this.cfg.task, pixels: this.cfg.pixels, seed: this.cfg.seed };
    // Checkpoints from before the Dreamer control hold no `behavior`: they are DRIVE's.
    let kind = behavior_kind(this.cfg);
    if "behavior" in ck.meta || kind != "drive" { expect.behavior = kind; }
    ck.check_meta(expect);
    ck.check_settings("config.json", resolved(this.cfg));
    let c = ck.json("state.json");
    if !("pretrain_left" in c) { c.pretrain_left = 0; }   // checkpoints from before `pretrain`
    for k in fresh_counters(this.cfg).keys() {
        if !(k in c) { throw `checkpoint ${ck.path}: state.json has no counter "${k}"`; }
    }
    this.wm.load(ck.file("world_model.ckpt"));
    this.ag.load(ck.file("agent.ckpt"));
    this.rb = if this.cfg.replay_disk { ck.replay(this.run.path + "/replay") } else { ck.replay() };
    this.c = c;
    this.saved = [c.env_steps, c.updates, c.episodes, c.evals];
    this.rng.set_state(this.c.rng_state);
    this.wall_before = this.c.wall_s;
    info(`resuming ${this.run.path} from ${ck.path}: ${this.c.env_steps} env steps, ${this.c.updates} updates`);
}

/// One episode of collection: random actions during prefill, then the
/// policy's samples with `cfg.expl_noise` exploration noise (none for
/// DRIVE). Every step goes to the replay.
fn collect_episode() {
    let cfg = this.cfg;
    let e = this.env;
    let a_dim = e.action_dim;
    let ts = reset_episode(e, cfg, this.c.episodes, false);
    this.rb.add(ts, zeros([a_dim]));
    let latent = this.wm.init_state(1);
    let prev = zeros([1, a_dim]);
    let total = 0.0;
    let steps = 0;
    let t0 = timestamp();
    while !ts.last {
        let a = if this.c.env_steps < cfg.prefill {
            this.rng.uniform([1, a_dim], -1.0, 1.0)
        } else {
            latent = this.wm.filter(latent, prev, ts.obs);
            this.ag.act(latent, #{ mode: "sample", noise: cfg.expl_noise })
        };
        ts = e.step(a.reshape([a_dim]));
        steps += cfg.action_repeat;
        // The script's time limit (shorter episodes for tests); the discount stays.
        if steps >= cfg.episode_steps { ts.last = true; }
        this.rb.add(ts, a);
        prev = a;
        total += ts.reward;
        this.c.env_steps += cfg.action_repeat;
        if this.c.env_steps % 100 < cfg.action_repeat { this.show(); }
    }
    this.c.episodes += 1;
    this.c.last_return = total;
    let secs = t0.elapsed;
    if this.c.env_steps - steps < cfg.prefill {
        this.pace.prefill_secs += secs;
        this.pace.prefill_steps += steps;
    } else {
        this.pace.policy_secs += secs;
        this.pace.policy_steps += steps;
    }
    this.run.log(#{
        kind: "episode",
        env_steps: this.c.env_steps,
        episode: this.c.episodes,
        train_return: total,
        length: steps,
        env_sps: if secs > 0.0 { steps / secs } else { 0.0 },
        wall_s: this.wall_before + this.started.elapsed,
    });
    this.show();
}

/// `cfg.pretrain` world-model-only updates once the prefill is in the
/// replay: behavior gradients pass through the model's predictions, which
/// are noise until it predicts rewards open loop (see `wm_openl_reward_mse`
/// in the records). Logged as one "pretrain" record; interruptible like a
/// training phase.
fn pretrain_phase() {
    let cfg = this.cfg;
    if this.c.pretrain_left == 0 || this.c.env_steps < cfg.prefill { return; }
    if this.c.phase == () { this.c.phase = #{ sums: #{}, done: 0, secs: 0.0 }; }
    let t0 = timestamp();
    let batch = ();
    while this.c.pretrain_left > 0 {
        if interrupted() { break; }
        let u = this.world_model_update();
        batch = u.batch;
        this.add_to_phase("wm_", u.terms);
        this.c.phase.done += 1;
        this.c.pretrain_left -= 1;
        this.show_updates("pretrain", this.c.pretrain_left, t0);
    }
    this.c.phase.secs += t0.elapsed;
    if this.updating != () { this.updating = (); this.show(); }
    if this.c.pretrain_left > 0 { return; }
    this.log_phase("pretrain", batch);
}

/// One world-model update on a fresh replay batch: `#{batch, terms, starts}`,
/// the terms checked finite and without the `starts` and `updates` entries.
private fn world_model_update() {
    let batch = this.rb.sample(this.cfg.batch, this.cfg.length);
    let w = this.wm.train_step(batch);
    let starts = w.starts;
    w.remove("starts");
    w.remove("updates");
    this.run.check_finite(w, "world model");
    #{ batch: batch, terms: w, starts: starts }
}

/// Adds `terms` to the running sums of the phase under way, keys prefixed by `prefix`.
private fn add_to_phase(prefix, terms) {
    let sums = this.c.phase.sums;
    for k in terms.keys() {
        let key = prefix + k;
        sums[key] = if key in sums { sums[key] + terms[k] } else { 0.0 + terms[k] };
    }
    this.c.phase.sums = sums;
}

/// Logs the running sums of a finished phase as one record of `kind`, with
/// the open-loop reward error of the model on the phase's last `batch`.
private fn log_phase(kind, batch) {
    let done = this.c.phase.done;
    let rec = #{ kind: kind, env_steps: this.c.env_steps, updates: this.c.updates };
    let sums = this.c.phase.sums;
    for k in sums.keys() { rec[k] = sums[k] / done; }
    if batch != () && this.cfg.length > 1 {
        // Posterior over the first steps, then prior steps under the replay's actions.
        let context = if this.cfg.length > 5 { 5 } else { 1 };
        rec.wm_openl_reward_mse = this.wm.open_loop(batch, context).reward_mse;
    }
    rec.spi = this.c.phase.secs / done;
    rec.wall_s = this.wall_before + this.started.elapsed;
    let mem = process_memory();
    rec.rss_mib = mem.rss_mib;
    rec.peak_mib = mem.peak_mib;
    this.set_spi(kind, rec.spi);
    this.c.phase = ();
    this.run.log(rec);
}

/// The pending updates of the training phases due so far. When interrupted
/// it stops between updates; the remaining count and the running sums of the
/// terms are counters, so the resumed run logs the same record.
fn train_phase() {
    let cfg = this.cfg;
    while this.c.env_steps >= cfg.prefill && this.c.next_train <= this.c.env_steps {
        this.c.pending_updates += cfg.train_steps;
        this.c.next_train += cfg.train_every;
    }
    if this.c.pending_updates == 0 { return; }
    if this.c.phase == () { this.c.phase = #{ sums: #{}, done: 0, secs: 0.0 }; }
    let t0 = timestamp();
    let batch = ();
    let starts = ();
    while this.c.pending_updates > 0 {
        if interrupted() { break; }
        let u = this.world_model_update();
        batch = u.batch;
        starts = u.starts;
        let b = if type_of(cfg.behavior) == "Fn" {
            let f = cfg.behavior;
            f.call(this.wm, this.ag, u.starts)
        } else {
            this.ag.behavior_step(this.wm, u.starts)
        };
        this.run.check_finite(b, "behavior");
        if this.c.updates == 0 {
            // The run's first behavior update, whose terms (the policy entropy
            // among them) are of the networks as initialised: the figures'
            // "at initialisation".
            let first = b;
            first.kind = "first_update";
            first.env_steps = this.c.env_steps;
            first.updates = 0;
            this.run.log(first);
        }
        this.add_to_phase("wm_", u.terms);
        this.add_to_phase("", b);
        this.c.phase.done += 1;
        this.c.updates += 1;
        this.c.pending_updates -= 1;
        this.show_updates("train", this.c.pending_updates, t0);
    }
    this.c.phase.secs += t0.elapsed;
    if this.updating != () { this.updating = (); this.show(); }
    if this.c.pending_updates > 0 { return; }
    this.log_phase("train", batch);
    this.announce_projection();
    if cfg.after_phase != () && starts != () {
        let f = cfg.after_phase;
        let rec = f.call(this.wm, this.ag, starts);
        if type_of(rec) == "map" {
            if !("kind" in rec) { rec.kind = "analysis"; }
            rec.env_steps = this.c.env_steps;
            rec.updates = this.c.updates;
            this.run.log(rec);
        }
    }
}

/// `n` episodes of `m.ag` acting with its policy mean on `e` (episode seeds
/// `first`, `first + 1`, ... of the eval stream). The first episode's return
/// distribution goes to the PNG `dist_png` and, with pixels, its frames beside
/// the world model's reconstruction to the GIF `video` ("" skips either).
/// Returns `#{returns, mean, std, dist}`; `dist` is () for a Dreamer agent,
/// which has no return distribution.
fn eval_episodes(m, e, first, n, video, dist_png) {
    let cfg = m.cfg;
    let returns = [];
    let dist = ();
    let has_dist = m.ag.kind == "drive";
    for i in 0..n {
        let a_dim = e.action_dim;
        let ts = reset_episode(e, cfg, first + i, true);
        let latent = m.wm.init_state(1);
        let prev = zeros([1, a_dim]);
        let total = 0.0;
        let steps = 0;
        let frames = [];
        let recons = [];
        let mus = [];
        let sigmas = [];
        while !ts.last {
            latent = m.wm.filter(latent, prev, ts.obs);
            let a = m.ag.act(latent, #{ mode: "mean" });
            if i == 0 {
                if has_dist && mus.len() < cfg.dist_states {
                    let d = m.ag.return_dist(latent, a);
                    mus.push(d.mean.reshape([-1]));
                    sigmas.push(d.std.reshape([-1]));
                }
                if cfg.pixels && video != "" && frames.len() < cfg.video_frames {
                    frames.push(ts.obs);
                    recons.push(m.wm.decode(latent).reshape([3, cfg.size, cfg.size]));
                }
            }
            ts = e.step(a.reshape([a_dim]));
            steps += cfg.action_repeat;
            if steps >= cfg.episode_steps { ts.last = true; }
            total += ts.reward;
            prev = a;
        }
        returns.push(total);
        if i == 0 {
            if !frames.is_empty() {
                write_video(video, stack(frames, 0), stack(recons, 0), 15);
            }
            if has_dist {
                dist = #{ mean: cat(mus, 0), std: cat(sigmas, 0) };
                if dist_png != "" {
                    plot_return_dist(dist_png, dist, `p(U|x,a) along an eval episode of ${cfg.task}`);
                }
            }
        }
    }
    let mean = 0.0;
    for r in returns { mean += r; }
    mean /= n;
    let variance = 0.0;
    for r in returns { variance += (r - mean) * (r - mean); }
    #{ returns: returns, mean: mean, std: (variance / n).sqrt(), dist: dist }
}

/// `cfg.eval_episodes` episodes with the policy mean, logged as an "eval"
/// record; the return distribution (DRIVE's) and the video go to plots/ and
/// videos/.
fn evaluate() {
    let cfg = this.cfg;
    let t0 = timestamp();
    this.activity = "eval";
    this.show();
    let tag = `${this.c.env_steps}`;
    let video = if cfg.video { this.run.video_path(`eval_${tag}.gif`) } else { "" };
    let m = #{ cfg: cfg, wm: this.wm, ag: this.ag };
    let r = eval_episodes(m, this.eval_env, this.c.evals * cfg.eval_episodes, cfg.eval_episodes,
        video, this.run.plot_path(`return_dist_${tag}.png`));
    this.c.evals += 1;
    let rec = #{
        kind: "eval",
        env_steps: this.c.env_steps,
        eval_return: r.mean,
        eval_return_std: r.std,
        eval_returns: r.returns,
        eval_s: t0.elapsed,
        wall_s: this.wall_before + this.started.elapsed,
    };
    if type_of(r.dist) == "map" {
        rec.return_mean = r.dist.mean.mean().item();
        rec.return_std = r.dist.std.mean().item();
    }
    if cfg.pixels {
        let ol = this.open_loop_check(if cfg.video { this.run.video_path(`openl_${tag}.gif`) } else { "" });
        if ol != () {
            rec.openl_obs_mse = ol.obs_mse;
            rec.openl_obs_mse_by_step = ol.obs_mse_by_step;
            rec.openl_reward_mse = ol.reward_mse;
        }
    }
    this.c.last_eval = r.mean;
    this.run.log(rec);
    this.pace.eval_secs = t0.elapsed;
    this.activity = ();
    this.plots();
    if !cfg.quiet {
        info(`eval at ${this.c.env_steps} env steps: return ${r.mean} +- ${r.std} over ${cfg.eval_episodes} episode(s)`);
    }
}

/// Dreamer's open-loop check (`openl`) of a pixel model, at each eval:
/// `openl_windows` replay windows of `length` steps, drawn with a stream of
/// their own (training's batches stay the same), the posterior over the
/// first 5 frames, then the prior under the recorded actions for the rest.
/// Writes real | predicted | |error| (the windows one above the other) to the
/// GIF `video` ("" skips it); returns `wm.open_loop`'s map (`obs_mse_by_step`:
/// the summed squared image error per imagined step), or () when the replay
/// holds no window that long yet.
fn open_loop_check(video) {
    let cfg = this.cfg;
    let context = 5;
    if cfg.length <= context { return (); }
    let n = cfg.openl_windows;
    let batch = ();
    try {
        batch = this.rb.sample(n, cfg.length, cfg.seed * 1000003 + 700001 + this.c.evals);
    } catch (e) {
        return ();
    }
    let ol = this.wm.open_loop(batch, context);
    if video != "" {
        // [n, K, 3, H, W] -> [K, 3, n*H, W]; the error |pred - real| is shifted by -0.5
        // so that 0 shows black in the model's x/255 - 0.5 space.
        let k = cfg.length - context;
        let rows = |t| t.permute([1, 2, 0, 3, 4]).reshape([k, 3, n * cfg.size, cfg.size]);
        let error = (ol.obs_pred - ol.obs).abs().clamp(0.0, 1.0) - 0.5;
        write_video_panels(video, [rows.call(ol.obs), rows.call(ol.obs_pred.clamp(-0.5, 0.5)), rows.call(error)], 10);
    }
    ol
}

/// Seconds as `59s`, `12m05s`, `3h20m`, `30d04h` (from two days on).
private fn short_time(secs) {
    let s = secs.to_int();
    if s < 60 { return `${s}s`; }
    if s < 3600 { let r = s % 60; return `${s / 60}m${if r < 10 { "0" } else { "" }}${r}s`; }
    if s >= 172800 { let h = (s % 86400) / 3600; return `${s / 86400}d${if h < 10 { "0" } else { "" }}${h}h`; }
    let m = (s % 3600) / 60;
    `${s / 3600}h${if m < 10 { "0" } else { "" }}${m}m`
}

/// The progress line during an update phase (`kind` "train" or "pretrain",
/// `left` updates to go, the phase's part in this call started at `t0`):
/// updates done of the phase, the SPI so far and the ETA, after each update,
/// so that long phases do not look hung.
private fn show_updates(kind, left, t0) {
    let done = this.c.phase.done;
    this.set_spi(kind, (this.c.phase.secs + t0.elapsed) / done);
    this.updating = `${if kind == "train" { "update" } else { kind }} ${done}/${done + left}`;
    this.show();
}

/// Records the seconds per update of a `kind` phase: `spi` for training
/// updates (world model and behavior), `model_spi` for pretraining ones
/// (the world model only, several times faster), so that the pretraining's
/// rate never stands in for the training's in the ETA.
private fn set_spi(kind, secs) {
    if kind == "train" { this.spi = secs; } else { this.model_spi = secs; }
}

/// The best SPI known for a training update: the training's, else the
/// pretraining's (a lower bound), else ().
private fn known_spi() {
    if this.spi != () { this.spi } else { this.model_spi }
}

/// Updates still to come: the phase under way, the pretraining left, and
/// `train_steps` per training phase due before `steps`.
private fn updates_left() {
    let cfg = this.cfg;
    let left = this.c.pending_updates + this.c.pretrain_left;
    let next = if this.c.next_train < cfg.prefill { cfg.prefill } else { this.c.next_train };
    if cfg.steps >= next { left += ((cfg.steps - next) / cfg.train_every + 1) * cfg.train_steps; }
    left
}

/// Evaluations still to come before `steps` (the one at `steps` included).
private fn evals_left() {
    let cfg = this.cfg;
    if cfg.eval_every == 0 || this.c.next_eval > cfg.steps { return 0; }
    (cfg.steps - this.c.next_eval) / cfg.eval_every + 1
}

/// Seconds per env step of collection, measured in this process: with the
/// policy once it collects (`policy`), else during the random prefill
/// (`prefill`); () before the first episode.
private fn collect_rate(policy) {
    let p = this.pace;
    if policy && p.policy_steps > 0 { return p.policy_secs / p.policy_steps; }
    if p.prefill_steps > 0 { return p.prefill_secs / p.prefill_steps; }
    if p.policy_steps > 0 { return p.policy_secs / p.policy_steps; }
    ()
}

/// The wall time still to come, from the schedule: the env steps left at
/// the collection rate, the updates left at the SPI, and the evaluations
/// left at the last one's time (or at the collection rate before the
/// first): `#{total, collect, updates, evals, lower}` in seconds, or ()
/// while no SPI is known yet. Before the first training update only the
/// pretraining's SPI is known; every update is then counted at it and
/// `lower` is true: the total is a lower bound.
fn eta_parts() {
    let cfg = this.cfg;
    let train_spi = this.known_spi();
    if train_spi == () { return (); }
    let rate = this.collect_rate(true);
    if rate == () { return (); }
    let env_left = if cfg.steps > this.c.env_steps { cfg.steps - this.c.env_steps } else { 0 };
    let prefill_left = if cfg.prefill > this.c.env_steps { cfg.prefill - this.c.env_steps } else { 0 };
    let prefill_rate = this.collect_rate(false);
    let collect = (env_left - prefill_left) * rate + prefill_left * prefill_rate;
    let pretrain_spi = if this.model_spi != () { this.model_spi } else { train_spi };
    let pretrain_left = this.c.pretrain_left;
    let updates = pretrain_left * pretrain_spi + (this.updates_left() - pretrain_left) * train_spi;
    let per_eval = if this.pace.eval_secs != () { this.pace.eval_secs } else {
        cfg.eval_episodes * cfg.episode_steps * rate
    };
    let evaluation = this.evals_left() * per_eval;
    #{ total: collect + updates + evaluation, collect: collect, updates: updates, evals: evaluation,
       lower: this.spi == () }
}

/// The progress line, one of each: the phase under way (prefill, collect,
/// update k/N, pretrain k/N, eval, checkpoint), the env steps, the last
/// episode's and eval's returns, the SPI (seconds per update) and one ETA
/// from the schedule (`eta_parts`). The bar shows no count or rate of its
/// own: collection and update phases alternate, so a rate of env steps
/// would mislead.
fn show() {
    let cfg = this.cfg;
    let c = this.c;
    let ev = if c.last_eval == () { "-" } else { `${c.last_eval.round()}` };
    let spi_now = this.known_spi();
    let spi = if spi_now == () { "-" } else { `${(spi_now * 1000.0).round() / 1000.0}s` };
    let eta = this.eta_parts();
    let eta = if eta == () { "after the first updates" }
        else if eta.lower { `at least ${short_time(eta.total)}` }
        else { short_time(eta.total) };
    let phase = if this.updating != () { this.updating }
        else if this.activity != () { this.activity }
        else if c.env_steps < cfg.prefill { "prefill" }
        else { "collect" };
    this.bar.set(c.env_steps, `${phase} | ${c.env_steps}/${cfg.steps} env steps | return ${c.last_return.round()} | eval ${ev} | SPI ${spi} | ETA ${eta}`);
}

/// Once, after the first training phase: the projected wall time of the
/// whole run, and on a CPU-only machine where that is over a day, the
/// CPU-sized scripts and `--device cuda`. It never stops the run.
private fn announce_projection() {
    if this.projected || this.spi == () { return; }
    let eta = this.eta_parts();
    if eta == () { return; }
    this.projected = true;
    let spent = this.wall_before + this.started.elapsed;
    let total = spent + eta.total;
    info(`projected wall time ${short_time(total)} (${short_time(eta.total)} to go: collection ${short_time(eta.collect)}, ${this.updates_left()} updates x SPI ${(this.spi * 1000.0).round() / 1000.0}s = ${short_time(eta.updates)}, evaluation ${short_time(eta.evals)})`);
    if total > 86400.0 && !device().starts_with("cuda") {
        warn(`this run takes over a day on this CPU. CPU-sized scripts: scripts/quick.rhai (state vector, minutes), scripts/mini.rhai (the mini suite), scripts/pixels.rhai (pixels at CPU sizes); with a GPU, add --device cuda`);
    }
}

/// Where a user looks while the run trains, printed at its start.
private fn announce_files() {
    let dir = this.run.path;
    let cmd = command_line();
    let again = if cmd.contains("--run-dir") { cmd } else { `${cmd} --run-dir ${dir}` };
    info(`run folder ${dir}`);
    info(`  updating while it trains: ${this.run.metrics_path} (one JSON record per episode, update phase and eval), ${this.run.plot_path("learning_curve.png")} (after each eval)${if this.cfg.pixels && this.cfg.video { ", videos/" } else { "" }}`);
    info(`  stop with Ctrl-C (it saves a checkpoint); resume with: ${again}`);
    info(`  inspect it: drive repl, then  let m = train::load_agent("${dir}"); print(return_histogram(train::return_dist_at(m, 20), 20));`);
}

/// The learning curve, the objective terms and the last state of the run, as PNGs.
fn plots() {
    let m = this.run.metrics_path;
    let recs = this.run.metrics();
    let has_eval = false;
    let has_train = false;
    let has_return = false;
    for r in recs {
        if r.kind == "eval" { has_eval = true; }
        if r.kind == "train" { has_train = true; }
        if "train_return" in r && "env_steps" in r { has_return = true; }
    }
    // A run stopped (or of `steps: 0`) before its first episode has no curve yet.
    if has_eval {
        plot_learning_curve(m, this.run.plot_path("learning_curve.png"), "env_steps", "eval_return", `${this.cfg.task}: eval return`);
    } else if has_return {
        plot_learning_curve(m, this.run.plot_path("learning_curve.png"), "env_steps", "train_return", `${this.cfg.task}: train return (no eval yet)`);
    }
    if has_train {
        let behavior = if this.ag.kind == "dreamer" {
            ["lambda_return", "value_mean", "imagined_reward", "value_loss", "policy_loss", "policy_entropy"]
        } else {
            ["j_u", "kl1", "kl2", "value_loss", "policy_loss", "policy_entropy", "u_mean", "u_std"]
        };
        plot_terms(m, this.run.plot_path("terms.png"), "env_steps",
            ["wm_loss", "wm_kl", "wm_openl_reward_mse"] + behavior);
    }
}

/// Runs (or resumes) training with `cfg` (from `config()`); returns the final counters.
fn run(cfg) {
    check_schedule(cfg);
    handle_interrupts(true);
    if cfg.threads > 0 { set_torch_threads(cfg.threads); }
    let s = #{ cfg: cfg, spi: (), model_spi: (), updating: (), activity: (), projected: false,
               wall_before: 0.0, started: timestamp(), saved: (),
               // Collection and eval times measured in this process, for the ETA.
               pace: #{ prefill_secs: 0.0, prefill_steps: 0, policy_secs: 0.0, policy_steps: 0, eval_secs: () } };
    s.run = open_run(run_dir(), resolved(cfg));
    s.env = make_env(cfg);
    s.eval_env = make_env(cfg);
    let models = make_models(cfg, s.env);
    s.wm = models.wm;
    s.ag = models.ag;
    s.rng = rng(cfg.seed * 7919 + 17);
    s.rb = replay(#{
        capacity: cfg.capacity,
        seed: cfg.seed,
        disk: if cfg.replay_disk { s.run.path + "/replay" } else { "" },
    });
    s.c = fresh_counters(cfg);
    let run = s.run;
    let ck = run.resume(|ck| s.restore(ck));
    s.announce_files();
    s.bar = progress(cfg.steps, cfg.task, #{ counts: false });
    s.show();
    let stopped = false;
    while true {
        s.pretrain_phase();
        if interrupted() { stopped = true; break; }
        s.train_phase();
        if interrupted() { stopped = true; break; }
        if cfg.eval_every > 0 && s.c.env_steps >= s.c.next_eval {
            s.evaluate();
            while s.c.next_eval <= s.c.env_steps { s.c.next_eval += cfg.eval_every; }
        }
        if s.c.env_steps >= cfg.steps { break; }
        if cfg.checkpoint_every > 0 && s.c.env_steps >= s.c.next_checkpoint {
            s.save_checkpoint();
            while s.c.next_checkpoint <= s.c.env_steps { s.c.next_checkpoint += cfg.checkpoint_every; }
        }
        if interrupted() { stopped = true; break; }
        s.collect_episode();
        s.show();
    }
    s.save_checkpoint();
    s.bar.finish();
    s.plots();
    if stopped {
        info(`interrupted: saved at ${s.c.env_steps} env steps; run the same command again to resume`);
    } else {
        // The completion mark `drive sweep` reads (an interrupted run has none).
        s.run.mark_done(#{ env_steps: s.c.env_steps, steps: cfg.steps, episodes: s.c.episodes, updates: s.c.updates });
    }
    s.c.stopped = stopped;
    s.c.run_dir = s.run.path;
    s.c.resumed_from = if ck == () { () } else { ck.path };
    s.c
}

/// Loads a trained agent from a run folder or checkpoint for evaluation or
/// inspection (the REPL): `#{cfg, wm, ag, ck}`.
fn load_agent(path) {
    let ck = open_checkpoint(path);
    let cfg = defaults();
    let saved = ck.json("config.json");
    for k in saved.keys() { cfg[k] = saved[k]; }
    if type_of(cfg.utility) != "string" || cfg.utility.starts_with("custom") { cfg.utility = "exp"; }
    // A script's closure behavior (recorded as "custom Fn") trained a DRIVE agent.
    if type_of(cfg.behavior) == "string" && cfg.behavior.starts_with("custom") { cfg.behavior = (); }
    let models = make_models(cfg, make_env(cfg));
    models.wm.load(ck.file("world_model.ckpt"));
    models.ag.load(ck.file("agent.ckpt"));
    #{ cfg: cfg, wm: models.wm, ag: models.ag, ck: ck }
}

/// The return distribution `#{mean, std}` at the first `n` states of one
/// policy-mean episode of a loaded agent (`load_agent(path)`); show it with
/// `return_histogram(d, 20)` or `plot_return_dist(file, d, title)`. Swap the
/// utility first with `m.ag.set_utility(...)` to look at another criterion.
fn return_dist_at(m, n) {
    let e = make_env(m.cfg);
    let a_dim = e.action_dim;
    let ts = reset_episode(e, m.cfg, 0, true);
    let latent = m.wm.init_state(1);
    let prev = zeros([1, a_dim]);
    let mus = [];
    let sigmas = [];
    while !ts.last && mus.len() < n {
        latent = m.wm.filter(latent, prev, ts.obs);
        let a = m.ag.act(latent, #{ mode: "mean" });
        let d = m.ag.return_dist(latent, a);
        mus.push(d.mean.reshape([-1]));
        sigmas.push(d.std.reshape([-1]));
        ts = e.step(a.reshape([a_dim]));
        prev = a;
    }
    #{ mean: cat(mus, 0), std: cat(sigmas, 0) }
}

/// Evaluates a loaded agent (`load_agent(path)`) for `n` episodes with its
/// policy mean, writing `eval.gif` (pixels beside the reconstruction) and,
/// for DRIVE, `return_dist.png` into the folder `out`:
/// `#{mean, std, returns, dist, files}` (`dist` is () for Dreamer).
fn evaluate_agent(m, n, out) {
    let e = make_env(m.cfg);
    let video = if m.cfg.pixels { out + "/eval.gif" } else { "" };
    let dist_png = if m.ag.kind == "drive" { out + "/return_dist.png" } else { "" };
    let r = eval_episodes(m, e, 0, n, video, dist_png);
    r.files = [];
    for f in [video, dist_png] { if f != "" { r.files.push(f); } }
    r
}

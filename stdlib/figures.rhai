//! Helpers of the paper's figure scripts (`scripts/fig*.rhai`):
//! `import "figures" as figures;`
//!
//! They read the run folders a `sweep(...)` made and turn them into the
//! numbers a figure shows: final eval returns, learning curves across seeds
//! with 95% bootstrap confidence intervals (`bootstrap_ci`), and Markdown rows.

/// The records of `kind` in the run folder `dir`.
fn records(dir, kind) {
    let out = [];
    for r in read_metrics(`${dir}/metrics.jsonl`) {
        if r.kind == kind { out.push(r); }
    }
    out
}

/// The last eval return of the run folder `dir`, or () before any eval.
fn final_eval(dir) {
    let evals = records(dir, "eval");
    if evals.is_empty() { () } else { evals[evals.len() - 1].eval_return }
}

/// `key` of the records of `kind` across the run folders `dirs`, averaged
/// over the runs at each `env_steps` that every run reached:
/// `#{x, y, lo, hi}` (mean and its 95% bootstrap CI across runs).
fn curve(dirs, kind, key) {
    let per_step = #{};
    let order = [];
    for d in dirs {
        for r in records(d, kind) {
            if !(key in r) || r[key] == () { continue; }
            let s = `${r.env_steps}`;
            if !(s in per_step) { per_step[s] = []; order.push(r.env_steps); }
            let vs = per_step[s];
            vs.push(r[key]);
            per_step[s] = vs;
        }
    }
    order.sort();
    let out = #{ x: [], y: [], lo: [], hi: [] };
    for step in order {
        let vs = per_step[`${step}`];
        if vs.len() < dirs.len() { continue; }
        let ci = bootstrap_ci(vs, #{ seed: step });
        out.x.push(step.to_float());
        out.y.push(ci.mean);
        out.lo.push(ci.lo);
        out.hi.push(ci.hi);
    }
    out
}

/// The final eval returns of `dirs` with their mean and 95% bootstrap CI:
/// `#{values, mean, lo, hi}` (mean etc. () when no run has an eval).
fn final_summary(dirs) {
    let values = [];
    for d in dirs {
        let v = final_eval(d);
        if v != () { values.push(v); }
    }
    if values.is_empty() { return #{ values: values, mean: (), lo: (), hi: () }; }
    let ci = bootstrap_ci(values, #{ seed: 0 });
    #{ values: values, mean: ci.mean, lo: ci.lo, hi: ci.hi }
}

/// `key` of the first (`which` "first") or last ("last") record of `kind`
/// in each run folder of `dirs` that has it, with a bootstrap 95% CI over
/// the runs: `#{values, mean, lo, hi}` as `final_summary`.
fn record_summary(dirs, kind, key, which) {
    let values = [];
    for d in dirs {
        let rs = [];
        for r in records(d, kind) {
            if key in r && r[key] != () { rs.push(r[key]); }
        }
        if rs.is_empty() { continue; }
        values.push(if which == "first" { rs[0] } else { rs[rs.len() - 1] });
    }
    if values.is_empty() { return #{ values: values, mean: (), lo: (), hi: () }; }
    let ci = bootstrap_ci(values, #{ seed: 0 });
    #{ values: values, mean: ci.mean, lo: ci.lo, hi: ci.hi }
}

/// `mean [lo, hi]` of a summary with `digits` decimals.
fn ci_text_digits(s, digits) {
    if s.mean == () { return "-"; }
    `${num(s.mean, digits)} [${num(s.lo, digits)}, ${num(s.hi, digits)}]`
}

/// The paper's aggregate over tasks (App. C.2: "the mean of 95% CIs across
/// tasks"): a `final_summary` per task of `runs` (from `sweep`, the task under
/// the settings key `task`), then the mean over tasks of their means, lower
/// and upper bounds: `#{mean, lo, hi, tasks}` (() where a task has no eval).
fn mean_of_task_cis(runs, tasks) {
    let m = 0.0;
    let lo = 0.0;
    let hi = 0.0;
    let per_task = #{};
    for t in tasks {
        let s = final_summary(select(runs, #{ task: t }));
        per_task[t] = s;
        if s.mean == () { return #{ mean: (), lo: (), hi: (), tasks: per_task }; }
        m += s.mean;
        lo += s.lo;
        hi += s.hi;
    }
    let n = tasks.len().to_float();
    #{ mean: m / n, lo: lo / n, hi: hi / n, tasks: per_task }
}

/// Seconds per iteration (one world-model and one behavior update) of each
/// run folder in `dirs`, from its own "train" records (`spi`, the phase's
/// mean; the median over the run's phases), with the mean and 95% bootstrap
/// CI across the runs: `#{values, mean, lo, hi}`.
fn spi_summary(dirs) {
    let values = [];
    for d in dirs {
        let spis = [];
        for r in records(d, "train") { if "spi" in r { spis.push(r.spi); } }
        if spis.is_empty() { continue; }
        spis.sort();
        values.push(spis[spis.len() / 2]);
    }
    if values.is_empty() { return #{ values: values, mean: (), lo: (), hi: () }; }
    let ci = bootstrap_ci(values, #{ seed: 0 });
    #{ values: values, mean: ci.mean, lo: ci.lo, hi: ci.hi }
}

/// `x` rounded to `digits` decimals, as text ("-" for ()).
fn num(x, digits) {
    if x == () { return "-"; }
    let f = 10.0 ** digits;
    `${(x * f).round() / f}`
}

/// `mean ± half-width [lo, hi]` of a `final_summary`.
fn ci_text(s) {
    ci_text_digits(s, 1)
}

/// The run folders of `runs` (from `sweep`) whose settings include every
/// `key: value` of `point`.
fn select(runs, point) {
    let out = [];
    for r in runs {
        let ok = true;
        for k in point.keys() {
            if !(k in r.point) || `${r.point[k]}` != `${point[k]}` { ok = false; }
        }
        if ok { out.push(r.dir); }
    }
    out
}

//! `drive bench env`: control steps per second of a suite task (default
//! walker-walk), natively against dm_control in Python, side by side on
//! this machine: without rendering, with a 64x64 frame each step, and
//! MuJoCo alone (the same stepping calls without any task code), whose Rust
//! figure over dm_control's `env.step` bounds the no-rendering ratio.
//!
//! Rust and Python repeats are interleaved (Rust, Python, Rust, ...), so
//! that load from other processes hits both columns alike; the table shows
//! medians. The Python side is `tools/bench_env_dmc.py`, run with the
//! repository's `.deps/venv/bin/python` (override with `DRIVE_BENCH_PYTHON`).
//!
//! Options: `--task NAME`, `--steps N` (control steps per timed run without
//! rendering, default 2000), `--render-steps N` (default 200), `--repeats R`
//! (default 3), `--size S` (default 64), `--no-python` (Rust column only).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};

use crate::env::dmc::{self, DmcOptions, ObsMode};
use crate::env::Env;

/// Parsed command-line options.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub task: String,
    pub steps: usize,
    pub render_steps: usize,
    pub repeats: usize,
    pub size: usize,
    pub python: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            task: "walker-walk".into(),
            steps: 2000,
            render_steps: 200,
            repeats: 3,
            size: 64,
            python: true,
        }
    }
}

/// Parses `--task`, `--steps`, `--render-steps`, `--repeats`, `--size`, `--no-python`.
pub fn parse_args(args: &[String]) -> Result<BenchOptions> {
    let mut o = BenchOptions::default();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| -> Result<String> {
            it.next()
                .cloned()
                .with_context(|| format!("bench env: {name} needs a value"))
        };
        let count = |name: &str, v: String| -> Result<usize> {
            let n: usize = v.parse().with_context(|| {
                format!("bench env: {name} must be a positive integer, got {v:?}")
            })?;
            if n == 0 {
                bail!("bench env: {name} must be at least 1");
            }
            Ok(n)
        };
        match a.as_str() {
            "--task" => o.task = value("--task")?,
            "--steps" => o.steps = count("--steps", value("--steps")?)?,
            "--render-steps" => o.render_steps = count("--render-steps", value("--render-steps")?)?,
            "--repeats" => o.repeats = count("--repeats", value("--repeats")?)?,
            "--size" => o.size = count("--size", value("--size")?)?,
            "--no-python" => o.python = false,
            other => bail!(
                "bench env: unknown argument {other:?}; options: --task NAME --steps N \
                 --render-steps N --repeats R --size S --no-python"
            ),
        }
    }
    Ok(o)
}

/// CPU seconds (user + system) used so far by the whole process, every
/// thread included (llvmpipe's rasteriser threads too), also those that
/// have exited: `getrusage(RUSAGE_SELF)`, microsecond resolution.
pub fn process_cpu_seconds() -> f64 {
    rusage_seconds(libc::RUSAGE_SELF)
}

/// CPU seconds used so far by the calling thread alone
/// (`getrusage(RUSAGE_THREAD)`): for figures that other threads of the
/// process (test harness, renderer) must not disturb.
pub fn thread_cpu_seconds() -> f64 {
    rusage_seconds(libc::RUSAGE_THREAD)
}

fn rusage_seconds(who: libc::c_int) -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(who, &mut usage) } != 0 {
        return f64::NAN;
    }
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

/// A measured rate: steps per wall-clock second and per CPU second.
#[derive(Debug, Clone, Copy)]
pub struct Rate {
    pub wall: f64,
    pub cpu: f64,
}

/// What a timed run steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Workload {
    /// `env.step` with the observation dict, as dm_control's `env.step`.
    Env,
    /// `env.step` plus a `size` x `size` pixel observation.
    Pixels,
    /// MuJoCo alone: write the control, then dm_control's stepping rule
    /// (`mj_step2`, `mj_step` x (n - 1), `mj_step1`), no task code. An
    /// episode restarts where `env.step` would (every `step_limit + 1`
    /// calls), so both loops see the same states. The floor under any
    /// binding's control step.
    Physics,
}

/// Control steps per second of `steps` random actions.
pub fn rust_rate(task: &str, steps: usize, workload: Workload, size: usize) -> Result<Rate> {
    let mut env = dmc::make(
        task,
        DmcOptions {
            obs: if workload == Workload::Pixels {
                ObsMode::Pixels
            } else {
                ObsMode::Dict
            },
            size,
            action_repeat: 1,
            seed: 0,
            camera: None,
            render: dmc::RenderQuality::Exact,
        },
    )?;
    let spec = env.action_spec();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let actions: Vec<Vec<f64>> = (0..steps)
        .map(|_| {
            spec.minimum
                .iter()
                .zip(&spec.maximum)
                .map(|(lo, hi)| rng.random_range(lo.max(-1.0)..hi.min(1.0)))
                .collect()
        })
        .collect();
    // Warm-up: the GL context and caches, outside the timing.
    env.reset()?;
    for a in actions.iter().take(50) {
        env.step(a)?;
    }
    env.reset()?;
    let n_sub_steps = env.n_sub_steps();
    // `env.step` starts a new episode on the call after the last step.
    let cycle = env.step_limit().ceil() as usize + 1;
    let (start, cpu) = (Instant::now(), process_cpu_seconds());
    if workload == Workload::Physics {
        for (i, a) in actions.iter().enumerate() {
            if i % cycle == cycle - 1 {
                env.reset()?;
            } else {
                let physics = env.physics_mut();
                physics.set_control(a)?;
                physics.step(n_sub_steps)?;
            }
        }
    } else {
        for a in &actions {
            std::hint::black_box(env.step(a)?);
        }
    }
    let wall = steps as f64 / start.elapsed().as_secs_f64();
    let cpu_used = process_cpu_seconds() - cpu;
    let cpu = if cpu_used > 0.0 {
        steps as f64 / cpu_used
    } else {
        f64::NAN
    };
    Ok(Rate { wall, cpu })
}

/// The Python interpreter of the repository's pinned venv.
fn python() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("DRIVE_BENCH_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let p = root.join(".deps/venv/bin/python");
    if !p.is_file() {
        bail!(
            "bench env: no Python at {} (run tools/setup.sh, set DRIVE_BENCH_PYTHON, or pass --no-python)",
            p.display()
        );
    }
    Ok(p)
}

/// The rates of one side: env steps without and with rendering, MuJoCo alone.
#[derive(Debug, Clone, Copy)]
struct Rates {
    plain: Rate,
    pixels: Rate,
    physics: Rate,
}

/// One run of `tools/bench_env_dmc.py` and the dm_control version.
fn python_rates(o: &BenchOptions) -> Result<(Rates, String)> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench_env_dmc.py");
    let out = Command::new(python()?)
        .arg(&script)
        .args([
            o.task.clone(),
            o.steps.to_string(),
            o.render_steps.to_string(),
            "1".into(),
            o.size.to_string(),
        ])
        .env(
            "MUJOCO_GL",
            std::env::var("MUJOCO_GL").unwrap_or_else(|_| "egl".into()),
        )
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "bench env: {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or("");
    let v: serde_json::Value = serde_json::from_str(line)
        .with_context(|| format!("bench env: unreadable output from the Python side: {line:?}"))?;
    let first = |k: &str| -> Result<f64> {
        v[k][0]
            .as_f64()
            .with_context(|| format!("bench env: Python output lacks {k}"))
    };
    let version = v["dm_control"].as_str().unwrap_or("?").to_string();
    let plain = Rate {
        wall: first("no_render")?,
        cpu: first("no_render_cpu")?,
    };
    let pixels = Rate {
        wall: first("render")?,
        cpu: first("render_cpu")?,
    };
    let physics = Rate {
        wall: first("physics")?,
        cpu: first("physics_cpu")?,
    };
    Ok((
        Rates {
            plain,
            pixels,
            physics,
        },
        version,
    ))
}

/// The median of some numbers (mean of the middle two for an even count).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Runs the benchmark and prints the table.
pub fn run(args: &[String]) -> Result<()> {
    let o = parse_args(args)?;
    if !dmc::tasks().contains(&o.task.as_str()) {
        dmc::build_task(&o.task)?;
    }
    let (mut rust, mut py) = (Vec::new(), Vec::new());
    let mut version = String::from("-");
    for r in 0..o.repeats {
        rust.push(Rates {
            plain: rust_rate(&o.task, o.steps, Workload::Env, o.size)?,
            pixels: rust_rate(&o.task, o.render_steps, Workload::Pixels, o.size)?,
            physics: rust_rate(&o.task, o.steps, Workload::Physics, o.size)?,
        });
        if o.python {
            let (p, v) = python_rates(&o)?;
            py.push(p);
            version = v;
        }
        eprintln!("bench env: repeat {}/{} done", r + 1, o.repeats);
    }
    let frame = format!("{0}x{0} frame each step", o.size);
    println!(
        "{} control steps/s, medians of {} interleaved repeats ({} / {} steps per run); dm_control {version}",
        o.task, o.repeats, o.steps, o.render_steps
    );
    println!(
        "{:<38} {:>12} {:>12} {:>8}",
        "", "drive (Rust)", "dm_control", "ratio"
    );
    let med = |v: &[Rates], f: fn(&Rates) -> f64| median(&v.iter().map(f).collect::<Vec<_>>());
    type Pick = fn(&Rates) -> f64;
    let rows: [(String, Pick); 6] = [
        ("no rendering, per wall second".into(), |r| r.plain.wall),
        ("no rendering, per CPU second".into(), |r| r.plain.cpu),
        (format!("{frame}, per wall s"), |r| r.pixels.wall),
        (format!("{frame}, per CPU s"), |r| r.pixels.cpu),
        ("MuJoCo alone, per wall second".into(), |r| r.physics.wall),
        ("MuJoCo alone, per CPU second".into(), |r| r.physics.cpu),
    ];
    for (label, pick) in rows {
        let ours = med(&rust, pick);
        if o.python {
            let theirs = med(&py, pick);
            println!(
                "{label:<38} {ours:>12.1} {theirs:>12.1} {:>7.2}x",
                ours / theirs
            );
        } else {
            println!("{label:<38} {ours:>12.1} {:>12} {:>8}", "-", "-");
        }
    }
    let rust_env = med(&rust, |r| r.plain.cpu);
    let rust_physics = med(&rust, |r| r.physics.cpu);
    println!(
        "Rust: MuJoCo alone is {:.0}% of a control step's CPU time ({:.1} of {:.1} us)",
        100.0 * rust_env / rust_physics,
        1e6 / rust_physics,
        1e6 / rust_env
    );
    if o.python {
        let py_env = med(&py, |r| r.plain.cpu);
        println!(
            "ceiling of the no-rendering CPU ratio (dm_control env.step / Rust MuJoCo alone): {:.2}x",
            rust_physics / py_env
        );
    }
    println!(
        "(CPU seconds: getrusage of the whole process, every thread included, llvmpipe's too; \
         the fairer figure when other work shares the machine. \"MuJoCo alone\": the control \
         write and dm_control's mj_step2 / mj_step / mj_step1 calls, no task code)"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects_arguments() {
        let args: Vec<String> = ["--task", "cartpole-balance", "--steps", "10", "--no-python"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let o = parse_args(&args).unwrap();
        assert_eq!(
            (o.task.as_str(), o.steps, o.python),
            ("cartpole-balance", 10, false)
        );
        assert!(parse_args(&["--steps".into(), "0".into()]).is_err());
        assert!(parse_args(&["--bogus".into()]).is_err());
        assert!(parse_args(&["--task".into()]).is_err());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn rust_rates_are_positive() {
        for workload in [Workload::Env, Workload::Physics] {
            let r = rust_rate("cartpole-balance", 20, workload, 64).unwrap();
            assert!(r.wall > 0.0 && r.cpu > 0.0, "{workload:?}: {r:?}");
        }
        let r = rust_rate("cartpole-balance", 5, Workload::Pixels, 16).unwrap();
        assert!(r.wall > 0.0, "{r:?}");
    }

    /// Burns at least `seconds` of this thread's CPU time.
    fn burn(seconds: f64) {
        let start = thread_cpu_seconds();
        let mut x = 0u64;
        while thread_cpu_seconds() - start < seconds {
            for _ in 0..10_000 {
                x = x.wrapping_add(std::hint::black_box(1));
            }
        }
        assert!(x > 0);
    }

    #[test]
    fn cpu_clocks_keep_exited_threads() {
        let before = process_cpu_seconds();
        let mine = thread_cpu_seconds();
        assert!(before > 0.0 && mine > 0.0 && mine <= before);
        // A thread's time stays in the process figure after it exits (the
        // old per-task schedstat sum lost it).
        std::thread::spawn(|| burn(0.05)).join().unwrap();
        let after = process_cpu_seconds();
        assert!(after - before >= 0.049, "{before} -> {after}");
        // The other thread's time is not this thread's.
        assert!(thread_cpu_seconds() - mine < 0.049);
    }
}

//! `drive bench env`: control steps per second of a suite task (default
//! walker-walk), natively against dm_control in Python, side by side on
//! this machine: without rendering, and with a 64x64 frame each step.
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

/// CPU seconds used so far by this process's live threads (llvmpipe's
/// rasteriser threads included), from `/proc/self/task/*/schedstat`
/// (nanoseconds, unlike the 10 ms ticks of `/proc/self/stat`). Threads live
/// through a timed run, so differences over one are exact.
pub fn process_cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return f64::NAN;
    };
    let mut ns = 0u64;
    for task in tasks.flatten() {
        let text = std::fs::read_to_string(task.path().join("schedstat")).unwrap_or_default();
        ns += text
            .split_whitespace()
            .next()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0);
    }
    ns as f64 * 1e-9
}

/// A measured rate: steps per wall-clock second and per CPU second.
#[derive(Debug, Clone, Copy)]
pub struct Rate {
    pub wall: f64,
    pub cpu: f64,
}

/// Control steps per second of `steps` random actions, rendering a
/// `size` x `size` pixel observation each step when `pixels`.
pub fn rust_rate(task: &str, steps: usize, pixels: bool, size: usize) -> Result<Rate> {
    let mut env = dmc::make(
        task,
        DmcOptions {
            obs: if pixels {
                ObsMode::Pixels
            } else {
                ObsMode::Dict
            },
            size,
            action_repeat: 1,
            seed: 0,
            camera: None,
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
    let (start, cpu) = (Instant::now(), process_cpu_seconds());
    for a in &actions {
        std::hint::black_box(env.step(a)?);
    }
    let wall = steps as f64 / start.elapsed().as_secs_f64();
    let cpu_used = process_cpu_seconds() - cpu;
    // Tick resolution is 10 ms: a run too short to tick reports no CPU rate.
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

/// One run of `tools/bench_env_dmc.py`: rates without and with rendering.
fn python_rates(o: &BenchOptions) -> Result<(Rate, Rate, String)> {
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
    Ok((plain, pixels, version))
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
    let (mut rust_plain, mut rust_pixels) = (Vec::new(), Vec::new());
    let (mut py_plain, mut py_pixels) = (Vec::new(), Vec::new());
    let mut version = String::from("-");
    for r in 0..o.repeats {
        rust_plain.push(rust_rate(&o.task, o.steps, false, o.size)?);
        rust_pixels.push(rust_rate(&o.task, o.render_steps, true, o.size)?);
        if o.python {
            let (p, q, v) = python_rates(&o)?;
            py_plain.push(p);
            py_pixels.push(q);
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
        "{:<34} {:>12} {:>12} {:>8}",
        "", "drive (Rust)", "dm_control", "ratio"
    );
    let wall = |v: &[Rate]| median(&v.iter().map(|r| r.wall).collect::<Vec<_>>());
    let cpu = |v: &[Rate]| median(&v.iter().map(|r| r.cpu).collect::<Vec<_>>());
    let rows = [
        (
            "no rendering, per wall second",
            wall(&rust_plain),
            wall(&py_plain),
        ),
        (
            "no rendering, per CPU second",
            cpu(&rust_plain),
            cpu(&py_plain),
        ),
        (
            &*format!("{frame}, per wall s"),
            wall(&rust_pixels),
            wall(&py_pixels),
        ),
        (
            &*format!("{frame}, per CPU s"),
            cpu(&rust_pixels),
            cpu(&py_pixels),
        ),
    ];
    for (label, rust, py) in rows {
        if o.python {
            println!("{label:<34} {rust:>12.1} {py:>12.1} {:>7.2}x", rust / py);
        } else {
            println!("{label:<34} {rust:>12.1} {:>12} {:>8}", "-", "-");
        }
    }
    println!(
        "(CPU seconds count every thread of the process, llvmpipe's included; they are the \
         fairer figure when other work shares the machine)"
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
        assert!(rust_rate("cartpole-balance", 20, false, 64).unwrap().wall > 0.0);
        assert!(rust_rate("cartpole-balance", 5, true, 16).unwrap().wall > 0.0);
        // The process sum drops when other test threads exit, so check the
        // same schedstat reading on this thread alone.
        let this_thread = || {
            std::fs::read_to_string("/proc/thread-self/schedstat")
                .ok()
                .and_then(|t| t.split_whitespace().next()?.parse::<u64>().ok())
                .unwrap_or(0)
        };
        assert!(process_cpu_seconds() > 0.0, "process CPU time is read");
        let before = this_thread();
        let mut x = 0u64;
        let t = Instant::now();
        while this_thread() <= before && t.elapsed().as_secs() < 5 {
            for _ in 0..100_000 {
                x = x.wrapping_add(std::hint::black_box(1));
            }
        }
        assert!(x > 0 && this_thread() > before, "CPU time advances");
    }
}

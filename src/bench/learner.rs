//! `drive bench learner`: seconds per DRIVE iteration (one world-model update
//! plus one behavior update) at the paper's sizes (Table 2: B=50, L=50,
//! 64x64x3 pixels, belief 200, state 30, H=15, N=1, 3x300 MLPs), next to the
//! PyTorch reference `tools/bench/ref_drive.py` (our own PyTorch version of
//! the same update) run in the same process tree at the same thread count:
//! plain eager fp32, and `--tuned`, the fastest of the variants a PyTorch
//! user who knows the tricks would field on this machine (channels-last,
//! bf16 autocast where the hardware has bf16 units, torch.compile).
//!
//! ```text
//! drive bench learner [--iters 5] [--threads 2] [--device cpu|cuda] [--B 50] [--L 50]
//!                     [--python PATH] [--reference PATH] [--no-reference] [--no-tuned]
//! ```
//!
//! The reference needs a Python whose `torch` imports. The lean CPU wheel set
//! that the build links cannot (it lacks cuDNN); `tools/setup.sh --reference`
//! installs the full set under its own cache key and links it as
//! `.deps/reference` without touching the build's links (`DRIVE_TORCH=full
//! tools/setup.sh` also works, but re-points the build at the full set).
//!
//! On a shared, oversubscribed machine OpenMP's spinning barriers dominate
//! (a tiny B=2 step took 8 s at 2 threads against 0.55 s at 1 thread here):
//! run with `OMP_WAIT_POLICY=PASSIVE`, which the reference inherits too.

use crate::agent::{Agent, AgentConfig};
use crate::world_model::{Batch, WorldModel, WorldModelConfig};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

struct Args {
    iters: usize,
    threads: i32,
    device: Device,
    batch: i64,
    length: i64,
    python: Option<PathBuf>,
    reference: Option<PathBuf>,
    run_reference: bool,
    run_tuned: bool,
}

fn parse(args: &[String]) -> Result<Args> {
    let mut a = Args {
        iters: 5,
        threads: 2,
        device: Device::Cpu,
        batch: 50,
        length: 50,
        python: None,
        reference: None,
        run_reference: true,
        run_tuned: true,
    };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || {
            it.next()
                .with_context(|| format!("bench learner: {flag} needs a value"))
        };
        match flag.as_str() {
            "--iters" => a.iters = value()?.parse().context("bench learner: --iters")?,
            "--threads" => a.threads = value()?.parse().context("bench learner: --threads")?,
            "--device" => a.device = crate::device::parse_device(value()?)?,
            "--B" | "--batch" => a.batch = value()?.parse().context("bench learner: --B")?,
            "--L" | "--length" => a.length = value()?.parse().context("bench learner: --L")?,
            "--python" => a.python = Some(PathBuf::from(value()?)),
            "--reference" => a.reference = Some(PathBuf::from(value()?)),
            "--no-reference" => a.run_reference = false,
            "--no-tuned" => a.run_tuned = false,
            "-h" | "--help" => {
                println!(
                    "drive bench learner [--iters 5] [--threads 2] [--device cpu|cuda] [--B 50] [--L 50] \
                     [--python PATH] [--reference tools/bench/ref_drive.py] [--no-reference] [--no-tuned]"
                );
                std::process::exit(0);
            }
            other => bail!("bench learner: unknown argument `{other}` (see --help)"),
        }
    }
    if a.iters < 1 || a.threads < 1 || a.batch < 1 || a.length < 1 {
        bail!("bench learner: --iters, --threads, --B and --L must be at least 1");
    }
    Ok(a)
}

fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Peak resident memory of this process in MiB (Linux `VmHWM`).
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

/// Times `iters` iterations (after one warm-up) of our learner.
fn bench_drive(a: &Args) -> Result<(Vec<f64>, Vec<f64>)> {
    let wm_cfg = WorldModelConfig {
        action_dim: 6,
        ..WorldModelConfig::default()
    };
    let mut wm = WorldModel::new_seeded(wm_cfg, a.device, 0)?;
    let agent_cfg = AgentConfig {
        feature_size: wm.feature_size(),
        action_size: 6,
        device: a.device,
        ..AgentConfig::default()
    };
    let mut agent = Agent::new_seeded(agent_cfg, 0)?;
    let (l, b) = (a.length, a.batch);
    let opts = (Kind::Float, a.device);
    // As replay hands them out: float pixels already mapped to x/255 - 0.5.
    let batch = Batch {
        obs: Tensor::rand([l, b, 3, 64, 64], opts) - 0.5,
        actions: Tensor::rand([l, b, 6], opts) * 2.0 - 1.0,
        rewards: Tensor::rand([l, b], opts),
    };
    let (mut model, mut behavior) = (Vec::new(), Vec::new());
    for k in 0..=a.iters {
        sync(a.device);
        let t0 = Instant::now();
        let out = wm.train_step(&batch)?;
        sync(a.device);
        let t1 = Instant::now();
        agent.behavior_step(&wm, &out.posterior)?;
        sync(a.device);
        let t2 = Instant::now();
        if k > 0 {
            model.push((t1 - t0).as_secs_f64());
            behavior.push((t2 - t1).as_secs_f64());
        }
    }
    Ok((model, behavior))
}

/// A Python that can import torch: `--python`, `DRIVE_TORCH_PYTHON`, then
/// `.deps/reference` (tools/setup.sh --reference), then `.deps/venv`.
fn find_python(a: &Args) -> Result<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut candidates: Vec<PathBuf> = Vec::new();
    candidates.extend(a.python.clone());
    candidates.extend(std::env::var_os("DRIVE_TORCH_PYTHON").map(PathBuf::from));
    candidates.push(root.join(".deps/reference/bin/python"));
    candidates.push(root.join(".deps/venv/bin/python"));
    let mut tried = Vec::new();
    for py in candidates {
        if !py.exists() {
            tried.push(format!("{} (missing)", py.display()));
            continue;
        }
        let ok = std::process::Command::new(&py)
            .args(["-c", "import torch"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if ok {
            return Ok(py);
        }
        tried.push(format!("{} (torch does not import)", py.display()));
    }
    bail!(
        "no Python with an importable torch for the reference (tried: {}). The lean CPU wheels the build links \
         cannot import torch (no cuDNN); install the full set with `tools/setup.sh --reference` (links \
         .deps/reference, leaves the build alone) or `DRIVE_TORCH=full tools/setup.sh`, or pass --python PATH. \
         --no-reference skips it.",
        tried.join(", ")
    )
}

fn reference_script(a: &Args) -> Result<PathBuf> {
    let path = match &a.reference {
        Some(p) => p.clone(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bench/ref_drive.py"),
    };
    if !path.exists() {
        bail!(
            "bench learner: the reference {} does not exist; pass --reference PATH",
            path.display()
        );
    }
    Ok(path)
}

/// One run of the reference: its medians and its whole result line.
struct Reference {
    model: f64,
    behavior: f64,
    line: String,
}

impl Reference {
    /// The value of `key=` in the result line (`variant`, `cpu_flags`, ...).
    fn word(&self, key: &str) -> String {
        self.line
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key).and_then(|w| w.strip_prefix('=')))
            .unwrap_or("?")
            .to_string()
    }
}

/// Runs the PyTorch reference once with `--iters N` (one warm-up, then its
/// medians of N, like ours), plain or `--tuned`, parsing
/// `spi_model=.. spi_behavior=..` from its line.
fn reference_once(a: &Args, py: &Path, script: &Path, tuned: bool) -> Result<Reference> {
    let device = crate::device::device_name(a.device);
    let mut cmd = std::process::Command::new(py);
    cmd.arg(script)
        .args(["--iters", &a.iters.to_string()])
        .args(["--threads", &a.threads.to_string(), "--device", &device])
        .args(["--B", &a.batch.to_string(), "--L", &a.length.to_string()])
        .env("OMP_NUM_THREADS", a.threads.to_string());
    if tuned {
        cmd.arg("--tuned");
    }
    let out = cmd
        .output()
        .with_context(|| format!("running {} {}", py.display(), script.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!(
            "the reference failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.contains("spi_model="))
        .context("the reference printed no spi_model= line")?;
    let field = |key: &str| -> Result<f64> {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .with_context(|| format!("the reference line lacks {key}: {line}"))?
            .parse()
            .with_context(|| format!("parsing {key} in: {line}"))
    };
    Ok(Reference {
        model: field("spi_model=")?,
        behavior: field("spi_behavior=")?,
        line: line.to_string(),
    })
}

/// Prints one reference row and drive's ratio to it against `target`.
fn report_reference(name: &str, r: &Reference, drive: (f64, f64), target: f64) {
    let (dm, db) = drive;
    let rt = r.model + r.behavior;
    println!(
        "{name:<8}: spi_model={:.3} spi_behavior={:.3} spi_total={rt:.3} (medians, s) variant={} peak_rss_mib={}",
        r.model,
        r.behavior,
        r.word("variant"),
        r.word("peak_rss_mib")
    );
    println!(
        "ratio drive/{name}: model {:.2}x, behavior {:.2}x, total {:.2}x (target <= {target:.2}x)",
        dm / r.model,
        db / r.behavior,
        (dm + db) / rt
    );
}

/// Entry point of `drive bench learner`.
pub fn run(args: &[String]) -> Result<()> {
    let a = parse(args)?;
    tch::set_num_threads(a.threads);
    tch::set_num_interop_threads(1);
    println!(
        "bench learner: B={} L={} 64x64x3 pixels, belief 200, state 30, H=15, N=1, 3x300 MLPs; {} iteration(s) after 1 warm-up; {} thread(s); device {}",
        a.batch,
        a.length,
        a.iters,
        a.threads,
        crate::device::device_name(a.device)
    );
    let (model, behavior) = bench_drive(&a)?;
    let total: Vec<f64> = model.iter().zip(&behavior).map(|(m, b)| m + b).collect();
    let (dm, db, dt) = (median(&model), median(&behavior), median(&total));
    let peak = peak_rss_mib()
        .map(|m| format!("{m:.0} MiB"))
        .unwrap_or_else(|| "unknown".into());
    println!("drive   : spi_model={dm:.3} spi_behavior={db:.3} spi_total={dt:.3} (medians, s) peak_rss={peak}");
    if !a.run_reference {
        return Ok(());
    }
    let reference = find_python(&a).and_then(|py| Ok((py, reference_script(&a)?)));
    let (py, script) = match reference {
        Ok(found) => found,
        Err(e) => {
            println!("pytorch : not run: {e:#}");
            return Ok(());
        }
    };
    let mut variants = vec![("plain", false, 0.5)];
    if a.run_tuned {
        variants.push(("tuned", true, 0.9));
    }
    for (name, tuned, target) in variants {
        match reference_once(&a, &py, &script, tuned) {
            Ok(r) => {
                if tuned {
                    println!(
                        "tuned   : the fastest variant on this machine: {} (cpu_flags={} bf16={} compile={})",
                        r.word("variant"),
                        r.word("cpu_flags"),
                        r.word("bf16"),
                        r.word("compile")
                    );
                }
                report_reference(name, &r, (dm, db), target);
            }
            Err(e) => println!("{name:<8}: not run: {e:#}"),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_is_in_the_repository_and_tuned_can_be_skipped() {
        let a = parse(&["--no-tuned".into()]).unwrap();
        assert!(a.run_reference && !a.run_tuned);
        let script = reference_script(&a).unwrap();
        assert!(
            script.ends_with("tools/bench/ref_drive.py"),
            "{}",
            script.display()
        );
        let text = std::fs::read_to_string(script).unwrap();
        assert!(text.contains("spi_model=") && text.contains("--tuned"));
        let mut other = parse(&[]).unwrap();
        other.reference = Some(PathBuf::from("/no/such/ref.py"));
        assert!(reference_script(&other).is_err());
    }

    #[test]
    fn arguments_and_medians() {
        let a = parse(&[
            "--iters".into(),
            "3".into(),
            "--B".into(),
            "2".into(),
            "--no-reference".into(),
        ])
        .unwrap();
        assert_eq!((a.iters, a.batch, a.run_reference), (3, 2, false));
        assert!(parse(&["--bogus".into()]).is_err());
        assert!(parse(&["--iters".into()]).is_err());
        assert!(parse(&["--iters".into(), "0".into()]).is_err());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}

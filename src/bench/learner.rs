//! `drive bench learner`: seconds per DRIVE iteration (one world-model update
//! plus one behavior update) at the paper's sizes (Table 2: B=50, L=50,
//! 64x64x3 pixels, belief 200, state 30, H=15, N=1, 3x300 MLPs), next to the
//! PyTorch eager reference `ref_drive_torch.py` run in the same process tree
//! at the same thread count.
//!
//! ```text
//! drive bench learner [--iters 5] [--threads 2] [--device cpu|cuda] [--B 50] [--L 50]
//!                     [--python PATH] [--reference PATH] [--no-reference]
//! ```
//!
//! The reference needs a Python whose `torch` imports. The lean CPU wheel set
//! that the build links cannot (it lacks cuDNN); `tools/setup.sh --reference`
//! installs the full set under its own cache key and links it as
//! `.deps/reference` without touching the build's links (`DRIVE_TORCH=full
//! tools/setup.sh` also works, but re-points the build at the full set).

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
    };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("bench learner: {flag} needs a value"));
        match flag.as_str() {
            "--iters" => a.iters = value()?.parse().context("bench learner: --iters")?,
            "--threads" => a.threads = value()?.parse().context("bench learner: --threads")?,
            "--device" => a.device = crate::device::parse_device(value()?)?,
            "--B" | "--batch" => a.batch = value()?.parse().context("bench learner: --B")?,
            "--L" | "--length" => a.length = value()?.parse().context("bench learner: --L")?,
            "--python" => a.python = Some(PathBuf::from(value()?)),
            "--reference" => a.reference = Some(PathBuf::from(value()?)),
            "--no-reference" => a.run_reference = false,
            "-h" | "--help" => {
                println!(
                    "drive bench learner [--iters 5] [--threads 2] [--device cpu|cuda] [--B 50] [--L 50] \
                     [--python PATH] [--reference ref_drive_torch.py] [--no-reference]"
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
    let wm_cfg = WorldModelConfig { action_dim: 6, ..WorldModelConfig::default() };
    let mut wm = WorldModel::new_seeded(wm_cfg, a.device, 0)?;
    let agent_cfg = AgentConfig { feature_size: wm.feature_size(), action_size: 6, device: a.device, ..AgentConfig::default() };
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
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let candidates = match &a.reference {
        Some(p) => vec![p.clone()],
        None => vec![root.join("../shared/bench/ref_drive_torch.py"), PathBuf::from("/work/shared/bench/ref_drive_torch.py")],
    };
    candidates
        .iter()
        .find(|p| p.exists())
        .cloned()
        .with_context(|| format!("bench learner: ref_drive_torch.py not found (looked at {candidates:?}); pass --reference PATH"))
}

struct Reference {
    model: Vec<f64>,
    behavior: Vec<f64>,
    line: String,
}

/// Runs the PyTorch reference once per iteration (`--iters 1`, after its own
/// warm-up) so its figures are medians like ours, parsing
/// `spi_model=.. spi_behavior=..` from each run.
fn bench_reference(a: &Args) -> Result<Reference> {
    let py = find_python(a)?;
    let script = reference_script(a)?;
    let mut r = Reference { model: Vec::new(), behavior: Vec::new(), line: String::new() };
    for _ in 0..a.iters {
        let (m, b, line) = reference_once(a, &py, &script)?;
        r.model.push(m);
        r.behavior.push(b);
        r.line = line;
    }
    Ok(r)
}

fn reference_once(a: &Args, py: &Path, script: &Path) -> Result<(f64, f64, String)> {
    let device = crate::device::device_name(a.device);
    let out = std::process::Command::new(&py)
        .arg(&script)
        .args(["--iters", "1", "--threads", &a.threads.to_string(), "--device", &device])
        .args(["--B", &a.batch.to_string(), "--L", &a.length.to_string()])
        .env("OMP_NUM_THREADS", a.threads.to_string())
        .output()
        .with_context(|| format!("running {} {}", py.display(), script.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("the reference failed ({}): {}", out.status, String::from_utf8_lossy(&out.stderr).trim());
    }
    let line = stdout.lines().find(|l| l.contains("spi_model=")).context("the reference printed no spi_model= line")?;
    let field = |key: &str| -> Result<f64> {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .with_context(|| format!("the reference line lacks {key}: {line}"))?
            .parse()
            .with_context(|| format!("parsing {key} in: {line}"))
    };
    Ok((field("spi_model=")?, field("spi_behavior=")?, line.to_string()))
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
    let peak = peak_rss_mib().map(|m| format!("{m:.0} MiB")).unwrap_or_else(|| "unknown".into());
    println!("drive   : spi_model={dm:.3} spi_behavior={db:.3} spi_total={dt:.3} (medians, s) peak_rss={peak}");
    if !a.run_reference {
        return Ok(());
    }
    match bench_reference(&a) {
        Ok(r) => {
            let totals: Vec<f64> = r.model.iter().zip(&r.behavior).map(|(m, b)| m + b).collect();
            let (rm, rb, rt) = (median(&r.model), median(&r.behavior), median(&totals));
            println!(
                "pytorch : spi_model={rm:.3} spi_behavior={rb:.3} spi_total={rt:.3} (medians of {} runs of ref_drive_torch.py --iters 1)",
                a.iters
            );
            println!("          last run: {}", r.line);
            println!(
                "ratio drive/pytorch: model {:.2}x, behavior {:.2}x, total {:.2}x (target <= 0.80x)",
                dm / rm,
                db / rb,
                dt / rt
            );
            Ok(())
        }
        Err(e) => {
            println!("pytorch : not run: {e:#}");
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_and_medians() {
        let a = parse(&["--iters".into(), "3".into(), "--B".into(), "2".into(), "--no-reference".into()]).unwrap();
        assert_eq!((a.iters, a.batch, a.run_reference), (3, 2, false));
        assert!(parse(&["--bogus".into()]).is_err());
        assert!(parse(&["--iters".into()]).is_err());
        assert!(parse(&["--iters".into(), "0".into()]).is_err());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}

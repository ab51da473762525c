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
//!                     [--precision fp32|bf16] [--force-precision] [--profile]
//!                     [--python PATH] [--reference PATH] [--no-reference] [--no-tuned]
//! ```
//!
//! `--precision bf16` runs drive's matmuls and convolutions in bfloat16 (fp32
//! weights), as `precision: "bf16"` does in a run: where the hardware has no
//! bf16 units it falls back to fp32 and says so, unless `--force-precision`
//! (which then times libtorch's emulated bf16). `--profile` splits drive's
//! update into its phases (median seconds per iteration; CPU only).
//!
//! ```text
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

use crate::agent::{ActorCriticConfig, Agent, AgentConfig};
use crate::nn::Precision;
use crate::world_model::{Batch, ObservationConfig, WorldModel, WorldModelSettings};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// The model sizes a bench times: the paper's by default, `--preset
/// pixels` for scripts/pixels.rhai's CPU sizes, or any of them by flag.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sizes {
    cnn_depth: i64,
    stoch: i64,
    /// The belief width, also the RSSM's hidden units.
    belief: i64,
    units: i64,
    layers: usize,
}

impl Sizes {
    const PAPER: Sizes = Sizes {
        cnn_depth: 32,
        stoch: 30,
        belief: 200,
        units: 300,
        layers: 3,
    };
    /// scripts/pixels.rhai's sizes (batch 8 x 32 goes with them).
    const PIXELS: Sizes = Sizes {
        cnn_depth: 16,
        stoch: 30,
        belief: 128,
        units: 128,
        layers: 2,
    };

    fn describe(&self) -> String {
        format!(
            "cnn_depth {}, belief {}, state {}, {}x{} MLPs",
            self.cnn_depth, self.belief, self.stoch, self.layers, self.units
        )
    }
}

struct Args {
    sizes: Sizes,
    iters: usize,
    threads: i32,
    device: Device,
    batch: i64,
    length: i64,
    python: Option<PathBuf>,
    reference: Option<PathBuf>,
    run_reference: bool,
    run_tuned: bool,
    precision: Precision,
    force_precision: bool,
    profile: bool,
}

fn parse(args: &[String]) -> Result<Args> {
    let mut a = Args {
        sizes: Sizes::PAPER,
        iters: 5,
        threads: 2,
        device: Device::Cpu,
        batch: 50,
        length: 50,
        python: None,
        reference: None,
        run_reference: true,
        run_tuned: true,
        precision: Precision::Fp32,
        force_precision: false,
        profile: false,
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
            "--precision" => {
                a.precision = match value()?.as_str() {
                    "fp32" => Precision::Fp32,
                    "bf16" => Precision::Bf16,
                    other => bail!("bench learner: --precision must be fp32 or bf16, got {other}"),
                }
            }
            "--force-precision" => a.force_precision = true,
            "--profile" => a.profile = true,
            "--preset" => {
                (a.sizes, a.batch, a.length) = match value()?.as_str() {
                    "paper" => (Sizes::PAPER, 50, 50),
                    "pixels" => (Sizes::PIXELS, 8, 32),
                    other => bail!("bench learner: --preset must be paper or pixels, got {other}"),
                }
            }
            "--cnn-depth" => {
                a.sizes.cnn_depth = value()?.parse().context("bench learner: --cnn-depth")?
            }
            "--stoch" => a.sizes.stoch = value()?.parse().context("bench learner: --stoch")?,
            "--belief" => a.sizes.belief = value()?.parse().context("bench learner: --belief")?,
            "--units" => a.sizes.units = value()?.parse().context("bench learner: --units")?,
            "--layers" => a.sizes.layers = value()?.parse().context("bench learner: --layers")?,
            "-h" | "--help" => {
                println!(
                    "drive bench learner [--iters 5] [--threads 2] [--device cpu|cuda] [--B 50] [--L 50] \
                     [--preset paper|pixels] [--cnn-depth 32] [--stoch 30] [--belief 200] [--units 300] [--layers 3] \
                     [--precision fp32|bf16] [--force-precision] [--profile] \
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
    let z = a.sizes;
    if z.cnn_depth < 1 || z.stoch < 1 || z.belief < 1 || z.units < 1 || z.layers < 1 {
        bail!("bench learner: --cnn-depth, --stoch, --belief, --units and --layers must be at least 1");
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
    status_mib("VmHWM:")
}

/// A `/proc/self/status` memory line (`VmRSS:`, `VmHWM:`) in MiB.
fn status_mib(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Resets the peak (`VmHWM`) to the current resident size, so that the
/// next reading is the peak of what runs in between (Linux >= 4.0).
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Resident memory around the two halves of one update, in MiB: before it,
/// and the peak within the world-model and the behavior update.
#[derive(Debug, Default, Clone, Copy)]
struct MemoryPhases {
    before: f64,
    model_peak: f64,
    behavior_peak: f64,
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}

/// Times `iters` iterations (after one warm-up) of our learner.
/// Per-iteration seconds of the world-model and behavior updates, and of
/// each profiled phase (empty unless `--profile`).
type Timings = (
    Vec<f64>,
    Vec<f64>,
    Vec<Vec<(&'static str, f64)>>,
    Option<MemoryPhases>,
);

fn bench_drive(a: &Args, precision: Precision) -> Result<Timings> {
    let z = a.sizes;
    let settings = WorldModelSettings {
        stoch: z.stoch,
        belief: z.belief,
        hidden: z.belief,
        units: z.units,
        layers: z.layers,
        cnn_depth: z.cnn_depth,
        ..WorldModelSettings::default()
    };
    let mut wm_cfg = settings.config(
        ObservationConfig::Pixels {
            size: 64,
            depth: z.cnn_depth,
        },
        6,
    );
    wm_cfg.precision = precision;
    let mut wm = WorldModel::new_seeded(wm_cfg, a.device, 0)?;
    let agent_cfg = AgentConfig {
        common: ActorCriticConfig {
            feature_size: wm.feature_size(),
            action_size: 6,
            device: a.device,
            precision,
            layers: z.layers,
            units: z.units,
            ..AgentConfig::default().common
        },
        ..AgentConfig::default()
    };
    let mut agent = Agent::new_seeded(agent_cfg, 0)?;
    let (l, b) = (a.length, a.batch);
    let opts = (Kind::Float, a.device);
    // As replay hands them out: batch-major, pixels uint8 (the model's own
    // preprocessing maps them to x/255 - 0.5).
    let batch = Batch::new(
        Tensor::randint(256, [b, l, 3, 64, 64], (Kind::Uint8, a.device)),
        Tensor::rand([b, l, 6], opts) * 2.0 - 1.0,
        Tensor::rand([b, l], opts),
    );
    let (mut model, mut behavior, mut phases) = (Vec::new(), Vec::new(), Vec::new());
    // Memory is read in every iteration, on the CPU only; the report keeps
    // the largest reading of each phase.
    let mut memory = (a.device == Device::Cpu && reset_peak_rss()).then(MemoryPhases::default);
    for k in 0..=a.iters {
        let mut memory_now = memory.map(|_| MemoryPhases::default());
        let mut iteration = || -> Result<(f64, f64)> {
            if let Some(m) = memory_now.as_mut() {
                m.before = status_mib("VmRSS:").unwrap_or(0.0);
                reset_peak_rss();
            }
            sync(a.device);
            let t0 = Instant::now();
            let out = wm.train_step(&batch)?;
            sync(a.device);
            let t1 = Instant::now();
            if let Some(m) = memory_now.as_mut() {
                m.model_peak = peak_rss_mib().unwrap_or(0.0);
                reset_peak_rss();
            }
            agent.behavior_step(&wm, &out.posterior)?;
            sync(a.device);
            let t2 = Instant::now();
            if let Some(m) = memory_now.as_mut() {
                m.behavior_peak = peak_rss_mib().unwrap_or(0.0);
            }
            Ok(((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64()))
        };
        let (times, split) = if a.profile {
            crate::nn::profile::collect(iteration)
        } else {
            (iteration(), Vec::new())
        };
        let (m, b) = times?;
        if let (Some(all), Some(now)) = (memory.as_mut(), memory_now) {
            all.before = all.before.max(now.before);
            all.model_peak = all.model_peak.max(now.model_peak);
            all.behavior_peak = all.behavior_peak.max(now.behavior_peak);
        }
        if k > 0 {
            model.push(m);
            behavior.push(b);
            phases.push(split);
        }
    }
    Ok((model, behavior, phases, memory))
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
        .args(["--cnn-depth", &a.sizes.cnn_depth.to_string()])
        .args(["--stoch", &a.sizes.stoch.to_string()])
        .args(["--belief", &a.sizes.belief.to_string()])
        .args(["--units", &a.sizes.units.to_string()])
        .args(["--layers", &a.sizes.layers.to_string()])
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

/// Multiply-adds of one forward pass, per sample, of the parts of one
/// update (Dreamer's conv stack at depth d, RSSM, the MLP heads), counted
/// layer by layer from their shapes: convs and linears only, as the rest is
/// a rounding error next to them.
mod flops {
    /// A linear layer `inp -> out`.
    fn linear(inp: i64, out: i64) -> f64 {
        (inp * out) as f64
    }

    /// An MLP `inp -> layers x units -> out`.
    pub fn mlp(inp: i64, layers: i64, units: i64, out: i64) -> f64 {
        linear(inp, units) + (layers - 1) as f64 * linear(units, units) + linear(units, out)
    }

    /// The conv encoder of a 64x64x3 image: 4 convs of depth d, kernel 4, stride 2.
    pub fn encoder(d: i64) -> f64 {
        let mut size = 64;
        let mut macs = 0.0;
        let mut in_ch = 3;
        for out_ch in [d, 2 * d, 4 * d, 8 * d] {
            size = (size - 4) / 2 + 1;
            macs += (size * size * out_ch * in_ch * 16) as f64;
            in_ch = out_ch;
        }
        macs
    }

    /// The decoder: dense features -> 32 d, then transposed convs to 64x64x3.
    pub fn decoder(features: i64, d: i64) -> f64 {
        let mut macs = linear(features, 32 * d);
        let mut size = 1;
        let mut in_ch = 32 * d;
        for (out_ch, k) in [(4 * d, 5), (2 * d, 5), (d, 6), (3, 6)] {
            macs += (size * size * in_ch * out_ch * k * k) as f64;
            size = (size - 1) * 2 + k;
            in_ch = out_ch;
        }
        macs
    }

    /// One RSSM step without the posterior (`img_step`: input layer, GRU,
    /// prior head), with hidden = belief.
    pub fn img_step(belief: i64, stoch: i64, actions: i64) -> f64 {
        let hidden = belief;
        linear(stoch + actions, hidden)
            + 3.0 * (linear(hidden, belief) + linear(belief, belief))
            + linear(belief, hidden)
            + linear(hidden, 2 * stoch)
    }

    /// The posterior of one filtering step, from the belief and the `embed`-wide embedding.
    pub fn posterior(belief: i64, stoch: i64, embed: i64) -> f64 {
        linear(belief + embed, belief) + linear(belief, 2 * stoch)
    }
}

/// Estimated FLOPs of one world-model update and one behavior update at
/// `sizes` and `batch` x `length` (2 FLOPs a multiply-add). Trained layers
/// cost 3 forward passes (forward, input and weight gradients); the frozen
/// dynamics that imagination backpropagates through cost 2.
fn update_flops(sizes: &Sizes, batch: i64, length: i64) -> (f64, f64) {
    let (belief, stoch, actions, d) = (sizes.belief, sizes.stoch, 6, sizes.cnn_depth);
    let head = |inp: i64, out: i64| flops::mlp(inp, sizes.layers as i64, sizes.units, out);
    let features = belief + stoch;
    let samples = (batch * length) as f64;
    let model_macs = flops::encoder(d)
        + flops::decoder(features, d)
        + flops::img_step(belief, stoch, actions)
        + flops::posterior(belief, stoch, 32 * d)
        + head(features, 2);
    let model = 2.0 * 3.0 * model_macs * samples;
    // Each imagined step: posterior or policy acts, the dynamics step, the
    // reward head and the value distribution read the new state.
    let trained = 2.0 * head(features, 2 * actions) + head(features + actions, 2);
    let frozen = flops::img_step(belief, stoch, actions) + head(features, 2);
    let horizon = 15.0;
    let behavior = 2.0 * horizon * samples * (3.0 * trained + 2.0 * frozen);
    (model, behavior)
}

/// This machine's fp32 GEMM rate in GFLOP/s at the bench's thread count:
/// the median of `reps` products of two n x n matrices, after a warm-up.
fn sgemm_gflops(n: i64, reps: usize, device: Device) -> f64 {
    let a = Tensor::rand([n, n], (Kind::Float, device));
    let b = Tensor::rand([n, n], (Kind::Float, device));
    let _ = a.mm(&b);
    sync(device);
    let times: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            let _ = a.mm(&b);
            sync(device);
            t0.elapsed().as_secs_f64()
        })
        .collect();
    2.0 * (n as f64).powi(3) / median(&times) / 1e9
}

/// Prints the median seconds of each profiled phase and its share of the
/// median update, then what the phases leave out (allocation, small ops).
fn report_phases(iterations: &[Vec<(&'static str, f64)>], total: f64) {
    let Some(first) = iterations.first() else {
        return;
    };
    println!("profile : median s per iteration (share of {total:.3} s)");
    let mut covered = 0.0;
    for (name, _) in first {
        let times: Vec<f64> = iterations
            .iter()
            .filter_map(|phases| phases.iter().find(|(n, _)| n == name).map(|(_, s)| *s))
            .collect();
        let m = median(&times);
        covered += m;
        println!("  {name:<24} {m:>7.3}  {:>5.1}%", 100.0 * m / total);
    }
    println!(
        "  {:<24} {:>7.3}  {:>5.1}%",
        "(outside the phases)",
        total - covered,
        100.0 * (total - covered) / total
    );
}

/// Entry point of `drive bench learner`.
pub fn run(args: &[String]) -> Result<()> {
    let a = parse(args)?;
    tch::set_num_threads(a.threads);
    tch::set_num_interop_threads(1);
    println!(
        "bench learner: B={} L={} 64x64x3 pixels, {}, H=15, N=1; {} iteration(s) after 1 warm-up; {} thread(s); device {}",
        a.batch,
        a.length,
        a.sizes.describe(),
        a.iters,
        a.threads,
        crate::device::device_name(a.device)
    );
    let precision = if a.force_precision {
        a.precision
    } else {
        let (effective, note) = crate::nn::precision::resolve(a.precision, a.device);
        if let Some(note) = note {
            println!("note    : {note} (--force-precision times it anyway)");
        }
        effective
    };
    println!(
        "precision: {} (bf16 units: {})",
        precision.name(),
        crate::nn::precision::cpu_bf16_flags().unwrap_or_else(|| "none".into())
    );
    let (model, behavior, phases, memory) = bench_drive(&a, precision)?;
    let total: Vec<f64> = model.iter().zip(&behavior).map(|(m, b)| m + b).collect();
    let (dm, db, dt) = (median(&model), median(&behavior), median(&total));
    // Each iteration reset the peak between its phases, so the run's peak is
    // the largest phase reading (the process's own peak without them).
    let peak = memory
        .map(|m| m.model_peak.max(m.behavior_peak))
        .or_else(peak_rss_mib)
        .map(|m| format!("{m:.0} MiB"))
        .unwrap_or_else(|| "unknown".into());
    println!("drive   : spi_model={dm:.3} spi_behavior={db:.3} spi_total={dt:.3} (medians, s) peak_rss={peak}");
    if let Some(m) = memory {
        println!(
            "memory  : resident before an update {:.0} MiB; peak in the world-model update {:.0} MiB (+{:.0}), \
             in the behavior update {:.0} MiB (+{:.0}) (largest over the iterations)",
            m.before,
            m.model_peak,
            m.model_peak - m.before,
            m.behavior_peak,
            m.behavior_peak - m.before
        );
    }
    let (fm, fb) = update_flops(&a.sizes, a.batch, a.length);
    let rate = sgemm_gflops(2048, 5, a.device);
    let floor = (fm + fb) / 1e9 / rate;
    println!(
        "floor   : {:.0} GFLOP per update ({:.0} model, {:.0} behavior; estimated from the layer shapes); \
         sgemm 2048^2 at {} thread(s): {rate:.1} GFLOP/s; floor {floor:.2} s; drive runs at {:.0}% of it \
         (model {:.0}%, behavior {:.0}%)",
        (fm + fb) / 1e9,
        fm / 1e9,
        fb / 1e9,
        a.threads,
        100.0 * floor / dt,
        100.0 * fm / 1e9 / rate / dm,
        100.0 * fb / 1e9 / rate / db
    );
    if a.profile {
        report_phases(&phases, dt);
    }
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
    fn the_flop_estimate_counts_the_paper_sizes() {
        // Hand counts of the conv stack (multiply-adds per image).
        assert_eq!(flops::encoder(32), 14_714_368.0);
        assert_eq!(flops::decoder(230, 32), 235_520.0 + 23_967_232.0);
        let (model, behavior) = update_flops(&Sizes::PAPER, 50, 50);
        // About 0.6 TFLOP for the model and 0.2 for the behavior at B = L = 50.
        assert!((550e9..650e9).contains(&model), "{model}");
        assert!((150e9..300e9).contains(&behavior), "{behavior}");
        let (half, _) = update_flops(&Sizes::PAPER, 25, 50);
        assert!((half * 2.0 - model).abs() < 1.0);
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

    #[test]
    fn presets_and_size_flags_set_the_model_and_the_flop_estimate() {
        let a = parse(&["--preset".into(), "pixels".into()]).unwrap();
        assert_eq!((a.sizes, a.batch, a.length), (Sizes::PIXELS, 8, 32));
        let b = parse(&[
            "--preset".into(),
            "pixels".into(),
            "--units".into(),
            "64".into(),
        ])
        .unwrap();
        assert_eq!(b.sizes.units, 64);
        assert!(parse(&["--preset".into(), "tiny".into()]).is_err());
        assert!(parse(&["--cnn-depth".into(), "0".into()]).is_err());
        // Halving the depth quarters the convolutions' work.
        let d16 = flops::encoder(16) + flops::decoder(230, 16);
        let d32 = flops::encoder(32) + flops::decoder(230, 32);
        assert!((3.5..4.5).contains(&(d32 / d16)), "{}", d32 / d16);
        let (small, _) = update_flops(&Sizes::PIXELS, 8, 32);
        let (paper, _) = update_flops(&Sizes::PAPER, 8, 32);
        assert!(small < paper / 3.0, "{small} {paper}");
    }
}

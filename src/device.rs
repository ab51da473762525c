//! Process-wide defaults that every layer reads: the compute device, the
//! random seed, and the versions of the native libraries.
//!
//! `drive run --device ... --seed ...` sets them once before the script
//! starts; library code reads them with [`default_device`] and [`seed`].

use anyhow::{bail, Context};
use rand::SeedableRng;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::RwLock;

static DEVICE: RwLock<Option<tch::Device>> = RwLock::new(None);
static SEED: AtomicU64 = AtomicU64::new(0);
/// Streams handed out by [`rng`], so two callers never share a sequence.
static RNG_STREAMS: AtomicI64 = AtomicI64::new(0);

/// The device new tensors and networks go to. Unless set, CUDA when
/// available, else the CPU.
pub fn default_device() -> tch::Device {
    if let Some(device) = *DEVICE.read().unwrap_or_else(|e| e.into_inner()) {
        return device;
    }
    tch::Device::cuda_if_available()
}

/// Sets the device that [`default_device`] returns.
pub fn set_default_device(device: tch::Device) {
    *DEVICE.write().unwrap_or_else(|e| e.into_inner()) = Some(device);
}

/// Parses `cpu`, `cuda`, `cuda:N` or `auto` (CUDA when available, else CPU).
/// Asking for CUDA on a machine without it is an error, not a silent fallback.
pub fn parse_device(text: &str) -> anyhow::Result<tch::Device> {
    let text = text.trim().to_ascii_lowercase();
    let device = match text.as_str() {
        "auto" => tch::Device::cuda_if_available(),
        "cpu" => tch::Device::Cpu,
        "cuda" | "gpu" => tch::Device::Cuda(0),
        other => match other.strip_prefix("cuda:") {
            Some(index) => tch::Device::Cuda(
                index
                    .parse()
                    .with_context(|| format!("device `{text}`: `{index}` is not a GPU index"))?,
            ),
            None => bail!("unknown device `{text}` (expected cpu, cuda, cuda:N or auto)"),
        },
    };
    if let tch::Device::Cuda(index) = device {
        let count = tch::Cuda::device_count();
        if index as i64 >= count {
            bail!("device `{text}` asked for, but this machine has {count} CUDA device(s)");
        }
    }
    Ok(device)
}

/// The device's name as scripts and logs show it: `cpu`, `cuda:0`.
pub fn device_name(device: tch::Device) -> String {
    match device {
        tch::Device::Cpu => "cpu".into(),
        tch::Device::Cuda(i) => format!("cuda:{i}"),
        tch::Device::Mps => "mps".into(),
        tch::Device::Vulkan => "vulkan".into(),
    }
}

/// The run's seed (0 unless `--seed` said otherwise).
pub fn seed() -> u64 {
    SEED.load(Ordering::Relaxed)
}

/// Sets the run's seed and seeds libtorch's generators (CPU and CUDA) with it.
pub fn set_seed(seed: u64) {
    SEED.store(seed, Ordering::Relaxed);
    RNG_STREAMS.store(0, Ordering::Relaxed);
    tch::manual_seed(seed as i64);
}

/// A fresh random generator derived from the run's seed. Each call returns
/// the next stream (seed, 0), (seed, 1), ..., so components that ask in the
/// same order get the same numbers on every run with the same seed.
pub fn rng() -> rand::rngs::StdRng {
    let stream = RNG_STREAMS.fetch_add(1, Ordering::Relaxed) as u64;
    rng_for(stream)
}

/// The generator for an explicit stream of the run's seed, for components
/// that must not depend on the order in which others asked.
pub fn rng_for(stream: u64) -> rand::rngs::StdRng {
    // SplitMix-style mixing so that neighbouring (seed, stream) pairs differ.
    let mixed = seed()
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        ^ 0x94D0_49BB_1331_11EB;
    rand::rngs::StdRng::seed_from_u64(mixed)
}

/// The libtorch version, read from the `version.py` shipped beside the
/// loaded library (e.g. `2.13.0+cu130`), or "unknown".
pub fn libtorch_version() -> String {
    libtorch_dirs()
        .into_iter()
        .find_map(|dir| std::fs::read_to_string(dir.join("version.py")).ok())
        .and_then(|text| {
            text.lines()
                .find_map(|line| line.strip_prefix("__version__ = "))
                .map(|v| v.trim().trim_matches('\'').trim_matches('"').to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Candidate libtorch roots: the one this process loaded (from
/// /proc/self/maps), then the one the build linked.
fn libtorch_dirs() -> Vec<std::path::PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(maps) = std::fs::read_to_string("/proc/self/maps") {
        if let Some(lib) = maps
            .lines()
            .filter_map(|line| line.split_whitespace().nth(5))
            .find(|path| path.ends_with("/libtorch_cpu.so"))
        {
            let lib = std::path::Path::new(lib);
            if let Some(root) = lib.parent().and_then(|p| p.parent()) {
                dirs.push(root.to_path_buf());
            }
        }
    }
    dirs.push(std::path::Path::new(env!("DRIVE_REPO_ROOT")).join(".deps/libtorch"));
    dirs
}

/// The MuJoCo version of the loaded library (e.g. `3.17.0`).
pub fn mujoco_version() -> String {
    mujoco_rs::mujoco_version().to_string()
}

/// The devices found, e.g. `cpu, cuda:0 (CUDA runtime 13.0)`.
pub fn devices_found() -> String {
    let count = tch::Cuda::device_count();
    let mut found = vec!["cpu".to_string()];
    found.extend((0..count).map(|i| format!("cuda:{i}")));
    let mut text = found.join(", ");
    if count > 0 {
        let cudart = tch::utils::version_cudart();
        text += &format!(" (CUDA runtime {}.{})", cudart / 1000, (cudart % 1000) / 10);
    } else {
        text += " (no CUDA device)";
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_devices() {
        assert_eq!(parse_device("cpu").unwrap(), tch::Device::Cpu);
        assert_eq!(parse_device(" CPU ").unwrap(), tch::Device::Cpu);
        assert!(parse_device("tpu").is_err());
        assert!(parse_device("cuda:x").is_err());
        assert!(parse_device("cuda:999").is_err());
        assert_eq!(
            parse_device("auto").unwrap(),
            tch::Device::cuda_if_available()
        );
    }

    #[test]
    fn rng_streams_differ_and_repeat() {
        use rand::Rng;
        let a: u64 = rng_for(1).random();
        let b: u64 = rng_for(2).random();
        assert_ne!(a, b);
        assert_eq!(a, rng_for(1).random::<u64>());
    }

    #[test]
    fn versions_are_found() {
        assert!(
            libtorch_version().starts_with("2."),
            "{}",
            libtorch_version()
        );
        assert!(mujoco_version().starts_with('3'));
        assert!(devices_found().starts_with("cpu"));
    }
}

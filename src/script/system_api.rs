//! The process for scripts: libtorch's CPU threads, bf16 support and the
//! process's memory.
//!
//! ```rhai
//! set_torch_threads(4);
//! print(process_memory().rss_mib);
//! ```

use rhai::plugin::*;
use rhai::{Dynamic, Map, INT};

use crate::script::args::{err, ApiResult};

/// Reads `/proc/self/status` for `VmRSS` / `VmHWM` in MiB.
fn memory_mib(key: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|rest| {
                    rest.trim()
                        .trim_end_matches("kB")
                        .trim()
                        .parse::<f64>()
                        .ok()
                })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

#[export_module]
pub mod system_module {
    use super::*;

    /// Whether the default device runs bf16 matmuls natively (a CUDA GPU, or a CPU with
    /// AVX512-BF16 / AMX-BF16), so that `precision: "bf16"` takes effect rather than
    /// falling back to fp32.
    pub fn bf16_units() -> bool {
        crate::nn::precision::native_bf16(crate::device::default_device())
    }
    /// Sets the CPU threads libtorch uses within one operation (`n` >= 1). On a
    /// busy machine fewer threads than cores can be much faster.
    #[rhai_fn(return_raw)]
    pub fn set_torch_threads(n: INT) -> ApiResult<()> {
        if !(1..=1024).contains(&n) {
            return Err(err(format!(
                "set_torch_threads: expected 1..=1024 threads, got {n}"
            )));
        }
        tch::set_num_threads(n as i32);
        Ok(())
    }
    /// The CPU threads libtorch uses within one operation.
    pub fn torch_threads() -> INT {
        tch::get_num_threads() as INT
    }
    /// Resident memory of this process, `#{rss_mib, peak_mib}`.
    pub fn process_memory() -> Map {
        let mut m = Map::new();
        m.insert("rss_mib".into(), Dynamic::from_float(memory_mib("VmRSS:")));
        m.insert("peak_mib".into(), Dynamic::from_float(memory_mib("VmHWM:")));
        m
    }
}

/// Registers the thread, bf16 and memory queries.
pub fn register(engine: &mut rhai::Engine) {
    engine.register_global_module(rhai::exported_module!(system_module).into());
}

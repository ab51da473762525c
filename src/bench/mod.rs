//! `drive bench WHAT [ARGS]...`: native benchmarks, one module per area.
//!
//! Each bench is `fn run(args: &[String]) -> anyhow::Result<()>` in its own
//! module; this dispatcher is the one list of them.

pub mod env;
pub mod learner;
pub mod render;

use anyhow::bail;

/// The benchmarks `drive bench` knows, for `--help`-style messages.
pub const BENCHES: &[(&str, &str)] = &[
    ("env", "environment stepping and rendering throughput"),
    ("learner", "world-model and behaviour update throughput"),
    (
        "render",
        "64x64 frames: exact against fast render quality, speed and pixel difference",
    ),
];

/// Runs bench `what` with its command-line `args`.
pub fn run(what: &str, args: &[String]) -> anyhow::Result<()> {
    match what {
        "learner" => learner::run(args),
        "env" => env::run(args),
        "render" => render::run(args),
        other => {
            let known: Vec<String> = BENCHES
                .iter()
                .map(|(n, d)| format!("  {n:<8} {d}"))
                .collect();
            bail!(
                "unknown bench `{other}`; the benches are:\n{}",
                known.join("\n")
            )
        }
    }
}

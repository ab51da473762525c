//! Where the time of a 64x64 frame goes (diagnosis, not a test): step +
//! render per frame with the model's settings, or with one rendering
//! feature changed through `PROFILE_SHADOWSIZE` / `PROFILE_SAMPLES` to
//! see its share (those change pixels; the env never does this).
use std::time::Instant;
use drive::env::dmc::{self, DmcOptions, ObsMode};
use drive::env::Env;

fn main() -> anyhow::Result<()> {
    let mut env = dmc::make("walker-walk", DmcOptions { obs: ObsMode::Dict, action_repeat: 1, ..Default::default() })?;
    {
        // SAFETY: value edits of rendering-only fields before any renderer exists.
        let m = unsafe { env.physics_mut().model_mut() };
        let vis = m.vis_mut();
        if let Some(s) = std::env::var("PROFILE_SHADOWSIZE").ok().and_then(|s| s.parse().ok()) {
            vis.quality.shadowsize = s;
        }
        if let Some(s) = std::env::var("PROFILE_SAMPLES").ok().and_then(|s| s.parse().ok()) {
            vis.quality.offsamples = s;
        }
    }
    env.reset()?;
    let n: usize = std::env::var("PROFILE_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(100);
    env.render(64, 64, 0)?;
    let cpu0 = cpu_seconds();
    let t = Instant::now();
    for _ in 0..n {
        env.step(&[0.1; 6])?;
        std::hint::black_box(env.render(64, 64, 0)?);
    }
    println!(
        "step+render: {:.2} ms/frame wall, {:.2} ms/frame CPU (all threads)",
        t.elapsed().as_secs_f64() * 1e3 / n as f64,
        (cpu_seconds() - cpu0) * 1e3 / n as f64
    );
    Ok(())
}

/// User + system CPU seconds of this process so far (all threads).
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|s| s.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

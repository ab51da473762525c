//! `drive bench render`: where a pixel observation's time goes on this
//! machine's renderer, and what the `render: "fast"` option buys.
//!
//! ```text
//! drive bench render [--task cheetah-run] [--frames 300] [--size 64] [--repeats 3]
//! ```
//!
//! One environment per quality (exact, no_shadows, no_multisample, fast)
//! steps the same random actions (same seeds), so all draw the same states.
//! For each it prints the median milliseconds per frame over the repeats
//! (render only: scene update, draw, readback; the physics is stepped
//! outside the timed part), and for all but "exact" the pixel difference to
//! it: the mean absolute difference per channel value (0-255), the share of
//! values that differ, and the largest difference.

use crate::env::dmc::{self, DmcOptions, ObsMode, RenderQuality};
use crate::env::Env;
use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use std::time::Instant;

struct Args {
    task: String,
    frames: usize,
    size: usize,
    repeats: usize,
}

fn parse(args: &[String]) -> Result<Args> {
    let mut a = Args {
        task: "cheetah-run".into(),
        frames: 300,
        size: 64,
        repeats: 3,
    };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let mut value = || {
            it.next()
                .with_context(|| format!("bench render: {flag} needs a value"))
        };
        let count = |v: &str, what: &str| -> Result<usize> {
            match v.parse::<usize>() {
                Ok(n) if n >= 1 => Ok(n),
                _ => bail!("bench render: {what} must be a whole number of at least 1, got {v:?}"),
            }
        };
        match flag.as_str() {
            "--task" => a.task = value()?.clone(),
            "--frames" => a.frames = count(value()?, "--frames")?,
            "--size" => a.size = count(value()?, "--size")?,
            "--repeats" => a.repeats = count(value()?, "--repeats")?,
            other => bail!(
                "bench render: unknown argument {other:?} (--task T --frames N --size S --repeats R)"
            ),
        }
    }
    Ok(a)
}

fn make(task: &str, size: usize, render: RenderQuality) -> Result<dmc::DmcEnv> {
    dmc::make(
        task,
        DmcOptions {
            obs: ObsMode::Dict,
            size,
            render,
            ..DmcOptions::default()
        },
    )
}

/// Renders `frames` states of one random-action rollout: the frames and the
/// seconds spent rendering them (the GL context is made before the clock
/// starts, by a first frame that is not counted).
fn rollout(task: &str, a: &Args, render: RenderQuality) -> Result<(Vec<Vec<u8>>, f64)> {
    let mut env = make(task, a.size, render)?;
    let spec = env.action_spec();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    env.reset()?;
    env.render(a.size, a.size, -1)?;
    let mut frames = Vec::with_capacity(a.frames);
    let mut secs = 0.0;
    for _ in 0..a.frames {
        let action: Vec<f64> = spec
            .minimum
            .iter()
            .zip(&spec.maximum)
            .map(|(lo, hi)| rng.random_range(*lo..=*hi))
            .collect();
        if env.step(&action)?.last() {
            env.reset()?;
        }
        let t0 = Instant::now();
        let frame = env.render(a.size, a.size, -1)?;
        secs += t0.elapsed().as_secs_f64();
        frames.push(frame.rgb);
    }
    Ok((frames, secs))
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

pub fn run(args: &[String]) -> Result<()> {
    let a = parse(args)?;
    println!(
        "bench render: {} {}x{}, {} frames x {} repeats (median ms per frame, render only: scene, draw, readback)",
        a.task, a.size, a.size, a.frames, a.repeats
    );
    let mut exact: Option<(Vec<Vec<u8>>, f64)> = None;
    for quality in RenderQuality::ALL {
        let mut times = Vec::new();
        let mut frames = Vec::new();
        for _ in 0..a.repeats {
            let (f, secs) = rollout(&a.task, &a, quality)?;
            times.push(secs * 1000.0 / a.frames as f64);
            frames = f;
        }
        let ms = median(times);
        match &exact {
            None => {
                println!(
                    "  {:<15} {ms:>8.3} ms/frame   dm_control's pixels",
                    quality.name()
                );
                exact = Some((frames, ms));
            }
            Some((reference, exact_ms)) => {
                let d = difference(reference, &frames);
                println!(
                    "  {:<15} {ms:>8.3} ms/frame   {:.2}x faster; against exact: mean |difference| {:.2} of 255, {:.1}% of values differ, largest {}",
                    quality.name(),
                    exact_ms / ms,
                    d.mean,
                    100.0 * d.share,
                    d.largest
                );
            }
        }
    }
    Ok(())
}

/// How two frame sequences differ, value by value.
struct Difference {
    mean: f64,
    share: f64,
    largest: u8,
}

fn difference(a: &[Vec<u8>], b: &[Vec<u8>]) -> Difference {
    let (mut sum, mut differ, mut largest, mut n) = (0u64, 0u64, 0u8, 0u64);
    for (x, y) in a.iter().zip(b) {
        for (p, q) in x.iter().zip(y) {
            let d = p.abs_diff(*q);
            sum += d as u64;
            differ += (d > 0) as u64;
            largest = largest.max(d);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    Difference {
        mean: sum as f64 / n,
        share: differ as f64 / n,
        largest,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_are_checked() {
        let a = parse(&[
            "--task".into(),
            "walker-walk".into(),
            "--frames".into(),
            "5".into(),
        ])
        .unwrap();
        assert_eq!((a.task.as_str(), a.frames, a.size), ("walker-walk", 5, 64));
        assert!(parse(&["--frames".into(), "0".into()]).is_err());
        assert!(parse(&["--bogus".into()]).is_err());
        assert!(parse(&["--size".into()]).is_err());
    }
}

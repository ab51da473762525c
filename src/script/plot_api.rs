//! What scripts draw: PNG figures (learning curves, objective terms, return
//! distributions, the figure scripts' panels) through `crate::plot`,
//! terminal histograms, GIF videos (`crate::run::video`) and text tables.
//!
//! ```rhai
//! plot_learning_curve(run.metrics_path, run.plot_path("eval.png"), "env_steps", "eval_return", task);
//! print(return_histogram(ag.return_dist(wm, starts), 20));
//! plot_figure(`${run_dir()}/fig.png`, #{panels: [#{series: [#{name: "a", x: [0, 1], y: [1, 2]}]}]});
//! ```

use std::path::Path;

use rhai::plugin::*;
use rhai::{Array, Dynamic, Map, INT};
use tch::Kind;

use crate::plot::{self, hist};
use crate::run::{curves, video};
use crate::script::args::{ctx_err, err, ApiResult};
use crate::script::tensor::{flat_values, from_dynamic, torch_error};

/// A tensor or array of numbers as f64s.
fn f64_values(v: &Dynamic, what: &str) -> ApiResult<Vec<f64>> {
    flat_values(&from_dynamic(v)?, what)
}

/// `(mean, std)` of a return distribution map `#{mean, std}`.
fn dist_arg(dist: &Map, what: &str) -> ApiResult<(Vec<f64>, Vec<f64>)> {
    let get = |k: &str| {
        dist.get(k).ok_or_else(|| {
            err(format!(
                "{what}: the distribution map needs `{k}` (as `ag.return_dist` returns)"
            ))
        })
    };
    Ok((
        f64_values(get("mean")?, what)?,
        f64_values(get("std")?, what)?,
    ))
}

/// Frames `[T, H, W, 3]` or `[T, 3, H, W]` (leading dims flattened), uint8
/// or float in the model's `x/255 - 0.5` space, as HWC uint8 bytes.
fn frames_arg(v: &Dynamic, what: &str) -> ApiResult<(Vec<u8>, usize, usize, usize)> {
    let mut t = from_dynamic(v)?
        .f_to_device(tch::Device::Cpu)
        .map_err(torch_error(what))?;
    if t.dim() < 3 {
        return Err(err(format!(
            "{what}: frames must be [T, H, W, 3] or [T, 3, H, W], got {:?}",
            t.size()
        )));
    }
    if t.dim() == 3 {
        t = t.unsqueeze(0);
    }
    while t.dim() > 4 {
        t = t.flatten(0, 1);
    }
    let size = t.size();
    if size[3] != 3 && size[1] == 3 {
        t = t.permute([0, 2, 3, 1]);
    }
    let size = t.size();
    if size[3] != 3 {
        return Err(err(format!(
            "{what}: frames must have 3 colour channels, got {size:?}"
        )));
    }
    if t.is_floating_point() {
        t = ((t.to_kind(Kind::Float) + 0.5) * 255.0)
            .round()
            .clamp(0.0, 255.0)
            .to_kind(Kind::Uint8);
    } else if t.kind() != Kind::Uint8 {
        return Err(err(format!(
            "{what}: frames must be uint8 or float, got {:?}",
            t.kind()
        )));
    }
    let flat = t.contiguous().reshape([-1]);
    let bytes = Vec::<u8>::try_from(&flat).map_err(torch_error(what))?;
    Ok((bytes, size[0] as usize, size[1] as usize, size[2] as usize))
}

#[export_module]
pub mod plot_module {
    use super::*;

    /// A PNG learning curve: `y_key` against `x_key` from the records of `metrics`.
    #[rhai_fn(return_raw)]
    pub fn plot_learning_curve(
        metrics: &str,
        out: &str,
        x_key: &str,
        y_key: &str,
        title: &str,
    ) -> ApiResult<()> {
        let input =
            crate::script::permissions::grant_read("plot_learning_curve", Path::new(metrics))?;
        let output =
            crate::script::permissions::grant_write("plot_learning_curve", Path::new(out))?;
        input.with_read(|metrics| {
            output
                .with_write(|out| curves::plot_learning_curve(metrics, out, x_key, y_key, title))
                .map_err(|e| anyhow::anyhow!(crate::script::args::bare_message(&e)))
        })
    }
    /// A PNG grid of one chart per key of `keys` (every numeric key when empty) against `x_key`.
    #[rhai_fn(return_raw)]
    pub fn plot_terms(metrics: &str, out: &str, x_key: &str, keys: Array) -> ApiResult<()> {
        let keys: Vec<String> = keys.into_iter().map(|k| k.to_string()).collect();
        let input = crate::script::permissions::grant_read("plot_terms", Path::new(metrics))?;
        let output = crate::script::permissions::grant_write("plot_terms", Path::new(out))?;
        input.with_read(|metrics| {
            output
                .with_write(|out| curves::plot_terms(metrics, out, x_key, &keys))
                .map_err(|e| anyhow::anyhow!(crate::script::args::bare_message(&e)))
        })
    }
    /// A PNG snapshot of a return distribution `#{mean, std}` (as `ag.return_dist` gives):
    /// each state's Normal density and their mixture.
    #[rhai_fn(return_raw)]
    pub fn plot_return_dist(out: &str, dist: Map, title: &str) -> ApiResult<()> {
        let (mu, sigma) = dist_arg(&dist, "plot_return_dist")?;
        crate::script::permissions::grant_write("plot_return_dist", Path::new(out))?.with_write(
            |out| plot::draw(out, &hist::return_distribution(&mu, &sigma, title)?).map(drop),
        )
    }
    /// A PNG figure of line panels from plain numbers (the figure scripts use it):
    /// `#{title, columns, panels: [#{title, x_label, y_label, series: [#{name, x: [..], y: [..],
    /// lo: [..], hi: [..], points: false}]}]}`. `lo`/`hi` shade a band (a confidence interval)
    /// and are optional, as are the titles, labels, `columns` (1) and `points` (a scatter).
    #[rhai_fn(return_raw)]
    pub fn plot_figure(out: &str, figure: Map) -> ApiResult<()> {
        let fig: plot::Figure = rhai::serde::from_dynamic(&Dynamic::from_map(figure))
            .map_err(|e| err(format!("plot_figure: {e}")))?;
        crate::script::permissions::grant_write("plot_figure", Path::new(out))?.with_write(|out| {
            fig.require_series()?;
            plot::draw(out, &fig).map(drop)
        })
    }
    /// Writes `text` to the file `path` atomically (e.g. a Markdown or CSV table of results).
    #[rhai_fn(return_raw)]
    pub fn write_text(path: &str, text: &str) -> ApiResult<()> {
        crate::script::permissions::grant_write("write_text", Path::new(path))?
            .with_write(|path| crate::run::write_text(path, text))
    }
    /// A terminal histogram of a return distribution `#{mean, std}`: the density of the
    /// mixture of the states' Normals in `bins` rows.
    #[rhai_fn(return_raw)]
    pub fn return_histogram(dist: Map, bins: INT) -> ApiResult<String> {
        let (mu, sigma) = dist_arg(&dist, "return_histogram")?;
        hist::normal_text(&mu, &sigma, bins.max(0) as usize, 50)
            .map_err(ctx_err("return_histogram"))
    }
    /// A terminal histogram of the numbers in a tensor or array, in `bins` rows.
    #[rhai_fn(return_raw)]
    pub fn histogram(values: Dynamic, bins: INT) -> ApiResult<String> {
        let xs = f64_values(&values, "histogram")?;
        hist::histogram_text(&xs, bins.max(0) as usize, 50).map_err(ctx_err("histogram"))
    }
    /// An animated GIF at `out`: the environment's frames (left) beside the world model's
    /// reconstructions (right). Frames are tensors `[T, H, W, 3]` or `[T, 3, H, W]`,
    /// uint8 or float in the model's `x/255 - 0.5` space (or arrays of such frames).
    #[rhai_fn(return_raw)]
    pub fn write_video(
        out: &str,
        env_frames: Dynamic,
        recon_frames: Dynamic,
        fps: INT,
    ) -> ApiResult<()> {
        let (a, t, h, w) = frames_arg(&env_frames, "write_video")?;
        let (b, t2, h2, w2) = frames_arg(&recon_frames, "write_video")?;
        let scale = if h <= 128 { 4 } else { 1 };
        let granted = crate::script::permissions::grant_write("write_video", Path::new(out))?;
        granted.with_write(|out| {
            video::write_comparison_gif(
                out,
                video::Frames {
                    data: &a,
                    count: t,
                    height: h,
                    width: w,
                },
                video::Frames {
                    data: &b,
                    count: t2,
                    height: h2,
                    width: w2,
                },
                fps.clamp(1, 100) as u32,
                scale,
            )
        })
    }
    /// An animated GIF at `out` of several frame sequences side by side, left to right
    /// (the open-loop video: real | predicted | error). Each element of `panels` is frames
    /// as `write_video` takes them; all must have the same count and size.
    #[rhai_fn(return_raw)]
    pub fn write_video_panels(out: &str, panels: Array, fps: INT) -> ApiResult<()> {
        if panels.is_empty() || panels.len() > 16 {
            return Err(err(format!(
                "write_video_panels: expected 1 to 16 panels, got {}",
                panels.len()
            )));
        }
        let decoded = panels
            .iter()
            .map(|p| frames_arg(p, "write_video_panels"))
            .collect::<ApiResult<Vec<_>>>()?;
        let frames: Vec<video::Frames> = decoded
            .iter()
            .map(|(data, count, height, width)| video::Frames {
                data,
                count: *count,
                height: *height,
                width: *width,
            })
            .collect();
        // Enlarged up to 4x, the longer side at most 512 pixels (a GIF of
        // four stacked 64x64 windows is drawn at 2x).
        let longest = frames[0].height.max(frames[0].width).max(1);
        let scale = (512 / longest).clamp(1, 4) as u32;
        let granted =
            crate::script::permissions::grant_write("write_video_panels", Path::new(out))?;
        granted.with_write(|out| {
            video::write_panels_gif(out, &frames, fps.clamp(1, 100) as u32, scale)
        })
    }
}

/// Registers the plots, histograms, videos and `write_text`.
pub fn register(engine: &mut rhai::Engine) {
    engine.register_global_module(rhai::exported_module!(plot_module).into());
}

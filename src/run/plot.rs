//! PNG figures of a run (plotters, bitmap backend): the learning curve, the
//! objective terms over time, and snapshots of the return distribution.
//!
//! Text is drawn with the system's sans-serif font through fontconfig
//! (Debian: `fonts-dejavu-core`).

use std::path::Path;

use anyhow::{anyhow, ensure, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::{Map, Value};

use super::hist::{mixture_density, mixture_span};
use super::read_metrics;

pub(crate) const SIZE: (u32, u32) = (900, 600);
pub(crate) const FONT: &str = "sans-serif";

pub(crate) fn plot_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("drawing {}: {e}", path.display())
}

/// `(min, max)` padded by 5% (and widened when flat).
pub(crate) fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        lo -= 0.5;
        hi += 0.5;
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// A short axis label: `15k` for 15000, `0.25` for 0.25.
pub(crate) fn tick(v: f64) -> String {
    // No "-0" for a tiny negative at the origin.
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    // Trailing zeros go before the suffix: `10k`, not `10.00k`.
    let short = |s: String| s.trim_end_matches('0').trim_end_matches('.').to_string();
    if v.abs() >= 1e6 {
        format!("{}M", short(format!("{:.3}", v / 1e6)))
    } else if v.abs() >= 1e4 {
        format!("{}k", short(format!("{:.2}", v / 1e3)))
    } else {
        short(format!("{v:.3}"))
    }
}

/// `(x, y)` for every record holding both keys as finite numbers.
pub fn series(records: &[Map<String, Value>], x_key: &str, y_key: &str) -> Vec<(f64, f64)> {
    records
        .iter()
        .filter_map(|r| Some((r.get(x_key)?.as_f64()?, r.get(y_key)?.as_f64()?)))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
}

fn line_chart(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    points: &[(f64, f64)],
    caption_size: u32,
) -> Result<()> {
    let (x0, x1) = padded_range(points.iter().map(|p| p.0));
    let (y0, y1) = padded_range(points.iter().map(|p| p.1));
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, caption_size))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(plot_err(path))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(plot_err(path))?;
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            BLUE.stroke_width(2),
        ))
        .map_err(plot_err(path))?;
    if points.len() <= 200 {
        chart
            .draw_series(points.iter().map(|&p| Circle::new(p, 3, BLUE.filled())))
            .map_err(plot_err(path))?;
    }
    Ok(())
}

/// The learning curve: `y_key` (e.g. `eval_return`) against `x_key` (e.g.
/// `env_steps`) from the records of `metrics.jsonl`, written to `out`.
pub fn plot_learning_curve(
    metrics: &Path,
    out: &Path,
    x_key: &str,
    y_key: &str,
    title: &str,
) -> Result<()> {
    check_out(out)?;
    let records = read_metrics(metrics)?;
    let points = series(&records, x_key, y_key);
    ensure!(
        !points.is_empty(),
        "{} has no records with both {x_key:?} and {y_key:?}",
        metrics.display()
    );
    let root = BitMapBackend::new(out, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err(out))?;
    line_chart(&root, out, title, x_key, y_key, &points, 24)?;
    root.present().map_err(plot_err(out))?;
    Ok(())
}

/// Keys of numeric values in the records, in first-seen order, minus `x_key`.
pub fn numeric_keys(records: &[Map<String, Value>], x_key: &str) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for r in records {
        for (k, v) in r {
            if k != x_key && v.is_number() && !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    keys
}

/// The objective terms over time: one small chart per key of `keys` (every
/// numeric key when empty) against `x_key`, in a grid, written to `out`.
pub fn plot_terms(metrics: &Path, out: &Path, x_key: &str, keys: &[String]) -> Result<()> {
    check_out(out)?;
    let records = read_metrics(metrics)?;
    let keys = if keys.is_empty() {
        numeric_keys(&records, x_key)
    } else {
        keys.to_vec()
    };
    let panels: Vec<(String, Vec<(f64, f64)>)> = keys
        .iter()
        .map(|k| (k.clone(), series(&records, x_key, k)))
        .filter(|(_, pts)| !pts.is_empty())
        .collect();
    ensure!(
        !panels.is_empty(),
        "{} has no records with {x_key:?} and any of {keys:?}",
        metrics.display()
    );
    let cols = (panels.len() as f64).sqrt().ceil() as usize;
    let rows = panels.len().div_ceil(cols);
    let size = (360 * cols as u32, 260 * rows as u32);
    let root = BitMapBackend::new(out, size).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err(out))?;
    let areas = root.split_evenly((rows, cols));
    for ((key, points), area) in panels.iter().zip(areas.iter()) {
        line_chart(area, out, key, x_key, "", points, 16)?;
    }
    root.present().map_err(plot_err(out))?;
    Ok(())
}

/// A snapshot of the return distribution: the density of each state's
/// `N(mu_i, sigma_i^2)` (thin) and of their mixture (thick), to `out`.
pub fn plot_return_dist(out: &Path, mu: &[f64], sigma: &[f64], title: &str) -> Result<()> {
    check_out(out)?;
    let (lo, hi) = mixture_span(mu, sigma)?;
    let xs: Vec<f64> = (0..=400)
        .map(|i| lo + (hi - lo) * i as f64 / 400.0)
        .collect();
    let curves: Vec<Vec<(f64, f64)>> = mu
        .iter()
        .zip(sigma)
        .map(|(&m, &s)| {
            xs.iter()
                .map(|&x| (x, mixture_density(&[m], &[s], x)))
                .collect()
        })
        .collect();
    let mixture: Vec<(f64, f64)> = xs
        .iter()
        .map(|&x| (x, mixture_density(mu, sigma, x)))
        .collect();
    let top = curves
        .iter()
        .flatten()
        .chain(&mixture)
        .map(|p| p.1)
        .fold(0.0, f64::max);
    let root = BitMapBackend::new(out, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err(out))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 24))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(lo..hi, 0.0..top * 1.05)
        .map_err(plot_err(out))?;
    chart
        .configure_mesh()
        .x_desc("return U")
        .y_desc("density p(U | x, a)")
        .draw()
        .map_err(plot_err(out))?;
    let shown = curves.len().min(64);
    for (i, curve) in curves.iter().take(shown).enumerate() {
        let colour = Palette99::pick(i).mix(0.6);
        chart
            .draw_series(LineSeries::new(
                curve.iter().copied(),
                colour.stroke_width(1),
            ))
            .map_err(plot_err(out))?;
    }
    chart
        .draw_series(LineSeries::new(
            mixture.iter().copied(),
            BLACK.stroke_width(3),
        ))
        .map_err(plot_err(out))?
        .label(format!("mixture of {} state(s)", mu.len()))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err(out))?;
    root.present().map_err(plot_err(out))?;
    Ok(())
}

/// Checks that a PNG path's folder exists, for a clear error before drawing.
pub(crate) fn check_out(out: &Path) -> Result<()> {
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    ensure!(
        parent.is_dir(),
        "cannot write {}: folder {} does not exist",
        out.display(),
        parent.display()
    );
    Ok(())
}

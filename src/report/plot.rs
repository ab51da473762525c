//! Learning curves across seeds as PNG (plotters, in the style of the run
//! plots): per task, one curve per method, the mean over seeds at each eval
//! step with its 95% bootstrap CI as a band.

use super::stats;
use super::RunData;
use crate::run::plot::{check_out, padded_range, plot_err, tick, FONT, SIZE};
use anyhow::{ensure, Result};
use plotters::prelude::*;
use std::path::Path;

/// One method's curve: `(env_steps, mean, ci_lo, ci_hi, seeds)` per eval step.
#[derive(Debug, Clone)]
pub struct MethodCurve {
    pub method: String,
    pub points: Vec<(f64, f64, f64, f64, usize)>,
}

/// Every method's curve on one task.
#[derive(Debug, Clone)]
pub struct TaskCurves {
    pub task: String,
    pub curves: Vec<MethodCurve>,
}

/// The curves of `task`: at each eval step any of a method's runs reached,
/// the mean over the runs that have it, with a bootstrap CI.
pub fn task_curves(
    runs: &[RunData],
    task: &str,
    methods: &[String],
    resamples: usize,
    seed: u64,
) -> Result<TaskCurves> {
    let mut curves = Vec::new();
    for (m, method) in methods.iter().enumerate() {
        let mine: Vec<&RunData> = runs
            .iter()
            .filter(|r| r.task == task && &r.method == method)
            .collect();
        let mut steps: Vec<u64> = mine
            .iter()
            .flat_map(|r| r.curve.iter().map(|p| p.0))
            .collect();
        steps.sort_unstable();
        steps.dedup();
        let mut points = Vec::new();
        for (k, &step) in steps.iter().enumerate() {
            let values: Vec<f64> = mine
                .iter()
                .filter_map(|r| r.curve.iter().find(|p| p.0 == step).map(|p| p.1))
                .collect();
            let s = seed
                .wrapping_mul(1_000_003)
                .wrapping_add((m as u64) << 32)
                .wrapping_add(k as u64);
            let e = stats::bootstrap(&values, stats::mean, resamples, s)?;
            points.push((step as f64, e.value, e.ci.lo, e.ci.hi, values.len()));
        }
        if !points.is_empty() {
            curves.push(MethodCurve {
                method: method.clone(),
                points,
            });
        }
    }
    Ok(TaskCurves {
        task: task.to_string(),
        curves,
    })
}

/// Draws `panels` (one per task, in a grid) to the PNG `out`.
pub fn plot_curves(out: &Path, panels: &[TaskCurves], metric: &str) -> Result<()> {
    check_out(out)?;
    ensure!(!panels.is_empty(), "no tasks to plot");
    let cols = (panels.len() as f64).sqrt().ceil() as usize;
    let rows = panels.len().div_ceil(cols);
    let size = if panels.len() == 1 {
        SIZE
    } else {
        (460 * cols as u32, 340 * rows as u32)
    };
    let caption = if panels.len() == 1 { 24 } else { 18 };
    let root = BitMapBackend::new(out, size).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err(out))?;
    let areas = root.split_evenly((rows, cols));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let all = || panel.curves.iter().flat_map(|c| c.points.iter());
        let (x0, x1) = padded_range(all().map(|p| p.0));
        let (y0, y1) = padded_range(all().flat_map(|p| [p.2, p.3, p.1]));
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.task, (FONT, caption))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err(out))?;
        chart
            .configure_mesh()
            .x_desc("env steps")
            .y_desc(metric)
            .x_labels(6)
            .y_labels(6)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .draw()
            .map_err(plot_err(out))?;
        for (i, curve) in panel.curves.iter().enumerate() {
            let colour = Palette99::pick(i);
            let mut band: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.0, p.3)).collect();
            band.extend(curve.points.iter().rev().map(|p| (p.0, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    colour.mix(0.2).filled(),
                )))
                .map_err(plot_err(out))?;
            let seeds = curve.points.iter().map(|p| p.4).max().unwrap_or(0);
            chart
                .draw_series(LineSeries::new(
                    curve.points.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(plot_err(out))?
                .label(format!("{} (n={seeds})", curve.method))
                .legend(move |(x, y)| {
                    PathElement::new(
                        vec![(x, y), (x + 20, y)],
                        Palette99::pick(i).stroke_width(2),
                    )
                });
            chart
                .draw_series(
                    curve
                        .points
                        .iter()
                        .map(|p| Circle::new((p.0, p.1), 3, colour.filled())),
                )
                .map_err(plot_err(out))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(plot_err(out))?;
    }
    root.present().map_err(plot_err(out))?;
    Ok(())
}

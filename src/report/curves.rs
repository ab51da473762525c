//! Learning curves across seeds: per task, one curve per method, the mean
//! over seeds at each eval step with its 95% bootstrap CI as a band, drawn
//! by [`crate::plot`].

use super::stats;
use super::RunData;
use crate::plot::{self, style::SIZE, Figure, Legend, Panel, Series, Stroke};
use anyhow::{ensure, Result};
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
    ensure!(!panels.is_empty(), "no tasks to plot");
    let charts: Vec<Panel> = panels
        .iter()
        .map(|panel| {
            let series = panel
                .curves
                .iter()
                .map(|curve| {
                    let seeds = curve.points.iter().map(|p| p.4).max().unwrap_or(0);
                    let column = |f: fn(&(f64, f64, f64, f64, usize)) -> f64| {
                        curve.points.iter().map(f).collect::<Vec<f64>>()
                    };
                    Series {
                        lo: column(|p| p.2),
                        hi: column(|p| p.3),
                        stroke: Stroke {
                            markers: true,
                            ..Stroke::default()
                        },
                        ..Series::new(
                            format!("{} (n={seeds})", curve.method),
                            column(|p| p.0),
                            column(|p| p.1),
                        )
                    }
                })
                .collect();
            Panel {
                legend: Legend::LowerRight,
                ..Panel::new(panel.task.as_str(), "env steps", metric, series)
            }
        })
        .collect();
    let (columns, _) = Figure::square(charts.len());
    let size = if charts.len() == 1 { SIZE } else { (460, 340) };
    plot::draw(out, &Figure::grid("", charts, columns, size))?;
    Ok(())
}

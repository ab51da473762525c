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

/// Draws `panels` (one per task, in a grid) to the PNG `out`; `methods`
/// (the report's order) gives each method one colour in every panel and
/// every file, whichever methods a task has.
pub fn plot_curves(
    out: &Path,
    panels: &[TaskCurves],
    metric: &str,
    methods: &[String],
) -> Result<()> {
    ensure!(!panels.is_empty(), "no tasks to plot");
    plot::draw(out, &curves_figure(panels, metric, methods))?;
    Ok(())
}

/// The figure [`plot_curves`] draws.
pub fn curves_figure(panels: &[TaskCurves], metric: &str, methods: &[String]) -> Figure {
    let colour = |method: &str| {
        let place = methods.iter().position(|m| m == method);
        place.map(crate::plot::style::colour)
    };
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
                            colour: colour(&curve.method),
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
    Figure::grid("", charts, columns, size)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(method: &str) -> MethodCurve {
        MethodCurve {
            method: method.into(),
            points: vec![(1000.0, 1.0, 0.5, 1.5, 2)],
        }
    }

    /// A method keeps its colour in a panel where another method is missing
    /// (the palette used to follow the series' place in each panel).
    #[test]
    fn a_method_has_one_colour_in_every_panel() {
        let methods: Vec<String> = ["a", "b"].map(String::from).to_vec();
        let panels = [
            TaskCurves {
                task: "t1".into(),
                curves: vec![curve("a"), curve("b")],
            },
            TaskCurves {
                task: "t2".into(),
                curves: vec![curve("b")],
            },
        ];
        let figure = curves_figure(&panels, "eval_return", &methods);
        let colour =
            |panel: usize, series: usize| figure.panels[panel].series[series].stroke.colour;
        assert_eq!(colour(0, 1), Some(crate::plot::style::colour(1)));
        assert_eq!(colour(1, 0), colour(0, 1));
        assert_ne!(colour(0, 0), colour(0, 1));
    }
}

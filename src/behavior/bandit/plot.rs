//! The PNG of Fig. 3: average adjusted regret per step, proportion of the
//! optimal action, and one arm-visitation panel per method.
//!
//! Text (titles, ticks, legends) is rendered with a system sans-serif font
//! through font-kit (the Debian package `fonts-dejavu-core` provides one).
//! Where no font can be loaded the figure is drawn again without any text,
//! and [`plot`] says so in its return value instead of failing.

use std::path::Path;

use anyhow::{anyhow, ensure, Result};
use plotters::prelude::*;

use super::experiment::ExperimentResult;

/// The curves of one method, as the plot needs them.
#[derive(Debug, Clone)]
pub struct CurveSet {
    /// Legend label, e.g. `"drive"`.
    pub label: String,
    /// `rho(t) / t` per step (eq. 28).
    pub average_regret: Vec<f64>,
    /// Fraction of seeds on the optimal arm per step.
    pub optimal_action: Vec<f64>,
    /// `visitation[a][t]`: cumulative fraction of pulls on arm a.
    pub visitation: Vec<Vec<f64>>,
}

impl From<&ExperimentResult> for CurveSet {
    fn from(r: &ExperimentResult) -> Self {
        CurveSet {
            label: r.method.name().to_string(),
            average_regret: r.average_regret.clone(),
            optimal_action: r.optimal_action.clone(),
            visitation: r.visitation.clone(),
        }
    }
}

/// How the figure came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rendering {
    WithText,
    /// No font could be loaded: curves and frames only.
    WithoutText,
}

const METHOD_COLORS: [RGBColor; 4] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];
const ARM_COLORS: [RGBColor; 6] = [
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
];

/// Writes the figure to `path` (PNG, 1400 x 900).
pub fn plot(curves: &[CurveSet], path: &Path) -> Result<Rendering> {
    ensure!(!curves.is_empty(), "bandit plot: no results to plot");
    for c in curves {
        let steps = c.average_regret.len();
        ensure!(
            steps >= 2,
            "bandit plot: {:?} has {steps} steps, need at least 2",
            c.label
        );
        ensure!(
            c.optimal_action.len() == steps && c.visitation.iter().all(|v| v.len() == steps),
            "bandit plot: the curves of {:?} differ in length",
            c.label
        );
    }
    match draw(curves, path, true) {
        Ok(()) => Ok(Rendering::WithText),
        Err(with_text) => {
            draw(curves, path, false).map_err(|e| {
                anyhow!(
                    "bandit plot: writing {}: {e} (with text it failed too: {with_text})",
                    path.display()
                )
            })?;
            tracing::warn!(
                "bandit plot: no usable font ({with_text}); wrote {} without text",
                path.display()
            );
            Ok(Rendering::WithoutText)
        }
    }
}

fn draw(curves: &[CurveSet], path: &Path, text: bool) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let root = BitMapBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (top, bottom) = root.split_vertically(450);
    let top_panels = top.split_evenly((1, 2));
    let bottom_panels = bottom.split_evenly((1, curves.len()));

    let regret_max = curves
        .iter()
        .flat_map(|c| c.average_regret.iter().cloned())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.05;
    let regret: Vec<Line> = curves
        .iter()
        .enumerate()
        .map(|(i, c)| Line::new(&c.label, &c.average_regret, METHOD_COLORS[i % 4], 2))
        .collect();
    panel(
        &top_panels[0],
        "Average adjusted regret per step (eq. 28)",
        regret_max,
        &regret,
        text,
    )?;
    let optimal: Vec<Line> = curves
        .iter()
        .enumerate()
        .map(|(i, c)| Line::new(&c.label, &c.optimal_action, METHOD_COLORS[i % 4], 1))
        .collect();
    panel(
        &top_panels[1],
        "Proportion of optimal action (arm 4)",
        1.0,
        &optimal,
        text,
    )?;
    for (c, area) in curves.iter().zip(&bottom_panels) {
        let lines: Vec<Line> = c
            .visitation
            .iter()
            .enumerate()
            // Arms 4 and 5 (same untruncated mean) are the story of Fig. 3.
            .map(|(a, v)| {
                Line::new(
                    &format!("arm {}", a + 1),
                    v,
                    ARM_COLORS[a % 6],
                    if a == 3 || a == 4 { 3 } else { 1 },
                )
            })
            .collect();
        panel(
            area,
            &format!("Action visitation rate ({})", c.label),
            1.0,
            &lines,
            text,
        )?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

struct Line<'a> {
    label: String,
    ys: &'a [f64],
    color: RGBColor,
    width: u32,
}

impl<'a> Line<'a> {
    fn new(label: &str, ys: &'a [f64], color: RGBColor, width: u32) -> Self {
        Line {
            label: label.to_string(),
            ys,
            color,
            width,
        }
    }
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_max: f64,
    lines: &[Line],
    text: bool,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let steps = lines.iter().map(|l| l.ys.len()).max().unwrap_or(2);
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if text {
        builder
            .caption(title, ("sans-serif", 20))
            .x_label_area_size(35)
            .y_label_area_size(50);
    }
    let mut chart = builder
        .build_cartesian_2d(1f64..steps as f64, 0f64..y_max)
        .map_err(|e| err(&e))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("step")
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| err(&e))?;
    } else {
        chart.plotting_area().fill(&WHITE).map_err(|e| err(&e))?;
        let frame = Rectangle::new([(1.0, 0.0), (steps as f64, y_max)], BLACK.stroke_width(1));
        chart
            .draw_series(std::iter::once(frame))
            .map_err(|e| err(&e))?;
    }
    for line in lines {
        let style = line.color.stroke_width(line.width);
        let points = line
            .ys
            .iter()
            .enumerate()
            .map(|(t, &y)| ((t + 1) as f64, y));
        let series = chart
            .draw_series(LineSeries::new(points, style))
            .map_err(|e| err(&e))?;
        if text {
            let color = line.color;
            series.label(line.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

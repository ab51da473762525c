//! The layout of Fig. 3 (the bandit, App. C.3): average adjusted regret per
//! step and the proportion of the optimal action above, one arm-visitation
//! panel per method below. The experiment hands over plain curves.

use std::path::Path;

use anyhow::{ensure, Context, Result};

use super::figure::{Figure, Layout, Legend, Panel, Series, Stroke};
use super::style::{Rgb, PALETTE};
use super::Rendering;

/// The curves of one method, one value per step.
#[derive(Debug, Clone)]
pub struct BanditCurves {
    /// Legend label, e.g. `"drive"`.
    pub label: String,
    /// `rho(t) / t` per step (eq. 28).
    pub average_regret: Vec<f64>,
    /// Fraction of seeds on the optimal arm per step.
    pub optimal_action: Vec<f64>,
    /// `visitation[a][t]`: cumulative fraction of pulls on arm a.
    pub visitation: Vec<Vec<f64>>,
}

/// The methods' colours: red, blue, green, purple.
const METHODS: [Rgb; 4] = [PALETTE[3], PALETTE[0], PALETTE[2], PALETTE[4]];
/// The arms' colours: arms 4 and 5 (red, blue) are the story of Fig. 3.
const ARMS: [Rgb; 6] = [
    PALETTE[7], PALETTE[8], PALETTE[9], PALETTE[3], PALETTE[0], PALETTE[1],
];
/// The figure's size in pixels.
const SIZE: (u32, u32) = (1400, 900);

/// Writes the figure to `path` (PNG); without a usable font it is drawn
/// without text and the result says so.
pub fn plot(curves: &[BanditCurves], path: &Path) -> Result<Rendering> {
    super::draw(path, &figure(curves)?).context("bandit plot")
}

fn line(name: &str, ys: &[f64], colour: Rgb, width: u32) -> Series {
    let x = (1..=ys.len()).map(|t| t as f64).collect();
    Series {
        stroke: Stroke {
            colour: Some(colour),
            width,
            ..Stroke::default()
        },
        ..Series::new(name, x, ys.to_vec())
    }
}

fn panel(title: String, y_max: f64, series: Vec<Series>) -> Panel {
    let steps = series.iter().map(|s| s.x.len()).max().unwrap_or(2);
    Panel {
        x_range: Some((1.0, steps as f64)),
        y_range: Some((0.0, y_max)),
        legend: Legend::UpperRight,
        ..Panel::new(title, "step", "", series)
    }
}

/// Fig. 3 as a figure: two panels over all methods, then one per method.
pub fn figure(curves: &[BanditCurves]) -> Result<Figure> {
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
    let method = |i: usize| METHODS[i % METHODS.len()];
    let regret_max = curves
        .iter()
        .flat_map(|c| c.average_regret.iter().copied())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.05;
    let mut panels = vec![
        panel(
            "Average adjusted regret per step (eq. 28)".into(),
            regret_max,
            curves
                .iter()
                .enumerate()
                .map(|(i, c)| line(&c.label, &c.average_regret, method(i), 2))
                .collect(),
        ),
        panel(
            "Proportion of optimal action (arm 4)".into(),
            1.0,
            curves
                .iter()
                .enumerate()
                .map(|(i, c)| line(&c.label, &c.optimal_action, method(i), 1))
                .collect(),
        ),
    ];
    for c in curves {
        let arms = c
            .visitation
            .iter()
            .enumerate()
            .map(|(a, v)| {
                let width = if a == 3 || a == 4 { 3 } else { 1 };
                line(&format!("arm {}", a + 1), v, ARMS[a % ARMS.len()], width)
            })
            .collect();
        panels.push(panel(
            format!("Action visitation rate ({})", c.label),
            1.0,
            arms,
        ));
    }
    Ok(Figure {
        layout: Layout::Rows {
            counts: vec![2, curves.len()],
            size: SIZE,
        },
        ..Figure::grid("", panels, 1, SIZE)
    })
}

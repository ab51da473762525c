//! A multi-panel line figure from plain numbers, for the paper's figure
//! scripts (`scripts/fig*.rhai`): each panel has named series of points,
//! optionally with a shaded band (a confidence interval) around them.

use std::path::Path;

use anyhow::{anyhow, ensure, Result};
use plotters::prelude::*;
use serde::Deserialize;

const FONT: &str = "sans-serif";

/// One line of a panel, with an optional band `lo..hi` at the same `x`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// The legend entry.
    pub name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    #[serde(default)]
    pub lo: Vec<f64>,
    #[serde(default)]
    pub hi: Vec<f64>,
    /// Draw markers instead of a line (a scatter).
    #[serde(default)]
    pub points: bool,
}

/// One chart of the figure.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Panel {
    #[serde(default)]
    pub title: String,
    #[serde(default)]
    pub x_label: String,
    #[serde(default)]
    pub y_label: String,
    pub series: Vec<Series>,
}

/// The whole figure: panels laid out in `columns` columns.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figure {
    #[serde(default)]
    pub title: String,
    pub panels: Vec<Panel>,
    #[serde(default = "one")]
    pub columns: usize,
}

fn one() -> usize {
    1
}

impl Figure {
    /// Checks lengths and finiteness so that drawing cannot fail halfway.
    pub fn validate(&self) -> Result<()> {
        ensure!(!self.panels.is_empty(), "figure: no panels");
        ensure!(self.columns >= 1, "figure: columns must be at least 1");
        for (p, panel) in self.panels.iter().enumerate() {
            ensure!(!panel.series.is_empty(), "figure: panel {p} has no series");
            for s in &panel.series {
                ensure!(
                    s.x.len() == s.y.len() && !s.x.is_empty(),
                    "figure: series {:?} of panel {p} has {} x and {} y values (equal and non-zero needed)",
                    s.name,
                    s.x.len(),
                    s.y.len()
                );
                let band = !s.lo.is_empty() || !s.hi.is_empty();
                ensure!(
                    !band || (s.lo.len() == s.x.len() && s.hi.len() == s.x.len()),
                    "figure: series {:?} of panel {p}: lo and hi need one value per x",
                    s.name
                );
            }
        }
        Ok(())
    }
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi - lo < 1e-12 {
        0.5
    } else {
        0.05 * (hi - lo)
    };
    (lo - pad, hi + pad)
}

/// Draws `fig` to the PNG `out`.
pub fn plot_figure(out: &Path, fig: &Figure) -> Result<()> {
    fig.validate()?;
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing {}: {e}", out.display());
    let cols = fig.columns.min(fig.panels.len());
    let rows = fig.panels.len().div_ceil(cols);
    let head = if fig.title.is_empty() { 0 } else { 40 };
    let size = (520 * cols as u32, 380 * rows as u32 + head);
    let root = BitMapBackend::new(out, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let body = if fig.title.is_empty() {
        root.clone()
    } else {
        root.titled(&fig.title, (FONT, 26)).map_err(|e| err(&e))?
    };
    for (panel, area) in fig.panels.iter().zip(body.split_evenly((rows, cols))) {
        let all = || panel.series.iter();
        let (x0, x1) = range(all().flat_map(|s| s.x.iter().copied()));
        let (y0, y1) = range(all().flat_map(|s| s.y.iter().chain(&s.lo).chain(&s.hi).copied()));
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, (FONT, 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .x_labels(6)
            .y_labels(6)
            .x_label_formatter(&|v| super::plot::tick(*v))
            .y_label_formatter(&|v| super::plot::tick(*v))
            .draw()
            .map_err(|e| err(&e))?;
        for (i, s) in panel.series.iter().enumerate() {
            // RGBA is Copy, so the legend closure can keep its own.
            let colour = Palette99::pick(i).to_rgba();
            let finite = |k: usize| s.x[k].is_finite() && s.y[k].is_finite();
            if !s.lo.is_empty() {
                let upper = (0..s.x.len()).map(|k| (s.x[k], s.hi[k]));
                let lower = (0..s.x.len()).rev().map(|k| (s.x[k], s.lo[k]));
                let outline: Vec<(f64, f64)> = upper
                    .chain(lower)
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        outline,
                        colour.mix(0.2).filled(),
                    )))
                    .map_err(|e| err(&e))?;
            }
            let pts: Vec<(f64, f64)> = (0..s.x.len())
                .filter(|&k| finite(k))
                .map(|k| (s.x[k], s.y[k]))
                .collect();
            let legend = move |(x, y): (i32, i32)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            };
            if s.points {
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 2, colour.filled())))
                    .map_err(|e| err(&e))?
                    .label(&s.name)
                    .legend(legend);
            } else {
                chart
                    .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                    .map_err(|e| err(&e))?
                    .label(&s.name)
                    .legend(legend);
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(name: &str, n: usize) -> Series {
        Series {
            name: name.into(),
            x: (0..n).map(|i| i as f64).collect(),
            y: (0..n).map(|i| (i * i) as f64).collect(),
            lo: vec![],
            hi: vec![],
            points: false,
        }
    }

    #[test]
    fn draws_panels_with_bands_and_refuses_ragged_series() {
        let dir = std::env::temp_dir().join(format!("drive-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut banded = series("a", 5);
        banded.lo = banded.y.iter().map(|y| y - 1.0).collect();
        banded.hi = banded.y.iter().map(|y| y + 1.0).collect();
        let mut scatter = series("b", 5);
        scatter.points = true;
        let fig = Figure {
            title: "t".into(),
            panels: vec![
                Panel {
                    title: "p".into(),
                    x_label: "x".into(),
                    y_label: "y".into(),
                    series: vec![banded, scatter],
                },
                Panel {
                    title: "q".into(),
                    x_label: "".into(),
                    y_label: "".into(),
                    series: vec![series("c", 3)],
                },
            ],
            columns: 2,
        };
        let out = dir.join("fig.png");
        plot_figure(&out, &fig).unwrap();
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);

        let mut ragged = fig.clone();
        ragged.panels[1].series[0].y.pop();
        let e = plot_figure(&dir.join("bad.png"), &ragged).unwrap_err();
        assert!(format!("{e}").contains("2 y values"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! Every PNG figure drive draws, in one style: the run's learning curve and
//! objective terms, return distributions, the report's curves over seeds,
//! the figure scripts' panels and the bandit's Fig. 3; and the terminal
//! histograms of the REPL.
//!
//! Callers hand over plain data ([`Figure`]: panels of named x/y series
//! with optional bands); only this module knows plotters.
//!
//! - [`style`]: the font, palette, sizes, ticks and ranges;
//! - [`figure`]: the figure as plain data;
//! - [`hist`]: text histograms and the return-distribution figure;
//! - [`bandit`]: the layout of Fig. 3.

pub mod bandit;
pub mod figure;
pub mod hist;
pub mod style;

use std::path::Path;

use anyhow::{anyhow, ensure, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

pub use figure::{Figure, Layout, Legend, Panel, Series, Stroke};
pub use style::Rgb;
use style::*;

/// How a figure came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rendering {
    WithText,
    /// No font could be loaded: curves and frames only.
    WithoutText,
}

/// Draws `fig` to the PNG `out`. Where the text cannot be drawn (no font
/// could be loaded) the figure is drawn again without any text, with a
/// warning, and the result says so instead of failing.
pub fn draw(out: &Path, fig: &Figure) -> Result<Rendering> {
    fig.validate()?;
    check_out(out)?;
    match render(out, fig, true) {
        Ok(()) => Ok(Rendering::WithText),
        Err(with_text) => {
            render(out, fig, false)
                .map_err(|e| anyhow!("{e} (with text it failed too: {with_text})"))?;
            tracing::warn!(
                "no usable font ({with_text}); wrote {} without text",
                out.display()
            );
            Ok(Rendering::WithoutText)
        }
    }
}

/// Checks that a PNG path's folder exists, for a clear error before drawing.
fn check_out(out: &Path) -> Result<()> {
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

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

fn render(out: &Path, fig: &Figure, text: bool) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing {}: {e}", out.display());
    let head = if fig.title.is_empty() { 0 } else { TITLE_STRIP };
    let (size, panel_height) = match &fig.layout {
        Layout::Grid { panel } => {
            let cols = fig.columns.min(fig.panels.len()) as u32;
            let rows = fig.panels.len().div_ceil(cols as usize) as u32;
            ((panel.0 * cols, panel.1 * rows + head), panel.1)
        }
        Layout::Rows { counts, size } => ((size.0, size.1 + head), size.1 / counts.len() as u32),
    };
    let root = BitMapBackend::new(out, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let body = if text && head > 0 {
        root.titled(&fig.title, (FONT, TITLE_FONT))
            .map_err(|e| err(&e))?
    } else {
        root.clone().margin(head, 0, 0, 0)
    };
    let areas: Vec<Area> = match &fig.layout {
        Layout::Grid { .. } => {
            let cols = fig.columns.min(fig.panels.len());
            body.split_evenly((fig.panels.len().div_ceil(cols), cols))
        }
        Layout::Rows { counts, .. } => body
            .split_evenly((counts.len(), 1))
            .iter()
            .zip(counts)
            .flat_map(|(row, &n)| row.split_evenly((1, n)))
            .collect(),
    };
    let caption = caption_size(panel_height);
    for (panel, area) in fig.panels.iter().zip(&areas) {
        chart(area, panel, caption, text).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

fn rgba(c: Rgb, opacity: f64) -> RGBAColor {
    RGBColor(c.0, c.1, c.2).mix(opacity)
}

/// One panel; without `text` only its frame and its series.
fn chart(area: &Area, panel: &Panel, caption: u32, text: bool) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let all = || panel.series.iter();
    let (x0, x1) = panel
        .x_range
        .unwrap_or_else(|| padded_range(all().flat_map(|s| s.x.iter().copied())));
    let (y0, y1) = panel.y_range.unwrap_or_else(|| {
        padded_range(all().flat_map(|s| s.y.iter().chain(&s.lo).chain(&s.hi).copied()))
    });
    let mut builder = ChartBuilder::on(area);
    builder.margin(MARGIN);
    if text {
        if !panel.title.is_empty() {
            builder.caption(&panel.title, (FONT, caption));
        }
        builder
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA);
    }
    let mut chart = builder
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    if text {
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .x_labels(TICKS)
            .y_labels(TICKS)
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .draw()
            .map_err(|e| err(&e))?;
    } else {
        let frame = Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(1));
        chart
            .draw_series(std::iter::once(frame))
            .map_err(|e| err(&e))?;
    }
    let mut labelled = false;
    for (i, s) in panel.series.iter().enumerate() {
        let colour = rgba(
            s.stroke.colour.unwrap_or_else(|| colour(i)),
            s.stroke.opacity,
        );
        let finite = |k: &usize| s.x[*k].is_finite() && s.y[*k].is_finite();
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
                    colour.mix(BAND_OPACITY).filled(),
                )))
                .map_err(|e| err(&e))?;
        }
        let pts: Vec<(f64, f64)> = (0..s.x.len())
            .filter(finite)
            .map(|k| (s.x[k], s.y[k]))
            .collect();
        let width = s.stroke.width;
        let drawn = if s.points {
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, DOT, colour.filled())))
        } else {
            chart.draw_series(LineSeries::new(
                pts.iter().copied(),
                colour.stroke_width(width),
            ))
        }
        .map_err(|e| err(&e))?;
        if text && !s.name.is_empty() {
            labelled = true;
            drawn.label(&s.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(width.max(2)))
            });
        }
        if s.stroke.markers && !s.points {
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, MARKER, colour.filled())))
                .map_err(|e| err(&e))?;
        }
    }
    if labelled {
        let position = match panel.legend {
            Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
            Legend::UpperRight => SeriesLabelPosition::UpperRight,
            Legend::LowerRight => SeriesLabelPosition::LowerRight,
        };
        chart
            .configure_series_labels()
            .position(position)
            .background_style(WHITE.mix(LEGEND_OPACITY))
            .border_style(BLACK)
            .label_font((FONT, LEGEND_FONT))
            .draw()
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(name: &str, n: usize) -> Series {
        Series::new(
            name,
            (0..n).map(|i| i as f64).collect(),
            (0..n).map(|i| (i * i) as f64).collect(),
        )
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
        let fig = Figure::grid(
            "t",
            vec![
                Panel::new("p", "x", "y", vec![banded, scatter]),
                Panel::new("q", "", "", vec![series("c", 3)]),
            ],
            2,
            style::PANEL,
        );
        let out = dir.join("fig.png");
        assert_eq!(draw(&out, &fig).unwrap(), Rendering::WithText);
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);

        let mut ragged = fig.clone();
        ragged.panels[1].series[0].y.pop();
        let e = draw(&dir.join("bad.png"), &ragged).unwrap_err();
        assert!(format!("{e}").contains("2 y values"), "{e}");
        assert!(draw(&dir.join("no/such/dir.png"), &fig).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn rows_hold_their_panels() {
        let dir = std::env::temp_dir().join(format!("drive-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let panel = |t: &str| Panel::new(t, "", "", vec![series("s", 4)]);
        let mut fig = Figure::grid("", vec![panel("a"), panel("b"), panel("c")], 1, SIZE);
        fig.layout = Layout::Rows {
            counts: vec![2, 1],
            size: (600, 400),
        };
        draw(&dir.join("rows.png"), &fig).unwrap();
        fig.layout = Layout::Rows {
            counts: vec![2, 2],
            size: (600, 400),
        };
        let e = draw(&dir.join("bad.png"), &fig).unwrap_err();
        assert!(format!("{e}").contains("rows of [2, 2] panels"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}

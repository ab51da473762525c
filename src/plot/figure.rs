//! A figure as plain data: panels of named series (x/y vectors, an optional
//! band), laid out in a grid or in rows. Scripts give one as a map
//! (`plot_figure`); the native figures (run curves, report curves, the
//! bandit's Fig. 3) build one in Rust. [`super::draw`] draws it.

use anyhow::{ensure, Result};
use serde::Deserialize;

use super::style::{Rgb, PANEL};

/// One line of a panel, with an optional band `lo..hi` at the same `x`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    /// The legend entry (none when empty).
    pub name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    #[serde(default)]
    pub lo: Vec<f64>,
    #[serde(default)]
    pub hi: Vec<f64>,
    /// Draw dots instead of a line (a scatter).
    #[serde(default)]
    pub points: bool,
    /// How the line is drawn (native figures only; a script's series take
    /// the palette's colours).
    #[serde(skip)]
    pub stroke: Stroke,
}

impl Series {
    /// A line through `(x, y)` in the default stroke.
    pub fn new(name: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Series {
            name: name.into(),
            x,
            y,
            lo: Vec::new(),
            hi: Vec::new(),
            points: false,
            stroke: Stroke::default(),
        }
    }

    /// A line through `points`.
    pub fn from_points(name: impl Into<String>, points: &[(f64, f64)]) -> Self {
        Series::new(
            name,
            points.iter().map(|p| p.0).collect(),
            points.iter().map(|p| p.1).collect(),
        )
    }
}

/// The colour and width of a line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// `None`: the palette's colour for the series' place in its panel.
    pub colour: Option<Rgb>,
    /// In pixels.
    pub width: u32,
    /// 1 opaque, 0 invisible.
    pub opacity: f64,
    /// A marker at each point of the line.
    pub markers: bool,
}

impl Default for Stroke {
    fn default() -> Self {
        Stroke {
            colour: None,
            width: 2,
            opacity: 1.0,
            markers: false,
        }
    }
}

/// Where a panel's legend goes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Legend {
    #[default]
    UpperLeft,
    UpperRight,
    LowerRight,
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
    /// Fixed axis ranges (native figures only); `None`: the data's, padded.
    #[serde(skip)]
    pub x_range: Option<(f64, f64)>,
    #[serde(skip)]
    pub y_range: Option<(f64, f64)>,
    #[serde(skip)]
    pub legend: Legend,
}

impl Panel {
    /// A panel with the data's ranges and the legend at the upper left.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
        series: Vec<Series>,
    ) -> Self {
        Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series,
            x_range: None,
            y_range: None,
            legend: Legend::default(),
        }
    }
}

/// How the panels are laid out.
#[derive(Debug, Clone, PartialEq)]
pub enum Layout {
    /// `columns` columns of panels of `panel` pixels each.
    Grid { panel: (u32, u32) },
    /// Rows of equal height holding `counts[r]` panels each, in a figure
    /// of `size` pixels (Fig. 3: two curves above one panel per method).
    Rows {
        counts: Vec<usize>,
        size: (u32, u32),
    },
}

impl Default for Layout {
    fn default() -> Self {
        Layout::Grid { panel: PANEL }
    }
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
    /// Native figures only; scripts get a grid of [`PANEL`]-sized panels.
    #[serde(skip)]
    pub layout: Layout,
}

fn one() -> usize {
    1
}

impl Figure {
    /// `panels` in a grid of `columns` columns, each `panel` pixels.
    pub fn grid(
        title: impl Into<String>,
        panels: Vec<Panel>,
        columns: usize,
        panel: (u32, u32),
    ) -> Self {
        Figure {
            title: title.into(),
            panels,
            columns,
            layout: Layout::Grid { panel },
        }
    }

    /// The columns and rows of a grid of `n` panels as near square as can be.
    pub fn square(n: usize) -> (usize, usize) {
        let cols = ((n as f64).sqrt().ceil() as usize).max(1);
        (cols, n.div_ceil(cols))
    }

    /// Checks that every panel has a series, as a script's figure must (a
    /// native figure may hold an empty panel: a task with no evals yet).
    pub fn require_series(&self) -> Result<()> {
        for (p, panel) in self.panels.iter().enumerate() {
            ensure!(!panel.series.is_empty(), "figure: panel {p} has no series");
        }
        Ok(())
    }

    /// Checks lengths so that drawing cannot fail halfway.
    pub fn validate(&self) -> Result<()> {
        ensure!(!self.panels.is_empty(), "figure: no panels");
        ensure!(self.columns >= 1, "figure: columns must be at least 1");
        if let Layout::Rows { counts, .. } = &self.layout {
            ensure!(
                counts.iter().sum::<usize>() == self.panels.len() && !counts.contains(&0),
                "figure: rows of {counts:?} panels for {} panels",
                self.panels.len()
            );
        }
        for (p, panel) in self.panels.iter().enumerate() {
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

//! The figures of a run's `metrics.jsonl`, the learning curve and the
//! objective terms over time: its records as plain series, drawn by
//! [`crate::plot`].

use std::path::Path;

use anyhow::{ensure, Result};
use serde_json::{Map, Value};

use super::read_metrics;
use crate::plot::{self, Figure, Panel, Series, Stroke};

/// Lines of at most this many points get a marker at each.
const MARKED_POINTS: usize = 200;

/// `(x, y)` for every record holding both keys as finite numbers.
pub fn series(records: &[Map<String, Value>], x_key: &str, y_key: &str) -> Vec<(f64, f64)> {
    records
        .iter()
        .filter_map(|r| Some((r.get(x_key)?.as_f64()?, r.get(y_key)?.as_f64()?)))
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect()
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

/// One unlabelled line, marked at each point when there are few.
fn line(points: &[(f64, f64)]) -> Series {
    Series {
        stroke: Stroke {
            markers: points.len() <= MARKED_POINTS,
            ..Stroke::default()
        },
        ..Series::from_points("", points)
    }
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
    let records = read_metrics(metrics)?;
    let points = series(&records, x_key, y_key);
    ensure!(
        !points.is_empty(),
        "{} has no records with both {x_key:?} and {y_key:?}",
        metrics.display()
    );
    let panel = Panel::new(title, x_key, y_key, vec![line(&points)]);
    plot::draw(out, &Figure::grid("", vec![panel], 1, plot::style::SIZE))?;
    Ok(())
}

/// The objective terms over time: one small chart per key of `keys` (every
/// numeric key when empty) against `x_key`, in a grid, written to `out`.
pub fn plot_terms(metrics: &Path, out: &Path, x_key: &str, keys: &[String]) -> Result<()> {
    let records = read_metrics(metrics)?;
    let keys = if keys.is_empty() {
        numeric_keys(&records, x_key)
    } else {
        keys.to_vec()
    };
    let panels: Vec<Panel> = keys
        .iter()
        .map(|k| (k, series(&records, x_key, k)))
        .filter(|(_, pts)| !pts.is_empty())
        .map(|(k, pts)| Panel::new(k.as_str(), x_key, "", vec![line(&pts)]))
        .collect();
    ensure!(
        !panels.is_empty(),
        "{} has no records with {x_key:?} and any of {keys:?}",
        metrics.display()
    );
    let (columns, _) = Figure::square(panels.len());
    plot::draw(out, &Figure::grid("", panels, columns, (360, 260)))?;
    Ok(())
}

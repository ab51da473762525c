//! The one look of every figure: the font, the palette, the sizes, the axis
//! ticks and ranges. Change a figure's look here, never in a caller.

/// Text is drawn with the system's sans-serif font through fontconfig
/// (Debian: `fonts-dejavu-core`); without one, figures are drawn without
/// text (see [`super::draw`]).
pub const FONT: &str = "sans-serif";
/// A figure of one chart (a learning curve, a return distribution).
pub const SIZE: (u32, u32) = (900, 600);
/// A panel of a script's figure (`plot_figure`).
pub const PANEL: (u32, u32) = (520, 380);

/// The figure's title, above its panels, in a strip of `TITLE_STRIP` pixels.
pub(crate) const TITLE_FONT: u32 = 26;
pub(crate) const TITLE_STRIP: u32 = 40;
pub(crate) const LEGEND_FONT: u32 = 14;
pub(crate) const MARGIN: u32 = 10;
pub(crate) const X_LABEL_AREA: u32 = 35;
pub(crate) const Y_LABEL_AREA: u32 = 60;
/// Tick labels per axis.
pub(crate) const TICKS: usize = 6;
/// Radius of the markers on a line, and of the dots of a scatter.
pub(crate) const MARKER: u32 = 3;
pub(crate) const DOT: u32 = 2;
/// Opacity of a band (a confidence interval) under its line.
pub(crate) const BAND_OPACITY: f64 = 0.2;
/// Opacity of the legend's background.
pub(crate) const LEGEND_OPACITY: f64 = 0.8;

/// A panel's caption: large on a chart of its own, smaller in a grid.
pub(crate) fn caption_size(panel_height: u32) -> u32 {
    if panel_height >= 500 {
        24
    } else {
        18
    }
}

/// A colour, plain (the plot module alone knows plotters' types).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    pub const BLACK: Rgb = Rgb(0, 0, 0);
}

/// The series colours, in order (matplotlib's `tab10`).
pub const PALETTE: [Rgb; 10] = [
    Rgb(31, 119, 180),  // 0 blue
    Rgb(255, 127, 14),  // 1 orange
    Rgb(44, 160, 44),   // 2 green
    Rgb(214, 39, 40),   // 3 red
    Rgb(148, 103, 189), // 4 purple
    Rgb(140, 86, 75),   // 5 brown
    Rgb(227, 119, 194), // 6 pink
    Rgb(127, 127, 127), // 7 grey
    Rgb(188, 189, 34),  // 8 olive
    Rgb(23, 190, 207),  // 9 cyan
];

/// The colour of series number `i` of a panel.
pub fn colour(i: usize) -> Rgb {
    PALETTE[i % PALETTE.len()]
}

/// `(min, max)` of the finite values padded by 5% (by 0.5 when flat;
/// `(0, 1)` when there are none).
pub fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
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

/// A short axis label: `15k` for 15000, `0.25` for 0.25.
pub fn tick(v: f64) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_ticks_are_short() {
        assert_eq!(tick(10_000.0), "10k");
        assert_eq!(tick(15_500.0), "15.5k");
        assert_eq!(tick(2_000_000.0), "2M");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(-1e-17), "0");
        assert_eq!(tick(300.0), "300");
    }

    #[test]
    fn ranges_are_padded_and_never_empty() {
        assert_eq!(padded_range([0.0, 10.0].into_iter()), (-0.5, 10.5));
        assert_eq!(padded_range([2.0, 2.0].into_iter()), (1.5, 2.5));
        assert_eq!(padded_range([f64::NAN].into_iter()), (0.0, 1.0));
    }
}

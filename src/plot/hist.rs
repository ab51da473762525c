//! Histograms and densities: plain-text bars of `#` for the REPL (a
//! terminal shows them anywhere), and the PNG figure of a return
//! distribution, a mixture of Normals.

use anyhow::{ensure, Result};

use super::figure::{Figure, Legend, Panel, Series, Stroke};
use super::style::{colour, Rgb, SIZE};

/// The figure of a return distribution draws at most this many states' densities.
const SHOWN_STATES: usize = 64;
/// Points per density curve.
const CURVE_POINTS: usize = 400;

/// How far either side of the means a Normal density is drawn, in sigmas.
const SPAN_SIGMAS: f64 = 3.5;

fn render(edges_lo: f64, edges_hi: f64, heights: &[f64], width: usize, header: String) -> String {
    let bins = heights.len();
    let step = (edges_hi - edges_lo) / bins as f64;
    let top = heights.iter().cloned().fold(0.0, f64::max);
    let mut out = header;
    for (i, &h) in heights.iter().enumerate() {
        let lo = edges_lo + step * i as f64;
        let n = if top > 0.0 {
            (h / top * width as f64).round() as usize
        } else {
            0
        };
        out.push_str(&format!(
            "{lo:>10.3} .. {:<10.3} |{:<width$}| {h:.4}\n",
            lo + step,
            "#".repeat(n)
        ));
    }
    out
}

fn check(bins: usize, width: usize) -> Result<()> {
    ensure!(
        bins > 0 && bins <= 200,
        "histogram bins must be in 1..=200, got {bins}"
    );
    ensure!(
        width > 0 && width <= 400,
        "histogram width must be in 1..=400, got {width}"
    );
    Ok(())
}

/// A histogram of samples: `bins` equal bins over their range, bars up to
/// `width` characters; each row shows the bin and the fraction in it.
pub fn histogram_text(values: &[f64], bins: usize, width: usize) -> Result<String> {
    check(bins, width)?;
    ensure!(!values.is_empty(), "histogram of no values");
    ensure!(
        values.iter().all(|v| v.is_finite()),
        "histogram values hold a NaN or infinity"
    );
    let lo = values.iter().cloned().fold(f64::INFINITY, f64::min);
    let mut hi = values.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if hi <= lo {
        hi = lo + 1.0;
    }
    let mut counts = vec![0.0; bins];
    for &v in values {
        let i = (((v - lo) / (hi - lo)) * bins as f64) as usize;
        counts[i.min(bins - 1)] += 1.0;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let fractions: Vec<f64> = counts.iter().map(|c| c / n).collect();
    Ok(render(
        lo,
        hi,
        &fractions,
        width,
        format!("{} samples, mean {mean:.3}, std {std:.3}\n", values.len()),
    ))
}

/// Checks a mixture of Normals `N(mu_i, sigma_i^2)` and returns the range
/// it is shown over: every component's mean +- 3.5 sigma.
pub fn mixture_span(mu: &[f64], sigma: &[f64]) -> Result<(f64, f64)> {
    ensure!(!mu.is_empty(), "return distribution of no states");
    ensure!(
        mu.len() == sigma.len(),
        "{} means but {} standard deviations",
        mu.len(),
        sigma.len()
    );
    ensure!(
        mu.iter().chain(sigma).all(|v| v.is_finite()) && sigma.iter().all(|&s| s > 0.0),
        "means must be finite and standard deviations positive"
    );
    let lo = mu
        .iter()
        .zip(sigma)
        .map(|(m, s)| m - SPAN_SIGMAS * s)
        .fold(f64::INFINITY, f64::min);
    let hi = mu
        .iter()
        .zip(sigma)
        .map(|(m, s)| m + SPAN_SIGMAS * s)
        .fold(f64::NEG_INFINITY, f64::max);
    Ok((lo, hi))
}

/// The density of the equal mixture of `N(mu_i, sigma_i^2)` (one Normal per
/// state: the return distribution p(U|x,a)), sampled at `bins` bin centres
/// over mean +- 3.5 sigma; each row shows the density there.
pub fn normal_text(mu: &[f64], sigma: &[f64], bins: usize, width: usize) -> Result<String> {
    check(bins, width)?;
    let (lo, hi) = mixture_span(mu, sigma)?;
    let step = (hi - lo) / bins as f64;
    let density: Vec<f64> = (0..bins)
        .map(|i| mixture_density(mu, sigma, lo + step * (i as f64 + 0.5)))
        .collect();
    let n = mu.len() as f64;
    let mean = mu.iter().sum::<f64>() / n;
    // Law of total variance over the mixture.
    let var = mu
        .iter()
        .zip(sigma)
        .map(|(m, s)| s * s + (m - mean).powi(2))
        .sum::<f64>()
        / n;
    let header = format!(
        "return distribution over {} state(s): mean {mean:.3}, std {:.3}\n",
        mu.len(),
        var.sqrt()
    );
    Ok(render(lo, hi, &density, width, header))
}

/// The equal-weight mixture of Normals' density at `x`.
pub fn mixture_density(mu: &[f64], sigma: &[f64], x: f64) -> f64 {
    let norm = (2.0 * std::f64::consts::PI).sqrt();
    let total: f64 = mu
        .iter()
        .zip(sigma)
        .map(|(m, s)| (-0.5 * ((x - m) / s).powi(2)).exp() / (s * norm))
        .sum();
    total / mu.len() as f64
}

/// A snapshot of the return distribution: the density of each state's
/// `N(mu_i, sigma_i^2)` (thin, the first 64) and of their mixture (thick).
pub fn return_distribution(mu: &[f64], sigma: &[f64], title: &str) -> Result<Figure> {
    let (lo, hi) = mixture_span(mu, sigma)?;
    let xs: Vec<f64> = (0..=CURVE_POINTS)
        .map(|i| lo + (hi - lo) * i as f64 / CURVE_POINTS as f64)
        .collect();
    let density = |mu: &[f64], sigma: &[f64]| -> Vec<f64> {
        xs.iter().map(|&x| mixture_density(mu, sigma, x)).collect()
    };
    let mut series: Vec<Series> = mu
        .iter()
        .zip(sigma)
        .take(SHOWN_STATES)
        .enumerate()
        .map(|(i, (m, s))| Series {
            stroke: Stroke {
                colour: Some(colour(i)),
                width: 1,
                opacity: 0.6,
                markers: false,
            },
            ..Series::new("", xs.clone(), density(&[*m], &[*s]))
        })
        .collect();
    // The peak of every state's density, drawn or not, sets the y axis.
    let top = mu
        .iter()
        .zip(sigma)
        .map(|(m, s)| mixture_density(&[*m], &[*s], *m))
        .fold(0.0, f64::max);
    let mixture = density(mu, sigma);
    let top = mixture.iter().copied().fold(top, f64::max);
    series.push(Series {
        stroke: Stroke {
            colour: Some(Rgb::BLACK),
            width: 3,
            ..Stroke::default()
        },
        ..Series::new(format!("mixture of {} state(s)", mu.len()), xs, mixture)
    });
    let panel = Panel {
        x_range: Some((lo, hi)),
        y_range: Some((0.0, top * 1.05)),
        legend: Legend::UpperRight,
        ..Panel::new(title, "return U", "density p(U | x, a)", series)
    };
    Ok(Figure::grid("", vec![panel], 1, SIZE))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_land_in_their_bins() {
        let text = histogram_text(&[0.0, 0.1, 0.2, 0.9, 1.0, 1.0], 2, 10).unwrap();
        let rows: Vec<&str> = text.lines().collect();
        assert_eq!(rows.len(), 3, "{text}");
        assert!(rows[0].starts_with("6 samples"));
        assert!(
            rows[1].ends_with("| 0.5000") && rows[2].ends_with("| 0.5000"),
            "{text}"
        );
        assert_eq!(rows[1].matches('#').count(), 10);
    }

    #[test]
    fn normal_text_peaks_at_the_mean() {
        let text = normal_text(&[2.0], &[0.5], 7, 20).unwrap();
        let bars: Vec<usize> = text
            .lines()
            .skip(1)
            .map(|l| l.matches('#').count())
            .collect();
        assert_eq!(bars.len(), 7);
        assert_eq!(bars[3], 20, "{text}");
        assert!(bars[0] < bars[2] && bars[6] < bars[4], "{text}");
        assert!(text.contains("mean 2.000, std 0.500"), "{text}");
        assert!(normal_text(&[0.0], &[0.0], 5, 5).is_err());
        assert!(normal_text(&[0.0, 1.0], &[1.0], 5, 5).is_err());
    }

    #[test]
    fn mixture_density_integrates_to_one() {
        let (mu, sigma) = ([0.0, 3.0], [1.0, 0.5]);
        let dx = 0.001;
        let total: f64 = (-8000..11000)
            .map(|i| mixture_density(&mu, &sigma, i as f64 * dx) * dx)
            .sum();
        assert!((total - 1.0).abs() < 1e-4, "{total}");
    }

    #[test]
    fn return_distribution_is_drawn_and_checked() {
        let dir = std::env::temp_dir().join(format!("drive-dist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fig = return_distribution(&[10.0, 12.0, 30.0], &[2.0, 1.0, 4.0], "p(U|x,a)").unwrap();
        assert_eq!(fig.panels[0].series.len(), 4);
        let out = dir.join("dist.png");
        crate::plot::draw(&out, &fig).unwrap();
        assert_eq!(std::fs::read(&out).unwrap()[..4], [0x89, b'P', b'N', b'G']);
        assert!(return_distribution(&[0.0], &[0.0], "t").is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}

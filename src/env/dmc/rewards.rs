//! dm_control's reward shaping helper `rewards.tolerance` and its family of
//! sigmoids, written to give the same numbers (same formulas, same edge
//! cases) so that suite rewards match to the last bit where floats allow.

use anyhow::{bail, Result};

/// dm_control's default `value_at_margin`.
pub const DEFAULT_VALUE_AT_MARGIN: f64 = 0.1;

/// The shape of the fall-off outside the bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sigmoid {
    Gaussian,
    Hyperbolic,
    LongTail,
    Reciprocal,
    Cosine,
    Linear,
    Quadratic,
    TanhSquared,
}

impl Sigmoid {
    /// Parses dm_control's sigmoid names (`"gaussian"`, `"long_tail"`, ...).
    pub fn parse(name: &str) -> Result<Self> {
        Ok(match name {
            "gaussian" => Sigmoid::Gaussian,
            "hyperbolic" => Sigmoid::Hyperbolic,
            "long_tail" => Sigmoid::LongTail,
            "reciprocal" => Sigmoid::Reciprocal,
            "cosine" => Sigmoid::Cosine,
            "linear" => Sigmoid::Linear,
            "quadratic" => Sigmoid::Quadratic,
            "tanh_squared" => Sigmoid::TanhSquared,
            other => bail!(
                "unknown sigmoid {other:?}; valid: gaussian, hyperbolic, long_tail, \
                 reciprocal, cosine, linear, quadratic, tanh_squared"
            ),
        })
    }

    /// Whether `value_at_1 == 0` is allowed (finite-support sigmoids).
    fn allows_zero(self) -> bool {
        matches!(self, Sigmoid::Cosine | Sigmoid::Linear | Sigmoid::Quadratic)
    }
}

/// 1 at `x == 0`, falling to `value_at_1` at `|x| == 1` (dm_control's
/// `_sigmoids`).
pub fn sigmoid(x: f64, value_at_1: f64, kind: Sigmoid) -> Result<f64> {
    if kind.allows_zero() {
        if !(0.0..1.0).contains(&value_at_1) {
            bail!("value_at_1 must be nonnegative and smaller than 1, got {value_at_1}");
        }
    } else if !(value_at_1 > 0.0 && value_at_1 < 1.0) {
        bail!("value_at_1 must be strictly between 0 and 1, got {value_at_1}");
    }
    Ok(match kind {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * value_at_1.ln()).sqrt();
            (-0.5 * (x * scale).powi(2)).exp()
        }
        Sigmoid::Hyperbolic => {
            let scale = (1.0 / value_at_1).acosh();
            1.0 / (x * scale).cosh()
        }
        Sigmoid::LongTail => {
            let scale = (1.0 / value_at_1 - 1.0).sqrt();
            1.0 / ((x * scale).powi(2) + 1.0)
        }
        Sigmoid::Reciprocal => {
            let scale = 1.0 / value_at_1 - 1.0;
            1.0 / (x.abs() * scale + 1.0)
        }
        Sigmoid::Cosine => {
            let scale = (2.0 * value_at_1 - 1.0).acos() / std::f64::consts::PI;
            let scaled = x * scale;
            if scaled.abs() < 1.0 {
                (1.0 + (std::f64::consts::PI * scaled).cos()) / 2.0
            } else {
                0.0
            }
        }
        Sigmoid::Linear => {
            let scaled = x * (1.0 - value_at_1);
            if scaled.abs() < 1.0 {
                1.0 - scaled
            } else {
                0.0
            }
        }
        Sigmoid::Quadratic => {
            let scaled = x * (1.0 - value_at_1).sqrt();
            if scaled.abs() < 1.0 {
                1.0 - scaled * scaled
            } else {
                0.0
            }
        }
        Sigmoid::TanhSquared => {
            let scale = (1.0 - value_at_1).sqrt().atanh();
            1.0 - (x * scale).tanh().powi(2)
        }
    })
}

/// The arguments of `tolerance` other than `x`, with dm_control's
/// defaults: bounds (0, 0), margin 0, gaussian, value_at_margin 0.1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    pub lower: f64,
    pub upper: f64,
    pub margin: f64,
    pub sigmoid: Sigmoid,
    pub value_at_margin: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Tolerance {
            lower: 0.0,
            upper: 0.0,
            margin: 0.0,
            sigmoid: Sigmoid::Gaussian,
            value_at_margin: DEFAULT_VALUE_AT_MARGIN,
        }
    }
}

impl Tolerance {
    /// `tolerance` with inclusive target bounds `(lower, upper)`.
    pub fn bounds(lower: f64, upper: f64) -> Self {
        Tolerance {
            lower,
            upper,
            ..Default::default()
        }
    }
    pub fn margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }
    pub fn sigmoid(mut self, sigmoid: Sigmoid) -> Self {
        self.sigmoid = sigmoid;
        self
    }
    pub fn value_at_margin(mut self, value: f64) -> Self {
        self.value_at_margin = value;
        self
    }

    /// Evaluates at `x`; errors on the argument checks dm_control makes.
    pub fn try_eval(&self, x: f64) -> Result<f64> {
        tolerance(
            x,
            (self.lower, self.upper),
            self.margin,
            self.sigmoid,
            self.value_at_margin,
        )
    }

    /// Evaluates at `x` for parameters fixed in a task's definition.
    /// Those are valid by construction (tests check every task), so an
    /// invalid set is a programming error.
    pub fn eval(&self, x: f64) -> f64 {
        self.try_eval(x)
            .expect("tolerance parameters fixed by a task definition are valid")
    }
}

/// 1 when `x` lies in `[lower, upper]`, else a sigmoid of the distance to
/// the nearest bound measured in margins (dm_control's
/// `rewards.tolerance`). With `margin == 0` it is 0 outside the bounds.
pub fn tolerance(
    x: f64,
    (lower, upper): (f64, f64),
    margin: f64,
    kind: Sigmoid,
    value_at_margin: f64,
) -> Result<f64> {
    if lower > upper {
        bail!("lower bound must be <= upper bound, got ({lower}, {upper})");
    }
    if margin < 0.0 {
        bail!("margin must be non-negative, got {margin}");
    }
    let in_bounds = lower <= x && x <= upper;
    if margin == 0.0 {
        return Ok(if in_bounds { 1.0 } else { 0.0 });
    }
    // dm_control evaluates the sigmoid for every x (numpy.where), so the
    // value_at_margin checks apply even inside the bounds.
    let d = if x < lower { lower - x } else { x - upper } / margin;
    let outside = sigmoid(d, value_at_margin, kind)?;
    Ok(if in_bounds { 1.0 } else { outside })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values printed by dm_control 1.0.50's `rewards.tolerance` (the
    /// command is in the comment of each block).
    #[test]
    fn matches_dm_control() {
        // python -c "from dm_control.utils import rewards as r; ..."
        for (x, lo, hi, margin, sig, vm, want) in REFERENCE {
            let kind = Sigmoid::parse(sig).unwrap();
            let got = tolerance(*x, (*lo, *hi), *margin, kind, *vm).unwrap();
            assert!(
                (got - want).abs() <= 1e-15,
                "tolerance({x}, ({lo}, {hi}), {margin}, {sig}, {vm}) = {got}, dm_control {want}"
            );
        }
    }

    #[test]
    fn rejects_what_dm_control_rejects() {
        assert!(tolerance(0.0, (1.0, 0.0), 1.0, Sigmoid::Gaussian, 0.1).is_err());
        assert!(tolerance(0.0, (0.0, 1.0), -1.0, Sigmoid::Gaussian, 0.1).is_err());
        assert!(tolerance(3.0, (0.0, 1.0), 1.0, Sigmoid::Gaussian, 0.0).is_err());
        assert!(tolerance(3.0, (0.0, 1.0), 1.0, Sigmoid::Linear, 0.0).is_ok());
        assert!(tolerance(3.0, (0.0, 1.0), 1.0, Sigmoid::Linear, 1.0).is_err());
        assert!(Sigmoid::parse("bogus").is_err());
    }

    // Reference values from dm_control (tools/gen_tolerance_reference.py).
    include!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/dmc/rewards_reference.rs"
    ));
}

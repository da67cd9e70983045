//! A monotone calibration of the traversability probability: the model
//! metadata's `trav_calibration` (an isotonic fit of "was the cell
//! traversable" on the probabilistic traversability, fitted by
//! `python -m unrealnet_train.trav_calibrate` on a calibration split),
//! applied as a piecewise-linear map of `p`, exactly as
//! `training/unrealnet_train/trav_calibration.py::apply`:
//!
//! knots `x` (strictly increasing, `x[0] = 0`, `x[-1] = 1`) and `y`
//! (non-decreasing in [0, 1]), 2 to [`MAX_KNOTS`]; `p` (clamped to [0, 1])
//! maps to `y[i] + (y[i+1] - y[i]) (p - x[i]) / (x[i+1] - x[i])` on the
//! first segment with `x[i] <= p <= x[i+1]`, in f64; NaN stays NaN.
//!
//! The map is fitted on one [`Dependence`] of the features (the metadata's
//! `dependence`; `independent`, the paper's product, when absent), and the
//! service computes `p` with that dependence before applying it.

use crate::error::{Error, Result};
use crate::traversability::Dependence;

/// Most knots.
pub const MAX_KNOTS: usize = 32;

/// A validated calibration map.
#[derive(Debug, Clone, PartialEq)]
pub struct TravCalibration {
    x: Vec<f64>,
    y: Vec<f64>,
    dependence: Dependence,
}

impl TravCalibration {
    /// Checks the knots (module docs); errors name `field.x` / `field.y`.
    pub fn new(x: Vec<f64>, y: Vec<f64>, field: &str) -> Result<Self> {
        let n = x.len();
        if !(2..=MAX_KNOTS).contains(&n) || y.len() != n {
            return Err(Error::invalid(
                field,
                format!(
                    "needs 2 to {MAX_KNOTS} knots, x and y of one length; got {} and {}",
                    x.len(),
                    y.len()
                ),
            ));
        }
        if x[0] != 0.0 {
            return Err(Error::invalid(format!("{field}.x[0]"), "must be 0"));
        }
        if x[n - 1] != 1.0 {
            return Err(Error::invalid(format!("{field}.x[{}]", n - 1), "must be 1"));
        }
        for i in 1..n {
            if !x[i].is_finite() || x[i] <= x[i - 1] {
                return Err(Error::invalid(
                    format!("{field}.x[{i}]"),
                    "must be finite and greater than the knot before",
                ));
            }
        }
        for i in 0..n {
            if !(0.0..=1.0).contains(&y[i]) {
                return Err(Error::invalid(
                    format!("{field}.y[{i}]"),
                    "must be in [0, 1]",
                ));
            }
            if i > 0 && y[i] < y[i - 1] {
                return Err(Error::invalid(
                    format!("{field}.y[{i}]"),
                    "must not be below the knot before (the map is monotone)",
                ));
            }
        }
        Ok(TravCalibration {
            x,
            y,
            dependence: Dependence::Independent,
        })
    }

    /// The same map, fitted on `p` computed with `dependence`.
    pub fn with_dependence(mut self, dependence: Dependence) -> Self {
        self.dependence = dependence;
        self
    }

    /// The dependence of the features that `p` must be computed with
    /// before [`TravCalibration::apply`].
    pub fn dependence(&self) -> Dependence {
        self.dependence
    }

    /// True when the map never raises a probability (`y <= x` at every
    /// knot, so everywhere between them).
    pub fn lowers_only(&self) -> bool {
        self.x.iter().zip(&self.y).all(|(x, y)| y <= x)
    }

    /// The knots.
    pub fn knots(&self) -> (&[f64], &[f64]) {
        (&self.x, &self.y)
    }

    /// The calibrated probability of `p`.
    pub fn apply(&self, p: f32) -> f32 {
        if p.is_nan() {
            return p;
        }
        let p = f64::from(p).clamp(0.0, 1.0);
        // the first segment whose right knot is >= p
        let i = self.x[1..]
            .partition_point(|&xr| xr < p)
            .min(self.x.len() - 2);
        let (x0, x1, y0, y1) = (self.x[i], self.x[i + 1], self.y[i], self.y[i + 1]);
        (y0 + (y1 - y0) * (p - x0) / (x1 - x0)) as f32
    }

    /// [`TravCalibration::apply`] to every value.
    pub fn apply_all(&self, p: &mut [f32]) {
        for v in p {
            *v = self.apply(*v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_knots_map_to_their_values_and_between_linearly() {
        let c =
            TravCalibration::new(vec![0.0, 0.5, 0.9, 1.0], vec![0.1, 0.2, 0.8, 0.95], "c").unwrap();
        for (x, y) in [(0.0, 0.1), (0.5, 0.2), (0.9, 0.8), (1.0, 0.95)] {
            assert!((c.apply(x) - y).abs() < 1e-6, "{x}");
        }
        assert!((c.apply(0.25) - 0.15).abs() < 1e-6);
        assert!((c.apply(0.95) - 0.875).abs() < 1e-6);
        assert_eq!(c.apply(-1.0), c.apply(0.0));
        assert_eq!(c.apply(2.0), c.apply(1.0));
        assert!(c.apply(f32::NAN).is_nan());
        // monotone
        let mut last = 0.0;
        for k in 0..=1000 {
            let v = c.apply(k as f32 / 1000.0);
            assert!(v >= last);
            last = v;
        }
    }

    #[test]
    fn bad_knots_are_refused_naming_the_knot() {
        let e = |x: Vec<f64>, y: Vec<f64>| TravCalibration::new(x, y, "t").unwrap_err().to_string();
        assert!(e(vec![0.0], vec![0.0]).contains("2 to 32"));
        assert!(e(vec![0.1, 1.0], vec![0.0, 1.0]).contains("t.x[0]"));
        assert!(e(vec![0.0, 0.9], vec![0.0, 1.0]).contains("t.x[1]"));
        assert!(e(vec![0.0, 0.5, 0.5, 1.0], vec![0.0, 0.1, 0.2, 1.0]).contains("t.x[2]"));
        assert!(e(vec![0.0, f64::NAN, 1.0], vec![0.0, 0.1, 1.0]).contains("t.x[1]"));
        assert!(e(vec![0.0, 0.5, 1.0], vec![0.0, 0.6, 0.5]).contains("t.y[2]"));
        assert!(e(vec![0.0, 1.0], vec![0.0, 1.5]).contains("t.y[1]"));
    }
}

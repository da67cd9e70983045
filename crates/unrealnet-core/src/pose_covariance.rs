//! The uncertainty of a pose, and the height error it puts on a map cell.
//!
//! A [`PoseCovariance`] is the 6 x 6 covariance of a pose `map_from_sensor`
//! in ROS order (`nav_msgs/Odometry`, `PoseWithCovariance`): position x, y,
//! z (m) and rotation about the **fixed** map axes x, y, z (rad), row-major,
//! units m², m·rad and rad².
//!
//! # Height error of a cell (Fankhauser et al., 2014)
//! A point measured at horizontal offset `r = (r_x, r_y)` from the sensor
//! (map axes) lands at height `z = t_z + (R p)_z`. To first order, a small
//! position error `δt` and a small rotation error `δθ` about the map axes
//! move it by `δz = δt_z + (δθ × r)_z = δt_z + δθ_x r_y - δθ_y r_x`, so its
//! height variance is `J Σ Jᵀ` with `J = [0, 0, 1, r_y, -r_x, 0]`. The
//! horizontal errors move the point sideways, which changes its height only
//! through the terrain's slope; that term is left out (the fused heights of
//! a flat floor do not depend on it, and a steep cell is blocked anyway).
//! Yaw errors move points sideways only. The variance grows with the square
//! of the distance: an attitude stddev of 1° puts 3.5 cm on a cell 2 m away.

use crate::error::{Error, Result};

/// Largest accepted position variance, m² (a stddev of 100 m: past that the
/// pose carries no information a map can use).
pub const MAX_POSITION_VARIANCE_M2: f64 = 1e4;
/// Largest accepted rotation variance, rad² (a stddev of π rad).
pub const MAX_ROTATION_VARIANCE_RAD2: f64 = std::f64::consts::PI * std::f64::consts::PI;

/// A checked 6 x 6 pose covariance (module doc for the order and units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCovariance {
    /// Row-major, ROS order: x, y, z, rot_x, rot_y, rot_z.
    m: [f64; 36],
}

impl PoseCovariance {
    /// Checks `m` (row-major, ROS order): every value finite, the diagonal
    /// `>= 0` and at most [`MAX_POSITION_VARIANCE_M2`] /
    /// [`MAX_ROTATION_VARIANCE_RAD2`], symmetric to 1e-6 relative of the
    /// larger diagonal, and each correlation `|Σ_ij| <= sqrt(Σ_ii Σ_jj)` (to
    /// the same tolerance). Errors name `field`.
    pub fn new(m: [f64; 36], field: &str) -> Result<Self> {
        if let Some(i) = m.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                field,
                format!(
                    "element {i} (row {}, col {}) is {}: every value must be finite",
                    i / 6,
                    i % 6,
                    m[i]
                ),
            ));
        }
        for k in 0..6 {
            let v = m[k * 7];
            let max = if k < 3 {
                MAX_POSITION_VARIANCE_M2
            } else {
                MAX_ROTATION_VARIANCE_RAD2
            };
            if !(0.0..=max).contains(&v) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "diagonal element {k} ({}) is {v}: a variance must lie in [0, {max}]",
                        AXES[k]
                    ),
                ));
            }
        }
        let scale = (0..6).map(|k| m[k * 7]).fold(0.0, f64::max);
        let tol = 1e-6 * scale.max(1e-12);
        for i in 0..6 {
            for j in i + 1..6 {
                let (a, b) = (m[i * 6 + j], m[j * 6 + i]);
                if (a - b).abs() > tol {
                    return Err(Error::invalid(
                        field,
                        format!("is not symmetric: element ({i}, {j}) is {a}, ({j}, {i}) is {b}"),
                    ));
                }
                let bound = (m[i * 7] * m[j * 7]).sqrt();
                if a.abs() > bound + tol {
                    return Err(Error::invalid(
                        field,
                        format!(
                            "element ({i}, {j}) = {a} exceeds sqrt({} x {}) = {bound}: not a covariance",
                            AXES[i], AXES[j]
                        ),
                    ));
                }
            }
        }
        Ok(Self { m })
    }

    /// A covariance sent as a flat list (a protobuf `repeated double`, a
    /// JSON array): empty is none, 36 values are checked as
    /// [`PoseCovariance::new`], any other length is refused. Errors name
    /// `field`.
    pub fn from_row_major(values: &[f64], field: &str) -> Result<Option<Self>> {
        match <[f64; 36]>::try_from(values) {
            Ok(m) => Self::new(m, field).map(Some),
            Err(_) if values.is_empty() => Ok(None),
            Err(_) => Err(Error::invalid(
                field,
                format!(
                    "has {} values: a pose covariance is 36 (6 x 6 row-major, x, y, z, rot_x, rot_y, rot_z), or none",
                    values.len()
                ),
            )),
        }
    }

    /// A covariance with only a diagonal: position variances (m²) and
    /// rotation variances (rad²), checked as [`PoseCovariance::new`].
    pub fn diagonal(position_var_m2: [f64; 3], rotation_var_rad2: [f64; 3]) -> Result<Self> {
        let mut m = [0.0; 36];
        for k in 0..3 {
            m[k * 7] = position_var_m2[k];
            m[(k + 3) * 7] = rotation_var_rad2[k];
        }
        Self::new(m, "pose_covariance")
    }

    /// The matrix, row-major, ROS order.
    pub fn as_array(&self) -> &[f64; 36] {
        &self.m
    }

    /// Element `(i, j)`.
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.m[i * 6 + j]
    }

    /// The larger (elementwise) of two covariances' diagonals, keeping no
    /// correlations: a conservative stand-in where a pose is interpolated
    /// between two poses that each carry one.
    pub fn conservative_max(&self, other: &Self) -> Self {
        let mut m = [0.0; 36];
        for k in 0..6 {
            m[k * 7] = self.m[k * 7].max(other.m[k * 7]);
        }
        Self { m }
    }

    /// The coefficients `[c0, cx, cy, cxx, cyy, cxy]` of the height
    /// variance `c0 + cx r_x + cy r_y + cxx r_x² + cyy r_y² + cxy r_x r_y`
    /// (m²) of a point at horizontal offset `r` (m, map axes) from the
    /// sensor: `J Σ Jᵀ` with `J = [0, 0, 1, r_y, -r_x, 0]` (module doc).
    pub fn height_variance_coefficients(&self) -> [f64; 6] {
        let s = |i: usize, j: usize| self.m[i * 6 + j];
        // J = e_z + r_y e_3 - r_x e_4
        [
            s(2, 2),
            -2.0 * s(2, 4),
            2.0 * s(2, 3),
            s(4, 4),
            s(3, 3),
            -2.0 * s(3, 4),
        ]
    }

    /// The height variance (m²) of a point at horizontal offset
    /// `offset_xy_m` (map axes) from the sensor.
    pub fn height_variance_m2(&self, offset_xy_m: [f64; 2]) -> f64 {
        let [c0, cx, cy, cxx, cyy, cxy] = self.height_variance_coefficients();
        let [x, y] = offset_xy_m;
        (c0 + cx * x + cy * y + cxx * x * x + cyy * y * y + cxy * x * y).max(0.0)
    }
}

/// The axes' names, ROS order.
const AXES: [&str; 6] = ["x", "y", "z", "rot_x", "rot_y", "rot_z"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attitude_error_grows_with_distance_squared() {
        let deg = 1f64.to_radians();
        let c =
            PoseCovariance::diagonal([0.0, 0.0, 0.01 * 0.01], [deg * deg, deg * deg, 0.1]).unwrap();
        let at = |x: f64, y: f64| c.height_variance_m2([x, y]).sqrt();
        assert!((at(0.0, 0.0) - 0.01).abs() < 1e-12);
        // 2 m ahead: sqrt(0.01² + (2 tan 1°)²) to first order
        let want = (0.01f64.powi(2) + (2.0 * deg).powi(2)).sqrt();
        assert!((at(2.0, 0.0) - want).abs() < 1e-12, "{}", at(2.0, 0.0));
        assert!((at(0.0, -2.0) - want).abs() < 1e-12);
    }

    #[test]
    fn matches_the_quadratic_form() {
        // a full covariance: J Σ Jᵀ written out against the coefficients
        let mut m = [0.0; 36];
        let d = [0.04, 0.03, 0.02, 0.001, 0.002, 0.01];
        for k in 0..6 {
            m[k * 7] = d[k];
        }
        let mut set = |i: usize, j: usize, v: f64| {
            m[i * 6 + j] = v;
            m[j * 6 + i] = v;
        };
        set(2, 3, 0.001);
        set(2, 4, -0.002);
        set(3, 4, 0.0005);
        let c = PoseCovariance::new(m, "cov").unwrap();
        let (x, y) = (1.5, -0.7);
        let jv = [0.0, 0.0, 1.0, y, -x, 0.0];
        let mut want = 0.0;
        for i in 0..6 {
            for j in 0..6 {
                want += jv[i] * m[i * 6 + j] * jv[j];
            }
        }
        assert!((c.height_variance_m2([x, y]) - want).abs() < 1e-12);
    }

    #[test]
    fn a_flat_list_is_none_or_36_values() {
        assert_eq!(PoseCovariance::from_row_major(&[], "cov").unwrap(), None);
        let mut m = [0.0; 36];
        m[0] = 0.25;
        m[35] = 0.01;
        let c = PoseCovariance::from_row_major(&m, "cov").unwrap().unwrap();
        assert_eq!(c.as_array(), &m);
        let e = PoseCovariance::from_row_major(&m[..35], "f.cov")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.cov") && e.contains("35 values"), "{e}");
        m[7] = f64::INFINITY;
        let e = PoseCovariance::from_row_major(&m, "f.cov")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.cov") && e.contains("finite"), "{e}");
    }

    #[test]
    fn refuses_what_is_not_a_covariance() {
        let mut m = [0.0; 36];
        m[0] = -1.0;
        let e = PoseCovariance::new(m, "cov").unwrap_err().to_string();
        assert!(e.contains("diagonal element 0"), "{e}");
        let mut m = [0.0; 36];
        m[14] = 1.0;
        m[21] = 1.0;
        m[2 * 6 + 3] = 0.5;
        assert!(
            PoseCovariance::new(m, "cov")
                .unwrap_err()
                .to_string()
                .contains("symmetric")
        );
        m[3 * 6 + 2] = 0.5;
        assert!(PoseCovariance::new(m, "cov").is_ok());
        m[2 * 6 + 3] = 2.0;
        m[3 * 6 + 2] = 2.0;
        assert!(
            PoseCovariance::new(m, "cov")
                .unwrap_err()
                .to_string()
                .contains("not a covariance")
        );
        let mut m = [0.0; 36];
        m[5] = f64::NAN;
        assert!(
            PoseCovariance::new(m, "cov")
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
    }
}

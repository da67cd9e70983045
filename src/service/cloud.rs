//! Checks on clouds arriving from any front-end, before any work is done.

use crate::error::{Error, Result};

/// A validated incoming cloud: points in the sensor frame (m), stamp (ns) and
/// the optional `map_from_sensor` pose.
pub type CloudParts = (Vec<[f32; 3]>, u64, Option<nalgebra::Isometry3<f64>>);

/// Validates a flat `x, y, z, x, y, z, ...` buffer (metres, sensor frame) and
/// returns it as points. Refuses empty, oversized or non-finite clouds with a
/// message naming `field` and the first offending point.
pub fn points_from_flat(xyz: &[f32], field: &str, max_points: usize) -> Result<Vec<[f32; 3]>> {
    if !xyz.len().is_multiple_of(3) {
        return Err(Error::invalid(
            field,
            format!(
                "holds {} floats, not a multiple of 3 (x, y, z per point)",
                xyz.len()
            ),
        ));
    }
    let points: Vec<[f32; 3]> = xyz.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    check_points(&points, field, max_points)?;
    Ok(points)
}

/// Validates points: at least one, at most `max_points`, all finite.
pub fn check_points(points: &[[f32; 3]], field: &str, max_points: usize) -> Result<()> {
    if points.is_empty() {
        return Err(Error::invalid(
            field,
            "is empty: a cloud needs at least one point",
        ));
    }
    if points.len() > max_points {
        return Err(Error::ResourceExhausted {
            what: format!(
                "`{field}` has {} points, over the limit of {max_points} (limits.max_points)",
                points.len()
            ),
        });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        let bad = points
            .iter()
            .filter(|p| !p.iter().all(|v| v.is_finite()))
            .count();
        return Err(Error::invalid(
            field,
            format!(
                "point {i} is {:?}: {bad} of {} points are NaN or infinite; remove them (e.g. no-return pixels of an organised cloud) before sending",
                points[i],
                points.len()
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_clouds_are_named() {
        assert!(
            points_from_flat(&[1.0, 2.0], "cloud.xyz_m", 10)
                .unwrap_err()
                .to_string()
                .contains("multiple of 3")
        );
        assert!(
            points_from_flat(&[], "cloud.xyz_m", 10)
                .unwrap_err()
                .to_string()
                .contains("empty")
        );
        let e = points_from_flat(&[0.0, 0.0, 0.0, f32::NAN, 1.0, 1.0], "cloud.xyz_m", 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("point 1") && e.contains("1 of 2"), "{e}");
        assert!(matches!(
            points_from_flat(&[0.0; 9], "c", 2),
            Err(Error::ResourceExhausted { .. })
        ));
    }
}

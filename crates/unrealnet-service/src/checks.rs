//! Checks of values as they enter the service: poses, inscribed radii,
//! inline map sizes.

use crate::config::LimitsConfig;
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use crate::query::{self, TravQuery};
use nalgebra::Isometry3;

/// Largest distance of a pose's quaternion norm from 1 that is accepted.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Refuses a pose (`map_from_sensor`) with non-finite values, a rotation that
/// is not a unit quaternion, or a position outside the world box
/// (`limits.world_box_m` on x and y, `limits.world_box_z_m` on z). Every pose
/// that enters the service (clouds, pose messages, predictions) passes here.
pub fn check_pose(p: Option<&Isometry3<f64>>, limits: &LimitsConfig) -> Result<()> {
    let Some(p) = p else { return Ok(()) };
    let field = "map_from_sensor";
    if !p
        .translation
        .vector
        .iter()
        .chain(p.rotation.coords.iter())
        .all(|v| v.is_finite())
    {
        return Err(Error::invalid(field, "has NaN or infinite values"));
    }
    let norm = p.rotation.coords.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::invalid(
            field,
            format!(
                "rotation quaternion has norm {norm:.6}, expected 1 within {QUATERNION_NORM_TOLERANCE}"
            ),
        ));
    }
    let t = p.translation.vector;
    for (axis, v, half, key) in [
        ("x", t.x, limits.world_box_m, "world_box_m"),
        ("y", t.y, limits.world_box_m, "world_box_m"),
        ("z", t.z, limits.world_box_z_m, "world_box_z_m"),
    ] {
        if v.abs() > half {
            return Err(Error::invalid(
                format!("{field}.{axis}_m"),
                format!(
                    "{v:e} m is outside the world box of +-{half} m (limits.{key}); a pose that far out is a bug or an attack, not a robot"
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses an inline map of more cells than `limits.max_inline_map_cells`
/// (run before anything of that size is allocated).
pub fn check_inline_cells(cells: usize, field: &str, limits: &LimitsConfig) -> Result<()> {
    if cells > limits.max_inline_map_cells {
        return Err(Error::ResourceExhausted {
            what: format!(
                "`{field}` declares a grid of {cells} cells, over the limit of {} cells (limits.max_inline_map_cells)",
                limits.max_inline_map_cells
            ),
        });
    }
    Ok(())
}

/// [`check_inscribed_radius`] for a query whose answer is inflated (Nav2
/// and occupancy encodings), on the grid it will be answered on.
pub(crate) fn check_query_radius(
    q: &TravQuery,
    grid: &GridSpec,
    limits: &LimitsConfig,
) -> Result<()> {
    if q.encoding() == query::Encoding::Probability {
        return Ok(());
    }
    let profile = q.profile();
    check_inscribed_radius(profile.inscribed_radius_m(), profile.name(), grid, limits)
}

/// Refuses an inscribed radius of more than `limits.max_inscribed_radius_cells`
/// cells of `grid` (the inflation's work grows with the radius in cells).
pub fn check_inscribed_radius(
    radius_m: Option<f64>,
    profile: &str,
    grid: &GridSpec,
    limits: &LimitsConfig,
) -> Result<()> {
    let Some(r) = radius_m else { return Ok(()) };
    let cells = r / grid.cell_size_m();
    let max = limits.max_inscribed_radius_cells;
    if cells.is_nan() || cells > max as f64 {
        return Err(Error::invalid(
            "inscribed_radius_m",
            format!(
                "{r} m (profile `{profile}`) is {cells:.0} cells of {} m on the queried map, over the limit of {max} cells (limits.max_inscribed_radius_cells)",
                grid.cell_size_m()
            ),
        ));
    }
    Ok(())
}

/// Builds a pose from `[x, y, z]` and a quaternion `[qx, qy, qz, qw]`,
/// refusing non-finite values and quaternions far from unit length.
pub fn pose_from_parts(field: &str, t: [f64; 3], q: [f64; 4]) -> Result<Isometry3<f64>> {
    if !t.iter().chain(q.iter()).all(|v| v.is_finite()) {
        return Err(Error::invalid(field, "has NaN or infinite values"));
    }
    let quat = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
    let norm = quat.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::invalid(
            field,
            format!(
                "rotation quaternion has norm {norm:.6}, expected 1 within {QUATERNION_NORM_TOLERANCE} (qx, qy, qz, qw)"
            ),
        ));
    }
    Ok(Isometry3::from_parts(
        nalgebra::Translation3::new(t[0], t[1], t[2]),
        nalgebra::UnitQuaternion::from_quaternion(quat),
    ))
}

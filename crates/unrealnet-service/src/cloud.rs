//! Checks on clouds arriving from any front-end, before any work is done.
//!
//! A front-end turns what it received into a [`ValidatedCloud`] once, at the
//! boundary; the service, its queue and the model take only that type and
//! never check the points or the pose again.

use crate::config::LimitsConfig;
use crate::core::pose_covariance::PoseCovariance;
use crate::error::{Error, Result};
use nalgebra::Isometry3;

/// A cloud that passed every check: 1 to `limits.max_points` finite points
/// in the sensor frame (m; x forward, y left, z up), its stamp (ns), and, if
/// the message carried one, a `map_from_sensor` pose that
/// [`super::check_pose`] accepted, with that pose's covariance if it came
/// with one. Built only by [`ValidatedCloud::new`] and
/// [`ValidatedCloud::from_flat`].
#[derive(Debug, Clone)]
pub struct ValidatedCloud {
    points: Vec<[f32; 3]>,
    stamp_ns: u64,
    map_from_sensor: Option<Isometry3<f64>>,
    map_from_sensor_covariance: Option<PoseCovariance>,
    /// The mount resolved by the front-end (ROS 2: the cloud's frame in
    /// the robot's base frame); `None`: none resolved (identity for the pose).
    base_from_sensor: Option<Isometry3<f64>>,
}

impl ValidatedCloud {
    /// Checks `points` (errors name `field`) and the pose against `limits`.
    pub fn new(
        points: Vec<[f32; 3]>,
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
        field: &str,
        limits: &LimitsConfig,
    ) -> Result<Self> {
        check_count(points.len(), field, limits.max_points)?;
        Self::checked_count(points, stamp_ns, map_from_sensor, field, limits)
    }

    /// [`ValidatedCloud::new`] for points whose count was checked already.
    fn checked_count(
        points: Vec<[f32; 3]>,
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
        field: &str,
        limits: &LimitsConfig,
    ) -> Result<Self> {
        check_finite(&points, field)?;
        super::check_pose(map_from_sensor.as_ref(), limits)?;
        Ok(Self {
            points,
            stamp_ns,
            map_from_sensor,
            map_from_sensor_covariance: None,
            base_from_sensor: None,
        })
    }

    /// [`ValidatedCloud::new`] over a flat `x, y, z, x, y, z, ...` buffer.
    pub fn from_flat(
        xyz: &[f32],
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
        field: &str,
        limits: &LimitsConfig,
    ) -> Result<Self> {
        let points = points_from_flat(xyz, field, limits.max_points)?;
        Self::checked_count(points, stamp_ns, map_from_sensor, field, limits)
    }

    /// The points, sensor frame, m.
    pub fn points(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// Acquisition time, ns.
    pub fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }

    /// The pose the message carried, if any.
    pub fn map_from_sensor(&self) -> Option<&Isometry3<f64>> {
        self.map_from_sensor.as_ref()
    }

    /// The covariance of [`Self::map_from_sensor`], if the message carried
    /// one (ROS order, map axes; [`PoseCovariance`]).
    pub fn map_from_sensor_covariance(&self) -> Option<&PoseCovariance> {
        self.map_from_sensor_covariance.as_ref()
    }

    /// The cloud with the covariance of its own pose (`None`: none, the
    /// cloud as it was). A covariance needs the pose it is of: on a cloud
    /// without `map_from_sensor` it is refused, naming `field`.
    pub fn with_pose_covariance(
        mut self,
        covariance: Option<PoseCovariance>,
        field: &str,
    ) -> Result<Self> {
        if covariance.is_some() && self.map_from_sensor.is_none() {
            return Err(Error::invalid(
                field,
                "is given without map_from_sensor: a covariance is of the pose the message carries; \
                 send the pose with it, or give the covariance with the robot's pose messages",
            ));
        }
        self.map_from_sensor_covariance = covariance;
        Ok(self)
    }

    /// The sensor's mount on the robot, for clouds whose pose is looked up
    /// in the robot's pose messages (ROS odometry is of the base): the scan's
    /// pose is then `map_from_base(stamp) * base_from_sensor`. Identity
    /// unless set with [`ValidatedCloud::with_base_from_sensor`].
    pub fn base_from_sensor(&self) -> Isometry3<f64> {
        self.base_from_sensor.unwrap_or_else(Isometry3::identity)
    }

    /// The mount the front-end resolved for this cloud (ROS 2 clouds: from
    /// the robot's TF tree or the config), `None` when it resolved none
    /// (unrealnet protobuf clouds, whose pose is the sensor's own).
    pub fn resolved_base_from_sensor(&self) -> Option<&Isometry3<f64>> {
        self.base_from_sensor.as_ref()
    }

    /// The cloud with its sensor's mount (see [`Self::base_from_sensor`]),
    /// checked like a pose.
    pub fn with_base_from_sensor(
        mut self,
        base_from_sensor: Isometry3<f64>,
        limits: &LimitsConfig,
    ) -> Result<Self> {
        super::check_pose(Some(&base_from_sensor), limits)
            .map_err(|e| Error::invalid("base_from_sensor", e.to_string()))?;
        self.base_from_sensor = Some(base_from_sensor);
        Ok(self)
    }
}

/// A flat `x, y, z, x, y, z, ...` buffer (metres, sensor frame) as points:
/// refused when it is not whole points, empty or over `max_points` (before
/// anything is allocated), errors naming `field`. Finiteness is checked once,
/// by [`ValidatedCloud`].
fn points_from_flat(xyz: &[f32], field: &str, max_points: usize) -> Result<Vec<[f32; 3]>> {
    if !xyz.len().is_multiple_of(3) {
        return Err(Error::invalid(
            field,
            format!(
                "holds {} floats, not a multiple of 3 (x, y, z per point)",
                xyz.len()
            ),
        ));
    }
    check_count(xyz.len() / 3, field, max_points)?;
    Ok(xyz.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// Validates points: at least one, at most `max_points`, all finite.
pub fn check_points(points: &[[f32; 3]], field: &str, max_points: usize) -> Result<()> {
    check_count(points.len(), field, max_points)?;
    check_finite(points, field)
}

/// At least one point, at most `max_points`.
fn check_count(n: usize, field: &str, max_points: usize) -> Result<()> {
    if n == 0 {
        return Err(Error::invalid(
            field,
            "is empty: a cloud needs at least one point",
        ));
    }
    if n > max_points {
        return Err(Error::ResourceExhausted {
            what: format!(
                "`{field}` has {n} points, over the limit of {max_points} (limits.max_points)"
            ),
        });
    }
    Ok(())
}

/// Every coordinate finite; the error names the first bad point.
fn check_finite(points: &[[f32; 3]], field: &str) -> Result<()> {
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

/// Reads a cloud, refusing (or with `drop` removing and counting) NaN points.
pub fn read_points(
    path: &std::path::Path,
    format: Option<unrealnet_core::io::CloudFormat>,
    drop: bool,
) -> Result<(Vec<[f32; 3]>, usize)> {
    let mut cloud = unrealnet_core::io::read_cloud(path, format)?;
    let dropped = if drop { cloud.remove_nonfinite() } else { 0 };
    check_points(cloud.xyz(), &path.display().to_string(), usize::MAX)?;
    Ok((cloud.into_xyz(), dropped))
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
        // finiteness is the checked cloud's (once, after the reshape)
        let limits = LimitsConfig::default();
        let flat = [0.0, 0.0, 0.0, f32::NAN, 1.0, 1.0];
        let e = ValidatedCloud::from_flat(&flat, 0, None, "cloud.xyz_m", &limits)
            .unwrap_err()
            .to_string();
        assert!(e.contains("point 1") && e.contains("1 of 2"), "{e}");
        assert!(matches!(
            points_from_flat(&[0.0; 9], "c", 2),
            Err(Error::ResourceExhausted { .. })
        ));
    }
}

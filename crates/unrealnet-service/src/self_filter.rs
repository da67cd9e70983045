//! The per-robot self filter: points of a robot's own body and legs (or a
//! vehicle's roof, mirrors and bonnet) are dropped before the model, so that
//! neither the network nor the fusion's ray casting ever sees them.
//!
//! A robot's `self_filter` (`[robot_defaults]`, `[robots.NAME]`; see
//! [`crate::config::SelfBox`]) is a list of axis-aligned boxes in its
//! **base frame** (x forward, y left, z up, metres). Each point of a cloud
//! (sensor frame) is taken into the base frame with the cloud's
//! `base_from_sensor` and dropped when it lies inside any box (bounds
//! included). `base_from_sensor` is:
//!
//! * for ROS 2 clouds, the mount the ROS front-end resolved for the cloud's
//!   frame (the robot's /tf_static or /tf, else the configured
//!   `base_from_sensor`; docs/ros2.md, "Extrinsics"), the same transform the
//!   cloud's pose is composed with;
//! * for unrealnet protobuf clouds (gRPC, HTTP, Zenoh `RobotCloud`), whose
//!   pose is the sensor's own (`map_from_sensor`, or the robot's
//!   `RobotPose`), the robot's configured `base_from_sensor` (its
//!   `sensor_frame` is not checked: these clouds name no frame), identity
//!   when none is configured: the boxes are then in the sensor frame.
//!
//! It runs in the robot's worker ([`super::Service`]'s scan pipeline), the
//! one place every ingest path's scan goes through, before inference; the
//! points kept are what the model and the fusion's rays get. A cloud all of
//! whose points are inside the filter is refused ([`Error::Invalid`], counted
//! in `scans_rejected` like other refusals). Dropped points are counted per
//! robot in `unrealnet_self_filtered_points_total{robot}`. Stateless
//! predictions (`PredictFeatures`, `POST /v1/predict`) name no robot and are
//! not filtered.

use crate::config::SelfBox;
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Vector3};
use std::borrow::Cow;

/// What [`apply`] kept of a cloud.
#[derive(Debug)]
pub struct Filtered<'a> {
    /// The points outside every box, sensor frame, m, in their order.
    pub points: Cow<'a, [[f32; 3]]>,
    /// How many points were dropped.
    pub removed: usize,
}

/// Drops the points of `points_sensor` (sensor frame, m) that
/// `base_from_sensor` puts inside any of `boxes` (base frame, m). No boxes:
/// the points as they are, borrowed. All dropped: an error naming
/// `field` (the robot's `self_filter`) and the count.
pub fn apply<'a>(
    points_sensor: &'a [[f32; 3]],
    boxes: &[SelfBox],
    base_from_sensor: &Isometry3<f64>,
    field: &str,
) -> Result<Filtered<'a>> {
    if boxes.is_empty() {
        return Ok(Filtered {
            points: Cow::Borrowed(points_sensor),
            removed: 0,
        });
    }
    // f32 is exact enough here: mounts are within 10 m and boxes within
    // 100 m of the base, so a point's base coordinates are off by < 10 µm.
    let r: Matrix3<f32> = base_from_sensor
        .rotation
        .to_rotation_matrix()
        .matrix()
        .cast();
    let t: Vector3<f32> = base_from_sensor.translation.vector.cast();
    let boxes: Vec<([f32; 3], [f32; 3])> = boxes
        .iter()
        .map(|b| (b.min_m.map(|v| v as f32), b.max_m.map(|v| v as f32)))
        .collect();
    let inside = |p: &[f32; 3]| {
        let q = r * Vector3::new(p[0], p[1], p[2]) + t;
        boxes.iter().any(|(lo, hi)| {
            lo[0] <= q.x
                && q.x <= hi[0]
                && lo[1] <= q.y
                && q.y <= hi[1]
                && lo[2] <= q.z
                && q.z <= hi[2]
        })
    };
    let kept: Vec<[f32; 3]> = points_sensor
        .iter()
        .filter(|p| !inside(p))
        .copied()
        .collect();
    let removed = points_sensor.len() - kept.len();
    if kept.is_empty() {
        return Err(Error::invalid(
            field,
            format!(
                "all {removed} points of the cloud lie inside the robot's self filter ({} boxes in its base frame): nothing is left to map; check the boxes and the sensor's mount",
                boxes.len()
            ),
        ));
    }
    Ok(Filtered {
        points: Cow::Owned(kept),
        removed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn body() -> SelfBox {
        SelfBox {
            min_m: [-0.5, -0.3, -0.7],
            max_m: [0.5, 0.3, 0.2],
        }
    }

    #[test]
    fn points_inside_a_box_of_the_base_frame_are_dropped_after_the_mount() {
        // the sensor 0.3 m ahead of and 0.5 m above the base, yawed 90
        // degrees left: its x axis is the base's y axis
        let mount = Isometry3::from_parts(
            Translation3::new(0.3, 0.0, 0.5),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let pts = [
            // base (0.3, 0, 0): inside
            [0.0, 0.0, -0.5],
            // base (0.3, 0.2, 0.1): inside
            [0.2, 0.0, -0.4],
            // base (0.3, 1.0, 0): outside on y
            [1.0, 0.0, -0.5],
            // base (0.3 + 0.3, 0, 0) = (0.6, 0, 0): outside on x (by the mount's x)
            [0.0, -0.3, -0.5],
            // base (0.3, 0, -0.9): under the box
            [0.0, 0.0, -1.4],
        ];
        let f = apply(&pts, &[body()], &mount, "robots.r.self_filter").unwrap();
        assert_eq!(f.removed, 2);
        assert_eq!(&*f.points, &pts[2..]);
        // without the mount the same points are other points of the base
        let f = apply(&pts, &[body()], &Isometry3::identity(), "f").unwrap();
        assert_eq!(f.removed, 3, "{:?}", f.points);
    }

    #[test]
    fn no_boxes_borrows_and_all_inside_is_refused_with_the_count() {
        let pts = [[0.0f32, 0.0, 0.0], [0.1, 0.1, 0.1]];
        let f = apply(&pts, &[], &Isometry3::identity(), "f").unwrap();
        assert!(matches!(f.points, Cow::Borrowed(_)) && f.removed == 0);
        let e = apply(
            &pts,
            &[body()],
            &Isometry3::identity(),
            "robots.r.self_filter",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("robots.r.self_filter") && e.contains("all 2 points"),
            "{e}"
        );
    }
}

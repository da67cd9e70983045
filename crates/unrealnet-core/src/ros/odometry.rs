//! `nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseStamped` and
//! `geometry_msgs/msg/PoseWithCovarianceStamped` to poses.
//!
//! A `geometry_msgs/Pose` is a position (metres) and an orientation
//! quaternion (x, y, z, w) of the body in `header.frame_id`, so it is the
//! transform `frame_from_body`: `p_frame = pose * p_body`. The decoders
//! refuse a non-finite position or orientation, and a quaternion whose norm
//! is further than [`QUATERNION_NORM_TOLERANCE`] from 1; nearer ones are
//! normalised. Covariances and twists are passed through unchecked by the
//! decoders; [`pose_covariance`] reads a pose covariance by the ROS
//! conventions (all zero: not filled in; a negative first element: unknown)
//! and checks the rest.

use super::Header;
use super::cdr::CdrReader;
use crate::error::{Error, Result};
use crate::pose_covariance::PoseCovariance;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// ROS type name of [`Odometry`], also the `path` of its errors.
pub const ODOMETRY_TYPE: &str = "nav_msgs/msg/Odometry";
/// ROS type name of [`PoseStamped`], also the `path` of its errors.
pub const POSE_STAMPED_TYPE: &str = "geometry_msgs/msg/PoseStamped";
/// ROS type name of [`PoseWithCovarianceStamped`], also the `path` of its
/// errors.
pub const POSE_WITH_COVARIANCE_STAMPED_TYPE: &str = "geometry_msgs/msg/PoseWithCovarianceStamped";
/// Bytes of a pose covariance in CDR (36 f64, no alignment after a pose).
const COVARIANCE_BYTES: usize = 36 * 8;
/// Largest accepted `|‖q‖ - 1|` for an orientation quaternion.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A decoded `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// `header.stamp` in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the fixed frame of the pose (`map`, `odom`, ...).
    pub frame_id: String,
    /// `child_frame_id`: the body frame (`base_link`, ...), also the frame of
    /// the twist.
    pub child_frame_id: String,
    /// The pose: `p_frame_id = map_from_child * p_child_frame_id`, metres.
    pub map_from_child: Isometry3<f64>,
    /// Row-major 6x6 pose covariance over (x, y, z, rotation about x, y, z),
    /// m² and rad², as sent.
    pub pose_covariance: [f64; 36],
    /// Linear velocity in `child_frame_id`, m/s, as sent.
    pub linear_velocity: Vector3<f64>,
    /// Angular velocity in `child_frame_id`, rad/s, as sent.
    pub angular_velocity: Vector3<f64>,
    /// Row-major 6x6 twist covariance, as sent.
    pub twist_covariance: [f64; 36],
}

/// A decoded `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped {
    /// `header.stamp` in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the frame the pose is given in.
    pub frame_id: String,
    /// The pose of the body: `p_frame_id = map_from_body * p_body`, metres.
    pub map_from_body: Isometry3<f64>,
}

/// A decoded `geometry_msgs/msg/PoseWithCovarianceStamped` (what AMCL and
/// many localisers publish).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped {
    /// `header.stamp` in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the frame the pose is given in.
    pub frame_id: String,
    /// The pose of the body: `p_frame_id = map_from_body * p_body`, metres.
    pub map_from_body: Isometry3<f64>,
    /// Row-major 6x6 pose covariance over (x, y, z, rotation about the
    /// fixed x, y, z axes of `frame_id`), m², m·rad and rad², as sent.
    pub pose_covariance: [f64; 36],
}

/// Decodes a Zenoh payload (encapsulation header + CDR) holding a
/// `nav_msgs/msg/Odometry`.
pub fn decode_odometry(payload: &[u8]) -> Result<Odometry> {
    let mut r = CdrReader::new(payload, ODOMETRY_TYPE)?;
    let header = Header::read(&mut r)?;
    let child_frame_id = r.string("child_frame_id")?;
    let map_from_child = read_pose(&mut r, "pose.pose")?;
    let pose_covariance = r.f64_array::<36>("pose.covariance")?;
    let linear_velocity = read_vector3(&mut r, "twist.twist.linear")?;
    let angular_velocity = read_vector3(&mut r, "twist.twist.angular")?;
    let twist_covariance = r.f64_array::<36>("twist.covariance")?;
    Ok(Odometry {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        child_frame_id,
        map_from_child,
        pose_covariance,
        linear_velocity,
        angular_velocity,
        twist_covariance,
    })
}

/// Decodes a Zenoh payload (encapsulation header + CDR) holding a
/// `geometry_msgs/msg/PoseStamped`.
pub fn decode_pose_stamped(payload: &[u8]) -> Result<PoseStamped> {
    let mut r = CdrReader::new(payload, POSE_STAMPED_TYPE)?;
    let header = Header::read(&mut r)?;
    let map_from_body = read_pose(&mut r, "pose")?;
    Ok(PoseStamped {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        map_from_body,
    })
}

/// Decodes a Zenoh payload (encapsulation header + CDR) holding a
/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub fn decode_pose_with_covariance_stamped(payload: &[u8]) -> Result<PoseWithCovarianceStamped> {
    let mut r = CdrReader::new(payload, POSE_WITH_COVARIANCE_STAMPED_TYPE)?;
    let header = Header::read(&mut r)?;
    let map_from_body = read_pose(&mut r, "pose.pose")?;
    let pose_covariance = r.f64_array::<36>("pose.covariance")?;
    Ok(PoseWithCovarianceStamped {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        map_from_body,
        pose_covariance,
    })
}

/// Decodes a pose topic whose key does not name its type (a
/// zenoh-bridge-ros2dds key such as `robot1/pose`): a `PoseStamped` (its
/// covariance returned as all zero: none) when the payload ends with the
/// pose (up to 7 bytes of padding), a `PoseWithCovarianceStamped` when it
/// goes on for the 36 f64 of a covariance. The two share their layout up to
/// the end of the pose, so the length tells them apart; anything in between
/// is refused.
pub fn decode_pose_untyped(payload: &[u8]) -> Result<PoseWithCovarianceStamped> {
    let mut r = CdrReader::new(payload, POSE_STAMPED_TYPE)?;
    let header = Header::read(&mut r)?;
    let map_from_body = read_pose(&mut r, "pose")?;
    let pose_covariance = match r.remaining() {
        0..8 => [0.0; 36],
        COVARIANCE_BYTES.. => r.f64_array::<36>("pose.covariance")?,
        n => {
            return Err(r.error(
                "pose.covariance",
                format!(
                    "the end of a {POSE_STAMPED_TYPE} or the {COVARIANCE_BYTES}-byte covariance of a \
                     {POSE_WITH_COVARIANCE_STAMPED_TYPE}, got {n} bytes"
                ),
            ));
        }
    };
    Ok(PoseWithCovarianceStamped {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        map_from_body,
        pose_covariance,
    })
}

/// A ROS message's pose covariance (`field` names it in errors, e.g.
/// `nav_msgs/msg/Odometry.pose.covariance`), read by the ROS conventions:
/// `None` when it was not filled in (all 36 values zero, as many drivers
/// send it) or is marked unknown (a negative first diagonal element, e.g.
/// `-1`); otherwise checked as [`PoseCovariance::new`] (a NaN or infinite
/// value, a negative variance, an asymmetric matrix or a correlation
/// larger than its variances allow are refused).
pub fn pose_covariance(m: &[f64; 36], field: &str) -> Result<Option<PoseCovariance>> {
    if m.iter().all(|&v| v == 0.0) || (m[0].is_finite() && m[0] < 0.0) {
        return Ok(None);
    }
    PoseCovariance::new(*m, field).map(Some)
}

/// Reads a `geometry_msgs/Vector3` (three f64).
fn read_vector3(r: &mut CdrReader<'_>, field: &str) -> Result<Vector3<f64>> {
    let x = r.f64(&format!("{field}.x"))?;
    let y = r.f64(&format!("{field}.y"))?;
    let z = r.f64(&format!("{field}.z"))?;
    Ok(Vector3::new(x, y, z))
}

/// Reads a `geometry_msgs/Pose` named `field` and checks it (see the module
/// documentation).
fn read_pose(r: &mut CdrReader<'_>, field: &str) -> Result<Isometry3<f64>> {
    read_isometry(r, field, "position", "orientation")
}

/// Reads a point or vector named `{field}.{translation}` and a quaternion
/// `{field}.{rotation}` (x, y, z, w), as in `geometry_msgs/Pose` and
/// `geometry_msgs/Transform`: every value finite, the quaternion's norm
/// within [`QUATERNION_NORM_TOLERANCE`] of 1 (then normalised).
pub(crate) fn read_isometry(
    r: &mut CdrReader<'_>,
    field: &str,
    translation: &str,
    rotation: &str,
) -> Result<Isometry3<f64>> {
    let mut v = [0.0; 7];
    let names = ["x", "y", "z"]
        .map(|a| (translation, a))
        .into_iter()
        .chain(["x", "y", "z", "w"].map(|a| (rotation, a)));
    for (slot, (part, axis)) in v.iter_mut().zip(names) {
        let place = format!("{field}.{part}.{axis}");
        *slot = r.f64(&place)?;
        if !slot.is_finite() {
            return Err(r.value_error(&place, format!("a finite number, got {slot}")));
        }
    }
    let [px, py, pz, qx, qy, qz, qw] = v;
    let q = Quaternion::new(qw, qx, qy, qz);
    let norm = q.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::format(
            r.msg_type(),
            format!("{field}.{rotation}"),
            format!(
                "a unit quaternion (norm within {QUATERNION_NORM_TOLERANCE} of 1), got \
                 (x {qx}, y {qy}, z {qz}, w {qw}) of norm {norm}"
            ),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(px, py, pz),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_pose_covariance_conventions() {
        let field = "nav_msgs/msg/Odometry.pose.covariance";
        // not filled in, unknown: none
        assert_eq!(pose_covariance(&[0.0; 36], field).unwrap(), None);
        let mut m = [0.0; 36];
        m[0] = -1.0;
        assert_eq!(pose_covariance(&m, field).unwrap(), None);
        // a real one
        let mut m = [0.0; 36];
        for k in 0..6 {
            m[k * 7] = 0.01 * (k + 1) as f64;
        }
        let c = pose_covariance(&m, field).unwrap().unwrap();
        assert_eq!(c.as_array(), &m);
        // NaN, a negative variance past the first, asymmetry: refused, named
        for bad in [
            (3, f64::NAN),
            (0, f64::NEG_INFINITY),
            (14, -0.5),
            (1, 0.001),
        ] {
            let mut b = m;
            b[bad.0] = bad.1;
            let e = pose_covariance(&b, field).unwrap_err().to_string();
            assert!(e.contains(field), "{bad:?}: {e}");
        }
    }
}

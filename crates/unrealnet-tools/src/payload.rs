//! What the simulated robots publish: `RobotCloud` payloads on a circular
//! path, in the service's default key space.

use prost::Message;
use unrealnet_proto::pb;

/// The service's default `zenoh.key_prefix`.
pub const KEY_PREFIX: &str = "unrealnet";
/// Radius of each robot's circular path, m.
const PATH_RADIUS_M: f64 = 5.0;
/// Walking speed along it, m/s (slow: the map scrolls a cell now and then).
const SPEED_M_S: f64 = 0.5;
/// The points as an encoded `RobotCloud` (nothing else set), built once.
pub fn points_payload(points: &[[f32; 3]]) -> Vec<u8> {
    pb::RobotCloud {
        cloud: Some(pb::PointCloud {
            xyz_m: points.iter().flatten().copied().collect(),
            ..Default::default()
        }),
        ..Default::default()
    }
    .encode_to_vec()
}

/// One scan's `RobotCloud`: the points' encoding followed by the robot id,
/// stamp and pose. Protobuf merges concatenated messages (the `cloud`
/// fields are merged field by field), so the points are copied, not
/// re-encoded.
pub fn scan_payload(
    points: &[u8],
    robot_id: &str,
    stamp_ns: u64,
    pose: pb::Pose,
    sequence: u64,
) -> Vec<u8> {
    let rest = pb::RobotCloud {
        robot_id: robot_id.into(),
        cloud: Some(pb::PointCloud {
            xyz_m: Vec::new(),
            stamp_ns,
            frame_id: "load_lidar".into(),
        }),
        map_from_sensor: Some(pose),
        sequence,
        ..Default::default()
    };
    let mut bytes = Vec::with_capacity(points.len() + rest.encoded_len());
    bytes.extend_from_slice(points);
    bytes.extend(rest.encode_to_vec());
    bytes
}

/// Robot `index`'s sensor pose `t_s` s into the run: on a circle of
/// [`PATH_RADIUS_M`] at [`SPEED_M_S`], facing along it, level.
pub fn path_pose(index: usize, t_s: f64) -> pb::Pose {
    let theta = index as f64 * 0.7 + SPEED_M_S / PATH_RADIUS_M * t_s;
    let half_yaw = (theta + std::f64::consts::FRAC_PI_2) / 2.0;
    pb::Pose {
        x_m: PATH_RADIUS_M * theta.cos(),
        y_m: PATH_RADIUS_M * theta.sin(),
        z_m: 0.0,
        qx: 0.0,
        qy: 0.0,
        qz: half_yaw.sin(),
        qw: half_yaw.cos(),
    }
}

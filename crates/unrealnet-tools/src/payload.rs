//! What the simulated robots publish: `RobotCloud` payloads on a circle or
//! an out-and-back walk, in the service's default key space (and, with
//! `--zenoh-listeners`, the cost maps they listen to).

use crate::error::{Error, Result};
use prost::Message;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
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
    let rest = scan_fields(robot_id, stamp_ns, pose, sequence);
    let mut bytes = Vec::with_capacity(points.len() + rest.len());
    bytes.extend_from_slice(points);
    bytes.extend(rest);
    bytes
}

/// [`scan_payload`] as Zenoh bytes in two slices, the shared points
/// (refcounted, not copied) and the scan's own fields: a simulated robot
/// then spends no copy of its 1.7 MB cloud per scan on the cores it shares
/// with the service under test.
pub fn scan_zbytes(
    points: &bytes::Bytes,
    robot_id: &str,
    stamp_ns: u64,
    pose: pb::Pose,
    sequence: u64,
) -> zenoh::bytes::ZBytes {
    let mut w = zenoh::bytes::ZBytes::writer();
    w.append(points.clone().into());
    w.append(scan_fields(robot_id, stamp_ns, pose, sequence).into());
    w.finish()
}

/// The encoded `RobotCloud` fields of one scan but its points.
fn scan_fields(robot_id: &str, stamp_ns: u64, pose: pb::Pose, sequence: u64) -> Vec<u8> {
    pb::RobotCloud {
        robot_id: robot_id.into(),
        cloud: Some(pb::PointCloud {
            xyz_m: Vec::new(),
            stamp_ns,
            frame_id: "load_lidar".into(),
        }),
        map_from_sensor: Some(pose),
        sequence,
        ..Default::default()
    }
    .encode_to_vec()
}

/// A simulated robot's clock: a tick every `1 / hz` s, the first `phase`
/// after now; a tick missed under load is skipped, not made up.
pub(crate) fn scan_ticker(hz: f64, phase: std::time::Duration) -> tokio::time::Interval {
    let mut tick = tokio::time::interval_at(
        (std::time::Instant::now() + phase).into(),
        std::time::Duration::from_secs_f64(1.0 / hz),
    );
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tick
}

/// The path the simulated robots walk (map frame, x forward, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Path {
    /// A circle of [`PATH_RADIUS_M`] at [`SPEED_M_S`] (the window scrolls a
    /// little; nothing leaves it for long).
    Circle,
    /// Out and back along a straight leg from the origin, robot `index`'s
    /// leg heading `0.7 * index` rad: far past the window (its tiles spill)
    /// and back over what it mapped (they come back).
    Walk {
        /// Walking speed, m/s.
        speed_m_s: f64,
        /// Length of the leg, m.
        leg_m: f64,
    },
}

impl Path {
    /// Robot `index`'s sensor pose `t_s` s into the run, facing along the path.
    pub fn pose(self, index: usize, t_s: f64) -> pb::Pose {
        match self {
            Path::Circle => path_pose(index, t_s),
            Path::Walk { speed_m_s, leg_m } => {
                let heading = index as f64 * 0.7;
                let along = (speed_m_s * t_s).rem_euclid(2.0 * leg_m);
                let (s, yaw) = if along <= leg_m {
                    (along, heading)
                } else {
                    (2.0 * leg_m - along, heading + std::f64::consts::PI)
                };
                level_pose(s * heading.cos(), s * heading.sin(), yaw)
            }
        }
    }

    /// Seconds to go once round the path (the circle, or out and back):
    /// after it a robot maps no ground it has not mapped before.
    pub fn circuit_s(self) -> f64 {
        match self {
            Path::Circle => 2.0 * std::f64::consts::PI * PATH_RADIUS_M / SPEED_M_S,
            Path::Walk { speed_m_s, leg_m } => 2.0 * leg_m / speed_m_s,
        }
    }

    /// Metres walked in `t_s` s.
    pub fn distance_m(self, t_s: f64) -> f64 {
        match self {
            Path::Circle => SPEED_M_S * t_s,
            Path::Walk { speed_m_s, .. } => speed_m_s * t_s,
        }
    }
}

/// Robot `index`'s sensor pose `t_s` s into the run: on a circle of
/// [`PATH_RADIUS_M`] at [`SPEED_M_S`], facing along it, level.
pub fn path_pose(index: usize, t_s: f64) -> pb::Pose {
    let theta = index as f64 * 0.7 + SPEED_M_S / PATH_RADIUS_M * t_s;
    level_pose(
        PATH_RADIUS_M * theta.cos(),
        PATH_RADIUS_M * theta.sin(),
        theta + std::f64::consts::FRAC_PI_2,
    )
}

/// A level pose at `(x_m, y_m, 0)` in the map frame facing `yaw` rad
/// (about z, from x).
fn level_pose(x_m: f64, y_m: f64, yaw: f64) -> pb::Pose {
    let half_yaw = yaw / 2.0;
    pb::Pose {
        x_m,
        y_m,
        z_m: 0.0,
        qx: 0.0,
        qy: 0.0,
        qz: half_yaw.sin(),
        qw: half_yaw.cos(),
    }
}

/// Each robot's session subscribes to its own Zenoh cost map; the count of
/// maps received, and the subscribers (alive while held).
pub(crate) async fn listen_to_cost_maps(
    sessions: &[zenoh::Session],
    ids: &[String],
) -> Result<(Arc<AtomicU64>, Vec<zenoh::pubsub::Subscriber<()>>)> {
    let received = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::with_capacity(ids.len());
    for (session, id) in sessions.iter().zip(ids) {
        let n = received.clone();
        let sub = session
            .declare_subscriber(format!("{KEY_PREFIX}/robots/{id}/costmap"))
            .callback(move |_| {
                n.fetch_add(1, Ordering::Relaxed);
            })
            .await
            .map_err(|e| Error::internal("zenoh subscribe", e))?;
        subscribers.push(sub);
    }
    Ok((received, subscribers))
}

#[cfg(test)]
mod walk_tests {
    use super::*;

    #[test]
    fn after_one_circuit_every_robot_is_where_it_was() {
        let walk = Path::Walk {
            speed_m_s: 2.0,
            leg_m: 30.0,
        };
        for path in [Path::Circle, walk] {
            let t = path.circuit_s();
            for (i, s) in [(0, 3.0), (5, 11.5)] {
                let (a, b) = (path.pose(i, s), path.pose(i, s + t));
                assert!(
                    (a.x_m - b.x_m).abs() < 1e-9 && (a.y_m - b.y_m).abs() < 1e-9,
                    "{path:?}"
                );
                // and half a circuit on, somewhere else
                let c = path.pose(i, s + t / 2.0);
                assert!((a.x_m - c.x_m).hypot(a.y_m - c.y_m) > 1.0, "{path:?}");
            }
        }
    }

    #[test]
    fn a_walk_goes_out_along_its_heading_and_comes_back() {
        let walk = Path::Walk {
            speed_m_s: 2.0,
            leg_m: 100.0,
        };
        let out = walk.pose(1, 25.0);
        let (h, r) = (0.7f64, 50.0);
        assert!((out.x_m - r * h.cos()).abs() < 1e-9 && (out.y_m - r * h.sin()).abs() < 1e-9);
        let end = walk.pose(1, 50.0);
        assert!((end.x_m.hypot(end.y_m) - 100.0).abs() < 1e-9);
        let back = walk.pose(1, 75.0);
        assert!((back.x_m.hypot(back.y_m) - 50.0).abs() < 1e-9);
        // facing home on the way back: yaw = heading + pi
        let yaw = 2.0 * back.qz.atan2(back.qw);
        assert!(((yaw - h - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)).abs() < 1e-9);
        let home = walk.pose(1, 100.0);
        assert!(home.x_m.hypot(home.y_m) < 1e-9);
        assert_eq!(walk.distance_m(500.0), 1000.0);
    }
}

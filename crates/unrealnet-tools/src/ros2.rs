//! A simulated robot that publishes ROS 2 the way an rmw_zenoh node does
//! (`unrealnet loadtest --ros2`, `--ros2-robots N`): per scan a
//! `nav_msgs/msg/Odometry` (`odom` -> `base_link`, the robot's pose on its
//! path) and a `sensor_msgs/msg/PointCloud2` in `base_link` with the same
//! stamp, in CDR on the rmw_zenoh data keys of domain 0,
//! `0/{robot}/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_...` and
//! `0/{robot}/points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_...`, each
//! sample with rmw_zenoh's attachment (sequence number, source timestamp,
//! publisher gid).
//!
//! The service takes the robot id from the topic's namespace and the
//! cloud's pose from the odometry at its stamp (the cloud's frame is the
//! odometry's child frame: no mount). A ROS 2 cloud carries no sequence
//! number: what the service did with it is only in its counters (fused,
//! dropped, rejected) and in the gaps it sees between the stamps
//! (`scans_lost_in_transport`).

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use unrealnet_core::ros::{encode, rmw};
use unrealnet_proto::pb;
use zenoh::qos::CongestionControl;

/// The ROS 2 domain of the keys.
pub const DOMAIN_ID: u32 = 0;
/// The odometry's fixed frame.
pub const ODOM_FRAME: &str = "odom";
/// The robot's base frame: the odometry's child and the cloud's frame.
pub const BASE_FRAME: &str = "base_link";

/// The data keys of `robot`'s cloud and odometry topics.
pub fn keys(robot: &str) -> (String, String) {
    (
        rmw::data_key(DOMAIN_ID, &format!("{robot}/points"), &rmw::POINT_CLOUD2),
        rmw::data_key(DOMAIN_ID, &format!("{robot}/odom"), &rmw::ODOMETRY),
    )
}

/// A protobuf pose as an isometry.
pub fn isometry(p: &pb::Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.x_m, p.y_m, p.z_m),
        UnitQuaternion::from_quaternion(Quaternion::new(p.qw, p.qx, p.qy, p.qz)),
    )
}

/// A simulated robot publishing ROS 2 over its own Zenoh session.
pub struct Ros2Robot {
    /// Its session.
    pub session: zenoh::Session,
    /// The robot id (the topics' namespace).
    pub id: String,
    /// Its place in the fleet (phase on its path).
    pub index: usize,
    /// The cloud, in the base frame.
    pub points: Arc<Vec<[f32; 3]>>,
    /// Clouds published so far.
    pub published: Arc<AtomicU64>,
    /// What a put does when the link is congested.
    pub congestion: CongestionControl,
    /// The path it walks.
    pub path: crate::payload::Path,
}

impl Ros2Robot {
    /// An odometry and a cloud every `1 / hz` s, the first `phase` after
    /// now, until `until`; stamps increase.
    pub async fn run(self, hz: f64, phase: Duration, until: Instant) -> Result<()> {
        let (start, epoch_ns) = (Instant::now(), unix_ns());
        let (cloud_key, odom_key) = keys(&self.id);
        let cloud_gid = rmw::gid_of(&cloud_key);
        let odom_gid = rmw::gid_of(&odom_key);
        let mut tick = crate::payload::scan_ticker(hz, phase);
        let mut sequence: i64 = 0;
        loop {
            tick.tick().await;
            if Instant::now() >= until {
                return Ok(());
            }
            let t = start.elapsed();
            let stamp_ns = epoch_ns + t.as_nanos() as u64;
            let pose = isometry(&self.path.pose(self.index, t.as_secs_f64()));
            sequence += 1;
            let odom = encode::encode_odometry(stamp_ns, ODOM_FRAME, BASE_FRAME, &pose)?;
            let stamp = i64::try_from(stamp_ns).unwrap_or(i64::MAX);
            self.put(&odom_key, odom, rmw::attachment(sequence, stamp, odom_gid))
                .await?;
            let cloud = encode::encode_point_cloud2(stamp_ns, BASE_FRAME, &self.points)?;
            self.put(
                &cloud_key,
                cloud,
                rmw::attachment(sequence, stamp, cloud_gid),
            )
            .await?;
            self.published.fetch_add(1, Ordering::Relaxed);
        }
    }

    async fn put(
        &self,
        key: &str,
        bytes: Vec<u8>,
        attachment: [u8; rmw::ATTACHMENT_LEN],
    ) -> Result<()> {
        self.session
            .put(key, bytes)
            .attachment(attachment.to_vec())
            .congestion_control(self.congestion)
            .await
            .map_err(|e| Error::Unavailable {
                what: format!("zenoh put on `{key}`: {e}"),
            })
    }
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::payload::path_pose;
    use unrealnet_core::ros::keys::{TopicKind, TopicKinds, parse_key};
    use unrealnet_core::ros::{odometry, pointcloud2};

    #[test]
    fn keys_parse_as_the_robots_cloud_and_odometry() {
        let (cloud, odom) = keys("load-3");
        for (key, kind) in [(cloud, TopicKind::Cloud), (odom, TopicKind::Odometry)] {
            let k = parse_key(&key, None, &TopicKinds::default()).unwrap();
            assert_eq!(
                (k.robot.as_deref(), k.kind),
                (Some("load-3"), Some(kind)),
                "{key}"
            );
        }
    }

    #[test]
    fn messages_decode_with_the_pose_and_points() {
        let pose = isometry(&path_pose(2, 3.0));
        let odom = encode::encode_odometry(7, ODOM_FRAME, BASE_FRAME, &pose).unwrap();
        let o = odometry::decode_odometry(&odom).unwrap();
        assert_eq!((o.stamp_ns, o.child_frame_id.as_str()), (7, BASE_FRAME));
        assert!((o.map_from_child.translation.vector - pose.translation.vector).norm() < 1e-12);
        let points = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let cloud = encode::encode_point_cloud2(7, BASE_FRAME, &points).unwrap();
        let c = pointcloud2::decode(&cloud).unwrap();
        assert_eq!((c.stamp_ns, c.frame_id.as_str()), (7, BASE_FRAME));
        assert_eq!(c.cloud.xyz(), points);
    }
}

//! ROS 2 ingestion over Zenoh, without a ROS install: `sensor_msgs/PointCloud2`,
//! `nav_msgs/Odometry`, `geometry_msgs/PoseStamped` and
//! `geometry_msgs/PoseWithCovarianceStamped` in CDR, from rmw_zenoh keys (any
//! domain, any type hash) and from zenoh-bridge-ros2dds keys (bare topic
//! names; the kind comes from the topic name, [`TopicKinds`]). Decoding is
//! [`crate::ros`].
//!
//! The robot id is the topic's namespace (`robot1` for `/robot1/points`),
//! or `zenoh.ros_default_robot` for a topic without one. Odometry is the
//! pose of the robot's base (`child_frame_id`, e.g. `base_link`); a cloud's
//! pose is the odometry interpolated at its stamp times the sensor's mount,
//! `map_from_base(stamp) * base_from_sensor`, the mount looked up from the
//! cloud's `header.frame_id` in the robot's /tf_static and /tf
//! (`tf2_msgs/msg/TFMessage`) or its configured `base_from_sensor`
//! ([`Service::base_from_sensor`]). Organised clouds carry NaN for
//! pixels without a return: those points are removed and counted
//! (`unrealnet_ros_nonfinite_points_removed_total`), every other problem
//! refuses the message.
//!
//! Pose covariances (Odometry's `pose.covariance`, PoseWithCovarianceStamped's)
//! are read by the ROS conventions ([`odometry::pose_covariance`]: all zero
//! or a negative first element is none) and travel with the pose: the
//! clouds that take it get less certain heights. A NaN, infinite or
//! otherwise invalid covariance refuses the message (counted as a rejected
//! message of the robot, like any other refusal). Over a bridge key (no type
//! name) a `pose` topic may carry either PoseStamped or
//! PoseWithCovarianceStamped ([`odometry::decode_pose_untyped`]).

use crate::core::pose_covariance::PoseCovariance;
use crate::error::{Error, Result};
use crate::ros::keys::{KeyShape, TopicKind, TopicKinds, parse_key};
use crate::ros::{odometry, pointcloud2, tf};
use crate::service::Service;
use crate::service::sender::Sender;
use std::sync::Arc;

/// The default topic names, subscribed to with a namespace (the robot) or
/// without (`zenoh.ros_default_robot`).
pub const DEFAULT_TOPICS: [&str; 9] = [
    "points",
    "cloud",
    "odom",
    "odometry",
    "pose",
    "pose_with_covariance",
    "amcl_pose",
    "tf",
    "tf_static",
];

/// Key expressions subscribed to: rmw_zenoh's typed keys and the bridge's
/// bare topics for the default topic names.
pub fn subscriptions() -> Vec<String> {
    let mut keys: Vec<String> = TopicKind::ALL
        .iter()
        .map(|k| format!("*/**/{}/*", k.dds_type()))
        .collect();
    for topic in DEFAULT_TOPICS {
        keys.push(format!("*/{topic}"));
        keys.push(topic.to_string());
    }
    keys
}

fn robot_served(pattern: &str, robot: &str) -> bool {
    if pattern == "*" {
        return true;
    }
    match (
        zenoh::key_expr::keyexpr::new(pattern),
        zenoh::key_expr::keyexpr::new(robot),
    ) {
        (Ok(p), Ok(r)) => p.intersects(r),
        _ => false,
    }
}

/// A pose message of `kind` (`Pose` or `PoseWithCovariance`) as
/// `(stamp_ns, map_from_base, covariance)`. A bridge key does not say which
/// of the two types a `pose` topic carries; the payload's length does
/// ([`odometry::decode_pose_untyped`]).
fn decode_pose(
    kind: TopicKind,
    shape: &KeyShape,
    payload: &[u8],
) -> Result<(u64, nalgebra::Isometry3<f64>, Option<PoseCovariance>)> {
    let p = match (kind, shape) {
        (TopicKind::Pose, KeyShape::RmwZenoh { .. }) => {
            let p = odometry::decode_pose_stamped(payload)?;
            return Ok((p.stamp_ns, p.map_from_body, None));
        }
        (TopicKind::Pose, KeyShape::Bridge) => odometry::decode_pose_untyped(payload)?,
        _ => odometry::decode_pose_with_covariance_stamped(payload)?,
    };
    let covariance = odometry::pose_covariance(
        &p.pose_covariance,
        "geometry_msgs/msg/PoseWithCovarianceStamped.pose.covariance",
    )?;
    Ok((p.stamp_ns, p.map_from_body, covariance))
}

/// Handles one ROS sample. Returns the robot id it was for, if any.
pub fn handle(
    service: &Arc<Service>,
    sender: &Sender,
    key: &str,
    payload: &[u8],
    kinds: &TopicKinds,
) -> Result<Option<String>> {
    let cfg = &service.config().zenoh;
    let parsed = parse_key(key, None, kinds)?;
    let Some(kind) = parsed.kind else {
        return Ok(None);
    };
    let robot = parsed
        .robot
        .unwrap_or_else(|| cfg.ros_default_robot.clone());
    if !robot_served(&cfg.robots_key_expr(), &robot) {
        return Ok(None);
    }
    let mut removed = 0;
    let result = match kind {
        // no sequence number on ROS 2: gaps are seen in the stamps
        TopicKind::Cloud => service
            .submit(&robot, sender, 0, || {
                let msg = pointcloud2::decode(payload)?;
                service.note_stamp(&robot, msg.stamp_ns);
                removed = msg.nonfinite;
                let base_from_sensor = service.base_from_sensor(&robot, &msg.frame_id)?;
                let mut cloud = msg.cloud;
                cloud.remove_nonfinite();
                if cloud.xyz().is_empty() {
                    return Err(Error::invalid(
                        "PointCloud2.data",
                        format!("all {removed} points are NaN or infinite"),
                    ));
                }
                service
                    .validate_cloud(cloud.into_xyz(), msg.stamp_ns, None, "PointCloud2.data")?
                    .with_base_from_sensor(base_from_sensor, &service.config().limits)
            })
            .map(drop),
        TopicKind::Odometry => odometry::decode_odometry(payload).and_then(|o| {
            let covariance = odometry::pose_covariance(
                &o.pose_covariance,
                "nav_msgs/msg/Odometry.pose.covariance",
            )?;
            service.record_base_pose(
                &robot,
                sender,
                o.stamp_ns,
                o.map_from_child,
                covariance,
                Some(&o.child_frame_id),
            )
        }),
        TopicKind::Pose | TopicKind::PoseWithCovariance => {
            decode_pose(kind, &parsed.shape, payload).and_then(|(stamp_ns, pose, covariance)| {
                service.record_base_pose(&robot, sender, stamp_ns, pose, covariance, None)
            })
        }
        TopicKind::Transforms => tf::decode_tf_message(payload)
            .and_then(|transforms| service.record_transforms(&robot, sender, &transforms)),
    };
    // a scan's refusal is counted at the door; a pose's or transform's here
    if let (Err(e), false) = (&result, kind == TopicKind::Cloud) {
        service.record_rejection(&robot, sender, e);
    }
    // per-robot series only for admitted robots (a flood of namespaces
    // refused by limits.max_robots creates none)
    if removed > 0 && service.robot(&robot).is_ok() {
        service
            .metrics
            .ros_nonfinite_removed
            .get_or_create(&crate::service::metrics::robot(&robot))
            .inc_by(removed as u64);
    }
    result.map(|()| Some(robot))
}

/// Starts the ROS subscribers.
pub async fn start(
    service: Arc<Service>,
    session: &zenoh::Session,
    sender: &Sender,
) -> Result<Vec<tokio::task::JoinHandle<()>>> {
    let mut tasks = Vec::new();
    for key in subscriptions() {
        let sub =
            session
                .declare_subscriber(key.clone())
                .await
                .map_err(|e| Error::Unavailable {
                    what: format!("zenoh: cannot subscribe to `{key}`: {e}"),
                })?;
        let (svc, from) = (service.clone(), sender.clone());
        tasks.push(tokio::spawn(async move {
            let kinds = TopicKinds::default();
            while let Ok(sample) = sub.recv_async().await {
                let k = sample.key_expr().as_str().to_string();
                if let Err(e) = handle(&svc, &from, &k, &sample.payload().to_bytes(), &kinds) {
                    svc.metrics.request("zenoh", crate::status::class(&e));
                    crate::status::log_refusal("ROS message", &k, &e);
                }
            }
        }));
    }
    Ok(tasks)
}

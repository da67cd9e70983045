//! Zenoh key expressions of ROS 2 topics to (robot id, topic kind).
//!
//! Two key shapes reach the service:
//!
//! * **rmw_zenoh** (ROS 2 nodes speaking Zenoh natively):
//!   `<domain_id>/<topic>/<dds type name>/<type hash>`, e.g.
//!   `0/robot1/points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_5c3b...`.
//!   `<topic>` is the ROS topic name without its leading slash and may span
//!   several segments; the DDS type name is `<pkg>::msg::dds_::<Type>_`; the
//!   hash is `RIHS01_<hex>` from Iron on and `TypeHashNotSupported` on
//!   Humble. Any domain id and any hash are accepted. The type name gives the
//!   [`TopicKind`].
//! * **zenoh-bridge-ros2dds** (a bridge beside a DDS robot): the bare topic
//!   name, e.g. `robot1/points`, possibly under a prefix set in the bridge or
//!   router configuration (`fleet/robot1/points`). The key does not carry the
//!   type, so the kind comes from the topic name through [`TopicKinds`].
//!
//! The robot id is the topic's namespace: its first segment when it has
//! more than one (`robot1` for `/robot1/points`, also `robot1` for
//! `/robot1/lidar/points`). A topic with no namespace (`points`) gives `None`
//! and the caller uses its configured default robot.
//!
//! Keys are taken as concrete (no wildcards); an empty segment is refused.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// What a topic carries, as far as the service cares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TopicKind {
    /// `sensor_msgs/msg/PointCloud2`.
    Cloud,
    /// `nav_msgs/msg/Odometry`.
    Odometry,
    /// `geometry_msgs/msg/PoseStamped` (on a bridge key, whose type is not
    /// named, also a `PoseWithCovarianceStamped`:
    /// [`crate::ros::odometry::decode_pose_untyped`]).
    Pose,
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`.
    PoseWithCovariance,
    /// `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`).
    Transforms,
}

impl TopicKind {
    /// Every kind.
    pub const ALL: [TopicKind; 5] = [
        TopicKind::Cloud,
        TopicKind::Odometry,
        TopicKind::Pose,
        TopicKind::PoseWithCovariance,
        TopicKind::Transforms,
    ];

    /// The ROS type name, e.g. `sensor_msgs/msg/PointCloud2`.
    pub fn ros_type(self) -> &'static str {
        match self {
            TopicKind::Cloud => "sensor_msgs/msg/PointCloud2",
            TopicKind::Odometry => "nav_msgs/msg/Odometry",
            TopicKind::Pose => "geometry_msgs/msg/PoseStamped",
            TopicKind::PoseWithCovariance => "geometry_msgs/msg/PoseWithCovarianceStamped",
            TopicKind::Transforms => "tf2_msgs/msg/TFMessage",
        }
    }

    /// The DDS type name rmw_zenoh puts in keys, e.g.
    /// `sensor_msgs::msg::dds_::PointCloud2_`.
    pub fn dds_type(self) -> &'static str {
        match self {
            TopicKind::Cloud => "sensor_msgs::msg::dds_::PointCloud2_",
            TopicKind::Odometry => "nav_msgs::msg::dds_::Odometry_",
            TopicKind::Pose => "geometry_msgs::msg::dds_::PoseStamped_",
            TopicKind::PoseWithCovariance => "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
            TopicKind::Transforms => "tf2_msgs::msg::dds_::TFMessage_",
        }
    }

    /// The kind of a DDS type name; `None` for other types.
    pub fn from_dds_type(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.dds_type() == name)
    }

    /// The kind of a ROS type name (`sensor_msgs/msg/PointCloud2`); `None`
    /// for other types.
    pub fn from_ros_type(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.ros_type() == name)
    }
}

/// Which shape a key had.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyShape {
    /// `<domain_id>/<topic>/<dds type>/<type hash>`.
    RmwZenoh {
        /// The ROS domain id.
        domain_id: u32,
        /// The DDS type name, e.g. `sensor_msgs::msg::dds_::PointCloud2_`.
        dds_type: String,
        /// `RIHS01_<hex>`, `TypeHashNotSupported`, or whatever was sent.
        type_hash: String,
    },
    /// A bare topic name (zenoh-bridge-ros2dds), prefix removed.
    Bridge,
}

/// A parsed key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicKey {
    /// The ROS topic name without leading slash, e.g. `robot1/points`.
    pub topic: String,
    /// The topic's namespace (first segment), `None` for a topic without one.
    pub robot: Option<String>,
    /// What the topic carries, `None` when the type is not one the service
    /// reads (or, for bridge keys, no rule matched).
    pub kind: Option<TopicKind>,
    /// The key's shape and, for rmw_zenoh, its type fields.
    pub shape: KeyShape,
}

/// One topic-name rule: topics matching `pattern` carry `kind`.
///
/// `pattern` is matched against the topic's last segment, or against the
/// whole topic (no leading slash) when it contains a `/`. `*` matches any run
/// of characters within the text matched, e.g. `*points*`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KindRule {
    /// The pattern, e.g. `points`, `*points*`, `robot1/front/cloud`.
    pub pattern: String,
    /// The kind of matching topics.
    pub kind: TopicKind,
}

/// Topic-name to kind mapping for keys that do not carry the type; the first
/// matching rule wins.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicKinds {
    /// Rules in order.
    pub rules: Vec<KindRule>,
}

impl Default for TopicKinds {
    /// Last segment `points`, `cloud` or `*points*` → cloud; `odom` or
    /// `odometry` → odometry; `pose` → pose; `pose_with_covariance` or
    /// `amcl_pose` → pose with covariance; `tf` or `tf_static` →
    /// transforms.
    fn default() -> Self {
        let rule = |pattern: &str, kind| KindRule {
            pattern: pattern.to_owned(),
            kind,
        };
        Self {
            rules: vec![
                rule("points", TopicKind::Cloud),
                rule("cloud", TopicKind::Cloud),
                rule("*points*", TopicKind::Cloud),
                rule("odom", TopicKind::Odometry),
                rule("odometry", TopicKind::Odometry),
                rule("pose", TopicKind::Pose),
                rule("pose_with_covariance", TopicKind::PoseWithCovariance),
                rule("amcl_pose", TopicKind::PoseWithCovariance),
                rule("tf", TopicKind::Transforms),
                rule("tf_static", TopicKind::Transforms),
            ],
        }
    }
}

impl TopicKinds {
    /// The kind of `topic` (leading slash optional), `None` when no rule
    /// matches.
    pub fn kind_of(&self, topic: &str) -> Option<TopicKind> {
        let topic = topic.trim_start_matches('/');
        let last = topic.rsplit('/').next().unwrap_or(topic);
        self.rules
            .iter()
            .find(|r| {
                let text = if r.pattern.contains('/') { topic } else { last };
                glob(r.pattern.trim_start_matches('/'), text)
            })
            .map(|r| r.kind)
    }
}

/// True when `key` has the rmw_zenoh shape: a numeric first segment, at
/// least four segments, and a DDS type name (with `::`) second to last.
pub fn is_rmw_zenoh_key(key: &str) -> bool {
    let seg: Vec<&str> = key.split('/').collect();
    seg.len() >= 4 && seg[0].parse::<u32>().is_ok() && seg[seg.len() - 2].contains("::")
}

/// Parses an rmw_zenoh key `<domain_id>/<topic>/<dds type>/<type hash>`.
pub fn parse_rmw_zenoh(key: &str) -> Result<TopicKey> {
    let seg = segments(key)?;
    let bad = |why: &str| {
        Error::invalid(
            "key",
            format!("`{key}`: {why}; expected <domain_id>/<topic>/<dds type>/<type hash>"),
        )
    };
    if seg.len() < 4 {
        return Err(bad(&format!("has {} segments, need at least 4", seg.len())));
    }
    let domain_id = seg[0]
        .parse::<u32>()
        .map_err(|_| bad(&format!("domain id `{}` is not a number", seg[0])))?;
    let dds_type = seg[seg.len() - 2];
    if !dds_type.contains("::") {
        return Err(bad(&format!(
            "`{dds_type}` is not a DDS type name like sensor_msgs::msg::dds_::PointCloud2_"
        )));
    }
    let topic = seg[1..seg.len() - 2].join("/");
    Ok(TopicKey {
        robot: namespace(&topic),
        kind: TopicKind::from_dds_type(dds_type),
        topic,
        shape: KeyShape::RmwZenoh {
            domain_id,
            dds_type: dds_type.to_owned(),
            type_hash: seg[seg.len() - 1].to_owned(),
        },
    })
}

/// Parses a zenoh-bridge-ros2dds key: the topic name, under `prefix` when
/// one is configured (`fleet` or `fleet/site1`; slashes around it are
/// ignored). The kind comes from `kinds`.
pub fn parse_bridge(key: &str, prefix: Option<&str>, kinds: &TopicKinds) -> Result<TopicKey> {
    segments(key)?;
    let prefix = prefix
        .map(|p| p.trim_matches('/'))
        .filter(|p| !p.is_empty());
    let topic = match prefix {
        None => key,
        Some(p) => key
            .strip_prefix(p)
            .and_then(|rest| rest.strip_prefix('/'))
            .ok_or_else(|| {
                Error::invalid(
                    "key",
                    format!("`{key}` is not under the configured prefix `{p}/`"),
                )
            })?,
    };
    Ok(TopicKey {
        topic: topic.to_owned(),
        robot: namespace(topic),
        kind: kinds.kind_of(topic),
        shape: KeyShape::Bridge,
    })
}

/// Parses either shape: rmw_zenoh when [`is_rmw_zenoh_key`] says so, a
/// bridge key (with `bridge_prefix` and `kinds`) otherwise.
pub fn parse_key(key: &str, bridge_prefix: Option<&str>, kinds: &TopicKinds) -> Result<TopicKey> {
    if is_rmw_zenoh_key(key) {
        parse_rmw_zenoh(key)
    } else {
        parse_bridge(key, bridge_prefix, kinds)
    }
}

/// The key's segments, refusing an empty key or an empty segment.
fn segments(key: &str) -> Result<Vec<&str>> {
    let seg: Vec<&str> = key.split('/').collect();
    if let Some(i) = seg.iter().position(|s| s.is_empty()) {
        return Err(Error::invalid(
            "key",
            format!("`{key}`: segment {i} is empty; expected non-empty segments separated by `/`"),
        ));
    }
    Ok(seg)
}

/// The namespace of a topic: its first segment when it has more than one.
fn namespace(topic: &str) -> Option<String> {
    topic.split_once('/').map(|(ns, _)| ns.to_owned())
}

/// Wildcard match: `*` matches any run of characters, everything else itself.
fn glob(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    let (mut pi, mut ti) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while ti < t.len() {
        if pi < p.len() && p[pi] == '*' {
            star = Some((pi, ti));
            pi += 1;
        } else if pi < p.len() && p[pi] == t[ti] {
            pi += 1;
            ti += 1;
        } else if let Some((sp, st)) = star {
            pi = sp + 1;
            ti = st + 1;
            star = Some((sp, st + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == '*')
}

#[cfg(test)]
mod tests {
    use super::glob;

    #[test]
    fn ros_keys_glob() {
        assert!(glob("*points*", "velodyne_points"));
        assert!(glob("*points*", "points"));
        assert!(glob("a*b*c", "axxbyyc"));
        assert!(!glob("a*b*c", "axxbyy"));
        assert!(glob("*", ""));
        assert!(!glob("points", "points2"));
    }
}

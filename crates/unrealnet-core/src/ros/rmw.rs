//! rmw_zenoh naming, as plain strings and bytes: the key expressions,
//! liveliness tokens and sample attachments a native ROS 2 node (rmw_zenoh,
//! Jazzy and later) uses, so the service's publications show up in
//! `ros2 topic list` / `ros2 topic echo` without a ROS install.
//!
//! * **Data keys**: `<domain_id>/<topic>/<dds type>/<type hash>`, the topic
//!   without its leading slash and with its slashes kept, e.g.
//!   `0/rosbot/traversability/occupancy/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_8d34...`
//!   ([`data_key`]; [`keys`](super::keys) parses the same shape).
//! * **Liveliness tokens** (graph discovery): rmw_zenoh declares one per
//!   node and one per publisher, subscription, service or client:
//!   `@ros2_lv/<domain>/<zid>/<nid>/<id>/<MP|MS|SS|SC|NN>/<enclave>/<namespace>/<node>`
//!   and, for entities on a topic, `/<topic>/<type>/<hash>/<qos>`. `zid` is
//!   the Zenoh session id (hex), `nid` the node's id and `id` the entity's,
//!   both counters of the session; `NN` is a node, `MP` a publisher. Names
//!   are mangled ([`mangle`]: `/` → `%`), and the root enclave and the empty
//!   namespace are `%`. The QoS field encodes reliability, durability,
//!   history kind and depth, deadline, lifespan and liveliness, each empty
//!   when it is the default: [`DEFAULT_QOS`] is the default profile
//!   (reliable, volatile, keep last).
//! * **Attachment**: every sample carries the zenoh-ext serialisation of
//!   `(sequence_number: i64, source_timestamp: i64, source_gid: [u8; 16])`:
//!   two little-endian i64, then the array as a sequence, its LEB128 length
//!   (one byte, `0x10`) and the 16 bytes: 33 bytes ([`attachment`]).
//!
//! Type hashes are RIHS01 (ROS IDL hash, version 1: SHA-256 of the type
//! description), as rosbags 0.11.9 computes them for ROS 2 Jazzy; the
//! GridMap one is for grid_map_msgs' ROS 2 definition (header outside
//! GridMapInfo). They change only if a message definition changes.

use super::keys::TopicKind;
use crate::error::{Error, Result};
use sha2::{Digest, Sha256};

/// A ROS message type as rmw_zenoh names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RosType {
    /// The ROS name, e.g. `nav_msgs/msg/OccupancyGrid`.
    pub ros_name: &'static str,
    /// The DDS name in keys and tokens, e.g. `nav_msgs::msg::dds_::OccupancyGrid_`.
    pub dds_name: &'static str,
    /// The type hash in keys and tokens, `RIHS01_<64 hex digits>`.
    pub rihs01: &'static str,
}

/// `nav_msgs/msg/OccupancyGrid`.
pub const OCCUPANCY_GRID: RosType = RosType {
    ros_name: "nav_msgs/msg/OccupancyGrid",
    dds_name: "nav_msgs::msg::dds_::OccupancyGrid_",
    rihs01: "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
};

/// `grid_map_msgs/msg/GridMap` (ROS 2 definition).
pub const GRID_MAP: RosType = RosType {
    ros_name: "grid_map_msgs/msg/GridMap",
    dds_name: "grid_map_msgs::msg::dds_::GridMap_",
    rihs01: "RIHS01_343b0e72887541beda6b035cc053f2d6fffaad9d6dcb2773c15a808dfca31fde",
};

/// `sensor_msgs/msg/PointCloud2`.
pub const POINT_CLOUD2: RosType = RosType {
    ros_name: "sensor_msgs/msg/PointCloud2",
    dds_name: "sensor_msgs::msg::dds_::PointCloud2_",
    rihs01: "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
};

/// `nav_msgs/msg/Odometry`.
pub const ODOMETRY: RosType = RosType {
    ros_name: "nav_msgs/msg/Odometry",
    dds_name: "nav_msgs::msg::dds_::Odometry_",
    rihs01: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};

/// `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED: RosType = RosType {
    ros_name: "geometry_msgs/msg/PoseStamped",
    dds_name: "geometry_msgs::msg::dds_::PoseStamped_",
    rihs01: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
pub const POSE_WITH_COVARIANCE_STAMPED: RosType = RosType {
    ros_name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    dds_name: "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
    rihs01: "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
};

/// `tf2_msgs/msg/TFMessage`.
pub const TF_MESSAGE: RosType = RosType {
    ros_name: "tf2_msgs/msg/TFMessage",
    dds_name: "tf2_msgs::msg::dds_::TFMessage_",
    rihs01: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};

/// Every type above.
pub const ALL_TYPES: [RosType; 7] = [
    OCCUPANCY_GRID,
    GRID_MAP,
    POINT_CLOUD2,
    ODOMETRY,
    POSE_STAMPED,
    POSE_WITH_COVARIANCE_STAMPED,
    TF_MESSAGE,
];

impl RosType {
    /// The type of what a subscribed topic kind carries.
    pub fn of_kind(kind: TopicKind) -> RosType {
        match kind {
            TopicKind::Cloud => POINT_CLOUD2,
            TopicKind::Odometry => ODOMETRY,
            TopicKind::Pose => POSE_STAMPED,
            TopicKind::PoseWithCovariance => POSE_WITH_COVARIANCE_STAMPED,
            TopicKind::Transforms => TF_MESSAGE,
        }
    }
}

/// The QoS field of a token for the default profile (reliable, volatile,
/// keep last, default depth, no deadline, lifespan or liveliness settings).
pub const DEFAULT_QOS: &str = "::,:,:,:,,";
/// The QoS field of a token for a latched topic, as ROS map topics are:
/// reliable, TRANSIENT_LOCAL (rmw's durability 1), keep last 1 (the rest
/// rmw_zenoh's defaults).
pub const TRANSIENT_LOCAL_QOS: &str = ":1:,1:,:,:,,";
/// Prefix of every rmw_zenoh liveliness token.
pub const LIVELINESS_PREFIX: &str = "@ros2_lv";
/// Length of an rmw_zenoh attachment.
pub const ATTACHMENT_LEN: usize = 33;

/// A ROS name with `/` replaced by `%`, as rmw_zenoh puts names in
/// liveliness tokens (one key segment each).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The data key of `topic` (leading slash optional) in `domain_id`:
/// `{domain}/{topic without leading slash}/{dds_name}/{rihs01}`.
pub fn data_key(domain_id: u32, topic: &str, ty: &RosType) -> String {
    format!(
        "{domain_id}/{}/{}/{}",
        topic.trim_start_matches('/'),
        ty.dds_name,
        ty.rihs01
    )
}

/// The liveliness token of node `node_name` (node id 0, root enclave, no
/// namespace) of Zenoh session `zid`:
/// `@ros2_lv/{domain}/{zid}/0/0/NN/%/%/{node_name}`.
pub fn node_token(domain_id: u32, zid: &str, node_name: &str) -> String {
    format!(
        "{LIVELINESS_PREFIX}/{domain_id}/{zid}/0/0/NN/%/%/{}",
        mangle(node_name)
    )
}

/// The node a publisher's token names: its ROS domain, the Zenoh id of its
/// session, its node id there and its name (root enclave, no namespace).
#[derive(Debug, Clone, Copy)]
pub struct RmwNode<'a> {
    /// ROS 2 domain id, 0..=232.
    pub domain_id: u32,
    /// The session's Zenoh id, lowercase hex.
    pub zid: &'a str,
    /// The node's id within its session.
    pub node_id: u64,
    /// The node's name (a ROS name without `/`).
    pub node_name: &'a str,
}

/// The liveliness token of publisher `entity_id` of `node` on `topic`
/// (absolute; a missing leading slash is added) with the QoS field `qos`
/// ([`DEFAULT_QOS`], [`TRANSIENT_LOCAL_QOS`]):
/// `@ros2_lv/{domain}/{zid}/{nid}/{id}/MP/%/%/{node}/{mangled topic}/{dds_name}/{rihs01}/{qos}`.
pub fn publisher_token(
    node: &RmwNode<'_>,
    entity_id: u64,
    topic: &str,
    ty: &RosType,
    qos: &str,
) -> String {
    let topic = format!("/{}", topic.trim_start_matches('/'));
    format!(
        "{LIVELINESS_PREFIX}/{}/{}/{}/{entity_id}/MP/%/%/{}/{}/{}/{}/{qos}",
        node.domain_id,
        node.zid,
        node.node_id,
        mangle(node.node_name),
        mangle(&topic),
        ty.dds_name,
        ty.rihs01
    )
}

/// The attachment of one sample: `sequence_number` (1, 2, ... per
/// publisher) and `source_timestamp_ns` (ns since the epoch) as i64
/// little-endian, then `gid` as zenoh-ext serialises `[u8; 16]` (length
/// `0x10`, the bytes).
pub fn attachment(
    sequence_number: i64,
    source_timestamp_ns: i64,
    gid: [u8; 16],
) -> [u8; ATTACHMENT_LEN] {
    let mut out = [0u8; ATTACHMENT_LEN];
    out[..8].copy_from_slice(&sequence_number.to_le_bytes());
    out[8..16].copy_from_slice(&source_timestamp_ns.to_le_bytes());
    out[16] = 16;
    out[17..].copy_from_slice(&gid);
    out
}

/// Reads an [`attachment`] back: `(sequence_number, source_timestamp_ns,
/// gid)`. Anything but 33 bytes with `0x10` at byte 16 is refused.
pub fn parse_attachment(bytes: &[u8]) -> Result<(i64, i64, [u8; 16])> {
    const WHAT: &str = "rmw_zenoh attachment";
    let Ok(a) = <&[u8; ATTACHMENT_LEN]>::try_from(bytes) else {
        return Err(Error::format(
            WHAT,
            "length",
            format!(
                "{ATTACHMENT_LEN} bytes (i64 sequence number, i64 source timestamp, \
                 LEB128 length 16, 16-byte gid), got {}",
                bytes.len()
            ),
        ));
    };
    if a[16] != 16 {
        return Err(Error::format(
            WHAT,
            "gid length (byte 16)",
            format!("0x10 (a 16-byte gid), got 0x{:02x}", a[16]),
        ));
    }
    let mut seq = [0u8; 8];
    let mut ts = [0u8; 8];
    let mut gid = [0u8; 16];
    seq.copy_from_slice(&a[..8]);
    ts.copy_from_slice(&a[8..16]);
    gid.copy_from_slice(&a[17..]);
    Ok((i64::from_le_bytes(seq), i64::from_le_bytes(ts), gid))
}

/// A stable 16-byte id for an entity: the first 16 bytes of the SHA-256 of
/// its liveliness `token` (rmw_zenoh only needs gids to be unique per
/// entity).
pub fn gid_of(token: &str) -> [u8; 16] {
    let digest = Sha256::digest(token.as_bytes());
    let mut gid = [0u8; 16];
    gid.copy_from_slice(&digest[..16]);
    gid
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_rmw_attachment_round_trips_and_refuses_bad_bytes() {
        let gid = gid_of("@ros2_lv/0/abc/0/1/MP");
        let a = attachment(3, -7, gid);
        assert_eq!(a[16], 0x10);
        assert_eq!(parse_attachment(&a).unwrap(), (3, -7, gid));
        assert!(parse_attachment(&a[..32]).is_err());
        let mut b = a;
        b[16] = 0x0f;
        let e = parse_attachment(&b).unwrap_err().to_string();
        assert!(e.contains("byte 16"), "{e}");
        assert_ne!(gid_of("a"), gid_of("b"));
    }

    #[test]
    fn ros_rmw_kinds_have_types() {
        for k in TopicKind::ALL {
            let ty = RosType::of_kind(k);
            assert_eq!((ty.ros_name, ty.dds_name), (k.ros_type(), k.dds_type()));
        }
        for ty in ALL_TYPES {
            assert_eq!(ty.rihs01.len(), 7 + 64, "{}", ty.ros_name);
            assert!(ty.rihs01.starts_with("RIHS01_"));
        }
    }
}

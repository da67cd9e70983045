//! ROS 2 messages as they travel over Zenoh, decoded and encoded without a ROS install.
//!
//! Robots running ROS 2 publish over Zenoh, either natively (rmw_zenoh) or
//! through zenoh-bridge-ros2dds. Either way a sample's payload is the
//! message in CDR with a 4-byte encapsulation header. This module is the pure
//! message layer: bytes in, domain values out (and back), no I/O.
//!
//! * [`cdr`]: the CDR reader (encapsulation header, alignment, bounds checks).
//! * [`pointcloud2`]: `sensor_msgs/msg/PointCloud2` to a [`PointCloud`](crate::PointCloud).
//! * [`odometry`]: `nav_msgs/msg/Odometry` and `geometry_msgs/msg/PoseStamped`
//!   to `nalgebra::Isometry3<f64>` poses.
//! * [`keys`]: Zenoh key expressions to (robot id, topic kind).
//! * [`tf`]: `tf2_msgs/msg/TFMessage` to transforms, and the per-robot
//!   [`FrameTree`](tf::FrameTree) that chains them (`target_from_source`).
//!
//! And the way out, for what the service publishes:
//!
//! * [`cdr_write`]: the CDR writer (little-endian, encapsulation header
//!   `00 01 00 00`, the reader's alignment).
//! * [`encode`]: `nav_msgs/msg/OccupancyGrid`, `grid_map_msgs/msg/GridMap`,
//!   `sensor_msgs/msg/PointCloud2`, `nav_msgs/msg/Odometry`,
//!   `geometry_msgs/msg/PoseStamped` and `tf2_msgs/msg/TFMessage` to
//!   payloads; the decoders above read them back.
//! * [`rmw`]: rmw_zenoh naming: type names and RIHS01 hashes, data keys,
//!   liveliness tokens, the sample attachment.
//!
//! Units: metres, radians, metres per second; stamps are nanoseconds since
//! the Unix epoch (ROS time), as `u64`. Frames are the messages' own
//! `frame_id`s; poses are named `target_from_source` as in the rest of the
//! crate. Every decoder returns an [`Error::Format`] naming the ROS type and
//! field on malformed input, and never panics.

pub mod cdr;
pub mod cdr_write;
pub mod encode;
pub mod keys;
pub mod odometry;
pub mod pointcloud2;
pub mod rmw;
pub mod tf;

use crate::error::{Error, Result};
use cdr::CdrReader;

/// A `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// `stamp` in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// The frame the message's data is expressed in.
    pub frame_id: String,
}

impl Header {
    /// Reads a header at the reader's position. A negative `stamp.sec` or a
    /// `stamp.nanosec` of a second or more is refused.
    pub fn read(r: &mut CdrReader<'_>) -> Result<Self> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        let stamp_ns = stamp_ns(sec, nanosec)
            .map_err(|expected| Error::format(r.msg_type(), "header.stamp", expected))?;
        Ok(Self { stamp_ns, frame_id })
    }
}

/// A `builtin_interfaces/msg/Time` as nanoseconds, or what was wrong with it.
fn stamp_ns(sec: i32, nanosec: u32) -> Result<u64, String> {
    let Ok(sec) = u64::try_from(sec) else {
        return Err(format!("a stamp at or after the epoch, got sec = {sec}"));
    };
    if nanosec >= 1_000_000_000 {
        return Err(format!("nanosec below 1000000000, got {nanosec}"));
    }
    // i32::MAX seconds is about 2.1e18 ns, well inside u64.
    Ok(sec * 1_000_000_000 + u64::from(nanosec))
}

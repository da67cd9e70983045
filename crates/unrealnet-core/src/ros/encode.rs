//! ROS 2 messages the service publishes, encoded as Zenoh payloads
//! (encapsulation header `00 01 00 00` + CDR little-endian, see
//! [`cdr_write`](super::cdr_write)).
//!
//! * `nav_msgs/msg/OccupancyGrid` ([`encode_occupancy_grid`]),
//! * `grid_map_msgs/msg/GridMap`, ROS 2 definition ([`encode_grid_map`]),
//! * `sensor_msgs/msg/PointCloud2` with float32 x, y, z ([`encode_point_cloud2`]),
//! * `nav_msgs/msg/Odometry` ([`encode_odometry`],
//!   [`encode_odometry_with_covariance`]),
//!   `geometry_msgs/msg/PoseStamped` ([`encode_pose_stamped`]) and
//!   `geometry_msgs/msg/PoseWithCovarianceStamped`
//!   ([`encode_pose_with_covariance_stamped`]),
//! * `tf2_msgs/msg/TFMessage` ([`encode_tf_message`]).
//!
//! Units: metres, radians; stamps are nanoseconds since the epoch and must be
//! below 2^31 s (int32 `sec`). Poses are written as `geometry_msgs/Pose`:
//! position, then orientation x, y, z, w. Values are written as given (NaN
//! included); what can be structurally wrong (a data length that does not
//! match the dimensions, a count past `u32`, a string with a NUL, a stamp
//! past 2038) is refused with an
//! [`Error::InvalidArgument`](crate::error::Error::InvalidArgument) whose
//! field is `<ROS type>.<field>`. The decoders of this crate read back what
//! these write.

use super::cdr_write::CdrWriter;
use super::odometry::{ODOMETRY_TYPE, POSE_STAMPED_TYPE, POSE_WITH_COVARIANCE_STAMPED_TYPE};
use super::pointcloud2::{self, datatype};
use super::tf::{TF_MESSAGE_TYPE, TransformStamped};
use crate::error::Result;
use nalgebra::Isometry3;

/// ROS type name of an occupancy grid.
pub const OCCUPANCY_GRID_TYPE: &str = "nav_msgs/msg/OccupancyGrid";
/// ROS type name of a grid map.
pub const GRID_MAP_TYPE: &str = "grid_map_msgs/msg/GridMap";

/// The content of a `nav_msgs/msg/OccupancyGrid`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OccupancyGridMsg<'a> {
    /// `header.stamp` and `info.map_load_time`, ns since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the frame of `origin` (e.g. `map`).
    pub frame_id: &'a str,
    /// `info.resolution`: cell edge, metres.
    pub resolution_m: f32,
    /// `info.width`: cells along the grid's x axis (per row).
    pub width: u32,
    /// `info.height`: rows, along the grid's y axis.
    pub height: u32,
    /// `info.origin`: pose of cell (0, 0)'s outer corner in `frame_id`
    /// (`frame_from_grid`), metres.
    pub origin: Isometry3<f64>,
    /// `width * height` cells, row-major from the origin (index
    /// `row * width + column`), 0..=100 occupancy in percent, -1 unknown.
    pub data: &'a [i8],
}

/// The content of a `grid_map_msgs/msg/GridMap` (ROS 2 definition: header,
/// info {resolution, length_x, length_y, pose}, layers, basic_layers,
/// data (`std_msgs/Float32MultiArray[]`), outer_start_index,
/// inner_start_index).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridMapMsg<'a> {
    /// `header.stamp`, ns since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the frame of `pose`.
    pub frame_id: &'a str,
    /// `info.resolution`: cell edge, metres.
    pub resolution_m: f64,
    /// `info.length_x`: extent along the map's x axis (rows), metres.
    pub length_x_m: f64,
    /// `info.length_y`: extent along the map's y axis (columns), metres.
    pub length_y_m: f64,
    /// `info.pose`: pose of the map centre in `frame_id`, metres.
    pub pose: Isometry3<f64>,
    /// `(name, values)` per layer, values already column-major
    /// (`values[c * rows + r]` is grid_map index (r, c); see
    /// [`column_major`]), `rows * cols` each, NaN for unknown.
    pub layers: &'a [(&'a str, &'a [f32])],
    /// Rows of the grid_map matrix (index 0 at max x, rows advance towards
    /// -x).
    pub rows: u32,
    /// Columns of the grid_map matrix (index 0 at max y, columns advance
    /// towards -y).
    pub cols: u32,
    /// `basic_layers`: the layers a cell needs to be valid.
    pub basic_layers: &'a [&'a str],
    /// `outer_start_index`: the circular buffer's start row (0 when not
    /// wrapped).
    pub outer_start_index: u16,
    /// `inner_start_index`: the circular buffer's start column.
    pub inner_start_index: u16,
}

/// A row-major `rows x cols` layer (`row_major[r * cols + c]`) as the
/// column-major data of a GridMap layer (`out[c * rows + r]`): the transpose.
/// Returns an empty vector when `row_major.len() != rows * cols`, which
/// [`encode_grid_map`] then refuses as a layer of the wrong length.
pub fn column_major(row_major: &[f32], rows: u32, cols: u32) -> Vec<f32> {
    let (rows, cols) = (rows as usize, cols as usize);
    if rows.checked_mul(cols) != Some(row_major.len()) {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(row_major.len());
    for c in 0..cols {
        out.extend((0..rows).map(|r| row_major[r * cols + c]));
    }
    out
}

/// Writes a `geometry_msgs/Pose`: position x, y, z, orientation x, y, z, w.
fn pose(w: &mut CdrWriter, p: &Isometry3<f64>) {
    let (t, q) = (&p.translation, &p.rotation);
    w.f64_array(&[t.x, t.y, t.z, q.i, q.j, q.k, q.w]);
}

/// Encodes a `nav_msgs/msg/OccupancyGrid`; `info.map_load_time` is the
/// stamp. Refused when `data` does not hold `width * height` cells.
pub fn encode_occupancy_grid(msg: &OccupancyGridMsg<'_>) -> Result<Vec<u8>> {
    let mut w = CdrWriter::with_capacity(OCCUPANCY_GRID_TYPE, 128 + msg.data.len());
    let cells = u64::from(msg.width) * u64::from(msg.height);
    if msg.data.len() as u64 != cells {
        return Err(w.error(
            "data",
            format!(
                "width * height = {} * {} = {cells} cells, got {}",
                msg.width,
                msg.height,
                msg.data.len()
            ),
        ));
    }
    w.header(msg.stamp_ns, msg.frame_id)?;
    w.time("info.map_load_time", msg.stamp_ns)?;
    w.f32(msg.resolution_m);
    w.u32(msg.width);
    w.u32(msg.height);
    pose(&mut w, &msg.origin);
    w.i8_seq("data", msg.data)?;
    Ok(w.finish())
}

/// Encodes a `grid_map_msgs/msg/GridMap`. Each layer becomes a
/// `std_msgs/Float32MultiArray` laid out as grid_map's ROS converter does
/// for its column-major matrices: `dim[0] = {"column_index", cols, rows *
/// cols}`, `dim[1] = {"row_index", rows, rows}`, `data_offset` 0. Refused
/// when a layer does not hold `rows * cols` values or `rows * cols` exceeds
/// `u32`.
pub fn encode_grid_map(msg: &GridMapMsg<'_>) -> Result<Vec<u8>> {
    let values: usize = msg.layers.iter().map(|(_, v)| v.len()).sum();
    let mut w = CdrWriter::with_capacity(
        GRID_MAP_TYPE,
        256usize
            .saturating_add(values.saturating_mul(4))
            .saturating_add(msg.layers.len().saturating_mul(96)),
    );
    let cells = u64::from(msg.rows) * u64::from(msg.cols);
    let Ok(stride) = u32::try_from(cells) else {
        return Err(w.error(
            "data",
            format!(
                "rows * cols within uint32, got {} * {} = {cells}",
                msg.rows, msg.cols
            ),
        ));
    };
    for (name, v) in msg.layers {
        if v.len() as u64 != cells {
            return Err(w.error(
                &format!("data[`{name}`]"),
                format!(
                    "rows * cols = {} * {} = {cells} values, got {} (column_major gives none \
                     for a layer of the wrong length)",
                    msg.rows,
                    msg.cols,
                    v.len()
                ),
            ));
        }
    }
    w.header(msg.stamp_ns, msg.frame_id)?;
    w.f64(msg.resolution_m);
    w.f64(msg.length_x_m);
    w.f64(msg.length_y_m);
    pose(&mut w, &msg.pose);
    w.seq_len("layers", msg.layers.len())?;
    for (i, (name, _)) in msg.layers.iter().enumerate() {
        w.string(&format!("layers[{i}]"), name)?;
    }
    w.seq_len("basic_layers", msg.basic_layers.len())?;
    for (i, name) in msg.basic_layers.iter().enumerate() {
        w.string(&format!("basic_layers[{i}]"), name)?;
    }
    w.seq_len("data", msg.layers.len())?;
    for (i, (_, v)) in msg.layers.iter().enumerate() {
        w.seq_len(&format!("data[{i}].layout.dim"), 2)?;
        w.string(&format!("data[{i}].layout.dim[0].label"), "column_index")?;
        w.u32(msg.cols);
        w.u32(stride);
        w.string(&format!("data[{i}].layout.dim[1].label"), "row_index")?;
        w.u32(msg.rows);
        w.u32(msg.rows);
        w.u32(0); // data_offset
        w.f32_seq(&format!("data[{i}].data"), v)?;
    }
    w.u16(msg.outer_start_index);
    w.u16(msg.inner_start_index);
    Ok(w.finish())
}

/// Encodes an unorganised `sensor_msgs/msg/PointCloud2` of `xyz` (metres in
/// `frame_id`): height 1, width n, fields x, y, z FLOAT32 (count 1) at
/// offsets 0, 4, 8, point_step 12, row_step 12 n, little-endian data,
/// is_dense true.
pub fn encode_point_cloud2(stamp_ns: u64, frame_id: &str, xyz: &[[f32; 3]]) -> Result<Vec<u8>> {
    let data_len = xyz.len().saturating_mul(12);
    let mut w = CdrWriter::with_capacity(pointcloud2::MSG_TYPE, 128 + data_len);
    let (Ok(width), Ok(row_step)) = (u32::try_from(xyz.len()), u32::try_from(data_len)) else {
        return Err(w.error(
            "data",
            format!(
                "at most {} points (uint32 row_step), got {}",
                u32::MAX / 12,
                xyz.len()
            ),
        ));
    };
    w.header(stamp_ns, frame_id)?;
    w.u32(1);
    w.u32(width);
    w.seq_len("fields", 3)?;
    for (i, name) in ["x", "y", "z"].into_iter().enumerate() {
        w.string(&format!("fields[{i}].name"), name)?;
        w.u32(4 * i as u32);
        w.u8(datatype::FLOAT32);
        w.u32(1);
    }
    w.bool(false); // is_bigendian
    w.u32(12);
    w.u32(row_step);
    // uint8[] data: the count, then the points (4-aligned after the count,
    // so the float32 writes add no padding).
    w.seq_len("data", data_len)?;
    for p in xyz {
        for &v in p {
            w.f32(v);
        }
    }
    w.bool(true); // is_dense
    Ok(w.finish())
}

/// Encodes a `nav_msgs/msg/Odometry`: `header.frame_id` is the fixed frame,
/// `child_frame_id` the body, `pose.pose = parent_from_child`; covariances
/// and twist are zero.
pub fn encode_odometry(
    stamp_ns: u64,
    frame_id: &str,
    child_frame_id: &str,
    parent_from_child: &Isometry3<f64>,
) -> Result<Vec<u8>> {
    encode_odometry_with_covariance(
        stamp_ns,
        frame_id,
        child_frame_id,
        parent_from_child,
        &[0.0; 36],
    )
}

/// [`encode_odometry`] with `pose.covariance` (row-major 6 x 6 over x, y,
/// z, rotation about x, y, z; m², m·rad, rad²) written as given; twist and
/// its covariance zero.
pub fn encode_odometry_with_covariance(
    stamp_ns: u64,
    frame_id: &str,
    child_frame_id: &str,
    parent_from_child: &Isometry3<f64>,
    pose_covariance: &[f64; 36],
) -> Result<Vec<u8>> {
    let mut w = CdrWriter::with_capacity(ODOMETRY_TYPE, 720);
    w.header(stamp_ns, frame_id)?;
    w.string("child_frame_id", child_frame_id)?;
    pose(&mut w, parent_from_child);
    w.f64_array(pose_covariance);
    w.f64_array(&[0.0; 6]); // twist.twist linear, angular
    w.f64_array(&[0.0; 36]); // twist.covariance
    Ok(w.finish())
}

/// Encodes a `geometry_msgs/msg/PoseStamped`: the pose of a body in
/// `frame_id` (`frame_from_body`).
pub fn encode_pose_stamped(
    stamp_ns: u64,
    frame_id: &str,
    frame_from_body: &Isometry3<f64>,
) -> Result<Vec<u8>> {
    let mut w = CdrWriter::with_capacity(POSE_STAMPED_TYPE, 96);
    w.header(stamp_ns, frame_id)?;
    pose(&mut w, frame_from_body);
    Ok(w.finish())
}

/// Encodes a `geometry_msgs/msg/PoseWithCovarianceStamped`: the pose of a
/// body in `frame_id` (`frame_from_body`) and its covariance (row-major, as
/// [`encode_odometry_with_covariance`]), written as given.
pub fn encode_pose_with_covariance_stamped(
    stamp_ns: u64,
    frame_id: &str,
    frame_from_body: &Isometry3<f64>,
    pose_covariance: &[f64; 36],
) -> Result<Vec<u8>> {
    let mut w = CdrWriter::with_capacity(POSE_WITH_COVARIANCE_STAMPED_TYPE, 384);
    w.header(stamp_ns, frame_id)?;
    pose(&mut w, frame_from_body);
    w.f64_array(pose_covariance);
    Ok(w.finish())
}

/// Encodes a `tf2_msgs/msg/TFMessage`. Frame ids are written as given (no
/// normalisation); each transform is `header {stamp, frame_id =
/// parent_frame}`, `child_frame_id`, `transform {translation, rotation}`.
pub fn encode_tf_message(transforms: &[TransformStamped]) -> Result<Vec<u8>> {
    let mut w = CdrWriter::with_capacity(
        TF_MESSAGE_TYPE,
        8usize.saturating_add(transforms.len().saturating_mul(112)),
    );
    w.seq_len("transforms", transforms.len())?;
    for t in transforms {
        w.header(t.stamp_ns, &t.parent_frame)?;
        w.string("transforms.child_frame_id", &t.child_frame)?;
        pose(&mut w, &t.parent_from_child);
    }
    Ok(w.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::cdr::CdrReader;
    use crate::ros::{Header, odometry};
    use nalgebra::Vector3;

    fn iso() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(1.0, -2.0, 0.5), Vector3::new(0.1, -0.2, 0.7))
    }

    #[test]
    fn ros_encode_point_cloud2_round_trips() {
        let xyz = [[1.0, 2.0, 3.0], [-4.0, f32::NAN, 6.5]];
        let p = encode_point_cloud2(42, "lidar", &xyz).unwrap();
        let m = pointcloud2::decode(&p).unwrap();
        assert_eq!((m.stamp_ns, m.frame_id.as_str()), (42, "lidar"));
        assert_eq!((m.height, m.width, m.is_dense), (1, 2, true));
        assert_eq!(m.cloud.xyz[0], xyz[0]);
        assert!(m.cloud.xyz[1][1].is_nan());
        assert_eq!(m.nonfinite, 1);
        assert!(m.cloud.intensity.is_none());
        let empty = pointcloud2::decode(&encode_point_cloud2(0, "", &[]).unwrap()).unwrap();
        assert_eq!(empty.cloud.xyz.len(), 0);
    }

    #[test]
    fn ros_encode_odometry_and_pose_round_trip() {
        let p = encode_odometry(7, "odom", "base_link", &iso()).unwrap();
        let o = odometry::decode_odometry(&p).unwrap();
        assert_eq!(o.stamp_ns, 7);
        assert_eq!(
            (o.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "base_link")
        );
        assert!(
            (o.map_from_child.to_homogeneous() - iso().to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        assert_eq!(o.pose_covariance, [0.0; 36]);
        assert_eq!(o.linear_velocity, Vector3::zeros());
        let p = encode_pose_stamped(9, "map", &iso()).unwrap();
        let s = odometry::decode_pose_stamped(&p).unwrap();
        assert_eq!((s.stamp_ns, s.frame_id.as_str()), (9, "map"));
        assert!((s.map_from_body.translation.vector - iso().translation.vector).norm() < 1e-12);
        // the bridge's untyped pose topic: a PoseStamped, no covariance
        let u = odometry::decode_pose_untyped(&p).unwrap();
        assert_eq!((u.stamp_ns, u.pose_covariance), (9, [0.0; 36]));
    }

    #[test]
    fn ros_encode_covariances_round_trip() {
        let cov: [f64; 36] = std::array::from_fn(|i| i as f64 * 0.5 - 3.0);
        let p = encode_odometry_with_covariance(7, "odom", "base_link", &iso(), &cov).unwrap();
        let o = odometry::decode_odometry(&p).unwrap();
        assert_eq!((o.pose_covariance, o.twist_covariance), (cov, [0.0; 36]));
        assert_eq!(
            p.len(),
            encode_odometry(7, "odom", "base_link", &iso())
                .unwrap()
                .len()
        );
        let p = encode_pose_with_covariance_stamped(11, "map", &iso(), &cov).unwrap();
        let s = odometry::decode_pose_with_covariance_stamped(&p).unwrap();
        assert_eq!((s.stamp_ns, s.frame_id.as_str()), (11, "map"));
        assert_eq!(s.pose_covariance, cov);
        assert!(
            (s.map_from_body.to_homogeneous() - iso().to_homogeneous())
                .abs()
                .max()
                < 1e-12
        );
        // the same bytes through the untyped (bridge) decoder; a truncation
        // is an error, except one that ends where a PoseStamped would (it
        // is one, without covariance)
        assert_eq!(odometry::decode_pose_untyped(&p).unwrap(), s);
        let pose_end = p.len() - 36 * 8;
        for n in 0..p.len() {
            assert!(
                odometry::decode_pose_with_covariance_stamped(&p[..n]).is_err(),
                "{n}"
            );
            match odometry::decode_pose_untyped(&p[..n]) {
                Ok(u) => {
                    assert!((pose_end..pose_end + 8).contains(&n), "{n}");
                    assert_eq!(u.pose_covariance, [0.0; 36]);
                }
                Err(e) => assert!(!(pose_end..pose_end + 8).contains(&n), "{n}: {e}"),
            }
        }
    }

    #[test]
    fn ros_encode_occupancy_grid_reads_back() {
        let data = [-1i8, 0, 50, 100, 1, 2];
        let msg = OccupancyGridMsg {
            stamp_ns: 3_000_000_001,
            frame_id: "map",
            resolution_m: 0.05,
            width: 3,
            height: 2,
            origin: iso(),
            data: &data,
        };
        let p = encode_occupancy_grid(&msg).unwrap();
        let mut r = CdrReader::new(&p, OCCUPANCY_GRID_TYPE).unwrap();
        let h = Header::read(&mut r).unwrap();
        assert_eq!((h.stamp_ns, h.frame_id.as_str()), (3_000_000_001, "map"));
        assert_eq!((r.i32("sec").unwrap(), r.u32("ns").unwrap()), (3, 1));
        assert_eq!(f32::from_bits(r.u32("res").unwrap()), 0.05);
        assert_eq!((r.u32("w").unwrap(), r.u32("h").unwrap()), (3, 2));
        let pose = r.f64_array::<7>("origin").unwrap();
        assert_eq!(pose[..3], [1.0, -2.0, 0.5]);
        let cells: Vec<i8> = r.bytes("data").unwrap().iter().map(|&b| b as i8).collect();
        assert_eq!(cells, data);
        assert_eq!(r.remaining(), 0);

        let e = encode_occupancy_grid(&OccupancyGridMsg { width: 4, ..msg }).unwrap_err();
        let e = e.to_string();
        assert!(e.contains("nav_msgs/msg/OccupancyGrid.data"), "{e}");
        assert!(e.contains("4 * 2 = 8 cells, got 6"), "{e}");
    }

    #[test]
    fn ros_encode_grid_map_reads_back() {
        // 2 rows x 3 cols, row-major.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, f32::NAN];
        let cm = column_major(&a, 2, 3);
        assert_eq!(cm[..5], [1.0, 4.0, 2.0, 5.0, 3.0]);
        assert!(cm[5].is_nan());
        assert!(column_major(&a, 4, 3).is_empty());
        assert!(column_major(&a, u32::MAX, u32::MAX).is_empty());
        let b = column_major(&[0.5; 6], 2, 3);
        let layers = [
            ("elevation", cm.as_slice()),
            ("traversability", b.as_slice()),
        ];
        let msg = GridMapMsg {
            stamp_ns: 1_000_000_000,
            frame_id: "map",
            resolution_m: 0.05,
            length_x_m: 0.1,
            length_y_m: 0.15,
            pose: Isometry3::translation(1.0, 2.0, 0.0),
            layers: &layers,
            rows: 2,
            cols: 3,
            basic_layers: &["elevation"],
            outer_start_index: 0,
            inner_start_index: 0,
        };
        let p = encode_grid_map(&msg).unwrap();
        let mut r = CdrReader::new(&p, GRID_MAP_TYPE).unwrap();
        Header::read(&mut r).unwrap();
        assert_eq!(r.f64_array::<3>("info").unwrap(), [0.05, 0.1, 0.15]);
        r.f64_array::<7>("pose").unwrap();
        assert_eq!(r.seq_len("layers", 1).unwrap(), 2);
        assert_eq!(r.string("l0").unwrap(), "elevation");
        assert_eq!(r.string("l1").unwrap(), "traversability");
        assert_eq!(r.seq_len("basic", 1).unwrap(), 1);
        assert_eq!(r.string("b0").unwrap(), "elevation");
        assert_eq!(r.seq_len("data", 1).unwrap(), 2);
        for layer in [&cm, &b] {
            assert_eq!(r.seq_len("dim", 1).unwrap(), 2);
            assert_eq!(r.string("label").unwrap(), "column_index");
            assert_eq!((r.u32("size").unwrap(), r.u32("stride").unwrap()), (3, 6));
            assert_eq!(r.string("label").unwrap(), "row_index");
            assert_eq!((r.u32("size").unwrap(), r.u32("stride").unwrap()), (2, 2));
            assert_eq!(r.u32("offset").unwrap(), 0);
            assert_eq!(r.seq_len("data", 4).unwrap(), 6);
            for v in layer.iter() {
                assert_eq!(r.u32("v").unwrap(), v.to_bits());
            }
        }
        // two uint16 indices
        assert_eq!(r.remaining(), 4);

        let short = [("elevation", &cm[..5])];
        let e = encode_grid_map(&GridMapMsg {
            layers: &short,
            ..msg
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("data[`elevation`]"), "{e}");
        assert!(e.contains("2 * 3 = 6 values, got 5"), "{e}");
        let e = encode_grid_map(&GridMapMsg {
            rows: 70_000,
            cols: 70_000,
            layers: &[],
            ..msg
        })
        .unwrap_err();
        assert!(e.to_string().contains("within uint32"), "{e}");
    }

    #[test]
    fn ros_encode_refuses_stamps_past_int32_seconds() {
        let late = (i32::MAX as u64 + 1) * 1_000_000_000;
        let e = encode_point_cloud2(late, "lidar", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sensor_msgs/msg/PointCloud2.header.stamp"),
            "{e}"
        );
        assert!(encode_odometry(late, "odom", "base", &iso()).is_err());
    }
}

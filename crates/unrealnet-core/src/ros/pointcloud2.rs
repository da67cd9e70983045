//! `sensor_msgs/msg/PointCloud2` to a [`PointCloud`].
//!
//! The message:
//! ```text
//! std_msgs/Header header        # stamp (sec i32, nanosec u32), frame_id
//! uint32 height, width          # height 1: unorganised; else rows x columns
//! sensor_msgs/PointField[] fields   # name, offset u32, datatype u8, count u32
//! bool is_bigendian             # byte order of `data` (not of the CDR)
//! uint32 point_step, row_step   # bytes per point, bytes per row
//! uint8[] data                  # height * row_step bytes
//! bool is_dense
//! ```
//! Fields `x`, `y`, `z` (metres, in `header.frame_id`) must be FLOAT32 or
//! FLOAT64; an `intensity` field of any numeric datatype is read when present
//! and converted to `f32` in the driver's unit. Other fields (`t`, `ring`,
//! padding) are skipped, as are padding bytes inside points and at row ends.
//! Points come out row-major: index `row * width + column`.
//!
//! NaN points (Ouster and other drivers publish NaN for no return in
//! organised clouds) are kept so the layout survives; [`PointCloud2::nonfinite`]
//! counts them and the caller decides (see [`PointCloud::remove_nonfinite`]).

use super::Header;
use super::cdr::CdrReader;
use crate::PointCloud;
use crate::error::{Error, Result};

/// The ROS type name, also the `path` of this module's errors.
pub const MSG_TYPE: &str = "sensor_msgs/msg/PointCloud2";

/// `sensor_msgs/msg/PointField` datatype constants.
pub mod datatype {
    /// `INT8`.
    pub const INT8: u8 = 1;
    /// `UINT8`.
    pub const UINT8: u8 = 2;
    /// `INT16`.
    pub const INT16: u8 = 3;
    /// `UINT16`.
    pub const UINT16: u8 = 4;
    /// `INT32`.
    pub const INT32: u8 = 5;
    /// `UINT32`.
    pub const UINT32: u8 = 6;
    /// `FLOAT32`.
    pub const FLOAT32: u8 = 7;
    /// `FLOAT64`.
    pub const FLOAT64: u8 = 8;

    /// Name and size in bytes of a datatype, `None` when it is not one.
    pub fn describe(datatype: u8) -> Option<(&'static str, usize)> {
        Some(match datatype {
            INT8 => ("INT8", 1),
            UINT8 => ("UINT8", 1),
            INT16 => ("INT16", 2),
            UINT16 => ("UINT16", 2),
            INT32 => ("INT32", 4),
            UINT32 => ("UINT32", 4),
            FLOAT32 => ("FLOAT32", 4),
            FLOAT64 => ("FLOAT64", 8),
            _ => return None,
        })
    }
}

/// One `sensor_msgs/msg/PointField`: where a channel sits inside a point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointField {
    /// Channel name (`x`, `intensity`, `t`, ...).
    pub name: String,
    /// Byte offset inside a point.
    pub offset: u32,
    /// One of the [`datatype`] constants.
    pub datatype: u8,
    /// Number of elements (1 for every channel read here).
    pub count: u32,
}

/// A decoded `sensor_msgs/msg/PointCloud2`.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2 {
    /// `header.stamp` in nanoseconds since the epoch.
    pub stamp_ns: u64,
    /// `header.frame_id`: the frame of the points (usually the sensor's).
    pub frame_id: String,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// The message's field list, as sent.
    pub fields: Vec<PointField>,
    /// The sender's claim that no point is invalid (not checked).
    pub is_dense: bool,
    /// `height * width` points, row-major, metres in `frame_id`; intensity
    /// when the message has an `intensity` field.
    pub cloud: PointCloud,
    /// How many points have a NaN or infinite coordinate.
    pub nonfinite: usize,
}

/// Where one channel is and how to read it.
#[derive(Debug, Clone, Copy)]
struct Channel {
    offset: usize,
    datatype: u8,
    size: usize,
}

/// Decodes a Zenoh payload (encapsulation header + CDR) holding a
/// `sensor_msgs/msg/PointCloud2`.
pub fn decode(payload: &[u8]) -> Result<PointCloud2> {
    let mut r = CdrReader::new(payload, MSG_TYPE)?;
    let header = Header::read(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    // A PointField takes at least 13 bytes: name length, offset, datatype, count.
    let n_fields = r.seq_len("fields", 13)?;
    let mut fields = Vec::with_capacity(n_fields);
    for i in 0..n_fields {
        fields.push(PointField {
            name: r.string(&format!("fields[{i}].name"))?,
            offset: r.u32(&format!("fields[{i}].offset"))?,
            datatype: r.u8(&format!("fields[{i}].datatype"))?,
            count: r.u32(&format!("fields[{i}].count"))?,
        });
    }
    let is_bigendian = r.bool("is_bigendian")?;
    let point_step = r.u32("point_step")?;
    let row_step = r.u32("row_step")?;
    let data = r.bytes("data")?;
    let is_dense = r.bool("is_dense")?;

    let err = |place: &str, expected: String| Error::format(MSG_TYPE, place, expected);
    let mut xyz_ch = [None; 3];
    for (slot, name) in xyz_ch.iter_mut().zip(["x", "y", "z"]) {
        *slot = channel(&fields, name, FLOAT_ONLY, point_step)?;
    }
    let [Some(cx), Some(cy), Some(cz)] = xyz_ch else {
        let missing: Vec<&str> = ["x", "y", "z"]
            .iter()
            .zip(xyz_ch)
            .filter(|(_, c)| c.is_none())
            .map(|(n, _)| *n)
            .collect();
        let have: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
        return Err(err(
            "fields",
            format!(
                "fields named x, y and z; missing {}, the message has [{}]",
                missing.join(", "),
                have.join(", ")
            ),
        ));
    };
    let ci = channel(&fields, "intensity", ANY_NUMERIC, point_step)?;

    let min_row = u64::from(width) * u64::from(point_step);
    if u64::from(row_step) < min_row {
        return Err(err(
            "row_step",
            format!(
                "at least width * point_step = {width} * {point_step} = {min_row}, got {row_step}"
            ),
        ));
    }
    let want = u64::from(height) * u64::from(row_step);
    if data.len() as u64 != want {
        return Err(err(
            "data",
            format!(
                "height * row_step = {height} * {row_step} = {want} bytes, got {}",
                data.len()
            ),
        ));
    }

    let n = if width == 0 {
        0
    } else {
        height as usize * width as usize
    };
    let mut xyz = Vec::with_capacity(n);
    let mut intensity = ci.map(|_| Vec::with_capacity(n));
    if n > 0 {
        for row in data.chunks_exact(row_step as usize) {
            for point in row.chunks_exact(point_step as usize).take(width as usize) {
                let v = |c: Channel| value(point, c, is_bigendian);
                xyz.push([v(cx) as f32, v(cy) as f32, v(cz) as f32]);
                if let (Some(out), Some(c)) = (intensity.as_mut(), ci) {
                    out.push(v(c) as f32);
                }
            }
        }
    }
    let cloud = PointCloud { xyz, intensity };
    if cloud.len() != n {
        // Unreachable after the checks above; kept so no input can slip by.
        return Err(err("data", format!("{n} points, decoded {}", cloud.len())));
    }
    let nonfinite = cloud.count_nonfinite();
    Ok(PointCloud2 {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        height,
        width,
        fields,
        is_dense,
        cloud,
        nonfinite,
    })
}

/// Datatypes accepted for coordinates.
const FLOAT_ONLY: &[u8] = &[datatype::FLOAT32, datatype::FLOAT64];
/// Datatypes accepted for intensity.
const ANY_NUMERIC: &[u8] = &[
    datatype::FLOAT32,
    datatype::UINT8,
    datatype::UINT16,
    datatype::FLOAT64,
    datatype::INT8,
    datatype::INT16,
    datatype::INT32,
    datatype::UINT32,
];

/// Finds the field `name` and checks it can be read: unique, count 1, an
/// `allowed` datatype, inside `point_step`. `None` when absent.
fn channel(
    fields: &[PointField],
    name: &str,
    allowed: &[u8],
    point_step: u32,
) -> Result<Option<Channel>> {
    let mut found = fields.iter().enumerate().filter(|(_, f)| f.name == name);
    let Some((i, f)) = found.next() else {
        return Ok(None);
    };
    let place = format!("fields[{i}] `{name}`");
    let err = |expected: String| Error::format(MSG_TYPE, place.as_str(), expected);
    if let Some((j, _)) = found.next() {
        return Err(err(format!(
            "one field named `{name}`, fields[{j}] has that name too"
        )));
    }
    if f.count != 1 {
        return Err(err(format!("count 1, got {}", f.count)));
    }
    let described = datatype::describe(f.datatype);
    let ok = described.filter(|_| allowed.contains(&f.datatype));
    let Some((_, size)) = ok else {
        let what = described.map_or("not a PointField datatype", |(n, _)| n);
        let accepted: Vec<String> = allowed
            .iter()
            .filter_map(|&d| datatype::describe(d).map(|(n, _)| format!("{n} ({d})")))
            .collect();
        return Err(err(format!(
            "datatype {}, got unsupported datatype {} ({what})",
            accepted.join(" or "),
            f.datatype
        )));
    };
    let end = u64::from(f.offset) + size as u64;
    if end > u64::from(point_step) {
        return Err(err(format!(
            "offset + size within point_step {point_step}, got offset {} + {size} bytes = {end}",
            f.offset
        )));
    }
    Ok(Some(Channel {
        offset: f.offset as usize,
        datatype: f.datatype,
        size,
    }))
}

/// Reads one channel of one point as `f64`. `point` is `point_step` bytes and
/// the channel lies inside it (checked by [`channel`]); out-of-range reads give
/// NaN rather than panicking.
fn value(point: &[u8], c: Channel, big_endian: bool) -> f64 {
    let Some(b) = point.get(c.offset..c.offset + c.size) else {
        return f64::NAN;
    };
    macro_rules! num {
        ($t:ty) => {{
            let mut a = [0u8; std::mem::size_of::<$t>()];
            a.copy_from_slice(b);
            f64::from(if big_endian {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            })
        }};
    }
    match c.datatype {
        datatype::INT8 => num!(i8),
        datatype::UINT8 => num!(u8),
        datatype::INT16 => num!(i16),
        datatype::UINT16 => num!(u16),
        datatype::INT32 => num!(i32),
        datatype::UINT32 => num!(u32),
        datatype::FLOAT32 => num!(f32),
        datatype::FLOAT64 => num!(f64),
        _ => f64::NAN,
    }
}

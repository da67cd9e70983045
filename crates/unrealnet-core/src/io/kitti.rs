//! KITTI velodyne scans (`.bin`).
//!
//! A headerless file of points, each 16 bytes: x, y, z in metres and a
//! reflectance, all little-endian `f32`. The frame is the sensor's (KITTI
//! velodyne: x forward, y left, z up, origin at the sensor).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::{f32_le, read_bytes};
use std::path::Path;

/// Bytes per KITTI point: four little-endian `f32`.
pub const POINT_BYTES: usize = 16;

/// Reads a KITTI scan: positions in metres in the sensor frame, and the
/// fourth value as intensity (KITTI stores reflectance in 0..1).
///
/// A file whose length is not a multiple of 16 bytes is an [`Error::Format`]
/// naming the byte count.
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = read_bytes(path)?;
    let len = bytes.len();
    if len % POINT_BYTES != 0 {
        return Err(Error::format(
            path,
            format!("byte {} (end of file)", len - len % POINT_BYTES),
            format!(
                "a multiple of {POINT_BYTES} bytes (x, y, z, intensity as little-endian f32 per \
                 point), found {len} bytes, {} past the last whole point",
                len % POINT_BYTES
            ),
        ));
    }
    let n = len / POINT_BYTES;
    let mut xyz = Vec::with_capacity(n);
    let mut intensity = Vec::with_capacity(n);
    for at in (0..len).step_by(POINT_BYTES) {
        xyz.push([
            f32_le(&bytes, at),
            f32_le(&bytes, at + 4),
            f32_le(&bytes, at + 8),
        ]);
        intensity.push(f32_le(&bytes, at + 12));
    }
    Ok(PointCloud {
        xyz,
        intensity: Some(intensity),
    })
}

//! ASTM E57 files (`.e57`), via the `e57` crate.
//!
//! Every point cloud (scan) in the file is read and moved by its pose into
//! the file's frame, so the result is all scans in one frame, in metres.
//! Cartesian and spherical coordinates are both read (spherical converted to
//! Cartesian before the pose). Points the file marks invalid (no coordinate,
//! or a direction without a range) are skipped and counted, silently:
//! [`read_counted`] returns the count, [`read`] drops it.
//!
//! Intensity is kept, in the file's own unit (not normalised to its limits),
//! when every scan has one; a valid point whose intensity is flagged invalid
//! gets NaN.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::open;
use ::e57::{CartesianCoordinate, E57Reader};
use std::path::Path;

/// An E57 file read into one cloud, with what was left out.
#[derive(Debug, Clone, PartialEq)]
pub struct E57Cloud {
    /// All scans in the file's frame, metres.
    pub cloud: PointCloud,
    /// Number of scans read.
    pub scans: usize,
    /// Points skipped because the file marks their coordinates invalid.
    pub skipped_invalid: usize,
}

/// Reads all scans of an E57 file into the file's frame (metres); invalid
/// points are skipped, see [`read_counted`] for how many.
pub fn read(path: &Path) -> Result<PointCloud> {
    read_counted(path).map(|r| r.cloud)
}

/// Like [`read`], also saying how many scans were read and how many points
/// were skipped as invalid.
pub fn read_counted(path: &Path) -> Result<E57Cloud> {
    let mut reader = E57Reader::new(open(path)?).map_err(|e| {
        Error::format(
            path,
            "E57 header and XML section",
            format!("a valid E57 file ({e})"),
        )
    })?;
    let scans = reader.pointclouds();
    let with_intensity = !scans.is_empty() && scans.iter().all(|s| s.has_intensity());
    let mut xyz = Vec::new();
    let mut intensity = Vec::new();
    let mut skipped_invalid = 0;
    for (k, scan) in scans.iter().enumerate() {
        let name = scan
            .guid
            .as_deref()
            .or(scan.name.as_deref())
            .unwrap_or("no guid");
        let place = |i: Option<u64>| match i {
            Some(i) => format!("point cloud {k} ({name}), point {i}"),
            None => format!("point cloud {k} ({name})"),
        };
        let mut points = reader.pointcloud_simple(scan).map_err(|e| {
            Error::format(path, place(None), format!("a readable point cloud ({e})"))
        })?;
        points.spherical_to_cartesian(true);
        points.apply_pose(true);
        points.normalize_intensity(false);
        points.intensity_to_color(false);
        for (i, p) in (0u64..).zip(&mut points) {
            let p = p.map_err(|e| {
                Error::format(
                    path,
                    place(Some(i)),
                    format!("{} point records as the file says ({e})", scan.records),
                )
            })?;
            let CartesianCoordinate::Valid { x, y, z } = p.cartesian else {
                skipped_invalid += 1;
                continue;
            };
            xyz.push([x as f32, y as f32, z as f32]);
            if with_intensity {
                intensity.push(p.intensity.unwrap_or(f32::NAN));
            }
        }
    }
    Ok(E57Cloud {
        cloud: PointCloud {
            xyz,
            intensity: with_intensity.then_some(intensity),
        },
        scans: scans.len(),
        skipped_invalid,
    })
}

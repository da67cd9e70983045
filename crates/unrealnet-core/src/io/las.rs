//! ASPRS LAS and LAZ files (`.las`, `.laz`), via the `las` crate.
//!
//! Coordinates are the file's world coordinates (scale and offset applied), in
//! the file's units and coordinate system (metres for the projected and local
//! systems lidar data use), cast to `f32`: clouds in large georeferenced
//! coordinates lose precision and should be shifted to a local origin first.
//! Intensity is the point's `u16` intensity as `f32` (LAS always has one;
//! files that do not record it store zeros).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::open;
use std::path::Path;

/// Points decoded per batch (bounds memory use before the data are seen).
const BATCH: u64 = 1 << 20;

/// Reads a LAS or LAZ file: world coordinates as `f32`, intensity as `f32`.
///
/// A file with fewer point records than its header says is an
/// [`Error::Format`] naming the first missing point.
pub fn read(path: &Path) -> Result<PointCloud> {
    let mut reader = ::las::Reader::new(open(path)?).map_err(|e| {
        Error::format(
            path,
            "header, variable length records or LAZ chunk table",
            format!("a LAS/LAZ file ({e})"),
        )
    })?;
    let total = reader.header().number_of_points();
    check_size(path, reader.header(), total)?;
    let cap = usize::try_from(total.min(BATCH)).unwrap_or(0);
    let mut xyz = Vec::with_capacity(cap);
    let mut intensity = Vec::with_capacity(cap);
    let mut batch = ::las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let mut done = 0u64;
    while done < total {
        let want = (total - done).min(BATCH);
        let got = reader.fill_points(want, &mut batch).map_err(|e| {
            Error::format(
                path,
                format!("point {done} or after"),
                format!("{total} point records as the header says ({e})"),
            )
        })?;
        if got < want {
            return Err(Error::format(
                path,
                format!("point {}", done + got),
                format!("{total} point records as the header says"),
            ));
        }
        let (x, y, z) = (batch.x(), batch.y(), batch.z());
        xyz.extend(
            x.zip(y)
                .zip(z)
                .map(|((x, y), z)| [x as f32, y as f32, z as f32]),
        );
        intensity.extend(batch.intensity().map(f32::from));
        done += got;
    }
    Ok(PointCloud {
        xyz,
        intensity: Some(intensity),
    })
}

/// For uncompressed LAS, refuses up front a file too short for the point
/// records its header announces, naming the first missing point.
fn check_size(path: &Path, header: &::las::Header, total: u64) -> Result<()> {
    let format = header.point_format();
    if format.is_compressed {
        return Ok(());
    }
    let Ok(raw) = header.clone().into_raw() else {
        return Ok(());
    };
    let file_len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    let start = u64::from(raw.offset_to_point_data);
    let record = u64::from(format.len());
    let whole = file_len.saturating_sub(start) / record.max(1);
    if whole < total {
        return Err(Error::format(
            path,
            format!("byte {file_len} (end of file, point {whole} of {total})"),
            format!(
                "{total} point records of {record} bytes from byte {start} as the header says, \
                 found {whole}"
            ),
        ));
    }
    Ok(())
}

//! Readers for real scan and point-cloud files.
//!
//! [`read_cloud`] reads one file into a [`PointCloud`]: coordinates in metres
//! (what every format here stores; nothing is rescaled), in the frame of the
//! file (for a sensor scan: x forward, y left, z up, origin at the sensor).
//! The only transform applied is E57's per-scan pose, which the format defines
//! as the map from each scan's frame into the file's frame.
//!
//! Points are returned as stored: NaN or infinite coordinates (organised PCD
//! clouds mark empty cells with NaN) are kept, so the caller can count and drop
//! them with [`PointCloud::remove_nonfinite`]. E57 points flagged invalid by
//! the file itself are skipped; [`e57::read_counted`] says how many.
//!
//! A malformed or truncated file is an [`Error::Format`] naming the file, the
//! place (line, byte offset, header key or point index) and what was expected.
//! A reader never returns part of a file.

pub mod bin_sidecar;
pub mod e57;
pub mod kitti;
pub mod las;
pub mod pcd;
pub mod ply;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// A point-cloud file format known to [`read_cloud`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CloudFormat {
    /// KITTI velodyne `.bin`: little-endian `f32` x, y, z (metres), intensity.
    Kitti,
    /// Headerless little-endian `f32` rows described by a JSON sidecar
    /// `NAME.json` next to `NAME.bin` (see [`bin_sidecar`]).
    Bin,
    /// PCL's PCD, v0.7 and older headers; ascii, binary, binary_compressed.
    Pcd,
    /// PLY (Stanford polygon format); ascii and binary of either byte order.
    Ply,
    /// ASPRS LAS, and its compressed form LAZ.
    Las,
    /// ASTM E57.
    E57,
}

/// The values [`CloudFormat::from_str`] accepts, for messages and `--help`.
pub const FORMAT_NAMES: &str = "kitti, bin, pcd, ply, las, laz, e57";

impl CloudFormat {
    /// The format's short name, as accepted by [`CloudFormat::from_str`].
    pub fn name(self) -> &'static str {
        match self {
            CloudFormat::Kitti => "kitti",
            CloudFormat::Bin => "bin",
            CloudFormat::Pcd => "pcd",
            CloudFormat::Ply => "ply",
            CloudFormat::Las => "las",
            CloudFormat::E57 => "e57",
        }
    }

    /// The format of `path`, told by its extension (case-insensitive).
    ///
    /// `.bin` is ambiguous: it is [`CloudFormat::Bin`] when a JSON sidecar
    /// `NAME.json` with a `fields` key lies next to `NAME.bin`, else
    /// [`CloudFormat::Kitti`]. A sidecar that mentions `fields` but does not
    /// parse also means `Bin`, so that reading it reports the broken sidecar.
    /// An unknown or missing extension is an [`Error::InvalidArgument`] that
    /// lists the formats and suggests `--format`.
    pub fn from_path(path: &Path) -> Result<CloudFormat> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        if ext == "bin" {
            return Ok(if bin_sidecar::has_sidecar(path) {
                CloudFormat::Bin
            } else {
                CloudFormat::Kitti
            });
        }
        // the other extensions are the format names themselves
        ext.parse::<CloudFormat>()
            .ok()
            .filter(|f| !matches!(f, CloudFormat::Kitti | CloudFormat::Bin))
            .ok_or_else(|| {
                Error::invalid(
                    "format",
                    format!(
                        "cannot tell the point-cloud format of {} from its extension{}; known \
                         extensions: .bin (KITTI, or float32 rows with a NAME.json sidecar), .pcd, \
                         .ply, .las, .laz, .e57; name the format with --format ({FORMAT_NAMES})",
                        path.display(),
                        if ext.is_empty() {
                            " (it has none)".to_string()
                        } else {
                            format!(" `.{ext}`")
                        }
                    ),
                )
            })
    }
}

impl FromStr for CloudFormat {
    type Err = Error;

    /// Parses `kitti|bin|pcd|ply|las|laz|e57` (case-insensitive; `laz` is
    /// [`CloudFormat::Las`]).
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "kitti" => Ok(CloudFormat::Kitti),
            "bin" => Ok(CloudFormat::Bin),
            "pcd" => Ok(CloudFormat::Pcd),
            "ply" => Ok(CloudFormat::Ply),
            "las" | "laz" => Ok(CloudFormat::Las),
            "e57" => Ok(CloudFormat::E57),
            _ => Err(Error::invalid(
                "format",
                format!("unknown point-cloud format `{s}`; expected one of {FORMAT_NAMES}"),
            )),
        }
    }
}

impl fmt::Display for CloudFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Reads the point cloud in `path`, in metres, in the file's frame.
///
/// With `format` `None` the format is told from the extension
/// ([`CloudFormat::from_path`]). See the module docs for what is kept and
/// what is an error.
pub fn read_cloud(path: &Path, format: Option<CloudFormat>) -> Result<PointCloud> {
    let format = match format {
        Some(f) => f,
        None => CloudFormat::from_path(path)?,
    };
    match format {
        CloudFormat::Kitti => kitti::read(path),
        CloudFormat::Bin => bin_sidecar::read(path),
        CloudFormat::Pcd => pcd::read(path),
        CloudFormat::Ply => ply::read(path),
        CloudFormat::Las => las::read(path),
        CloudFormat::E57 => e57::read(path),
    }
}

/// The whole file, or an [`Error::Io`] naming it.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Opens `path` for buffered reading, or an [`Error::Io`] naming it.
pub(crate) fn open(path: &Path) -> Result<std::io::BufReader<std::fs::File>> {
    std::fs::File::open(path)
        .map(std::io::BufReader::new)
        .map_err(|e| Error::io(path, e))
}

/// Little-endian `f32` at `bytes[at..at + 4]`; the caller has checked the length.
pub(crate) fn f32_le(bytes: &[u8], at: usize) -> f32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    f32::from_le_bytes(b)
}

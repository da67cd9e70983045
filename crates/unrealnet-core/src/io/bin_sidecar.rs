//! Float32 rows described by a JSON sidecar (the format of `shared/data/real`).
//!
//! `NAME.bin` holds `point_count` rows of little-endian `f32`, one point per
//! row, one value per entry of `fields`; `NAME.json` next to it gives
//! `fields` (must include `x`, `y`, `z`; `intensity` is optional; others are
//! skipped), `stride_bytes` (4 per field) and `point_count`, and optionally
//! `dtype` (`float32 little-endian`). Coordinates are metres in the frame the
//! sidecar's `frame` key describes (x forward, y left, z up for the data
//! shipped here).

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::io::{f32_le, read_bytes};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The keys of a sidecar this reader uses; others (provenance, bounds,
/// checks) are ignored.
#[derive(Debug, Clone, Deserialize)]
pub struct Sidecar {
    /// Name of each `f32` column, in row order.
    pub fields: Vec<String>,
    /// Bytes per row; must be `4 * fields.len()`.
    pub stride_bytes: usize,
    /// Number of rows in the `.bin` file.
    pub point_count: usize,
    /// Element type, when given: `float32 little-endian`.
    #[serde(default)]
    pub dtype: Option<String>,
}

/// The sidecar path of `bin`: the same name with the extension `.json`.
pub fn sidecar_path(bin: &Path) -> PathBuf {
    bin.with_extension("json")
}

/// True when `bin` has a sidecar that names `fields`: a JSON object with that
/// key, or a file that mentions it but does not parse (so the read reports it).
pub fn has_sidecar(bin: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(sidecar_path(bin)) else {
        return false;
    };
    match serde_json::from_str::<serde_json::Value>(&text) {
        Ok(v) => v.get("fields").is_some(),
        Err(_) => text.contains("\"fields\""),
    }
}

/// Reads and checks the sidecar of `bin`.
pub fn read_sidecar(bin: &Path) -> Result<Sidecar> {
    let json = sidecar_path(bin);
    let text = std::fs::read_to_string(&json).map_err(|e| Error::io(&json, e))?;
    let car: Sidecar = serde_json::from_str(&text).map_err(|e| {
        Error::format(
            &json,
            format!("line {} column {}", e.line(), e.column()),
            format!("a JSON object with `fields`, `stride_bytes` and `point_count` ({e})"),
        )
    })?;
    if let Some(dtype) = &car.dtype {
        let d = dtype.to_ascii_lowercase();
        if !(d == "<f4" || (d.contains("float32") && !d.contains("big"))) {
            return Err(Error::format(
                &json,
                "key `dtype`",
                format!("`float32 little-endian`, found `{dtype}`"),
            ));
        }
    }
    columns(&car, &json)?;
    if car.stride_bytes != 4 * car.fields.len() {
        return Err(Error::format(
            &json,
            "key `stride_bytes`",
            format!(
                "4 bytes per field, {} for {:?}, found {}",
                4 * car.fields.len(),
                car.fields,
                car.stride_bytes
            ),
        ));
    }
    Ok(car)
}

/// The columns of x, y, z and of intensity if there is one.
fn columns(car: &Sidecar, json: &Path) -> Result<([usize; 3], Option<usize>)> {
    let col = |name: &str| car.fields.iter().position(|f| f == name);
    match (col("x"), col("y"), col("z")) {
        (Some(x), Some(y), Some(z)) => Ok(([x, y, z], col("intensity"))),
        _ => Err(Error::format(
            json,
            "key `fields`",
            format!("a list naming x, y and z, found {:?}", car.fields),
        )),
    }
}

/// Reads `bin` as its sidecar describes: positions in metres in the sidecar's
/// frame, intensity when `fields` has one.
///
/// The file size must be exactly `point_count * stride_bytes`; anything else
/// is an [`Error::Format`] naming both sizes.
pub fn read(bin: &Path) -> Result<PointCloud> {
    let car = read_sidecar(bin)?;
    let bytes = read_bytes(bin)?;
    let ([ix, iy, iz], ii) = columns(&car, &sidecar_path(bin))?;
    let stride = car.stride_bytes;
    let want = car.point_count.checked_mul(stride);
    if want != Some(bytes.len()) {
        return Err(Error::format(
            bin,
            format!("byte {} (end of file)", bytes.len()),
            format!(
                "{} bytes: point_count {} x stride_bytes {stride} as {} says, found {} bytes \
                 ({} whole rows)",
                want.map_or_else(|| "overflowing".to_string(), |w| w.to_string()),
                car.point_count,
                sidecar_path(bin).display(),
                bytes.len(),
                bytes.len() / stride.max(1)
            ),
        ));
    }
    let rows = (0..car.point_count).map(|i| i * stride);
    let xyz = rows
        .clone()
        .map(|at| {
            [
                f32_le(&bytes, at + 4 * ix),
                f32_le(&bytes, at + 4 * iy),
                f32_le(&bytes, at + 4 * iz),
            ]
        })
        .collect();
    let intensity = ii.map(|ii| rows.map(|at| f32_le(&bytes, at + 4 * ii)).collect());
    Ok(PointCloud { xyz, intensity })
}

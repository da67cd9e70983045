//! A robot's fused map as bytes, for checkpoints: everything needed to
//! continue fusing after a restart. Pure: bytes in, bytes out (the service's
//! `src/service/checkpoint.rs` adds the checksummed envelope and does the
//! file I/O).
//!
//! The bytes are a safetensors file (readable from Python with
//! `safetensors.numpy.load`):
//! * `mean` f32 `[7, N, N]`: fused means, NaN unobserved;
//! * `var` f32 `[7, N, N]`: fused **variances** (not stddevs, so that
//!   nothing is lost to a square root), +inf unobserved;
//! * `count` u32 `[N, N]`: predictions fused per cell;
//! * `updated_ns` u64 `[N, N]`: stamp of each cell's latest update (the
//!   variances hold the process noise up to it);
//! * `last_seen_ns` u64 `[N, N]`, `seen_count` u32 `[N, N]`: the evidence
//!   layers (latest scan with points in the cell, 0 never; scans with points);
//! * `map_stamp_ns` u64 `[1]`: the map's clock;
//!
//! in the row-major order of the map's grid (the ring buffers unrolled), and
//! metadata `format` (`unrealnet-fused-map`), `format_version` (`2`; version
//! 1 files, written before the evidence layers, are read with every cell
//! never seen and updated at the robot's stamp),
//! `grid` (the [`GridSpec`] as JSON, centre included), `features` (the
//! layer names), `error_correlation`, and `robot` (the robot's id, latest
//! stamp, map sequence, scans fused and latest sensor pose as JSON).
//! The metadata is for people; the floats are read back from the
//! `scalars` f64 `[11]` tensor (`cell_size_m, centre_x_m, centre_y_m,
//! error_correlation, x, y, z, qx, qy, qz, qw` of the sensor pose), bit for
//! bit.

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature};
use crate::fusion::{FusedMap, FusedParts};
use crate::grid::GridSpec;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The value of the `format` metadata key.
pub const FORMAT: &str = "unrealnet-fused-map";
/// The version written.
pub const FORMAT_VERSION: u32 = 2;
/// The versions read.
pub const READ_VERSIONS: [u32; 2] = [1, 2];
/// Length of the `scalars` tensor.
const SCALARS: usize = 11;

/// What a checkpoint keeps of the robot besides its map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotRecord {
    /// The robot's id.
    pub robot_id: String,
    /// Stamp of the latest fused scan, ns.
    pub stamp_ns: u64,
    /// The map's sequence number (updates so far).
    pub sequence: u64,
    /// Scans fused so far.
    pub scans_fused: u64,
    /// The latest sensor pose `map_from_sensor` as `[x, y, z, qx, qy, qz, qw]`.
    pub map_from_sensor: [f64; 7],
}

/// A decoded checkpoint.
#[derive(Debug, Clone)]
pub struct FusedCheckpoint {
    /// The map, ready to fuse.
    pub map: FusedMap,
    /// The robot's record.
    pub robot: RobotRecord,
}

/// Why a checkpoint's bytes were refused, for the caller's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Not a fused-map file, or its structure or values are broken.
    Corrupt,
    /// Another `format_version`.
    Version,
}

impl Refusal {
    /// A short label (`corrupt`, `version`).
    pub fn label(self) -> &'static str {
        match self {
            Refusal::Corrupt => "corrupt",
            Refusal::Version => "version",
        }
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn serialise_err(e: impl std::fmt::Display) -> Error {
    Error::invalid("fused map", format!("cannot serialise: {e}"))
}

/// Serialises `map` and `robot` (see the module doc).
pub fn to_bytes(map: &FusedMap, robot: &RobotRecord) -> Result<Vec<u8>> {
    parts_to_bytes(&map.to_parts(), robot)
}

/// [`to_bytes`] from the map's [`FusedMap::to_parts`] (a copy taken under
/// a lock can be serialised after the lock is released).
pub fn parts_to_bytes(parts: &FusedParts, robot: &RobotRecord) -> Result<Vec<u8>> {
    let n = parts.grid.cells_per_side;
    let mean = f32_bytes(&parts.mean);
    let var = f32_bytes(&parts.var);
    let count: Vec<u8> = parts.count.iter().flat_map(|c| c.to_le_bytes()).collect();
    let updated: Vec<u8> = parts
        .updated_ns
        .iter()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let seen_at: Vec<u8> = parts
        .last_seen_ns
        .iter()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let seen: Vec<u8> = parts
        .seen_count
        .iter()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let stamp = parts.stamp_ns.to_le_bytes();
    let g = &parts.grid;
    let p = &robot.map_from_sensor;
    let scalars: Vec<u8> = [
        g.cell_size_m,
        g.centre_xy_m[0],
        g.centre_xy_m[1],
        f64::from(parts.error_correlation),
        p[0],
        p[1],
        p[2],
        p[3],
        p[4],
        p[5],
        p[6],
    ]
    .iter()
    .flat_map(|x| x.to_le_bytes())
    .collect();
    let shape = vec![FEATURE_COUNT, n, n];
    let view = |d, s: Vec<usize>, b| TensorView::new(d, s, b).map_err(serialise_err);
    let tensors = vec![
        ("mean".to_string(), view(Dtype::F32, shape.clone(), &mean)?),
        ("var".to_string(), view(Dtype::F32, shape, &var)?),
        ("count".to_string(), view(Dtype::U32, vec![n, n], &count)?),
        (
            "updated_ns".to_string(),
            view(Dtype::U64, vec![n, n], &updated)?,
        ),
        (
            "last_seen_ns".to_string(),
            view(Dtype::U64, vec![n, n], &seen_at)?,
        ),
        (
            "seen_count".to_string(),
            view(Dtype::U32, vec![n, n], &seen)?,
        ),
        (
            "map_stamp_ns".to_string(),
            view(Dtype::U64, vec![1], &stamp)?,
        ),
        (
            "scalars".to_string(),
            view(Dtype::F64, vec![SCALARS], &scalars)?,
        ),
    ];
    let meta: HashMap<String, String> = [
        ("format".to_string(), FORMAT.to_string()),
        ("format_version".to_string(), FORMAT_VERSION.to_string()),
        (
            "grid".to_string(),
            serde_json::to_string(&parts.grid).map_err(serialise_err)?,
        ),
        (
            "features".to_string(),
            Feature::ALL.map(Feature::name).join(","),
        ),
        (
            "error_correlation".to_string(),
            serde_json::to_string(&parts.error_correlation).map_err(serialise_err)?,
        ),
        (
            "robot".to_string(),
            serde_json::to_string(robot).map_err(serialise_err)?,
        ),
    ]
    .into();
    safetensors::serialize(tensors, Some(meta)).map_err(serialise_err)
}

/// Reads [`to_bytes`]' output back, checking the format, version, shapes,
/// dtypes and values ([`FusedMap::from_parts`]). Errors name the place.
pub fn from_bytes(bytes: &[u8]) -> std::result::Result<FusedCheckpoint, (Refusal, String)> {
    let bad = |what: String| (Refusal::Corrupt, what);
    let (_, header) = SafeTensors::read_metadata(bytes)
        .map_err(|e| bad(format!("not a safetensors file ({e})")))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |k: &str| {
        meta.get(k)
            .ok_or_else(|| bad(format!("metadata has no `{k}`")))
    };
    if get("format")? != FORMAT {
        return Err(bad(format!("metadata `format` is not `{FORMAT}`")));
    }
    let version = get("format_version")?;
    let Some(version) = READ_VERSIONS
        .into_iter()
        .find(|v| version == &v.to_string())
    else {
        return Err((
            Refusal::Version,
            format!("format version {version}, this build reads {READ_VERSIONS:?}"),
        ));
    };
    let mut grid: GridSpec = serde_json::from_str(get("grid")?)
        .map_err(|e| bad(format!("metadata `grid` is not a grid spec ({e})")))?;
    let names = Feature::ALL.map(Feature::name).join(",");
    if get("features")? != &names {
        return Err(bad(format!("metadata `features` is not `{names}`")));
    }
    let mut robot: RobotRecord =
        serde_json::from_str(get("robot")?).map_err(|e| bad(format!("metadata `robot` ({e})")))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| bad(format!("safetensors data ({e})")))?;
    // the exact floats (JSON parsing may round the last bit)
    let scalars = st
        .tensor("scalars")
        .map_err(|_| bad("no `scalars` tensor".into()))?;
    if scalars.dtype() != Dtype::F64 || scalars.shape() != [SCALARS] {
        return Err(bad(format!("`scalars` is not F64 [{SCALARS}]")));
    }
    let x: Vec<f64> = scalars
        .data()
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    grid = GridSpec::from_parts(x[0], grid.cells_per_side, [x[1], x[2]])
        .map_err(|e| bad(e.to_string()))?;
    let error_correlation = x[3] as f32;
    robot.map_from_sensor.copy_from_slice(&x[4..11]);
    let n = grid.cells_per_side;
    let tensor = |name: &str, dtype: Dtype, shape: &[usize]| {
        let t = st
            .tensor(name)
            .map_err(|_| bad(format!("no `{name}` tensor")))?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(bad(format!(
                "`{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data().to_vec())
    };
    let words = |b: Vec<u8>| -> Vec<[u8; 4]> {
        b.chunks_exact(4)
            .map(|b| [b[0], b[1], b[2], b[3]])
            .collect()
    };
    let u64s = |b: Vec<u8>| -> Vec<u64> {
        b.chunks_exact(8)
            .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect()
    };
    let layers = [FEATURE_COUNT, n, n];
    let mean = words(tensor("mean", Dtype::F32, &layers)?);
    let var = words(tensor("var", Dtype::F32, &layers)?);
    let count: Vec<u32> = words(tensor("count", Dtype::U32, &[n, n])?)
        .into_iter()
        .map(u32::from_le_bytes)
        .collect();
    let (updated_ns, last_seen_ns, seen_count, stamp_ns) = if version >= 2 {
        let stamp = u64s(tensor("map_stamp_ns", Dtype::U64, &[1])?)[0];
        (
            u64s(tensor("updated_ns", Dtype::U64, &[n, n])?),
            u64s(tensor("last_seen_ns", Dtype::U64, &[n, n])?),
            words(tensor("seen_count", Dtype::U32, &[n, n])?)
                .into_iter()
                .map(u32::from_le_bytes)
                .collect(),
            stamp,
        )
    } else {
        // version 1: no evidence; every estimate as of the robot's stamp
        let cells = n * n;
        (
            vec![robot.stamp_ns; cells],
            vec![0; cells],
            vec![0; cells],
            robot.stamp_ns,
        )
    };
    let parts = FusedParts {
        grid,
        mean: mean.into_iter().map(f32::from_le_bytes).collect(),
        var: var.into_iter().map(f32::from_le_bytes).collect(),
        count,
        updated_ns,
        last_seen_ns,
        seen_count,
        stamp_ns,
        error_correlation,
    };
    let map = FusedMap::from_parts(parts).map_err(|e| bad(e.to_string()))?;
    Ok(FusedCheckpoint { map, robot })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::feature_map::FeatureMap;
    use crate::fusion::ScanUpdate;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    /// A prediction on a 1 m grid of 0.05 m cells with values varying per cell.
    fn prediction(seed: f32) -> FeatureMap {
        let grid = GridSpec::new(1.0, 0.05).unwrap();
        let cells = grid.cell_count();
        let mean: Vec<f32> = (0..FEATURE_COUNT * cells)
            .map(|i| ((i as f32 * 0.37 + seed).sin() * 0.5).abs())
            .collect();
        let stddev: Vec<f32> = (0..FEATURE_COUNT * cells)
            .map(|i| 0.05 + ((i as f32 * 0.11 + seed).cos() * 0.03).abs())
            .collect();
        FeatureMap {
            grid,
            mean,
            stddev: Some(stddev),
            observed: vec![true; cells],
        }
    }

    fn record() -> RobotRecord {
        RobotRecord {
            robot_id: "spot-1".into(),
            stamp_ns: 1_700_000_000_123_456_789,
            sequence: 3,
            scans_fused: 3,
            map_from_sensor: [
                0.1,
                -2.3,
                0.45,
                0.0,
                0.0,
                0.3826834323650898,
                0.9238795325112867,
            ],
        }
    }

    /// A map moved off the origin (a scrolled ring) with three fused scans.
    fn fused_map() -> FusedMap {
        let mut map = FusedMap::new(GridSpec::new(2.0, 0.05).unwrap()).unwrap();
        map.set_error_correlation(0.25).unwrap();
        for (i, (x, y, yaw)) in [(0.0, 0.0, 0.0), (0.33, -0.21, 0.4), (0.71, -0.58, -0.2)]
            .into_iter()
            .enumerate()
        {
            let pose = Isometry3::from_parts(
                Translation3::new(x, y, 0.1 * i as f64),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
            let pred = prediction(i as f32);
            map.fuse(&ScanUpdate::new(
                &pred,
                pose,
                1_000_000_000 * (i as u64 + 1),
            ))
            .unwrap();
        }
        map
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn a_map_round_trips_bit_for_bit_and_fuses_on_identically() {
        let map = fused_map();
        assert_ne!(map.grid().centre_xy_m, [0.0, 0.0], "the ring has scrolled");
        let bytes = to_bytes(&map, &record()).unwrap();
        let back = from_bytes(&bytes).unwrap();
        assert_eq!(back.robot, record());
        let (a, b) = (map.to_parts(), back.map.to_parts());
        assert_eq!(a.grid, b.grid);
        assert_eq!(bits(&a.mean), bits(&b.mean));
        assert_eq!(bits(&a.var), bits(&b.var));
        assert_eq!(a.count, b.count);
        assert_eq!(
            (&a.updated_ns, &a.last_seen_ns, &a.seen_count, a.stamp_ns),
            (&b.updated_ns, &b.last_seen_ns, &b.seen_count, b.stamp_ns)
        );
        assert!(a.seen_count.contains(&3) && a.last_seen_ns.contains(&3_000_000_000));
        assert_eq!(a.error_correlation.to_bits(), b.error_correlation.to_bits());
        assert!(a.count.contains(&3) && a.count.contains(&0));
        // continuing to fuse (with a scroll) gives the same map
        let pose = Isometry3::from_parts(
            Translation3::new(-0.4, 0.9, 0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.1),
        );
        let (mut m1, mut m2) = (map, back.map);
        // the bytes hold the window; the tiles of what scrolled out travel
        // apart (the service's tile files), given back as it does at a restart
        let keys: Vec<_> = m1.tiles().keys().copied().collect();
        for key in keys {
            let tile = m1.tiles().get(&key).unwrap().clone();
            m2.insert_tile(key, tile).unwrap();
        }
        let pred = prediction(7.0);
        m1.fuse(&ScanUpdate::new(&pred, pose, 9_000_000_000))
            .unwrap();
        m2.fuse(&ScanUpdate::new(&pred, pose, 9_000_000_000))
            .unwrap();
        let (a, b) = (m1.to_parts(), m2.to_parts());
        assert_eq!(bits(&a.mean), bits(&b.mean));
        assert_eq!(bits(&a.var), bits(&b.var));
        assert_eq!(a.count, b.count);
        assert_eq!(a.last_seen_ns, b.last_seen_ns);
        assert_eq!(a.grid, b.grid);
    }

    #[test]
    fn broken_bytes_are_refused_with_a_reason() {
        let bytes = to_bytes(&fused_map(), &record()).unwrap();
        for cut in [0, 7, bytes.len() / 2, bytes.len() - 1] {
            let (why, msg) = from_bytes(&bytes[..cut]).unwrap_err();
            assert_eq!(why, Refusal::Corrupt, "cut at {cut}: {msg}");
        }
        let key = b"\"format_version\":\"2\"";
        let at = bytes.windows(key.len()).position(|w| w == key).unwrap();
        let mut v3 = bytes.clone();
        v3[at + key.len() - 2] = b'3';
        let (why, msg) = from_bytes(&v3).unwrap_err();
        assert_eq!(why, Refusal::Version, "{msg}");
        assert!(msg.contains("version 3"), "{msg}");
        // a variance made negative in the data is caught by the value check
        let mut neg = bytes.clone();
        let (header, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let start = 8 + header + meta.info("var").unwrap().data_offsets.0;
        let parts = fused_map().to_parts();
        let j = parts.var.iter().position(|v| v.is_finite()).unwrap();
        let at = start + 4 * j;
        neg[at + 3] ^= 0x80;
        let (why, msg) = from_bytes(&neg).unwrap_err();
        assert_eq!(why, Refusal::Corrupt);
        assert!(msg.contains("variance"), "{msg}");
    }

    #[test]
    fn parts_with_inconsistent_values_are_refused() {
        let mut parts = fused_map().to_parts();
        let j = parts.count.iter().position(|&c| c > 0).unwrap();
        parts.count[j] = 0;
        assert!(FusedMap::from_parts(parts.clone()).is_err());
        parts.count.pop();
        assert!(FusedMap::from_parts(parts).is_err());
    }
}

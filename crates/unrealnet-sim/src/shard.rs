//! Dataset shards: safetensors files that Rust and Python read without
//! custom parsing (`safetensors.numpy.load_file`).
//!
//! One shard holds `K` samples:
//!
//! | tensor | dtype | shape | content |
//! |---|---|---|---|
//! | `points` | F32 | `[P, 3]` | all samples' input points in `G`, concatenated |
//! | `point_offsets` | I64 | `[K + 1]` | sample `k`'s points are `points[off[k]..off[k+1]]` |
//! | `label_mean` | F32 | `[K, 7, N, N]` | label means (NaN = no value) |
//! | `label_mask` | U8 | `[K, N, N]` | 1 where the label has values |
//! | `input_observed` | U8 | `[K, N, N]` | 1 where the input has a point |
//! | `pose` | F64 | `[K, 7]` | `world_from_sensor`: tx, ty, tz, qx, qy, qz, qw |
//! | `env_id` | I32 | `[K]` | index into the manifest's environments |
//! | `sensor_height_m` | F32 | `[K]` | the sensor's height above the terrain of its pose cell (m) |
//! | `sensor_id` | I32 | `[K]` | index into the manifest's `sensors` (the lidar model that took the sample) |
//! | `baseline_mean` | F32 | `[K, 7, N, N]` | only with `datagen --baseline`: the mapping baseline on the input points (NaN = no value) |
//!
//! Metadata holds one key, `unrealnet`, a JSON object with the format
//! version, grid and feature names (one key, so the bytes are deterministic).

use crate::dataset::Sample;
use safetensors::{Dtype, tensor::TensorView};
use std::collections::HashMap;
use unrealnet_core::error::{Error, Result};
use unrealnet_core::feature_map::{FEATURE_COUNT, Feature};
use unrealnet_core::grid::GridSpec;

/// Version of the shard layout above.
pub const SHARD_FORMAT_VERSION: u32 = 1;

fn bytes_of<T: Copy, const N: usize>(v: &[T], to: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| to(x)).collect()
}

/// Serialises samples of one environment into shard bytes.
/// `sensor_ids` holds each sample's index into the manifest's `sensors`;
/// `baselines`, when given, one `[7][N][N]` map per sample.
pub fn to_bytes(
    samples: &[Sample],
    sensor_ids: &[i32],
    baselines: Option<&[Vec<f32>]>,
    env_id: i32,
    grid: &GridSpec,
) -> Result<Vec<u8>> {
    let k = samples.len();
    if sensor_ids.len() != k {
        return Err(Error::invalid(
            "sensor_ids",
            format!("need one per sample: {k}, got {}", sensor_ids.len()),
        ));
    }
    let n = grid.cells_per_side();
    let mut points = Vec::new();
    let mut offsets = vec![0i64];
    let mut label_mean = Vec::with_capacity(k * FEATURE_COUNT * n * n);
    let mut label_mask = Vec::with_capacity(k * n * n);
    let mut observed = Vec::with_capacity(k * n * n);
    let mut pose = Vec::with_capacity(k * 7);
    let heights: Vec<f32> = samples.iter().map(|s| s.sensor_height_m).collect();
    for s in samples {
        points.extend(s.points.iter().flatten().copied());
        offsets.push(offsets[offsets.len() - 1] + s.points.len() as i64);
        label_mean.extend_from_slice(&s.label_mean);
        label_mask.extend_from_slice(&s.label_mask);
        observed.extend_from_slice(&s.input_observed);
        let t = s.world_from_sensor.translation.vector;
        let q = s.world_from_sensor.rotation.into_inner().coords; // (i, j, k, w)
        pose.extend_from_slice(&[t.x, t.y, t.z, q.x, q.y, q.z, q.w]);
    }
    let mut buffers = vec![
        (
            "points",
            Dtype::F32,
            vec![offsets[k] as usize, 3],
            bytes_of(&points, f32::to_le_bytes),
        ),
        (
            "point_offsets",
            Dtype::I64,
            vec![k + 1],
            bytes_of(&offsets, i64::to_le_bytes),
        ),
        (
            "label_mean",
            Dtype::F32,
            vec![k, FEATURE_COUNT, n, n],
            bytes_of(&label_mean, f32::to_le_bytes),
        ),
        ("label_mask", Dtype::U8, vec![k, n, n], label_mask),
        ("input_observed", Dtype::U8, vec![k, n, n], observed),
        (
            "pose",
            Dtype::F64,
            vec![k, 7],
            bytes_of(&pose, f64::to_le_bytes),
        ),
        (
            "env_id",
            Dtype::I32,
            vec![k],
            bytes_of(&vec![env_id; k], i32::to_le_bytes),
        ),
        (
            "sensor_height_m",
            Dtype::F32,
            vec![k],
            bytes_of(&heights, f32::to_le_bytes),
        ),
        (
            "sensor_id",
            Dtype::I32,
            vec![k],
            bytes_of(sensor_ids, i32::to_le_bytes),
        ),
    ];
    if let Some(b) = baselines {
        if b.len() != k || b.iter().any(|m| m.len() != FEATURE_COUNT * n * n) {
            return Err(Error::invalid(
                "baselines",
                format!("need {k} maps of {} values", FEATURE_COUNT * n * n),
            ));
        }
        let flat: Vec<f32> = b.iter().flatten().copied().collect();
        buffers.push((
            "baseline_mean",
            Dtype::F32,
            vec![k, FEATURE_COUNT, n, n],
            bytes_of(&flat, f32::to_le_bytes),
        ));
    }
    let bad =
        |e: safetensors::SafeTensorError| Error::invalid("shard", format!("cannot serialise: {e}"));
    let mut views = Vec::new();
    for (name, dtype, shape, data) in &buffers {
        views.push((
            name.to_string(),
            TensorView::new(*dtype, shape.clone(), data).map_err(bad)?,
        ));
    }
    let meta = serde_json::json!({
        "format_version": SHARD_FORMAT_VERSION,
        "grid": grid,
        "features": Feature::ALL.map(Feature::name),
        "frame": "points and labels in the gravity-aligned sensor frame G (x heading, y left, z up, origin at the sensor); label heights relative to the sensor",
        "cell_order": "row-major, row 0 = largest x, col 0 = largest y",
    });
    let info: HashMap<String, String> = [("unrealnet".to_string(), meta.to_string())].into();
    safetensors::serialize(views, Some(info)).map_err(bad)
}

//! Feature maps on disk, as safetensors files that Rust and Python (numpy,
//! PyTorch) read without custom parsing.
//!
//! Tensors: `mean` f32 `[7, N, N]`, `stddev` f32 `[7, N, N]` (probabilistic
//! maps only), `observed` u8 `[N, N]`; layer and cell order as
//! [`FeatureMap`]. Metadata: `grid` (the [`GridSpec`] as JSON) and `features`
//! (comma-separated layer names).

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::grid::GridSpec;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::HashMap;
use std::path::Path;

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Serialises a feature map to safetensors bytes.
pub fn to_bytes(map: &FeatureMap) -> Result<Vec<u8>> {
    let n = map.grid.cells_per_side;
    let mean = f32_bytes(&map.mean);
    let stddev = map.stddev.as_deref().map(f32_bytes);
    let observed: Vec<u8> = map.observed.iter().map(|&o| u8::from(o)).collect();
    let shape = vec![FEATURE_COUNT, n, n];
    let view = |d, s: Vec<usize>, b| {
        TensorView::new(d, s, b)
            .map_err(|e| Error::invalid("map", format!("cannot serialise: {e}")))
    };
    let mut tensors = vec![
        ("mean".to_string(), view(Dtype::F32, shape.clone(), &mean)?),
        (
            "observed".to_string(),
            view(Dtype::U8, vec![n, n], &observed)?,
        ),
    ];
    if let Some(s) = &stddev {
        tensors.push(("stddev".to_string(), view(Dtype::F32, shape, s)?));
    }
    let meta: HashMap<String, String> = [
        (
            "grid".to_string(),
            serde_json::to_string(&map.grid).unwrap_or_default(),
        ),
        (
            "features".to_string(),
            Feature::ALL.map(Feature::name).join(","),
        ),
    ]
    .into();
    safetensors::serialize(tensors, Some(meta))
        .map_err(|e| Error::invalid("map", format!("cannot serialise: {e}")))
}

/// Writes a feature map file.
pub fn save(path: &Path, map: &FeatureMap) -> Result<()> {
    std::fs::write(path, to_bytes(map)?).map_err(|e| Error::io(path, e))
}

/// Reads a feature map file, checking shapes, dtypes and metadata.
pub fn load(path: &Path) -> Result<FeatureMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |place: &str, expected: String| Error::format(path, place.to_string(), expected);
    let (_, meta) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad("header", format!("a safetensors header ({e})")))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    // a grid that parses is a valid one (GridSpec's checks run on the way in)
    let grid: GridSpec = serde_json::from_str(
        meta.get("grid")
            .ok_or_else(|| bad("metadata.grid", "a JSON grid spec".into()))?,
    )
    .map_err(|e| bad("metadata.grid", format!("a valid JSON grid spec ({e})")))?;
    let names = Feature::ALL.map(Feature::name).join(",");
    if meta.get("features") != Some(&names) {
        return Err(bad("metadata.features", format!("`{names}`")));
    }
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad("tensors", format!("valid safetensors data ({e})")))?;
    let n = grid.cells_per_side;
    let read_f32 = |name: &str| -> Result<Option<Vec<f32>>> {
        let Ok(t) = st.tensor(name) else {
            return Ok(None);
        };
        if t.dtype() != Dtype::F32 || t.shape() != [FEATURE_COUNT, n, n] {
            return Err(bad(
                name,
                format!(
                    "F32 of shape [{FEATURE_COUNT}, {n}, {n}], got {:?} {:?}",
                    t.dtype(),
                    t.shape()
                ),
            ));
        }
        Ok(Some(
            t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
        ))
    };
    let mean = read_f32("mean")?.ok_or_else(|| bad("mean", "a `mean` tensor".into()))?;
    let stddev = read_f32("stddev")?;
    let obs = st
        .tensor("observed")
        .map_err(|_| bad("observed", "an `observed` tensor".into()))?;
    if obs.dtype() != Dtype::U8 || obs.shape() != [n, n] {
        return Err(bad("observed", format!("U8 of shape [{n}, {n}]")));
    }
    let map = FeatureMap {
        grid,
        mean,
        stddev,
        observed: obs.data().iter().map(|&b| b != 0).collect(),
    };
    map.validate_values()?;
    Ok(map)
}

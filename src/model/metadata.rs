//! The model's self-description, stored in the ONNX file's `metadata_props`
//! under the key [`METADATA_KEY`] as JSON (written by
//! `training/unrealnet_train/export.py`), and its checks against what the
//! service feeds the model.

use crate::core::feature_map::Feature;
use crate::core::grid::GridSpec;
use crate::core::pillar::{PILLAR_VERSION, PillarSpec};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// `metadata_props` key holding the JSON.
pub const METADATA_KEY: &str = "unrealnet";
/// The only metadata layout this build reads.
pub const METADATA_FORMAT_VERSION: u32 = 1;

/// One predicted feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureInfo {
    /// One of [`Feature::name`].
    pub name: String,
    /// "m" or "rad".
    pub unit: String,
}

/// The grid the model predicts on (in `G`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelGrid {
    /// Cell edge, m.
    pub cell_size_m: f64,
    /// Cells per side.
    pub cells_per_side: usize,
    /// Grid centre in `G`, m.
    pub centre_xy_m: [f64; 2],
}

/// The pillar input the model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelPillar {
    /// [`PILLAR_VERSION`] of the computation.
    pub version: u32,
    /// Lowest kept z, m.
    pub z_min_m: f64,
    /// Highest kept z, m.
    pub z_max_m: f64,
}

/// What the model says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMetadata {
    /// Must be [`METADATA_FORMAT_VERSION`].
    pub format_version: u32,
    /// Short name, e.g. `unrealnet-v1`.
    pub name: String,
    /// Version of the trained weights.
    pub model_version: String,
    /// Predicted features, in output channel order.
    pub features: Vec<FeatureInfo>,
    /// The output grid.
    pub grid: ModelGrid,
    /// The input.
    pub pillar: ModelPillar,
    /// Everything else (inputs, outputs, training, dataset hash), kept as is.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl ModelMetadata {
    /// Parses the JSON of [`METADATA_KEY`]; `source` names the model file.
    pub fn from_json(text: &str, source: &str) -> Result<Self> {
        let meta: ModelMetadata = serde_json::from_str(text).map_err(|e| Error::Format {
            path: source.into(),
            place: format!("metadata_props[{METADATA_KEY}]"),
            expected: format!("the unrealnet model metadata JSON ({e})"),
        })?;
        if meta.format_version != METADATA_FORMAT_VERSION {
            return Err(Error::format(
                source,
                format!("metadata_props[{METADATA_KEY}].format_version"),
                format!("{METADATA_FORMAT_VERSION}, got {}", meta.format_version),
            ));
        }
        Ok(meta)
    }

    /// The model's grid as a [`GridSpec`].
    pub fn grid_spec(&self) -> GridSpec {
        GridSpec {
            cell_size_m: self.grid.cell_size_m,
            cells_per_side: self.grid.cells_per_side,
            centre_xy_m: self.grid.centre_xy_m,
        }
    }

    /// The pillar input this model expects.
    pub fn pillar_spec(&self) -> PillarSpec {
        PillarSpec { grid: self.grid_spec(), z_min_m: self.pillar.z_min_m, z_max_m: self.pillar.z_max_m }
    }

    /// Refuses a model that does not predict the seven features in order, on
    /// `expected` grid, from this build's pillar computation.
    pub fn check(&self, expected: &GridSpec, source: &str) -> Result<()> {
        let mismatch = |field: &str, want: String, got: String| {
            Error::format(source, format!("metadata_props[{METADATA_KEY}].{field}"), format!("{want}, the model has {got}"))
        };
        let names: Vec<&str> = self.features.iter().map(|f| f.name.as_str()).collect();
        let want: Vec<&str> = Feature::ALL.iter().map(|f| f.name()).collect();
        if names != want {
            return Err(mismatch("features", format!("{want:?}"), format!("{names:?}")));
        }
        for (f, info) in Feature::ALL.iter().zip(&self.features) {
            if info.unit != f.unit() {
                return Err(mismatch(&format!("features.{}.unit", f.name()), f.unit().into(), info.unit.clone()));
            }
        }
        let grid = self.grid_spec();
        if grid != *expected {
            return Err(mismatch(
                "grid",
                format!("the service's grid ({} x {} cells of {} m centred at {:?})", expected.cells_per_side, expected.cells_per_side, expected.cell_size_m, expected.centre_xy_m),
                format!("{} x {} cells of {} m centred at {:?}", grid.cells_per_side, grid.cells_per_side, grid.cell_size_m, grid.centre_xy_m),
            ));
        }
        if self.pillar.version != PILLAR_VERSION {
            return Err(mismatch("pillar.version", PILLAR_VERSION.to_string(), self.pillar.version.to_string()));
        }
        self.pillar_spec().validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ModelMetadata {
        let features = Feature::ALL.map(|f| FeatureInfo { name: f.name().into(), unit: f.unit().into() }).to_vec();
        ModelMetadata {
            format_version: 1,
            name: "t".into(),
            model_version: "0".into(),
            features,
            grid: ModelGrid { cell_size_m: 0.05, cells_per_side: 140, centre_xy_m: [0.0, 0.0] },
            pillar: ModelPillar { version: PILLAR_VERSION, z_min_m: -4.0, z_max_m: 4.0 },
            extra: Default::default(),
        }
    }

    #[test]
    fn grid_mismatch_is_refused_naming_both_grids() {
        let m = sample();
        assert!(m.check(&GridSpec::default(), "m.onnx").is_ok());
        let other = GridSpec { cells_per_side: 100, ..GridSpec::default() };
        let e = m.check(&other, "m.onnx").unwrap_err().to_string();
        assert!(e.contains("grid") && e.contains("100 x 100") && e.contains("140 x 140"), "{e}");
    }

    #[test]
    fn feature_order_and_pillar_version_are_checked() {
        let mut m = sample();
        m.features.swap(0, 1);
        assert!(m.check(&GridSpec::default(), "m").unwrap_err().to_string().contains("features"));
        let mut m = sample();
        m.pillar.version = 99;
        assert!(m.check(&GridSpec::default(), "m").unwrap_err().to_string().contains("pillar.version"));
    }
}

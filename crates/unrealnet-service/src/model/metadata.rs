//! The model's self-description, stored in the ONNX file's `metadata_props`
//! under the key [`METADATA_KEY`] as JSON (written by
//! `training/unrealnet_train/export.py`), and its checks against what the
//! service feeds the model.

use crate::core::feature_map::Feature;
use crate::core::grid::GridSpec;
use crate::core::pillar::{PILLAR_VERSION, PillarSpec};
use crate::core::trav_calibration::TravCalibration;
use crate::core::traversability::Dependence;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

pub use super::names::METADATA_KEY;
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
    /// The output grid, in `G` (checked as it is parsed: a positive cell
    /// size, 1 to 8192 cells per side, a finite centre).
    pub grid: GridSpec,
    /// The input.
    pub pillar: ModelPillar,
    /// Post-hoc stddev calibration (model 2.0 on): feature name -> factor
    /// applied to the graph's stddev output, fitted on the validation split
    /// by `python -m unrealnet_train.calibrate`. `None` (older models, or
    /// JSON null): factor 1.
    #[serde(default)]
    pub sigma_scale: Option<std::collections::BTreeMap<String, f64>>,
    /// Where the service cuts the graph (the PointNet runs in Rust, the
    /// rest in ONNX Runtime); required by this build, see
    /// [`crate::model::split`].
    #[serde(default)]
    pub split: Option<crate::model::split::SplitMeta>,
    /// A monotone calibration of the probabilistic traversability (an
    /// isotonic fit on a calibration split, `python -m
    /// unrealnet_train.trav_calibrate`); applied only when the config says
    /// so (`model.trav_calibration`). `None`: none.
    #[serde(default)]
    pub trav_calibration: Option<TravCalibrationMeta>,
    /// Everything else (inputs, outputs, training, dataset hash), kept as is.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The metadata's `trav_calibration`, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TravCalibrationMeta {
    /// Knots of `p`.
    pub x: Vec<f64>,
    /// Calibrated values at the knots.
    pub y: Vec<f64>,
    /// `isotonic`.
    pub method: String,
    /// What it was fitted on.
    pub fitted_on: String,
    /// Cells it was fitted on.
    pub cells: u64,
    /// How the features' probabilities combine before the map
    /// (`independent`, the paper's product, or `comonotone`, their
    /// minimum); absent: `independent`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dependence: Option<String>,
    /// The fit was asked never to raise a probability; then `y <= x` at
    /// every knot is checked. Absent: false.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lowers_only: Option<bool>,
}

impl ModelMetadata {
    /// The traversability calibration, validated ([`ModelMetadata::check`]
    /// refuses a model whose calibration does not hold).
    pub fn trav_calibration(&self) -> Result<Option<TravCalibration>> {
        let Some(c) = &self.trav_calibration else {
            return Ok(None);
        };
        let field = "trav_calibration";
        if c.method != "isotonic" {
            return Err(Error::invalid(
                format!("{field}.method"),
                format!("must be isotonic, got `{}`", c.method),
            ));
        }
        if c.fitted_on.trim().is_empty() || c.cells == 0 {
            return Err(Error::invalid(
                field,
                "fitted_on must name the data and cells be at least 1",
            ));
        }
        let dependence = match c.dependence.as_deref() {
            None => Dependence::Independent,
            Some(name) => Dependence::from_name(name).ok_or_else(|| {
                Error::invalid(
                    format!("{field}.dependence"),
                    format!("must be `independent` or `comonotone`, got `{name}`"),
                )
            })?,
        };
        let cal =
            TravCalibration::new(c.x.clone(), c.y.clone(), field)?.with_dependence(dependence);
        if c.lowers_only == Some(true) && !cal.lowers_only() {
            return Err(Error::invalid(
                format!("{field}.y"),
                "says lowers_only but a knot's y is above its x",
            ));
        }
        Ok(Some(cal))
    }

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
    /// The stddev factor per feature, in [`Feature::ALL`] order (all 1
    /// without a calibration). [`ModelMetadata::check`] has validated them.
    pub fn sigma_factors(&self) -> [f32; crate::core::feature_map::FEATURE_COUNT] {
        Feature::ALL.map(|f| {
            self.sigma_scale
                .as_ref()
                .and_then(|m| m.get(f.name()))
                .map_or(1.0, |&s| s as f32)
        })
    }

    pub fn grid_spec(&self) -> GridSpec {
        self.grid
    }

    /// The pillar input this model expects.
    pub fn pillar_spec(&self) -> PillarSpec {
        PillarSpec {
            grid: self.grid_spec(),
            z_min_m: self.pillar.z_min_m,
            z_max_m: self.pillar.z_max_m,
        }
    }

    /// Refuses a model that does not predict the seven features in order, on
    /// `expected` grid, from this build's pillar computation.
    pub fn check(&self, expected: &GridSpec, source: &str) -> Result<()> {
        let mismatch = |field: &str, want: String, got: String| {
            Error::format(
                source,
                format!("metadata_props[{METADATA_KEY}].{field}"),
                format!("{want}, the model has {got}"),
            )
        };
        let names: Vec<&str> = self.features.iter().map(|f| f.name.as_str()).collect();
        let want: Vec<&str> = Feature::ALL.iter().map(|f| f.name()).collect();
        if names != want {
            return Err(mismatch(
                "features",
                format!("{want:?}"),
                format!("{names:?}"),
            ));
        }
        for (f, info) in Feature::ALL.iter().zip(&self.features) {
            if info.unit != f.unit() {
                return Err(mismatch(
                    &format!("features.{}.unit", f.name()),
                    f.unit().into(),
                    info.unit.clone(),
                ));
            }
        }
        let grid = self.grid_spec();
        if grid != *expected {
            return Err(mismatch(
                "grid",
                format!(
                    "the service's grid ({} x {} cells of {} m centred at {:?})",
                    expected.cells_per_side(),
                    expected.cells_per_side(),
                    expected.cell_size_m(),
                    expected.centre_xy_m()
                ),
                format!(
                    "{} x {} cells of {} m centred at {:?}",
                    grid.cells_per_side(),
                    grid.cells_per_side(),
                    grid.cell_size_m(),
                    grid.centre_xy_m()
                ),
            ));
        }
        if let Some(scales) = &self.sigma_scale {
            for f in Feature::ALL {
                match scales.get(f.name()) {
                    Some(s) if s.is_finite() && (0.01..=100.0).contains(s) => {}
                    Some(s) => {
                        return Err(mismatch(
                            &format!("sigma_scale.{}", f.name()),
                            "a factor in [0.01, 100]".into(),
                            s.to_string(),
                        ));
                    }
                    None => {
                        return Err(mismatch(
                            "sigma_scale",
                            format!("a factor for `{}`", f.name()),
                            format!("{:?}", scales.keys().collect::<Vec<_>>()),
                        ));
                    }
                }
            }
            if let Some(k) = scales
                .keys()
                .find(|k| Feature::ALL.iter().all(|f| f.name() != k.as_str()))
            {
                return Err(mismatch(
                    "sigma_scale",
                    "only the seven features".into(),
                    format!("an unknown key `{k}`"),
                ));
            }
        }
        self.trav_calibration().map_err(|e| {
            Error::format(
                source,
                format!("metadata_props[{METADATA_KEY}].trav_calibration"),
                e.to_string(),
            )
        })?;
        if self.pillar.version != PILLAR_VERSION {
            return Err(mismatch(
                "pillar.version",
                PILLAR_VERSION.to_string(),
                self.pillar.version.to_string(),
            ));
        }
        self.pillar_spec().validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> ModelMetadata {
        let features = Feature::ALL
            .map(|f| FeatureInfo {
                name: f.name().into(),
                unit: f.unit().into(),
            })
            .to_vec();
        ModelMetadata {
            format_version: 1,
            name: "t".into(),
            model_version: "0".into(),
            features,
            grid: GridSpec::default(),
            pillar: ModelPillar {
                version: PILLAR_VERSION,
                z_min_m: -4.0,
                z_max_m: 4.0,
            },
            sigma_scale: None,
            split: None,
            trav_calibration: None,
            extra: Default::default(),
        }
    }

    #[test]
    fn grid_mismatch_is_refused_naming_both_grids() {
        let m = sample();
        assert!(m.check(&GridSpec::default(), "m.onnx").is_ok());
        let other = GridSpec::from_parts(0.05, 100, [0.0, 0.0]).unwrap();
        let e = m.check(&other, "m.onnx").unwrap_err().to_string();
        assert!(
            e.contains("grid") && e.contains("100 x 100") && e.contains("140 x 140"),
            "{e}"
        );
    }

    #[test]
    fn sigma_scale_is_validated_and_defaults_to_one() {
        let mut m = sample();
        assert_eq!(m.sigma_factors(), [1.0; 7]);
        let mut scales: std::collections::BTreeMap<String, f64> = Feature::ALL
            .iter()
            .map(|f| (f.name().to_string(), 1.5))
            .collect();
        scales.insert("slope".into(), 2.0);
        m.sigma_scale = Some(scales.clone());
        assert!(m.check(&GridSpec::default(), "m").is_ok());
        assert_eq!(m.sigma_factors()[Feature::Slope.index()], 2.0);
        scales.insert("slope".into(), f64::NAN);
        m.sigma_scale = Some(scales.clone());
        let e = m.check(&GridSpec::default(), "m").unwrap_err().to_string();
        assert!(e.contains("sigma_scale.slope"), "{e}");
        scales.remove("slope");
        m.sigma_scale = Some(scales);
        let e = m.check(&GridSpec::default(), "m").unwrap_err().to_string();
        assert!(e.contains("sigma_scale") && e.contains("slope"), "{e}");
    }

    #[test]
    fn trav_calibration_dependence_and_lowers_only_are_checked() {
        let mut m = sample();
        let meta = |dependence: Option<&str>, lowers_only, y: Vec<f64>| TravCalibrationMeta {
            x: vec![0.0, 0.5, 1.0],
            y,
            method: "isotonic".into(),
            fitted_on: "calib".into(),
            cells: 10,
            dependence: dependence.map(str::to_string),
            lowers_only,
        };
        m.trav_calibration = Some(meta(None, None, vec![0.1, 0.6, 0.9]));
        let c = m.trav_calibration().unwrap().unwrap();
        assert_eq!(c.dependence(), Dependence::Independent);
        assert!(!c.lowers_only());
        m.trav_calibration = Some(meta(Some("comonotone"), Some(true), vec![0.0, 0.4, 0.98]));
        let c = m.trav_calibration().unwrap().unwrap();
        assert_eq!(c.dependence(), Dependence::Comonotone);
        assert!(c.lowers_only());
        m.trav_calibration = Some(meta(Some("gaussian"), None, vec![0.0, 0.4, 0.98]));
        let e = m.trav_calibration().unwrap_err().to_string();
        assert!(
            e.contains("trav_calibration.dependence") && e.contains("gaussian"),
            "{e}"
        );
        m.trav_calibration = Some(meta(Some("comonotone"), Some(true), vec![0.0, 0.6, 0.98]));
        let e = m.trav_calibration().unwrap_err().to_string();
        assert!(
            e.contains("trav_calibration.y") && e.contains("lowers_only"),
            "{e}"
        );
    }

    #[test]
    fn feature_order_and_pillar_version_are_checked() {
        let mut m = sample();
        m.features.swap(0, 1);
        assert!(
            m.check(&GridSpec::default(), "m")
                .unwrap_err()
                .to_string()
                .contains("features")
        );
        let mut m = sample();
        m.pillar.version = 99;
        assert!(
            m.check(&GridSpec::default(), "m")
                .unwrap_err()
                .to_string()
                .contains("pillar.version")
        );
    }
}

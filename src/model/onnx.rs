//! One loaded model: pillarise a cloud in `G`, run the network, return the
//! per-cell Gaussian (mean, stddev) of every feature.

use crate::core::feature_map::{FEATURE_COUNT, FeatureMap};
use crate::core::grid::GridSpec;
use crate::core::pillar::{PILLAR_FEATURES, PillarSpec, PillarWork, Pillars};
use crate::error::{Error, Result};
use crate::model::metadata::{METADATA_KEY, ModelMetadata};
use crate::model::runtime;
use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Input and output names of the exported graph.
pub const INPUT_POINTS: &str = "points";
/// Cell index per point, int64.
pub const INPUT_CELL_INDEX: &str = "cell_index";
/// `[1, 7, N, N]` means.
pub const OUTPUT_MEAN: &str = "mean";
/// `[1, 7, N, N]` standard deviations.
pub const OUTPUT_STDDEV: &str = "stddev";

/// A prediction for one cloud. The stddevs carry the model's calibration
/// (metadata `sigma_scale`).
#[derive(Debug, Clone)]
pub struct Prediction {
    /// Means and stddevs on the model's grid in `G`; `observed` marks cells
    /// holding an input point.
    pub map: FeatureMap,
    /// Points fed to the network.
    pub points_used: usize,
    /// Points outside the grid.
    pub points_outside_grid: usize,
    /// Points outside the pillar height range.
    pub points_outside_height_range: usize,
    /// Pillarisation time, ms.
    pub preprocess_ms: f64,
    /// Network time, ms.
    pub inference_ms: f64,
}

/// Multiplies each feature's stddev layer (`cells` values each, feature
/// order) by its factor: the model's post-hoc calibration (metadata
/// `sigma_scale`).
fn apply_sigma_scale(stddev: &mut [f32], factors: &[f32; FEATURE_COUNT], cells: usize) {
    for (layer, &factor) in stddev.chunks_exact_mut(cells).zip(factors) {
        if factor != 1.0 {
            layer.iter_mut().for_each(|s| *s *= factor);
        }
    }
}

/// A loaded ONNX model. Inference is serialised through one session (the
/// session itself uses `intra_threads` cores).
pub struct Model {
    session: Mutex<Session>,
    work: Mutex<PillarWork>,
    metadata: ModelMetadata,
    spec: PillarSpec,
    path: PathBuf,
    sha256: String,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("name", &self.metadata.name)
            .finish()
    }
}

fn ort_err(stage: &'static str) -> impl Fn(ort::Error) -> Error {
    move |e| Error::internal(stage, e)
}

impl Model {
    /// Loads `path`, checks its metadata against `grid` and its graph's
    /// inputs and outputs; `intra_threads` cores per inference.
    pub fn load(path: &Path, grid: &GridSpec, intra_threads: usize) -> Result<Self> {
        let source = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let env = runtime::environment()?;
        let bad_model = |e: ort::Error| {
            Error::format(
                path,
                "the ONNX graph",
                format!("a model ONNX Runtime can load ({e})"),
            )
        };
        let builder_err =
            |e: ort::Error<ort::session::builder::SessionBuilder>| Error::internal("model.load", e);
        let session = Session::builder(env)
            .map_err(|e| Error::internal("model.load", e))?
            .with_intra_threads(intra_threads.max(1))
            .map_err(builder_err)?
            .with_inter_threads(1)
            .map_err(builder_err)?
            .commit_from_memory(&bytes)
            .map_err(bad_model)?;
        let meta_json = session
            .metadata()
            .map_err(bad_model)?
            .custom(METADATA_KEY)
            .ok_or_else(|| {
                Error::format(
                    path,
                    format!("metadata_props[{METADATA_KEY}]"),
                    "the unrealnet model metadata (export with unrealnet_train.export)",
                )
            })?;
        let metadata = ModelMetadata::from_json(&meta_json, &source)?;
        metadata.check(grid, &source)?;
        let names = |outlets: &[ort::value::Outlet]| {
            outlets
                .iter()
                .map(|o| o.name().to_string())
                .collect::<Vec<_>>()
        };
        let (inputs, outputs) = (names(session.inputs()), names(session.outputs()));
        for want in [INPUT_POINTS, INPUT_CELL_INDEX] {
            if !inputs.iter().any(|n| n == want) {
                return Err(Error::format(
                    path,
                    "graph inputs",
                    format!("an input `{want}`, the graph has {inputs:?}"),
                ));
            }
        }
        for want in [OUTPUT_MEAN, OUTPUT_STDDEV] {
            if !outputs.iter().any(|n| n == want) {
                return Err(Error::format(
                    path,
                    "graph outputs",
                    format!("an output `{want}`, the graph has {outputs:?}"),
                ));
            }
        }
        let sha256 = crate::util::sha256_hex(&bytes);
        let spec = metadata.pillar_spec();
        // one warm-up run, so the first request does not pay for allocation
        let model = Model {
            session: Mutex::new(session),
            work: Mutex::new(PillarWork::default()),
            metadata,
            spec,
            path: path.to_path_buf(),
            sha256,
        };
        model.run(&Pillars {
            features: vec![[0.0; PILLAR_FEATURES]],
            cell_index: vec![0],
            ..Pillars::default()
        })?;
        Ok(model)
    }

    /// The model's metadata.
    pub fn metadata(&self) -> &ModelMetadata {
        &self.metadata
    }

    /// The pillar input (and grid) of this model.
    pub fn pillar_spec(&self) -> &PillarSpec {
        &self.spec
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// SHA-256 of the model file, hex.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// Predicts the features of `points_g` (gravity-aligned sensor frame G,
    /// m; the caller has checked they are finite).
    pub fn predict(&self, points_g: &[[f32; 3]]) -> Result<Prediction> {
        let t = Instant::now();
        let pillars = {
            let mut work = self
                .work
                .lock()
                .map_err(|_| Error::internal("preprocess", "pillar buffers poisoned"))?;
            self.spec.pillarize(points_g, &mut work)
        };
        let preprocess_ms = t.elapsed().as_secs_f64() * 1e3;
        if pillars.cell_index.is_empty() {
            return Err(Error::invalid(
                "cloud",
                format!(
                    "no point lies on the model's {:.2} m grid within z [{}, {}] m of the sensor ({} outside the grid, {} outside the height range)",
                    self.spec.grid.extent_m(),
                    self.spec.z_min_m,
                    self.spec.z_max_m,
                    pillars.outside_grid,
                    pillars.outside_height_range
                ),
            ));
        }
        let t = Instant::now();
        let (mean, mut stddev) = self.run(&pillars)?;
        apply_sigma_scale(
            &mut stddev,
            &self.metadata.sigma_factors(),
            self.spec.grid.cell_count(),
        );
        let inference_ms = t.elapsed().as_secs_f64() * 1e3;
        let grid = self.spec.grid;
        let mut observed = vec![false; grid.cell_count()];
        for &i in &pillars.cell_index {
            observed[i as usize] = true;
        }
        Ok(Prediction {
            map: FeatureMap {
                grid,
                mean,
                stddev: Some(stddev),
                observed,
            },
            points_used: pillars.cell_index.len(),
            points_outside_grid: pillars.outside_grid,
            points_outside_height_range: pillars.outside_height_range,
            preprocess_ms,
            inference_ms,
        })
    }

    /// Runs the graph on pillarised input; returns (mean, stddev) `[7][N][N]`.
    fn run(&self, pillars: &Pillars) -> Result<(Vec<f32>, Vec<f32>)> {
        let n = pillars.cell_index.len();
        let flat: &[f32] = pillars.features.as_flattened();
        let points = TensorRef::from_array_view(([n, PILLAR_FEATURES], flat))
            .map_err(ort_err("inference.input"))?;
        let cells = TensorRef::from_array_view(([n], pillars.cell_index.as_slice()))
            .map_err(ort_err("inference.input"))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| Error::internal("inference", "session poisoned"))?;
        let outputs = session
            .run(ort::inputs![INPUT_POINTS => points, INPUT_CELL_INDEX => cells])
            .map_err(ort_err("inference"))?;
        let want = FEATURE_COUNT * self.spec.grid.cell_count();
        let take = |name: &str| -> Result<Vec<f32>> {
            let (_, data) = outputs[name]
                .try_extract_tensor::<f32>()
                .map_err(ort_err("inference.output"))?;
            if data.len() != want {
                return Err(Error::internal(
                    "inference.output",
                    format!("`{name}` has {} values, expected {want}", data.len()),
                ));
            }
            Ok(data.to_vec())
        };
        Ok((take(OUTPUT_MEAN)?, take(OUTPUT_STDDEV)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_scale_multiplies_each_feature_layer_by_its_factor() {
        let cells = 3;
        let mut sd: Vec<f32> = (0..FEATURE_COUNT * cells).map(|i| 1.0 + i as f32).collect();
        let before = sd.clone();
        let mut factors = [1.0f32; FEATURE_COUNT];
        factors[2] = 2.0;
        factors[6] = 0.5;
        apply_sigma_scale(&mut sd, &factors, cells);
        for (i, (a, b)) in sd.iter().zip(&before).enumerate() {
            assert_eq!(*a, b * factors[i / cells], "value {i}");
        }
    }
}

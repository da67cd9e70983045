//! One loaded model: pillarise a cloud in `G`, run the PointNet and the
//! cell max-pool in Rust, the rest of the network in ONNX Runtime, and
//! return the per-cell Gaussian (mean, stddev) of every feature.
//!
//! The model file holds the whole exported graph. [`Model::load`] cuts it at
//! the pooled grid (metadata `split`, [`crate::model::split`]); the whole
//! graph stays loadable as a [`ReferenceGraph`], which the parity tests and
//! `unrealnet bench --reference` run against the cut path.

use crate::core::feature_map::{FEATURE_COUNT, FeatureMap};
use crate::core::grid::GridSpec;
use crate::core::pillar::{PILLAR_FEATURES, PillarSpec, PillarWork, PointCounts};
use crate::core::pointnet::{POINTNET_CHANNELS, PointNet};
use crate::error::{Error, Result};
use crate::model::metadata::ModelMetadata;
use crate::model::names::METADATA_KEY;
use crate::model::{runtime, split};
use crate::util::ms_since;
use ort::memory::Allocator;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{IoBinding, Session};
use ort::value::{Tensor, TensorRef};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

pub use super::names::{INPUT_CELL_INDEX, INPUT_POINTS, OUTPUT_MEAN, OUTPUT_STDDEV};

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
    /// Time before ONNX Runtime, ms: keeping the points on the grid plus
    /// [`Prediction::pointnet_ms`].
    pub preprocess_ms: f64,
    /// The pass that adds the kept points to their cells and pools the
    /// PointNet into the grid (in Rust, [`PillarSpec::pool_classified`]),
    /// ms; part of `preprocess_ms`.
    pub pointnet_ms: f64,
    /// Time waiting for a free ONNX Runtime session (other scans held them
    /// all), ms; not part of `inference_ms`.
    pub session_wait_ms: f64,
    /// ONNX Runtime time (the graph from the pooled grid to the heads) and
    /// the stddev calibration, ms.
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

/// How ONNX Runtime runs the network (config `[model]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrtSettings {
    /// Threads of one inference (ONNX Runtime's intra-op pool), >= 1.
    pub intra_threads: usize,
    /// Whether idle intra-op threads spin waiting for work (lower latency
    /// for back-to-back runs, a busy core in between).
    pub spinning: bool,
    /// Sessions that run scans side by side (1..=[`MAX_SESSIONS`]); each
    /// holds its own bound buffers and thread pool. With several robots,
    /// two sessions of one thread each keep two cores busier than one of
    /// two threads (docs/benchmarks.md).
    pub sessions: usize,
}

/// Most ONNX Runtime sessions one model holds.
pub const MAX_SESSIONS: usize = 16;

impl OrtSettings {
    /// `intra_threads` threads, no spinning (the service's default: the
    /// cores are shared with fusion and the front-ends).
    pub fn threads(intra_threads: usize) -> Self {
        Self {
            intra_threads,
            spinning: false,
            sessions: 1,
        }
    }

    /// Refuses 0 threads and a session count outside 1..=[`MAX_SESSIONS`],
    /// naming the config field (`model.intra_threads`, `model.sessions`).
    pub fn validate(&self) -> Result<()> {
        if self.intra_threads == 0 {
            return Err(Error::invalid("model.intra_threads", "must be at least 1"));
        }
        if !(1..=MAX_SESSIONS).contains(&self.sessions) {
            return Err(Error::invalid(
                "model.sessions",
                format!("must be in 1..={MAX_SESSIONS}, got {}", self.sessions),
            ));
        }
        Ok(())
    }
}

fn ort_err(stage: &'static str) -> impl Fn(ort::Error) -> Error {
    move |e| Error::internal(stage, e)
}

/// A session on the ONNX file `bytes` (`path` names it in errors).
fn build_session(bytes: &[u8], path: &Path, ort: &OrtSettings) -> Result<Session> {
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
    Session::builder(env)
        .map_err(|e| Error::internal("model.load", e))?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(builder_err)?
        .with_intra_threads(ort.intra_threads)
        .map_err(builder_err)?
        .with_inter_threads(1)
        .map_err(builder_err)?
        .with_intra_op_spinning(ort.spinning)
        .map_err(builder_err)?
        .with_inter_op_spinning(false)
        .map_err(builder_err)?
        .commit_from_memory(bytes)
        .map_err(bad_model)
}

/// The metadata of the model file `bytes` (read from `path`), checked
/// against `grid`.
fn parse_model(bytes: &[u8], path: &Path, grid: &GridSpec) -> Result<ModelMetadata> {
    let source = path.display().to_string();
    let entries = crate::model::onnx_file::metadata(bytes)
        .map_err(|e| Error::format(path, "the ONNX file", e))?;
    let meta_json = entries
        .into_iter()
        .find_map(|(k, v)| (k == METADATA_KEY).then_some(v))
        .ok_or_else(|| {
            Error::format(
                path,
                format!("metadata_props[{METADATA_KEY}]"),
                "the unrealnet model metadata (export with unrealnet_train.export)",
            )
        })?;
    let metadata = ModelMetadata::from_json(&meta_json, &source)?;
    metadata.check(grid, &source)?;
    Ok(metadata)
}

/// Refuses a session without the named inputs and outputs.
fn check_io(session: &Session, path: &Path, inputs: &[&str]) -> Result<()> {
    let names = |outlets: &[ort::value::Outlet]| {
        outlets
            .iter()
            .map(|o| o.name().to_string())
            .collect::<Vec<_>>()
    };
    let (have_in, have_out) = (names(session.inputs()), names(session.outputs()));
    let missing = |have: &[String], want: &str, what: &str| {
        (!have.iter().any(|n| n == want)).then(|| {
            Error::format(
                path,
                format!("graph {what}s"),
                format!("an {what} `{want}`, the graph has {have:?}"),
            )
        })
    };
    for want in inputs {
        if let Some(e) = missing(&have_in, want, "input") {
            return Err(e);
        }
    }
    for want in [OUTPUT_MEAN, OUTPUT_STDDEV] {
        if let Some(e) = missing(&have_out, want, "output") {
            return Err(e);
        }
    }
    Ok(())
}

/// Copies the `mean` and `stddev` outputs out of a run, checking their size.
fn take_outputs(
    outputs: &ort::session::SessionOutputs<'_>,
    want: usize,
) -> Result<(Vec<f32>, Vec<f32>)> {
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

/// The session of the cut graph with its input and outputs bound to
/// tensors allocated once: a run writes the pooled grid into `grid` and
/// ONNX Runtime writes `mean` and `stddev` into the bound outputs, so no
/// `[1, 7, N, N]` output is allocated per call.
struct Runner {
    session: Session,
    binding: IoBinding,
    /// `[cells, 32]`, bound to the graph's grid input.
    grid: Tensor<f32>,
    /// The cells of `grid` the last scan wrote (all others are 0).
    dirty: Vec<u32>,
}

impl Runner {
    fn new(session: Session, grid_input: &str, grid_spec: &GridSpec) -> Result<Self> {
        let (side, cells) = (grid_spec.cells_per_side(), grid_spec.cell_count());
        let alloc = Allocator::default();
        let tensor =
            |shape: Vec<usize>| Tensor::<f32>::new(&alloc, shape).map_err(ort_err("model.load"));
        let mut grid = tensor(vec![cells, POINTNET_CHANNELS])?;
        grid.extract_tensor_mut().1.fill(0.0);
        let mut binding = session.create_binding().map_err(ort_err("model.load"))?;
        binding
            .bind_input(grid_input, &grid)
            .map_err(ort_err("model.load"))?;
        for name in [OUTPUT_MEAN, OUTPUT_STDDEV] {
            let out = tensor(vec![1, FEATURE_COUNT, side, side])?;
            binding
                .bind_output(name, out)
                .map_err(ort_err("model.load"))?;
        }
        Ok(Self {
            session,
            binding,
            grid,
            dirty: Vec::new(),
        })
    }
}

/// A loaded model: the PointNet in Rust, the rest of the network in
/// `sessions` ONNX Runtime sessions of `intra_threads` cores each. A scan
/// pillarises on its own, then takes a free session (or waits for one) and
/// runs the PointNet into that session's bound grid and the network.
pub struct Model {
    /// The sessions; a scan takes a free one, or waits for one.
    runners: Vec<Mutex<Runner>>,
    /// Where the next scan starts looking for a free session.
    next_runner: AtomicUsize,
    /// Free pillarisation buffers; a scan takes one (or makes one) and
    /// gives it back.
    work: Mutex<Vec<PillarWork>>,
    /// Threads of a scan's pillarisation and PointNet pool: the session's
    /// `intra_threads`, the cores one inference is given.
    pool_threads: usize,
    pointnet: PointNet,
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

impl Model {
    /// Loads `path` with `intra_threads` ONNX Runtime threads per inference
    /// (no spinning); see [`Model::load_with`].
    pub fn load(path: &Path, grid: &GridSpec, intra_threads: usize) -> Result<Self> {
        Self::load_with(path, grid, &OrtSettings::threads(intra_threads))
    }

    /// Loads `path`, checks its metadata against `grid`, cuts the graph at
    /// the pooled grid (metadata `split`) and checks the cut graph's inputs
    /// and outputs.
    pub fn load_with(path: &Path, grid: &GridSpec, ort: &OrtSettings) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(bytes, path, grid, ort)
    }

    /// [`Model::load_with`] for a model file already read (`bytes`, from
    /// `path`): the service reads it once, checks its pinned hash, and
    /// parses those very bytes.
    pub fn from_bytes(
        bytes: Vec<u8>,
        path: &Path,
        grid: &GridSpec,
        ort: &OrtSettings,
    ) -> Result<Self> {
        ort.validate()?;
        let metadata = parse_model(&bytes, path, grid)?;
        let spec = metadata.pillar_spec();
        let cells = spec.grid.cell_count();
        let cut = split::split(
            &bytes,
            metadata.split.as_ref(),
            cells,
            &path.display().to_string(),
        )?;
        let mut runners = Vec::with_capacity(ort.sessions);
        for _ in 0..ort.sessions {
            let session = build_session(&cut.unet_model, path, ort)?;
            check_io(&session, path, &[cut.grid_input.as_str()])?;
            runners.push(Mutex::new(Runner::new(
                session,
                &cut.grid_input,
                &spec.grid,
            )?));
        }
        let model = Model {
            runners,
            next_runner: AtomicUsize::new(0),
            work: Mutex::new(Vec::new()),
            pool_threads: ort.intra_threads,
            pointnet: cut.pointnet,
            metadata,
            spec,
            path: path.to_path_buf(),
            sha256: crate::util::sha256_hex(&bytes),
        };
        // one warm-up run per session, so no request pays for allocation
        for _ in 0..model.runners.len() {
            model.predict(&[[0.5, 0.5, -1.0]])?;
        }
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

    /// A free session, or (when all are busy) the next one in turn once it
    /// is free.
    fn free_runner(&self) -> Result<std::sync::MutexGuard<'_, Runner>> {
        let n = self.runners.len();
        let start = self.next_runner.fetch_add(1, Ordering::Relaxed) % n;
        for i in 0..n {
            if let Ok(guard) = self.runners[(start + i) % n].try_lock() {
                return Ok(guard);
            }
        }
        self.runners[start]
            .lock()
            .map_err(|_| Error::internal("inference", "session poisoned"))
    }

    fn take_work(&self) -> PillarWork {
        self.work
            .lock()
            .map(|mut free| free.pop().unwrap_or_default())
            .unwrap_or_default()
    }

    fn give_back(&self, work: PillarWork) {
        if let Ok(mut free) = self.work.lock() {
            free.push(work);
        }
    }

    /// Predicts the features of `points_g` (gravity-aligned sensor frame G,
    /// m; the caller has checked they are finite).
    pub fn predict(&self, points_g: &[[f32; 3]]) -> Result<Prediction> {
        let mut work = self.take_work();
        let result = self.predict_in(points_g, &mut work);
        self.give_back(work);
        result
    }

    fn predict_in(&self, points_g: &[[f32; 3]], work: &mut PillarWork) -> Result<Prediction> {
        let t = Instant::now();
        // the points kept, before a session is taken: the pooled pass
        // writes into the session's input
        let counts = self.spec.classify_on(points_g, work, self.pool_threads);
        if counts.kept == 0 {
            return Err(no_point_on_grid(&self.spec, &counts));
        }
        let classify_ms = ms_since(t);
        let cells = self.spec.grid.cell_count();
        let waited = Instant::now();
        let mut runner = self.free_runner()?;
        let session_wait_ms = ms_since(waited);
        let t_pointnet = Instant::now();
        let Runner {
            session,
            binding,
            grid,
            dirty,
        } = &mut *runner;
        let scan =
            self.spec
                .pool_classified(work, &self.pointnet, grid.extract_tensor_mut().1, dirty)?;
        let pointnet_ms = ms_since(t_pointnet);
        let t_run = Instant::now();
        let outputs = session.run_binding(binding).map_err(ort_err("inference"))?;
        let (mean, mut stddev) = take_outputs(&outputs, FEATURE_COUNT * cells)?;
        drop(outputs);
        drop(runner);
        apply_sigma_scale(&mut stddev, &self.metadata.sigma_factors(), cells);
        let inference_ms = ms_since(t_run);
        Ok(Prediction {
            map: FeatureMap::new(
                self.spec.grid,
                mean,
                Some(stddev),
                observed_cells(&scan.occupied_cells, cells),
            )?,
            points_used: scan.counts.kept,
            points_outside_grid: scan.counts.outside_grid,
            points_outside_height_range: scan.counts.outside_height_range,
            preprocess_ms: classify_ms + pointnet_ms,
            pointnet_ms,
            session_wait_ms,
            inference_ms,
        })
    }
}

fn observed_cells(occupied_cells: &[u32], cells: usize) -> Vec<bool> {
    let mut observed = vec![false; cells];
    for &i in occupied_cells {
        observed[i as usize] = true;
    }
    observed
}

fn no_point_on_grid(spec: &PillarSpec, counts: &PointCounts) -> Error {
    Error::invalid(
        "cloud",
        format!(
            "no point lies on the model's {:.2} m grid within z [{}, {}] m of the sensor ({} outside the grid, {} outside the height range)",
            spec.grid.extent_m(),
            spec.z_min_m,
            spec.z_max_m,
            counts.outside_grid,
            counts.outside_height_range
        ),
    )
}

/// The whole exported graph (`points`, `cell_index` -> `mean`, `stddev`),
/// uncut: the reference the cut [`Model`] is checked against, and what
/// `unrealnet bench --reference` times.
pub struct ReferenceGraph {
    session: Mutex<Session>,
    metadata: ModelMetadata,
    spec: PillarSpec,
}

impl ReferenceGraph {
    /// Loads the whole graph of the model file `path`.
    pub fn load(path: &Path, grid: &GridSpec, ort: &OrtSettings) -> Result<Self> {
        ort.validate()?;
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let metadata = parse_model(&bytes, path, grid)?;
        let session = build_session(&bytes, path, ort)?;
        check_io(&session, path, &[INPUT_POINTS, INPUT_CELL_INDEX])?;
        let spec = metadata.pillar_spec();
        Ok(Self {
            session: Mutex::new(session),
            metadata,
            spec,
        })
    }

    /// Means and stddevs `[7][N][N]` of `points_g` (stddev calibrated as
    /// [`Model::predict`] does), and the ONNX Runtime time in ms.
    pub fn predict(&self, points_g: &[[f32; 3]]) -> Result<(Vec<f32>, Vec<f32>, f64)> {
        let pillars = self.spec.pillarize(points_g, &mut PillarWork::default());
        if pillars.cell_index.is_empty() {
            let counts = PointCounts {
                kept: 0,
                outside_grid: pillars.outside_grid,
                outside_height_range: pillars.outside_height_range,
                non_finite: pillars.non_finite,
            };
            return Err(no_point_on_grid(&self.spec, &counts));
        }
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
        let t = Instant::now();
        let outputs = session
            .run(ort::inputs![INPUT_POINTS => points, INPUT_CELL_INDEX => cells])
            .map_err(ort_err("inference"))?;
        let count = self.spec.grid.cell_count();
        let (mean, mut stddev) = take_outputs(&outputs, FEATURE_COUNT * count)?;
        apply_sigma_scale(&mut stddev, &self.metadata.sigma_factors(), count);
        Ok((mean, stddev, ms_since(t)))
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

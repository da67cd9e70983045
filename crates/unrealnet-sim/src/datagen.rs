//! The datagen run (`unrealnet datagen`): training shards from one
//! environment.
//!
//! A [`DatagenPlan`] names the environment, the samples, sensors, noise and
//! output; [`run`] loads the environment, computes its ground truth,
//! generates the samples over a pool of scoped threads, writes the shards,
//! the preview figures and `manifest.json`. Each sample draws from its own
//! fork of the seed's rng (index = sample number), so the output does not
//! depend on the thread count. Unlike the rest of the crate this module reads
//! and writes files; the CLI only turns its arguments into a plan and shows
//! the [`Progress`].

use crate::dataset::{DatasetParams, Prepared, Sample, Split, generate_sample};
use crate::env::{ProceduralParams, procedural};
use crate::lidar::LidarModel;
use crate::noise::NoiseConfig;
use crate::rng::Rng;
use crate::shard;
use crate::single_view::survey_scan;
use nalgebra::Isometry3;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::{Error, Result};
use unrealnet_core::feature_map::{Feature, FeatureMap};
use unrealnet_core::features::compute_features;
use unrealnet_core::grid::GridSpec;
use unrealnet_core::io::{CloudFormat, read_cloud};
use unrealnet_core::profile::RobotProfile;
use unrealnet_core::render::{NO_DATA_RGB, heat_map_rgb, turbo, write_png_rgb};
use unrealnet_core::traversability::probabilistic;

/// The environment of a run.
#[derive(Debug, Clone)]
pub struct EnvSpec {
    /// `procedural:SEED` or a dense scan file (any reader format).
    pub source: String,
    /// Format of a scan file, when the extension does not tell.
    pub format: Option<CloudFormat>,
    /// Parameters of a procedural environment.
    pub procedural: ProceduralParams,
    /// Drop the environment's points above this z (m, the scan's frame)
    /// before anything else.
    pub max_z_m: Option<f64>,
    /// Replace the environment by what one survey scanner at a free pose
    /// drawn from this seed records ([`crate::single_view`]), after the
    /// crop above.
    pub single_view: Option<u64>,
}

/// Everything a run does, resolved (no defaults left to fill in).
#[derive(Debug, Clone)]
pub struct DatagenPlan {
    /// The environment.
    pub env: EnvSpec,
    /// Number of samples (at least 1).
    pub samples: usize,
    /// Seed of poses and noise (the environment's own seed is in `env`).
    pub seed: u64,
    /// Output folder for shards and manifest.json.
    pub out: PathBuf,
    /// The simulated sensors; each sample takes one ([`pick_sensor`]).
    pub sensors: Vec<LidarModel>,
    /// The noising pipeline.
    pub noise: NoiseConfig,
    /// Region of the environment the poses come from.
    pub split: Split,
    /// Environment id written into the shards.
    pub env_id: i32,
    /// Also store the mapping baseline on each sample's input points.
    pub baseline: bool,
    /// Samples per shard file (at least 1).
    pub shard_size: usize,
    /// Worker threads (0 counts as 1). The output does not depend on it.
    pub threads: usize,
    /// Draw the paper's dataset figure for the first samples here.
    pub preview: Option<PathBuf>,
    /// How many samples to draw with `preview`.
    pub preview_samples: usize,
    /// Grid, mapping and pose parameters of the samples.
    pub dataset: DatasetParams,
}

/// The environment and its ground truth, as [`Progress::environment`] gets them.
#[derive(Debug, Clone)]
pub struct EnvReport<'a> {
    /// [`EnvSpec::source`].
    pub source: &'a str,
    /// Points of the environment (after cropping).
    pub points: usize,
    /// Cells per side of the ground truth.
    pub cells_per_side: usize,
    /// Observed ground-truth cells.
    pub observed_cells: usize,
    /// Free ground-truth cells.
    pub free_cells: usize,
    /// Cells that poses are drawn from.
    pub pose_cells: usize,
    /// The split the pose cells are in.
    pub split: Split,
    /// Seconds to load or generate the environment.
    pub env_s: f64,
    /// Seconds to compute the ground truth.
    pub truth_s: f64,
}

/// What a run reports as it goes; every method does nothing by default, and
/// `()` ignores it all. [`Progress::sample_done`] is called from the worker
/// threads.
pub trait Progress: Sync {
    /// The environment is loaded and its ground truth computed.
    fn environment(&self, _report: &EnvReport<'_>) {}
    /// Sample generation starts, `_total` samples in all.
    fn start(&self, _total: usize) {}
    /// One more sample is done.
    fn sample_done(&self) {}
    /// All samples are done.
    fn finish(&self) {}
}

impl Progress for () {}

/// How a run went, for the caller's closing line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatagenSummary {
    /// Samples written.
    pub samples: usize,
    /// Seconds spent generating and writing samples.
    pub samples_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Seconds of the whole run, manifest included.
    pub total_s: f64,
}

/// The sensor models of a `--sensor` list: comma-separated names (os1-64,
/// os1-128, os0-128, vlp16, xt32, mid360), each optionally as NAME:COLUMNS;
/// the Ouster sensors listed without their own columns get
/// `ouster_columns`, the others their own default.
pub fn sensor_models(spec: &str, ouster_columns: usize) -> Result<Vec<LidarModel>> {
    let models = spec
        .split(',')
        .map(str::trim)
        .map(|entry| match entry.split_once(':') {
            Some((name, cols)) => {
                let cols: usize = cols.trim().parse().map_err(|_| {
                    Error::invalid(
                        "sensor",
                        format!("`{entry}`: COLUMNS in NAME:COLUMNS must be an integer"),
                    )
                })?;
                LidarModel::by_name(name.trim(), cols)
            }
            None if LidarModel::is_ouster(entry) => LidarModel::by_name(entry, ouster_columns),
            None => LidarModel::by_name(entry, 0),
        })
        .collect::<Result<Vec<_>>>()?;
    if models.len() > i32::MAX as usize {
        return Err(Error::invalid("sensor", "too many sensors"));
    }
    Ok(models)
}

/// Stream of a sample's rng that draws its sensor: a fork, so the sample's
/// pose and noise draws are the same whatever sensors are listed.
const SENSOR_STREAM: u64 = 0x5E45_0000;

/// Index of the sensor sample `rng` takes among `n` (no draw for one).
pub fn pick_sensor(rng: &Rng, n: usize) -> usize {
    if n > 1 {
        rng.fork(SENSOR_STREAM).below(n as u64) as usize
    } else {
        0
    }
}

/// Runs `plan`: shards, previews and manifest.json under its folders.
pub fn run(plan: &DatagenPlan, progress: &dyn Progress) -> Result<DatagenSummary> {
    validate(plan)?;
    create_dir(&plan.out)?;
    let t_all = Instant::now();
    let ground = prepare(plan, progress)?;
    progress.start(plan.samples);
    let t = Instant::now();
    let done = generate_shards(plan, &ground, progress)?;
    progress.finish();
    let samples_s = t.elapsed().as_secs_f64();
    let summary = |total_s| DatagenSummary {
        samples: plan.samples,
        samples_s,
        threads: threads(plan),
        total_s,
    };
    let manifest = manifest(
        plan,
        &ground,
        &done,
        &summary(t_all.elapsed().as_secs_f64()),
    );
    write_json(&plan.out.join("manifest.json"), &manifest)?;
    Ok(summary(t_all.elapsed().as_secs_f64()))
}

/// The checks of a plan that come before any file is touched.
fn validate(plan: &DatagenPlan) -> Result<()> {
    if plan.sensors.is_empty() {
        return Err(Error::invalid("sensor", "at least one sensor is needed"));
    }
    plan.noise.validate()?;
    if plan.samples == 0 || plan.shard_size == 0 {
        return Err(Error::invalid(
            "samples",
            "--samples and --shard-size must be at least 1",
        ));
    }
    Ok(())
}

/// Worker threads of `plan`.
fn threads(plan: &DatagenPlan) -> usize {
    plan.threads.max(1)
}

/// Creates a folder, naming it in the error.
fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Writes pretty JSON and a newline, naming the file in the error.
fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default();
    std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
}

/// Drops the points above `max_z_m`; returns how many went.
fn crop_above(cloud: &mut PointCloud, max_z_m: f64) -> Result<usize> {
    if !max_z_m.is_finite() {
        return Err(Error::invalid(
            "env_max_z_m",
            format!("must be a finite height in m, got {max_z_m}"),
        ));
    }
    let before = cloud.len();
    cloud.retain(|p| f64::from(p[2]) <= max_z_m);
    if cloud.is_empty() {
        return Err(Error::invalid(
            "env_max_z_m",
            format!("no point of the environment lies at or below z = {max_z_m} m"),
        ));
    }
    Ok(before - cloud.len())
}

/// The environment's cloud and a description for the manifest.
pub fn load_env(spec: &EnvSpec) -> Result<(PointCloud, serde_json::Value)> {
    let crop = |cloud: &mut PointCloud| spec.max_z_m.map(|z| crop_above(cloud, z)).transpose();
    if let Some(seed) = spec.source.strip_prefix("procedural:") {
        let seed: u64 = seed.parse().map_err(|_| {
            Error::invalid(
                "env",
                format!("`procedural:SEED` needs an integer seed, got `{seed}`"),
            )
        })?;
        let params = &spec.procedural;
        let mut env = procedural(seed, params)?;
        let cropped = crop(&mut env.cloud)?;
        let desc = json!({ "source": spec.source, "name": env.name, "kind": env.kind, "seed": seed, "params": {
            "spacing_m": params.spacing_m, "noise_m": params.noise_m, "size_m": params.size_m },
            "max_z_m": spec.max_z_m, "cropped_above_max_z": cropped });
        Ok((env.cloud, desc))
    } else {
        let mut cloud = read_cloud(Path::new(&spec.source), spec.format)?;
        let dropped = cloud.remove_nonfinite();
        let cropped = crop(&mut cloud)?;
        let desc = json!({ "source": spec.source, "name": spec.source, "kind": "scan",
            "dropped_nonfinite": dropped, "max_z_m": spec.max_z_m, "cropped_above_max_z": cropped });
        Ok((cloud, desc))
    }
}

/// The environment made ready for sampling.
struct Ground {
    /// Ground truth, free cells and split.
    env: Prepared,
    /// Cells that poses are drawn from.
    pose_cells: Vec<usize>,
    /// The manifest's `environment`.
    desc: serde_json::Value,
    /// Seconds to load or generate the environment.
    env_s: f64,
    /// Seconds to compute the ground truth.
    truth_s: f64,
}

/// Free ground-truth cells of `env`.
fn free_cells(env: &Prepared) -> usize {
    env.free.iter().filter(|&&f| f).count()
}

/// Loads the environment and computes its ground truth and pose cells.
fn prepare(plan: &DatagenPlan, progress: &dyn Progress) -> Result<Ground> {
    let t = Instant::now();
    let (mut cloud, mut desc) = load_env(&plan.env)?;
    if let Some(seed) = plan.env.single_view {
        let survey = survey_scan(&cloud, &plan.dataset, seed)?;
        desc["single_view"] = json!({ "seed": seed, "scanner_m": survey.scanner_m,
            "height_m": survey.height_m, "points_before": survey.points_before,
            "points": survey.cloud.len() });
        cloud = survey.cloud;
    }
    let env_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let env = Prepared::new(&cloud, &plan.dataset)?;
    let pose_cells = env.pose_cells(plan.split, &plan.dataset);
    let truth_s = t.elapsed().as_secs_f64();
    progress.environment(&EnvReport {
        source: &plan.env.source,
        points: cloud.len(),
        cells_per_side: env.truth.grid().cells_per_side(),
        observed_cells: env.truth.observed_cells(),
        free_cells: free_cells(&env),
        pose_cells: pose_cells.len(),
        split: plan.split,
        env_s,
        truth_s,
    });
    Ok(Ground {
        env,
        pose_cells,
        desc,
        env_s,
        truth_s,
    })
}

/// What the shards hold, for the manifest.
struct ShardsDone {
    /// `{file, samples}` per shard.
    files: Vec<serde_json::Value>,
    /// What the noising pipeline did.
    noise: NoiseTally,
    /// Samples per sensor.
    sensor_counts: Vec<usize>,
}

/// Generates and writes the shards one after another (and the previews).
fn generate_shards(
    plan: &DatagenPlan,
    ground: &Ground,
    progress: &dyn Progress,
) -> Result<ShardsDone> {
    let root = Rng::new(plan.seed);
    let mut done = ShardsDone {
        files: Vec::new(),
        noise: NoiseTally::default(),
        sensor_counts: vec![0; plan.sensors.len()],
    };
    let mut previewed = 0;
    for (shard_no, first) in (0..plan.samples).step_by(plan.shard_size).enumerate() {
        let count = plan.shard_size.min(plan.samples - first);
        let (samples, sensor_ids) = generate_batch(plan, ground, &root, first, count, progress)?;
        for &sensor in &sensor_ids {
            done.sensor_counts[sensor as usize] += 1;
        }
        for s in &samples {
            done.noise.add(s);
        }
        if let Some(dir) = &plan.preview {
            previewed = write_previews(dir, plan, &samples, &sensor_ids, previewed)?;
        }
        done.files
            .push(write_shard(plan, shard_no, &samples, &sensor_ids)?);
    }
    Ok(done)
}

/// A worker's result for one sample: the sample and its sensor's index.
type Slot = Mutex<Option<(Result<Sample>, usize)>>;

/// Samples `first .. first + count` over the worker threads, in order, with
/// their sensors' indices.
fn generate_batch(
    plan: &DatagenPlan,
    ground: &Ground,
    root: &Rng,
    first: usize,
    count: usize,
    progress: &dyn Progress,
) -> Result<(Vec<Sample>, Vec<i32>)> {
    let threads = threads(plan);
    let slots: Vec<Slot> = (0..count).map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for w in 0..threads {
            let slots = &slots;
            s.spawn(move || {
                for j in (w..count).step_by(threads) {
                    let mut rng = root.fork((first + j) as u64);
                    let sensor = pick_sensor(&rng, plan.sensors.len());
                    let sample = generate_sample(
                        &ground.env,
                        &plan.dataset,
                        &plan.sensors[sensor],
                        &plan.noise,
                        plan.split,
                        &ground.pose_cells,
                        &mut rng,
                    );
                    if let Ok(mut slot) = slots[j].lock() {
                        *slot = Some((sample, sensor));
                    }
                    progress.sample_done();
                }
            });
        }
    });
    let mut samples = Vec::with_capacity(count);
    let mut sensor_ids = Vec::with_capacity(count);
    for slot in slots {
        let (sample, sensor) = slot
            .into_inner()
            .ok()
            .flatten()
            .ok_or_else(|| Error::internal("datagen", "a worker thread failed"))?;
        samples.push(sample?);
        sensor_ids.push(sensor as i32);
    }
    Ok((samples, sensor_ids))
}

/// Draws the previews still due among `samples`, `previewed` having been
/// drawn before; returns how many are drawn now in all.
fn write_previews(
    dir: &Path,
    plan: &DatagenPlan,
    samples: &[Sample],
    sensor_ids: &[i32],
    previewed: usize,
) -> Result<usize> {
    create_dir(dir)?;
    let mut k = previewed;
    for (s, &sensor) in samples
        .iter()
        .zip(sensor_ids)
        .take(plan.preview_samples.saturating_sub(previewed))
    {
        preview(dir, k, s, &plan.dataset, &plan.sensors[sensor as usize])?;
        k += 1;
    }
    Ok(k)
}

/// Writes shard `shard_no` (with the baselines when asked); returns its
/// manifest entry.
fn write_shard(
    plan: &DatagenPlan,
    shard_no: usize,
    samples: &[Sample],
    sensor_ids: &[i32],
) -> Result<serde_json::Value> {
    let baselines = if plan.baseline {
        Some(baseline_maps(samples, &plan.dataset)?)
    } else {
        None
    };
    let name = format!("shard-{shard_no:05}.safetensors");
    let path = plan.out.join(&name);
    let bytes = shard::to_bytes(
        samples,
        sensor_ids,
        baselines.as_deref(),
        plan.env_id,
        &plan.dataset.grid,
    )?;
    std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
    Ok(json!({ "file": name, "samples": samples.len() }))
}

/// manifest.json: what was made from what, with the timings so far.
fn manifest(
    plan: &DatagenPlan,
    ground: &Ground,
    done: &ShardsDone,
    timing: &DatagenSummary,
) -> serde_json::Value {
    let env = &ground.env;
    json!({
        "format_version": shard::SHARD_FORMAT_VERSION,
        "samples": plan.samples,
        "shards": done.files,
        "environment": ground.desc,
        "env_id": plan.env_id,
        "split": plan.split,
        "baseline": plan.baseline,
        "split_x_m": env.split_x_m,
        "seed": plan.seed,
        // `sensor`: the first model, for readers of single-sensor manifests
        "sensor": plan.sensors[0],
        "sensors": plan.sensors,
        "sensor_counts": done.sensor_counts,
        "noise": plan.noise,
        "dataset": plan.dataset,
        "ground_truth": {
            "grid": env.truth.grid(), "observed_cells": env.truth.observed_cells(),
            "free_cells": free_cells(env), "pose_cells": ground.pose_cells.len(),
        },
        "noise_stats": done.noise.to_json(),
        "timings_s": { "environment": ground.env_s, "ground_truth": ground.truth_s,
            "samples": timing.samples_s, "total": timing.total_s,
            "samples_per_s": timing.samples as f64 / timing.samples_s, "threads": timing.threads },
    })
}

/// The mapping baseline (the labels' own method and parameters) on each
/// sample's input points, in `G`.
fn baseline_maps(samples: &[Sample], params: &DatasetParams) -> Result<Vec<Vec<f32>>> {
    samples
        .iter()
        .map(|s| {
            let cloud = PointCloud::from_xyz(s.points.clone());
            let (map, _) = compute_features(
                &cloud,
                &Isometry3::identity(),
                &params.grid,
                &params.mapping,
            )?;
            Ok(map.into_parts().1)
        })
        .collect()
}

/// Running counts of what the noising pipeline did.
#[derive(Default)]
struct NoiseTally {
    samples: usize,
    ceiling: usize,
    masks: [usize; 4],
    returns: usize,
    salt_pepper_replaced: usize,
    points: usize,
}

impl NoiseTally {
    fn add(&mut self, s: &Sample) {
        self.samples += 1;
        self.ceiling += usize::from(s.noise.ceiling_dz_max_m.is_some());
        if let Some(m) = s.noise.robot_mask {
            self.masks[m as usize] += 1;
        }
        self.returns += s.noise.returns_in;
        self.salt_pepper_replaced += s.noise.salt_pepper_replaced;
        self.points += s.points.len();
    }

    fn to_json(&self) -> serde_json::Value {
        let n = self.samples.max(1) as f64;
        json!({
            "ceiling_crop_fraction": self.ceiling as f64 / n,
            "robot_mask_fraction": self.masks.iter().sum::<usize>() as f64 / n,
            "robot_mask_counts": self.masks,
            "salt_pepper_replaced_fraction": self.salt_pepper_replaced as f64 / self.returns.max(1) as f64,
            "mean_points_per_sample": self.points as f64 / n,
        })
    }
}

/// Pixel size of a preview's map panels.
const PREVIEW_SCALE: usize = 3;

/// The paper's dataset figure for one sample: range image before and after
/// noising (top), bird's-eye views of both clouds, the ground-truth
/// elevation crop and a Spot traversability map (bottom).
fn preview(
    dir: &Path,
    k: usize,
    s: &Sample,
    params: &DatasetParams,
    model: &LidarModel,
) -> Result<()> {
    let (w, h) = (model.columns, model.beams);
    let row_scale = (256 / h).max(1);
    let panels = preview_panels(s, params)?;
    let pw = params.grid.cells_per_side() * PREVIEW_SCALE;
    let width = (2 * w).max(4 * pw + 30);
    let height = h * row_scale + 10 + pw;
    let mut canvas = vec![255u8; width * height * 3];
    let mut blit = |img: &[u8], iw: usize, ih: usize, x0: usize, y0: usize| {
        for y in 0..ih {
            let dst = ((y0 + y) * width + x0) * 3;
            canvas[dst..dst + iw * 3].copy_from_slice(&img[y * iw * 3..(y + 1) * iw * 3]);
        }
    };
    let range_rgb = |r: &[f32]| range_image_rgb(r, w, h, row_scale);
    blit(&range_rgb(&s.range_clean), w, h * row_scale, 0, 0);
    blit(&range_rgb(&s.range_noised), w, h * row_scale, w, 0);
    for (i, p) in panels.iter().enumerate() {
        blit(p, pw, pw, i * (pw + 10), h * row_scale + 10);
    }
    write_png_rgb(
        &dir.join(format!("sample{k:02}.png")),
        width,
        height,
        &canvas,
    )
}

/// A `w` x `h` range image (m) in turbo colours over 0-10 m, each row
/// repeated `row_scale` times.
fn range_image_rgb(r: &[f32], w: usize, h: usize, row_scale: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(w * h * row_scale * 3);
    for row in 0..h {
        for _ in 0..row_scale {
            for col in 0..w {
                let v = r[row * w + col];
                out.extend_from_slice(&if v > 0.0 {
                    turbo(v / 10.0)
                } else {
                    NO_DATA_RGB
                });
            }
        }
    }
    out
}

/// The highest z of `pts` per cell of `grid` (NaN where none).
fn top_z(pts: &[[f32; 3]], grid: &GridSpec) -> Vec<f32> {
    let side = grid.cells_per_side();
    let mut top = vec![f32::NAN; side * side];
    for p in pts {
        if let Some((r, c)) = grid.cell_of(f64::from(p[0]), f64::from(p[1])) {
            let v = &mut top[grid.index(r, c)];
            *v = if v.is_nan() { p[2] } else { v.max(p[2]) };
        }
    }
    top
}

/// The bottom row of a preview: bird's-eye views of the clean and noised
/// clouds, the ground-truth elevation and Spot's untraversability.
fn preview_panels(s: &Sample, params: &DatasetParams) -> Result<[Vec<u8>; 4]> {
    let grid = params.grid;
    let side = grid.cells_per_side();
    let n = grid.cell_count();
    let label = FeatureMap::new(
        grid,
        s.label_mean.clone(),
        None,
        s.label_mask.iter().map(|&m| m != 0).collect(),
    )?;
    let trav = probabilistic(&label, &RobotProfile::preset("spot")?)?;
    let elevation =
        &s.label_mean[Feature::Elevation.index() * n..(Feature::Elevation.index() + 1) * n];
    let heat = |layer: &[f32], range| heat_map_rgb(layer, side, range, PREVIEW_SCALE);
    Ok([
        heat(&top_z(&s.clean_points, &grid), (-1.0, 1.0)),
        heat(&top_z(&s.points, &grid), (-1.0, 1.0)),
        heat(elevation, (-1.0, 1.0)),
        // untraversable is hot: 1 - p on the same colour map
        heat(
            &trav.iter().map(|p| 1.0 - p).collect::<Vec<f32>>(),
            (0.0, 1.0),
        ),
    ])
}

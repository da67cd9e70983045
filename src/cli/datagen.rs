//! `unrealnet datagen`: training shards from one environment.

use crate::cli::{create_out_dir, threads_or_all_cores, write_json};
use crate::core::cloud::PointCloud;
use crate::core::feature_map::{Feature, FeatureMap};
use crate::core::features::compute_features;
use crate::core::profile::RobotProfile;
use crate::core::traversability::probabilistic;
use crate::error::Error;
use crate::io::{CloudFormat, read_cloud};
use crate::render::{NO_DATA_RGB, heat_map_rgb, turbo, write_png_rgb};
use crate::sim::dataset::{DatasetParams, Prepared, Sample, Split, generate_sample};
use crate::sim::env::{ProceduralParams, procedural};
use crate::sim::lidar::LidarModel;
use crate::sim::noise::NoiseConfig;
use crate::sim::rng::Rng;
use crate::sim::shard;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Isometry3;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Arguments of `unrealnet datagen`.
#[derive(Debug, Args)]
pub struct DatagenArgs {
    /// The environment: `procedural:SEED` or a dense scan file (any reader format).
    #[arg(long)]
    pub env: String,
    /// Format of a scan file, when the extension does not tell.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// Number of samples.
    #[arg(long)]
    pub samples: usize,
    /// Seed of poses and noise (the environment's own seed is in `--env`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder for shards and manifest.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Simulated sensors, comma-separated: os1-64, os1-128, os0-128, vlp16,
    /// xt32, mid360, each optionally as NAME:COLUMNS (e.g. vlp16:900 for its
    /// 20 Hz mode). Each sample takes one, drawn uniformly from its own rng
    /// (a name listed twice is drawn twice as often).
    #[arg(long, default_value = "os1-64")]
    pub sensor: String,
    /// Columns per revolution of the Ouster sensors (os1-*, os0-*) listed
    /// without their own: 512, 1024 or 2048. The others use their own
    /// default (vlp16 1800, xt32 2000, mid360 1440) unless given as
    /// NAME:COLUMNS.
    #[arg(long, default_value_t = 1024)]
    pub columns: usize,
    /// Clean data: skip the noising pipeline (the paper's no-aug ablation).
    #[arg(long)]
    pub clean: bool,
    /// Region of the environment: train (first 70% along x), test (the
    /// rest), or all (a wholly held-out environment).
    #[arg(long, default_value = "train")]
    pub split: Split,
    /// Environment id written into the shards (index in a multi-environment dataset).
    #[arg(long, default_value_t = 0)]
    pub env_id: i32,
    /// Also store the mapping baseline run on each sample's input points
    /// (`baseline_mean`, for evaluation against the paper's baselines).
    #[arg(long)]
    pub baseline: bool,
    /// Samples per shard file.
    #[arg(long, default_value_t = 32)]
    pub shard_size: usize,
    /// Worker threads (default: all cores). The output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also draw the paper's dataset figure for the first samples here.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// How many samples to draw with --preview.
    #[arg(long, default_value_t = 4)]
    pub preview_samples: usize,
    /// Point spacing of procedural environments (m).
    #[arg(long, default_value_t = ProceduralParams::default().spacing_m)]
    pub env_spacing_m: f64,
    /// Edge of procedural environments (m).
    #[arg(long, default_value_t = ProceduralParams::default().size_m)]
    pub env_size_m: f64,
    /// Drop the environment's points above this z (m, the scan's frame)
    /// before anything else: for single-viewpoint scans, whose floors are
    /// only partly seen, so that a ceiling over an unscanned floor does not
    /// become "terrain" (and a place for poses).
    #[arg(long)]
    pub env_max_z_m: Option<f64>,
}

/// The sensor models of `--sensor` (see [`DatagenArgs::sensor`]).
pub fn sensor_models(spec: &str, ouster_columns: usize) -> crate::Result<Vec<LidarModel>> {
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
        .collect::<crate::Result<Vec<_>>>()?;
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

/// Drops the points above `max_z_m`; returns how many went.
fn crop_above(cloud: &mut PointCloud, max_z_m: f64) -> crate::Result<usize> {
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
fn load_env(a: &DatagenArgs) -> crate::Result<(PointCloud, serde_json::Value)> {
    if let Some(seed) = a.env.strip_prefix("procedural:") {
        let seed: u64 = seed.parse().map_err(|_| {
            Error::invalid(
                "env",
                format!("`procedural:SEED` needs an integer seed, got `{seed}`"),
            )
        })?;
        let params = ProceduralParams {
            spacing_m: a.env_spacing_m,
            size_m: a.env_size_m,
            ..ProceduralParams::default()
        };
        let mut env = procedural(seed, &params)?;
        let cropped = a
            .env_max_z_m
            .map(|z| crop_above(&mut env.cloud, z))
            .transpose()?;
        let desc = json!({ "source": a.env, "name": env.name, "kind": env.kind, "seed": seed, "params": {
            "spacing_m": params.spacing_m, "noise_m": params.noise_m, "size_m": params.size_m },
            "max_z_m": a.env_max_z_m, "cropped_above_max_z": cropped });
        Ok((env.cloud, desc))
    } else {
        let path = Path::new(&a.env);
        let mut cloud = read_cloud(path, a.format)?;
        let dropped = cloud.remove_nonfinite();
        let cropped = a
            .env_max_z_m
            .map(|z| crop_above(&mut cloud, z))
            .transpose()?;
        Ok((
            cloud,
            json!({ "source": a.env, "name": a.env, "kind": "scan", "dropped_nonfinite": dropped,
            "max_z_m": a.env_max_z_m, "cropped_above_max_z": cropped }),
        ))
    }
}

/// A worker's result for one sample: the sample and its sensor's index.
type Slot = Mutex<Option<(crate::Result<Sample>, usize)>>;

/// Runs `unrealnet datagen`.
pub fn run(a: &DatagenArgs) -> anyhow::Result<()> {
    let models = sensor_models(&a.sensor, a.columns)?;
    let noise_cfg = NoiseConfig {
        clean: a.clean,
        ..NoiseConfig::default()
    };
    noise_cfg.validate()?;
    if a.samples == 0 || a.shard_size == 0 {
        return Err(
            Error::invalid("samples", "--samples and --shard-size must be at least 1").into(),
        );
    }
    let params = DatasetParams::default();
    create_out_dir(&a.out)?;
    let t_all = Instant::now();

    let t = Instant::now();
    let (cloud, env_desc) = load_env(a)?;
    let env_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let env = Prepared::new(&cloud, &params)?;
    let pose_cells = env.pose_cells(a.split, &params);
    let truth_s = t.elapsed().as_secs_f64();
    eprintln!(
        "{}: {} points, ground truth {} x {} cells ({} observed, {} free, {} pose cells in {:?}) in {:.1} s + {:.1} s",
        a.env,
        cloud.len(),
        env.truth.grid.cells_per_side,
        env.truth.grid.cells_per_side,
        env.truth.observed_cells(),
        env.free.iter().filter(|&&f| f).count(),
        pose_cells.len(),
        a.split,
        env_s,
        truth_s
    );
    drop(cloud);

    let threads = threads_or_all_cores(a.threads);
    let root = Rng::new(a.seed);
    let bar = ProgressBar::new(a.samples as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples  {per_sec}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t = Instant::now();
    let mut shards = Vec::new();
    let mut stats = NoiseTally::default();
    let mut previewed = 0;
    let mut sensor_counts = vec![0usize; models.len()];
    for (shard_no, first) in (0..a.samples).step_by(a.shard_size).enumerate() {
        let count = a.shard_size.min(a.samples - first);
        let slots: Vec<Slot> = (0..count).map(|_| Mutex::new(None)).collect();
        std::thread::scope(|s| {
            for w in 0..threads {
                let (slots, env, params, models, noise_cfg, pose_cells, root, bar) = (
                    &slots,
                    &env,
                    &params,
                    &models,
                    &noise_cfg,
                    &pose_cells,
                    &root,
                    &bar,
                );
                s.spawn(move || {
                    for j in (w..count).step_by(threads) {
                        let mut rng = root.fork((first + j) as u64);
                        let sensor = pick_sensor(&rng, models.len());
                        let sample = generate_sample(
                            env,
                            params,
                            &models[sensor],
                            noise_cfg,
                            a.split,
                            pose_cells,
                            &mut rng,
                        );
                        if let Ok(mut slot) = slots[j].lock() {
                            *slot = Some((sample, sensor));
                        }
                        bar.inc(1);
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
                .ok_or_else(|| anyhow::anyhow!("a worker thread failed"))?;
            samples.push(sample?);
            sensor_ids.push(sensor as i32);
            sensor_counts[sensor] += 1;
        }
        for s in &samples {
            stats.add(s);
        }
        if let Some(dir) = &a.preview {
            create_out_dir(dir)?;
            for (s, &sensor) in samples
                .iter()
                .zip(&sensor_ids)
                .take(a.preview_samples.saturating_sub(previewed))
            {
                preview(dir, previewed, s, &params, &models[sensor as usize])?;
                previewed += 1;
            }
        }
        let baselines = if a.baseline {
            Some(baseline_maps(&samples, &params)?)
        } else {
            None
        };
        let name = format!("shard-{shard_no:05}.safetensors");
        let path = a.out.join(&name);
        let bytes = shard::to_bytes(
            &samples,
            &sensor_ids,
            baselines.as_deref(),
            a.env_id,
            &params.grid,
        )?;
        std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
        shards.push(json!({ "file": name, "samples": count }));
    }
    bar.finish();
    let samples_s = t.elapsed().as_secs_f64();
    let manifest = json!({
        "format_version": shard::SHARD_FORMAT_VERSION,
        "samples": a.samples,
        "shards": shards,
        "environment": env_desc,
        "env_id": a.env_id,
        "split": a.split,
        "baseline": a.baseline,
        "split_x_m": env.split_x_m,
        "seed": a.seed,
        // `sensor`: the first model, for readers of single-sensor manifests
        "sensor": models[0],
        "sensors": models,
        "sensor_counts": sensor_counts,
        "noise": noise_cfg,
        "dataset": params,
        "ground_truth": {
            "grid": env.truth.grid, "observed_cells": env.truth.observed_cells(),
            "free_cells": env.free.iter().filter(|&&f| f).count(), "pose_cells": pose_cells.len(),
        },
        "noise_stats": stats.to_json(),
        "timings_s": { "environment": env_s, "ground_truth": truth_s, "samples": samples_s,
            "total": t_all.elapsed().as_secs_f64(), "samples_per_s": a.samples as f64 / samples_s, "threads": threads },
    });
    write_json(&a.out.join("manifest.json"), &manifest)?;
    eprintln!(
        "{} samples in {:.1} s ({:.1} samples/s, {} threads), whole run {:.1} s -> {}",
        a.samples,
        samples_s,
        a.samples as f64 / samples_s,
        threads,
        t_all.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// The mapping baseline (the labels' own method and parameters) on each
/// sample's input points, in `G`.
fn baseline_maps(samples: &[Sample], params: &DatasetParams) -> crate::Result<Vec<Vec<f32>>> {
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
            Ok(map.mean)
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

/// The paper's dataset figure for one sample: range image before and after
/// noising (top), bird's-eye views of both clouds, the ground-truth
/// elevation crop and a Spot traversability map (bottom).
fn preview(
    dir: &Path,
    k: usize,
    s: &Sample,
    params: &DatasetParams,
    model: &LidarModel,
) -> crate::Result<()> {
    let (w, h) = (model.columns, model.beams);
    let row_scale = (256 / h).max(1);
    let range_rgb = |r: &[f32]| -> Vec<u8> {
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
    };
    let grid = params.grid;
    let side = grid.cells_per_side;
    let bev = |pts: &[[f32; 3]]| -> Vec<f32> {
        let mut top = vec![f32::NAN; side * side];
        for p in pts {
            if let Some((r, c)) = grid.cell_of(f64::from(p[0]), f64::from(p[1])) {
                let v = &mut top[grid.index(r, c)];
                *v = if v.is_nan() { p[2] } else { v.max(p[2]) };
            }
        }
        top
    };
    let n = grid.cell_count();
    let label = FeatureMap {
        grid,
        mean: s.label_mean.clone(),
        stddev: None,
        observed: s.label_mask.iter().map(|&m| m != 0).collect(),
    };
    let trav = probabilistic(&label, &RobotProfile::preset("spot")?)?;
    let elevation =
        &s.label_mean[Feature::Elevation.index() * n..(Feature::Elevation.index() + 1) * n];
    let scale = 3;
    let panels = [
        heat_map_rgb(&bev(&s.clean_points), side, (-1.0, 1.0), scale),
        heat_map_rgb(&bev(&s.points), side, (-1.0, 1.0), scale),
        heat_map_rgb(elevation, side, (-1.0, 1.0), scale),
        // untraversable is hot: 1 - p on the same colour map
        heat_map_rgb(
            &trav.iter().map(|p| 1.0 - p).collect::<Vec<f32>>(),
            side,
            (0.0, 1.0),
            scale,
        ),
    ];
    let pw = side * scale;
    let width = (2 * w).max(4 * pw + 30);
    let height = h * row_scale + 10 + pw;
    let mut canvas = vec![255u8; width * height * 3];
    let mut blit = |img: &[u8], iw: usize, ih: usize, x0: usize, y0: usize| {
        for y in 0..ih {
            let dst = ((y0 + y) * width + x0) * 3;
            canvas[dst..dst + iw * 3].copy_from_slice(&img[y * iw * 3..(y + 1) * iw * 3]);
        }
    };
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

//! `unrealnet datagen`: training shards from one environment. The run
//! itself is [`crate::sim::datagen`]; here are its arguments and its
//! progress on the terminal.

use crate::cli::threads_or_all_cores;
use crate::io::CloudFormat;
use crate::sim::datagen::{DatagenPlan, EnvReport, EnvSpec, Progress};
use crate::sim::dataset::{DatasetParams, Split};
use crate::sim::env::ProceduralParams;
use crate::sim::noise::NoiseConfig;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::OnceLock;

pub use crate::sim::datagen::{pick_sensor, sensor_models};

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
    /// Replace the environment by what one survey scanner, standing level
    /// 1.2-1.7 m up at a free pose drawn from this seed, records (one
    /// viewpoint, as the real room's scan): the ground truth then has the
    /// holes of a one-viewpoint scan and the simulated lidar sees through
    /// them, as on the real room
    #[arg(long)]
    pub single_view: Option<u64>,
}

impl DatagenArgs {
    /// The run these arguments ask for (the sensor list parsed, the thread
    /// count resolved).
    pub fn plan(&self) -> crate::Result<DatagenPlan> {
        Ok(DatagenPlan {
            env: EnvSpec {
                source: self.env.clone(),
                format: self.format,
                procedural: ProceduralParams {
                    spacing_m: self.env_spacing_m,
                    size_m: self.env_size_m,
                    ..ProceduralParams::default()
                },
                max_z_m: self.env_max_z_m,
                single_view: self.single_view,
            },
            samples: self.samples,
            seed: self.seed,
            out: self.out.clone(),
            sensors: sensor_models(&self.sensor, self.columns)?,
            noise: NoiseConfig {
                clean: self.clean,
                ..NoiseConfig::default()
            },
            split: self.split,
            env_id: self.env_id,
            baseline: self.baseline,
            shard_size: self.shard_size,
            threads: threads_or_all_cores(self.threads),
            preview: self.preview.clone(),
            preview_samples: self.preview_samples,
            dataset: DatasetParams::default(),
        })
    }
}

/// Progress on the terminal: a line on the environment, then a bar over the
/// samples.
#[derive(Default)]
struct Terminal {
    bar: OnceLock<ProgressBar>,
}

impl Progress for Terminal {
    fn environment(&self, r: &EnvReport<'_>) {
        eprintln!(
            "{}: {} points, ground truth {} x {} cells ({} observed, {} free, {} pose cells in {:?}) in {:.1} s + {:.1} s",
            r.source,
            r.points,
            r.cells_per_side,
            r.cells_per_side,
            r.observed_cells,
            r.free_cells,
            r.pose_cells,
            r.split,
            r.env_s,
            r.truth_s
        );
    }

    fn start(&self, total: usize) {
        let bar = ProgressBar::new(total as u64);
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} samples  {per_sec}  eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let _ = self.bar.set(bar);
    }

    fn sample_done(&self) {
        if let Some(bar) = self.bar.get() {
            bar.inc(1);
        }
    }

    fn finish(&self) {
        if let Some(bar) = self.bar.get() {
            bar.finish();
        }
    }
}

/// Runs `unrealnet datagen`.
pub fn run(a: &DatagenArgs) -> anyhow::Result<()> {
    let plan = a.plan()?;
    let s = crate::sim::datagen::run(&plan, &Terminal::default())?;
    eprintln!(
        "{} samples in {:.1} s ({:.1} samples/s, {} threads), whole run {:.1} s -> {}",
        s.samples,
        s.samples_s,
        s.samples as f64 / s.samples_s,
        s.threads,
        s.total_s,
        a.out.display()
    );
    Ok(())
}

//! Training samples from a dense environment cloud: the ground-truth map,
//! free space, pose sampling, the label crop and the spatial train/test split.
//!
//! A sample pairs the (noised) simulated scan from a pose with the ground
//! truth cropped on the network's grid around that pose:
//! * points: the scan's returns in the gravity-aligned sensor frame `G`
//!   (origin at the sensor, x along its heading, z up; see [`crate::lidar`]);
//! * label: the seven features on the grid in `G`, heights (`terrain`,
//!   `elevation`) relative to the sensor (z of `G`), NaN where the ground
//!   truth has no value; `label_mask` marks the cells with a value;
//! * `input_observed`: grid cells holding at least one input point.
//!
//! # Split
//! The environment's footprint is cut across x into a training region (the
//! first 70 %) and a test region (the last 30 %), separated by a buffer. A
//! sample's pose lies in its region, and input points and label cells outside
//! it are removed, so nothing of the test region ever reaches training.

use crate::lidar::{self, LidarModel, Scan, SpatialIndex};
use crate::noise::{self, NoiseConfig, NoiseReport};
use crate::rng::Rng;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::{Error, Result};
use unrealnet_core::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use unrealnet_core::features::{MappingParams, compute_features};
use unrealnet_core::frames;
use unrealnet_core::grid::GridSpec;

/// Which part of an environment a sample comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// The first `train_fraction` of the footprint along x.
    Train,
    /// The rest, beyond the buffer.
    Test,
    /// The whole footprint: for environments held out entirely (e.g. a real
    /// scan used only for testing).
    All,
}

impl std::str::FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "train" => Ok(Split::Train),
            "test" => Ok(Split::Test),
            "all" => Ok(Split::All),
            _ => Err(Error::invalid(
                "split",
                format!("expected train, test or all, got `{s}`"),
            )),
        }
    }
}

/// Parameters of sample generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetParams {
    /// The network's grid (in `G`, centred on the sensor).
    pub grid: GridSpec,
    /// Mapping parameters of the ground truth (with a terrain-relative cap).
    pub mapping: MappingParams,
    /// Sensor height above the terrain under it (m), sampled uniformly:
    /// 0.3-2.0 m covers legged robots (0.3-0.8 m), wheeled platforms and
    /// cars (1.5-2.0 m). Where something overhangs the pose cell the upper
    /// end is lowered to stay `headroom_margin_m` below it (see
    /// [`Prepared::headroom_m`]).
    pub sensor_height_m: [f64; 2],
    /// Smallest gap between the sensor and anything above it (m).
    #[serde(default = "default_headroom_margin_m")]
    pub headroom_margin_m: f64,
    /// Largest roll and pitch (deg), each sampled uniformly in ±this.
    pub max_tilt_deg: f64,
    /// Free space: largest step of a cell a robot can stand on (m).
    pub free_max_step_m: f64,
    /// Free space: largest footprint slope (rad).
    pub free_max_slope_rad: f64,
    /// Free space: largest footprint roughness (m).
    pub free_max_rough_m: f64,
    /// Free space is eroded by this radius (m): the robot's half-width.
    pub free_clearance_m: f64,
    /// Fraction of the footprint (along x) in the training region.
    pub train_fraction: f64,
    /// Width of the no-man's land between the regions (m).
    pub split_buffer_m: f64,
}

impl Default for DatasetParams {
    fn default() -> Self {
        Self {
            grid: GridSpec::default(),
            mapping: MappingParams {
                cap_above_terrain_m: Some(1.6),
                ..MappingParams::default()
            },
            sensor_height_m: [0.3, 2.0],
            headroom_margin_m: default_headroom_margin_m(),
            max_tilt_deg: 5.0,
            free_max_step_m: 0.1,
            free_max_slope_rad: 20f64.to_radians(),
            free_max_rough_m: 0.05,
            free_clearance_m: 0.3,
            train_fraction: 0.7,
            split_buffer_m: 0.5,
        }
    }
}

fn default_headroom_margin_m() -> f64 {
    0.15
}

/// Points less than this far above a cell's terrain are its ground (m), not
/// an overhang, when measuring headroom.
const OVERHANG_MIN_M: f32 = 0.3;

/// An environment prepared for sampling: its dense points, ground-truth map
/// and free space.
pub struct Prepared {
    /// Points binned for fast cropping.
    pub index: SpatialIndex,
    /// The ground-truth map over the whole footprint (world frame, 5 cm).
    pub truth: FeatureMap,
    /// Per ground-truth cell: a robot can stand here.
    pub free: Vec<bool>,
    /// Estimated sampling distance of the dense cloud (m), for the lidar's
    /// splatting: `cell / sqrt(median points per observed cell)`.
    pub point_spacing_m: f64,
    /// World x where the test region starts.
    pub split_x_m: f64,
    /// Width of the buffer before it, which belongs to neither region (m).
    pub buffer_m: f64,
    /// Per ground-truth cell: height above its terrain of the lowest dense
    /// point more than 0.3 m above it (a table top, a shelf, a pipe, a
    /// ceiling), infinite where nothing overhangs (m).
    pub headroom_m: Vec<f32>,
}

impl Prepared {
    /// Builds the ground truth and free space of a dense cloud (world frame).
    pub fn new(cloud: &PointCloud, params: &DatasetParams) -> Result<Self> {
        cloud.check_finite()?;
        if cloud.is_empty() {
            return Err(Error::invalid("environment", "the dense cloud is empty"));
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in cloud.xyz() {
            for k in 0..2 {
                lo[k] = lo[k].min(f64::from(p[k]));
                hi[k] = hi[k].max(f64::from(p[k]));
            }
        }
        let s = params.grid.cell_size_m();
        let side = (((hi[0] - lo[0]).max(hi[1] - lo[1]) / s).ceil() as usize + 2).max(4);
        let grid = GridSpec::from_parts(s, side, [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])])?;
        let (truth, _) = compute_features(cloud, &Isometry3::identity(), &grid, &params.mapping)?;
        let free = free_space(&truth, params);
        let mut per_cell = vec![0u32; grid.cell_count()];
        let mut headroom_m = vec![f32::INFINITY; grid.cell_count()];
        let terrain = truth.layer(Feature::Terrain);
        for p in cloud.xyz() {
            if let Some((r, c)) = grid.cell_of(f64::from(p[0]), f64::from(p[1])) {
                let i = grid.index(r, c);
                per_cell[i] += 1;
                let above = p[2] - terrain[i];
                if above > OVERHANG_MIN_M && above < headroom_m[i] {
                    headroom_m[i] = above;
                }
            }
        }
        let mut counts: Vec<u32> = per_cell.into_iter().filter(|&c| c > 0).collect();
        let mid = counts.len() / 2;
        let median = f64::from(*counts.select_nth_unstable(mid).1);
        let point_spacing_m = s / median.max(1.0).sqrt();
        Ok(Self {
            point_spacing_m,
            index: SpatialIndex::new(cloud, 1.0)?,
            free,
            split_x_m: lo[0] + params.train_fraction * (hi[0] - lo[0]),
            buffer_m: params.split_buffer_m,
            truth,
            headroom_m,
        })
    }

    /// The region of world x, `None` inside the buffer.
    pub fn region_of(&self, x_m: f64) -> Option<Split> {
        if x_m < self.split_x_m - self.buffer_m {
            Some(Split::Train)
        } else if x_m >= self.split_x_m {
            Some(Split::Test)
        } else {
            None
        }
    }

    /// True when world x lies in `split`'s region.
    pub fn in_split(&self, x_m: f64, split: Split) -> bool {
        split == Split::All || self.region_of(x_m) == Some(split)
    }

    /// Highest sensor height above the terrain of `cell` that keeps
    /// `params.headroom_margin_m` below any overhang (m), at most the top of
    /// `params.sensor_height_m`.
    pub fn max_sensor_height_m(&self, cell: usize, params: &DatasetParams) -> f64 {
        (f64::from(self.headroom_m[cell]) - params.headroom_margin_m).min(params.sensor_height_m[1])
    }

    /// Ground-truth cells where a pose of `split` may stand: free, and with
    /// room above for the lowest sensor height.
    pub fn pose_cells(&self, split: Split, params: &DatasetParams) -> Vec<usize> {
        let g = &self.truth.grid();
        (0..g.cell_count())
            .filter(|&i| self.free[i])
            .filter(|&i| self.max_sensor_height_m(i, params) >= params.sensor_height_m[0])
            .filter(|&i| {
                let [x, _] = g.cell_centre(i / g.cells_per_side(), i % g.cells_per_side());
                self.in_split(x, split)
            })
            .collect()
    }
}

/// Cells that are flat, smooth and low enough to stand on, eroded by the
/// robot's clearance: a free cell must have no *observed* obstacle cell
/// within the clearance (unobserved cells, common in sparse real scans,
/// neither count as free nor block).
fn free_space(truth: &FeatureMap, p: &DatasetParams) -> Vec<bool> {
    let (step, slope, rough) = (
        truth.layer(Feature::Step),
        truth.layer(Feature::Slope),
        truth.layer(Feature::Rough),
    );
    let ok: Vec<bool> = (0..step.len())
        .map(|i| {
            step[i] <= p.free_max_step_m as f32
                && slope[i] <= p.free_max_slope_rad as f32
                && rough[i] <= p.free_max_rough_m as f32
        })
        .collect();
    let blocked: Vec<bool> = ok
        .iter()
        .zip(truth.observed())
        .map(|(&ok, &seen)| seen && !ok)
        .collect();
    let n = truth.grid().cells_per_side() as isize;
    let reach = (p.free_clearance_m / truth.grid().cell_size_m()).round() as isize;
    let mut free = ok.clone();
    for r in 0..n {
        for c in 0..n {
            if !ok[(r * n + c) as usize] {
                continue;
            }
            'disc: for dr in -reach..=reach {
                for dc in -reach..=reach {
                    if dr * dr + dc * dc > reach * reach {
                        continue;
                    }
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= n || cc >= n || blocked[(rr * n + cc) as usize] {
                        free[(r * n + c) as usize] = false;
                        break 'disc;
                    }
                }
            }
        }
    }
    free
}

/// One training sample.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Input points in `G` (m).
    pub points: Vec<[f32; 3]>,
    /// The scan's returns in `G` before noising (for previews; not stored).
    pub clean_points: Vec<[f32; 3]>,
    /// Label means, `[7][N][N]` in `G`; NaN where unknown.
    pub label_mean: Vec<f32>,
    /// Per cell: the label has values (1) or not (0).
    pub label_mask: Vec<u8>,
    /// Per cell: the input holds a point in it.
    pub input_observed: Vec<u8>,
    /// The sensor's pose in the environment.
    pub world_from_sensor: Isometry3<f64>,
    /// The sensor's height above the ground-truth terrain of its pose cell (m).
    pub sensor_height_m: f32,
    /// What the noising did.
    pub noise: NoiseReport,
    /// Range image before noising (for previews), `beams x columns`, m.
    pub range_clean: Vec<f32>,
    /// Range image after noising.
    pub range_noised: Vec<f32>,
}

/// Generates sample `k` of a dataset: samples a pose of `split`, simulates
/// the scan, noises it and crops the label. Deterministic in `rng`.
pub fn generate_sample(
    env: &Prepared,
    params: &DatasetParams,
    model: &LidarModel,
    noise_cfg: &NoiseConfig,
    split: Split,
    pose_cells: &[usize],
    rng: &mut Rng,
) -> Result<Sample> {
    if pose_cells.is_empty() {
        return Err(Error::invalid(
            "environment",
            format!("has no free space in the {split:?} region to place a sensor"),
        ));
    }
    let g = &env.truth.grid();
    let cell = pose_cells[rng.below(pose_cells.len() as u64) as usize];
    let [cx, cy] = g.cell_centre(cell / g.cells_per_side(), cell % g.cells_per_side());
    let (x, y) = (
        cx + rng.range(-0.5, 0.5) * g.cell_size_m(),
        cy + rng.range(-0.5, 0.5) * g.cell_size_m(),
    );
    let height_m = rng.range(
        params.sensor_height_m[0],
        env.max_sensor_height_m(cell, params)
            .max(params.sensor_height_m[0]),
    );
    let z = f64::from(env.truth.layer(Feature::Terrain)[cell]) + height_m;
    let tilt = params.max_tilt_deg.to_radians();
    let (roll, pitch, yaw) = (
        rng.range(-tilt, tilt),
        rng.range(-tilt, tilt),
        rng.range(-std::f64::consts::PI, std::f64::consts::PI),
    );
    let world_from_sensor = Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    );

    let crop_m = 0.5 * params.grid.extent_m() * std::f64::consts::SQRT_2 + 0.1;
    let mut scan: Scan = lidar::simulate(
        model,
        &env.index,
        &world_from_sensor,
        crop_m,
        env.point_spacing_m,
    );
    let range_clean = scan.range_m.clone();
    let clean_points = scan.to_gravity_aligned(&world_from_sensor).into_xyz();
    let level = frames::level_from_sensor(&world_from_sensor);
    let noise = noise::apply(noise_cfg, model, &mut scan, &level, rng);
    let world_from_g = frames::world_from_gravity_aligned(&world_from_sensor);
    let cloud = scan.to_gravity_aligned(&world_from_sensor);
    // keep the input inside the grid and inside the sample's region
    let grid = params.grid;
    let to_world_x =
        |p: &[f32; 3]| (world_from_g * Point3::new(f64::from(p[0]), f64::from(p[1]), 0.0)).x;
    let mut input_observed = vec![0u8; grid.cell_count()];
    let points: Vec<[f32; 3]> = cloud
        .into_xyz()
        .into_iter()
        .filter(|p| env.in_split(to_world_x(p), split))
        .filter_map(|p| {
            let (r, c) = grid.cell_of(f64::from(p[0]), f64::from(p[1]))?;
            input_observed[grid.index(r, c)] = 1;
            Some(p)
        })
        .collect();
    let (label_mean, label_mask) = crop_label(env, &grid, &world_from_g, split);
    Ok(Sample {
        points,
        clean_points,
        label_mean,
        label_mask,
        input_observed,
        world_from_sensor,
        sensor_height_m: height_m as f32,
        noise,
        range_clean,
        range_noised: scan.range_m,
    })
}

/// The ground truth resampled (nearest cell) on `grid` in `G`, heights made
/// relative to the sensor; cells outside `split`'s region are masked out.
pub fn crop_label(
    env: &Prepared,
    grid: &GridSpec,
    world_from_g: &Isometry3<f64>,
    split: Split,
) -> (Vec<f32>, Vec<u8>) {
    let n = grid.cell_count();
    let tg = &env.truth.grid();
    let tn = tg.cell_count();
    let yaw = world_from_g.rotation.euler_angles().2;
    let (sin, cos) = yaw.sin_cos();
    let t = world_from_g.translation.vector;
    let mut mean = vec![f32::NAN; FEATURE_COUNT * n];
    let mut mask = vec![0u8; n];
    for r in 0..grid.cells_per_side() {
        for c in 0..grid.cells_per_side() {
            let [xg, yg] = grid.cell_centre(r, c);
            let (xw, yw) = (t.x + cos * xg - sin * yg, t.y + sin * xg + cos * yg);
            if !env.in_split(xw, split) {
                continue;
            }
            let Some((tr, tc)) = tg.cell_of(xw, yw) else {
                continue;
            };
            let ti = tg.index(tr, tc);
            if !env.truth.observed()[ti] {
                continue;
            }
            let i = grid.index(r, c);
            let mut complete = true;
            for f in Feature::ALL {
                let mut v = env.truth.mean()[f.index() * tn + ti];
                if f.is_height() {
                    v -= t.z as f32;
                }
                complete &= v.is_finite();
                mean[f.index() * n + i] = v;
            }
            mask[i] = u8::from(complete);
        }
    }
    (mean, mask)
}

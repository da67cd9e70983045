//! Fusion of feature predictions over time: the paper's per-cell, per-feature
//! one-dimensional Kalman filter (eq. kalman) on a robot-centric map, made
//! to follow a world that changes.
//!
//! # The map
//! A [`FusedMap`] is a square grid in the world (odometry) frame, axis-aligned
//! with it and centred on the robot: when the robot moves, [`FusedMap::recentre`]
//! scrolls the window by whole cells (the centre snaps to a multiple of the
//! cell size, so world cells never straddle map cells). Cells that leave the
//! window are forgotten; cells that enter it start *unobserved*: NaN mean,
//! infinite variance, count 0, never seen. The layers are stored as 2-D ring
//! buffers, so a scroll only clears the rows and columns that enter instead
//! of moving every cell; [`FusedMap::snapshot`] and the evidence accessors
//! return the map in the usual row-major order of its [`GridSpec`].
//!
//! # Two kinds of evidence
//! A scan's prediction covers the network's whole window, but only the cells
//! with points in them (the prediction's `observed` mask) were *measured*;
//! the network *inferred* the others from their neighbourhood (it inpaints
//! occlusions). The two are different evidence and the filter treats them
//! so. Per cell the map keeps, besides the estimates, when it last had points
//! ([`FusedMap::last_seen_ns`], the robot's clock) and in how many scans
//! ([`FusedMap::seen_counts`]): the evidence layers the query's unknown-cell
//! policy reads, so that a planner can tell "seen free" from "guessed free".
//!
//! # An update
//! [`FusedMap::fuse`] takes a [`ScanUpdate`]: a prediction on a grid in the
//! robot's gravity-aligned frame `G` (x forward, y left, z up, levelled), the
//! pose `world_from_grid`, the scan's stamp, optionally the returns and the
//! sensor pose (for visibility clearing) and the pose's covariance. Each map
//! cell looks up the prediction cell under its centre (nearest cell, using
//! the pose's yaw and translation); heights (`terrain`, `elevation`) are
//! moved into the world frame with the full pose, the other features are
//! frame-independent. Then, per cell and feature, with map state `(μ̂, σ̂²)`
//! last updated at `t₀` and a finite prediction `(z, σ²)` at `t`:
//!
//! 1. **Prediction step.** `σ̂² += q_f (t - t₀)`: the world may have changed
//!    since the cell was last updated, the more the longer ago
//!    ([`FusionParams::process_noise`], per feature, unit² per second).
//!    Applied lazily: a cell outside the scan keeps `t₀`, and the snapshot
//!    adds the growth up to the map's stamp.
//! 2. **Measured** (points in the cell this scan). Innovation test: where
//!    `(z - μ̂)² > g² σ̂²`, the measurement lies outside what the map
//!    believed ([`FusionParams::innovation_gate`] `g`, 3 by default), so the
//!    cell is re-initialised from it, `(z, σ²)`. The test is against the
//!    map's variance alone, as elevation_mapping's Mahalanobis test is:
//!    against both (`σ̂² + σ²`) a confident floor could never be moved by an
//!    uncertain prediction of the box that now stands on it (σ 0.85 m on a
//!    box face against 0.08 m on the floor: the 0.8 m innovation is well
//!    inside 3 σ of the sum, and the plain update moves the floor by 3 cm in
//!    15 scans). Otherwise the Kalman update
//!    `μ̂' = μ̂ + k (z - μ̂)`, `k = σ̂² / (σ̂² + σ²)`, `σ̂'² = k σ²`, floored as
//!    below.
//! 3. **Inferred** (no points in the cell). An inferred value never overrides
//!    a measured one of similar age: a cell measured within
//!    [`FusionParams::observed_hold_s`] keeps its state. Past that, or where
//!    the cell was never measured, the same innovation test and update run,
//!    but the variance never goes below the prediction's own `σ²`: the
//!    network's inpainting errors repeat from scan to scan (the same
//!    occlusion, the same guess), so averaging them is no gain.
//!
//! Prediction cells with a NaN mean or a non-finite stddev are skipped, so
//! unobserved input never erases what the map knows.
//!
//! # Correlated errors: the variance floor
//! The Kalman update assumes that each prediction's error is independent of
//! the map's. Predictions of consecutive scans are not: the same network
//! looks at nearly the same points of the same place, so most of its error
//! (a bias on a surface it misreads) repeats. If any two predictions' errors
//! have correlation `ρ`, the mean of `N` of them, each of variance `σ²`, has
//! variance `σ² (ρ + (1 - ρ) / N)`, which tends to `ρ σ²`, not to 0: the
//! plain filter, whose `σ̂²` shrinks as `σ² / N`, becomes overconfident
//! exactly where it has seen a place most often. So a measured update never
//! takes the variance below `ρ σ²` ([`FusionParams::error_correlation`],
//! default [`DEFAULT_ERROR_CORRELATION`]; 0 gives the paper's filter) and an
//! inferred one never below `σ²` (ρ = 1), and neither ever above the
//! predicted `σ̂²`.
//!
//! # Visibility clearing
//! A return at `p` seen from the sensor at `o` says that nothing stood on the
//! segment `o → p`. Where that segment passes over a map cell lower than the
//! cell's fused elevation, by more than [`FusionParams::clearing_margin_m`]
//! and [`FusionParams::clearing_sigmas`] stddevs, what was mapped there is
//! gone: the cell's estimates are dropped (evidence layers kept) before this
//! scan's prediction is fused, so the prediction fills it afresh. This is
//! elevation_mapping's 2.5-D ray casting. Rays are taken per map cell, not
//! per return: of the returns that end in one cell (or leave the window
//! through it) only the lowest counts, which clears the most, so a
//! 110k-point frame gives a few thousand rays; and they are not walked cell
//! by cell but binned by direction and distance, each cell reading the
//! steepest ray that reaches past it ([`crate::visibility`]). The last
//! [`CLEARING_END_CELLS`] cells before a hit are not cleared: the hit surface
//! itself may reach into them.
//!
//! # Pose uncertainty
//! With a [`PoseCovariance`] the heights' measurement variance of each cell
//! grows by the height error the pose's uncertainty puts there (position z,
//! attitude times distance from the sensor; see
//! [`crate::pose_covariance`]).

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::grid::GridSpec;
use crate::pose_covariance::PoseCovariance;
use nalgebra::Isometry3;

pub use params::{
    CLEARING_END_CELLS, DEFAULT_CLEARING_MARGIN_M, DEFAULT_CLEARING_SIGMAS,
    DEFAULT_ERROR_CORRELATION, DEFAULT_INNOVATION_GATE, DEFAULT_OBSERVED_HOLD_S,
    DEFAULT_PROCESS_NOISE, FusionParams, MAX_RAYS,
};

mod kernels;
mod params;
pub mod region;
pub mod tiles;

use kernels::*;

/// Seconds a cell's variances have grown by the process noise: from its
/// update at `updated_ns` to `now_ns` (0 when the update is later).
fn grown_s(now_ns: u64, updated_ns: u64) -> f32 {
    now_ns.saturating_sub(updated_ns) as f32 * 1e-9
}

/// Returns of one scan for visibility clearing: points in the sensor frame
/// and the sensor's pose in the world.
#[derive(Debug, Clone, Copy)]
pub struct Rays<'a> {
    /// `world_from_sensor` at the scan.
    pub world_from_sensor: Isometry3<f64>,
    /// The returns, sensor frame, m (at most [`MAX_RAYS`]; non-finite
    /// points are skipped).
    pub points_sensor_m: &'a [[f32; 3]],
}

/// One scan's evidence for [`FusedMap::fuse`].
#[derive(Debug, Clone, Copy)]
pub struct ScanUpdate<'a> {
    /// The prediction on its grid in `G`; its `observed` mask marks the
    /// cells that had points (measured), the rest are inferred.
    pub prediction: &'a FeatureMap,
    /// Pose of `G` in the world.
    pub world_from_grid: Isometry3<f64>,
    /// The scan's stamp, ns (the robot's clock; the process noise counts
    /// from it). A stamp before the map's latest counts as no time passed.
    pub stamp_ns: u64,
    /// The returns, for visibility clearing; `None`: no clearing.
    pub rays: Option<Rays<'a>>,
    /// The pose's uncertainty (of `world_from_sensor`, whose position is
    /// `sensor_xy_m`); `None`: exact.
    pub pose_covariance: Option<PoseCovariance>,
    /// Where the sensor is (world x, y, m), for the pose covariance's
    /// height error; the grid's origin when `None`.
    pub sensor_xy_m: Option<[f64; 2]>,
}

impl<'a> ScanUpdate<'a> {
    /// A scan with only a prediction and its pose (no rays, exact pose).
    pub fn new(prediction: &'a FeatureMap, world_from_grid: Isometry3<f64>, stamp_ns: u64) -> Self {
        Self {
            prediction,
            world_from_grid,
            stamp_ns,
            rays: None,
            pose_covariance: None,
            sensor_xy_m: None,
        }
    }
}

/// Counts of one update, for logs and metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuseStats {
    /// Map cells that received at least one feature.
    pub cells_updated: usize,
    /// Map cells that were unobserved before this update and are not now.
    pub cells_new: usize,
    /// Map cells with points in this scan.
    pub cells_measured: usize,
    /// Cell-features re-initialised by the innovation test.
    pub reinitialised: usize,
    /// Map cells cleared by visibility (rays passing below them).
    pub cells_cleared: usize,
    /// Rays traced for clearing (one per end cell).
    pub rays_traced: usize,
}

/// A robot-centric, world-aligned map of fused feature estimates.
#[derive(Debug, Clone)]
pub struct FusedMap {
    /// The map's grid in the world frame; its centre follows the robot.
    grid: GridSpec,
    /// Fused means, feature-major; each layer is a ring buffer (see
    /// `origin`); NaN unobserved.
    mean: Vec<f32>,
    /// Fused variances, same layout, as of `updated_ns`; +inf unobserved.
    var: Vec<f32>,
    /// Per cell: how many predictions have been fused into it (same ring).
    count: Vec<u32>,
    /// Per cell: stamp (ns) of the latest update (the variances hold the
    /// process noise up to it).
    updated_ns: Vec<u64>,
    /// Per cell: stamp (ns) of the latest scan with points in it; 0 never.
    last_seen_ns: Vec<u64>,
    /// Per cell: scans with points in it.
    seen_count: Vec<u32>,
    /// Where map cell `(r, c)` is stored: at row `(r + origin[0]) % n`,
    /// column `(c + origin[1]) % n` of each `n x n` layer.
    origin: [usize; 2],
    /// Stamp of the latest fused scan, ns: the map's clock.
    stamp_ns: u64,
    /// The filter's settings.
    params: FusionParams,
    /// Per-update buffers, kept between updates (no allocation per update).
    scratch: Scratch,
    /// What scrolled out of the window ([`tiles`]).
    tiles: tiles::TileStore,
}

/// A [`FusedMap`]'s filter state in the grid's row-major order
/// ([`FusedMap::to_parts`], [`FusedMap::from_parts`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FusedParts {
    /// The map's grid in the world frame, centre included.
    pub grid: GridSpec,
    /// Fused means, feature-major (`[feature][row][col]`); NaN unobserved.
    pub mean: Vec<f32>,
    /// Fused variances (not stddevs) as of `updated_ns`, same layout; +inf
    /// unobserved.
    pub var: Vec<f32>,
    /// Predictions fused per cell (`[row][col]`).
    pub count: Vec<u32>,
    /// Per cell: stamp of its latest update, ns.
    pub updated_ns: Vec<u64>,
    /// Per cell: stamp of the latest scan with points in it, ns; 0 never.
    pub last_seen_ns: Vec<u64>,
    /// Per cell: scans with points in it.
    pub seen_count: Vec<u32>,
    /// Stamp of the latest fused scan, ns.
    pub stamp_ns: u64,
    /// The variance floor's error correlation (the other settings come from
    /// the configuration).
    pub error_correlation: f32,
}

/// Buffers of one [`FusedMap::fuse`], kept between updates.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Per map cell: index of the prediction cell under its centre, or the
    /// prediction's cell count when it is off the prediction. Only written
    /// (and read) inside `spans`.
    source: Vec<u32>,
    /// Per map row: the columns `[start, end)` that may lie over the
    /// prediction, a conservative superset; the others are left alone.
    spans: Vec<(usize, usize)>,
    /// Per map cell (inside `spans`): world z of the grid-frame origin of
    /// the prediction cell under it (for heights, `z_world = z_offset + r22 h`).
    z_offset: Vec<f32>,
    /// Per map cell (inside `spans`): the prediction cell under it had
    /// points (1) or not (0).
    measured: Vec<u8>,
    /// Per map cell (inside `spans`): extra height variance from the pose's
    /// covariance, m².
    height_var: Vec<f32>,
    /// Per cell (storage order): seconds since its last update, for the
    /// cells under the prediction (0 elsewhere).
    grow_s: Vec<f32>,
    /// Per cell (storage order): measured within the hold before this scan.
    held: Vec<u8>,
    /// One map row's gathered pairs.
    row: Vec<[f32; 2]>,
    /// Per map cell (storage order): did any feature fuse.
    updated: Vec<bool>,
    /// Per map cell (storage order): lowest ray end height in the cell, or
    /// +inf.
    ray_end_z: Vec<f32>,
    /// Per cell (storage order): a ray lower than this clears it, m (NaN:
    /// unobserved, never cleared).
    clear_below_z: Vec<f32>,
    /// Per return: the storage index of the cell its ray ends in (u32::MAX:
    /// none) and its height there, m.
    ray_hits: Vec<(u32, f32)>,
    /// The polar clearing's tables.
    clearing: crate::visibility::Clearing,
}

impl FusedMap {
    /// An empty map shaped like `grid` (its centre is ignored: the map starts
    /// at the world origin and follows [`FusedMap::recentre`]), with the
    /// default [`FusionParams`].
    pub fn new(grid: GridSpec) -> Result<Self> {
        let cells = grid.cell_count();
        Ok(Self {
            grid: grid.centred_at([0.0, 0.0])?,
            mean: vec![f32::NAN; FEATURE_COUNT * cells],
            var: vec![f32::INFINITY; FEATURE_COUNT * cells],
            count: vec![0; cells],
            updated_ns: vec![0; cells],
            last_seen_ns: vec![0; cells],
            seen_count: vec![0; cells],
            origin: [0, 0],
            stamp_ns: 0,
            params: FusionParams::default(),
            scratch: Scratch::default(),
            tiles: tiles::TileStore::default(),
        })
    }

    /// Sets the filter's settings, checked by [`FusionParams::validate`].
    pub fn set_params(&mut self, params: FusionParams) -> Result<()> {
        params.validate()?;
        self.params = params;
        Ok(())
    }

    /// The filter's settings.
    pub fn params(&self) -> &FusionParams {
        &self.params
    }

    /// Sets the assumed correlation `ρ` of successive predictions' errors
    /// (module doc): a measured update never takes the variance below `ρ σ²`
    /// of the prediction being fused. `ρ` must lie in [0, 1]; 0 is the
    /// paper's filter, 1 never lets a map be surer than its latest
    /// prediction.
    pub fn set_error_correlation(&mut self, rho: f32) -> Result<()> {
        self.set_params(FusionParams {
            error_correlation: rho,
            ..self.params
        })
    }

    /// The assumed correlation of successive predictions' errors.
    pub fn error_correlation(&self) -> f32 {
        self.params.error_correlation
    }

    /// The map's current grid (world frame).
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Stamp of the latest fused scan, ns (0 before any).
    pub fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }

    /// Per cell, in the grid's row-major order: number of predictions fused
    /// into it.
    pub fn counts(&self) -> Vec<u32> {
        self.unrolled(&self.count)
    }

    /// Per cell, in the grid's row-major order: stamp (ns, the robot's
    /// clock) of the latest scan with points in the cell; 0 never.
    pub fn last_seen_ns(&self) -> Vec<u64> {
        self.unrolled(&self.last_seen_ns)
    }

    /// Per cell, in the grid's row-major order: how many scans had points
    /// in the cell.
    pub fn seen_counts(&self) -> Vec<u32> {
        self.unrolled(&self.seen_count)
    }

    /// One per-cell layer unrolled into row-major grid order.
    fn unrolled<T: Copy>(&self, layer: &[T]) -> Vec<T> {
        let mut out = Vec::with_capacity(layer.len());
        self.unroll_into(layer, &mut out);
        out
    }

    /// Variance of storage cell `j` of layer `k` grown to the map's stamp.
    fn var_now(&self, k: usize, j: usize) -> f32 {
        let cells = self.grid.cell_count();
        let dt = grown_s(self.stamp_ns, self.updated_ns[j]);
        self.var[k * cells + j] + self.params.process_noise[k] * dt
    }

    /// Fused means and stddevs as a probabilistic [`FeatureMap`] on the world
    /// grid, stddevs grown by the process noise up to the map's stamp;
    /// `observed` marks cells that ever had points.
    pub fn snapshot(&self) -> FeatureMap {
        let cells = self.grid.cell_count();
        // seconds each cell's variances have grown since its update, once
        // for all seven layers
        let grow_s: Vec<f32> = self
            .updated_ns
            .iter()
            .map(|&u| grown_s(self.stamp_ns, u))
            .collect();
        let mut mean = Vec::with_capacity(self.mean.len());
        let mut stddev = Vec::with_capacity(self.var.len());
        let mut grown = vec![0.0f32; cells];
        for k in 0..FEATURE_COUNT {
            let layer = k * cells..(k + 1) * cells;
            self.unroll_into(&self.mean[layer.clone()], &mut mean);
            let q = self.params.process_noise[k];
            for ((g, &var), &dt) in grown.iter_mut().zip(&self.var[layer]).zip(&grow_s) {
                let v = var + q * dt;
                *g = if v.is_finite() { v.sqrt() } else { f32::NAN };
            }
            self.unroll_into(&grown, &mut stddev);
        }
        FeatureMap {
            grid: self.grid,
            mean,
            stddev: Some(stddev),
            observed: self.seen_counts().iter().map(|&c| c > 0).collect(),
        }
    }

    /// Appends one ring-buffer layer to `out` in row-major grid order.
    fn unroll_into<T: Copy>(&self, layer: &[T], out: &mut Vec<T>) {
        let n = self.grid.cells_per_side;
        let [o_r, o_c] = self.origin;
        for r in 0..n {
            let row = &layer[(r + o_r) % n * n..][..n];
            out.extend_from_slice(&row[o_c..]);
            out.extend_from_slice(&row[..o_c]);
        }
    }

    /// Storage index of map cell `(r, c)` in a layer.
    fn storage_index(&self, r: usize, c: usize) -> usize {
        let n = self.grid.cells_per_side;
        (r + self.origin[0]) % n * n + (c + self.origin[1]) % n
    }

    /// Scrolls the window so that it is centred on the cell holding
    /// `robot_xy_m` (world frame, metres). Returns the shift in whole cells
    /// along x and y. Cells leaving the window are dropped, entering cells
    /// start unobserved.
    pub fn recentre(&mut self, robot_xy_m: [f64; 2]) -> Result<(i64, i64)> {
        if !(robot_xy_m[0].is_finite() && robot_xy_m[1].is_finite()) {
            return Err(Error::invalid("pose.translation", "must be finite"));
        }
        let s = self.grid.cell_size_m;
        let (old, new) = (self.centre_cells(), self.whole_cells(robot_xy_m));
        let (kx, ky) = (new[0] - old[0], new[1] - old[1]);
        if kx == 0 && ky == 0 {
            return Ok((0, 0));
        }
        let n = self.grid.cells_per_side;
        // the cells that leave go to their tiles (tiles.rs): old (r, c)
        // leaves when r + kx or c + ky falls outside [0, n)
        let leaves = |v: usize, k: i64| !(0..n as i64).contains(&(v as i64 + k));
        self.for_edge_cells(
            |r| leaves(r, kx),
            |c| leaves(c, ky),
            |m, r, c| m.stow_cell(old, r, c),
        );
        self.grid.centre_xy_m = [new[0] as f64 * s, new[1] as f64 * s];
        let enters = |v: usize, k: i64| !(0..n as i64).contains(&(v as i64 - k));
        // New cell (r, c) shows world cell of old (r - kx, c - ky): moving +x
        // shifts content towards higher rows. In storage nothing moves: the
        // origin moves by (-kx, -ky) and the cells that enter are cleared.
        if kx.unsigned_abs() >= n as u64 || ky.unsigned_abs() >= n as u64 {
            self.mean.fill(f32::NAN);
            self.var.fill(f32::INFINITY);
            self.count.fill(0);
            self.updated_ns.fill(0);
            self.last_seen_ns.fill(0);
            self.seen_count.fill(0);
            self.unstow_entering(new, |_| true, |_| true);
            self.tiles.evict();
            return Ok((kx, ky));
        }
        let ni = n as i64;
        self.origin = [
            (self.origin[0] as i64 - kx).rem_euclid(ni) as usize,
            (self.origin[1] as i64 - ky).rem_euclid(ni) as usize,
        ];
        // entering rows: r - kx outside [0, n); the same for columns
        let entering = |k: i64| {
            if k >= 0 {
                0..k as usize
            } else {
                n - k.unsigned_abs() as usize..n
            }
        };
        for r in entering(kx) {
            let start = (r + self.origin[0]) % n * n;
            self.clear_cells(start..start + n, true);
        }
        for c in entering(ky) {
            let col = (c + self.origin[1]) % n;
            self.clear_cells((col..n * n).step_by(n), true);
        }
        self.unstow_entering(new, |r| enters(r, kx), |c| enters(c, ky));
        self.tiles.evict();
        Ok((kx, ky))
    }

    /// Takes the window's entering cells (whole rows `row(r)`, whole
    /// columns `col(c)`) from their tiles.
    fn unstow_entering(
        &mut self,
        centre: [i64; 2],
        row: impl Fn(usize) -> bool,
        col: impl Fn(usize) -> bool,
    ) {
        if self.tiles.is_empty() {
            return;
        }
        self.for_edge_cells(row, col, |m, r, c| m.unstow_cell(centre, r, c));
    }

    /// Calls `f` once on every cell of the rows `row(r)` and the columns
    /// `col(c)` (the cells a scroll makes leave or enter), in O(n) plus the
    /// cells visited.
    fn for_edge_cells(
        &mut self,
        row: impl Fn(usize) -> bool,
        col: impl Fn(usize) -> bool,
        mut f: impl FnMut(&mut Self, usize, usize),
    ) {
        let n = self.grid.cells_per_side;
        let rows: Vec<bool> = (0..n).map(&row).collect();
        for r in (0..n).filter(|&r| rows[r]) {
            for c in 0..n {
                f(self, r, c);
            }
        }
        for c in (0..n).filter(|&c| col(c)) {
            for r in (0..n).filter(|&r| !rows[r]) {
                f(self, r, c);
            }
        }
    }

    /// Makes the cells at storage indices `cells` unobserved in every layer;
    /// with `evidence`, their evidence layers are reset too (cells entering
    /// the window), without it kept (cells cleared by visibility).
    fn clear_cells(&mut self, cells: impl Iterator<Item = usize> + Clone, evidence: bool) {
        let per_layer = self.grid.cell_count();
        for k in 0..FEATURE_COUNT {
            let mean = &mut self.mean[k * per_layer..(k + 1) * per_layer];
            let var = &mut self.var[k * per_layer..(k + 1) * per_layer];
            for i in cells.clone() {
                mean[i] = f32::NAN;
                var[i] = f32::INFINITY;
            }
        }
        for i in cells {
            self.count[i] = 0;
            self.updated_ns[i] = 0;
            if evidence {
                self.last_seen_ns[i] = 0;
                self.seen_count[i] = 0;
            }
        }
    }

    /// Fuses one scan (module doc): the map is recentred on the pose's
    /// position, cells that the rays show empty are cleared, then the
    /// prediction is fused.
    pub fn fuse(&mut self, scan: &ScanUpdate) -> Result<FuseStats> {
        let prediction = scan.prediction;
        prediction.validate()?;
        let Some(pred_std) = prediction.stddev.as_deref() else {
            return Err(Error::invalid(
                "stddev",
                "fusion needs a probabilistic map (means and stddevs); this map has no stddev layers",
            ));
        };
        if let Some(rays) = &scan.rays
            && rays.points_sensor_m.len() > MAX_RAYS
        {
            return Err(Error::invalid(
                "rays",
                format!(
                    "{} returns, at most {MAX_RAYS} are traced",
                    rays.points_sensor_m.len()
                ),
            ));
        }
        let world_from_grid = &scan.world_from_grid;
        let t = world_from_grid.translation.vector;
        self.recentre([t.x, t.y])?;
        // the map's clock never goes back: a late scan counts as no time passed
        let stamp_ns = scan.stamp_ns.max(self.stamp_ns);
        let mut stats = FuseStats::default();
        if self.params.clearing
            && let Some(rays) = &scan.rays
        {
            let (traced, cleared) = self.clear_by_rays(rays);
            stats.rays_traced = traced;
            stats.cells_cleared = cleared;
        }
        let (_, _, yaw) = world_from_grid.rotation.euler_angles();
        let (sin, cos) = yaw.sin_cos();
        // Height transform: z_world = t_z + r20 x + r21 y + r22 h in grid coords.
        let rot = world_from_grid.rotation.to_rotation_matrix();
        let (r20, r21, r22) = (rot[(2, 0)], rot[(2, 1)], rot[(2, 2)]);
        let pg = &prediction.grid;
        let n = self.grid.cells_per_side;
        let cells = n * n;
        let pcells = pg.cell_count();
        let Scratch {
            source,
            spans,
            z_offset,
            measured,
            height_var,
            grow_s,
            held,
            row,
            updated,
            ..
        } = &mut self.scratch;
        source.resize(cells, 0);
        spans.resize(n, (0, 0));
        z_offset.resize(cells, 0.0);
        measured.resize(cells, 0);
        height_var.clear();
        height_var.resize(cells, 0.0);
        grow_s.clear();
        grow_s.resize(cells, 0.0);
        held.clear();
        held.resize(cells, 0);
        row.resize(n, [0.0; 2]);
        updated.clear();
        updated.resize(cells, false);
        let lookup = Lookup {
            n,
            map_top_left: [
                self.grid.cell_centre(0, 0)[0] - t.x,
                self.grid.cell_centre(0, 0)[1] - t.y,
            ],
            map_cell_m: self.grid.cell_size_m,
            cos_sin: [cos, sin],
            pred_top_left: [
                pg.centre_xy_m[0] + 0.5 * pg.extent_m(),
                pg.centre_xy_m[1] + 0.5 * pg.extent_m(),
            ],
            pred_cell_m: pg.cell_size_m,
            pred_n: pg.cells_per_side,
            height: [t.z, r20, r21],
        };
        // Pass 1, per map cell: the prediction cell under its centre and the
        // world height of that cell's grid-frame origin.
        lookup.fill(source, spans, z_offset);
        // Per map cell under the prediction: measured or inferred, the
        // pose's height variance, the time since its last update, whether a
        // recent measurement holds it.
        let hold_ns = (f64::from(self.params.observed_hold_s) * 1e9) as u64;
        let coeffs = scan
            .pose_covariance
            .map(|c| c.height_variance_coefficients());
        let sensor = scan.sensor_xy_m.unwrap_or([t.x, t.y]);
        let [o_r, o_c] = self.origin;
        for (r, &(c0, c1)) in spans.iter().enumerate() {
            let storage_row = wrap_index(r + o_r, n) * n;
            for c in c0..c1 {
                let i = r * n + c;
                let j = source[i] as usize;
                if j >= pcells {
                    continue;
                }
                measured[i] = u8::from(prediction.observed[j]);
                if let Some([k0, kx, ky, kxx, kyy, kxy]) = coeffs {
                    let [x, y] = self.grid.cell_centre(r, c);
                    let (dx, dy) = (x - sensor[0], y - sensor[1]);
                    height_var[i] =
                        (k0 + kx * dx + ky * dy + kxx * dx * dx + kyy * dy * dy + kxy * dx * dy)
                            .max(0.0) as f32;
                }
                let s = storage_row + wrap_index(c + o_c, n);
                let seen = self.last_seen_ns[s];
                held[s] =
                    u8::from(self.seen_count[s] > 0 && stamp_ns.saturating_sub(seen) <= hold_ns);
                grow_s[s] = grown_s(stamp_ns, self.updated_ns[s]);
            }
        }
        // Pass 2, per feature and map row: gather the prediction under the
        // row's cells and fuse.
        let placement = Placement {
            source,
            spans,
            z_offset,
            measured,
            height_var,
        };
        let mut reinitialised = 0;
        for f in Feature::ALL {
            let k = f.index();
            let layer = Layer {
                mean: &prediction.mean[k * pcells..(k + 1) * pcells],
                stddev: &pred_std[k * pcells..(k + 1) * pcells],
                height: f.is_height().then_some(r22 as f32),
            };
            let state = State {
                n,
                rule: Rule {
                    rho: self.params.error_correlation,
                    q: self.params.process_noise[k],
                    gate2: self.params.innovation_gate * self.params.innovation_gate,
                },
                origin: self.origin,
                mean: &mut self.mean[k * cells..(k + 1) * cells],
                var: &mut self.var[k * cells..(k + 1) * cells],
                grow_s,
                held,
                updated,
                row,
            };
            reinitialised += update_layer(state, &layer, &placement);
        }
        stats.reinitialised = reinitialised;
        // bookkeeping per cell under the prediction (storage order)
        for (r, &(c0, c1)) in spans.iter().enumerate() {
            let storage_row = wrap_index(r + o_r, n) * n;
            for c in c0..c1 {
                let i = r * n + c;
                if source[i] as usize >= pcells {
                    continue;
                }
                let s = storage_row + wrap_index(c + o_c, n);
                self.updated_ns[s] = stamp_ns;
                if measured[i] != 0 {
                    self.last_seen_ns[s] = stamp_ns;
                    self.seen_count[s] = self.seen_count[s].saturating_add(1);
                    stats.cells_measured += 1;
                }
            }
        }
        // branch-free, so that it vectorises
        for (count, &u) in self.count.iter_mut().zip(updated.iter()) {
            stats.cells_new += usize::from(u & (*count == 0));
            stats.cells_updated += usize::from(u);
            *count += u32::from(u);
        }
        self.stamp_ns = stamp_ns;
        Ok(stats)
    }

    /// Visibility clearing (module doc): per map cell where returns end (or
    /// leave the window), the lowest of them is a ray from the sensor; the
    /// cells a ray passes below by more than the margin lose their
    /// estimates ([`crate::visibility`]). Returns the rays (end cells) used
    /// and the cells cleared.
    fn clear_by_rays(&mut self, rays: &Rays) -> (usize, usize) {
        let n = self.grid.cells_per_side;
        let cells = n * n;
        let s = self.grid.cell_size_m;
        let o = rays.world_from_sensor.translation.vector;
        let (ox, oy, oz) = (o.x, o.y, o.z);
        // the map's front-left corner (world): row 0 is the largest x
        let top = self.grid.centre_xy_m[0] + 0.5 * self.grid.extent_m();
        let left = self.grid.centre_xy_m[1] + 0.5 * self.grid.extent_m();
        // fractional (row, col) of a world point
        let frac = |x: f64, y: f64| ((top - x) / s, (left - y) / s);
        let (fr0, fc0) = frac(ox, oy);
        let nf = n as f64;
        let inside = |fr: f64, fc: f64| fr >= 0.0 && fc >= 0.0 && fr < nf && fc < nf;
        if !inside(fr0, fc0) {
            return (0, 0);
        }
        // sensor frame -> (fractional row, fractional column, world z): the
        // pose and the cell lookup folded into one affine map, in f32
        // (a point 200 m out is 4,000 cells: well within f32's precision)
        let m = rays.world_from_sensor.to_homogeneous();
        let affine = |k: usize, scale: f64, offset: f64| -> [f32; 4] {
            [
                (scale * m[(k, 0)]) as f32,
                (scale * m[(k, 1)]) as f32,
                (scale * m[(k, 2)]) as f32,
                (offset + scale * m[(k, 3)]) as f32,
            ]
        };
        let ar = affine(0, -1.0 / s, top / s);
        let ac = affine(1, -1.0 / s, left / s);
        let az = affine(2, 1.0, 0.0);
        let (fr0f, fc0f, ozf) = (fr0 as f32, fc0 as f32, oz as f32);
        // a hair inside the far edges, so that truncation stays in the window
        let (hi, lo) = (n as f32 - 1e-3, 1e-3f32);
        let ends = &mut self.scratch.ray_end_z;
        ends.clear();
        ends.resize(cells, f32::INFINITY);
        let [o_r, o_c] = self.origin;
        // where each return's ray ends in the window: the return itself, or
        // where the ray leaves the window (t < 1 along it) at its height
        // there. Branch-free (returns inside and outside the window are
        // mixed at random in a scan), so that it vectorises; then a scatter
        // keeps the lowest end per cell.
        let hits = &mut self.scratch.ray_hits;
        hits.clear();
        hits.resize(rays.points_sensor_m.len(), (u32::MAX, 0.0));
        crate::simd::with_avx512f(RayEnds {
            points: rays.points_sensor_m,
            to_cell: [ar, ac, az],
            sensor: [fr0f, fc0f, ozf],
            edges: [lo, hi],
            n: n as u32,
            origin: [o_r as u32, o_c as u32],
            out: hits,
        });
        let fmin = |a: f32, b: f32| if a < b { a } else { b };
        for &(j, z) in hits.iter() {
            if let Some(e) = ends.get_mut(j as usize) {
                *e = fmin(*e, z);
            }
        }
        let k_el = Feature::Elevation.index();
        let margin = self.params.clearing_margin_m;
        let sig = self.params.clearing_sigmas;
        // per cell: the height a ray must pass below to clear it (NaN and
        // +inf give NaN: unobserved cells stay)
        let thr = &mut self.scratch.clear_below_z;
        thr.clear();
        thr.extend(
            self.mean[k_el * cells..(k_el + 1) * cells]
                .iter()
                .zip(&self.var[k_el * cells..(k_el + 1) * cells])
                .map(|(&m, &v)| {
                    let t = m - margin.max(sig * v.sqrt());
                    if t.is_finite() { t } else { f32::NAN }
                }),
        );
        let mut clear = std::mem::take(&mut self.scratch.updated);
        clear.clear();
        clear.resize(cells, false);
        // storage offsets of map rows and columns (no division per cell)
        let row_at: Vec<usize> = (0..n).map(|r| wrap_index(r + o_r, n) * n).collect();
        let col_at: Vec<usize> = (0..n).map(|c| wrap_index(c + o_c, n)).collect();
        let traced = self.scratch.clearing.clear(
            &crate::visibility::Scan {
                n,
                sensor_cell: (fr0 as usize, fc0 as usize),
                sensor_z_m: oz as f32,
                row_at: &row_at,
                col_at: &col_at,
                end_z_m: &self.scratch.ray_end_z,
                threshold_m: &self.scratch.clear_below_z,
                skip_end_cells: CLEARING_END_CELLS,
            },
            &mut clear,
        );
        let cleared: Vec<usize> = (0..cells).filter(|&j| clear[j]).collect();
        self.scratch.updated = clear;
        let count = cleared.len();
        self.clear_cells(cleared.into_iter(), false);
        (traced, count)
    }

    /// The map's whole filter state in the grid's row-major order (the ring
    /// buffers unrolled, so the storage origin is not part of it): what
    /// [`FusedMap::from_parts`] needs to continue fusing exactly where this
    /// map is (checkpoints, `crate::fused_file`).
    pub fn to_parts(&self) -> FusedParts {
        let cells = self.grid.cell_count();
        let mut mean = Vec::with_capacity(self.mean.len());
        let mut var = Vec::with_capacity(self.var.len());
        for k in 0..FEATURE_COUNT {
            self.unroll_into(&self.mean[k * cells..(k + 1) * cells], &mut mean);
            self.unroll_into(&self.var[k * cells..(k + 1) * cells], &mut var);
        }
        FusedParts {
            grid: self.grid,
            mean,
            var,
            count: self.counts(),
            updated_ns: self.unrolled(&self.updated_ns),
            last_seen_ns: self.last_seen_ns(),
            seen_count: self.seen_counts(),
            stamp_ns: self.stamp_ns,
            error_correlation: self.params.error_correlation,
        }
    }

    /// A map from [`FusedMap::to_parts`]' state, checked: the grid, the
    /// layer lengths, the error correlation, variances `+inf` (unobserved)
    /// or finite and `>= 0` with a finite mean, unobserved in every layer
    /// where the count is 0, no stamp after the map's. The result fuses bit
    /// for bit as the map the parts came from (with the same settings:
    /// [`FusedMap::set_params`] sets the others).
    pub fn from_parts(parts: FusedParts) -> Result<Self> {
        let FusedParts {
            grid,
            mean,
            var,
            count,
            updated_ns,
            last_seen_ns,
            seen_count,
            stamp_ns,
            error_correlation,
        } = parts;
        let cells = grid.cell_count();
        if mean.len() != FEATURE_COUNT * cells
            || var.len() != FEATURE_COUNT * cells
            || count.len() != cells
            || updated_ns.len() != cells
            || last_seen_ns.len() != cells
            || seen_count.len() != cells
        {
            return Err(Error::invalid(
                "fused.layers",
                format!(
                    "a {n} x {n} map needs {} means and variances and {cells} counts, update and seen stamps and seen counts, got {}, {}, {}, {}, {} and {}",
                    FEATURE_COUNT * cells,
                    mean.len(),
                    var.len(),
                    count.len(),
                    updated_ns.len(),
                    last_seen_ns.len(),
                    seen_count.len(),
                    n = grid.cells_per_side
                ),
            ));
        }
        for (i, (&m, &v)) in mean.iter().zip(&var).enumerate() {
            let unobserved = v == f32::INFINITY && m.is_nan();
            let observed = v.is_finite() && v >= 0.0 && m.is_finite() && count[i % cells] > 0;
            if !(unobserved || observed) {
                return Err(Error::invalid(
                    "fused.var",
                    format!(
                        "layer {}, cell {}: mean {m} and variance {v} (count {}) are neither unobserved (NaN, +inf) nor an estimate (finite, variance >= 0, count > 0)",
                        i / cells,
                        i % cells,
                        count[i % cells]
                    ),
                ));
            }
        }
        if let Some(i) =
            (0..cells).find(|&i| updated_ns[i] > stamp_ns || last_seen_ns[i] > stamp_ns)
        {
            return Err(Error::invalid(
                "fused.stamps",
                format!(
                    "cell {i}: updated at {} ns or seen at {} ns, after the map's stamp {stamp_ns} ns",
                    updated_ns[i], last_seen_ns[i]
                ),
            ));
        }
        let mut map = Self {
            grid,
            mean,
            var,
            count,
            updated_ns,
            last_seen_ns,
            seen_count,
            origin: [0, 0],
            stamp_ns,
            params: FusionParams::default(),
            scratch: Scratch::default(),
            tiles: tiles::TileStore::default(),
        };
        map.set_error_correlation(error_correlation)?;
        Ok(map)
    }

    /// The fused mean and stddev of `feature` at world point `(x, y)` (the
    /// stddev grown to the map's stamp), or `None` outside the window or
    /// where unobserved.
    pub fn value_at(&self, feature: Feature, world_xy_m: [f64; 2]) -> Option<(f32, f32)> {
        let (r, c) = self.grid.cell_of(world_xy_m[0], world_xy_m[1])?;
        let j = self.storage_index(r, c);
        let k = feature.index();
        let v = self.var_now(k, j);
        v.is_finite()
            .then(|| (self.mean[k * self.grid.cell_count() + j], v.sqrt()))
    }
}

#[cfg(test)]
mod tests;

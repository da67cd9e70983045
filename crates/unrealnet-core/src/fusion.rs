//! Fusion of feature predictions over time: the paper's per-cell, per-feature
//! one-dimensional Kalman filter (eq. kalman) on a robot-centric map.
//!
//! # The map
//! A [`FusedMap`] is a square grid in the world (odometry) frame, axis-aligned
//! with it and centred on the robot: when the robot moves, [`FusedMap::recentre`]
//! scrolls the window by whole cells (the centre snaps to a multiple of the
//! cell size, so world cells never straddle map cells). Cells that leave the
//! window are forgotten; cells that enter it start *unobserved*: NaN mean,
//! infinite variance, count 0. The layers are stored as 2-D ring buffers, so
//! a scroll only clears the rows and columns that enter instead of moving
//! every cell; [`FusedMap::snapshot`] and [`FusedMap::counts`] return the
//! map in the usual row-major order of its [`GridSpec`].
//!
//! # An update
//! [`FusedMap::fuse`] takes a prediction on a grid in the robot's
//! gravity-aligned frame `G` (x forward, y left, z up, levelled) and the pose
//! `world_from_grid`. Each map cell looks up the prediction cell under its
//! centre (nearest cell, using the pose's yaw and translation); heights
//! (`terrain`, `elevation`) are moved into the world frame with the full pose,
//! the other features are frame-independent. Then, for each feature with a
//! finite prediction `(μ, σ)`:
//!
//! * an unobserved cell takes `(μ, σ²)`;
//! * an observed one becomes `μ̂' = (μ̂ σ² + μ σ̂²) / (σ̂² + σ²)`,
//!   `σ̂'² = σ̂² σ² / (σ̂² + σ²)`.
//!
//! Variances therefore never grow, and equal-σ predictions converge to their
//! mean. Prediction cells with a NaN mean or a non-finite stddev are
//! skipped, so unobserved input never erases what the map knows.
//!
//! # Correlated errors: the variance floor
//! The update above assumes that each prediction's error is independent of
//! the map's. Predictions of consecutive scans are not: the same network
//! looks at nearly the same points of the same place, so most of its error
//! (a bias on a surface it misreads) repeats. If any two predictions' errors
//! have correlation `ρ`, the mean of `N` of them, each of variance `σ²`, has
//! variance `σ² (ρ + (1 - ρ) / N)`, which tends to `ρ σ²`, not to 0: the
//! plain filter, whose `σ̂²` shrinks as `σ² / N`, becomes overconfident
//! exactly where it has seen a place most often. So the fused variance is
//! never taken below `ρ σ²`, `σ²` being the variance of the prediction
//! being fused ([`FusedMap::set_error_correlation`], default
//! [`DEFAULT_ERROR_CORRELATION`]; 0 gives the paper's filter), and still
//! never above `σ̂²` (variances never grow). The mean update is unchanged.

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::grid::GridSpec;
use nalgebra::Isometry3;

/// Default correlation of the errors of successive predictions of one cell
/// (the variance floor of the module doc): 0.5, so fusing many scans of a
/// place shrinks its stddev by at most √2 below a single prediction's.
pub const DEFAULT_ERROR_CORRELATION: f32 = 0.5;

/// Counts of one update, for logs and metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuseStats {
    /// Map cells that received at least one feature.
    pub cells_updated: usize,
    /// Map cells that were unobserved before this update and are not now.
    pub cells_new: usize,
}

/// A robot-centric, world-aligned map of fused feature estimates.
#[derive(Debug, Clone)]
pub struct FusedMap {
    /// The map's grid in the world frame; its centre follows the robot.
    grid: GridSpec,
    /// Fused means, feature-major; each layer is a ring buffer (see
    /// `origin`); NaN unobserved.
    mean: Vec<f32>,
    /// Fused variances, same layout; +inf unobserved.
    var: Vec<f32>,
    /// Per cell: how many predictions have been fused into it (same ring).
    count: Vec<u32>,
    /// Where map cell `(r, c)` is stored: at row `(r + origin[0]) % n`,
    /// column `(c + origin[1]) % n` of each `n x n` layer.
    origin: [usize; 2],
    /// Correlation of successive predictions' errors, in [0, 1]: the fused
    /// variance never goes below this times the fused prediction's variance.
    error_correlation: f32,
    /// Per-update buffers, kept between updates (no allocation per update).
    scratch: Scratch,
}

/// A [`FusedMap`]'s filter state in the grid's row-major order
/// ([`FusedMap::to_parts`], [`FusedMap::from_parts`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FusedParts {
    /// The map's grid in the world frame, centre included.
    pub grid: GridSpec,
    /// Fused means, feature-major (`[feature][row][col]`); NaN unobserved.
    pub mean: Vec<f32>,
    /// Fused variances (not stddevs), same layout; +inf unobserved.
    pub var: Vec<f32>,
    /// Predictions fused per cell (`[row][col]`).
    pub count: Vec<u32>,
    /// The variance floor's error correlation.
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
    /// One map row's gathered pairs.
    row: Vec<[f32; 2]>,
    /// Per map cell (storage order): did any feature fuse.
    updated: Vec<bool>,
}

impl FusedMap {
    /// An empty map shaped like `grid` (its centre is ignored: the map starts
    /// at the world origin and follows [`FusedMap::recentre`]).
    pub fn new(grid: GridSpec) -> Result<Self> {
        grid.validate()?;
        let cells = grid.cell_count();
        Ok(Self {
            grid: grid.centred_at([0.0, 0.0]),
            mean: vec![f32::NAN; FEATURE_COUNT * cells],
            var: vec![f32::INFINITY; FEATURE_COUNT * cells],
            count: vec![0; cells],
            origin: [0, 0],
            error_correlation: DEFAULT_ERROR_CORRELATION,
            scratch: Scratch::default(),
        })
    }

    /// Sets the assumed correlation `ρ` of successive predictions' errors
    /// (module doc): the fused variance never goes below `ρ σ²` of the
    /// prediction being fused. `ρ` must lie in [0, 1]; 0 is the paper's
    /// filter, 1 never lets a map be surer than its latest prediction.
    pub fn set_error_correlation(&mut self, rho: f32) -> Result<()> {
        if !(0.0..=1.0).contains(&rho) {
            return Err(Error::invalid(
                "error_correlation",
                format!("must lie in [0, 1], got {rho}"),
            ));
        }
        self.error_correlation = rho;
        Ok(())
    }

    /// The assumed correlation of successive predictions' errors.
    pub fn error_correlation(&self) -> f32 {
        self.error_correlation
    }

    /// The map's current grid (world frame).
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Per cell, in the grid's row-major order: number of predictions fused
    /// into it.
    pub fn counts(&self) -> Vec<u32> {
        let mut counts = Vec::with_capacity(self.count.len());
        self.unroll_into(&self.count, &mut counts);
        counts
    }

    /// Fused means and stddevs as a probabilistic [`FeatureMap`] on the world
    /// grid; `observed` marks cells with at least one fused prediction.
    pub fn snapshot(&self) -> FeatureMap {
        let cells = self.grid.cell_count();
        let mut mean = Vec::with_capacity(self.mean.len());
        let mut stddev = Vec::with_capacity(self.var.len());
        for k in 0..FEATURE_COUNT {
            self.unroll_into(&self.mean[k * cells..(k + 1) * cells], &mut mean);
            self.unroll_into(&self.var[k * cells..(k + 1) * cells], &mut stddev);
        }
        for v in &mut stddev {
            *v = if v.is_finite() { v.sqrt() } else { f32::NAN };
        }
        FeatureMap {
            grid: self.grid,
            mean,
            stddev: Some(stddev),
            observed: self.counts().iter().map(|&c| c > 0).collect(),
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
        let old = [
            (self.grid.centre_xy_m[0] / s).round() as i64,
            (self.grid.centre_xy_m[1] / s).round() as i64,
        ];
        let new = [
            (robot_xy_m[0] / s).round() as i64,
            (robot_xy_m[1] / s).round() as i64,
        ];
        let (kx, ky) = (new[0] - old[0], new[1] - old[1]);
        if kx == 0 && ky == 0 {
            return Ok((0, 0));
        }
        self.grid.centre_xy_m = [new[0] as f64 * s, new[1] as f64 * s];
        // New cell (r, c) shows world cell of old (r - kx, c - ky): moving +x
        // shifts content towards higher rows. In storage nothing moves: the
        // origin moves by (-kx, -ky) and the cells that enter are cleared.
        let n = self.grid.cells_per_side;
        if kx.unsigned_abs() >= n as u64 || ky.unsigned_abs() >= n as u64 {
            self.mean.fill(f32::NAN);
            self.var.fill(f32::INFINITY);
            self.count.fill(0);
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
            self.clear_cells(start..start + n);
        }
        for c in entering(ky) {
            let col = (c + self.origin[1]) % n;
            self.clear_cells((col..n * n).step_by(n));
        }
        Ok((kx, ky))
    }

    /// Makes the cells at storage indices `cells` unobserved in every layer.
    fn clear_cells(&mut self, cells: impl Iterator<Item = usize> + Clone) {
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
        }
    }

    /// Fuses one probabilistic prediction, laid on a grid in frame `G`, with
    /// `world_from_grid` the pose of `G` in the world. The map is recentred on
    /// the pose's position first.
    pub fn fuse(
        &mut self,
        prediction: &FeatureMap,
        world_from_grid: &Isometry3<f64>,
    ) -> Result<FuseStats> {
        prediction.validate()?;
        let Some(pred_std) = prediction.stddev.as_deref() else {
            return Err(Error::invalid(
                "stddev",
                "fusion needs a probabilistic map (means and stddevs); this map has no stddev layers",
            ));
        };
        let t = world_from_grid.translation.vector;
        self.recentre([t.x, t.y])?;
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
            row,
            updated,
        } = &mut self.scratch;
        source.resize(cells, 0);
        spans.resize(n, (0, 0));
        z_offset.resize(cells, 0.0);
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
        // Pass 2, per feature and map row: gather the prediction under the
        // row's cells and fuse.
        let placement = Placement {
            source,
            spans,
            z_offset,
        };
        for f in Feature::ALL {
            let k = f.index();
            let layer = Layer {
                mean: &prediction.mean[k * pcells..(k + 1) * pcells],
                stddev: &pred_std[k * pcells..(k + 1) * pcells],
                height: f.is_height().then_some(r22 as f32),
            };
            let state = State {
                n,
                rho: self.error_correlation,
                origin: self.origin,
                mean: &mut self.mean[k * cells..(k + 1) * cells],
                var: &mut self.var[k * cells..(k + 1) * cells],
                updated,
                row,
            };
            update_layer(state, &layer, &placement);
        }
        let mut stats = FuseStats::default();
        // branch-free, so that it vectorises
        for (count, &u) in self.count.iter_mut().zip(updated.iter()) {
            stats.cells_new += usize::from(u & (*count == 0));
            stats.cells_updated += usize::from(u);
            *count += u32::from(u);
        }
        Ok(stats)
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
            error_correlation: self.error_correlation,
        }
    }

    /// A map from [`FusedMap::to_parts`]' state, checked: the grid, the
    /// layer lengths, the error correlation, variances `+inf` (unobserved)
    /// or finite and `>= 0` with a finite mean, and unobserved in every
    /// layer where the count is 0. The result fuses bit for bit as the map
    /// the parts came from.
    pub fn from_parts(parts: FusedParts) -> Result<Self> {
        let FusedParts {
            grid,
            mean,
            var,
            count,
            error_correlation,
        } = parts;
        grid.validate()?;
        let cells = grid.cell_count();
        if mean.len() != FEATURE_COUNT * cells
            || var.len() != FEATURE_COUNT * cells
            || count.len() != cells
        {
            return Err(Error::invalid(
                "fused.layers",
                format!(
                    "a {n} x {n} map needs {} means and variances and {cells} counts, got {}, {} and {}",
                    FEATURE_COUNT * cells,
                    mean.len(),
                    var.len(),
                    count.len(),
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
        let mut map = Self {
            grid,
            mean,
            var,
            count,
            origin: [0, 0],
            error_correlation: DEFAULT_ERROR_CORRELATION,
            scratch: Scratch::default(),
        };
        map.set_error_correlation(error_correlation)?;
        Ok(map)
    }

    /// The fused mean and stddev of `feature` at world point `(x, y)`, or
    /// `None` outside the window or where unobserved.
    pub fn value_at(&self, feature: Feature, world_xy_m: [f64; 2]) -> Option<(f32, f32)> {
        let (r, c) = self.grid.cell_of(world_xy_m[0], world_xy_m[1])?;
        let j = feature.index() * self.grid.cell_count() + self.storage_index(r, c);
        let v = self.var[j];
        v.is_finite().then(|| (self.mean[j], v.sqrt()))
    }
}

/// Where each map cell finds its prediction cell.
struct Lookup {
    /// Map cells per side.
    n: usize,
    /// Centre of map cell (0, 0) relative to the pose's position (world axes).
    map_top_left: [f64; 2],
    /// Map cell edge (m).
    map_cell_m: f64,
    /// Cosine and sine of the pose's yaw.
    cos_sin: [f64; 2],
    /// Front-left corner of the prediction grid (grid frame).
    pred_top_left: [f64; 2],
    /// Prediction cell edge (m) and cells per side.
    pred_cell_m: f64,
    pred_n: usize,
    /// `t_z, r20, r21` of the pose, for the world height of a grid point.
    height: [f64; 3],
}

/// [`Lookup::fill_portable`] as a [`crate::simd::Kernel`].
struct Fill<'a>(
    &'a Lookup,
    &'a mut [u32],
    &'a mut [(usize, usize)],
    &'a mut [f32],
);

impl crate::simd::Kernel for Fill<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        Lookup::fill_portable(self.0, self.1, self.2, self.3);
    }
}

impl Lookup {
    /// Fills `spans` and, inside them, `source` and `z_offset` (see
    /// [`Scratch`]).
    fn fill(&self, source: &mut [u32], spans: &mut [(usize, usize)], z_offset: &mut [f32]) {
        crate::simd::with_avx512f(Fill(self, source, spans, z_offset));
    }

    #[inline(always)]
    fn fill_portable(
        this: &Self,
        source: &mut [u32],
        spans: &mut [(usize, usize)],
        z_offset: &mut [f32],
    ) {
        let n = this.n;
        let [cos, sin] = this.cos_sin;
        let inv = 1.0 / this.pred_cell_m;
        let pn = this.pred_n as f64;
        let off = (this.pred_n * this.pred_n) as f64;
        let [tz, r20, r21] = this.height;
        let [tl_x, tl_y] = this.map_top_left;
        // one map cell along a row, in prediction cells
        let step = this.map_cell_m * inv;
        for (r, span) in spans.iter_mut().enumerate() {
            let dx = tl_x - r as f64 * this.map_cell_m;
            // Along the row, the prediction row and column coordinates are
            // affine in c: keep only the columns where both may be in range.
            let fr0 = (this.pred_top_left[0] - (cos * dx + sin * tl_y)) * inv;
            let fc0 = (this.pred_top_left[1] - (-sin * dx + cos * tl_y)) * inv;
            let (a0, a1) = columns_where(fr0, sin * step, pn, n);
            let (b0, b1) = columns_where(fc0, cos * step, pn, n);
            let (c0, c1) = (a0.max(b0), a1.min(b1));
            *span = if c0 < c1 { (c0, c1) } else { (0, 0) };
            let cells = r * n + span.0..r * n + span.1;
            let zo = &mut z_offset[cells.clone()];
            for (i, s) in source[cells].iter_mut().enumerate() {
                let dy = tl_y - (span.0 + i) as f64 * this.map_cell_m;
                let (xg, yg) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                let fr = (this.pred_top_left[0] - xg) * inv;
                let fc = (this.pred_top_left[1] - yg) * inv;
                let ok = fr >= 0.0 && fc >= 0.0 && fr < pn && fc < pn;
                let (pr, pc) = (fr.floor(), fc.floor());
                let j = if ok { pr * pn + pc } else { off };
                *s = whole_to_u32(j);
                let xc = this.pred_top_left[0] - (pr + 0.5) * this.pred_cell_m;
                let yc = this.pred_top_left[1] - (pc + 0.5) * this.pred_cell_m;
                zo[i] = (tz + r20 * xc + r21 * yc) as f32;
            }
        }
    }
}

/// `j` as a `u32`, for a whole number `j` in `[0, 2^32)` (here the cell
/// count or `pr * pn + pc` with `0 <= pr, pc < pn`, at most 8192²). Adding
/// 2^52 puts `j`'s bits at the bottom of the mantissa, exactly; unlike the
/// saturating `as` conversion this vectorises, and unlike
/// `to_int_unchecked` it needs no `unsafe`.
#[inline(always)]
fn whole_to_u32(j: f64) -> u32 {
    (j + 4_503_599_627_370_496.0).to_bits() as u32
}

/// The columns `c` of `[0, n)` where `0 <= v0 + dv * c < hi` may hold, as
/// `(start, end)`: a superset, widened well beyond floating-point rounding
/// (the exact test is made per cell).
fn columns_where(v0: f64, dv: f64, hi: f64, n: usize) -> (usize, usize) {
    // in units of prediction cells; rounding in the per-cell test is ~1e-12
    const MARGIN: f64 = 1e-6;
    if dv.abs() < 1e-12 {
        // at most 8192 * 1e-12 cells of change along the row
        let all = v0 >= -MARGIN && v0 < hi + MARGIN;
        return if all { (0, n) } else { (0, 0) };
    }
    let (a, b) = ((-MARGIN - v0) / dv, (hi + MARGIN - v0) / dv);
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    let nf = n as f64;
    let start = lo.floor().clamp(0.0, nf) as usize;
    let end = (hi.ceil() + 1.0).clamp(0.0, nf) as usize;
    (start, end)
}

/// One prediction layer.
struct Layer<'a> {
    /// Prediction means of the layer (prediction grid order).
    mean: &'a [f32],
    /// Prediction stddevs of the layer.
    stddev: &'a [f32],
    /// For heights: the pose's r22, so that `z_world = z_offset + r22 * h`.
    height: Option<f32>,
}

/// One layer of the map's state.
struct State<'a> {
    /// Map cells per side.
    n: usize,
    /// The variance floor's error correlation.
    rho: f32,
    /// The ring buffers' origin (see [`FusedMap`]).
    origin: [usize; 2],
    mean: &'a mut [f32],
    var: &'a mut [f32],
    /// Per map cell: did any feature fuse (shared by the layers).
    updated: &'a mut [bool],
    /// Buffer for one map row's gathered `(mean, stddev)` pairs.
    row: &'a mut [[f32; 2]],
}

/// Where the map's cells find the prediction (pass 1 of an update, see
/// [`Scratch`]).
struct Placement<'a> {
    source: &'a [u32],
    spans: &'a [(usize, usize)],
    z_offset: &'a [f32],
}

/// Per map row: gathers `layer` under the cells of the row's span and runs
/// the Kalman update there.
fn update_layer(state: State, layer: &Layer, placement: &Placement) {
    crate::simd::with_avx512f(UpdateLayer(state, layer, placement));
}

/// [`update_layer_portable`] as a [`crate::simd::Kernel`].
struct UpdateLayer<'a, 's>(State<'s>, &'a Layer<'a>, &'a Placement<'a>);

impl crate::simd::Kernel for UpdateLayer<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        update_layer_portable(self.0, self.1, self.2);
    }
}

#[inline(always)]
fn update_layer_portable(state: State, layer: &Layer, placement: &Placement) {
    let State {
        n,
        rho,
        origin: [o_r, o_c],
        mean,
        var,
        updated,
        row,
    } = state;
    let Placement {
        source,
        spans,
        z_offset,
    } = *placement;
    for (r, &(c0, c1)) in spans.iter().enumerate() {
        if c0 >= c1 {
            continue;
        }
        if let Some(&(p0, p1)) = spans.get(r + PREFETCH_ROWS) {
            let ahead = (r + PREFETCH_ROWS) * n;
            prefetch(layer.mean, layer.stddev, &source[ahead + p0..ahead + p1]);
        }
        let zv = &mut row[..c1 - c0];
        let cells = r * n + c0..r * n + c1;
        let height = layer.height.map(|r22| (&z_offset[cells.clone()], r22));
        gather_row(layer.mean, layer.stddev, &source[cells], height, zv);
        // map columns [c0, c1) lie at storage columns c + o_c, which wrap to
        // 0 at c = n - o_c: at most two contiguous pieces
        let start = (r + o_r) % n * n;
        let wrap = n - o_c;
        for (lo, hi) in [(c0, c1.min(wrap)), (c0.max(wrap), c1)] {
            if lo >= hi {
                continue;
            }
            let cells = start + (lo + o_c) % n..start + (lo + o_c) % n + (hi - lo);
            kalman_row(
                &mut mean[cells.clone()],
                &mut var[cells.clone()],
                &zv[lo - c0..hi - c0],
                &mut updated[cells],
                rho,
            );
        }
    }
}

/// How many map rows ahead [`prefetch`] asks for the prediction cells.
const PREFETCH_ROWS: usize = 3;

/// Asks the CPU to fetch the cache lines of `mean` and `stddev` that a
/// later [`gather_row`] over `idx` reads: the gathers walk the prediction
/// along rotated lines, which the hardware prefetchers do not follow.
/// Every 4th index is enough (a line holds 16 cells).
#[inline(always)]
fn prefetch(mean: &[f32], stddev: &[f32], idx: &[u32]) {
    for &j in idx.iter().step_by(4) {
        crate::simd::prefetch(mean, j as usize);
        crate::simd::prefetch(stddev, j as usize);
    }
}

/// `zv[i] = (mean[idx[i]], stddev[idx[i]])`, NaN where `idx[i]` is out of
/// range (off the prediction), heights moved into the world as
/// `z_offset[i] + r22 * h`. Scalar loads, kept outside the AVX-512 function
/// so that no vector gathers are emitted: those are several times slower on
/// CPUs with the Gather Data Sampling (Downfall) microcode fix. (The row
/// spans skip most off-prediction cells; the branch here is rarely taken.)
#[inline(never)]
fn gather_row(
    mean: &[f32],
    stddev: &[f32],
    idx: &[u32],
    height: Option<(&[f32], f32)>,
    zv: &mut [[f32; 2]],
) {
    let len = mean.len().min(stddev.len());
    let (mean, stddev) = (&mean[..len], &stddev[..len]);
    let at = |j: u32| {
        let j = j as usize;
        if j < len {
            [mean[j], stddev[j]]
        } else {
            [f32::NAN; 2]
        }
    };
    match height {
        None => {
            for (zv, &j) in zv.iter_mut().zip(idx) {
                *zv = at(j);
            }
        }
        Some((z_offset, r22)) => {
            for ((zv, &j), &zo) in zv.iter_mut().zip(idx).zip(z_offset) {
                let [h, s] = at(j);
                *zv = [zo + r22 * h, s];
            }
        }
    }
}

/// The Kalman update of one row segment, branch-free so that it vectorises:
/// cells with a finite measurement `(z, σ)` are fused, others keep their
/// state.
#[inline(always)]
fn kalman_row(mean: &mut [f32], var: &mut [f32], zv: &[[f32; 2]], updated: &mut [bool], rho: f32) {
    let n = mean.len();
    let (var, zv, updated) = (&mut var[..n], &zv[..n], &mut updated[..n]);
    for i in 0..n {
        let [z, s] = zv[i];
        let v = (s * s).max(1e-12);
        let (m_hat, v_hat) = (mean[i], var[i]);
        let valid = z.is_finite() & v.is_finite() & s.is_finite();
        let seen = v_hat.is_finite();
        // one division: gain = v̂ / (v̂ + v), v̂' = v̂ v / (v̂ + v) = gain v,
        // not below the correlation floor rho v, and capped by both
        // variances so neither rounding nor the floor can make it grow
        let gain = v_hat / (v_hat + v);
        let new_mean = if seen { m_hat + gain * (z - m_hat) } else { z };
        let new_var = if seen {
            (gain * v).max(rho * v).min(v).min(v_hat)
        } else {
            v
        };
        mean[i] = if valid { new_mean } else { m_hat };
        var[i] = if valid { new_var } else { v_hat };
        updated[i] |= valid;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sets map cell `(r, c)` of every layer to `value` (count 1).
    fn set(map: &mut FusedMap, r: usize, c: usize, value: f32) {
        let (cells, j) = (map.grid.cell_count(), map.storage_index(r, c));
        for k in 0..FEATURE_COUNT {
            map.mean[k * cells + j] = value + k as f32;
            map.var[k * cells + j] = 1.0;
        }
        map.count[j] = 1;
    }

    #[test]
    fn scrolling_the_ring_matches_moving_every_cell() {
        let n = 7;
        let mut map = FusedMap::new(GridSpec::new(0.35, 0.05).unwrap()).unwrap();
        // `want`: the map in row-major order, moved cell by cell by definition
        let mut want = vec![f32::NAN; n * n];
        let mut next = 0.0;
        let moves = [
            (1, 0),
            (0, -1),
            (3, 2),
            (-2, 5),
            (6, -6),
            (-1, -1),
            (0, 0),
            (7, 0),
            (2, -9),
            (-3, 1),
        ];
        for (step, (kx, ky)) in moves.into_iter().enumerate() {
            // fill every unobserved cell with a new value
            for (i, w) in want.iter_mut().enumerate() {
                if w.is_nan() {
                    next += 10.0;
                    *w = next;
                    set(&mut map, i / n, i % n, next);
                }
            }
            let [x, y] = map.grid.centre_xy_m;
            let got = map
                .recentre([x + kx as f64 * 0.05, y + ky as f64 * 0.05])
                .unwrap();
            assert_eq!(got, (kx, ky));
            let old = want.clone();
            for r in 0..n as i64 {
                for c in 0..n as i64 {
                    let (ro, co) = (r - kx, c - ky);
                    let inside = (0..n as i64).contains(&ro) && (0..n as i64).contains(&co);
                    want[(r * n as i64 + c) as usize] = if inside {
                        old[(ro * n as i64 + co) as usize]
                    } else {
                        f32::NAN
                    };
                }
            }
            let snap = map.snapshot();
            let counts = map.counts();
            for k in 0..FEATURE_COUNT {
                for i in 0..n * n {
                    let (m, w) = (snap.mean[k * n * n + i], want[i] + k as f32);
                    assert!(
                        m == w || (m.is_nan() && w.is_nan()),
                        "move {step} ({kx}, {ky}), layer {k}, cell {i}: {m} vs {w}"
                    );
                    assert_eq!(counts[i], u32::from(w.is_finite()), "move {step}, cell {i}");
                    let r = (i / n, i % n);
                    let [cx, cy] = map.grid.cell_centre(r.0, r.1);
                    let at = map.value_at(Feature::ALL[k], [cx, cy]).map(|(m, _)| m);
                    assert_eq!(
                        at,
                        w.is_finite().then_some(w),
                        "value_at, move {step}, cell {i}"
                    );
                }
            }
        }
    }
}

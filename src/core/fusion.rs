//! Fusion of feature predictions over time: the paper's per-cell, per-feature
//! one-dimensional Kalman filter (eq. kalman) on a robot-centric map.
//!
//! # The map
//! A [`FusedMap`] is a square grid in the world (odometry) frame, axis-aligned
//! with it and centred on the robot: when the robot moves, [`FusedMap::recentre`]
//! scrolls the window by whole cells (the centre snaps to a multiple of the
//! cell size, so world cells never straddle map cells). Cells that leave the
//! window are forgotten; cells that enter it start *unobserved*: NaN mean,
//! infinite variance, count 0.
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
//! mean. Prediction cells with NaN means are skipped, so unobserved input
//! never erases what the map knows.

use crate::core::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use nalgebra::Isometry3;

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
    /// Fused means, feature-major like [`FeatureMap::mean`]; NaN unobserved.
    mean: Vec<f32>,
    /// Fused variances, same layout; +inf unobserved.
    var: Vec<f32>,
    /// Per cell: how many predictions have been fused into it.
    count: Vec<u32>,
    /// Per-update buffers, kept between updates (no allocation per update).
    scratch: Scratch,
}

/// Buffers of one [`FusedMap::fuse`], one value per map cell each.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Index of the prediction cell under the map cell...
    source: Vec<u32>,
    /// ...valid only where this is true.
    inside: Vec<bool>,
    /// World z of that prediction cell's grid-frame origin (for heights).
    z_offset: Vec<f32>,
    /// Gathered prediction means and stddevs of the current layer, and
    /// whether any feature fused.
    work: Work,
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
            scratch: Scratch::default(),
        })
    }

    /// The map's current grid (world frame).
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Per cell: number of predictions fused into it.
    pub fn counts(&self) -> &[u32] {
        &self.count
    }

    /// Fused means and stddevs as a probabilistic [`FeatureMap`] on the world
    /// grid; `observed` marks cells with at least one fused prediction.
    pub fn snapshot(&self) -> FeatureMap {
        FeatureMap {
            grid: self.grid,
            mean: self.mean.clone(),
            stddev: Some(
                self.var
                    .iter()
                    .map(|&v| if v.is_finite() { v.sqrt() } else { f32::NAN })
                    .collect(),
            ),
            observed: self.count.iter().map(|&c| c > 0).collect(),
        }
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
        // shifts content towards higher rows.
        let n = self.grid.cells_per_side as i64;
        let cells = (n * n) as usize;
        for f in 0..FEATURE_COUNT {
            shift_layer(
                &mut self.mean[f * cells..(f + 1) * cells],
                n,
                kx,
                ky,
                f32::NAN,
            );
            shift_layer(
                &mut self.var[f * cells..(f + 1) * cells],
                n,
                kx,
                ky,
                f32::INFINITY,
            );
        }
        shift_layer(&mut self.count, n, kx, ky, 0);
        Ok((kx, ky))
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
        // Pass 1, per map cell: the prediction cell under its centre and the
        // world height of that cell's grid-frame origin (for heights).
        let Scratch {
            source,
            inside,
            z_offset,
            work,
        } = &mut self.scratch;
        source.resize(cells, 0);
        inside.resize(cells, false);
        z_offset.resize(cells, 0.0);
        work.z.resize(cells, 0.0);
        work.v.resize(cells, 0.0);
        work.updated.clear();
        work.updated.resize(cells, false);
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
        lookup.fill(source, inside, z_offset);
        // Pass 2, per feature: gather the prediction under each cell and fuse.
        for f in Feature::ALL {
            let k = f.index();
            let layer = Gathered {
                mean: &prediction.mean[k * pcells..(k + 1) * pcells],
                stddev: &pred_std[k * pcells..(k + 1) * pcells],
                source,
                inside,
                height: f.is_height().then_some((z_offset.as_slice(), r22 as f32)),
            };
            kalman_update(
                &mut self.mean[k * cells..(k + 1) * cells],
                &mut self.var[k * cells..(k + 1) * cells],
                &layer,
                work,
            );
        }
        let mut stats = FuseStats::default();
        for (count, &u) in self.count.iter_mut().zip(&work.updated) {
            if u {
                stats.cells_new += usize::from(*count == 0);
                *count += 1;
                stats.cells_updated += 1;
            }
        }
        Ok(stats)
    }

    /// The fused mean and stddev of `feature` at world point `(x, y)`, or
    /// `None` outside the window or where unobserved.
    pub fn value_at(&self, feature: Feature, world_xy_m: [f64; 2]) -> Option<(f32, f32)> {
        let (r, c) = self.grid.cell_of(world_xy_m[0], world_xy_m[1])?;
        let j = feature.index() * self.grid.cell_count() + self.grid.index(r, c);
        let v = self.var[j];
        v.is_finite().then(|| (self.mean[j], v.sqrt()))
    }
}

/// Moves a row-major `n x n` layer by `(kx, ky)` cells in place: new
/// `(r, c)` takes old `(r - kx, c - ky)`, cells without a source take `fill`.
/// Rows are visited so that every source row is read before it is
/// overwritten; within a row `copy_within` (memmove) handles the overlap.
fn shift_layer<T: Copy>(layer: &mut [T], n: i64, kx: i64, ky: i64, fill: T) {
    let nu = n as usize;
    // columns that have a source: c - ky in [0, n)
    let (c_lo, c_hi) = (ky.clamp(0, n) as usize, (n + ky).clamp(0, n) as usize);
    let rows: Box<dyn Iterator<Item = i64>> = if kx > 0 {
        Box::new((0..n).rev())
    } else {
        Box::new(0..n)
    };
    for r in rows {
        let ro = r - kx;
        let dst = r as usize * nu;
        if ro < 0 || ro >= n || c_lo >= c_hi {
            layer[dst..dst + nu].fill(fill);
            continue;
        }
        let src = ro as usize * nu + (c_lo as i64 - ky) as usize;
        layer.copy_within(src..src + (c_hi - c_lo), dst + c_lo);
        layer[dst..dst + c_lo].fill(fill);
        layer[dst + c_hi..dst + nu].fill(fill);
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

impl Lookup {
    fn fill(&self, source: &mut [u32], inside: &mut [bool], z_offset: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU was just checked to have AVX-512F.
                return unsafe { self.fill_avx512(source, inside, z_offset) };
            }
        }
        self.fill_portable(source, inside, z_offset);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn fill_avx512(&self, source: &mut [u32], inside: &mut [bool], z_offset: &mut [f32]) {
        self.fill_portable(source, inside, z_offset);
    }

    #[inline(always)]
    fn fill_portable(&self, source: &mut [u32], inside: &mut [bool], z_offset: &mut [f32]) {
        let n = self.n;
        let [cos, sin] = self.cos_sin;
        let inv = 1.0 / self.pred_cell_m;
        let pn = self.pred_n as f64;
        let [tz, r20, r21] = self.height;
        for r in 0..n {
            let dx = self.map_top_left[0] - r as f64 * self.map_cell_m;
            let (src, ins, zo) = (
                &mut source[r * n..(r + 1) * n],
                &mut inside[r * n..(r + 1) * n],
                &mut z_offset[r * n..(r + 1) * n],
            );
            for c in 0..n {
                let dy = self.map_top_left[1] - c as f64 * self.map_cell_m;
                let (xg, yg) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                let fr = (self.pred_top_left[0] - xg) * inv;
                let fc = (self.pred_top_left[1] - yg) * inv;
                let ok = fr >= 0.0 && fc >= 0.0 && fr < pn && fc < pn;
                let (pr, pc) = (
                    fr.floor().clamp(0.0, pn - 1.0),
                    fc.floor().clamp(0.0, pn - 1.0),
                );
                src[c] = (pr * pn + pc) as u32;
                ins[c] = ok;
                let xc = self.pred_top_left[0] - (pr + 0.5) * self.pred_cell_m;
                let yc = self.pred_top_left[1] - (pc + 0.5) * self.pred_cell_m;
                zo[c] = (tz + r20 * xc + r21 * yc) as f32;
            }
        }
    }
}

/// Per-update buffers of the Kalman loop.
#[derive(Debug, Clone, Default)]
struct Work {
    /// Per map cell: did any feature fuse.
    updated: Vec<bool>,
    /// Gathered prediction means of the current layer.
    z: Vec<f32>,
    /// Gathered prediction stddevs of the current layer.
    v: Vec<f32>,
}

/// One prediction layer as seen from the map's cells.
struct Gathered<'a> {
    /// Prediction means of the layer (prediction grid order).
    mean: &'a [f32],
    /// Prediction stddevs of the layer.
    stddev: &'a [f32],
    /// Per map cell: index of the prediction cell under it...
    source: &'a [u32],
    /// ...valid only where this is true.
    inside: &'a [bool],
    /// For heights: per map cell world z of the prediction cell's origin,
    /// and the pose's r22, so that `z_world = offset + r22 * h`.
    height: Option<(&'a [f32], f32)>,
}

/// The Kalman update of one layer, branch-free so it vectorises: cells with
/// a finite measurement are fused, others keep their state.
fn kalman_update(mean: &mut [f32], var: &mut [f32], layer: &Gathered, work: &mut Work) {
    // Gather first, with scalar loads: AVX-512 gathers are several times
    // slower on CPUs with the Gather Data Sampling (Downfall) microcode fix,
    // and this loop is kept out of the AVX-512 function so none are emitted.
    let n = mean.len();
    gather_pair(
        layer.mean,
        layer.stddev,
        &layer.source[..n],
        &mut work.z[..n],
        &mut work.v[..n],
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU was just checked to have AVX-512F.
            return unsafe { kalman_update_avx512(mean, var, layer, work) };
        }
    }
    kalman_update_portable(mean, var, layer, work);
}

/// `z[i] = mean[idx[i]]`, `v[i] = stddev[idx[i]]`, one scalar load each (see
/// [`kalman_update`]); indices are clamped to the slices (they are in range
/// by construction), which drops the bounds checks. (Skipping the cells off
/// the rotated prediction with a branch measured 20% slower.)
#[inline(never)]
fn gather_pair(mean: &[f32], stddev: &[f32], idx: &[u32], z: &mut [f32], v: &mut [f32]) {
    let last = mean.len().min(stddev.len());
    let Some(last) = last.checked_sub(1) else {
        return;
    };
    let (mean, stddev) = (&mean[..=last], &stddev[..=last]);
    for ((z, v), &j) in z.iter_mut().zip(v.iter_mut()).zip(idx) {
        let j = (j as usize).min(last);
        *z = mean[j];
        *v = stddev[j];
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn kalman_update_avx512(mean: &mut [f32], var: &mut [f32], layer: &Gathered, work: &mut Work) {
    kalman_update_portable(mean, var, layer, work);
}

#[inline(always)]
fn kalman_update_portable(mean: &mut [f32], var: &mut [f32], layer: &Gathered, work: &mut Work) {
    match layer.height {
        Some((offset, r22)) => kalman_loop::<true>(mean, var, layer, offset, r22, work),
        None => kalman_loop::<false>(mean, var, layer, &[], 1.0, work),
    }
}

#[inline(always)]
fn kalman_loop<const HEIGHT: bool>(
    mean: &mut [f32],
    var: &mut [f32],
    layer: &Gathered,
    offset: &[f32],
    r22: f32,
    work: &mut Work,
) {
    let n = mean.len();
    // `work.z`, `work.v` hold the gathered prediction: update contiguous
    // arrays in a loop the compiler vectorises.
    let Work { updated, z, v } = work;
    let (z, v) = (&z[..n], &v[..n]);
    let (var, inside, updated) = (&mut var[..n], &layer.inside[..n], &mut updated[..n]);
    let offset = if HEIGHT { &offset[..n] } else { offset };
    for i in 0..n {
        let z = if HEIGHT { offset[i] + r22 * z[i] } else { z[i] };
        let v = (v[i] * v[i]).max(1e-12);
        let (m_hat, v_hat) = (mean[i], var[i]);
        let valid = inside[i] & z.is_finite() & v.is_finite();
        let seen = v_hat.is_finite();
        // one division: gain = v̂ / (v̂ + v), v̂' = v̂ v / (v̂ + v) = gain v,
        // capped by both variances so rounding can never make it grow
        let gain = v_hat / (v_hat + v);
        let new_mean = if seen { m_hat + gain * (z - m_hat) } else { z };
        let new_var = if seen { (gain * v).min(v).min(v_hat) } else { v };
        mean[i] = if valid { new_mean } else { m_hat };
        var[i] = if valid { new_var } else { v_hat };
        updated[i] |= valid;
    }
}

#[cfg(test)]
mod tests {
    use super::shift_layer;

    #[test]
    fn shift_matches_the_definition() {
        let n = 7i64;
        let layer: Vec<i32> = (0..(n * n) as i32).collect();
        for kx in -8..=8 {
            for ky in -8..=8 {
                let mut got = layer.clone();
                shift_layer(&mut got, n, kx, ky, -1);
                for r in 0..n {
                    for c in 0..n {
                        let (ro, co) = (r - kx, c - ky);
                        let want = if (0..n).contains(&ro) && (0..n).contains(&co) {
                            layer[(ro * n + co) as usize]
                        } else {
                            -1
                        };
                        assert_eq!(
                            got[(r * n + c) as usize],
                            want,
                            "shift ({kx}, {ky}) at ({r}, {c})"
                        );
                    }
                }
            }
        }
    }
}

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
use nalgebra::{Isometry3, Point3};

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
        let shift = |layer: &mut [f32], fill: f32| {
            let old_layer = layer.to_vec();
            for r in 0..n {
                for c in 0..n {
                    let (ro, co) = (r - kx, c - ky);
                    layer[(r * n + c) as usize] = if ro >= 0 && ro < n && co >= 0 && co < n {
                        old_layer[(ro * n + co) as usize]
                    } else {
                        fill
                    };
                }
            }
        };
        for f in 0..FEATURE_COUNT {
            shift(&mut self.mean[f * cells..(f + 1) * cells], f32::NAN);
            shift(&mut self.var[f * cells..(f + 1) * cells], f32::INFINITY);
        }
        let old_count = self.count.clone();
        for r in 0..n {
            for c in 0..n {
                let (ro, co) = (r - kx, c - ky);
                self.count[(r * n + c) as usize] = if ro >= 0 && ro < n && co >= 0 && co < n {
                    old_count[(ro * n + co) as usize]
                } else {
                    0
                };
            }
        }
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
        let mut stats = FuseStats::default();
        for r in 0..n {
            for c in 0..n {
                let [xw, yw] = self.grid.cell_centre(r, c);
                let (dx, dy) = (xw - t.x, yw - t.y);
                let (xg, yg) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                let Some((pr, pc)) = pg.cell_of(xg, yg) else {
                    continue;
                };
                let pi = pg.index(pr, pc);
                let mi = r * n + c;
                let mut any = false;
                for f in Feature::ALL {
                    let k = f.index();
                    let mut mu = prediction.mean[k * pcells + pi];
                    let sd = pred_std[k * pcells + pi];
                    if !(mu.is_finite() && sd.is_finite()) {
                        continue;
                    }
                    if f.is_height() {
                        let [xc, yc] = pg.cell_centre(pr, pc);
                        mu = (t.z + r20 * xc + r21 * yc + r22 * f64::from(mu)) as f32;
                    }
                    let var_m = (sd * sd).max(1e-12);
                    let j = k * cells + mi;
                    let var_hat = self.var[j];
                    if var_hat.is_finite() {
                        let denom = var_hat + var_m;
                        self.mean[j] = (self.mean[j] * var_m + mu * var_hat) / denom;
                        self.var[j] = var_hat * var_m / denom;
                    } else {
                        self.mean[j] = mu;
                        self.var[j] = var_m;
                    }
                    any = true;
                }
                if any {
                    if self.count[mi] == 0 {
                        stats.cells_new += 1;
                    }
                    self.count[mi] += 1;
                    stats.cells_updated += 1;
                }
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

/// Convenience for callers holding a point: its world cell centre.
pub fn world_point(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

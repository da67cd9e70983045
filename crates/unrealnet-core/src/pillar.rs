//! The network's input: PointPillars-style per-point features on the grid.
//!
//! The same computation lives in Python (`training/unrealnet_train/pillars.py`)
//! for training; a parity test feeds both the real Ouster frame and compares.
//!
//! Points are in the gravity-aligned sensor frame `G` (origin at the sensor,
//! x heading, y left, z up, metres). A point is kept when it is finite, lies
//! inside the grid ([`GridSpec::cell_of`]) and `z_min_m <= z <= z_max_m`.
//! Each kept point, in input order, gets eight values (computed in f64, stored
//! as f32):
//!
//! | # | value |
//! |---|---|
//! | 0, 1, 2 | x, y, z |
//! | 3, 4 | x and y minus the centre of the point's cell |
//! | 5 | z minus the mean z of the cell's points |
//! | 6 | z minus the lowest z of the cell's points |
//! | 7 | ln(1 + number of points in the cell) |
//!
//! and the index of its cell (`row * cells_per_side + col`). The network's
//! PointNet runs on each point and max-pools per cell (a scatter-max), which
//! equals the paper's dense `140 x 140 x P x 8` tensor with P the largest
//! per-cell count and empty pillars zero.

use crate::error::{Error, Result};
use crate::grid::GridSpec;
use serde::{Deserialize, Serialize};

/// Values per point.
pub const PILLAR_FEATURES: usize = 8;

/// Names of the eight values, as stored in the model's metadata.
pub const PILLAR_FEATURE_NAMES: [&str; PILLAR_FEATURES] = [
    "x",
    "y",
    "z",
    "dx_cell",
    "dy_cell",
    "dz_cell_mean",
    "dz_cell_min",
    "ln1p_cell_count",
];

/// Version of the computation above; the model's metadata must carry the same.
pub const PILLAR_VERSION: u32 = 1;

/// How points become the network's input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PillarSpec {
    /// The grid in `G`.
    pub grid: GridSpec,
    /// Lowest kept z in `G`, m.
    pub z_min_m: f64,
    /// Highest kept z in `G`, m.
    pub z_max_m: f64,
}

impl Default for PillarSpec {
    fn default() -> Self {
        Self {
            grid: GridSpec::default(),
            z_min_m: -4.0,
            z_max_m: 4.0,
        }
    }
}

/// The pillarised cloud.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Pillars {
    /// `[N][8]` per kept point.
    pub features: Vec<[f32; PILLAR_FEATURES]>,
    /// `[N]` cell index of each kept point.
    pub cell_index: Vec<i64>,
    /// The cells holding a kept point, each once, in the order first met.
    pub occupied_cells: Vec<u32>,
    /// Input points that were outside the grid.
    pub outside_grid: usize,
    /// Input points inside the grid but outside `[z_min_m, z_max_m]`.
    pub outside_height_range: usize,
    /// Non-finite input points (the service rejects these before; counted
    /// here so nothing is dropped unseen).
    pub non_finite: usize,
}

/// Per-cell accumulators, reused between calls.
#[derive(Debug, Default)]
pub struct PillarWork {
    count: Vec<u32>,
    sum_z: Vec<f64>,
    min_z: Vec<f64>,
    kept: Vec<(u32, [f32; 3])>,
    /// Cells holding a kept point, each once.
    touched: Vec<u32>,
    /// Per touched cell: mean z, ln(1 + count) and the cell's centre
    /// (computed once per cell, the same values as per point).
    mean_z: Vec<f64>,
    ln1p_count: Vec<f32>,
    centre: Vec<[f64; 2]>,
}

impl PillarSpec {
    /// Checks the spec is usable.
    pub fn validate(&self) -> Result<()> {
        if !(self.z_min_m.is_finite() && self.z_max_m.is_finite() && self.z_min_m < self.z_max_m) {
            return Err(Error::invalid(
                "pillar.z_range_m",
                format!(
                    "needs finite z_min_m < z_max_m, got [{}, {}]",
                    self.z_min_m, self.z_max_m
                ),
            ));
        }
        Ok(())
    }

    /// Pillarises `points_g` (in `G`), reusing `work`'s buffers.
    pub fn pillarize(&self, points_g: &[[f32; 3]], work: &mut PillarWork) -> Pillars {
        let grid = &self.grid;
        let n = grid.cell_count();
        work.count.clear();
        work.count.resize(n, 0);
        work.sum_z.clear();
        work.sum_z.resize(n, 0.0);
        work.min_z.clear();
        work.min_z.resize(n, f64::INFINITY);
        work.kept.clear();
        work.touched.clear();
        let mut out = Pillars::default();
        for p in points_g {
            if !p.iter().all(|v| v.is_finite()) {
                out.non_finite += 1;
                continue;
            }
            let Some((r, c)) = grid.cell_of(f64::from(p[0]), f64::from(p[1])) else {
                out.outside_grid += 1;
                continue;
            };
            let z = f64::from(p[2]);
            if !(self.z_min_m..=self.z_max_m).contains(&z) {
                out.outside_height_range += 1;
                continue;
            }
            let i = grid.index(r, c);
            if work.count[i] == 0 {
                work.touched.push(i as u32);
            }
            work.count[i] += 1;
            work.sum_z[i] += z;
            work.min_z[i] = work.min_z[i].min(z);
            work.kept.push((i as u32, *p));
        }
        work.mean_z.resize(n, 0.0);
        work.ln1p_count.resize(n, 0.0);
        work.centre.resize(n, [0.0; 2]);
        let side = grid.cells_per_side;
        for &i in &work.touched {
            let i = i as usize;
            let count = f64::from(work.count[i]);
            work.mean_z[i] = work.sum_z[i] / count;
            work.ln1p_count[i] = count.ln_1p() as f32;
            work.centre[i] = grid.cell_centre(i / side, i % side);
        }
        out.occupied_cells.extend_from_slice(&work.touched);
        out.features.reserve(work.kept.len());
        out.cell_index.reserve(work.kept.len());
        for &(i, p) in &work.kept {
            let i = i as usize;
            let [xc, yc] = work.centre[i];
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            out.features.push([
                p[0],
                p[1],
                p[2],
                (x - xc) as f32,
                (y - yc) as f32,
                (z - work.mean_z[i]) as f32,
                (z - work.min_z[i]) as f32,
                work.ln1p_count[i],
            ]);
            out.cell_index.push(i as i64);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_statistics_per_point() {
        let spec = PillarSpec::default();
        // two points in the cell just ahead-left of the sensor, one far out
        let pts = [
            [0.01, 0.02, -0.5],
            [0.03, 0.04, -0.3],
            [10.0, 0.0, 0.0],
            [0.0, 0.0, 9.0],
        ];
        let p = spec.pillarize(&pts, &mut PillarWork::default());
        assert_eq!(p.features.len(), 2);
        assert_eq!((p.outside_grid, p.outside_height_range), (1, 1));
        assert_eq!(p.cell_index[0], p.cell_index[1]);
        let [_, _, _, dx, dy, dzm, dzmin, lnc] = p.features[0];
        assert!((dx - (0.01 - 0.025)).abs() < 1e-6 && (dy - (0.02 - 0.025)).abs() < 1e-6);
        assert!((dzm + 0.1).abs() < 1e-6 && dzmin.abs() < 1e-6);
        assert!((lnc - 3f32.ln()).abs() < 1e-6);
        assert!((p.features[1][6] - 0.2).abs() < 1e-6);
    }
}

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
///
/// The cells a scan touches get compact slots in the order first met, so
/// each point reads and writes one small record of its cell (its
/// accumulators, then its statistics) instead of a value in each of several
/// grid-sized arrays: at 68k points on the grid that is one cache line per
/// point and pass instead of three or four.
#[derive(Debug, Default)]
pub struct PillarWork {
    /// Per grid cell: its slot, or [`NO_SLOT`] (all of them between calls).
    slot_of: Vec<u32>,
    /// Per slot: points, sum of z, lowest z.
    acc: Vec<CellAcc>,
    /// Per slot: the values every point of the cell shares.
    stats: Vec<CellStats>,
    /// Per kept point, in input order: its slot and its point.
    kept: Vec<(u32, [f32; 3])>,
    /// Per slot: the grid cell (the cells holding a kept point, each once,
    /// in the order first met).
    touched: Vec<u32>,
}

/// A cell without a slot in [`PillarWork::slot_of`].
const NO_SLOT: u32 = u32::MAX;

#[derive(Debug, Clone, Copy)]
struct CellAcc {
    count: u32,
    sum_z: f64,
    min_z: f64,
}

/// Mean z, lowest z, the cell's centre, ln(1 + count): the same values as
/// computed per point before.
#[derive(Debug, Clone, Copy)]
struct CellStats {
    centre: [f64; 2],
    mean_z: f64,
    min_z: f64,
    ln1p_count: f32,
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
        if work.slot_of.len() != n {
            work.slot_of.clear();
            work.slot_of.resize(n, NO_SLOT);
        }
        work.acc.clear();
        work.stats.clear();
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
            let mut slot = work.slot_of[i];
            if slot == NO_SLOT {
                slot = work.touched.len() as u32;
                work.slot_of[i] = slot;
                work.touched.push(i as u32);
                work.acc.push(CellAcc {
                    count: 0,
                    sum_z: 0.0,
                    min_z: f64::INFINITY,
                });
            }
            let a = &mut work.acc[slot as usize];
            a.count += 1;
            a.sum_z += z;
            a.min_z = a.min_z.min(z);
            work.kept.push((slot, *p));
        }
        let side = grid.cells_per_side;
        for (&i, a) in work.touched.iter().zip(&work.acc) {
            let i = i as usize;
            let count = f64::from(a.count);
            work.stats.push(CellStats {
                centre: grid.cell_centre(i / side, i % side),
                mean_z: a.sum_z / count,
                min_z: a.min_z,
                ln1p_count: count.ln_1p() as f32,
            });
            // every cell without a slot again, for the next call
            work.slot_of[i] = NO_SLOT;
        }
        out.occupied_cells.extend_from_slice(&work.touched);
        out.features.reserve(work.kept.len());
        out.cell_index.reserve(work.kept.len());
        for &(slot, p) in &work.kept {
            let st = &work.stats[slot as usize];
            let [xc, yc] = st.centre;
            let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            out.features.push([
                p[0],
                p[1],
                p[2],
                (x - xc) as f32,
                (y - yc) as f32,
                (z - st.mean_z) as f32,
                (z - st.min_z) as f32,
                st.ln1p_count,
            ]);
            out.cell_index.push(i64::from(work.touched[slot as usize]));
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

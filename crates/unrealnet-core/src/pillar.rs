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
//!
//! [`PillarSpec::pillarize_on`] writes the `[N][8]` values (the model's
//! whole graph, the CLI and the parity tests take them);
//! [`PillarSpec::pillarize_pooled_on`]
//! (`crate::pointnet`'s `pooled.rs`, what the service runs, after
//! [`PillarSpec::classify_on`] here) takes the points straight into the
//! PointNet's pooled grid instead.

use crate::error::{Error, Result};
use crate::grid::GridSpec;
use serde::{Deserialize, Serialize};

mod classify;
mod passes;
pub use classify::PointCounts;
pub(crate) use passes::{Classified, merge_first_met};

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
/// Both per-cell arrays are indexed by grid cell, so a point finds its cell's
/// record with one load: its accumulators when they are summed, its
/// statistics when its features are written (one cache line per point and
/// pass; an earlier layout put a slot table in front of compact records, two
/// dependent loads per point). The passes are described in `passes.rs`.
#[derive(Debug, Default)]
pub struct PillarWork {
    /// Per grid cell: points, sum of z, lowest z (all zero between calls).
    pub(crate) acc: Vec<CellAcc>,
    /// Per grid cell: the values every point of the cell shares (valid for
    /// the cells of `touched` only).
    stats: Vec<CellStats>,
    /// Per part of the input: its kept points in input order, with their
    /// row and column.
    pub(crate) kept: Vec<Vec<Kept>>,
    /// Per row range: its cells holding a kept point, each once, in the
    /// order first met, with the index (among all kept) of that point.
    pub(crate) first_met: Vec<Vec<(usize, u32)>>,
    /// A result given back ([`PillarWork::recycle`]): the next result's
    /// vectors, so a dense cloud's 2.7 MB of features are not allocated
    /// (and, split over threads, zeroed) per scan.
    spare: Pillars,
    /// What the last [`PillarSpec::classify_on`] left in `kept`, with the
    /// threads it was given (taken by [`PillarSpec::pool_classified`]).
    pub(crate) classified: Option<(passes::Classified, usize)>,
}

impl PillarWork {
    /// Takes back a result of [`PillarSpec::pillarize_on`] with this work
    /// once it is no longer needed; the next call reuses its buffers.
    pub fn recycle(&mut self, pillars: Pillars) {
        self.spare = pillars;
    }
}

/// `lowest_z` is f32: the points are f32, so their minimum is one of them
/// exactly, and comparing or subtracting it in f64 gives the same values as
/// an f64 minimum would.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CellAcc {
    pub sum_z: f64,
    pub lowest_z: f32,
    /// z of the cell's first point (input order; the pooled pass's
    /// reference height).
    pub first_z: f32,
    pub count: u32,
}

impl CellAcc {
    pub(crate) fn stats(self) -> CellStats {
        CellStats {
            mean_z: self.sum_z / f64::from(self.count),
            lowest_z: self.lowest_z,
            ln1p_count: ln1p_count(self.count),
        }
    }
}

/// Counts below which `ln(1 + count)` is read from a table.
const LN1P_TABLE_LEN: usize = 1024;

/// `ln(1 + count)` as f32: the same expression for every count, the first
/// [`LN1P_TABLE_LEN`] computed once (a cell's value was a libm call per
/// occupied cell, 8 % of a dense scan's pillarisation).
fn ln1p_count(count: u32) -> f32 {
    fn exact(count: u32) -> f32 {
        f64::from(count).ln_1p() as f32
    }
    static TABLE: std::sync::OnceLock<[f32; LN1P_TABLE_LEN]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| std::array::from_fn(|k| exact(k as u32)));
    match table.get(count as usize) {
        Some(&v) => v,
        None => exact(count),
    }
}

/// Mean z, lowest z, ln(1 + count) of a cell.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CellStats {
    pub mean_z: f64,
    pub lowest_z: f32,
    pub ln1p_count: f32,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Kept {
    pub row: u16,
    pub col: u16,
    pub p: [f32; 3],
}

const _: () = assert!(crate::grid::MAX_CELLS_PER_SIDE <= u16::MAX as usize + 1);

/// The eight values of point `p` in the cell centred at `centre_xy_m` with
/// statistics `st` (the module's table).
#[inline]
fn features_of(p: &[f32; 3], centre_xy_m: [f64; 2], st: &CellStats) -> [f32; PILLAR_FEATURES] {
    let [xc, yc] = centre_xy_m;
    let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    [
        p[0],
        p[1],
        p[2],
        (x - xc) as f32,
        (y - yc) as f32,
        (z - st.mean_z) as f32,
        (z - f64::from(st.lowest_z)) as f32,
        st.ln1p_count,
    ]
}

pub use crate::parts::PARALLEL_MIN_POINTS;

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

    /// Pillarises `points_g` (in `G`), reusing `work`'s buffers, on this
    /// thread.
    pub fn pillarize(&self, points_g: &[[f32; 3]], work: &mut PillarWork) -> Pillars {
        self.pillarize_on(points_g, work, 1)
    }

    /// Pillarises `points_g` (in `G`), reusing `work`'s buffers, on up to
    /// `threads` threads from [`PARALLEL_MIN_POINTS`] points on (one below).
    /// The result is the same bit for bit on any number of threads.
    pub fn pillarize_on(
        &self,
        points_g: &[[f32; 3]],
        work: &mut PillarWork,
        threads: usize,
    ) -> Pillars {
        self.prepare(work);
        work.classified = None;
        let threads = threads.clamp(1, self.grid.cells_per_side());
        passes::pillarize(self, points_g, work, threads)
    }

    /// Sizes `work`'s per-cell arrays for this grid.
    pub(crate) fn prepare(&self, work: &mut PillarWork) {
        let n = self.grid.cell_count();
        if work.acc.len() != n {
            work.acc.clear();
            work.acc.resize(n, CellAcc::default());
            work.stats.clear();
            work.stats.resize(n, CellStats::default());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln1p_table_is_the_expression() {
        for count in (0..LN1P_TABLE_LEN as u32 + 10).chain([65_535, u32::MAX]) {
            let want = f64::from(count).ln_1p() as f32;
            assert_eq!(ln1p_count(count).to_bits(), want.to_bits(), "count {count}");
        }
    }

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

    /// The computation as the module's table states it, per point with a
    /// scan over all kept points: what the two-pass layout must equal, bit
    /// for bit.
    fn reference(spec: &PillarSpec, pts: &[[f32; 3]]) -> (Vec<[f32; 8]>, Vec<i64>, Vec<u32>) {
        let g = &spec.grid;
        let kept: Vec<(usize, [f32; 3])> = pts
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .filter_map(|p| {
                let (r, c) = g.cell_of(f64::from(p[0]), f64::from(p[1]))?;
                let z = f64::from(p[2]);
                (spec.z_min_m..=spec.z_max_m)
                    .contains(&z)
                    .then_some((g.index(r, c), *p))
            })
            .collect();
        let mut order: Vec<u32> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for &(i, _) in &kept {
            if seen.insert(i) {
                order.push(i as u32);
            }
        }
        // each cell's heights, in input order
        let mut heights = std::collections::HashMap::<usize, Vec<f64>>::new();
        for &(i, p) in &kept {
            heights.entry(i).or_default().push(f64::from(p[2]));
        }
        let features = kept
            .iter()
            .map(|&(i, p)| {
                let zs = &heights[&i];
                let mean = zs.iter().sum::<f64>() / zs.len() as f64;
                let low = zs.iter().copied().fold(f64::INFINITY, f64::min);
                let [xc, yc] = g.cell_centre(i / g.cells_per_side(), i % g.cells_per_side());
                let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                [
                    p[0],
                    p[1],
                    p[2],
                    (x - xc) as f32,
                    (y - yc) as f32,
                    (z - mean) as f32,
                    (z - low) as f32,
                    (zs.len() as f64).ln_1p() as f32,
                ]
            })
            .collect();
        (features, kept.iter().map(|k| k.0 as i64).collect(), order)
    }

    #[test]
    fn equals_the_per_point_definition_bit_for_bit_call_after_call() {
        let spec = PillarSpec::default();
        let half = spec.grid.extent_m() as f32 / 2.0;
        // a deterministic spray over and past the grid (a Weyl sequence per
        // axis), with repeats per cell, the grid's edges, out-of-range
        // heights and non-finite values
        let weyl = |k: usize, step: f64| (k as f64 * step).fract() as f32;
        let mut pts: Vec<[f32; 3]> = (0..8000)
            .map(|k| {
                // every fourth point in a 0.2 m square: many per cell
                let spread = if k % 4 == 0 { 0.2 } else { 2.6 * half };
                let x = (weyl(k, 0.618_033_988_749_9) - 0.5) * spread;
                let y = (weyl(k, 0.754_877_666_246_7) - 0.5) * spread;
                [x, y, (weyl(k, 0.569_840_290_998_1) - 0.5) * 10.0]
            })
            .collect();
        pts.extend([
            [half, half, 0.0],
            [-half, -half, 0.0],
            [half, 0.0, 0.0],
            [0.0, -half, 0.1],
        ]);
        pts.extend([
            [f32::NAN, 0.0, 0.0],
            [0.0, f32::INFINITY, 0.0],
            [0.1, 0.1, f32::NAN],
        ]);
        // past the parallel threshold, so 2, 3 and 8 threads split the work
        let base = pts.clone();
        // (about half of them kept)
        while pts.len() < 2 * PARALLEL_MIN_POINTS + 8000 {
            let k = pts.len() as f32;
            pts.extend(
                base.iter()
                    .map(|p| [p[0] * 0.999 + 1e-4 * k.sin(), p[1], p[2]]),
            );
        }
        // as many points, fewer than the threshold kept: the parallel pass
        // classifies on several threads and does the rest on one
        let mostly_off_grid: Vec<[f32; 3]> = base
            .iter()
            .copied()
            .chain((0..PARALLEL_MIN_POINTS).map(|k| [3.0 * half, k as f32 * 1e-3, 0.0]))
            .collect();
        let mut work = PillarWork::default();
        let rounds = [1, 2, 3, 8, 1, 2].into_iter().enumerate();
        for (round, threads) in rounds.chain([(9, 2), (10, 3)]) {
            // a different cloud each round: the work buffers must be clean
            let cloud: Vec<[f32; 3]> = match round {
                9.. => mostly_off_grid.iter().skip(round * 100).copied().collect(),
                _ => pts.iter().skip(round * 1500).copied().collect(),
            };
            let p = spec.pillarize_on(&cloud, &mut work, threads);
            let kept = p.features.len();
            // given back on odd rounds: the next result reuses (and must
            // overwrite every row of) this one's vectors
            let p = if round % 2 == 1 {
                work.recycle(p.clone());
                p
            } else {
                p
            };
            assert!(cloud.len() >= PARALLEL_MIN_POINTS);
            assert_eq!(kept >= PARALLEL_MIN_POINTS, round < 9, "{kept} kept");
            let (features, cells, order) = reference(&spec, &cloud);
            // cells holding many points (the square) and cells holding one
            let per_cell = |i: i64| cells.iter().filter(|&&c| c == i).count();
            let most = order.iter().map(|&i| per_cell(i64::from(i))).max();
            assert!(
                most > Some(50) && order.len() > 1000,
                "{most:?} {}",
                order.len()
            );
            assert_eq!(p.cell_index, cells);
            assert_eq!(p.occupied_cells, order);
            let bits =
                |f: &[[f32; 8]]| -> Vec<u32> { f.iter().flatten().map(|v| v.to_bits()).collect() };
            assert_eq!(bits(&p.features), bits(&features));
            // three per copy of `base`, all copies in every round's cloud
            let copies = if round < 9 { pts.len() / base.len() } else { 1 };
            assert_eq!(p.non_finite, 3 * copies);
            let total = p.features.len() + p.outside_grid + p.outside_height_range + p.non_finite;
            assert_eq!(total, cloud.len());
        }
    }
}

//! [`PillarSpec::pillarize_pooled_on`]: the points straight into the
//! PointNet's pooled grid, without the per-point features in between.
//!
//! The service needs the grid, not the `[N][8]` features: writing them
//! (2.2 MB at 68k points) and reading them back for the pool was two of a
//! dense scan's four passes over its points. Here, after pass 1
//! ([`PillarSpec::classify_on`], in `crate::pillar`), one pass split by rows adds each point to its cell's
//! accumulators *and* maxes the part of the PointNet's map that varies
//! within the cell into the cell's 32 channels of the grid
//! ([`crate::pointnet`]'s `cell_split.rs`); then each occupied cell adds
//! the part its points share and takes the ReLU. Same grid as
//! [`PillarSpec::pillarize_on`] then [`PointNet::pool_reusing_on`] up to
//! rounding (a test below compares both; `tests/it/model_split.rs` the
//! model's outputs on the real frames), the same on any
//! number of threads bit for bit, and the same counts and occupied cells.

use super::{
    CellSplit, POINTNET_CHANNELS, PREFETCH_AHEAD, PointNet, Row, check_grid, clear_cells,
    prefetch_row,
};
use crate::error::{Error, Result};
use crate::parts::run;
use crate::pillar::{
    CellAcc, Classified, Kept, PillarSpec, PillarWork, PointCounts, merge_first_met,
};

/// What [`PillarSpec::pool_classified`] did with a cloud (its grid is the
/// caller's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PooledScan {
    /// Where the cloud's points went.
    pub counts: PointCounts,
    /// The cells holding a kept point, each once, in the order first met.
    pub occupied_cells: Vec<u32>,
}

impl PillarSpec {
    /// Pillarises `points_g` (in `G`) and pools them through `net` into
    /// `grid`: [`PillarSpec::classify_on`] then
    /// [`PillarSpec::pool_classified`].
    pub fn pillarize_pooled_on(
        &self,
        points_g: &[[f32; 3]],
        work: &mut PillarWork,
        net: &PointNet,
        grid: &mut [f32],
        dirty: &mut Vec<u32>,
        threads: usize,
    ) -> Result<PooledScan> {
        self.classify_on(points_g, work, threads);
        self.pool_classified(work, net, grid, dirty)
    }

    /// The pooled pillarisation's second step: the points `work` kept in
    /// the last [`PillarSpec::classify_on`] through `net` into `grid`
    /// (`[cells][32]`, zero outside `dirty`: the cells the previous call
    /// with this grid wrote, which this call zeroes and then sets to its
    /// own). No point kept is not an error here (the grid is then all
    /// zeros); a grid of the wrong size, or a `work` with no points
    /// classified, is, and leaves `grid` and `dirty` as they were.
    pub fn pool_classified(
        &self,
        work: &mut PillarWork,
        net: &PointNet,
        grid: &mut [f32],
        dirty: &mut Vec<u32>,
    ) -> Result<PooledScan> {
        let cells = self.grid.cell_count();
        check_grid(cells, grid)?;
        if let Some(&bad) = dirty.iter().find(|&&c| c as usize >= cells) {
            return Err(Error::invalid(
                "pointnet.dirty",
                format!("cell {bad} is outside the grid's {cells} cells"),
            ));
        }
        let Some((classified, threads)) = work.classified.take() else {
            return Err(Error::invalid(
                "pillars",
                "no points were classified for this grid (classify_on first)",
            ));
        };
        if work.acc.len() != cells {
            return Err(Error::invalid(
                "pillars",
                "the points were classified for another grid",
            ));
        }
        clear_cells(grid, dirty);
        let counts = PointCounts::of(work, &classified);
        let Classified { parts, spread, .. } = classified;
        let kept = &work.kept[..parts];

        // pass 2: accumulators, the points' part of the map, then the
        // cells' part, split by rows
        let side = self.grid.cells_per_side();
        let part_rows = side.div_ceil(if spread { threads } else { 1 });
        let part_cells = part_rows * side;
        let row_parts = side.div_ceil(part_rows);
        work.first_met.resize_with(row_parts, Vec::new);
        let split = net.cell_split();
        let jobs = work
            .acc
            .chunks_mut(part_cells)
            .zip(grid.chunks_mut(part_cells * POINTNET_CHANNELS))
            .zip(work.first_met.iter_mut())
            .enumerate()
            .map(|(k, ((acc, grid), first_met))| {
                let first_row = k * part_rows;
                let part = PooledRows {
                    spec: self,
                    split,
                    first_row,
                    rows: part_rows.min(side - first_row),
                    acc,
                    grid,
                    kept,
                    first_met,
                };
                move || crate::simd::with_fma(part)
            });
        run(jobs, spread);

        let mut scan = PooledScan {
            counts,
            occupied_cells: Vec::new(),
        };
        merge_first_met(&work.first_met[..row_parts], &mut scan.occupied_cells);
        dirty.extend_from_slice(&scan.occupied_cells);
        Ok(scan)
    }
}

/// Pass 2 of the pooled pillarisation on the rows `first_row .. first_row +
/// rows`: their accumulators (zero between calls) and their part of the grid.
struct PooledRows<'a> {
    spec: &'a PillarSpec,
    split: &'a CellSplit,
    first_row: usize,
    rows: usize,
    acc: &'a mut [CellAcc],
    grid: &'a mut [f32],
    kept: &'a [Vec<Kept>],
    first_met: &'a mut Vec<(usize, u32)>,
}

impl crate::simd::FmaKernel for PooledRows<'_> {
    type Output = ();
    #[inline(always)]
    fn run<const FMA: bool>(self) {
        self.pool::<FMA>();
    }
}

impl PooledRows<'_> {
    #[inline(always)]
    fn pool<const FUSED: bool>(self) {
        let g = &self.spec.grid;
        let side = g.cells_per_side();
        let first_cell = self.first_row * side;
        self.first_met.clear();
        // a point's cell in these rows, or None
        let local_of = |k: &Kept| {
            // rows before first_row wrap to huge values: outside too
            let row = usize::from(k.row).wrapping_sub(self.first_row);
            (row < self.rows).then(|| row * side + usize::from(k.col))
        };
        // the index (among all kept points) of the first point of `part`
        let mut offset = 0;
        for part in self.kept {
            for (i, k) in part.iter().enumerate() {
                // the cells (accumulators 470 kB, grid 2.5 MB) are met in the
                // points' order: ask for a later point's early
                if let Some(ahead) = part.get(i + PREFETCH_AHEAD).and_then(local_of) {
                    prefetch_cell(self.acc, self.grid, ahead);
                }
                let Some(local) = local_of(k) else {
                    continue;
                };
                let a = &mut self.acc[local];
                let z = k.p[2];
                let first = a.count == 0;
                if first {
                    self.first_met
                        .push((offset + i, (first_cell + local) as u32));
                    a.lowest_z = z;
                    a.first_z = z;
                }
                a.count += 1;
                a.sum_z += f64::from(z);
                a.lowest_z = a.lowest_z.min(z);
                // the point's offsets from its cell: as the features' dx, dy
                // (in f64, rounded once), and from the cell's first point
                let [xc, yc] = g.cell_centre(usize::from(k.row), usize::from(k.col));
                let u = (f64::from(k.p[0]) - xc) as f32;
                let v = (f64::from(k.p[1]) - yc) as f32;
                let l = self.split.point_term::<FUSED>(u, v, z - a.first_z);
                let out = cell_mut(self.grid, local);
                if first {
                    *out = l;
                } else {
                    for (o, &x) in out.iter_mut().zip(&l) {
                        *o = o.max(x);
                    }
                }
            }
            offset += part.len();
        }
        for (j, &(_, cell)) in self.first_met.iter().enumerate() {
            // the cells are met in a random order, long after the points'
            // pass brought them in: ask for a later one's early
            if let Some(&(_, ahead)) = self.first_met.get(j + PREFETCH_AHEAD) {
                prefetch_cell(self.acc, self.grid, ahead as usize - first_cell);
            }
            let local = cell as usize - first_cell;
            let acc = std::mem::take(&mut self.acc[local]);
            let st = acc.stats();
            let (r, c) = (cell as usize / side, cell as usize % side);
            let [xc, yc] = g.cell_centre(r, c);
            let zf = f64::from(acc.first_z);
            let k = self.split.cell_term::<FUSED>([
                xc as f32,
                yc as f32,
                acc.first_z,
                (zf - st.mean_z) as f32,
                (zf - f64::from(st.lowest_z)) as f32,
                st.ln1p_count,
            ]);
            // ReLU of (the cell's part + the max of its points' parts)
            for (o, &kc) in cell_mut(self.grid, local).iter_mut().zip(&k) {
                *o = (kc + *o).max(0.0);
            }
        }
    }
}

/// Asks for the accumulators and the grid row (two cache lines) of cell
/// `local` of a part.
#[inline(always)]
fn prefetch_cell(acc: &[CellAcc], grid: &[f32], local: usize) {
    crate::simd::prefetch(acc, local);
    prefetch_row(grid, local);
}

/// The 32 channels of cell `local` of a part of the grid.
#[inline(always)]
fn cell_mut(grid: &mut [f32], local: usize) -> &mut Row {
    let start = local * POINTNET_CHANNELS;
    (&mut grid[start..start + POINTNET_CHANNELS])
        .try_into()
        .expect("a cell's 32 channels")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parts::PARALLEL_MIN_POINTS;

    /// Scales like a trained model's (the offsets in a cell scaled by
    /// centimetres: the terms the split must not cancel).
    fn net() -> PointNet {
        crate::pointnet::test_net([2.0, 2.0, 0.5, 0.0144, 0.0144, 0.05, 0.08, 1.5])
    }

    /// A deterministic spray over and past the grid, with many points per
    /// cell in a patch, steps in height, out-of-range and non-finite points.
    fn cloud(spec: &PillarSpec, n: usize, seed: usize) -> Vec<[f32; 3]> {
        let half = spec.grid.extent_m() as f32 / 2.0;
        let weyl = |k: usize, step: f64| ((k + seed) as f64 * step).fract() as f32;
        let mut pts: Vec<[f32; 3]> = (0..n)
            .map(|k| {
                let spread = if k % 3 == 0 { 0.4 } else { 2.4 * half };
                let x = (weyl(k, 0.618_033_988_749_9) - 0.5) * spread;
                let y = (weyl(k, 0.754_877_666_246_7) - 0.5) * spread;
                let step = if x > 0.3 { 0.25 } else { 0.0 };
                [
                    x,
                    y,
                    step + (weyl(k, 0.569_840_290_998_1) - 0.5) * 0.3
                        - 0.4 * (k % 31 == 0) as u8 as f32 * 20.0,
                ]
            })
            .collect();
        pts.extend([[f32::NAN, 0.0, 0.0], [0.0, f32::INFINITY, 0.0]]);
        pts
    }

    /// The per-point features and the pool of `crate::pointnet`: the grid
    /// the pooled pass must equal up to rounding.
    fn reference(
        spec: &PillarSpec,
        net: &PointNet,
        pts: &[[f32; 3]],
    ) -> (Vec<f32>, crate::pillar::Pillars) {
        let pillars = spec.pillarize(pts, &mut PillarWork::default());
        let mut grid = vec![0.0; PointNet::grid_len(spec.grid.cell_count())];
        net.pool(&pillars, spec.grid.cell_count(), &mut grid)
            .unwrap();
        (grid, pillars)
    }

    #[test]
    fn the_pooled_pass_is_the_features_then_the_pool_up_to_rounding() {
        let spec = PillarSpec::default();
        let net = net();
        let cells = spec.grid.cell_count();
        let mut work = PillarWork::default();
        let mut grid = vec![0.0; PointNet::grid_len(cells)];
        let mut dirty = Vec::new();
        // a cloud past the parallel threshold, then a small one: the second
        // call must clear what the first wrote
        for (round, (n, threads)) in [
            (3 * PARALLEL_MIN_POINTS, 1),
            (5_000, 2),
            (3 * PARALLEL_MIN_POINTS, 2),
        ]
        .into_iter()
        .enumerate()
        {
            let pts = cloud(&spec, n, round * 7);
            let (want, pillars) = reference(&spec, &net, &pts);
            let scan = spec
                .pillarize_pooled_on(&pts, &mut work, &net, &mut grid, &mut dirty, threads)
                .unwrap();
            let c = scan.counts;
            assert_eq!(c.kept, pillars.cell_index.len());
            assert_eq!(scan.occupied_cells, pillars.occupied_cells);
            assert_eq!(
                (c.outside_grid, c.outside_height_range, c.non_finite),
                (
                    pillars.outside_grid,
                    pillars.outside_height_range,
                    pillars.non_finite
                )
            );
            assert!(c.outside_height_range > 0 && scan.occupied_cells.len() > 1000);
            assert_eq!(dirty, scan.occupied_cells);
            // per channel, the error against the channel's largest value
            for c in 0..POINTNET_CHANNELS {
                let top = want
                    .iter()
                    .skip(c)
                    .step_by(POINTNET_CHANNELS)
                    .fold(0.0f32, |m, v| m.max(*v));
                for (cell, (g, w)) in grid
                    .chunks_exact(POINTNET_CHANNELS)
                    .zip(want.chunks_exact(POINTNET_CHANNELS))
                    .enumerate()
                {
                    let d = (g[c] - w[c]).abs();
                    assert!(
                        d <= 2e-6 * top.max(1e-3),
                        "round {round} cell {cell} ch {c}: {} vs {}",
                        g[c],
                        w[c]
                    );
                }
            }
            // zero exactly where the reference is (empty cells, ReLU)
            let zeros = |g: &[f32]| g.iter().filter(|v| **v == 0.0).count();
            assert!(zeros(&grid).abs_diff(zeros(&want)) <= want.len() / 10_000);
            assert!(grid.iter().all(|v| v.is_finite() && *v >= 0.0));
        }
    }

    #[test]
    fn the_pooled_pass_on_several_threads_is_the_same_grid_bit_for_bit() {
        let spec = PillarSpec::default();
        let net = net();
        let cells = spec.grid.cell_count();
        let pts = cloud(&spec, 3 * PARALLEL_MIN_POINTS, 3);
        let small = cloud(&spec, 2_000, 11);
        let bits = |g: &[f32]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut one = vec![0.0; PointNet::grid_len(cells)];
        let first = spec
            .pillarize_pooled_on(
                &pts,
                &mut PillarWork::default(),
                &net,
                &mut one,
                &mut Vec::new(),
                1,
            )
            .unwrap();
        assert!(first.counts.kept >= PARALLEL_MIN_POINTS);
        for threads in [2, 3, 8] {
            let mut work = PillarWork::default();
            let mut many = vec![0.0; PointNet::grid_len(cells)];
            let mut dirty = Vec::new();
            // the dense cloud, a small one in between (its cells cleared
            // again), the dense one again
            for p in [&pts, &small, &pts] {
                let scan = spec
                    .pillarize_pooled_on(p, &mut work, &net, &mut many, &mut dirty, threads)
                    .unwrap();
                let mut fresh = vec![0.0; PointNet::grid_len(cells)];
                spec.pillarize_pooled_on(
                    p,
                    &mut PillarWork::default(),
                    &net,
                    &mut fresh,
                    &mut Vec::new(),
                    1,
                )
                .unwrap();
                assert_eq!(bits(&many), bits(&fresh), "{threads} threads");
                assert_eq!(scan.counts == first.counts, std::ptr::eq(p, &pts));
            }
        }
    }

    #[test]
    fn a_wrong_grid_or_no_classified_points_is_refused_and_leaves_the_grid() {
        let spec = PillarSpec::default();
        let net = net();
        let cells = spec.grid.cell_count();
        let pts = cloud(&spec, 500, 0);
        let mut work = PillarWork::default();
        let mut grid = vec![0.0; PointNet::grid_len(cells)];
        let mut dirty = Vec::new();
        spec.pillarize_pooled_on(&pts, &mut work, &net, &mut grid, &mut dirty, 1)
            .unwrap();
        let (before, dirty_before) = (grid.clone(), dirty.clone());
        let e = spec
            .pool_classified(&mut work, &net, &mut grid, &mut dirty)
            .unwrap_err();
        assert!(e.to_string().contains("classify_on first"), "{e}");
        spec.classify_on(&pts, &mut work, 1);
        let e = spec
            .pool_classified(&mut work, &net, &mut grid[1..], &mut dirty)
            .unwrap_err();
        assert!(e.to_string().contains("pointnet.grid"), "{e}");
        let mut bad_dirty = vec![cells as u32];
        spec.classify_on(&pts, &mut work, 1);
        let e = spec
            .pool_classified(&mut work, &net, &mut grid, &mut bad_dirty)
            .unwrap_err();
        assert!(e.to_string().contains("pointnet.dirty"), "{e}");
        assert_eq!((grid, dirty), (before, dirty_before));
    }
}

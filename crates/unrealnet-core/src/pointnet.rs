//! The network's first layer, run here instead of in ONNX Runtime: the
//! PointNet (one affine map per point, Linear + BatchNorm folded on export)
//! and the cell-wise max-pool into the pillar grid.
//!
//! For every pillarised point `x` (the eight [`crate::pillar`] values) the
//! PointNet computes `y = (x / input_scale) @ weight + bias` with `weight`
//! `[8, 32]`; the grid holds, per cell and channel, `max(0, max of y over
//! the cell's points)`, and 0 in empty cells. That is the exported graph's
//! `Div`, `Gemm` and `ScatterElements(reduction = max)` into zeros, which
//! ONNX Runtime runs on one thread; here it is one pass over the points,
//! vectorised (AVX2 / AVX-512 with FMA where the CPU has them, chosen at run
//! time through [`crate::simd::with_fma`]).
//!
//! Grid layout: `[cells][channels]` row-major (`cell = row *
//! cells_per_side + col`), i.e. the graph's `[cells, 32]` pool output, which
//! the graph then reshapes to `[1, 140, 140, 32]` and transposes to NCHW.
//!
//! The service does not run [`PointNet::pool`] on per-point features: it
//! pools the points straight into the grid
//! ([`crate::pillar::PillarSpec::pillarize_pooled_on`]) with the same map
//! split into a part per point and a part per cell (`cell_split.rs`), equal
//! up to rounding. [`PointNet::pool`] stays the definition that path is
//! tested against, summing the products in ONNX Runtime's order.

use crate::error::{Error, Result};
use crate::pillar::{PILLAR_FEATURES, Pillars};

mod cell_split;
mod pooled;
pub(crate) use cell_split::{CellSplit, Row};
pub use pooled::PooledScan;

/// Output channels of the PointNet this build runs (the paper's table).
pub const POINTNET_CHANNELS: usize = 32;

/// The folded PointNet layer.
#[derive(Debug, Clone, PartialEq)]
pub struct PointNet {
    input_scale: [f32; PILLAR_FEATURES],
    /// `[input][channel]`.
    weight: [[f32; POINTNET_CHANNELS]; PILLAR_FEATURES],
    bias: [f32; POINTNET_CHANNELS],
    /// The same map as a part per point and a part per cell, for the
    /// pooled pillarisation.
    split: Box<CellSplit>,
}

impl PointNet {
    /// Builds the layer from the model's initializers: `input_scale` `[8]`,
    /// `weight` `[8, 32]` row-major (input-major), `bias` `[32]`. Refuses
    /// other sizes, non-finite values and a zero scale, naming the tensor.
    pub fn new(input_scale: &[f32], weight: &[f32], bias: &[f32]) -> Result<Self> {
        let check = |name: &str, v: &[f32], len: usize| -> Result<()> {
            if v.len() != len {
                return Err(Error::invalid(
                    format!("pointnet.{name}"),
                    format!("needs {len} values, got {}", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::invalid(
                    format!("pointnet.{name}"),
                    format!("value {i} is {}", v[i]),
                ));
            }
            Ok(())
        };
        check("input_scale", input_scale, PILLAR_FEATURES)?;
        check("weight", weight, PILLAR_FEATURES * POINTNET_CHANNELS)?;
        check("bias", bias, POINTNET_CHANNELS)?;
        if input_scale.contains(&0.0) {
            return Err(Error::invalid(
                "pointnet.input_scale",
                "a scale is 0 (every input is divided by its scale)",
            ));
        }
        let mut out = PointNet {
            input_scale: [0.0; PILLAR_FEATURES],
            weight: [[0.0; POINTNET_CHANNELS]; PILLAR_FEATURES],
            bias: [0.0; POINTNET_CHANNELS],
            split: Box::default(),
        };
        out.input_scale.copy_from_slice(input_scale);
        out.bias.copy_from_slice(bias);
        for (row, w) in out
            .weight
            .iter_mut()
            .zip(weight.chunks_exact(POINTNET_CHANNELS))
        {
            row.copy_from_slice(w);
        }
        out.split = Box::new(CellSplit::of(&out));
        Ok(out)
    }

    /// The map split per point and per cell (`cell_split.rs`).
    pub(crate) fn cell_split(&self) -> &CellSplit {
        &self.split
    }

    /// Values of the grid for `cells` cells (`cells * 32`).
    pub fn grid_len(cells: usize) -> usize {
        cells * POINTNET_CHANNELS
    }

    /// Runs the layer on every point of `pillars` and max-pools into `grid`
    /// (`[cells][32]`, [`PointNet::grid_len`] values, zeroed first).
    /// `pillars.cell_index` must be below `cells` (as
    /// [`crate::pillar::PillarSpec::pillarize`] makes them); an index that is
    /// not, or a grid of another size, is an error.
    pub fn pool(&self, pillars: &Pillars, cells: usize, grid: &mut [f32]) -> Result<()> {
        check_grid(cells, grid)?;
        grid.fill(0.0);
        self.pool_onto_zeros(pillars, cells, grid, 1)
    }

    /// [`PointNet::pool`] for a grid reused scan after scan: only the cells
    /// in `dirty` (those the previous call wrote, which this call leaves
    /// there in turn) are zeroed, not the whole grid (2.5 MB at
    /// 140 x 140 x 32). `grid` must be zero outside `dirty`: a new grid of
    /// zeros with an empty `dirty`, then written only by this function.
    pub fn pool_reusing(
        &self,
        pillars: &Pillars,
        cells: usize,
        grid: &mut [f32],
        dirty: &mut Vec<u32>,
    ) -> Result<()> {
        self.pool_reusing_on(pillars, cells, grid, dirty, 1)
    }

    /// [`PointNet::pool_reusing`] on up to `threads` threads (this one and
    /// `threads - 1` of [`crate::parts`]' pool), each owning a contiguous range of the
    /// grid's cells and the points that fall in it, from
    /// [`PARALLEL_MIN_POINTS`] points on. The grid is the same bit for
    /// bit: each cell's maximum is taken over the same values.
    pub fn pool_reusing_on(
        &self,
        pillars: &Pillars,
        cells: usize,
        grid: &mut [f32],
        dirty: &mut Vec<u32>,
        threads: usize,
    ) -> Result<()> {
        check_grid(cells, grid)?;
        clear_cells(grid, dirty);
        let result = self.pool_onto_zeros(pillars, cells, grid, threads);
        // a refused call wrote nothing: the grid is all zeros again
        if result.is_ok() {
            dirty.extend_from_slice(&pillars.occupied_cells);
        }
        result
    }

    /// The pool into a grid of zeros, on up to `threads` threads.
    fn pool_onto_zeros(
        &self,
        pillars: &Pillars,
        cells: usize,
        grid: &mut [f32],
        threads: usize,
    ) -> Result<()> {
        if let Some(&bad) = pillars
            .cell_index
            .iter()
            .find(|&&i| !(0..cells as i64).contains(&i))
        {
            return Err(Error::invalid(
                "pillars.cell_index",
                format!("cell {bad} is outside the grid's {cells} cells"),
            ));
        }
        if pillars.features.len() != pillars.cell_index.len() {
            return Err(Error::invalid(
                "pillars",
                format!(
                    "{} feature rows for {} cell indices",
                    pillars.features.len(),
                    pillars.cell_index.len()
                ),
            ));
        }
        let threads = if pillars.cell_index.len() < PARALLEL_MIN_POINTS {
            1
        } else {
            threads.clamp(1, MAX_POOL_THREADS)
        };
        // one part per thread (one part, on this thread, below the threshold)
        let part_cells = cells.div_ceil(threads);
        let parts = grid
            .chunks_mut(part_cells * POINTNET_CHANNELS)
            .enumerate()
            .map(|(k, grid)| Pool {
                net: self,
                pillars,
                first_cell: k * part_cells,
                grid,
            })
            .map(|part| move || crate::simd::with_fma(part));
        crate::parts::run(parts, threads > 1);
        Ok(())
    }
}

pub use crate::parts::PARALLEL_MIN_POINTS;

/// Most threads one pool uses.
const MAX_POOL_THREADS: usize = 8;

/// Zeroes the channels of the cells in `dirty` (a reused grid's cells the
/// last pool wrote; one past the grid is skipped) and empties `dirty`.
pub(crate) fn clear_cells(grid: &mut [f32], dirty: &mut Vec<u32>) {
    for (j, &cell) in dirty.iter().enumerate() {
        // the cells are in the order a scan met them: ask for a later
        // one's row early
        if let Some(&ahead) = dirty.get(j + PREFETCH_AHEAD) {
            prefetch_row(grid, ahead as usize);
        }
        let start = cell as usize * POINTNET_CHANNELS;
        if let Some(c) = grid.get_mut(start..start + POINTNET_CHANNELS) {
            c.fill(0.0);
        }
    }
    dirty.clear();
}

pub(crate) fn check_grid(cells: usize, grid: &[f32]) -> Result<()> {
    if grid.len() != PointNet::grid_len(cells) {
        return Err(Error::invalid(
            "pointnet.grid",
            format!(
                "needs {} values for {cells} cells, got {}",
                PointNet::grid_len(cells),
                grid.len()
            ),
        ));
    }
    Ok(())
}

/// How far ahead the pools' loops ask for a cell ([`prefetch_row`]):
/// points in a loop over the points ([`pool_points`], the pooled pass's),
/// cells in a loop over cells ([`clear_cells`], the pooled pass's finish).
pub(crate) const PREFETCH_AHEAD: usize = 16;

/// Asks for the grid row (two cache lines) of cell `cell` of `grid`; a cell
/// past the end is harmless ([`crate::simd::prefetch`]).
#[inline(always)]
pub(crate) fn prefetch_row(grid: &[f32], cell: usize) {
    crate::simd::prefetch(grid, cell * POINTNET_CHANNELS);
    crate::simd::prefetch(grid, cell * POINTNET_CHANNELS + POINTNET_CHANNELS / 2);
}

/// The loop of [`PointNet::pool`] over the cells from `first_cell` on that
/// `grid` (a part of the whole grid) holds, as a [`crate::simd::FmaKernel`].
struct Pool<'a> {
    net: &'a PointNet,
    pillars: &'a Pillars,
    first_cell: usize,
    grid: &'a mut [f32],
}

impl crate::simd::FmaKernel for Pool<'_> {
    type Output = ();
    #[inline(always)]
    fn run<const FMA: bool>(self) {
        pool_points::<FMA>(self.net, self.pillars, self.first_cell, self.grid);
    }
}

/// The loop of [`PointNet::pool`] for the points whose cells `grid` holds
/// (cells `first_cell..`); `FUSED` uses `mul_add` (one instruction with
/// FMA). Indices were checked by the caller.
#[inline(always)]
fn pool_points<const FUSED: bool>(
    net: &PointNet,
    pillars: &Pillars,
    first_cell: usize,
    grid: &mut [f32],
) {
    let cells = &pillars.cell_index;
    let part_cells = grid.len() / POINTNET_CHANNELS;
    // a cell's place in this part, `part_cells` or more when not in it
    let local = |cell: i64| (cell as usize).wrapping_sub(first_cell);
    for (i, (x, &cell)) in pillars.features.iter().zip(cells).enumerate() {
        let k = local(cell);
        if k >= part_cells {
            continue;
        }
        // the grid (2.5 MB) is written in the points' order, not the
        // cells': ask for a later point's cell (two cache lines) early
        if let Some(&ahead) = cells.get(i + PREFETCH_AHEAD)
            && local(ahead) < part_cells
        {
            prefetch_row(grid, local(ahead));
        }
        let y = affine::<FUSED>(net, x);
        let start = k * POINTNET_CHANNELS;
        let out = &mut grid[start..start + POINTNET_CHANNELS];
        for (o, v) in out.iter_mut().zip(y) {
            *o = o.max(v);
        }
    }
}

/// `(x / input_scale) @ weight + bias` for one point: the products summed
/// over the inputs in order, then the bias added (the order of ONNX
/// Runtime's Gemm with a bias).
#[inline(always)]
fn affine<const FUSED: bool>(
    net: &PointNet,
    x: &[f32; PILLAR_FEATURES],
) -> [f32; POINTNET_CHANNELS] {
    // the eight divisions as one vector division
    let xs: [f32; PILLAR_FEATURES] = std::array::from_fn(|k| x[k] / net.input_scale[k]);
    let mut acc = [0.0f32; POINTNET_CHANNELS];
    for (&xk, w) in xs.iter().zip(&net.weight) {
        for (a, &wk) in acc.iter_mut().zip(w) {
            *a = if FUSED {
                xk.mul_add(wk, *a)
            } else {
                *a + xk * wk
            };
        }
    }
    for (a, b) in acc.iter_mut().zip(&net.bias) {
        *a += b;
    }
    acc
}

/// A layer for tests: input scales `scale`, fixed weights of both signs.
#[cfg(test)]
pub(crate) fn test_net(scale: [f32; PILLAR_FEATURES]) -> PointNet {
    let weight: Vec<f32> = (0..PILLAR_FEATURES * POINTNET_CHANNELS)
        .map(|i| ((i * 37 % 17) as f32 - 8.0) / 8.0)
        .collect();
    let bias: Vec<f32> = (0..POINTNET_CHANNELS)
        .map(|c| c as f32 / 32.0 - 0.5)
        .collect();
    PointNet::new(&scale, &weight, &bias).expect("test weights")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net() -> PointNet {
        test_net([1.0, 2.0, 1.0, 0.5, 1.0, 1.0, 4.0, 1.0])
    }

    /// The textbook formula, in f64.
    fn reference(net: &PointNet, x: &[f32; 8]) -> Vec<f64> {
        (0..POINTNET_CHANNELS)
            .map(|c| {
                let dot: f64 = (0..8)
                    .map(|k| {
                        f64::from(x[k]) / f64::from(net.input_scale[k])
                            * f64::from(net.weight[k][c])
                    })
                    .sum();
                dot + f64::from(net.bias[c])
            })
            .collect()
    }

    #[test]
    fn pool_is_relu_of_the_max_per_cell_and_zero_where_empty() {
        let net = net();
        let pts = [
            [0.1, -0.2, 0.3, 0.01, -0.02, 0.0, 0.05, 0.7],
            [1.0, 0.5, -0.3, -0.01, 0.02, 0.1, 0.0, 0.7],
            [-2.0, 1.5, 0.2, 0.0, 0.0, 0.0, 0.0, 0.69],
        ];
        let pillars = Pillars {
            features: pts.to_vec(),
            cell_index: vec![2, 2, 0],
            ..Pillars::default()
        };
        let mut grid = vec![f32::NAN; PointNet::grid_len(4)];
        net.pool(&pillars, 4, &mut grid).unwrap();
        assert_eq!(grid.len(), 4 * POINTNET_CHANNELS);
        let (r0, r1, r2) = (
            reference(&net, &pts[0]),
            reference(&net, &pts[1]),
            reference(&net, &pts[2]),
        );
        for c in 0..POINTNET_CHANNELS {
            let cell2 = r0[c].max(r1[c]).max(0.0);
            let cell0 = r2[c].max(0.0);
            assert!(
                (f64::from(grid[2 * POINTNET_CHANNELS + c]) - cell2).abs() < 1e-5,
                "cell 2 ch {c}"
            );
            assert!((f64::from(grid[c]) - cell0).abs() < 1e-5, "cell 0 ch {c}");
            assert_eq!(grid[POINTNET_CHANNELS + c], 0.0, "empty cell 1");
            assert_eq!(grid[3 * POINTNET_CHANNELS + c], 0.0, "empty cell 3");
        }
        assert!(grid.iter().any(|&v| v > 0.0));
        // the reusing pool gives the same grid, scan after scan, with only
        // the written cells cleared in between
        let mut reused = vec![0.0; PointNet::grid_len(4)];
        let mut dirty = Vec::new();
        let first = Pillars {
            occupied_cells: vec![2, 0],
            ..pillars.clone()
        };
        let other = Pillars {
            features: vec![pts[1]],
            cell_index: vec![1],
            occupied_cells: vec![1],
            ..Pillars::default()
        };
        for p in [&first, &other, &first] {
            net.pool_reusing(p, 4, &mut reused, &mut dirty).unwrap();
            let mut fresh = vec![0.0; PointNet::grid_len(4)];
            net.pool(p, 4, &mut fresh).unwrap();
            assert_eq!(reused, fresh);
        }
    }

    #[test]
    fn bad_weights_and_cells_are_refused_by_name() {
        let w = vec![0.0; PILLAR_FEATURES * POINTNET_CHANNELS];
        let e = PointNet::new(&[1.0; 8], &w[1..], &[0.0; 32]).unwrap_err();
        assert!(e.to_string().contains("pointnet.weight"), "{e}");
        let mut s = [1.0; 8];
        s[3] = f32::NAN;
        let e = PointNet::new(&s, &w, &[0.0; 32]).unwrap_err();
        assert!(
            e.to_string().contains("input_scale") && e.to_string().contains("value 3"),
            "{e}"
        );
        let pillars = Pillars {
            features: vec![[0.0; 8]],
            cell_index: vec![9],
            ..Pillars::default()
        };
        let mut grid = vec![0.0; PointNet::grid_len(4)];
        let e = net().pool(&pillars, 4, &mut grid).unwrap_err();
        assert!(e.to_string().contains("cell 9"), "{e}");
        let e = net().pool(&pillars, 4, &mut grid[1..]).unwrap_err();
        assert!(e.to_string().contains("pointnet.grid"), "{e}");
    }

    /// One point at a time, the products summed in input order with the
    /// instruction the CPU's kernel uses: the grid the pool must equal bit
    /// for bit, whatever it does to go faster (one point or several, runs
    /// of points in one cell, cells in a scattered order).
    #[test]
    fn the_pool_is_one_point_at_a_time_bit_for_bit() {
        let net = net();
        #[cfg(target_arch = "x86_64")]
        let fused = std::arch::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let fused = false;
        let cells = 50;
        for n in [1usize, 2, 7, 301] {
            let features: Vec<[f32; 8]> = (0..n)
                .map(|i| std::array::from_fn(|k| ((i * 29 + k * 11) % 89) as f32 / 37.0 - 1.1))
                .collect();
            // runs of one cell, then cells in a scattered order
            let cell_index: Vec<i64> = (0..n)
                .map(|i| {
                    if i < n / 2 {
                        (i / 4 % cells) as i64
                    } else {
                        ((i * 17) % cells) as i64
                    }
                })
                .collect();
            let pillars = Pillars {
                features: features.clone(),
                cell_index: cell_index.clone(),
                ..Pillars::default()
            };
            let mut grid = vec![0.0; PointNet::grid_len(cells)];
            net.pool(&pillars, cells, &mut grid).unwrap();
            let mut want = vec![0.0f32; PointNet::grid_len(cells)];
            for (x, &cell) in features.iter().zip(&cell_index) {
                for c in 0..POINTNET_CHANNELS {
                    let mut acc = 0.0f32;
                    for ((&xk, s), w) in x.iter().zip(&net.input_scale).zip(&net.weight) {
                        let xk = xk / s;
                        acc = if fused {
                            xk.mul_add(w[c], acc)
                        } else {
                            acc + xk * w[c]
                        };
                    }
                    let y = acc + net.bias[c];
                    let g = &mut want[cell as usize * POINTNET_CHANNELS + c];
                    *g = g.max(y);
                }
            }
            let bits = |g: &[f32]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&grid), bits(&want), "{n} points");
            assert!(grid.iter().any(|&v| v > 0.0));
        }
    }

    #[test]
    fn the_pool_on_several_threads_is_the_same_grid_bit_for_bit() {
        let net = net();
        let cells = 140 * 140;
        // a cloud past the threshold, cells all over the grid (and many
        // points per cell), values that differ per point
        let n = PARALLEL_MIN_POINTS + 5_000;
        let features: Vec<[f32; 8]> = (0..n)
            .map(|i| std::array::from_fn(|k| ((i * 31 + k * 7) % 97) as f32 / 48.0 - 1.0))
            .collect();
        let cell_index: Vec<i64> = (0..n)
            .map(|i| ((i * 7919) % cells) as i64 / 3 * 3)
            .collect();
        let mut occupied: Vec<u32> = cell_index.iter().map(|&c| c as u32).collect();
        occupied.sort_unstable();
        occupied.dedup();
        let pillars = Pillars {
            features,
            cell_index,
            occupied_cells: occupied,
            ..Pillars::default()
        };
        let mut one = vec![0.0; PointNet::grid_len(cells)];
        net.pool_reusing_on(&pillars, cells, &mut one, &mut Vec::new(), 1)
            .unwrap();
        assert!(one.iter().filter(|v| **v > 0.0).count() > 10_000);
        for threads in [2, 3, 8] {
            let mut many = vec![0.0; PointNet::grid_len(cells)];
            let mut dirty = Vec::new();
            // twice: the second call clears what the first wrote
            for _ in 0..2 {
                net.pool_reusing_on(&pillars, cells, &mut many, &mut dirty, threads)
                    .unwrap();
                let bits = |g: &[f32]| g.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&many), bits(&one), "{threads} threads");
            }
        }
    }
}

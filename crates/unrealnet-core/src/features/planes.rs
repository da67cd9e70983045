//! The plane fits of step 3 (the parent module's doc): per cell, PCA of
//! the elevations within a disc, by running moments along each row.

use super::jobs::{run_jobs, split_even};
use crate::eigen3::smallest_eigen_batch;
use crate::grid::GridSpec;

/// Disc cells within `radius_m`: the reach in rows and, per row offset
/// `-reach..=reach`, the half-width in columns (cells whose centres lie
/// within the radius of the centre cell's centre).
pub(super) fn disc(radius_m: f64, cell_size_m: f64) -> (usize, Vec<usize>) {
    let radius_cells = radius_m / cell_size_m;
    // + 1e-9: 0.3 / 0.1 is 2.9999999999999996 in floating point
    let reach = (radius_cells + 1e-9).floor() as usize;
    let half = (0..=2 * reach)
        .map(|i| {
            let dy = i as f64 - reach as f64;
            ((radius_cells * radius_cells - dy * dy).max(0.0).sqrt() + 1e-9).floor() as usize
        })
        .collect();
    (reach, half)
}

/// Slope and roughness for both disc radii of every cell in `mask` into
/// `out` (left as they are elsewhere, NaN in a fresh map), rows split over
/// `threads`.
pub(super) fn fit_planes(
    grid: &GridSpec,
    elevation: &[f32],
    radii_m: [f64; 2],
    min_cells: usize,
    mask: &[bool],
    threads: usize,
    out: [(&mut [f32], &mut [f32]); 2],
) {
    let n = grid.cells_per_side;
    // Heights relative to the mean elevation keep the moments well scaled.
    let (sum, count) = elevation
        .iter()
        .filter(|e| e.is_finite())
        .fold((0.0f64, 0usize), |(s, c), &e| (s + f64::from(e), c + 1));
    let z_ref = if count > 0 { sum / count as f64 } else { 0.0 };
    let discs = radii_m.map(|r| disc(r, grid.cell_size_m));
    let min_xy_det = MIN_XY_DET_CELLS4 * grid.cell_size_m.powi(4);
    // a few thousand fits cost less than starting a thread
    let threads = if mask.iter().filter(|&&m| m).count() < 4096 {
        1
    } else {
        threads
    };
    let mut jobs = Vec::new();
    let [(s0, r0), (s1, r1)] = out;
    let mut rest = [s0, r0, s1, r1];
    for rows in split_even(n, threads) {
        let parts = rest.map(|layer| layer.split_at_mut(rows.len() * n));
        let (mine, others): (Vec<_>, Vec<_>) = parts.into_iter().unzip();
        rest = others
            .try_into()
            .unwrap_or_else(|_| unreachable!("four layers"));
        let [a, b, c, d]: [&mut [f32]; 4] = mine
            .try_into()
            .unwrap_or_else(|_| unreachable!("four layers"));
        jobs.push((rows, [(a, b), (c, d)]));
    }
    run_jobs(jobs, |(rows, mut outs)| {
        let mut fitter = PlaneFitter::new(
            grid,
            elevation,
            z_ref,
            discs.iter().map(|d| d.0).max().unwrap_or(0),
        );
        let mut fits: [Fits; 2] = Default::default();
        let mut moments: [Vec<f64>; 10] = std::array::from_fn(|_| vec![0.0; n]);
        for r in rows.clone() {
            // only the columns from the row's first to its last masked cell
            let row_mask = &mask[r * n..(r + 1) * n];
            let Some(first) = row_mask.iter().position(|&m| m) else {
                continue;
            };
            let last = row_mask.iter().rposition(|&m| m).unwrap_or(first);
            fitter.advance_to(r);
            for (((reach, half), fit), (slope, rough)) in
                discs.iter().zip(&mut fits).zip(outs.iter_mut())
            {
                let row = DiscRow {
                    r,
                    cols: first..last + 1,
                    reach: *reach,
                    half,
                };
                fitter.row_moments(&row, &mut moments);
                for c in first..=last {
                    if row_mask[c] && moments[0][c] >= min_cells as f64 {
                        let m: [f64; 10] = std::array::from_fn(|k| moments[k][c]);
                        fit.cells.push(((r - rows.start) * n + c) as u32);
                        fit.counts.push(m[0]);
                        fit.cov.push(covariance(&m));
                    }
                }
                // solve in batches that stay small (cache, no fresh pages)
                if fit.cells.len() >= Fits::BATCH {
                    fit.solve_into(slope, rough, min_xy_det);
                }
            }
        }
        for (fit, (slope, rough)) in fits.iter_mut().zip(outs) {
            fit.solve_into(slope, rough, min_xy_det);
        }
    });
}

/// Smallest determinant of the cell centres' xy covariance (cell⁴) for a
/// disc to define a plane.
///
/// Elevations whose cells lie on one line in xy (a floor seen by a single
/// scan line, the one row of cells a thin wall's top fills) say nothing
/// about the slope across that line: the PCA then returns the vertical plane
/// through the line, slope π/2, however flat the cells are. Such discs get
/// no plane (NaN), like discs with too few cells. On the cell lattice the
/// determinant is 0 for collinear centres (about 1e-10 cell⁴ after rounding
/// in the moments) and 1/27 cell⁴ for the least spread centres that are not
/// (three neighbours in a right triangle; no subset of the 113-cell disc of
/// the footprint radius, searched over every line plus one cell and 200,000
/// random subsets, goes lower).
pub(super) const MIN_XY_DET_CELLS4: f64 = 1e-6;

/// Whether the cells of a disc with covariance `cov` (`[cxx, cxy, cxz, cyy,
/// cyz, czz]`, m²) span an area: xy determinant above `min_det` (m⁴).
#[inline]
pub(super) fn spans_an_area(cov: &[f64; 6], min_det: f64) -> bool {
    cov[0] * cov[3] - cov[1] * cov[1] > min_det
}

/// One row of disc sums to compute: row `r`, columns `cols`, of the disc
/// `(reach, half)` ([`disc`]).
pub(super) struct DiscRow<'a> {
    r: usize,
    cols: std::ops::Range<usize>,
    reach: usize,
    half: &'a [usize],
}

/// Pending plane fits of one disc radius over a block of rows.
#[derive(Default)]
pub(super) struct Fits {
    /// Cell index within the block.
    cells: Vec<u32>,
    /// Elevation cells in the disc.
    counts: Vec<f64>,
    /// Their covariance `[cxx, cxy, cxz, cyy, cyz, czz]`.
    cov: Vec<[f64; 6]>,
    /// Solver outputs: smallest eigenvalue, |z| of its vector, plane defined.
    lambda: Vec<f64>,
    normal_z: Vec<f64>,
    ok: Vec<bool>,
}

impl Fits {
    /// Fits solved together (about 100 KB of covariances).
    const BATCH: usize = 2048;

    /// Solves the pending fits, writes slope (rad) and roughness (m) of
    /// each whose cells span an area (xy determinant above `min_xy_det`,
    /// m⁴: [`MIN_XY_DET_CELLS4`]; the others stay NaN), and empties the
    /// batch.
    fn solve_into(&mut self, slope: &mut [f32], rough: &mut [f32], min_xy_det: f64) {
        let k = self.cells.len();
        for v in [&mut self.lambda, &mut self.normal_z] {
            v.clear();
            v.resize(k, 0.0);
        }
        self.ok.clear();
        self.ok.resize(k, false);
        smallest_eigen_batch(
            &self.cov,
            &mut self.lambda,
            &mut self.normal_z,
            &mut self.ok,
        );
        for i in 0..k {
            if self.ok[i] && spans_an_area(&self.cov[i], min_xy_det) {
                let cell = self.cells[i] as usize;
                slope[cell] = acos_unit(self.normal_z[i].min(1.0)) as f32;
                let n = self.counts[i];
                rough[cell] = (self.lambda[i] * n / (n - 1.0)).sqrt() as f32;
            }
        }
        self.cells.clear();
        self.counts.clear();
        self.cov.clear();
    }
}

/// Disc sums of plane-fit moments over an elevation layer, by row prefix sums.
///
/// Within one grid row x is constant, so a row span's x moments follow from
/// its count and y, z sums: the prefix sums hold only the six moments
/// 1, y, z, yy, yz, zz (y in metres from the left column, z from `z_ref`),
/// one array per moment so that a whole row of discs is summed in vector
/// loops. Only the rows within `reach` of the current row are kept, in a
/// ring of `2 reach + 1` rows (small enough to stay in cache).
pub(super) struct PlaneFitter<'a> {
    n: usize,
    cell_size_m: f64,
    elevation: &'a [f32],
    z_ref: f64,
    reach: usize,
    /// Ring slot `rr % ring` holds row `rr`'s prefix sums, `(n + 1)` values
    /// per moment, for the rows in `ready`.
    ring: usize,
    ready: std::ops::Range<usize>,
    prefix: [Vec<f64>; 6],
}

/// [`PlaneFitter::row_moments_portable`] as a [`crate::simd::Kernel`].
pub(super) struct RowMoments<'a, 'f>(&'a PlaneFitter<'f>, &'a DiscRow<'a>, &'a mut [Vec<f64>; 10]);

impl crate::simd::Kernel for RowMoments<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        PlaneFitter::row_moments_portable(self.0, self.1, self.2);
    }
}

impl<'a> PlaneFitter<'a> {
    fn new(grid: &GridSpec, elevation: &'a [f32], z_ref: f64, reach: usize) -> Self {
        let n = grid.cells_per_side;
        let ring = 2 * reach + 1;
        Self {
            n,
            cell_size_m: grid.cell_size_m,
            elevation,
            z_ref,
            reach,
            ring,
            ready: 0..0,
            prefix: std::array::from_fn(|_| vec![0.0f64; ring * (n + 1)]),
        }
    }

    /// Makes the prefix rows within `reach` of row `r` ready (rows must come
    /// in increasing order).
    fn advance_to(&mut self, r: usize) {
        let want = r.saturating_sub(self.reach)..(r + self.reach + 1).min(self.n);
        let from = if self.ready.end > want.start && self.ready.start <= want.start {
            self.ready.end
        } else {
            want.start
        };
        for rr in from..want.end {
            self.fill_row(rr);
        }
        self.ready = want;
    }

    fn fill_row(&mut self, r: usize) {
        let (n, s) = (self.n, self.cell_size_m);
        let base = (r % self.ring) * (n + 1);
        let row = &self.elevation[r * n..(r + 1) * n];
        let mut m = [0.0f64; 6];
        for (c, &e) in row.iter().enumerate() {
            if e.is_finite() {
                let (y, z) = (c as f64 * s, f64::from(e) - self.z_ref);
                let add = [1.0, y, z, y * y, y * z, z * z];
                for k in 0..6 {
                    m[k] += add[k];
                }
            }
            for (prefix, &mk) in self.prefix.iter_mut().zip(&m) {
                prefix[base + c + 1] = mk;
            }
        }
        // `prefix[k][base]` (the empty span) is never written: it stays 0
    }

    /// The disc moments 1, x, y, z, xx, xy, xz, yy, yz, zz (x relative to
    /// the row) of the columns `row.cols` of row `row.r`, into `m[k][c]`.
    fn row_moments(&self, row: &DiscRow, m: &mut [Vec<f64>; 10]) {
        crate::simd::with_avx512f(RowMoments(self, row, m));
    }

    #[inline(always)]
    fn row_moments_portable(this: &Self, row: &DiscRow, m: &mut [Vec<f64>; 10]) {
        let DiscRow {
            r,
            ref cols,
            reach,
            half,
        } = *row;
        let cols = cols.clone();
        let n = this.n;
        for layer in m.iter_mut() {
            layer[cols.clone()].fill(0.0);
        }
        for (i, &h) in half.iter().enumerate() {
            let rr = (r + i).wrapping_sub(reach);
            if rr >= n {
                continue; // above the first or below the last row
            }
            let x = (i as f64 - reach as f64) * this.cell_size_m;
            let base = (rr % this.ring) * (n + 1);
            let p: [&[f64]; 6] = std::array::from_fn(|k| &this.prefix[k][base..base + n + 1]);
            // Column c sums prefix[hi] - prefix[lo], lo = max(c - h, 0),
            // hi = min(c + h + 1, n): where neither bound clips (`mid`) in
            // vector loops, the other columns one by one.
            let mid = h.max(cols.start)..n.saturating_sub(h).min(cols.end);
            let mid = if mid.start < mid.end {
                mid
            } else {
                cols.end..cols.end
            };
            for c in (cols.start..mid.start).chain(mid.end..cols.end) {
                let (lo, hi) = (c.saturating_sub(h), (c + h + 1).min(n));
                let s: [f64; 6] = std::array::from_fn(|k| p[k][hi] - p[k][lo]);
                add_span(m, c, s, x);
            }
            let len = mid.len();
            if len == 0 {
                continue;
            }
            // One short loop per moment (a few streams each, so each one
            // vectorises): s_k = b_k - a_k over the span, x moments scaled.
            let (lo0, hi0) = (mid.start - h, mid.start + h + 1);
            let span = |k: usize| (&p[k][lo0..lo0 + len], &p[k][hi0..hi0 + len]);
            let [m0, m1, m2, m3, m4, m5, m6, m7, m8, m9] = m;
            let (a0, b0) = span(0);
            add_diff(&mut m0[mid.clone()], a0, b0, 1.0);
            add_diff(&mut m1[mid.clone()], a0, b0, x);
            add_diff(&mut m4[mid.clone()], a0, b0, x * x);
            let (a1, b1) = span(1);
            add_diff(&mut m2[mid.clone()], a1, b1, 1.0);
            add_diff(&mut m5[mid.clone()], a1, b1, x);
            let (a2, b2) = span(2);
            add_diff(&mut m3[mid.clone()], a2, b2, 1.0);
            add_diff(&mut m6[mid.clone()], a2, b2, x);
            for (k, dst) in [(3, m7), (4, m8), (5, m9)] {
                let (ak, bk) = span(k);
                add_diff(&mut dst[mid.clone()], ak, bk, 1.0);
            }
        }
    }
}

/// `dst[j] += (b[j] - a[j]) * scale`.
#[inline(always)]
pub(super) fn add_diff(dst: &mut [f64], a: &[f64], b: &[f64], scale: f64) {
    for ((d, &a), &b) in dst.iter_mut().zip(a).zip(b) {
        *d += (b - a) * scale;
    }
}

/// Adds one row span's sums `s` (of 1, y, z, yy, yz, zz) at row offset `x`
/// (m) to column `c`'s moments.
#[inline(always)]
pub(super) fn add_span(m: &mut [Vec<f64>; 10], c: usize, s: [f64; 6], x: f64) {
    m[0][c] += s[0];
    m[1][c] += s[0] * x;
    m[2][c] += s[1];
    m[3][c] += s[2];
    m[4][c] += s[0] * x * x;
    m[5][c] += s[1] * x;
    m[6][c] += s[2] * x;
    m[7][c] += s[3];
    m[8][c] += s[4];
    m[9][c] += s[5];
}

/// The covariance `[cxx, cxy, cxz, cyy, cyz, czz]` of the moments `m`
/// (count, first and second moments of x, y, z).
pub(super) fn covariance(m: &[f64; 10]) -> [f64; 6] {
    let inv = 1.0 / m[0];
    let (mx, my, mz) = (m[1] * inv, m[2] * inv, m[3] * inv);
    [
        m[4] * inv - mx * mx,
        m[5] * inv - mx * my,
        m[6] * inv - mx * mz,
        m[7] * inv - my * my,
        m[8] * inv - my * mz,
        m[9] * inv - mz * mz,
    ]
}

/// `acos(x)` for `x` in [0, 1], Abramowitz & Stegun 4.4.46 (|error| <= 2e-8
/// rad), several times cheaper than libm's.
#[inline]
pub(super) fn acos_unit(x: f64) -> f64 {
    let p = 1.570_796_305_0
        + x * (-0.214_598_801_6
            + x * (0.088_978_987_4
                + x * (-0.050_174_304_3
                    + x * (0.030_891_881_0
                        + x * (-0.017_088_125_6 + x * (0.006_670_090_1 + x * -0.001_262_491_1))))));
    (1.0 - x).sqrt() * p
}

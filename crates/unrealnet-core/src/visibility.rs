//! 2.5-D visibility clearing in polar form: which cells of an elevation map
//! a scan's rays pass *below* the mapped surface (so what was mapped there
//! is gone), without walking each ray cell by cell.
//!
//! A ray from the sensor (height `z_s`, m) to its end cell at horizontal
//! distance `D` (height `z_e`) is at height `z_s + s d` at distance `d`,
//! `s = (z_e - z_s) / D` its slope. Over a map cell at distance `d` in
//! direction `θ`, the lowest ray is the one of steepest descent among the
//! rays whose direction lies in the cell's angular extent and that reach
//! past it (end beyond `d` by more than `skip_end_cells`, so the surface a
//! ray hits is never cleared by the ray itself). So the rays' end cells are
//! binned by direction (`ANGLE_BINS` over the full turn) and distance (one
//! bin per cell edge), the steepest slope kept per bin, a running minimum
//! taken outwards-in per direction, and each map cell reads the minimum over
//! the direction bins it covers at its own distance: O(cells + end cells +
//! bins) per scan, where tracing each ray costs its length in cells (tens of
//! millions of steps for a dense lidar frame).
//!
//! Geometry is in map cells, relative to the centre of the sensor's cell
//! (the sensor's position within its cell, at most half a cell, is
//! dropped); directions are those of cell centres. A cell is cleared when
//! the lowest ray over it, taken at the cell's nearer or farther edge
//! (whichever is lower), is below its threshold (the mapped elevation minus
//! the clearing margin, computed by the caller; NaN: never cleared). The
//! sensor's own cell is never cleared.

use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock, PoisonError};

/// Direction bins over the full turn: a cell at the corner of a 200-cell
/// map (141 cells out) spans about one bin.
pub const ANGLE_BINS: usize = 1024;

/// Per offset `(dr, dc)` from the sensor's cell: direction bins and
/// distance.
#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    /// First direction bin the cell covers.
    lo: u16,
    /// How many bins it covers (1..=ANGLE_BINS), wrapping past the last.
    span: u16,
    /// Direction bin of its centre.
    centre: u16,
    /// Distance of its centre from the sensor cell's centre, cells.
    dist: f32,
}

/// The offset table of an `n x n` map (offsets in `[-(n-1), n-1]`), built
/// once per map size and process ([`shared_table`]).
#[derive(Debug, Clone)]
struct Table {
    n: usize,
    entries: Vec<Entry>,
}

fn bin_of(theta: f64) -> i64 {
    ((theta + PI) / (2.0 * PI) * ANGLE_BINS as f64).floor() as i64
}

impl Table {
    fn new(n: usize) -> Self {
        let side = 2 * n - 1;
        let mut entries = vec![Entry::default(); side * side];
        let half = n as i64 - 1;
        for dr in -half..=half {
            for dc in -half..=half {
                let (fr, fc) = (dr as f64, dc as f64);
                let centre = fc.atan2(fr);
                let (mut lo, mut hi) = (0.0f64, 0.0f64);
                if dr != 0 || dc != 0 {
                    for (er, ec) in [(-0.5, -0.5), (-0.5, 0.5), (0.5, -0.5), (0.5, 0.5)] {
                        let a = (fc + ec).atan2(fr + er);
                        let mut d = a - centre;
                        if d > PI {
                            d -= 2.0 * PI;
                        } else if d < -PI {
                            d += 2.0 * PI;
                        }
                        lo = lo.min(d);
                        hi = hi.max(d);
                    }
                }
                let (b_lo, b_hi) = (bin_of(centre + lo), bin_of(centre + hi));
                let span = if dr == 0 && dc == 0 {
                    ANGLE_BINS as i64
                } else {
                    (b_hi - b_lo + 1).clamp(1, ANGLE_BINS as i64)
                };
                let a = ANGLE_BINS as i64;
                let k = (dr + half) as usize * side + (dc + half) as usize;
                entries[k] = Entry {
                    lo: b_lo.rem_euclid(a) as u16,
                    span: span as u16,
                    centre: bin_of(centre).rem_euclid(a).min(a - 1) as u16,
                    dist: fr.hypot(fc) as f32,
                };
            }
        }
        Table { n, entries }
    }

    #[inline]
    fn get(&self, dr: i64, dc: i64) -> Entry {
        let side = 2 * self.n - 1;
        let half = self.n as i64 - 1;
        self.entries[(dr + half) as usize * side + (dc + half) as usize]
    }
}

/// The table of `n x n` maps, shared by every map of that size in the
/// process: at 200 cells it is 1.9 MB and some 800,000 `atan2`, about 20 ms
/// of a core, which every robot's first scan paid before (a fleet that
/// starts together dropped scans in its first second for it). Built once,
/// under the lock, so a second map of the size waits for the first's.
fn shared_table(n: usize) -> Arc<Table> {
    static TABLES: OnceLock<Mutex<Vec<Arc<Table>>>> = OnceLock::new();
    let mut tables = TABLES
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(PoisonError::into_inner);
    if let Some(t) = tables.iter().find(|t| t.n == n) {
        return t.clone();
    }
    let t = Arc::new(Table::new(n));
    tables.push(t.clone());
    t
}

/// Builds the offset table of `n x n` maps now, so that no scan waits for
/// it (the service does at start, for its fused grid).
pub fn prepare(n: usize) {
    shared_table(n);
}

/// Reusable state of [`Clearing::clear`] (the offset table and the bins).
#[derive(Debug, Clone, Default)]
pub struct Clearing {
    table: Option<Arc<Table>>,
    /// `[distance][direction]`: steepest slope (m per cell) of the rays
    /// ending there, then its running minimum from the far end (a cell's
    /// bins are contiguous: one distance, neighbouring directions).
    steepest: Vec<f32>,
}

/// One scan's input to [`Clearing::clear`].
#[derive(Debug, Clone, Copy)]
pub struct Scan<'a> {
    /// Map cells per side.
    pub n: usize,
    /// The sensor's cell, `(row, col)` in the map.
    pub sensor_cell: (usize, usize),
    /// The sensor's height, m.
    pub sensor_z_m: f32,
    /// Storage index of map row `r` (`row_at[r] + col_at[c]`).
    pub row_at: &'a [usize],
    /// Storage index offset of map column `c`.
    pub col_at: &'a [usize],
    /// Per cell (storage order): the lowest ray end in it, m (+inf: none).
    pub end_z_m: &'a [f32],
    /// Per cell (storage order): a ray lower than this clears it, m (NaN:
    /// never).
    pub threshold_m: &'a [f32],
    /// Cells before a ray's end that it does not clear.
    pub skip_end_cells: usize,
}

impl Clearing {
    /// Marks in `clear` (storage order, `n * n`, not reset here) the cells
    /// that a ray passes below their threshold; returns the end cells used.
    pub fn clear(&mut self, scan: &Scan, clear: &mut [bool]) -> usize {
        let n = scan.n;
        if self.table.as_ref().is_none_or(|t| t.n != n) {
            self.table = Some(shared_table(n));
        }
        let Some(table) = self.table.as_ref() else {
            return 0;
        };
        // distance bins: one per cell edge, up to the far corner, plus the
        // skipped cells beyond it
        let radial =
            (n as f64 * std::f64::consts::SQRT_2).ceil() as usize + scan.skip_end_cells + 3;
        self.steepest.clear();
        self.steepest.resize(ANGLE_BINS * radial, f32::INFINITY);
        let (sr, sc) = (scan.sensor_cell.0 as i64, scan.sensor_cell.1 as i64);
        let mut ends = 0;
        for r in 0..n {
            let row = scan.row_at[r];
            for c in 0..n {
                let ez = scan.end_z_m[row + scan.col_at[c]];
                if !ez.is_finite() {
                    continue;
                }
                let e = table.get(r as i64 - sr, c as i64 - sc);
                if e.dist < 0.5 {
                    continue;
                }
                ends += 1;
                let slope = (ez - scan.sensor_z_m) / e.dist;
                let k = e.dist as usize * ANGLE_BINS + usize::from(e.centre);
                if slope < self.steepest[k] {
                    self.steepest[k] = slope;
                }
            }
        }
        if ends == 0 {
            return 0;
        }
        // running minimum from the far end: bin d then holds the steepest
        // ray ending at distance >= d
        for d in (0..radial - 1).rev() {
            let (near, far) = self.steepest.split_at_mut((d + 1) * ANGLE_BINS);
            let (row, next) = (&mut near[d * ANGLE_BINS..], &far[..ANGLE_BINS]);
            for (v, &f) in row.iter_mut().zip(next) {
                *v = if f < *v { f } else { *v };
            }
        }
        let skip = scan.skip_end_cells + 1;
        for r in 0..n {
            let row = scan.row_at[r];
            for c in 0..n {
                let j = row + scan.col_at[c];
                let thr = scan.threshold_m[j];
                if thr.is_nan() {
                    continue;
                }
                let e = table.get(r as i64 - sr, c as i64 - sc);
                if e.dist < 0.5 {
                    continue;
                }
                // rays ending more than `skip` cells beyond this one
                let d_bin = e.dist as usize + skip;
                if d_bin >= radial {
                    continue;
                }
                let bins = &self.steepest[d_bin * ANGLE_BINS..(d_bin + 1) * ANGLE_BINS];
                let (lo, span) = (usize::from(e.lo), usize::from(e.span));
                // the span, wrapped past the last bin in at most two pieces
                let first = &bins[lo..(lo + span).min(ANGLE_BINS)];
                let rest = &bins[..(lo + span).saturating_sub(ANGLE_BINS)];
                let s = first
                    .iter()
                    .chain(rest)
                    .fold(f32::INFINITY, |m, &v| if v < m { v } else { m });
                if !s.is_finite() {
                    continue;
                }
                let lowest = scan.sensor_z_m + (s * (e.dist - 0.5)).min(s * (e.dist + 0.5));
                if lowest < thr {
                    clear[j] = true;
                }
            }
        }
        ends
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An `n x n` map in plain row-major storage, the sensor at `sensor`,
    /// `ends` (row, col, z) and a flat threshold.
    fn run(
        n: usize,
        sensor: (usize, usize),
        z_s: f32,
        ends: &[(usize, usize, f32)],
        thr: f32,
    ) -> Vec<bool> {
        let row_at: Vec<usize> = (0..n).map(|r| r * n).collect();
        let col_at: Vec<usize> = (0..n).collect();
        let mut end_z = vec![f32::INFINITY; n * n];
        for &(r, c, z) in ends {
            end_z[r * n + c] = z;
        }
        let threshold = vec![thr; n * n];
        let mut clear = vec![false; n * n];
        Clearing::default().clear(
            &Scan {
                n,
                sensor_cell: sensor,
                sensor_z_m: z_s,
                row_at: &row_at,
                col_at: &col_at,
                end_z_m: &end_z,
                threshold_m: &threshold,
                skip_end_cells: 2,
            },
            &mut clear,
        );
        clear
    }

    #[test]
    fn a_ray_clears_what_it_passes_below_and_not_its_own_end() {
        let n = 41;
        // sensor 1 m up at (20, 20); a ray to (20, 40) ending at z = -1: at
        // distance d (cells) it is at 1 - 2 d / 20 m
        let clear = run(n, (20, 20), 1.0, &[(20, 40, -1.0)], 0.0);
        let on_ray: Vec<usize> = (0..n).filter(|&c| clear[20 * n + c]).collect();
        // below 0 from d >= 10 (taken at the far edge: 9.5), up to the
        // 3 cells before the end
        assert_eq!(on_ray, (30..=37).collect::<Vec<_>>(), "{on_ray:?}");
        // nothing off the ray's direction
        for r in 0..n {
            for c in 0..n {
                if clear[r * n + c] {
                    assert_eq!(r, 20, "cell ({r}, {c})");
                }
            }
        }
        // a threshold below every ray: nothing
        assert!(!run(n, (20, 20), 1.0, &[(20, 40, -1.0)], -5.0).contains(&true));
        // a ray that ends high (a wall at 2 m) clears nothing below 0
        assert!(!run(n, (20, 20), 1.0, &[(20, 40, 2.0)], 0.0).contains(&true));
    }

    #[test]
    fn every_direction_and_only_cells_the_ray_crosses() {
        let n = 61;
        let s = (30usize, 30usize);
        for (er, ec) in [
            (0usize, 0usize),
            (0, 60),
            (60, 0),
            (60, 60),
            (30, 0),
            (0, 30),
            (10, 55),
        ] {
            let clear = run(n, s, 0.5, &[(er, ec, -3.0)], 0.0);
            let (dr, dc) = (er as f64 - 30.0, ec as f64 - 30.0);
            let len = dr.hypot(dc);
            let mut hits = 0;
            for r in 0..n {
                for c in 0..n {
                    if !clear[r * n + c] {
                        continue;
                    }
                    hits += 1;
                    // within a cell of the segment from the sensor to the end
                    let (pr, pc) = (r as f64 - 30.0, c as f64 - 30.0);
                    let t = ((pr * dr + pc * dc) / (len * len)).clamp(0.0, 1.0);
                    let off = (pr - t * dr).hypot(pc - t * dc);
                    assert!(
                        off <= 1.0,
                        "end ({er}, {ec}): cell ({r}, {c}) is {off} cells off the ray"
                    );
                    assert!(
                        t * len < len - 2.0,
                        "end ({er}, {ec}): cell ({r}, {c}) is in the skipped end"
                    );
                }
            }
            assert!(
                hits as f64 >= 0.8 * (len - 6.0),
                "end ({er}, {ec}): {hits} cells cleared"
            );
        }
    }

    #[test]
    fn nan_thresholds_and_the_sensor_cell_are_never_cleared() {
        let n = 21;
        let row_at: Vec<usize> = (0..n).map(|r| r * n).collect();
        let col_at: Vec<usize> = (0..n).collect();
        let mut end_z = vec![f32::INFINITY; n * n];
        end_z[20 * n + 10] = -10.0;
        end_z[10 * n + 10] = -10.0; // in the sensor's own cell
        let threshold = vec![f32::NAN; n * n];
        let mut clear = vec![false; n * n];
        let mut c = Clearing::default();
        let scan = Scan {
            n,
            sensor_cell: (10, 10),
            sensor_z_m: 1.0,
            row_at: &row_at,
            col_at: &col_at,
            end_z_m: &end_z,
            threshold_m: &threshold,
            skip_end_cells: 2,
        };
        assert_eq!(c.clear(&scan, &mut clear), 1, "the sensor's cell is no ray");
        assert!(!clear.contains(&true));
        let threshold = vec![0.0; n * n];
        c.clear(
            &Scan {
                threshold_m: &threshold,
                ..scan
            },
            &mut clear,
        );
        assert!(!clear[10 * n + 10]);
        assert!(clear[15 * n + 10]);
    }

    #[test]
    fn maps_of_one_size_share_one_table() {
        let (a, b) = (shared_table(17), shared_table(17));
        assert!(Arc::ptr_eq(&a, &b));
        let c = shared_table(18);
        assert_eq!((a.n, c.n), (17, 18));
        assert!(!Arc::ptr_eq(&a, &c));
        // what a fresh Clearing takes on its first scan is that table
        prepare(17);
        assert!(Arc::ptr_eq(&a, &shared_table(17)));
    }
}

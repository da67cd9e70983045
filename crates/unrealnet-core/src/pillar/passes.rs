//! [`PillarSpec::pillarize_on`]'s three passes, on one thread or several,
//! bit for bit the same.
//!
//! 1. **Classify**, split by points: each part keeps its points that are
//!    finite, on the grid and in the height range, with their row and
//!    column, in input order, and counts the others.
//! 2. **Accumulate**, split by *rows*: every part reads all kept points in
//!    input order and adds those of its own rows to their cells. So each
//!    cell's f64 sum of z sees its points in input order (f64 addition is
//!    not associative) and each part lists its cells in the order first met,
//!    with the index of their first point; the lists are merged into
//!    `occupied_cells`.
//! 3. **Write** the features and cell indices, split by points, each part at
//!    the offset of its first kept point.
//!
//! On several threads the first part of each pass runs on the calling
//! thread and the others on [`crate::parts`]' pool; when fewer than
//! [`PARALLEL_MIN_POINTS`] points are kept, passes 2 and 3 run on the
//! calling thread (handing them over would cost more than they do).

use super::{
    CellAcc, CellStats, Kept, PARALLEL_MIN_POINTS, PILLAR_FEATURES, PillarSpec, PillarWork,
    Pillars, features_of,
};
use crate::parts::run;

/// What pass 1 counted in one part of the points.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Counts {
    pub non_finite: usize,
    pub outside_grid: usize,
    pub outside_height_range: usize,
}

pub(super) fn pillarize(
    spec: &PillarSpec,
    points_g: &[[f32; 3]],
    work: &mut PillarWork,
    threads: usize,
) -> Pillars {
    let side = spec.grid.cells_per_side();
    let Classified {
        counts,
        parts,
        spread,
    } = classify_all(spec, points_g, work, threads);
    let kept_parts = &work.kept[..parts];
    let kept: usize = kept_parts.iter().map(Vec::len).sum();

    // pass 2: per-cell accumulators and statistics, split by rows
    let part_rows = side.div_ceil(if spread { threads } else { 1 });
    let part_cells = part_rows * side;
    let row_parts = side.div_ceil(part_rows);
    work.first_met.resize_with(row_parts, Vec::new);
    run(
        work.acc
            .chunks_mut(part_cells)
            .zip(work.stats.chunks_mut(part_cells))
            .zip(work.first_met.iter_mut())
            .enumerate()
            .map(|(k, ((acc, stats), first_met))| {
                let first_row = k * part_rows;
                let cells = Cells {
                    first_row,
                    rows: part_rows.min(side - first_row),
                    side,
                    acc,
                    stats,
                };
                move || cells.accumulate(kept_parts, first_met)
            }),
        spread,
    );

    // the vectors of the last result given back ([`PillarWork::recycle`]),
    // or new ones
    let mut out = std::mem::take(&mut work.spare);
    out.occupied_cells.clear();
    out.non_finite = counts.non_finite;
    out.outside_grid = counts.outside_grid;
    out.outside_height_range = counts.outside_height_range;
    merge_first_met(&work.first_met[..row_parts], &mut out.occupied_cells);

    // pass 3: features and cell indices in input order. Every row below
    // `kept` is written by exactly one part, so rows left from the last call
    // ([`PillarWork::recycle`]) are overwritten, not cleared first
    out.features.resize(kept, [0.0; PILLAR_FEATURES]);
    out.cell_index.resize(kept, 0);
    let stats = &work.stats;
    let mut features = out.features.as_mut_slice();
    let mut cells = out.cell_index.as_mut_slice();
    let mut jobs = Vec::with_capacity(parts);
    for part in kept_parts {
        let (f, f_rest) = features.split_at_mut(part.len());
        let (i, i_rest) = cells.split_at_mut(part.len());
        (features, cells) = (f_rest, i_rest);
        jobs.push(move || write(spec, part, stats, f, i));
    }
    run(jobs.into_iter(), spread);
    out
}

/// What pass 1 left in `work.kept`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Classified {
    /// The points not kept, by reason.
    pub counts: Counts,
    /// Parts of `work.kept` filled (in input order).
    pub parts: usize,
    /// Whether the later passes split over threads: more than one thread
    /// and at least [`PARALLEL_MIN_POINTS`] points kept.
    pub spread: bool,
}

/// Pass 1: the kept points of `points_g`, split by points over up to
/// `threads` threads from [`PARALLEL_MIN_POINTS`] input points on.
pub(super) fn classify_all(
    spec: &PillarSpec,
    points_g: &[[f32; 3]],
    work: &mut PillarWork,
    threads: usize,
) -> Classified {
    let spread = threads > 1 && points_g.len() >= PARALLEL_MIN_POINTS;
    let threads = if spread { threads } else { 1 };
    let part_points = points_g.len().div_ceil(threads).max(1);
    let parts = points_g.len().div_ceil(part_points);
    work.kept.resize_with(parts, Vec::new);
    let per_part = run(
        points_g
            .chunks(part_points)
            .zip(work.kept.iter_mut())
            .map(|(points, kept)| move || classify(spec, points, kept)),
        spread,
    );
    let kept: usize = work.kept[..parts].iter().map(Vec::len).sum();
    let counts = per_part.iter().fold(Counts::default(), |a, c| Counts {
        non_finite: a.non_finite + c.non_finite,
        outside_grid: a.outside_grid + c.outside_grid,
        outside_height_range: a.outside_height_range + c.outside_height_range,
    });
    Classified {
        counts,
        parts,
        spread: spread && kept >= PARALLEL_MIN_POINTS,
    }
}

/// Pass 1 on one part: the kept points into `kept` (cleared first).
fn classify(spec: &PillarSpec, points: &[[f32; 3]], kept: &mut Vec<Kept>) -> Counts {
    kept.clear();
    let mut n = Counts::default();
    for p in points {
        if !p.iter().all(|v| v.is_finite()) {
            n.non_finite += 1;
            continue;
        }
        let Some((r, c)) = spec.grid.cell_of(f64::from(p[0]), f64::from(p[1])) else {
            n.outside_grid += 1;
            continue;
        };
        if !(spec.z_min_m..=spec.z_max_m).contains(&f64::from(p[2])) {
            n.outside_height_range += 1;
            continue;
        }
        // r, c < cells_per_side <= MAX_CELLS_PER_SIDE fit u16 (asserted in
        // the parent module)
        kept.push(Kept {
            row: r as u16,
            col: c as u16,
            p: *p,
        });
    }
    n
}

/// The cells of rows `first_row .. first_row + rows` (a grid `side` cells
/// wide): their accumulators (zero between calls) and statistics.
struct Cells<'a> {
    first_row: usize,
    rows: usize,
    side: usize,
    acc: &'a mut [CellAcc],
    stats: &'a mut [CellStats],
}

impl Cells<'_> {
    /// Pass 2 on one row range: adds the kept points of these rows (all
    /// parts read in order) to their cells, lists the cells met with the
    /// index of their first point, computes their statistics and leaves the
    /// accumulators zero.
    fn accumulate(self, kept: &[Vec<Kept>], first_met: &mut Vec<(usize, u32)>) {
        first_met.clear();
        let first_cell = self.first_row * self.side;
        for (j, k) in kept.iter().flatten().enumerate() {
            // rows before first_row wrap to huge values: outside too
            let row = usize::from(k.row).wrapping_sub(self.first_row);
            if row < self.rows {
                let local = row * self.side + usize::from(k.col);
                let a = &mut self.acc[local];
                if a.count == 0 {
                    first_met.push((j, (first_cell + local) as u32));
                    a.lowest_z = k.p[2];
                }
                a.count += 1;
                a.sum_z += f64::from(k.p[2]);
                a.lowest_z = a.lowest_z.min(k.p[2]);
            }
        }
        for &(_, cell) in first_met.iter() {
            let local = cell as usize - first_cell;
            self.stats[local] = std::mem::take(&mut self.acc[local]).stats();
        }
    }
}

/// Merges the row ranges' lists (each increasing in first point) into the
/// cells in the order first met.
pub(crate) fn merge_first_met(parts: &[Vec<(usize, u32)>], out: &mut Vec<u32>) {
    if let [only] = parts {
        out.extend(only.iter().map(|&(_, cell)| cell));
        return;
    }
    out.reserve(parts.iter().map(Vec::len).sum());
    let mut heads = vec![0usize; parts.len()];
    while let Some((_, k)) = parts
        .iter()
        .zip(&heads)
        .enumerate()
        .filter_map(|(k, (part, &h))| part.get(h).map(|&(j, _)| (j, k)))
        .min()
    {
        out.push(parts[k][heads[k]].1);
        heads[k] += 1;
    }
}

/// Pass 3 on one part of the kept points, into its slices of the output.
fn write(
    spec: &PillarSpec,
    kept: &[Kept],
    stats: &[CellStats],
    features: &mut [[f32; PILLAR_FEATURES]],
    cells: &mut [i64],
) {
    let grid = &spec.grid;
    for ((k, f), i) in kept.iter().zip(features).zip(cells) {
        let (r, c) = (usize::from(k.row), usize::from(k.col));
        let cell = grid.index(r, c);
        *f = features_of(&k.p, grid.cell_centre(r, c), &stats[cell]);
        *i = cell as i64;
    }
}

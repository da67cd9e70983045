//! Path and footprint checks over a traversability map: is this path safe
//! for my robot at my risk?
//!
//! # Frames and cells
//! Poses `(x, y, yaw)` are in the grid's frame (x forward, y left, z up,
//! metres, yaw in radians about +z from +x): for a fused map the map frame.
//! A footprint is a polygon in the robot's body frame, centred on the body
//! origin; at a pose it covers the cells whose centres lie inside it (and
//! always the cell under the pose itself, so a footprint smaller than a cell
//! still covers one). Cells of the footprint outside the grid take the
//! probability `outside` (1 only for the `free` unknown-cell policy; NaN,
//! unknown, otherwise).
//!
//! # Probabilities
//! A cell's probability `p` is the map's traversability (the product of
//! Gaussian CDFs, or the deterministic baseline), after the unknown-cell
//! policy. An unknown cell (NaN) counts as `p = 0`: a pose over unknown
//! cells is not safe unless the policy made them free.
//!
//! How the cells of a footprint combine ([`Combine`]):
//! * [`Combine::WorstCell`] (default): `P(footprint) = min_i p_i`, the upper
//!   Fréchet bound of `P(all cells traversable)`, exact when the cells'
//!   errors are fully dependent (one wrong height under the whole body, the
//!   usual failure of a smooth network prediction). The path's probability
//!   is the minimum over its poses.
//! * [`Combine::Independent`]: `P(footprint) = prod_i p_i`, assuming the
//!   cells fail independently; the path's is the product over the distinct
//!   cells the footprints sweep (each cell once). Cautious on long paths over
//!   slightly uncertain floor.
//!
//! A pose is safe at risk `r` when its probability is at least `1 - r`; the
//! path is safe when every pose is.
use crate::error::{Error, Result};
use crate::grid::GridSpec;
use crate::profile::MAX_FOOTPRINT_M;
use crate::traversability::Risk;

/// Most vertices of a footprint polygon.
pub const MAX_FOOTPRINT_VERTICES: usize = 64;

/// A robot pose on a path, in the grid's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPose {
    /// Position along x, m.
    pub x_m: f64,
    /// Position along y, m.
    pub y_m: f64,
    /// Heading about +z from +x, rad.
    pub yaw_rad: f64,
}

impl PathPose {
    /// Checks that the pose is finite; `field` names it in the error.
    pub fn check(&self, field: &str) -> Result<()> {
        if self.x_m.is_finite() && self.y_m.is_finite() && self.yaw_rad.is_finite() {
            Ok(())
        } else {
            Err(Error::invalid(
                field,
                format!(
                    "x, y and yaw must be finite, got ({}, {}, {})",
                    self.x_m, self.y_m, self.yaw_rad
                ),
            ))
        }
    }
}

/// A footprint polygon in the body frame (m), valid by construction.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    vertices_m: Vec<[f64; 2]>,
}

impl Footprint {
    /// A `length_m` (along x) by `width_m` (along y) rectangle centred on
    /// the body origin.
    pub fn rectangle(length_m: f64, width_m: f64) -> Result<Self> {
        let (hx, hy) = (0.5 * length_m, 0.5 * width_m);
        Self::polygon(vec![[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    }

    /// A simple polygon (either winding), 3 to [`MAX_FOOTPRINT_VERTICES`]
    /// finite vertices within [`MAX_FOOTPRINT_M`] of the body origin along
    /// each axis, with a non-zero area.
    pub fn polygon(vertices_m: Vec<[f64; 2]>) -> Result<Self> {
        let n = vertices_m.len();
        if !(3..=MAX_FOOTPRINT_VERTICES).contains(&n) {
            return Err(Error::invalid(
                "footprint",
                format!("needs 3 to {MAX_FOOTPRINT_VERTICES} vertices, got {n}"),
            ));
        }
        for (i, v) in vertices_m.iter().enumerate() {
            if !v
                .iter()
                .all(|c| c.is_finite() && c.abs() <= MAX_FOOTPRINT_M)
            {
                return Err(Error::invalid(
                    format!("footprint[{i}]"),
                    format!(
                        "coordinates must be finite and within {MAX_FOOTPRINT_M} m of the body origin, got {v:?}"
                    ),
                ));
            }
        }
        let fp = Footprint { vertices_m };
        if fp.area_m2() < 1e-6 {
            return Err(Error::invalid("footprint", "has no area"));
        }
        Ok(fp)
    }

    /// The vertices, body frame, m.
    pub fn vertices_m(&self) -> &[[f64; 2]] {
        &self.vertices_m
    }

    /// The polygon's area, m² (shoelace).
    pub fn area_m2(&self) -> f64 {
        let v = &self.vertices_m;
        let twice: f64 = (0..v.len())
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        0.5 * twice.abs()
    }

    /// An upper bound of the cells one pose covers on `grid` (for the
    /// request bounds, before any work).
    pub fn max_cells(&self, grid: &GridSpec) -> usize {
        let r = self
            .vertices_m
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0f64, f64::max);
        let side = (2.0 * r / grid.cell_size_m()).ceil() as usize + 2;
        side * side
    }
}

/// How a footprint's cells combine into one probability (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    /// The worst cell's probability (upper Fréchet bound).
    #[default]
    WorstCell,
    /// The product of the cells' probabilities (independent cells).
    Independent,
}

impl Combine {
    /// `worst_cell` or `independent`.
    pub fn name(self) -> &'static str {
        match self {
            Combine::WorstCell => "worst_cell",
            Combine::Independent => "independent",
        }
    }
}

impl std::str::FromStr for Combine {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "worst_cell" => Ok(Combine::WorstCell),
            "independent" => Ok(Combine::Independent),
            _ => Err(Error::invalid(
                "combine",
                format!("`{s}` must be worst_cell or independent"),
            )),
        }
    }
}

/// One cell under a footprint. `row`/`col` may lie outside the grid (then
/// `inside` is false and `probability` is the query's `outside` value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathCell {
    /// Row (grid convention: row 0 the forward-most); may be negative or
    /// past the grid for a cell outside it.
    pub row: i64,
    /// Column (col 0 the left-most); may lie outside the grid.
    pub col: i64,
    /// The cell's centre, grid frame, m.
    pub x_m: f64,
    /// The cell's centre, grid frame, m.
    pub y_m: f64,
    /// Its probability of being traversable (NaN: unknown, counted as 0).
    pub probability: f32,
    /// Whether the cell is on the grid.
    pub inside: bool,
}

impl PathCell {
    /// The probability used in the combination: NaN (unknown) is 0.
    fn p(&self) -> f64 {
        if self.probability.is_nan() {
            0.0
        } else {
            f64::from(self.probability).clamp(0.0, 1.0)
        }
    }
}

/// The verdict on one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseCheck {
    /// Probability that the whole footprint is traversable ([`Combine`]).
    pub probability: f64,
    /// Its worst cell (the lowest probability; unknown cells first).
    pub worst: PathCell,
    /// Cells under the footprint.
    pub cells: usize,
    /// Of those, unknown (NaN, including outside the grid unless `free`).
    pub unknown_cells: usize,
    /// Of those, outside the grid.
    pub outside_cells: usize,
    /// `probability >= 1 - risk`.
    pub safe: bool,
}

/// The verdict on a path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathCheck {
    /// One per pose, in order.
    pub poses: Vec<PoseCheck>,
    /// The first pose that is not safe, if any.
    pub first_unsafe: Option<usize>,
    /// Probability that the whole path is traversable ([`Combine`]).
    pub path_probability: f64,
    /// The cells of the first unsafe pose below `1 - risk` (its worst cell
    /// if none is below on its own), at most `max_unsafe_cells`.
    pub unsafe_cells: Vec<PathCell>,
    /// Whether `unsafe_cells` was cut at `max_unsafe_cells`.
    pub unsafe_cells_truncated: bool,
}

/// Bounds of one check, from the service's `[limits]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathBounds {
    /// Most poses.
    pub max_poses: usize,
    /// Most footprint cells summed over the poses (an upper bound from the
    /// footprint's extent, checked before any work).
    pub max_cells: usize,
    /// Most cells listed in [`PathCheck::unsafe_cells`].
    pub max_unsafe_cells: usize,
}

/// The cells a footprint at `pose` covers, into `out` (cleared first).
fn footprint_cells(
    grid: &GridSpec,
    probability: &[f32],
    outside: f32,
    fp: &Footprint,
    pose: &PathPose,
    out: &mut Vec<PathCell>,
) {
    out.clear();
    let (s, c) = pose.yaw_rad.sin_cos();
    let poly: Vec<[f64; 2]> = fp
        .vertices_m
        .iter()
        .map(|v| {
            [
                pose.x_m + c * v[0] - s * v[1],
                pose.y_m + s * v[0] + c * v[1],
            ]
        })
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for v in &poly {
        x0 = x0.min(v[0]);
        x1 = x1.max(v[0]);
        y0 = y0.min(v[1]);
        y1 = y1.max(v[1]);
    }
    let cs = grid.cell_size_m();
    let half = 0.5 * grid.extent_m();
    let [cx, cy] = grid.centre_xy_m();
    let n = grid.cells_per_side() as i64;
    // rows grow towards -x, cols towards -y (crate::grid conventions)
    let row_of = |x: f64| ((cx + half - x) / cs).floor() as i64;
    let col_of = |y: f64| ((cy + half - y) / cs).floor() as i64;
    let centre = |row: i64, col: i64| {
        [
            cx + half - (row as f64 + 0.5) * cs,
            cy + half - (col as f64 + 0.5) * cs,
        ]
    };
    let cell = |row: i64, col: i64| {
        let [x_m, y_m] = centre(row, col);
        let inside = (0..n).contains(&row) && (0..n).contains(&col);
        let probability = if inside {
            probability[grid.index(row as usize, col as usize)]
        } else {
            outside
        };
        PathCell {
            row,
            col,
            x_m,
            y_m,
            probability,
            inside,
        }
    };
    let (own_row, own_col) = (row_of(pose.x_m), col_of(pose.y_m));
    let mut own = false;
    // one scanline per row of cells: where the row's centre line x crosses
    // the polygon's edges, sorted, pairs bound the inside (even-odd rule);
    // the cells whose centres lie strictly between a pair are in
    let mut ys: Vec<f64> = Vec::with_capacity(poly.len());
    for row in row_of(x1)..=row_of(x0) {
        let x = centre(row, 0)[0];
        ys.clear();
        let mut j = poly.len() - 1;
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[j]);
            if (a[0] > x) != (b[0] > x) {
                ys.push(a[1] + (x - a[0]) * (b[1] - a[1]) / (b[0] - a[0]));
            }
            j = i;
        }
        ys.sort_by(f64::total_cmp);
        for pair in ys.chunks_exact(2) {
            let (lo, hi) = (pair[0], pair[1]);
            // a centre y_c = cy + half - (col + 0.5) cs in (lo, hi)
            let first = ((cy + half - hi) / cs - 0.5).floor() as i64 + 1;
            let last = ((cy + half - lo) / cs - 0.5).ceil() as i64 - 1;
            for col in first..=last {
                own |= row == own_row && col == own_col;
                out.push(cell(row, col));
            }
        }
    }
    if !own {
        out.push(cell(own_row, own_col));
    }
}

/// Whether `(x, y)` lies inside `poly` (even-odd rule; the reference the
/// scanlines are tested against).
#[cfg(test)]
fn contains(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// What to check: the poses, the footprint, the risk and how cells combine.
#[derive(Debug, Clone, PartialEq)]
pub struct PathSpec {
    /// The poses, grid frame.
    pub poses: Vec<PathPose>,
    /// The robot's footprint, body frame.
    pub footprint: Footprint,
    /// The accepted probability of failure.
    pub risk: Risk,
    /// How a footprint's cells combine.
    pub combine: Combine,
}

/// Refuses `poses` unless there are 1 to `max_poses` of them, each finite
/// (`poses[i]` named).
pub fn check_poses(poses: &[PathPose], max_poses: usize) -> Result<()> {
    if poses.is_empty() || poses.len() > max_poses {
        return Err(Error::invalid(
            "poses",
            format!(
                "needs 1 to {max_poses} poses (limits.max_path_poses), got {}",
                poses.len()
            ),
        ));
    }
    for (i, p) in poses.iter().enumerate() {
        p.check(&format!("poses[{i}]"))?;
    }
    Ok(())
}

impl PathSpec {
    /// Refuses a path past `bounds` on `grid` before any work: the poses
    /// ([`check_poses`]) and an upper bound of the footprint cells over all
    /// poses (from the footprint's extent).
    pub fn check_bounds(&self, grid: &GridSpec, bounds: &PathBounds) -> Result<()> {
        check_poses(&self.poses, bounds.max_poses)?;
        let per_pose = self.footprint.max_cells(grid);
        let total = per_pose.saturating_mul(self.poses.len());
        if total > bounds.max_cells {
            return Err(Error::invalid(
                "poses",
                format!(
                    "{} poses of a footprint covering up to {per_pose} cells of {} m are up to {total} \
                     cells, more than limits.max_path_cells ({})",
                    self.poses.len(),
                    grid.cell_size_m(),
                    bounds.max_cells
                ),
            ));
        }
        Ok(())
    }
}

/// Checks `spec` over `probability` (one per cell of `grid`, grid order;
/// NaN unknown), cells outside the grid taking `outside`. Refuses a path
/// past `bounds` before any work.
pub fn check_path(
    grid: &GridSpec,
    probability: &[f32],
    outside: f32,
    spec: &PathSpec,
    bounds: &PathBounds,
) -> Result<PathCheck> {
    let (poses, fp, risk, combine) = (&spec.poses[..], &spec.footprint, spec.risk, spec.combine);
    if probability.len() != grid.cell_count() {
        return Err(Error::internal(
            "the path check",
            format!(
                "{} probabilities for {} cells",
                probability.len(),
                grid.cell_count()
            ),
        ));
    }
    spec.check_bounds(grid, bounds)?;
    let per_pose = fp.max_cells(grid);
    let threshold = 1.0 - risk.get();
    let mut seen = match combine {
        Combine::Independent => vec![false; grid.cell_count()],
        Combine::WorstCell => Vec::new(),
    };
    let mut seen_outside = std::collections::HashSet::new();
    let mut path_probability = 1.0f64;
    let mut checks = Vec::with_capacity(poses.len());
    let mut first_unsafe = None;
    let mut unsafe_cells = Vec::new();
    let mut truncated = false;
    let mut cells = Vec::with_capacity(per_pose);
    for (i, pose) in poses.iter().enumerate() {
        footprint_cells(grid, probability, outside, fp, pose, &mut cells);
        let mut worst = cells[0];
        let (mut unknown, mut outside_n) = (0, 0);
        let mut product = 1.0f64;
        for c in &cells {
            unknown += usize::from(c.probability.is_nan());
            outside_n += usize::from(!c.inside);
            if c.p() < worst.p() {
                worst = *c;
            }
            if combine == Combine::Independent {
                product *= c.p();
                let first_time = if c.inside {
                    let k = grid.index(c.row as usize, c.col as usize);
                    !std::mem::replace(&mut seen[k], true)
                } else {
                    seen_outside.insert((c.row, c.col))
                };
                if first_time {
                    path_probability *= c.p();
                }
            }
        }
        let probability = match combine {
            Combine::WorstCell => worst.p(),
            Combine::Independent => product,
        };
        if combine == Combine::WorstCell {
            path_probability = path_probability.min(probability);
        }
        let safe = probability >= threshold;
        if !safe && first_unsafe.is_none() {
            first_unsafe = Some(i);
            let below = cells.iter().filter(|c| c.p() < threshold);
            for c in below {
                if unsafe_cells.len() == bounds.max_unsafe_cells {
                    truncated = true;
                    break;
                }
                unsafe_cells.push(*c);
            }
            if unsafe_cells.is_empty() && bounds.max_unsafe_cells > 0 {
                unsafe_cells.push(worst);
            }
        }
        checks.push(PoseCheck {
            probability,
            worst,
            cells: cells.len(),
            unknown_cells: unknown,
            outside_cells: outside_n,
            safe,
        });
    }
    Ok(PathCheck {
        poses: checks,
        first_unsafe,
        path_probability,
        unsafe_cells,
        unsafe_cells_truncated: truncated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOUNDS: PathBounds = PathBounds {
        max_poses: 1000,
        max_cells: 10_000_000,
        max_unsafe_cells: 100,
    };

    fn spec(poses: &[PathPose], fp: &Footprint, risk: Risk, combine: Combine) -> PathSpec {
        PathSpec {
            poses: poses.to_vec(),
            footprint: fp.clone(),
            risk,
            combine,
        }
    }

    fn grid() -> GridSpec {
        GridSpec::new(4.0, 0.1).unwrap()
    }

    fn straight(y_m: f64, n: usize) -> Vec<PathPose> {
        (0..n)
            .map(|i| PathPose {
                x_m: -1.5 + 3.0 * i as f64 / (n - 1) as f64,
                y_m,
                yaw_rad: 0.0,
            })
            .collect()
    }

    /// A floor at `floor` with a block at x in [0.5, 0.7], y in [-0.3, 0.3].
    fn block_map(g: &GridSpec, floor: f32) -> Vec<f32> {
        let n = g.cells_per_side();
        let mut p = vec![floor; g.cell_count()];
        for r in 0..n {
            for c in 0..n {
                let [x, y] = g.cell_centre(r, c);
                if (0.5..=0.7).contains(&x) && (-0.3..=0.3).contains(&y) {
                    p[g.index(r, c)] = 0.0;
                }
            }
        }
        p
    }

    #[test]
    fn a_rectangle_covers_its_area_in_cells_at_any_heading() {
        let g = grid();
        let p = vec![1.0; g.cell_count()];
        let fp = Footprint::rectangle(1.0, 0.5).unwrap();
        let mut cells = Vec::new();
        for yaw in [0.0, 0.3, std::f64::consts::FRAC_PI_2, 2.0] {
            let pose = PathPose {
                x_m: 0.03,
                y_m: -0.02,
                yaw_rad: yaw,
            };
            footprint_cells(&g, &p, f32::NAN, &fp, &pose, &mut cells);
            // 0.5 m² of 0.01 m² cells: about 50
            assert!(
                (40..=62).contains(&cells.len()),
                "yaw {yaw}: {}",
                cells.len()
            );
            // each cell centre lies within the rotated rectangle
            for c in &cells {
                let (dx, dy) = (c.x_m - pose.x_m, c.y_m - pose.y_m);
                let (s, co) = yaw.sin_cos();
                let (bx, by) = (co * dx + s * dy, -s * dx + co * dy);
                assert!(bx.abs() <= 0.5 + 0.08 && by.abs() <= 0.25 + 0.08, "{c:?}");
            }
        }
    }

    #[test]
    fn the_scanlines_cover_exactly_the_cells_whose_centres_lie_inside() {
        let g = grid();
        let p = vec![1.0; g.cell_count()];
        // a concave L and a triangle, at several poses
        let shapes = [
            Footprint::polygon(vec![
                [0.6, 0.3],
                [-0.4, 0.3],
                [-0.4, -0.3],
                [0.0, -0.3],
                [0.0, 0.0],
                [0.6, 0.0],
            ])
            .unwrap(),
            Footprint::polygon(vec![[0.5, 0.0], [-0.3, 0.27], [-0.21, -0.33]]).unwrap(),
        ];
        let mut cells = Vec::new();
        for fp in &shapes {
            for (k, yaw) in [0.0, 0.41, 1.3, -2.2, 3.0].iter().enumerate() {
                let pose = PathPose {
                    x_m: 0.013 * k as f64 - 0.3,
                    y_m: 0.021 * k as f64,
                    yaw_rad: *yaw,
                };
                footprint_cells(&g, &p, f32::NAN, fp, &pose, &mut cells);
                let (s, c) = yaw.sin_cos();
                let poly: Vec<[f64; 2]> = fp
                    .vertices_m()
                    .iter()
                    .map(|v| {
                        [
                            pose.x_m + c * v[0] - s * v[1],
                            pose.y_m + s * v[0] + c * v[1],
                        ]
                    })
                    .collect();
                let mut want = Vec::new();
                for r in 0..g.cells_per_side() {
                    for col in 0..g.cells_per_side() {
                        let [x, y] = g.cell_centre(r, col);
                        if contains(&poly, x, y) {
                            want.push((r as i64, col as i64));
                        }
                    }
                }
                let mut got: Vec<(i64, i64)> = cells.iter().map(|c| (c.row, c.col)).collect();
                let own = g
                    .cell_of(pose.x_m, pose.y_m)
                    .map(|(r, c)| (r as i64, c as i64))
                    .unwrap();
                if !want.contains(&own) {
                    want.push(own);
                }
                got.sort_unstable();
                want.sort_unstable();
                assert_eq!(got, want, "yaw {yaw}");
            }
        }
    }

    #[test]
    fn a_path_through_a_block_is_unsafe_where_the_footprint_first_meets_it() {
        let g = grid();
        let p = block_map(&g, 0.99);
        let fp = Footprint::rectangle(0.6, 0.4).unwrap();
        let poses = straight(0.0, 61); // every 5 cm
        let risk = Risk::new(0.1).unwrap();
        let r = check_path(
            &g,
            &p,
            f32::NAN,
            &spec(&poses, &fp, risk, Combine::WorstCell),
            &BOUNDS,
        )
        .unwrap();
        let i = r.first_unsafe.expect("the block was missed");
        // the footprint's front edge (x + 0.3) reaches the block's first
        // cell centre (0.55) within one cell
        let front = poses[i].x_m + 0.3;
        assert!((front - 0.55).abs() <= 0.1 + 1e-9, "front edge {front}");
        assert!(r.poses[..i].iter().all(|c| c.safe));
        assert!(r.path_probability < 0.1);
        assert!(!r.unsafe_cells.is_empty());
        assert!(r.unsafe_cells.iter().all(|c| c.probability == 0.0));
        // 1.3 m to the side: safe
        let side = straight(1.3, 61);
        let r = check_path(
            &g,
            &p,
            f32::NAN,
            &spec(&side, &fp, risk, Combine::WorstCell),
            &BOUNDS,
        )
        .unwrap();
        assert_eq!(r.first_unsafe, None);
        assert!(r.path_probability >= 0.9);
    }

    #[test]
    fn unknown_cells_are_unsafe_unless_free_and_independent_counts_each_cell_once() {
        let g = grid();
        let fp = Footprint::rectangle(0.3, 0.3).unwrap();
        let risk = Risk::new(0.1).unwrap();
        let unknown = vec![f32::NAN; g.cell_count()];
        let r = check_path(
            &g,
            &unknown,
            f32::NAN,
            &spec(&straight(0.0, 5), &fp, risk, Combine::WorstCell),
            &BOUNDS,
        )
        .unwrap();
        assert_eq!(r.first_unsafe, Some(0));
        assert!(r.poses[0].unknown_cells == r.poses[0].cells);
        let free = vec![1.0; g.cell_count()];
        let r = check_path(
            &g,
            &free,
            1.0,
            &spec(&straight(0.0, 5), &fp, risk, Combine::WorstCell),
            &BOUNDS,
        )
        .unwrap();
        assert_eq!(r.first_unsafe, None);
        // off the grid: outside cells take `outside`
        let off = [PathPose {
            x_m: 5.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        }];
        let r = check_path(
            &g,
            &free,
            f32::NAN,
            &spec(&off, &fp, risk, Combine::WorstCell),
            &BOUNDS,
        )
        .unwrap();
        assert_eq!(r.first_unsafe, Some(0));
        assert_eq!(r.poses[0].outside_cells, r.poses[0].cells);
        // independent: two identical poses count their cells once
        let half = vec![0.999f32; g.cell_count()];
        let pose = PathPose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let one = check_path(
            &g,
            &half,
            f32::NAN,
            &spec(&[pose], &fp, risk, Combine::Independent),
            &BOUNDS,
        )
        .unwrap();
        let two = check_path(
            &g,
            &half,
            f32::NAN,
            &spec(&[pose, pose], &fp, risk, Combine::Independent),
            &BOUNDS,
        )
        .unwrap();
        let n = one.poses[0].cells as i32;
        assert!((one.path_probability - 0.999f64.powi(n)).abs() < 1e-4);
        assert!((two.path_probability - one.path_probability).abs() < 1e-12);
    }

    #[test]
    fn bad_paths_and_footprints_are_refused_naming_the_field() {
        let g = grid();
        let p = vec![1.0; g.cell_count()];
        let fp = Footprint::rectangle(0.3, 0.3).unwrap();
        let risk = Risk::new(0.1).unwrap();
        let run = |poses: &[PathPose], b: &PathBounds| {
            check_path(
                &g,
                &p,
                f32::NAN,
                &spec(poses, &fp, risk, Combine::WorstCell),
                b,
            )
            .unwrap_err()
            .to_string()
        };
        assert!(run(&[], &BOUNDS).contains("poses"));
        let nan = [PathPose {
            x_m: f64::NAN,
            y_m: 0.0,
            yaw_rad: 0.0,
        }];
        assert!(run(&nan, &BOUNDS).contains("poses[0]"));
        let tight = PathBounds {
            max_cells: 10,
            ..BOUNDS
        };
        assert!(run(&straight(0.0, 5), &tight).contains("limits.max_path_cells"));
        assert!(
            Footprint::polygon(vec![[0.0, 0.0], [1.0, 0.0]])
                .unwrap_err()
                .to_string()
                .contains("footprint")
        );
        assert!(Footprint::polygon(vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]).is_err());
        assert!(
            Footprint::polygon(vec![[0.0, 0.0], [9.0, 0.0], [0.0, 1.0]])
                .unwrap_err()
                .to_string()
                .contains("footprint[1]")
        );
    }
}

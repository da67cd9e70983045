//! Region queries: any axis-aligned world box, from the window and the
//! tiles ([`super::tiles`]), at the map's cell size or a whole multiple of
//! it.
//!
//! The answer is a square [`FeatureMap`] on the world lattice: its cells
//! are blocks of `f x f` world cells (`f = cell_m / cell_size_m`, a whole
//! number), block `b` along x holding world cells `[b f, (b + 1) f)`; it
//! spans the blocks the box touches, squared up along the shorter side
//! (those extra cells hold what the map has there too). Per block, over its
//! world cells that hold a value:
//!
//! * **terrain, elevation**: the mean of the means; stddev the mean of the
//!   stddevs (the cells' errors taken as fully correlated, as neighbouring
//!   cells' inpainted values are: an upper bound of the mean's stddev);
//! * **step, local slope, local roughness, slope, roughness**: the largest
//!   mean (a conservative value for the block: it is as hard to cross as
//!   its hardest cell), with that cell's stddev.
//!
//! Variances of window cells are grown by the process noise to the map's
//! stamp (as [`FusedMap::snapshot`] does); tile cells keep the variance
//! they had when they left the window (a region is the map of what was
//! mapped; the live window grows them again when it returns). A block is `observed` when any of its
//! cells ever had points; one whose cells hold nothing is unknown (NaN).
use super::FusedMap;
use super::tiles::CellState;
use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::grid::GridSpec;

/// A world box and the answer's cell size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionSpec {
    /// Lower x, m (world).
    pub x_min_m: f64,
    /// Lower y, m.
    pub y_min_m: f64,
    /// Upper x, m.
    pub x_max_m: f64,
    /// Upper y, m.
    pub y_max_m: f64,
    /// The answer's cell edge, m: the map's cell size (`None`) or a whole
    /// multiple of it.
    pub cell_m: Option<f64>,
}

/// Bounds of one region query, from the service's `[limits]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionBounds {
    /// Most cells of the answer.
    pub max_cells: usize,
    /// Most world cells looked at (the answer's cells times `f^2`).
    pub max_world_cells: usize,
}

/// Whether feature `f` aggregates by the mean (heights) or the max.
fn by_mean(f: Feature) -> bool {
    matches!(f, Feature::Terrain | Feature::Elevation)
}

impl FusedMap {
    /// The map over `spec` (module docs), reading world cells from the
    /// window, the held tiles, then `more` (tiles the caller read from
    /// where they were spilled). Refused past `bounds` before any work.
    pub fn region(
        &self,
        spec: &RegionSpec,
        bounds: &RegionBounds,
        more: &dyn Fn(i64, i64) -> Option<CellState>,
    ) -> Result<FeatureMap> {
        let s = self.grid.cell_size_m;
        let RegionSpec {
            x_min_m,
            y_min_m,
            x_max_m,
            y_max_m,
            cell_m,
        } = *spec;
        if ![x_min_m, y_min_m, x_max_m, y_max_m]
            .iter()
            .all(|v| v.is_finite())
            || x_min_m >= x_max_m
            || y_min_m >= y_max_m
        {
            return Err(Error::invalid(
                "region",
                format!(
                    "must be finite with x_min < x_max and y_min < y_max, got ({x_min_m}, {y_min_m}, {x_max_m}, {y_max_m})"
                ),
            ));
        }
        let cell_m = cell_m.unwrap_or(s);
        let ratio = cell_m / s;
        let f = ratio.round();
        if !(f >= 1.0 && (ratio - f).abs() < 1e-6 && f <= 1024.0) {
            return Err(Error::invalid(
                "cell_m",
                format!(
                    "must be the map's cell size ({s} m) or a whole multiple of it (up to 1024), got {cell_m}"
                ),
            ));
        }
        let f = f as i64;
        // world cell of a coordinate (the window's lattice: see tiles.rs)
        let off = if self.grid.cells_per_side.is_multiple_of(2) {
            0.5
        } else {
            0.0
        };
        let world = |v: f64| (v / s - off + 0.5).floor() as i64;
        // the upper edges are exclusive: a box ending on a cell boundary
        // does not take the next cell
        let upper = |v: f64| v - 1e-9 * s;
        let (bx0, bx1) = (
            world(x_min_m).div_euclid(f),
            world(upper(x_max_m)).div_euclid(f),
        );
        let (by0, by1) = (
            world(y_min_m).div_euclid(f),
            world(upper(y_max_m)).div_euclid(f),
        );
        let m = (bx1 - bx0).max(by1 - by0) + 1;
        let (mu, fu) = (m as u128, f as u128);
        if mu * mu > bounds.max_cells as u128 || mu * mu * fu * fu > bounds.max_world_cells as u128
        {
            return Err(Error::invalid(
                "region",
                format!(
                    "{m} x {m} cells of {cell_m} m ({} world cells) are more than limits.max_region_cells ({}) \
                     or limits.max_region_world_cells ({})",
                    mu * mu * fu * fu,
                    bounds.max_cells,
                    bounds.max_world_cells
                ),
            ));
        }
        let m = m as usize;
        // the centre of block b: the mean of its world cells' centres
        let block_centre = |b: i64| ((b * f) as f64 + (f - 1) as f64 / 2.0 + off) * s;
        let half_span = (m - 1) as f64 / 2.0 * cell_m;
        let grid = GridSpec::from_parts(
            cell_m,
            m,
            [block_centre(bx0) + half_span, block_centre(by0) + half_span],
        )?;
        let cells = m * m;
        let mut mean = vec![f32::NAN; FEATURE_COUNT * cells];
        let mut stddev = vec![f32::NAN; FEATURE_COUNT * cells];
        let mut observed = vec![false; cells];
        // window cells as the snapshot has them; tile cells as they were
        // when they left the window (a global map of what was mapped)
        let grown = |c: &CellState, k: usize| {
            if !c.in_window {
                return c.var[k];
            }
            let dt = super::grown_s(self.stamp_ns, c.updated_ns);
            c.var[k] + self.params.process_noise[k] * dt
        };
        let mut sum = [0f64; FEATURE_COUNT];
        let mut sum_sd = [0f64; FEATURE_COUNT];
        let mut n = [0u32; FEATURE_COUNT];
        for bi in 0..m as i64 {
            for bj in 0..m as i64 {
                let (bx, by) = (bx0 + bi, by0 + bj);
                let (row, col) = (m - 1 - bi as usize, m - 1 - bj as usize);
                let o = grid.index(row, col);
                sum.fill(0.0);
                sum_sd.fill(0.0);
                n.fill(0);
                let mut best = [(f32::NEG_INFINITY, f32::NAN); FEATURE_COUNT];
                for ix in bx * f..(bx + 1) * f {
                    for iy in by * f..(by + 1) * f {
                        let Some(c) = self.world_cell_state(ix, iy).or_else(|| more(ix, iy)) else {
                            continue;
                        };
                        observed[o] |= c.seen;
                        for feat in Feature::ALL {
                            let k = feat.index();
                            let v = grown(&c, k);
                            if !v.is_finite() || c.mean[k].is_nan() {
                                continue;
                            }
                            if by_mean(feat) {
                                sum[k] += f64::from(c.mean[k]);
                                sum_sd[k] += f64::from(v.sqrt());
                                n[k] += 1;
                            } else if c.mean[k] > best[k].0 {
                                best[k] = (c.mean[k], v.sqrt());
                            }
                        }
                    }
                }
                for feat in Feature::ALL {
                    let k = feat.index();
                    let (m_k, s_k) = if by_mean(feat) {
                        if n[k] == 0 {
                            continue;
                        }
                        (
                            (sum[k] / f64::from(n[k])) as f32,
                            (sum_sd[k] / f64::from(n[k])) as f32,
                        )
                    } else if best[k].0.is_finite() {
                        best[k]
                    } else {
                        continue;
                    };
                    mean[k * cells + o] = m_k;
                    stddev[k * cells + o] = s_k;
                }
            }
        }
        FeatureMap::new(grid, mean, Some(stddev), observed)
    }
}

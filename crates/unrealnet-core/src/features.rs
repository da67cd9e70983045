//! The paper's mapping baseline: per-cell features computed directly from a
//! point cloud (the method that produces the training labels, and the
//! "baseline" row of the paper's results table).
//!
//! Steps, for a cloud in frame `F` and a grid in `F`:
//! 1. transform the cloud from the sensor frame into `F` (when a pose is
//!    given), drop points more than `max_height_above_sensor_m` above the
//!    sensor and points outside the grid, and bin the rest by cell; both
//!    drops are counted in [`MappingStats`];
//! 2. per cell, `terrain` is the 1st and `elevation` the 99th percentile of the
//!    point heights, `step = elevation - terrain`;
//! 3. per cell, a plane is fitted by PCA to the elevations of the cells whose
//!    centres lie within a disc (Fankhauser et al. 2018's slope and roughness
//!    filters): `slope` is the angle of the plane's normal from +z, `rough`
//!    the standard deviation of the elevations about the plane,
//!    `sqrt(n / (n - 1) * λ_min)`. The local pair uses the foothold radius,
//!    the other pair the robot-footprint radius.
//!
//! Cells without points have NaN in every layer; slope and roughness are
//! also NaN where the disc holds fewer than `min_fit_cells` elevations, the
//! elevations are collinear, or their cells' centres lie on one line in xy
//! (a floor seen as a single scan line: the fit would be the vertical plane
//! through it; `planes::MIN_XY_DET_CELLS4`).
//!
//! # Ground-truth mode
//! With [`MappingParams::cap_above_terrain_m`] set (the dataset's ground
//! truth from a dense scan of a whole site) there is no sensor-relative cap.
//! Step 2 instead takes the paper's height cap from the *local floor*:
//! * the overhead limit of a cell is the lowest, over the floor cells within
//!   [`FLOOR_RADIUS_M`] that have an overhang over open floor (a ceiling, a
//!   lintel, a shelf), of `max(floor + cap, overhang - OVERHEAD_TOLERANCE_M)`
//!   (`+inf` where no such floor is near: outdoors, under nothing);
//! * a cell whose own terrain lies above its limit is not floor but overhead
//!   (a ceiling seen where the floor under it was not scanned): its points
//!   above the limit are dropped and its terrain taken from the rest, and it
//!   is unobserved when none remain;
//! * `elevation` keeps the heights at most `min(limit, terrain + cap)`.
//!
//! Every other cell keeps the terrain of its own points, so stairs, ramps
//! and raised floors under a ceiling more than the tolerance above them, the
//! ground around open pits and sites without overhangs are unchanged; only a
//! surface more than the cap above a nearby floor *and* near or above the
//! overhang seen over it becomes unobserved. See `overhead_limits` for the
//! details and `tests/it/ground_truth.rs` for the cases.

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::feature_map::FeatureMap;
use crate::grid::GridSpec;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

mod jobs;
mod planes;

use jobs::{run_jobs, split_even};
use planes::*;

/// Parameters of the mapping baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MappingParams {
    /// Quantile of heights taken as `terrain` (the paper: 1st percentile).
    pub terrain_quantile: f64,
    /// Quantile of heights taken as `elevation` (the paper: 99th percentile).
    pub elevation_quantile: f64,
    /// Points more than this far above the sensor origin (m, along z of the
    /// map frame) are dropped. Default 1.0 m: with the sensor 0.4-0.8 m above
    /// the ground (legged robots) that keeps everything up to 1.4-1.8 m, above
    /// the top of a Spot or AlienGo with payload, and removes ceilings and
    /// overhangs the robot walks under; it is also the upper end of the
    /// paper's ceiling-crop range (0.5-1.0 m).
    pub max_height_above_sensor_m: f64,
    /// Ground-truth mode for dense scans of whole environments: when set, the
    /// height cap is this far above the local floor instead of above the
    /// sensor (a building has no single sensor height; floors at different
    /// levels each keep what stands on them, ceilings go). The dataset uses
    /// 1.6 m: the sensor-relative cap of a robot whose sensor is 0.6 m up.
    ///
    /// The cap is taken from the local floor, not from each cell's own
    /// lowest point, so that a ceiling over a floor the scanner did not see
    /// never becomes terrain: a cell whose own terrain lies more than the
    /// cap above a floor within [`FLOOR_RADIUS_M`] (4 m) and no more than
    /// [`OVERHEAD_TOLERANCE_M`] (1 m) below the lowest overhang seen over
    /// that floor loses its points above that limit (unobserved if none is
    /// left); `elevation` keeps what lies at most the cap above the cell's
    /// terrain and below the limit. Elsewhere the cap is this far above the
    /// cell's own terrain, as before: stairs, ramps and raised floors keep
    /// their treads under a ceiling at least 1 m above them however much
    /// they rise within the radius, and so do loads beside a covered pit.
    /// Details in the module docs ("Ground-truth mode").
    #[serde(default)]
    pub cap_above_terrain_m: Option<f64>,
    /// Radius of the foothold disc for `local_slope` / `local_rough` (m).
    /// Default 0.10 m: a quadruped foot is 2-5 cm across and is placed with a
    /// few centimetres of error, so the ground within 10 cm decides a step.
    pub foothold_radius_m: f64,
    /// Radius of the robot-footprint disc for `slope` / `rough` (m). Default
    /// 0.30 m: half the body width of Spot (0.5 m) or AlienGo (0.3 m) plus the
    /// stance, and the radius Fankhauser et al. use for ANYmal's slope filter.
    pub footprint_radius_m: f64,
    /// Fewest elevation cells a disc must hold to fit a plane (>= 3).
    pub min_fit_cells: usize,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            terrain_quantile: 0.01,
            elevation_quantile: 0.99,
            max_height_above_sensor_m: 1.0,
            cap_above_terrain_m: None,
            foothold_radius_m: 0.10,
            footprint_radius_m: 0.30,
            min_fit_cells: 3,
        }
    }
}

impl MappingParams {
    /// Checks ranges; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        for (name, q) in [
            ("terrain_quantile", self.terrain_quantile),
            ("elevation_quantile", self.elevation_quantile),
        ] {
            if !(0.0..=1.0).contains(&q) {
                return Err(Error::invalid(name, format!("must be in [0, 1], got {q}")));
            }
        }
        if self.terrain_quantile > self.elevation_quantile {
            return Err(Error::invalid(
                "terrain_quantile",
                "must not exceed elevation_quantile",
            ));
        }
        if self.max_height_above_sensor_m.is_nan() || self.max_height_above_sensor_m <= 0.0 {
            return Err(Error::invalid(
                "max_height_above_sensor_m",
                format!(
                    "must be > 0 m (use a large value to keep everything), got {}",
                    self.max_height_above_sensor_m
                ),
            ));
        }
        for (name, r) in [
            ("foothold_radius_m", self.foothold_radius_m),
            ("footprint_radius_m", self.footprint_radius_m),
        ] {
            if !(r.is_finite() && r > 0.0 && r <= 5.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be in (0, 5] m, got {r}"),
                ));
            }
        }
        if let Some(c) = self.cap_above_terrain_m
            && !(c.is_finite() && c > 0.0)
        {
            return Err(Error::invalid(
                "cap_above_terrain_m",
                format!("must be > 0 m, got {c}"),
            ));
        }
        if self.min_fit_cells < 3 {
            return Err(Error::invalid(
                "min_fit_cells",
                format!("a plane needs at least 3 cells, got {}", self.min_fit_cells),
            ));
        }
        Ok(())
    }
}

/// What happened to the input points.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MappingStats {
    /// Points in the input.
    pub points_in: usize,
    /// Points binned into a cell.
    pub points_used: usize,
    /// Points dropped for lying outside the grid.
    pub points_outside_grid: usize,
    /// Points dropped for lying more than the height cap above the sensor
    /// (in ground-truth mode: above the cap over the terrain, or overhead).
    pub points_above_height_cap: usize,
}

/// Computes the seven features of `cloud` on `grid` on the calling thread.
///
/// * `cloud`: points in the sensor frame (x forward, y left, z up, m); it must
///   hold only finite coordinates ([`PointCloud::check_finite`]).
/// * `map_from_sensor`: the sensor's pose in the grid's frame; heights in the
///   result are z in that frame. Pass the identity to map in the sensor frame.
/// * `grid`: the output grid, in the map frame; centre it on the sensor with
///   [`GridSpec::centred_at`] for a sensor-centred map.
pub fn compute_features(
    cloud: &PointCloud,
    map_from_sensor: &Isometry3<f64>,
    grid: &GridSpec,
    params: &MappingParams,
) -> Result<(FeatureMap, MappingStats)> {
    compute_features_threaded(cloud, map_from_sensor, grid, params, 1)
}

/// [`compute_features`] split over `threads` threads (scoped, joined before
/// it returns; 1 runs on the caller's thread only). The result does not
/// depend on `threads`. Use it where one map is wanted fast (the CLI, a
/// whole environment's ground truth); callers that already run one map per
/// core (dataset workers) should stay at 1.
pub fn compute_features_threaded(
    cloud: &PointCloud,
    map_from_sensor: &Isometry3<f64>,
    grid: &GridSpec,
    params: &MappingParams,
    threads: usize,
) -> Result<(FeatureMap, MappingStats)> {
    params.validate()?;
    cloud.check_finite()?;
    let threads = threads.clamp(1, grid.cells_per_side);
    let height_cap_z = match params.cap_above_terrain_m {
        Some(_) => f64::INFINITY,
        None => map_from_sensor.translation.z + params.max_height_above_sensor_m,
    };
    let (mut bins, mut stats) = bin_heights(cloud, map_from_sensor, grid, height_cap_z, threads);
    let mut map = FeatureMap::empty(*grid);
    // The seven layers of `map.mean` (in `Feature::ALL` order), written in place.
    let mut layers = map.mean.chunks_exact_mut(grid.cell_count());
    let mut next = || {
        layers
            .next()
            .unwrap_or_else(|| unreachable!("seven layers"))
    };
    let (terrain, elevation, step) = (next(), next(), next());
    let (local_slope, local_rough, slope, rough) = (next(), next(), next(), next());
    let heights = HeightLayers {
        terrain,
        elevation: &mut *elevation,
        step,
        observed: &mut map.observed,
    };
    stats.points_above_height_cap += fill_height_layers(&mut bins, params, grid, heights, threads);
    fit_planes(
        grid,
        elevation,
        [params.foothold_radius_m, params.footprint_radius_m],
        params.min_fit_cells,
        &map.observed,
        threads,
        [(local_slope, local_rough), (slope, rough)],
    );
    Ok((map, stats))
}

/// Point heights grouped by cell (compressed sparse rows).
struct HeightBins {
    /// `start[cell]..start[cell + 1]` indexes `z` for that cell.
    start: Vec<u32>,
    /// Heights, grouped by cell.
    z: Vec<f32>,
}

/// Cell marker (in `bin_heights`) of a point outside the grid.
const OUTSIDE_GRID: u32 = u32::MAX;
/// Cell marker (in `bin_heights`) of a point above the height cap.
const ABOVE_CAP: u32 = u32::MAX - 1;

fn bin_heights(
    cloud: &PointCloud,
    map_from_sensor: &Isometry3<f64>,
    grid: &GridSpec,
    height_cap_z: f64,
    threads: usize,
) -> (HeightBins, MappingStats) {
    let n_cells = grid.cell_count();
    let rot = map_from_sensor.rotation.to_rotation_matrix();
    let m = *rot.matrix();
    let t = map_from_sensor.translation.vector;
    let identity = map_from_sensor.rotation.angle() == 0.0 && t.norm() == 0.0;
    // The map-frame position of a point (one expression for both passes, so
    // both get the same bits).
    let to_map = |p: &[f32; 3]| {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if identity {
            (x, y, z)
        } else {
            (
                m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)] * z + t.x,
                m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)] * z + t.y,
                m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)] * z + t.z,
            )
        }
    };
    // Pass 1 (parallel over points): each point's cell, or why it has none.
    let chunks = split_even(cloud.len(), if cloud.len() < 20_000 { 1 } else { threads });
    let located = run_jobs(chunks, |range| {
        cloud.xyz[range]
            .iter()
            .map(|p| {
                let (x, y, z) = to_map(p);
                if z > height_cap_z {
                    ABOVE_CAP
                } else {
                    match grid.cell_of(x, y) {
                        Some((r, c)) => grid.index(r, c) as u32,
                        None => OUTSIDE_GRID,
                    }
                }
            })
            .collect::<Vec<u32>>()
    });
    // Pass 2: a counting sort of the heights by cell.
    let mut stats = MappingStats {
        points_in: cloud.len(),
        ..MappingStats::default()
    };
    let mut counts = vec![0u32; n_cells + 1];
    for &cell in located.iter().flatten() {
        match cell {
            OUTSIDE_GRID => stats.points_outside_grid += 1,
            ABOVE_CAP => stats.points_above_height_cap += 1,
            c => counts[c as usize + 1] += 1,
        }
    }
    stats.points_used = cloud.len() - stats.points_outside_grid - stats.points_above_height_cap;
    for i in 0..n_cells {
        counts[i + 1] += counts[i];
    }
    let start = counts;
    let mut fill = start.clone();
    let mut z = vec![0f32; stats.points_used];
    for (&cell, p) in located.iter().flatten().zip(&cloud.xyz) {
        if cell < ABOVE_CAP {
            let slot = &mut fill[cell as usize];
            z[*slot as usize] = to_map(p).2 as f32;
            *slot += 1;
        }
    }
    (HeightBins { start, z }, stats)
}

/// The layers [`fill_height_layers`] writes (NaN where a cell has no point).
struct HeightLayers<'a> {
    terrain: &'a mut [f32],
    elevation: &'a mut [f32],
    step: &'a mut [f32],
    observed: &'a mut [bool],
}

/// Fills terrain, elevation and step; returns how many points the
/// ground-truth mode's caps removed (0 without them).
///
/// Without ground-truth mode `terrain` and `elevation` are the quantiles of
/// all the cell's heights (the sensor-relative cap was applied when
/// binning). In ground-truth mode, per cell with overhead limit `L`
/// ([`overhead_limits`]): `terrain` is the low quantile of its heights; if
/// that lies above `L` (a ceiling, not a floor), the heights above `L` are
/// dropped and `terrain` is taken again from the rest (none left: the cell
/// stays unobserved); `elevation` is the high quantile of the heights at
/// most `min(L, terrain + cap_above_terrain_m)`.
fn fill_height_layers(
    bins: &mut HeightBins,
    params: &MappingParams,
    grid: &GridSpec,
    out: HeightLayers,
    threads: usize,
) -> usize {
    let HeightLayers {
        terrain,
        elevation,
        step,
        observed,
    } = out;
    let n_cells = terrain.len();
    // Jobs over contiguous cell ranges, each with its own part of the heights.
    let threads = if bins.z.len() < 20_000 { 1 } else { threads };
    let limits = params
        .cap_above_terrain_m
        .map(|cap| overhead_limits(bins, params.terrain_quantile, cap as f32, grid, threads));
    let mut jobs = Vec::new();
    let (mut z_rest, mut t_rest, mut e_rest, mut o_rest) = (
        bins.z.as_mut_slice(),
        &mut *terrain,
        &mut *elevation,
        &mut *observed,
    );
    for range in split_even(n_cells, threads) {
        let (z_lo, z_hi) = (
            bins.start[range.start] as usize,
            bins.start[range.end] as usize,
        );
        let (z, zr) = z_rest.split_at_mut(z_hi - z_lo);
        let (t, tr) = t_rest.split_at_mut(range.len());
        let (e, er) = e_rest.split_at_mut(range.len());
        let (o, or) = o_rest.split_at_mut(range.len());
        (z_rest, t_rest, e_rest, o_rest) = (zr, tr, er, or);
        let start = &bins.start[range.start..=range.end];
        let lim = limits.as_deref().map(|l| &l[range.clone()]);
        jobs.push((start, lim, z, t, e, o));
    }
    let capped = run_jobs(jobs, |(start, lim, z, terrain, elevation, observed)| {
        let z0 = start[0] as usize;
        let mut cut = 0;
        for cell in 0..terrain.len() {
            let (a, b) = (start[cell] as usize - z0, start[cell + 1] as usize - z0);
            if a == b {
                continue;
            }
            let mut heights = &mut z[a..b];
            let mut t = quantile_in_place(heights, params.terrain_quantile);
            let kept = match (params.cap_above_terrain_m, lim) {
                (Some(cap), Some(lim)) => {
                    let limit = lim[cell];
                    if t > limit {
                        // the cell's own terrain is overhead: drop what is
                        // above the limit and start again from the rest
                        let k = keep_at_most(heights, limit);
                        cut += heights.len() - k;
                        heights = &mut heights[..k];
                        if k == 0 {
                            continue; // all overhead: unobserved
                        }
                        t = quantile_in_place(heights, params.terrain_quantile);
                    }
                    let k = keep_at_most(heights, limit.min(t + cap as f32));
                    cut += heights.len() - k;
                    k
                }
                _ => heights.len(),
            };
            terrain[cell] = t;
            elevation[cell] = quantile_in_place(&mut heights[..kept], params.elevation_quantile);
            observed[cell] = true;
        }
        cut
    });
    for ((s, e), t) in step.iter_mut().zip(elevation.iter()).zip(terrain.iter()) {
        *s = e - t;
    }
    capped.into_iter().sum()
}

/// Moves the heights `<= limit` to the front of `v`; returns their count.
fn keep_at_most(v: &mut [f32], limit: f32) -> usize {
    let mut k = 0;
    for j in 0..v.len() {
        if v[j] <= limit {
            v.swap(j, k);
            k += 1;
        }
    }
    k
}

/// Ground-truth mode: radius of the neighbourhood whose floors set a cell's
/// overhead limit (m). 4 m: the ceiling over a floor hidden from the
/// scanner (behind furniture, beyond its range) is dropped up to 4 m from
/// the nearest floor seen under the same ceiling; on the shared single-scan
/// room scan a smaller radius leaves more of the far ceiling as terrain
/// (2.5 m: 108 cells, 4 m: 62, 6 m: 38). Stairs, ramps and raised floors do
/// not depend on it (see [`OVERHEAD_TOLERANCE_M`]).
pub const FLOOR_RADIUS_M: f64 = 4.0;

/// Ground-truth mode: side of the square blocks the neighbourhood is
/// computed on (m): a cell's neighbourhood is every block whose centre lies
/// within [`FLOOR_RADIUS_M`] of the centre of the cell's block (a cell's own
/// disc to within half a block diagonal, 0.35 m).
pub const FLOOR_BLOCK_M: f64 = 0.5;

/// Ground-truth mode: an overhang is seen over a floor cell only where
/// nothing lies between this height above the floor (m) and the cap, in
/// the cell and in its 8 neighbours: a ceiling over open floor, not the
/// continuous face of a wall, a pillar, a pit side, nor the foot of a
/// container whose top shares the cell while its side falls in the next.
pub const OVERHANG_GAP_M: f64 = 0.3;

/// Ground-truth mode: a surface up to this far below the lowest overhang
/// seen over a nearby floor (m), and more than the cap above that floor,
/// is overhead. 1 m: lamps, ducts and beams hanging below a ceiling count as
/// the ceiling, while a stair tread, a ramp, a raised floor or a load stays
/// terrain under any ceiling more than 1 m above it (stairs need 2 m of
/// headroom), however far it rises above the lower floor. Under a low
/// overhang (a door lintel 2 m up, a 2.6 m office ceiling) the limit is the
/// floor plus the cap, so a box stacked higher than the cap loses its top
/// (unobserved), as a crop at the cap would.
pub const OVERHEAD_TOLERANCE_M: f64 = 1.0;

/// Ground-truth mode: the height per cell (map frame, m) above which its
/// points are overhead and dropped, `+inf` where nothing is.
///
/// Per cell `n` with points, from its raw heights (before any cap):
/// `t(n)`, their `terrain_quantile`; `o(n)`, the lowest height more than
/// `cap` above `t(n)`, counted only when no height of `n` or of its 8
/// neighbours lies between `t(n) + OVERHANG_GAP_M` and `t(n) + cap` (an
/// overhang over open floor);
/// and the floor's limit `h(n) = max(t(n) + cap, o(n) - OVERHEAD_TOLERANCE_M)`
/// (`+inf` without such an overhang). A cell's limit is the minimum of `h`
/// over its neighbourhood ([`FLOOR_RADIUS_M`], on blocks of
/// [`FLOOR_BLOCK_M`]). So a point is overhead when it lies more than `cap`
/// above a floor within the radius and at most the tolerance below an
/// overhang seen over that floor: a ceiling above a hidden floor, but not a
/// stair tread, a ramp, a raised floor or a load on it under a high ceiling,
/// nor the ground around an open pit (nothing overhangs there).
///
/// Reorders each cell's heights (keeping the set).
fn overhead_limits(
    bins: &mut HeightBins,
    terrain_quantile: f64,
    cap: f32,
    grid: &GridSpec,
    threads: usize,
) -> Vec<f32> {
    let n_cells = grid.cell_count();
    let (gap, tol) = (OVERHANG_GAP_M as f32, OVERHEAD_TOLERANCE_M as f32);
    // per cell: its own terrain and the overhang over it (+inf if none)
    let mut own = vec![f32::NAN; n_cells];
    let mut over = vec![f32::INFINITY; n_cells];
    let mut jobs = Vec::new();
    let (mut z_rest, mut t_rest, mut o_rest) = (
        bins.z.as_mut_slice(),
        own.as_mut_slice(),
        over.as_mut_slice(),
    );
    for range in split_even(n_cells, threads) {
        let (z_lo, z_hi) = (
            bins.start[range.start] as usize,
            bins.start[range.end] as usize,
        );
        let (z, zr) = z_rest.split_at_mut(z_hi - z_lo);
        let (t, tr) = t_rest.split_at_mut(range.len());
        let (o, or) = o_rest.split_at_mut(range.len());
        (z_rest, t_rest, o_rest) = (zr, tr, or);
        jobs.push((&bins.start[range.start..=range.end], z, t, o));
    }
    run_jobs(jobs, |(start, z, own, over)| {
        let z0 = start[0] as usize;
        for cell in 0..own.len() {
            let (a, b) = (start[cell] as usize - z0, start[cell + 1] as usize - z0);
            if a == b {
                continue;
            }
            let heights = &mut z[a..b];
            let t = quantile_in_place(heights, terrain_quantile);
            own[cell] = t;
            let (gap_top, cap_top) = (t + gap, t + cap);
            let mut lowest = f32::INFINITY;
            for &v in heights.iter() {
                if v > cap_top {
                    lowest = lowest.min(v);
                } else if v > gap_top {
                    lowest = f32::INFINITY; // something stands between
                    break;
                }
            }
            over[cell] = lowest;
        }
    });
    // A floor's limit, where nothing lies in its band (gap to cap above its
    // terrain) in its 8 neighbours either: at the foot of a box, a
    // container or a wall the cell may hold the ground and the top but not
    // the side between them, which then lies in a neighbour.
    let n = grid.cells_per_side;
    let mut h = vec![f32::INFINITY; n_cells];
    let (bins, own, over) = (&*bins, &own, &over);
    let mut rest = h.as_mut_slice();
    let mut jobs = Vec::new();
    for r in split_even(n, threads) {
        let (mine, others) = rest.split_at_mut(r.len() * n);
        rest = others;
        jobs.push((r, mine));
    }
    run_jobs(jobs, |(rows, h)| {
        for r in rows.clone() {
            for c in 0..n {
                let i = r * n + c;
                if !over[i].is_finite() {
                    continue;
                }
                let (lo, hi) = (own[i] + gap, own[i] + cap);
                let open = (r.saturating_sub(1)..(r + 2).min(n)).all(|rr| {
                    (c.saturating_sub(1)..(c + 2).min(n)).all(|cc| {
                        let j = rr * n + cc;
                        let z = &bins.z[bins.start[j] as usize..bins.start[j + 1] as usize];
                        z.iter().all(|&v| !(v > lo && v <= hi))
                    })
                });
                if open {
                    h[(r - rows.start) * n + c] = hi.max(over[i] - tol);
                }
            }
        }
    });
    // minimum per block, then over the blocks of each block's disc
    let bc = ((FLOOR_BLOCK_M / grid.cell_size_m).round() as usize).max(1);
    let nb = n.div_ceil(bc);
    let mut block = vec![f32::INFINITY; nb * nb];
    for r in 0..n {
        let row = &h[r * n..(r + 1) * n];
        let brow = &mut block[(r / bc) * nb..(r / bc + 1) * nb];
        for (c, &v) in row.iter().enumerate() {
            let b = &mut brow[c / bc];
            *b = b.min(v);
        }
    }
    let (reach, half) = disc(FLOOR_RADIUS_M, bc as f64 * grid.cell_size_m);
    let mut near = vec![f32::INFINITY; nb * nb];
    for br in 0..nb {
        for (i, &w) in half.iter().enumerate() {
            let rr = (br + i).wrapping_sub(reach);
            if rr >= nb {
                continue;
            }
            let src = &block[rr * nb..(rr + 1) * nb];
            for bcol in 0..nb {
                let lo = bcol.saturating_sub(w);
                let hi = (bcol + w + 1).min(nb);
                let m = src[lo..hi].iter().copied().fold(f32::INFINITY, f32::min);
                let d = &mut near[br * nb + bcol];
                *d = d.min(m);
            }
        }
    }
    for r in 0..n {
        let nrow = &near[(r / bc) * nb..(r / bc + 1) * nb];
        for (c, v) in h[r * n..(r + 1) * n].iter_mut().enumerate() {
            *v = nrow[c / bc];
        }
    }
    h
}

/// The `q` quantile of `v` by nearest rank on `round(q * (len - 1))`;
/// reorders `v` (except when the rank is the first or the last: the 1st and
/// 99th percentiles of cells with up to 50 points, most cells, are their
/// minimum and maximum, found without reordering).
fn quantile_in_place(v: &mut [f32], q: f64) -> f32 {
    let k = (q * (v.len() - 1) as f64 + 0.5) as usize; // nearest rank, no libm call
    if k == 0 {
        return v.iter().copied().fold(f32::INFINITY, f32::min);
    }
    if k + 1 == v.len() {
        return v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    }
    *v.select_nth_unstable_by(k, f32::total_cmp).1
}

#[cfg(test)]
mod tests;

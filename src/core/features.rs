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
//! also NaN where the disc holds fewer than `min_fit_cells` elevations or the
//! elevations are collinear.

use crate::core::cloud::PointCloud;
use crate::core::eigen3::smallest_eigen_batch;
use crate::core::feature_map::{Feature, FeatureMap};
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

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
    /// height cap is this far above each cell's own `terrain` instead of
    /// above the sensor (a building has no single sensor height; floors at
    /// different levels each keep what stands on them, ceilings go). The
    /// dataset uses 1.6 m: the sensor-relative cap of a robot whose sensor is
    /// 0.6 m up.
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
            return Err(Error::invalid("cap_above_terrain_m", format!("must be > 0 m, got {c}")));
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
    /// Points dropped for lying more than the height cap above the sensor.
    pub points_above_height_cap: usize,
}

/// Computes the seven features of `cloud` on `grid`.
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
    grid.validate()?;
    params.validate()?;
    cloud.check_finite()?;
    let height_cap_z = match params.cap_above_terrain_m {
        Some(_) => f64::INFINITY,
        None => map_from_sensor.translation.z + params.max_height_above_sensor_m,
    };
    let (mut bins, mut stats) = bin_heights(cloud, map_from_sensor, grid, height_cap_z);
    let mut map = FeatureMap::empty(*grid);
    stats.points_above_height_cap += fill_height_layers(&mut bins, params, &mut map);
    let elevation = map.layer(Feature::Elevation).to_vec();
    let planes = PlaneFitter::new(grid, &elevation);
    for (radius, slope, rough) in [
        (params.foothold_radius_m, Feature::LocalSlope, Feature::LocalRough),
        (params.footprint_radius_m, Feature::Slope, Feature::Rough),
    ] {
        let (s, r) = planes.fit_all(radius, params.min_fit_cells, &map.observed);
        map.layer_mut(slope).copy_from_slice(&s);
        map.layer_mut(rough).copy_from_slice(&r);
    }
    Ok((map, stats))
}

/// Point heights grouped by cell (compressed sparse rows).
struct HeightBins {
    /// `start[cell]..start[cell + 1]` indexes `z` for that cell.
    start: Vec<u32>,
    /// Heights, grouped by cell.
    z: Vec<f32>,
}

fn bin_heights(
    cloud: &PointCloud,
    map_from_sensor: &Isometry3<f64>,
    grid: &GridSpec,
    height_cap_z: f64,
) -> (HeightBins, MappingStats) {
    let n_cells = grid.cell_count();
    let rot = map_from_sensor.rotation.to_rotation_matrix();
    let m = rot.matrix();
    let t = map_from_sensor.translation.vector;
    let identity = map_from_sensor.rotation.angle() == 0.0 && t.norm() == 0.0;
    let mut stats = MappingStats {
        points_in: cloud.len(),
        ..MappingStats::default()
    };
    let mut cell_of_point: Vec<u32> = Vec::with_capacity(cloud.len());
    let mut z_of_point: Vec<f32> = Vec::with_capacity(cloud.len());
    let mut counts = vec![0u32; n_cells + 1];
    for p in &cloud.xyz {
        let (x, y, z) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let (x, y, z) = if identity {
            (x, y, z)
        } else {
            (
                m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)] * z + t.x,
                m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)] * z + t.y,
                m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)] * z + t.z,
            )
        };
        if z > height_cap_z {
            stats.points_above_height_cap += 1;
            continue;
        }
        match grid.cell_of(x, y) {
            Some((r, c)) => {
                let cell = grid.index(r, c);
                counts[cell + 1] += 1;
                cell_of_point.push(cell as u32);
                z_of_point.push(z as f32);
            }
            None => stats.points_outside_grid += 1,
        }
    }
    stats.points_used = cell_of_point.len();
    for i in 0..n_cells {
        counts[i + 1] += counts[i];
    }
    let start = counts;
    let mut fill = start.clone();
    let mut z = vec![0f32; stats.points_used];
    for (&cell, &h) in cell_of_point.iter().zip(&z_of_point) {
        let slot = &mut fill[cell as usize];
        z[*slot as usize] = h;
        *slot += 1;
    }
    (HeightBins { start, z }, stats)
}

/// Fills terrain, elevation and step; returns how many points the
/// terrain-relative cap removed (0 without one).
fn fill_height_layers(bins: &mut HeightBins, params: &MappingParams, map: &mut FeatureMap) -> usize {
    let mut capped = 0;
    let n_cells = map.grid.cell_count();
    let mut z = std::mem::take(&mut bins.z);
    let mut terrain = vec![f32::NAN; n_cells];
    let mut elevation = vec![f32::NAN; n_cells];
    for cell in 0..n_cells {
        let (a, b) = (bins.start[cell] as usize, bins.start[cell + 1] as usize);
        if a == b {
            continue;
        }
        let heights = &mut z[a..b];
        terrain[cell] = quantile_in_place(heights, params.terrain_quantile);
        let kept = match params.cap_above_terrain_m {
            Some(cap) => {
                let limit = terrain[cell] + cap as f32;
                let mut k = 0;
                for j in 0..heights.len() {
                    if heights[j] <= limit {
                        heights.swap(j, k);
                        k += 1;
                    }
                }
                capped += heights.len() - k;
                k
            }
            None => heights.len(),
        };
        elevation[cell] = quantile_in_place(&mut heights[..kept], params.elevation_quantile);
        map.observed[cell] = true;
    }
    let step: Vec<f32> = elevation.iter().zip(&terrain).map(|(e, t)| e - t).collect();
    map.layer_mut(Feature::Terrain).copy_from_slice(&terrain);
    map.layer_mut(Feature::Elevation)
        .copy_from_slice(&elevation);
    map.layer_mut(Feature::Step).copy_from_slice(&step);
    capped
}

/// The `q` quantile of `v` by nearest rank on `round(q * (len - 1))`;
/// reorders `v`.
fn quantile_in_place(v: &mut [f32], q: f64) -> f32 {
    let k = (q * (v.len() - 1) as f64 + 0.5) as usize; // nearest rank, no libm call
    *v.select_nth_unstable_by(k, f32::total_cmp).1
}

/// Disc sums of plane-fit moments over an elevation layer, by row prefix sums.
///
/// Within one grid row x is constant, so a row span's x moments follow from
/// its count and y, z sums: the prefix sums hold only the six moments
/// 1, y, z, yy, yz, zz (y in metres from the left column, z from the mean
/// elevation).
struct PlaneFitter {
    n: usize,
    cell_size_m: f64,
    /// Row prefix sums, `(n + 1)` per row, of the moments above (cells
    /// without an elevation contribute zeros).
    prefix: Vec<[f64; 6]>,
}

impl PlaneFitter {
    fn new(grid: &GridSpec, elevation: &[f32]) -> Self {
        let n = grid.cells_per_side;
        let s = grid.cell_size_m;
        // Heights relative to the mean elevation keep the moments well scaled.
        let (sum, count) = elevation
            .iter()
            .filter(|e| e.is_finite())
            .fold((0.0f64, 0usize), |(s, c), &e| (s + f64::from(e), c + 1));
        let z_ref = if count > 0 { sum / count as f64 } else { 0.0 };
        let mut prefix = vec![[0.0f64; 6]; n * (n + 1)];
        for r in 0..n {
            let base = r * (n + 1);
            for c in 0..n {
                let e = elevation[r * n + c];
                let mut m = prefix[base + c];
                if e.is_finite() {
                    let (y, z) = (c as f64 * s, f64::from(e) - z_ref);
                    let add = [1.0, y, z, y * y, y * z, z * z];
                    for k in 0..6 {
                        m[k] += add[k];
                    }
                }
                prefix[base + c + 1] = m;
            }
        }
        Self {
            n,
            cell_size_m: s,
            prefix,
        }
    }

    /// Slope (rad) and roughness (m) of every cell in `mask`, NaN elsewhere.
    fn fit_all(&self, radius_m: f64, min_cells: usize, mask: &[bool]) -> (Vec<f32>, Vec<f32>) {
        let n = self.n;
        let radius_cells = radius_m / self.cell_size_m;
        let reach = radius_cells.floor() as isize;
        // Half-width of the disc on each row offset: cells whose centres lie
        // within the radius of the centre cell's centre.
        let half: Vec<isize> = (-reach..=reach)
            .map(|dy| {
                ((radius_cells * radius_cells - (dy * dy) as f64)
                    .max(0.0)
                    .sqrt()
                    + 1e-9)
                    .floor() as isize
            })
            .collect();
        let mut slope = vec![f32::NAN; n * n];
        let mut rough = vec![f32::NAN; n * n];
        // Moments per cell first, then all plane fits in one batch.
        let (mut cells, mut counts, mut cov) = (Vec::new(), Vec::new(), Vec::new());
        for r in 0..n as isize {
            for c in 0..n as isize {
                let cell = r as usize * n + c as usize;
                if !mask[cell] {
                    continue;
                }
                // moments 1, x, y, z, xx, xy, xz, yy, yz, zz with x relative
                // to this cell's row
                let mut m = [0.0f64; 10];
                for (i, dy) in (-reach..=reach).enumerate() {
                    let rr = r + dy;
                    if rr < 0 || rr >= n as isize {
                        continue;
                    }
                    let lo = (c - half[i]).max(0) as usize;
                    let hi = ((c + half[i] + 1).min(n as isize)) as usize;
                    let row = &self.prefix[rr as usize * (n + 1)..];
                    let (a, b) = (&row[lo], &row[hi]);
                    let span = [b[0] - a[0], b[1] - a[1], b[2] - a[2], b[3] - a[3], b[4] - a[4], b[5] - a[5]];
                    let x = dy as f64 * self.cell_size_m;
                    m[0] += span[0];
                    m[1] += span[0] * x;
                    m[2] += span[1];
                    m[3] += span[2];
                    m[4] += span[0] * x * x;
                    m[5] += span[1] * x;
                    m[6] += span[2] * x;
                    m[7] += span[3];
                    m[8] += span[4];
                    m[9] += span[5];
                }
                if m[0] >= min_cells as f64 {
                    cells.push(cell as u32);
                    counts.push(m[0]);
                    cov.push(covariance(&m));
                }
            }
        }
        let k = cells.len();
        let (mut lambda, mut nz, mut ok) = (vec![0.0; k], vec![0.0; k], vec![false; k]);
        smallest_eigen_batch(&cov, &mut lambda, &mut nz, &mut ok);
        for i in 0..k {
            if ok[i] {
                let cell = cells[i] as usize;
                slope[cell] = acos_unit(nz[i].min(1.0)) as f32;
                rough[cell] = (lambda[i] * counts[i] / (counts[i] - 1.0)).sqrt() as f32;
            }
        }
        (slope, rough)
    }
}

/// The covariance `[cxx, cxy, cxz, cyy, cyz, czz]` of the moments `m`
/// (count, first and second moments of x, y, z).
fn covariance(m: &[f64; 10]) -> [f64; 6] {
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
fn acos_unit(x: f64) -> f64 {
    let p = 1.570_796_305_0
        + x * (-0.214_598_801_6
            + x * (0.088_978_987_4
                + x * (-0.050_174_304_3
                    + x * (0.030_891_881_0 + x * (-0.017_088_125_6 + x * (0.006_670_090_1 + x * -0.001_262_491_1))))));
    (1.0 - x).sqrt() * p
}

#[cfg(test)]
mod tests {
    #[test]
    fn acos_unit_matches_libm() {
        for i in 0..=10_000 {
            let x = f64::from(i) / 10_000.0;
            assert!((super::acos_unit(x) - x.acos()).abs() < 3e-8, "x = {x}");
        }
    }
}

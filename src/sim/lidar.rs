//! Simulated spinning lidar: the paper's CP method (Langer et al. 2020).
//!
//! A dense cloud is projected into the range image of a sensor at a pose and
//! the nearest return per pixel (beam x column) is kept, so nothing behind a
//! surface is seen. Each kept return is the dense cloud's own point, so fine
//! geometry (cables, steps) survives exactly as scanned.
//!
//! # Range image convention
//! Row 0 is the highest beam (largest elevation angle); rows go down.
//! Column `c` covers azimuths around `θ = π - (c + 0.5) 2π / W`: column 0
//! looks backwards, the image centre forwards (+x), the left quarter left
//! (+y), as an image of the surroundings seen from the sensor.
//!
//! # Frames
//! `world_from_sensor` is the sensor's pose. Returns are expressed in the
//! gravity-aligned sensor frame `G`: origin at the sensor, x along the
//! sensor's heading projected on the horizontal, z up. The beams themselves
//! follow the sensor's full attitude (roll and pitch included).

use crate::core::cloud::PointCloud;
use crate::error::{Error, Result};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Geometry of a spinning multi-beam lidar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarModel {
    /// Model name, e.g. `os1-64`.
    pub name: String,
    /// Number of beams (image rows).
    pub beams: usize,
    /// Columns per revolution (image columns): 512, 1024 or 2048 for Ouster.
    pub columns: usize,
    /// Elevation of the highest beam (deg, positive up).
    pub elevation_max_deg: f64,
    /// Elevation of the lowest beam (deg).
    pub elevation_min_deg: f64,
    /// Shortest range the sensor reports (m).
    pub min_range_m: f64,
    /// Longest range the sensor reports (m).
    pub max_range_m: f64,
}

impl LidarModel {
    /// Ouster OS1-64: 45° vertical field of view (+22.5° .. -22.5°) with
    /// uniformly spaced beams, 0.3 m .. 120 m (datasheet rev. 7, 80%
    /// reflectivity target; the 0.3 m minimum is the blanking range).
    pub fn os1_64(columns: usize) -> Result<Self> {
        Self::os1("os1-64", 64, columns)
    }

    /// Ouster OS1-128: the same optics with 128 beams.
    pub fn os1_128(columns: usize) -> Result<Self> {
        Self::os1("os1-128", 128, columns)
    }

    fn os1(name: &str, beams: usize, columns: usize) -> Result<Self> {
        if ![512, 1024, 2048].contains(&columns) {
            return Err(Error::invalid(
                "columns",
                format!("Ouster OS1 modes have 512, 1024 or 2048 columns, got {columns}"),
            ));
        }
        Ok(Self {
            name: name.to_string(),
            beams,
            columns,
            elevation_max_deg: 22.5,
            elevation_min_deg: -22.5,
            min_range_m: 0.3,
            max_range_m: 120.0,
        })
    }

    /// A model by name: `os1-64` or `os1-128`.
    pub fn by_name(name: &str, columns: usize) -> Result<Self> {
        match name {
            "os1-64" => Self::os1_64(columns),
            "os1-128" => Self::os1_128(columns),
            _ => Err(Error::invalid("sensor", format!("unknown sensor `{name}`; known: os1-64, os1-128"))),
        }
    }

    /// Angle between neighbouring beams (rad).
    pub fn beam_spacing_rad(&self) -> f64 {
        (self.elevation_max_deg - self.elevation_min_deg).to_radians() / (self.beams - 1).max(1) as f64
    }

    /// Elevation angle of beam `row` (rad).
    pub fn beam_elevation_rad(&self, row: usize) -> f64 {
        self.elevation_max_deg.to_radians() - row as f64 * self.beam_spacing_rad()
    }

    /// Azimuth of the centre of column `col` (rad), per the module convention.
    pub fn column_azimuth_rad(&self, col: usize) -> f64 {
        std::f64::consts::PI - (col as f64 + 0.5) * std::f64::consts::TAU / self.columns as f64
    }
}

/// One simulated revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Beams of the sensor that took it (image rows).
    pub beams: usize,
    /// Columns per revolution.
    pub columns: usize,
    /// Per pixel (row-major, `beams x columns`): range in metres, 0 where no
    /// return.
    pub range_m: Vec<f32>,
    /// Per pixel: the return in the sensor frame (x forward, y left, z up
    /// along the sensor's own axes); zeros where no return.
    pub xyz_sensor: Vec<[f32; 3]>,
}

impl Scan {
    /// Number of pixels with a return.
    pub fn returns(&self) -> usize {
        self.range_m.iter().filter(|&&r| r > 0.0).count()
    }

    /// The returns as a cloud in the gravity-aligned frame `G` of a sensor
    /// with attitude `world_from_sensor` (see the module docs).
    pub fn to_gravity_aligned(&self, world_from_sensor: &Isometry3<f64>) -> PointCloud {
        let level = level_from_sensor(world_from_sensor);
        let xyz = self
            .range_m
            .iter()
            .zip(&self.xyz_sensor)
            .filter(|(r, _)| **r > 0.0)
            .map(|(_, p)| {
                let q = level * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        PointCloud::from_xyz(xyz)
    }
}

/// The rotation from the sensor frame to its gravity-aligned frame `G`
/// (removes roll and pitch, keeps nothing of yaw).
pub fn level_from_sensor(world_from_sensor: &Isometry3<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = world_from_sensor.rotation.euler_angles();
    UnitQuaternion::from_euler_angles(0.0, 0.0, -yaw) * world_from_sensor.rotation
}

/// The pose of `G` in the world: the sensor's position and yaw only.
pub fn world_from_gravity_aligned(world_from_sensor: &Isometry3<f64>) -> Isometry3<f64> {
    let (_, _, yaw) = world_from_sensor.rotation.euler_angles();
    Isometry3::from_parts(world_from_sensor.translation, UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
}

/// Dense-cloud points binned on a horizontal square lattice, so a scan reads
/// only the points near its pose.
#[derive(Debug, Clone)]
pub struct SpatialIndex {
    /// Edge of one bin (m).
    bin_m: f64,
    /// Lattice origin (m, world x/y of bin (0, 0)'s corner).
    origin: [f64; 2],
    /// Lattice size in bins along x and y.
    dims: [usize; 2],
    /// `start[b]..start[b + 1]` indexes `xyz` for bin `b = iy * dims[0] + ix`.
    start: Vec<u32>,
    /// Points grouped by bin.
    xyz: Vec<[f32; 3]>,
}

impl SpatialIndex {
    /// Bins `cloud` (world frame) on `bin_m` bins.
    pub fn new(cloud: &PointCloud, bin_m: f64) -> Result<Self> {
        if cloud.is_empty() {
            return Err(Error::invalid("environment", "the dense cloud is empty"));
        }
        cloud.check_finite()?;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &cloud.xyz {
            for k in 0..2 {
                lo[k] = lo[k].min(f64::from(p[k]));
                hi[k] = hi[k].max(f64::from(p[k]));
            }
        }
        let dims = [((hi[0] - lo[0]) / bin_m) as usize + 1, ((hi[1] - lo[1]) / bin_m) as usize + 1];
        let bin = |p: &[f32; 3]| {
            let ix = ((f64::from(p[0]) - lo[0]) / bin_m) as usize;
            let iy = ((f64::from(p[1]) - lo[1]) / bin_m) as usize;
            iy.min(dims[1] - 1) * dims[0] + ix.min(dims[0] - 1)
        };
        let mut start = vec![0u32; dims[0] * dims[1] + 1];
        for p in &cloud.xyz {
            start[bin(p) + 1] += 1;
        }
        for i in 1..start.len() {
            start[i] += start[i - 1];
        }
        let mut fill = start.clone();
        let mut xyz = vec![[0f32; 3]; cloud.len()];
        for p in &cloud.xyz {
            let b = bin(p);
            xyz[fill[b] as usize] = *p;
            fill[b] += 1;
        }
        Ok(Self { bin_m, origin: lo, dims, start, xyz })
    }

    /// Calls `f` with every slice of points in bins touching the disc of
    /// `radius_m` around `(x, y)`.
    pub fn for_each_near(&self, x: f64, y: f64, radius_m: f64, mut f: impl FnMut(&[[f32; 3]])) {
        let ix0 = (((x - radius_m - self.origin[0]) / self.bin_m).floor().max(0.0)) as usize;
        let iy0 = (((y - radius_m - self.origin[1]) / self.bin_m).floor().max(0.0)) as usize;
        let ix1 = (((x + radius_m - self.origin[0]) / self.bin_m).floor() as isize).min(self.dims[0] as isize - 1);
        let iy1 = (((y + radius_m - self.origin[1]) / self.bin_m).floor() as isize).min(self.dims[1] as isize - 1);
        if ix1 < 0 || iy1 < 0 {
            return;
        }
        for iy in iy0..=iy1 as usize {
            let row = iy * self.dims[0];
            let (a, b) = (self.start[row + ix0] as usize, self.start[row + ix1 as usize + 1] as usize);
            if a < b {
                f(&self.xyz[a..b]);
            }
        }
    }
}

/// Simulates one revolution of `model` at `world_from_sensor` over the dense
/// points within `crop_radius_m` (horizontal) of the sensor. Points farther
/// away cannot occlude nearer ones inside that radius, so a crop radius of the
/// output grid's half-diagonal loses nothing inside the grid.
///
/// `point_spacing_m` is the dense cloud's sampling distance. Close to the
/// sensor a pixel is narrower than that spacing, and a surface would leave
/// pixels without a point of its own (holes, and farther surfaces shining
/// through them). Each point therefore also claims the neighbouring pixels
/// its surface patch (`point_spacing_m` wide) covers; a pixel won by such a
/// splat returns the splatting point's range along the pixel's own ray.
/// Points above the sensor splat with twice that spacing, more than 1 m
/// above it with four times (walls and ceilings are sampled more coarsely
/// than the ground, in scanner clouds as in `sim::env`).
pub fn simulate(
    model: &LidarModel,
    index: &SpatialIndex,
    world_from_sensor: &Isometry3<f64>,
    crop_radius_m: f64,
    point_spacing_m: f64,
) -> Scan {
    let n_pix = model.beams * model.columns;
    let mut best = vec![f32::INFINITY; n_pix];
    let mut best_xyz = vec![[0f32; 3]; n_pix];
    let mut splat = vec![false; n_pix];
    let (col_rad, row_rad) = (std::f64::consts::TAU / model.columns as f64, model.beam_spacing_rad());
    // the pixel convention of the module docs: row from the elevation below
    // the top beam, column from the azimuth counted from behind
    let half_pixel_min = 0.5 * col_rad.min(row_rad);
    let (el_top, inv_row, beams_f) = (model.elevation_max_deg.to_radians(), 1.0 / row_rad, model.beams as f64);
    let col_scale = model.columns as f64 / std::f64::consts::TAU;
    let (sx, sy) = (world_from_sensor.translation.x, world_from_sensor.translation.y);
    let m = world_from_sensor.rotation.inverse().to_rotation_matrix();
    let m = m.matrix();
    let (r_min, r_max) = (model.min_range_m as f32, model.max_range_m as f32);
    let r2_crop = (crop_radius_m * crop_radius_m) as f32;
    let projector = Projector {
        rot: [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ],
        // the sensor position in world coordinates, subtracted first so that
        // f32 keeps millimetres far from the world origin
        sensor: [sx as f32, sy as f32, world_from_sensor.translation.z as f32],
        r2_crop,
        r_range: [r_min, r_max],
        el_top: el_top as f32,
        inv_row: inv_row as f32,
        beams: beams_f as f32,
        col_scale: col_scale as f32,
        columns: model.columns as u32,
    };
    let mut projected = Vec::new();
    index.for_each_near(sx, sy, crop_radius_m, |points| {
        projector.project(points, &mut projected);
        for q in &projected {
            if q.pixel == u32::MAX {
                continue;
            }
            let (r, [x, y, z]) = (q.range_m, q.xyz);
            let i = q.pixel as usize;
            let (row, col) = (i / model.columns, i % model.columns);
            if r < best[i] {
                best[i] = r;
                best_xyz[i] = [x, y, z];
                splat[i] = false;
            }
            // the patch's angular half-width, in pixels; dense scans (and the
            // procedural environments) sample high walls and ceilings more
            // coarsely than the ground, so points above the sensor splat wider
            let spacing = point_spacing_m * if z > 1.0 { 4.0 } else if z > 0.0 { 2.0 } else { 1.0 };
            let half = 0.5 * spacing / f64::from(r);
            if half <= half_pixel_min {
                continue; // covers no neighbour: the common, far case
            }
            let (hc, hr) = ((half / col_rad - 0.5).ceil().max(0.0) as isize, (half / row_rad - 0.5).ceil().max(0.0) as isize);
            for dr in -hr.min(2)..=hr.min(2) {
                let rr = row as isize + dr;
                if rr < 0 || rr >= model.beams as isize {
                    continue;
                }
                for dc in -hc.min(3)..=hc.min(3) {
                    if dr == 0 && dc == 0 {
                        continue;
                    }
                    let cc = (col as isize + dc).rem_euclid(model.columns as isize) as usize;
                    let j = rr as usize * model.columns + cc;
                    if r < best[j] {
                        best[j] = r;
                        splat[j] = true;
                    }
                }
            }
        }
    });
    for i in 0..n_pix {
        if splat[i] && best[i].is_finite() {
            let (row, col) = (i / model.columns, i % model.columns);
            let (el, az) = (model.beam_elevation_rad(row), model.column_azimuth_rad(col));
            let r = f64::from(best[i]);
            best_xyz[i] = [
                (r * el.cos() * az.cos()) as f32,
                (r * el.cos() * az.sin()) as f32,
                (r * el.sin()) as f32,
            ];
        }
    }
    let range_m: Vec<f32> = best.iter().map(|&r| if r.is_finite() { r } else { 0.0 }).collect();
    let mut scan = Scan {
        beams: model.beams,
        columns: model.columns,
        range_m,
        xyz_sensor: best_xyz,
    };
    remove_see_through(&mut scan);
    scan
}

/// One dense point as the sensor sees it.
#[derive(Debug, Clone, Copy, Default)]
struct Projected {
    /// Pixel index (`row * columns + col`), `u32::MAX` when outside the
    /// crop, the range limits or the field of view.
    pixel: u32,
    /// Range (m).
    range_m: f32,
    /// Position in the sensor frame (m).
    xyz: [f32; 3],
}

/// Constants of one scan's projection, so the per-point loop is plain
/// arithmetic that vectorises (`f32`, no early exits).
struct Projector {
    /// Rotation sensor_from_world (row-major).
    rot: [[f32; 3]; 3],
    /// Sensor position in the world (m).
    sensor: [f32; 3],
    /// Squared horizontal crop radius (m²).
    r2_crop: f32,
    /// Range limits (m).
    r_range: [f32; 2],
    /// Highest beam's elevation (rad), 1 / beam spacing, beam count.
    el_top: f32,
    inv_row: f32,
    beams: f32,
    /// Columns per radian, and columns.
    col_scale: f32,
    columns: u32,
}

impl Projector {
    fn project(&self, points: &[[f32; 3]], out: &mut Vec<Projected>) {
        out.clear();
        out.resize(points.len(), Projected::default());
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU was just checked to have AVX-512F.
                return unsafe { self.project_avx512(points, out) };
            }
        }
        self.project_portable(points, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn project_avx512(&self, points: &[[f32; 3]], out: &mut [Projected]) {
        self.project_portable(points, out);
    }

    #[inline(always)]
    fn project_portable(&self, points: &[[f32; 3]], out: &mut [Projected]) {
        let [[a, b, c], [d, e, f], [g, h, k]] = self.rot;
        let [sx, sy, sz] = self.sensor;
        for (p, o) in points.iter().zip(out.iter_mut()) {
            let (wx, wy, wz) = (p[0] - sx, p[1] - sy, p[2] - sz);
            let x = a * wx + b * wy + c * wz;
            let y = d * wx + e * wy + f * wz;
            let z = g * wx + h * wy + k * wz;
            let horiz = (x * x + y * y).sqrt();
            let r = (horiz * horiz + z * z).sqrt();
            let row_f = (self.el_top - fast_atan2_f32(z, horiz)) * self.inv_row + 0.5;
            let col = ((std::f32::consts::PI - fast_atan2_f32(y, x)) * self.col_scale) as u32;
            let col = if col >= self.columns { col - self.columns } else { col };
            let ok = wx * wx + wy * wy <= self.r2_crop
                && r >= self.r_range[0]
                && r <= self.r_range[1]
                && row_f >= 0.0
                && row_f < self.beams;
            let pixel = (row_f as u32) * self.columns + col;
            *o = Projected {
                pixel: if ok { pixel } else { u32::MAX },
                range_m: r,
                xyz: [x, y, z],
            };
        }
    }
}

/// `atan2(y, x)` in `f32` to within 1e-6 rad (a pixel is 3e-3 rad wide or
/// more), several times cheaper than libm's: Abramowitz & Stegun 4.4.49 on
/// [0, 1] (|error| <= 2e-8) and octant reflections, branch-free so the
/// projection loop vectorises.
#[inline(always)]
fn fast_atan2_f32(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    let a = if hi > 0.0 { lo / hi } else { 0.0 };
    let s = a * a;
    let mut r = a
        * (1.0
            + s * (-0.333_331_45
                + s * (0.199_935_51
                    + s * (-0.142_089
                        + s * (0.106_562_64 + s * (-0.075_289_64 + s * (0.042_909_614 + s * (-0.016_165_737 + s * 0.002_866_225_7))))))));
    r = if ay > ax { std::f32::consts::FRAC_PI_2 - r } else { r };
    r = if x < 0.0 { std::f32::consts::PI - r } else { r };
    if y < 0.0 { -r } else { r }
}

/// Drops returns seen through gaps of a nearer surface.
///
/// Close to the sensor a pixel is smaller than the dense cloud's point
/// spacing, so a near surface can leave single pixels without a point of its
/// own, through which a farther surface would "shine". A return whose two
/// horizontal or two vertical neighbours are both much nearer (closer than
/// `0.8 r - 0.1 m`) lies in such a gap and is removed. (Genuine one-pixel
/// holes in a near surface are lost too, which a real lidar's beam
/// divergence would mostly blur as well.)
pub fn remove_see_through(scan: &mut Scan) {
    let (h, w) = (scan.beams, scan.columns);
    let r = scan.range_m.clone();
    let near = |i: usize, limit: f32| r[i] > 0.0 && r[i] < limit;
    for row in 0..h {
        for col in 0..w {
            let i = row * w + col;
            if r[i] <= 0.0 {
                continue;
            }
            let limit = 0.8 * r[i] - 0.1;
            let (left, right) = (row * w + (col + w - 1) % w, row * w + (col + 1) % w);
            let horizontal = near(left, limit) && near(right, limit);
            let vertical = row > 0 && row + 1 < h && near(i - w, limit) && near(i + w, limit);
            if horizontal || vertical {
                scan.range_m[i] = 0.0;
                scan.xyz_sensor[i] = [0.0; 3];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_atan2_is_within_1e6_rad() {
        for i in 0..3600 {
            let a = (f64::from(i) / 10.0).to_radians() - std::f64::consts::PI;
            for r in [0.01, 1.0, 50.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let d = f64::from(super::fast_atan2_f32(y as f32, x as f32)) - y.atan2(x);
                let d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                assert!(d.abs() < 1e-6, "{a}: {d}");
            }
        }
    }
}

//! Simulated lidar: the paper's CP method (Langer et al. 2020).
//!
//! A dense cloud is projected into the range image of a sensor at a pose and
//! the nearest return per pixel (beam x column) is kept, so nothing behind a
//! surface is seen. Each kept return is the dense cloud's own point, so fine
//! geometry (cables, steps) survives exactly as scanned.
//!
//! # Sensors
//! [`LidarModel::by_name`] knows these models (`docs/dataset.md`, "Sensors",
//! has the sources):
//!
//! | name | beams | vertical FOV | columns | range (m) | range noise σ (m) |
//! |---|---|---|---|---|---|
//! | `os1-64` | 64 | +22.5° .. -22.5°, uniform | 512 / 1024 / 2048 | 0.3 - 120 | 0.015 |
//! | `os1-128` | 128 | +22.5° .. -22.5°, uniform | 512 / 1024 / 2048 | 0.3 - 120 | 0.015 |
//! | `os0-128` | 128 | +45° .. -45°, uniform | 512 / 1024 / 2048 | 0.3 - 50 | 0.015 |
//! | `vlp16` | 16 | +15° .. -15°, 2° apart | 1800 (10 Hz); 900 (20 Hz), 3600 (5 Hz) | 0.5 - 100 | 0.03 |
//! | `xt32` | 32 | +15° .. -16°, 1° apart | 2000 (10 Hz); 1000 (20 Hz), 4000 (5 Hz) | 0.05 - 120 | 0.01 |
//! | `mid360` | 119 rows | +52° .. -7°, 0.5° rows | 1440 (0.25°) | 0.1 - 40 | 0.02 |
//!
//! `columns = 0` asks for the sensor's default (1024 for Ouster, the 10 Hz
//! mode otherwise); any other count the sensor has no mode for is refused
//! with the modes it has.
//!
//! Beams are either uniformly spaced between `elevation_max_deg` and
//! `elevation_min_deg` (every model above; the projection maps an elevation
//! to its row with one multiply) or given as a table of per-beam elevations
//! ([`LidarModel::with_beam_table`], for sensors with non-uniform beams;
//! rows are then found through a 0.01° lookup table).
//!
//! The Livox Mid-360 is not a spinning multi-beam lidar: its prism scanner
//! draws a non-repetitive pattern of about 20,000 points per 0.1 s frame over
//! 360° x (-7° .. +52°). It is approximated within the range-image projection
//! ([`ScanPattern::NonRepetitive`]): a fine image (0.5° rows, 0.25° columns)
//! is simulated as for any lidar, then each scan keeps a pseudo-random subset
//! of its pixels ([`LidarModel::pattern_mask`], drawn from the sample's rng,
//! so it differs from scan to scan but is deterministic), about
//! `points_per_scan` of them, twice as dense at the middle of the vertical
//! field of view as at its edges. What is approximated: the sampled
//! directions are snapped to the 0.5° x 0.25° pixel grid (the real pattern
//! is continuous, with angular precision < 0.15°), at most one point per
//! pixel, the density profile is assumed (Livox publishes none), and the
//! frame has no motion distortion or per-point timing.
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

use crate::rng::Rng;
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::{Error, Result};
use unrealnet_core::frames::level_from_sensor;

/// Names [`LidarModel::by_name`] knows.
pub const SENSOR_NAMES: [&str; 6] = ["os1-64", "os1-128", "os0-128", "vlp16", "xt32", "mid360"];

/// Column counts (image columns per revolution) of the Ouster modes.
pub const OUSTER_COLUMNS: [usize; 3] = [512, 1024, 2048];

/// Resolution of the elevation-to-row lookup table of beam-table models (deg).
const TABLE_BIN_DEG: f64 = 0.01;

/// How a scan samples the sensor's range image.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ScanPattern {
    /// Every pixel, every scan (spinning multi-beam lidars).
    #[default]
    Full,
    /// A pseudo-random subset of about `points_per_scan` pixels per scan,
    /// `centre_density` times as dense at the middle row of the field of
    /// view as at its top and bottom rows (linear in between).
    NonRepetitive {
        /// Expected number of sampled pixels per scan.
        points_per_scan: usize,
        /// Density at the middle of the vertical field of view relative to
        /// its edges.
        centre_density: f64,
    },
}

impl ScanPattern {
    fn is_full(&self) -> bool {
        *self == ScanPattern::Full
    }
}

/// Geometry and range noise of a lidar.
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
    /// Per-beam elevations (deg, top beam first, strictly decreasing) of a
    /// sensor with non-uniform beams; `None`: uniform between
    /// `elevation_max_deg` and `elevation_min_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beam_elevations_deg: Option<Vec<f64>>,
    /// The sensor's own range noise, one standard deviation (m, datasheet
    /// precision; see `sim::noise` for how it is applied).
    #[serde(default)]
    pub range_noise_m: f64,
    /// How a scan samples the image.
    #[serde(default, skip_serializing_if = "ScanPattern::is_full")]
    pub pattern: ScanPattern,
    /// Returns only where the beam's own ray crosses a surface: a point is
    /// seen in its pixel only if its surface patch (see [`simulate`])
    /// reaches the ray at the beam's elevation. Without it
    /// (the Ouster models, kept as they always were) the nearest point
    /// anywhere in the pixel's elevation band is the return, which places a
    /// floor's rings up to half a beam spacing nearer than the beams' own
    /// (for 2° beams, a -1° ring on a floor 0.6 m down at 17 m, not 34 m).
    #[serde(default)]
    pub exact_rays: bool,
}

impl LidarModel {
    /// Ouster OS1-64: 45° vertical field of view (+22.5° .. -22.5°) with
    /// uniformly spaced beams, 0.3 m .. 120 m (datasheet rev. 7, 80%
    /// reflectivity target; the 0.3 m minimum is the blanking range); range
    /// noise 1.5 cm (1σ repeatability at high SNR, OS1 datasheet).
    pub fn os1_64(columns: usize) -> Result<Self> {
        Self::ouster("os1-64", 64, 22.5, 120.0, columns)
    }

    /// Ouster OS1-128: the same optics with 128 beams.
    pub fn os1_128(columns: usize) -> Result<Self> {
        Self::ouster("os1-128", 128, 22.5, 120.0, columns)
    }

    /// Ouster OS0-128: 90° vertical field of view (+45° .. -45°), uniform
    /// beams, 0.3 m (blanking) .. 50 m (datasheet, 80% target), 512, 1024 or
    /// 2048 columns; range noise taken as the OS1's 1.5 cm.
    pub fn os0_128(columns: usize) -> Result<Self> {
        Self::ouster("os0-128", 128, 45.0, 50.0, columns)
    }

    fn ouster(
        name: &str,
        beams: usize,
        half_fov_deg: f64,
        max_range_m: f64,
        columns: usize,
    ) -> Result<Self> {
        let columns = if columns == 0 { 1024 } else { columns };
        if !OUSTER_COLUMNS.contains(&columns) {
            return Err(Error::invalid(
                "columns",
                format!(
                    "Ouster {name} modes have 512, 1024 or 2048 columns (0: 1024), got {columns}"
                ),
            ));
        }
        Ok(Self {
            name: name.to_string(),
            beams,
            columns,
            elevation_max_deg: half_fov_deg,
            elevation_min_deg: -half_fov_deg,
            min_range_m: 0.3,
            max_range_m,
            beam_elevations_deg: None,
            range_noise_m: 0.015,
            pattern: ScanPattern::Full,
            exact_rays: name == "os0-128",
        })
    }

    /// Velodyne VLP-16 (Puck): 16 beams, +15° .. -15° at 2°, 0.2° azimuth
    /// at 10 Hz (1800 columns; 900 at 20 Hz, 3600 at 5 Hz; 0: 1800), up to
    /// 100 m, range accuracy ±3 cm typical (datasheet); minimum range 0.5 m
    /// (the sensor's datasheet states none; the ROS drivers drop returns
    /// nearer than 0.4-0.9 m).
    pub fn vlp16(columns: usize) -> Result<Self> {
        let columns = Self::fixed_modes("vlp16", columns, &[1800, 900, 3600])?;
        Ok(Self {
            name: "vlp16".to_string(),
            beams: 16,
            columns,
            elevation_max_deg: 15.0,
            elevation_min_deg: -15.0,
            min_range_m: 0.5,
            max_range_m: 100.0,
            beam_elevations_deg: None,
            range_noise_m: 0.03,
            pattern: ScanPattern::Full,
            exact_rays: true,
        })
    }

    /// Hesai PandarXT-32: 32 beams, +15° .. -16° at 1°, 0.18° azimuth at
    /// 10 Hz (2000 columns; 1000 at 20 Hz, 4000 at 5 Hz; 0: 2000), 0.05 m ..
    /// 120 m, range accuracy ±1 cm typical (datasheet).
    pub fn xt32(columns: usize) -> Result<Self> {
        let columns = Self::fixed_modes("xt32", columns, &[2000, 1000, 4000])?;
        Ok(Self {
            name: "xt32".to_string(),
            beams: 32,
            columns,
            elevation_max_deg: 15.0,
            elevation_min_deg: -16.0,
            min_range_m: 0.05,
            max_range_m: 120.0,
            beam_elevations_deg: None,
            range_noise_m: 0.01,
            pattern: ScanPattern::Full,
            exact_rays: true,
        })
    }

    /// Livox Mid-360-like: 360° x (+52° .. -7°), 0.1 m .. 40 m (10% target),
    /// range precision 2 cm (1σ at 10 m), about 20,000 points per 0.1 s
    /// frame (200,000 points/s) in a non-repetitive pattern, approximated as
    /// a 119 x 1440 image (0.5° rows, 0.25° columns) sampled sparsely (see
    /// the module docs). `columns` must be 0 or 1440.
    pub fn mid360(columns: usize) -> Result<Self> {
        let columns = Self::fixed_modes("mid360", columns, &[1440])?;
        Ok(Self {
            name: "mid360".to_string(),
            beams: 119,
            columns,
            elevation_max_deg: 52.0,
            elevation_min_deg: -7.0,
            min_range_m: 0.1,
            max_range_m: 40.0,
            beam_elevations_deg: None,
            range_noise_m: 0.02,
            pattern: ScanPattern::NonRepetitive {
                points_per_scan: 20_000,
                centre_density: 2.0,
            },
            exact_rays: true,
        })
    }

    /// `columns` if it is one of `modes`, the first mode for 0, else an error.
    fn fixed_modes(name: &str, columns: usize, modes: &[usize]) -> Result<usize> {
        if columns == 0 {
            return Ok(modes[0]);
        }
        if modes.contains(&columns) {
            return Ok(columns);
        }
        let list: Vec<String> = modes.iter().map(usize::to_string).collect();
        Err(Error::invalid(
            "columns",
            format!(
                "{name} has {} columns (0: {}), got {columns}",
                list.join(" or "),
                modes[0]
            ),
        ))
    }

    /// A spinning lidar with non-uniformly spaced beams: `elevations_deg`
    /// per beam, top first, strictly decreasing, at least two.
    pub fn with_beam_table(
        name: &str,
        elevations_deg: Vec<f64>,
        columns: usize,
        range_m: [f64; 2],
        range_noise_m: f64,
    ) -> Result<Self> {
        if elevations_deg.len() < 2
            || elevations_deg
                .iter()
                .any(|e| !e.is_finite() || e.abs() >= 90.0)
            || elevations_deg.windows(2).any(|w| w[1] >= w[0])
        {
            return Err(Error::invalid(
                "beam_elevations_deg",
                "needs at least two finite elevations within ±90°, strictly decreasing (top beam first)",
            ));
        }
        let noise_ok = range_noise_m.is_finite() && range_noise_m >= 0.0;
        if columns < 2 || !(range_m[0] >= 0.0 && range_m[0] < range_m[1]) || !noise_ok {
            return Err(Error::invalid(
                "sensor",
                "needs >= 2 columns, 0 <= min range < max range and noise >= 0",
            ));
        }
        Ok(Self {
            name: name.to_string(),
            beams: elevations_deg.len(),
            columns,
            elevation_max_deg: elevations_deg[0],
            elevation_min_deg: elevations_deg[elevations_deg.len() - 1],
            min_range_m: range_m[0],
            max_range_m: range_m[1],
            beam_elevations_deg: Some(elevations_deg),
            range_noise_m,
            pattern: ScanPattern::Full,
            exact_rays: true,
        })
    }

    /// A model by name (one of [`SENSOR_NAMES`]); `columns` as each
    /// constructor documents (0: the sensor's default).
    pub fn by_name(name: &str, columns: usize) -> Result<Self> {
        match name {
            "os1-64" => Self::os1_64(columns),
            "os1-128" => Self::os1_128(columns),
            "os0-128" => Self::os0_128(columns),
            "vlp16" => Self::vlp16(columns),
            "xt32" => Self::xt32(columns),
            "mid360" => Self::mid360(columns),
            _ => Err(Error::invalid(
                "sensor",
                format!(
                    "unknown sensor `{name}`; known: {}",
                    SENSOR_NAMES.join(", ")
                ),
            )),
        }
    }

    /// True for the Ouster models, whose column count is a free choice of
    /// 512, 1024 or 2048 (the others have theirs from their rotation rate).
    pub fn is_ouster(name: &str) -> bool {
        matches!(name, "os1-64" | "os1-128" | "os0-128")
    }

    /// Angle between neighbouring beams (rad); the mean spacing for a beam
    /// table.
    pub fn beam_spacing_rad(&self) -> f64 {
        (self.elevation_max_deg - self.elevation_min_deg).to_radians()
            / (self.beams - 1).max(1) as f64
    }

    /// Elevation angle of beam `row` (rad).
    pub fn beam_elevation_rad(&self, row: usize) -> f64 {
        match &self.beam_elevations_deg {
            Some(table) => table[row].to_radians(),
            None => self.elevation_max_deg.to_radians() - row as f64 * self.beam_spacing_rad(),
        }
    }

    /// Azimuth of the centre of column `col` (rad), per the module convention.
    pub fn column_azimuth_rad(&self, col: usize) -> f64 {
        std::f64::consts::PI - (col as f64 + 0.5) * std::f64::consts::TAU / self.columns as f64
    }

    /// The pixels one scan samples (`beams x columns`, true = sampled), drawn
    /// from `rng`; `None` for a full pattern (every pixel, no draw).
    pub fn pattern_mask(&self, rng: &mut Rng) -> Option<Vec<bool>> {
        let ScanPattern::NonRepetitive {
            points_per_scan,
            centre_density,
        } = self.pattern
        else {
            return None;
        };
        // density per row: 1 at the top and bottom rows, `centre_density` at
        // the middle, linear in between; scaled to `points_per_scan` pixels
        let half = 0.5 * (self.beams - 1).max(1) as f64;
        let weight: Vec<f64> = (0..self.beams)
            .map(|row| 1.0 + (centre_density - 1.0) * (1.0 - (row as f64 - half).abs() / half))
            .collect();
        let scale = points_per_scan as f64 / (self.columns as f64 * weight.iter().sum::<f64>());
        // one draw from the caller's stream seeds the scan's own
        let mut r = Rng::new(rng.next_u64());
        let mut mask = Vec::with_capacity(self.beams * self.columns);
        for w in weight {
            let p = (w * scale).min(1.0);
            mask.extend((0..self.columns).map(|_| r.chance(p)));
        }
        Some(mask)
    }

    /// The elevation-to-row lookup of a beam table: bin `b` is centred
    /// `b` bins of 0.01° below the returned top (deg), as the projection's
    /// `(top - el) / bin + 0.5` rounds; each bin holds its nearest beam's row,
    /// bins more than half a neighbour gap beyond the top or bottom beam
    /// hold none (`u32::MAX`).
    fn row_lookup(table: &[f64]) -> (f64, Vec<u32>) {
        let n = table.len();
        let top = table[0] + 0.5 * (table[0] - table[1]);
        let bottom = table[n - 1] - 0.5 * (table[n - 2] - table[n - 1]);
        let bins = ((top - bottom) / TABLE_BIN_DEG).floor() as usize + 1;
        let mut rows = Vec::with_capacity(bins);
        let mut row = 0usize;
        for b in 0..bins {
            let el = top - b as f64 * TABLE_BIN_DEG;
            while row + 1 < n && (table[row + 1] - el).abs() < (table[row] - el).abs() {
                row += 1;
            }
            rows.push(if el < bottom { u32::MAX } else { row as u32 });
        }
        (top, rows)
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
        for p in cloud.xyz() {
            for k in 0..2 {
                lo[k] = lo[k].min(f64::from(p[k]));
                hi[k] = hi[k].max(f64::from(p[k]));
            }
        }
        let dims = [
            ((hi[0] - lo[0]) / bin_m) as usize + 1,
            ((hi[1] - lo[1]) / bin_m) as usize + 1,
        ];
        let bin = |p: &[f32; 3]| {
            let ix = ((f64::from(p[0]) - lo[0]) / bin_m) as usize;
            let iy = ((f64::from(p[1]) - lo[1]) / bin_m) as usize;
            iy.min(dims[1] - 1) * dims[0] + ix.min(dims[0] - 1)
        };
        let mut start = vec![0u32; dims[0] * dims[1] + 1];
        for p in cloud.xyz() {
            start[bin(p) + 1] += 1;
        }
        for i in 1..start.len() {
            start[i] += start[i - 1];
        }
        let mut fill = start.clone();
        let mut xyz = vec![[0f32; 3]; cloud.len()];
        for p in cloud.xyz() {
            let b = bin(p);
            xyz[fill[b] as usize] = *p;
            fill[b] += 1;
        }
        Ok(Self {
            bin_m,
            origin: lo,
            dims,
            start,
            xyz,
        })
    }

    /// Calls `f` with every slice of points in bins touching the disc of
    /// `radius_m` around `(x, y)`.
    pub fn for_each_near(&self, x: f64, y: f64, radius_m: f64, mut f: impl FnMut(&[[f32; 3]])) {
        let ix0 = (((x - radius_m - self.origin[0]) / self.bin_m)
            .floor()
            .max(0.0)) as usize;
        let iy0 = (((y - radius_m - self.origin[1]) / self.bin_m)
            .floor()
            .max(0.0)) as usize;
        let ix1 = (((x + radius_m - self.origin[0]) / self.bin_m).floor() as isize)
            .min(self.dims[0] as isize - 1);
        let iy1 = (((y + radius_m - self.origin[1]) / self.bin_m).floor() as isize)
            .min(self.dims[1] as isize - 1);
        if ix1 < 0 || iy1 < 0 {
            return;
        }
        for iy in iy0..=iy1 as usize {
            let row = iy * self.dims[0];
            let (a, b) = (
                self.start[row + ix0] as usize,
                self.start[row + ix1 as usize + 1] as usize,
            );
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
///
/// With [`LidarModel::exact_rays`] a point is seen in its own pixel only if
/// its patch reaches the pixel's beam ray (its distance from the ray, along
/// the elevation, at most one point spacing, scaled as for splats: real
/// dense clouds are sampled irregularly, and a half-spacing test leaves
/// holes), so returns lie on the beams' elevations, not anywhere in the band
/// between two beams.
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
    let (col_rad, row_rad) = (
        std::f64::consts::TAU / model.columns as f64,
        model.beam_spacing_rad(),
    );
    // the pixel convention of the module docs: row from the elevation below
    // the top beam, column from the azimuth counted from behind
    let half_pixel_min = 0.5 * col_rad.min(row_rad);
    // a beam table projects on its fine lookup grid first, then to rows
    let lookup = model
        .beam_elevations_deg
        .as_deref()
        .map(LidarModel::row_lookup);
    let (el_top, inv_row, beams_f) = match &lookup {
        None => (
            model.elevation_max_deg.to_radians(),
            1.0 / row_rad,
            model.beams as f64,
        ),
        Some((top_deg, rows)) => (
            top_deg.to_radians(),
            1.0 / TABLE_BIN_DEG.to_radians(),
            rows.len() as f64,
        ),
    };
    let col_scale = model.columns as f64 / std::f64::consts::TAU;
    let (sx, sy) = (
        world_from_sensor.translation.x,
        world_from_sensor.translation.y,
    );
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
        exact: model.exact_rays && lookup.is_none(),
        row_rad: row_rad as f32,
        spacing_m: point_spacing_m as f32,
    };
    let mut projected = Vec::new();
    index.for_each_near(sx, sy, crop_radius_m, |points| {
        projector.project(points, &mut projected);
        if let Some((_, rows)) = &lookup {
            let columns = model.columns as u32;
            for q in projected.iter_mut().filter(|q| q.pixel != u32::MAX) {
                let row = rows[(q.pixel / columns) as usize];
                let seen = row != u32::MAX
                    && (!model.exact_rays || {
                        let [x, y, z] = q.xyz;
                        let dev = (f64::from(z).atan2(f64::from(x).hypot(f64::from(y)))
                            - model.beam_elevation_rad(row as usize))
                        .abs();
                        dev * f64::from(q.range_m) <= point_spacing_m * f64::from(patch_scale(z))
                    });
                q.pixel = if seen {
                    row * columns + q.pixel % columns
                } else {
                    u32::MAX
                };
            }
        }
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
            let spacing = point_spacing_m
                * if z > 1.0 {
                    4.0
                } else if z > 0.0 {
                    2.0
                } else {
                    1.0
                };
            let half = 0.5 * spacing / f64::from(r);
            if half <= half_pixel_min {
                continue; // covers no neighbour: the common, far case
            }
            let (hc, hr) = (
                (half / col_rad - 0.5).ceil().max(0.0) as isize,
                (half / row_rad - 0.5).ceil().max(0.0) as isize,
            );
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
    let range_m: Vec<f32> = best
        .iter()
        .map(|&r| if r.is_finite() { r } else { 0.0 })
        .collect();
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
    /// Highest beam's elevation (rad), 1 / beam spacing, beam count (for a
    /// beam table: of its lookup grid's bins instead).
    el_top: f32,
    inv_row: f32,
    beams: f32,
    /// Columns per radian, and columns.
    col_scale: f32,
    columns: u32,
    /// Keep only points whose patch reaches their beam's ray
    /// ([`LidarModel::exact_rays`], uniform beams; tables check after the
    /// lookup).
    exact: bool,
    /// Beam spacing (rad) and the dense cloud's point spacing (m).
    row_rad: f32,
    spacing_m: f32,
}

/// How much wider than the ground's the dense cloud's sampling is at height
/// `z` above the sensor (m): walls and ceilings are sampled more coarsely,
/// see [`simulate`].
#[inline(always)]
fn patch_scale(z: f32) -> f32 {
    if z > 1.0 {
        4.0
    } else if z > 0.0 {
        2.0
    } else {
        1.0
    }
}

/// [`Projector::project_portable`] as a kernel of
/// [`unrealnet_core::simd::with_avx512f`].
struct Project<'a, const EXACT: bool>(&'a Projector, &'a [[f32; 3]], &'a mut [Projected]);

impl<const EXACT: bool> unrealnet_core::simd::Kernel for Project<'_, EXACT> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        Projector::project_portable::<EXACT>(self.0, self.1, self.2);
    }
}

impl Projector {
    fn project(&self, points: &[[f32; 3]], out: &mut Vec<Projected>) {
        out.clear();
        out.resize(points.len(), Projected::default());
        let out = out.as_mut_slice();
        if self.exact {
            unrealnet_core::simd::with_avx512f(Project::<true>(self, points, out));
        } else {
            unrealnet_core::simd::with_avx512f(Project::<false>(self, points, out));
        }
    }

    #[inline(always)]
    fn project_portable<const EXACT: bool>(
        this: &Self,
        points: &[[f32; 3]],
        out: &mut [Projected],
    ) {
        let [[a, b, c], [d, e, f], [g, h, k]] = this.rot;
        let [sx, sy, sz] = this.sensor;
        for (p, o) in points.iter().zip(out.iter_mut()) {
            let (wx, wy, wz) = (p[0] - sx, p[1] - sy, p[2] - sz);
            let x = a * wx + b * wy + c * wz;
            let y = d * wx + e * wy + f * wz;
            let z = g * wx + h * wy + k * wz;
            let horiz = (x * x + y * y).sqrt();
            let r = (horiz * horiz + z * z).sqrt();
            let row_f = (this.el_top - fast_atan2_f32(z, horiz)) * this.inv_row + 0.5;
            let col = ((std::f32::consts::PI - fast_atan2_f32(y, x)) * this.col_scale) as u32;
            let col = if col >= this.columns {
                col - this.columns
            } else {
                col
            };
            let ok = wx * wx + wy * wy <= this.r2_crop
                && r >= this.r_range[0]
                && r <= this.r_range[1]
                && row_f >= 0.0
                && row_f < this.beams;
            let row = row_f as u32;
            // the point's distance from its beam's ray (m), within its patch's
            // reach (one point spacing: dense clouds are sampled irregularly)
            let ok = ok
                && (!EXACT
                    || ((row_f - row as f32) - 0.5).abs() * this.row_rad * r
                        <= this.spacing_m * patch_scale(z));
            let pixel = row * this.columns + col;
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
                        + s * (0.106_562_64
                            + s * (-0.075_289_64
                                + s * (0.042_909_614
                                    + s * (-0.016_165_737 + s * 0.002_866_225_7))))))));
    r = if ay > ax {
        std::f32::consts::FRAC_PI_2 - r
    } else {
        r
    };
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
    fn the_row_lookup_gives_each_bin_its_nearest_beam() {
        let table = [10.0, 4.0, 2.0, 0.0, -6.0];
        let (top, rows) = super::LidarModel::row_lookup(&table);
        assert_eq!(top, 13.0);
        let bin = super::TABLE_BIN_DEG;
        for (b, &row) in rows.iter().enumerate() {
            let el = top - b as f64 * bin;
            // nearest beam, none more than half a gap outside the outer beams
            let nearest = (0..table.len())
                .min_by(|&i, &j| (table[i] - el).abs().total_cmp(&(table[j] - el).abs()))
                .unwrap_or(0);
            if el < -9.0 {
                assert_eq!(row, u32::MAX, "{el}");
            } else if (el - 7.0).abs() > bin
                && (el - 3.0).abs() > bin
                && (el - 1.0).abs() > bin
                && (el + 3.0).abs() > bin
            {
                assert_eq!(row as usize, nearest, "{el}");
            }
        }
        assert!((top - (rows.len() - 1) as f64 * bin - -9.0).abs() <= bin);
    }

    #[test]
    fn fast_atan2_is_within_1e6_rad() {
        for i in 0..3600 {
            let a = (f64::from(i) / 10.0).to_radians() - std::f64::consts::PI;
            for r in [0.01, 1.0, 50.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let d = f64::from(super::fast_atan2_f32(y as f32, x as f32)) - y.atan2(x);
                let d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                assert!(d.abs() < 1e-6, "{a}: {d}");
            }
        }
    }
}

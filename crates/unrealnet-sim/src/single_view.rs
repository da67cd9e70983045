//! One-viewpoint survey scans of an environment.
//!
//! The shared real room (PCL's `room_scan1`) is one scan taken from one
//! place: whatever its scanner could not see (under desks, behind cabinets,
//! far floor between scan lines) is missing from it, so its ground truth has
//! holes and a simulated lidar at another pose sees through them. A
//! procedural environment is complete. [`survey_scan`] turns it into what a
//! survey scanner standing at one free pose would record, so that data sets
//! built on it (`unrealnet datagen --single-view SEED`) meet the same
//! acquisition as the real room's.
//!
//! The scanner is level (x forward, y left, z up, world axes), stands at a
//! free cell drawn from the seed, [`SURVEY_HEIGHT_M`] above its terrain
//! (lowered under overhangs as sample poses are), and records one return per
//! pixel of a spherical image of [`SURVEY_BEAMS`] x [`SURVEY_COLUMNS`] pixels
//! over elevations ±[`SURVEY_HALF_FOV_DEG`] with the lidar simulation's own
//! occlusion ([`lidar::simulate`]). The returns are the environment's own
//! points (or splats on their surface patches), noise-free: the noising
//! pipeline of each sample comes after, as for any environment.

use crate::dataset::{DatasetParams, Prepared, Split};
use crate::lidar::{self, LidarModel, ScanPattern};
use crate::rng::Rng;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::{Error, Result};
use unrealnet_core::feature_map::Feature;

/// Scanner height range above the terrain of its cell (m): the real room's
/// scanner stood 1.28 m above its floor (`pcl_room_scan1.json`,
/// `floor_z_m`); survey tripods stand 1.2-1.7 m.
pub const SURVEY_HEIGHT_M: [f64; 2] = [1.2, 1.7];
/// Rows of the survey image.
pub const SURVEY_BEAMS: usize = 256;
/// Columns of the survey image (0.5° apart).
pub const SURVEY_COLUMNS: usize = 720;
/// Half the vertical field of view (deg); rows are 0.63° apart.
pub const SURVEY_HALF_FOV_DEG: f64 = 80.0;
/// Longest range recorded (m).
pub const SURVEY_MAX_RANGE_M: f64 = 60.0;
/// Rng stream of the scanner's pose, forked from the `--single-view` seed.
const STREAM_SURVEY_POSE: u64 = 0x5C_A4;

/// Where the survey scanner stood and what it recorded.
#[derive(Debug, Clone)]
pub struct SurveyScan {
    /// The returns, world frame (m).
    pub cloud: PointCloud,
    /// The scanner's position, world frame (m).
    pub scanner_m: [f64; 3],
    /// Its height above the terrain of its cell (m).
    pub height_m: f64,
    /// Points of the complete environment.
    pub points_before: usize,
}

/// The survey scanner: a level spherical image with the lidar's occlusion.
fn survey_model() -> LidarModel {
    LidarModel {
        name: "survey".to_string(),
        beams: SURVEY_BEAMS,
        columns: SURVEY_COLUMNS,
        elevation_max_deg: SURVEY_HALF_FOV_DEG,
        elevation_min_deg: -SURVEY_HALF_FOV_DEG,
        min_range_m: 0.3,
        max_range_m: SURVEY_MAX_RANGE_M,
        beam_elevations_deg: None,
        range_noise_m: 0.0,
        pattern: ScanPattern::Full,
        exact_rays: false,
    }
}

/// What one survey scanner at a free pose of `cloud` (drawn from `seed`)
/// records. Errors when the environment has no free cell to stand on.
pub fn survey_scan(cloud: &PointCloud, params: &DatasetParams, seed: u64) -> Result<SurveyScan> {
    let env = Prepared::new(cloud, params)?;
    let cells = env.pose_cells(Split::All, params);
    if cells.is_empty() {
        return Err(Error::invalid(
            "single_view",
            "the environment has no free cell for the survey scanner to stand on",
        ));
    }
    let mut rng = Rng::new(seed).fork(STREAM_SURVEY_POSE);
    let cell = cells[rng.below(cells.len() as u64) as usize];
    let g = env.truth.grid();
    let [x, y] = g.cell_centre(cell / g.cells_per_side(), cell % g.cells_per_side());
    // under an overhang the range is lowered, its bottom with it if need be
    let top = env
        .max_sensor_height_m(cell, params)
        .min(SURVEY_HEIGHT_M[1]);
    let height_m = rng.range(SURVEY_HEIGHT_M[0].min(top), top);
    let z = f64::from(env.truth.layer(Feature::Terrain)[cell]) + height_m;
    let pose = Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity());
    let scan = lidar::simulate(
        &survey_model(),
        &env.index,
        &pose,
        2.0 * SURVEY_MAX_RANGE_M,
        env.point_spacing_m,
    );
    // the scanner is level: world = its gravity-aligned frame shifted by its position
    let xyz: Vec<[f32; 3]> = scan
        .to_gravity_aligned(&pose)
        .into_xyz()
        .into_iter()
        .map(|p| {
            [
                (f64::from(p[0]) + x) as f32,
                (f64::from(p[1]) + y) as f32,
                (f64::from(p[2]) + z) as f32,
            ]
        })
        .collect();
    if xyz.is_empty() {
        return Err(Error::invalid(
            "single_view",
            format!("the survey scanner at ({x:.2}, {y:.2}, {z:.2}) m recorded no return"),
        ));
    }
    Ok(SurveyScan {
        cloud: PointCloud::from_xyz(xyz),
        scanner_m: [x, y, z],
        height_m,
        points_before: cloud.len(),
    })
}

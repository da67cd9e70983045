//! A simulated robot for the demo: walks through a generated environment's
//! free space and produces a noised lidar scan at each step.
//!
//! The robot keeps its sensor level (roll = pitch = 0), so its sensor frame is
//! the gravity-aligned frame `G` and its scans can be published as they are,
//! with `map_from_sensor` as the pose (map = the environment's frame).

use crate::dataset::{DatasetParams, Prepared, Split};
use crate::env::{ProceduralParams, procedural};
use crate::lidar::{self, LidarModel};
use crate::noise::{self, NoiseConfig};
use crate::rng::Rng;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::error::{Error, Result};
use unrealnet_core::feature_map::Feature;
use unrealnet_core::frames;

/// A robot walking through free space.
pub struct Walker {
    env: Prepared,
    model: LidarModel,
    noise: NoiseConfig,
    rng: Rng,
    xy_m: [f64; 2],
    heading_rad: f64,
    /// Distance per step, m.
    pub step_m: f64,
    /// Sensor height above the terrain, m.
    pub sensor_height_m: f64,
}

/// The lidar of [`Walker::new`]: `os1-64` at 512 columns keeps a scan near
/// 20 ms.
pub const DEFAULT_LIDAR: (&str, usize) = ("os1-64", 512);

/// The sensor's height above the terrain a walker starts with, m.
pub const DEFAULT_SENSOR_HEIGHT_M: f64 = 0.6;

impl Walker {
    /// A walker in procedural environment `seed`, starting at a random free
    /// cell, with the [`DEFAULT_LIDAR`].
    pub fn new(seed: u64) -> Result<Self> {
        Self::with_lidar(seed, DEFAULT_LIDAR.0, DEFAULT_LIDAR.1)
    }

    /// A walker as [`Walker::new`] with the lidar `sensor` (a
    /// [`LidarModel::by_name`] name) at `columns` columns per revolution.
    pub fn with_lidar(seed: u64, sensor: &str, columns: usize) -> Result<Self> {
        let model = LidarModel::by_name(sensor, columns)?;
        let env_cloud = procedural(seed, &ProceduralParams::default())?.cloud;
        let params = DatasetParams::default();
        let env = Prepared::new(&env_cloud, &params)?;
        let cells = env.pose_cells(Split::All, &params);
        if cells.is_empty() {
            return Err(Error::invalid(
                "environment",
                "has no free space for the robot",
            ));
        }
        let mut rng = Rng::new(seed ^ 0x5eed);
        let g = env.truth.grid();
        let start = cells[rng.below(cells.len() as u64) as usize];
        let xy_m = g.cell_centre(start / g.cells_per_side(), start % g.cells_per_side());
        Ok(Walker {
            env,
            model,
            noise: NoiseConfig::default(),
            heading_rad: rng.range(-std::f64::consts::PI, std::f64::consts::PI),
            rng,
            xy_m,
            step_m: 0.1,
            sensor_height_m: DEFAULT_SENSOR_HEIGHT_M,
        })
    }

    fn free_at(&self, xy: [f64; 2]) -> bool {
        let g = &self.env.truth.grid();
        g.cell_of(xy[0], xy[1])
            .is_some_and(|(r, c)| self.env.free[g.index(r, c)])
    }

    fn terrain_at(&self, xy: [f64; 2]) -> f64 {
        let g = &self.env.truth.grid();
        g.cell_of(xy[0], xy[1]).map_or(0.0, |(r, c)| {
            f64::from(self.env.truth.layer(Feature::Terrain)[g.index(r, c)])
        })
    }

    /// Moves one step (turning away from obstacles) and returns the sensor's
    /// pose and a noised scan in the sensor frame (m).
    pub fn step(&mut self) -> (Isometry3<f64>, Vec<[f32; 3]>) {
        for attempt in 0..12 {
            if attempt > 0 || self.rng.uniform() < 0.05 {
                self.heading_rad +=
                    self.rng.range(0.5, 2.5) * if self.rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            }
            let next = [
                self.xy_m[0] + self.step_m * self.heading_rad.cos(),
                self.xy_m[1] + self.step_m * self.heading_rad.sin(),
            ];
            if self.free_at(next) {
                self.xy_m = next;
                break;
            }
        }
        let z = self.terrain_at(self.xy_m) + self.sensor_height_m;
        let pose = Isometry3::from_parts(
            Translation3::new(self.xy_m[0], self.xy_m[1], z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.heading_rad),
        );
        let crop_m = 0.5 * 7.0 * std::f64::consts::SQRT_2 + 0.5;
        let mut scan = lidar::simulate(
            &self.model,
            &self.env.index,
            &pose,
            crop_m,
            self.env.point_spacing_m,
        );
        let level = frames::level_from_sensor(&pose);
        noise::apply(&self.noise, &self.model, &mut scan, &level, &mut self.rng);
        let points = scan.to_gravity_aligned(&pose).into_xyz();
        (pose, points)
    }
}

//! A robot's fused map as ROS 2 messages (`[ros2]`): a
//! `nav_msgs/msg/OccupancyGrid` of its cost for `ros2.profile` and
//! `ros2.risk_tolerance`, and a `grid_map_msgs/msg/GridMap` of every
//! feature's mean and stddev and the traversability probability. The bytes
//! are CDR (encoders in [`crate::ros::encode`]); the Zenoh front-end puts
//! them on the wire (`api::zenoh_ros_out`).
//!
//! Both are in `ros2.frame_id` (the frame of the robot's poses: the fused
//! map is world-aligned) and stamped with the latest fused scan.
//!
//! Both go through the query model ([`crate::query`]) with
//! `ros2.unknown` and `ros2.unknown_horizon_s`: cells without points within
//! the horizon are -1 in the OccupancyGrid and NaN in the `traversability`
//! layer under the default `unknown` policy (100 / 0 under `lethal`, costed
//! under `inferred`, 0 / 1 under `free`), so -1 means what ROS says it
//! means. The feature layers of the GridMap are the fused values as they
//! are, measured or inferred.

use super::Service;
use super::query::{self, Cells, Encoding, Limits, QueryParams, Source, TravQuery};
use crate::core::feature_map::Feature;
use crate::core::traversability::Method;
use crate::error::{Error, Result};
use crate::ros::encode::{self, GridMapMsg, OccupancyGridMsg};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

/// Layer names of the published GridMap, in order: the seven feature means,
/// their stddevs, `traversability`, then the evidence layers `seen_count`
/// (scans with points in the cell) and `seen_age_s` (seconds since the cell
/// last had points, before the map's stamp; NaN: never).
pub const GRID_MAP_LAYERS: [&str; 17] = [
    "terrain",
    "elevation",
    "step",
    "local_slope",
    "local_rough",
    "slope",
    "rough",
    "terrain_stddev",
    "elevation_stddev",
    "step_stddev",
    "local_slope_stddev",
    "local_rough_stddev",
    "slope_stddev",
    "rough_stddev",
    "traversability",
    "seen_count",
    "seen_age_s",
];

/// GridMap `basic_layers`: a cell is valid where its elevation is.
pub const GRID_MAP_BASIC_LAYERS: [&str; 1] = ["elevation"];

/// One robot's maps, encoded.
#[derive(Debug, Clone)]
pub struct RosMaps {
    /// Stamp of the latest fused scan, ns (both headers).
    pub stamp_ns: u64,
    /// The fused map's sequence number.
    pub sequence: u64,
    /// `nav_msgs/msg/OccupancyGrid`, CDR.
    pub occupancy_grid: Vec<u8>,
    /// `grid_map_msgs/msg/GridMap`, CDR.
    pub grid_map: Vec<u8>,
}

impl Service {
    /// `robot_id`'s fused map as ROS 2 messages (see the module docs).
    pub fn ros_maps(&self, robot_id: &str) -> Result<RosMaps> {
        let cfg = &self.config.ros2;
        let q = TravQuery::new(
            Source::Fused(robot_id.to_string()),
            QueryParams {
                limits: Some(Limits::Profile(cfg.profile.clone())),
                method: Some(Method::Probabilistic),
                risk_tolerance: Some(cfg.risk_tolerance),
                encoding: Some(Encoding::Occupancy),
                ros_layout: Some(true),
                unknown: Some(cfg.unknown),
                unknown_horizon_s: Some(cfg.unknown_horizon_s),
            },
        )?;
        let (snap, in_view) = if q.unknown().needs_view() {
            let (snap, view) = self.read_with_view(
                robot_id,
                || self.fused_map(robot_id),
                |s| (s.map.grid(), Isometry3::identity(), s.sequence),
            )?;
            (snap, Some(view))
        } else {
            (self.fused_map(robot_id)?, None)
        };
        let map = &snap.map;
        let grid = map.grid();
        let measured = snap.measured_within(q.unknown_horizon_s());
        let traversable = query::probability(
            map,
            &measured,
            in_view.as_deref(),
            &q,
            self.trav_calibration.as_ref(),
        )?;
        let Cells::Occupancy(occupancy) = query::encode(&grid, traversable.clone(), &measured, &q)?
        else {
            return Err(Error::internal("ros_maps", "occupancy cells expected"));
        };
        let [ox, oy] = grid.ros_origin_xy_m();
        let origin =
            Isometry3::from_parts(Translation3::new(ox, oy, 0.0), UnitQuaternion::identity());
        let [cx, cy] = grid.centre_xy_m();
        let side = u32::try_from(grid.cells_per_side())
            .map_err(|_| Error::internal("ros_maps", "grid side does not fit u32"))?;
        let occupancy_grid = encode::encode_occupancy_grid(&OccupancyGridMsg {
            stamp_ns: snap.stamp_ns,
            frame_id: &cfg.frame_id,
            resolution_m: grid.cell_size_m() as f32,
            width: side,
            height: side,
            origin,
            data: &occupancy,
        })?;

        // grid_map's index (0, 0) is the max-x, max-y corner with rows
        // towards -x and columns towards -y: the service's own row-major
        // layout, so each layer goes out transposed (column-major).
        let unknown = vec![f32::NAN; grid.cell_count()];
        let mut row_major: Vec<&[f32]> = Vec::with_capacity(GRID_MAP_LAYERS.len());
        row_major.extend(Feature::ALL.iter().map(|&f| map.layer(f)));
        row_major.extend(
            Feature::ALL
                .iter()
                .map(|&f| map.stddev_layer(f).unwrap_or(&unknown)),
        );
        row_major.push(&traversable);
        let seen_count: Vec<f32> = snap.seen_count.iter().map(|&c| c as f32).collect();
        let seen_age_s: Vec<f32> = snap
            .seen_age_s()
            .into_iter()
            .map(|a| if a.is_finite() { a } else { f32::NAN })
            .collect();
        row_major.push(&seen_count);
        row_major.push(&seen_age_s);
        let columns: Vec<Vec<f32>> = row_major
            .iter()
            .map(|l| encode::column_major(l, side, side))
            .collect();
        let layers: Vec<(&str, &[f32])> = GRID_MAP_LAYERS
            .iter()
            .zip(&columns)
            .map(|(name, data)| (*name, data.as_slice()))
            .collect();
        let grid_map = encode::encode_grid_map(&GridMapMsg {
            stamp_ns: snap.stamp_ns,
            frame_id: &cfg.frame_id,
            resolution_m: grid.cell_size_m(),
            length_x_m: grid.extent_m(),
            length_y_m: grid.extent_m(),
            pose: Isometry3::from_parts(Translation3::new(cx, cy, 0.0), UnitQuaternion::identity()),
            layers: &layers,
            rows: side,
            cols: side,
            basic_layers: &GRID_MAP_BASIC_LAYERS,
            outer_start_index: 0,
            inner_start_index: 0,
        })?;
        Ok(RosMaps {
            stamp_ns: snap.stamp_ns,
            sequence: snap.sequence,
            occupancy_grid,
            grid_map,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_names_follow_the_features() {
        for (k, f) in Feature::ALL.iter().enumerate() {
            assert_eq!(GRID_MAP_LAYERS[k], f.name());
            assert_eq!(GRID_MAP_LAYERS[k + 7], format!("{}_stddev", f.name()));
        }
        assert_eq!(
            GRID_MAP_LAYERS[14..],
            ["traversability", "seen_count", "seen_age_s"]
        );
    }
}

//! `[limits]`: the bounds every request and message is held to.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Input limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Largest cloud, points.
    pub max_points: usize,
    /// Most robots tracked at once.
    pub max_robots: usize,
    /// Most cells (`cells_per_side`²) of a map sent inline with a
    /// traversability query; checked before anything is allocated.
    pub max_inline_map_cells: usize,
    /// Largest inscribed (inflation) radius of a cost-map query, in cells of
    /// the queried map's grid (the inflation costs cells x radius).
    pub max_inscribed_radius_cells: usize,
    /// A robot that sent no scan or pose for this long (s) loses its slot
    /// (map, worker, metric series) when a new robot needs one and
    /// `max_robots` are tracked.
    pub robot_idle_expiry_s: f64,
    /// The same for a robot none of whose scans was ever fused (only
    /// refusals or poses: a flood of junk ids), s; the shorter of the two
    /// applies.
    pub unfused_robot_expiry_s: f64,
    /// Scans per second accepted from one robot (bursts of as many); more
    /// are refused with 429 / RESOURCE_EXHAUSTED and counted
    /// (`unrealnet_scans_rate_limited_total`).
    pub max_scans_per_s: f64,
    /// Half-width of the world box on x and y, m: a pose outside it is refused.
    pub world_box_m: f64,
    /// Half-height of the world box on z, m.
    pub world_box_z_m: f64,
    /// The largest gap in a sender's numbering (sequence numbers, or whole
    /// periods between ROS 2 stamps) counted as scans lost in transport; a
    /// longer jump is the sender restarting its numbering (or a forged
    /// number), counted in `unrealnet_sequence_restarts_total` and never as
    /// loss. 1 to 1,000,000 scans.
    pub max_sequence_gap: u64,
    /// At most this many robots tracked at once that one sender brought
    /// (a token's entry, a peer address without auth, or all anonymous Zenoh
    /// peers together; see [`crate::sender::Sender`]), so that one caller
    /// cannot take every slot of `max_robots` with made-up ids.
    /// Authenticated Zenoh peers are held to their robots by access control
    /// instead. At least 1; above `max_robots` it is `max_robots`.
    pub max_robots_per_source: usize,
    /// Most poses of one path query (`CheckPath`), checked before the
    /// footprints are laid down. 1 to 1,000,000.
    pub max_path_poses: usize,
    /// Most footprint cells of one path query, summed over its poses (an
    /// upper bound from the footprint's extent and the map's cell size,
    /// checked before any work). At least 1.
    pub max_path_cells: usize,
    /// Most cells an answer lists as the reason a path is unsafe.
    pub max_path_unsafe_cells: usize,
    /// Most cells of a region query's answer (`GetRegion`, a cost map of a
    /// region). At least 1.
    pub max_region_cells: usize,
    /// Most world cells (of the fused map's cell size) a region query looks
    /// at: the answer's cells times the square of its coarsening. At least 1.
    pub max_region_world_cells: usize,
}

/// Largest accepted `limits.max_path_poses`.
pub const MAX_PATH_POSES: usize = 1_000_000;

/// Largest accepted `limits.max_sequence_gap`, scans.
pub const MAX_SEQUENCE_GAP: u64 = 1_000_000;

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            max_points: 1 << 20,
            max_robots: 64,
            max_inline_map_cells: 250_000,
            max_inscribed_radius_cells: 40,
            robot_idle_expiry_s: 600.0,
            unfused_robot_expiry_s: 30.0,
            max_scans_per_s: 50.0,
            world_box_m: 100_000.0,
            world_box_z_m: 10_000.0,
            max_sequence_gap: 1_000,
            max_robots_per_source: 32,
            max_path_poses: 10_000,
            max_path_cells: 4_000_000,
            max_path_unsafe_cells: 1_000,
            max_region_cells: 1_000_000,
            max_region_world_cells: 4_000_000,
        }
    }
}

impl LimitsConfig {
    /// Checks the limits (part of [`Config::validate`]).
    pub fn validate(&self) -> Result<()> {
        for (field, v, unit) in [
            (
                "limits.max_scans_per_s",
                self.max_scans_per_s,
                "scans per second",
            ),
            (
                "limits.unfused_robot_expiry_s",
                self.unfused_robot_expiry_s,
                "seconds",
            ),
            (
                "limits.robot_idle_expiry_s",
                self.robot_idle_expiry_s,
                "seconds",
            ),
            ("limits.world_box_m", self.world_box_m, "metres"),
            ("limits.world_box_z_m", self.world_box_z_m, "metres"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    field,
                    format!("must be a finite number of {unit} > 0, got {v}"),
                ));
            }
        }
        if !(1..=MAX_PATH_POSES).contains(&self.max_path_poses) {
            return Err(Error::invalid(
                "limits.max_path_poses",
                format!("must be 1 to {MAX_PATH_POSES}, got {}", self.max_path_poses),
            ));
        }
        if self.max_region_cells == 0 || self.max_region_world_cells == 0 {
            return Err(Error::invalid(
                "limits.max_region_cells",
                "max_region_cells and max_region_world_cells must be at least 1",
            ));
        }
        if self.max_path_cells == 0 {
            return Err(Error::invalid(
                "limits.max_path_cells",
                "must be at least 1",
            ));
        }
        if self.max_robots_per_source == 0 {
            return Err(Error::invalid(
                "limits.max_robots_per_source",
                "must be at least 1",
            ));
        }
        if self.max_points == 0 || self.max_robots == 0 {
            return Err(Error::invalid(
                "limits",
                "max_points and max_robots must be at least 1",
            ));
        }
        if self.max_inline_map_cells == 0 {
            return Err(Error::invalid(
                "limits.max_inline_map_cells",
                "must be at least 1",
            ));
        }
        if self.max_inscribed_radius_cells == 0 {
            return Err(Error::invalid(
                "limits.max_inscribed_radius_cells",
                "must be at least 1",
            ));
        }
        if !(1..=MAX_SEQUENCE_GAP).contains(&self.max_sequence_gap) {
            return Err(Error::invalid(
                "limits.max_sequence_gap",
                format!(
                    "must be 1 to {MAX_SEQUENCE_GAP} scans, got {}",
                    self.max_sequence_gap
                ),
            ));
        }
        Ok(())
    }
}

//! Traversability queries: where the features come from, the caller's
//! limits, the method, the risk and the encoding of the answer.

use crate::core::feature_map::FeatureMap;
use crate::core::grid::GridSpec;
use crate::core::profile::RobotProfile;
use crate::core::traversability::{self, Method};
use crate::error::{Error, Result};
use nalgebra::Isometry3;
use std::collections::BTreeMap;

/// Risk tolerance used when the caller gives none.
pub const DEFAULT_RISK_TOLERANCE: f64 = 0.1;

/// Where the feature map comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A map sent with the request.
    Inline(Box<FeatureMap>),
    /// A robot's fused map.
    Fused(String),
    /// A robot's latest single-scan prediction.
    Latest(String),
}

impl Source {
    /// `inline`, `fused` or `latest`.
    pub fn kind(&self) -> &'static str {
        match self {
            Source::Inline(_) => "inline",
            Source::Fused(_) => "fused",
            Source::Latest(_) => "latest",
        }
    }
}

/// The caller's robot limits.
#[derive(Debug, Clone)]
pub enum Limits {
    /// A preset by name.
    Profile(String),
    /// Critical values (and weights) by feature name.
    Custom {
        /// feature name -> critical value (feature unit, > 0).
        critical: BTreeMap<String, f64>,
        /// feature name -> weight (deterministic method); empty = equal.
        weights: BTreeMap<String, f64>,
        /// Inflation radius for Nav2 costs, m.
        inscribed_radius_m: Option<f64>,
    },
}

impl Limits {
    /// The profile these limits describe.
    pub fn profile(&self) -> Result<RobotProfile> {
        match self {
            Limits::Profile(name) => RobotProfile::preset(name),
            Limits::Custom {
                critical,
                weights,
                inscribed_radius_m,
            } => RobotProfile::new("custom", critical, weights, *inscribed_radius_m),
        }
    }
}

/// How the answer is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// Probability of being traversable, 0..1 (NaN unknown).
    Probability,
    /// Nav2 costs 0..255.
    Nav2,
    /// OccupancyGrid values -1..100.
    Occupancy,
}

impl std::str::FromStr for Encoding {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "probability" => Ok(Encoding::Probability),
            "nav2" => Ok(Encoding::Nav2),
            "occupancy" => Ok(Encoding::Occupancy),
            _ => Err(Error::invalid(
                "encoding",
                format!("`{s}` must be probability, nav2 or occupancy"),
            )),
        }
    }
}

/// A traversability query.
#[derive(Debug, Clone)]
pub struct TravQuery {
    /// The features.
    pub source: Source,
    /// The robot's limits.
    pub limits: Limits,
    /// Probabilistic (paper) or deterministic (baseline).
    pub method: Method,
    /// Accepted probability of failure in (0, 1].
    pub risk_tolerance: f64,
    /// Output encoding.
    pub encoding: Encoding,
    /// Reorder cells into ROS OccupancyGrid order.
    pub ros_layout: bool,
}

/// The answer's cells.
#[derive(Debug, Clone, PartialEq)]
pub enum Cells {
    /// Probabilities.
    Probability(Vec<f32>),
    /// Nav2 costs.
    Nav2(Vec<u8>),
    /// OccupancyGrid values.
    Occupancy(Vec<i8>),
}

/// The answer to a [`TravQuery`], echoing what was used.
#[derive(Debug, Clone)]
pub struct TravResult {
    /// The grid of the cells.
    pub grid: GridSpec,
    /// The cells.
    pub cells: Cells,
    /// The profile actually used (preset values or the caller's).
    pub profile: RobotProfile,
    /// The method used.
    pub method: Method,
    /// The risk tolerance used.
    pub risk_tolerance: f64,
    /// Whether cells are in ROS order.
    pub ros_layout: bool,
    /// `inline`, `fused` or `latest`.
    pub source: &'static str,
    /// The robot, for robot sources.
    pub robot_id: String,
    /// Stamp of the latest cloud in the map (0 for inline maps).
    pub stamp_ns: u64,
    /// The map's update sequence number (0 for inline maps).
    pub sequence: u64,
    /// Age of the map when answered, ms (0 for inline maps).
    pub age_ms: f64,
    /// Pose of the grid (fused: map frame; latest: map_from_G).
    pub map_from_grid: Isometry3<f64>,
    /// Time spent, ms.
    pub traversability_ms: f64,
}

/// Computes the cells for `map` (the pure part of a query).
pub fn evaluate(
    map: &FeatureMap,
    profile: &RobotProfile,
    method: Method,
    risk_tolerance: f64,
    encoding: Encoding,
    ros_layout: bool,
) -> Result<Cells> {
    traversability::validate_risk(risk_tolerance)?;
    let p = traversability::traversability(map, profile, method)?;
    let cells = match encoding {
        Encoding::Probability => Cells::Probability(p),
        Encoding::Nav2 | Encoding::Occupancy => {
            let nav2 = traversability::nav2_costs(
                &map.grid,
                &p,
                risk_tolerance,
                profile.inscribed_radius_m,
            )?;
            if encoding == Encoding::Nav2 {
                Cells::Nav2(nav2)
            } else {
                Cells::Occupancy(traversability::occupancy_values(&nav2))
            }
        }
    };
    Ok(if ros_layout {
        match cells {
            Cells::Probability(v) => Cells::Probability(map.grid.to_ros_layout(&v)),
            Cells::Nav2(v) => Cells::Nav2(map.grid.to_ros_layout(&v)),
            Cells::Occupancy(v) => Cells::Occupancy(map.grid.to_ros_layout(&v)),
        }
    } else {
        cells
    })
}

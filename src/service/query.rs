//! Traversability queries: where the features come from, the caller's
//! limits, the method, the risk and the encoding of the answer.
//!
//! This module owns the request model of every front-end. A front-end only
//! translates its fields into [`QueryParams`] (`None` where the caller gave
//! nothing); [`TravQuery::new`] applies the one set of defaults and every
//! check, so the same question gets the same answer through gRPC, HTTP and
//! Zenoh:
//!
//! | question | default |
//! |---|---|
//! | limits (profile or critical values) | none: required, refused with a message naming the presets |
//! | method | probabilistic ([`DEFAULT_METHOD`]) |
//! | risk tolerance | 0.1 ([`DEFAULT_RISK_TOLERANCE`]; in (0, 1]) |
//! | encoding | probability ([`DEFAULT_ENCODING`], the proto's zero value) |
//! | ROS cell order | off |
//! | source (HTTP, where the path names only the robot) | the fused map |

use crate::core::deadline::Deadline;
use crate::core::feature_map::FeatureMap;
use crate::core::grid::GridSpec;
use crate::core::profile::RobotProfile;
use crate::core::traversability::{self, Method};
use crate::error::{Error, Result};
use nalgebra::Isometry3;
use std::collections::BTreeMap;

/// Risk tolerance used when the caller gives none.
pub const DEFAULT_RISK_TOLERANCE: f64 = 0.1;

/// Method used when the caller gives none.
pub const DEFAULT_METHOD: Method = Method::Probabilistic;

/// Encoding used when the caller gives none (the proto's zero value, so a
/// gRPC or Zenoh request that leaves the field out means the same).
pub const DEFAULT_ENCODING: Encoding = Encoding::Probability;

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

/// A cost-map question as a front-end received it: `None` wherever the
/// caller gave nothing. [`TravQuery::new`] turns it into a query.
#[derive(Debug, Clone, Default)]
pub struct QueryParams {
    /// The robot's limits (required).
    pub limits: Option<Limits>,
    /// Probabilistic (paper) or deterministic (baseline).
    pub method: Option<Method>,
    /// Accepted probability of failure in (0, 1].
    pub risk_tolerance: Option<f64>,
    /// Output encoding.
    pub encoding: Option<Encoding>,
    /// Reorder cells into ROS OccupancyGrid order.
    pub ros_layout: Option<bool>,
}

/// A validated traversability query: the limits resolved into a profile,
/// the risk checked, every default applied (see the module docs). Built
/// only by [`TravQuery::new`].
#[derive(Debug, Clone)]
pub struct TravQuery {
    source: Source,
    profile: RobotProfile,
    method: Method,
    risk_tolerance: f64,
    encoding: Encoding,
    ros_layout: bool,
    deadline: Deadline,
}

impl TravQuery {
    /// Applies the defaults to `params` and checks them: the limits must be
    /// given and name a preset or valid critical values, the risk must lie
    /// in (0, 1], an inline map must be a valid map.
    pub fn new(source: Source, params: QueryParams) -> Result<Self> {
        let limits = params.limits.ok_or_else(|| {
            Error::invalid(
                "limits",
                format!(
                    "is missing: give a profile name ({}) or custom critical values",
                    crate::core::profile::PRESETS.join(", ")
                ),
            )
        })?;
        let profile = limits.profile()?;
        let risk_tolerance = params.risk_tolerance.unwrap_or(DEFAULT_RISK_TOLERANCE);
        traversability::validate_risk(risk_tolerance)?;
        if let Source::Inline(map) = &source {
            map.validate()?;
            map.validate_values()?;
        }
        Ok(Self {
            source,
            profile,
            method: params.method.unwrap_or(DEFAULT_METHOD),
            risk_tolerance,
            encoding: params.encoding.unwrap_or(DEFAULT_ENCODING),
            ros_layout: params.ros_layout.unwrap_or(false),
            deadline: Deadline::NONE,
        })
    }

    /// The same query, stopped with DEADLINE_EXCEEDED once `deadline`
    /// passes.
    pub fn with_deadline(mut self, deadline: Deadline) -> Self {
        self.deadline = deadline;
        self
    }

    /// When the query's work stops.
    pub fn deadline(&self) -> &Deadline {
        &self.deadline
    }

    /// Where the features come from.
    pub fn source(&self) -> &Source {
        &self.source
    }

    /// The profile the limits describe.
    pub fn profile(&self) -> &RobotProfile {
        &self.profile
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The risk tolerance, in (0, 1].
    pub fn risk_tolerance(&self) -> f64 {
        self.risk_tolerance
    }

    /// The encoding of the answer.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Whether cells are returned in ROS order.
    pub fn ros_layout(&self) -> bool {
        self.ros_layout
    }

    /// The same question about another source (a subscription asks it of
    /// each new map).
    pub fn with_source(&self, source: Source) -> Self {
        Self {
            source,
            ..self.clone()
        }
    }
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

/// Computes the cells of query `q` for `map` (the pure part of a query).
pub fn evaluate(map: &FeatureMap, q: &TravQuery) -> Result<Cells> {
    let TravQuery {
        ref profile,
        method,
        risk_tolerance,
        encoding,
        ros_layout,
        ref deadline,
        ..
    } = *q;
    deadline.check("the traversability query")?;
    let p = traversability::traversability(map, profile, method)?;
    deadline.check("the traversability")?;
    let cells = match encoding {
        Encoding::Probability => Cells::Probability(p),
        Encoding::Nav2 | Encoding::Occupancy => {
            let nav2 = traversability::nav2_costs_until(
                &map.grid,
                &p,
                risk_tolerance,
                profile.inscribed_radius_m(),
                deadline,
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

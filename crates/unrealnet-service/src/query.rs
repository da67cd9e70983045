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
//! | unknown-cell policy | `unknown` ([`DEFAULT_UNKNOWN_POLICY`], the proto's zero value): cells without points within the horizon are NaN / Nav2 255 / OccupancyGrid -1 |
//! | unknown horizon | 10 s ([`DEFAULT_UNKNOWN_HORIZON_S`]; in (0, 3600] s) |
//!
//! ## Measured and unknown cells
//!
//! The network fills its whole window: a KITTI frame has points in 764 of
//! its 19,600 cells, and the other cells hold the network's inferred
//! values. A cell is **measured** when points fell in it: for a fused map
//! (`fused`), a scan with points in the cell at most `unknown_horizon_s`
//! before the map's latest scan (on the robot's clock, from the evidence
//! layer `last_seen_ns`); for a single-scan prediction (`latest`), the
//! scan had points in it (the horizon does not apply: the scan is the map's
//! only evidence); for an inline map, its `observed` bytes, and where the
//! caller sent none, every cell with a value (see [`measured_of_inline`]).
//! Measured cells are always costed from their values; the others by the
//! [`UnknownPolicy`]:
//!
//! | policy | probability | Nav2 | OccupancyGrid |
//! |---|---|---|---|
//! | `unknown` (default) | NaN | 255 | -1 |
//! | `lethal` | 0 | 254 (inflated like any lethal cell) | 100 |
//! | `inferred` | from the inferred values (NaN where there are none) | costed | costed |
//! | `in_view` | from the inferred values where the floor is in view of the robot's latest scan, else NaN | costed / 255 | costed / -1 |
//! | `free` | 1 | 0 | 0 |
//!
//! `in_view` is `inferred` for the cells whose floor the robot's latest scan
//! could see (on the scan's grid, at or above its lidar's lowest beam; the
//! robot's `sensor_view` config, `crate::core::sensor_view`) and `unknown`
//! for the rest: the blind disc under the sensor, where the network can
//! only give its prior (on the real room of docs/results.md its cells
//! declared traversable fail 2-3 times the asked risk, in view within it),
//! and cells off the scan's grid. It is refused for a robot without a
//! `sensor_view` and for inline maps (no scan).
//!
//! Why `unknown` by default: Nav2 and OccupancyGrid consumers already give
//! 255 and -1 a documented meaning (`track_unknown_space`,
//! `allow_unknown`), so a planner decides what an unseen cell is worth, and
//! a guess must never reach a planner as "free" unless it asked for that;
//! the inferred values stay one parameter away (`unknown=inferred`). Why
//! 10 s: a robot walking at 1 m/s keeps a cell of its 10 m window in view
//! for several seconds, and what was seen longer ago than that (people,
//! doors, carts) may have moved.

use crate::core::deadline::Deadline;
use crate::core::feature_map::FeatureMap;
use crate::core::grid::GridSpec;
use crate::core::profile::RobotProfile;
use crate::core::trav_calibration::TravCalibration;
use crate::core::traversability::{self, Method, Risk};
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

/// Unknown-cell policy used when the caller gives none (the proto's zero
/// value means the same); see the module docs for why.
pub const DEFAULT_UNKNOWN_POLICY: UnknownPolicy = UnknownPolicy::Unknown;

/// How long a cell stays measured after its latest scan with points, s,
/// when the caller gives no horizon.
pub const DEFAULT_UNKNOWN_HORIZON_S: f64 = 10.0;

/// Longest accepted unknown horizon, s (an hour: older evidence says
/// nothing about a world with people in it).
pub const MAX_UNKNOWN_HORIZON_S: f64 = 3600.0;

/// What a cost map says about a cell that is not measured (no points in it
/// within the horizon; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownPolicy {
    /// Unknown: probability NaN, Nav2 255, OccupancyGrid -1.
    Unknown,
    /// Lethal: probability 0, Nav2 254 (inflated), OccupancyGrid 100.
    Lethal,
    /// Costed from the network's inferred values (NaN where it has none).
    Inferred,
    /// Free: probability 1, Nav2 0, OccupancyGrid 0 (exploration planners
    /// that want the optimistic map).
    Free,
    /// Costed from the inferred values where the floor is in view of the
    /// robot's latest scan, unknown elsewhere (see the module docs).
    InView,
}

impl UnknownPolicy {
    /// Every policy, in the proto's order.
    pub const ALL: [UnknownPolicy; 5] = [
        UnknownPolicy::Unknown,
        UnknownPolicy::Lethal,
        UnknownPolicy::Inferred,
        UnknownPolicy::Free,
        UnknownPolicy::InView,
    ];

    /// `unknown`, `lethal`, `inferred`, `free` or `in_view`.
    pub fn name(self) -> &'static str {
        match self {
            UnknownPolicy::Unknown => "unknown",
            UnknownPolicy::Lethal => "lethal",
            UnknownPolicy::Inferred => "inferred",
            UnknownPolicy::Free => "free",
            UnknownPolicy::InView => "in_view",
        }
    }

    /// The probability an unmeasured cell gets (`None`: its own value; for
    /// `in_view`, its own value in view and NaN elsewhere, per cell).
    fn probability(self) -> Option<f32> {
        match self {
            UnknownPolicy::Unknown => Some(f32::NAN),
            UnknownPolicy::Lethal => Some(0.0),
            UnknownPolicy::Inferred | UnknownPolicy::InView => None,
            UnknownPolicy::Free => Some(1.0),
        }
    }

    /// Whether answering needs the robot's view ([`floor_in_view`]
    /// of its latest scan).
    ///
    /// [`floor_in_view`]: crate::core::sensor_view::floor_in_view
    pub fn needs_view(self) -> bool {
        self == UnknownPolicy::InView
    }
}

impl std::fmt::Display for UnknownPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for UnknownPolicy {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        UnknownPolicy::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                Error::invalid(
                    "unknown",
                    format!("`{s}` must be unknown, lethal, inferred, free or in_view"),
                )
            })
    }
}

/// Refuses an unknown horizon (s) that is not finite or outside
/// (0, [`MAX_UNKNOWN_HORIZON_S`]]; `field` names it in the error.
pub fn validate_unknown_horizon(field: &str, horizon_s: f64) -> Result<()> {
    if horizon_s.is_finite() && horizon_s > 0.0 && horizon_s <= MAX_UNKNOWN_HORIZON_S {
        return Ok(());
    }
    Err(Error::invalid(
        field,
        format!("must be a number of seconds in (0, {MAX_UNKNOWN_HORIZON_S}], got {horizon_s}"),
    ))
}

/// The measured cells of an inline map: its `observed` layer. A map sent
/// without `observed` bytes carries no evidence of its own; the front-ends
/// then mark every cell with a value as observed (`api::convert`), so those
/// cells count as measured. The caller built that map and vouches for its
/// values (a map from another mapper holds what that mapper measured); a
/// map from `PredictFeatures` carries its bytes, so its inferred cells stay
/// told apart. Refusing such maps under the default policy would break
/// every hand-made map for no safety gain: the service cannot know more
/// than the caller told it.
pub fn measured_of_inline(map: &FeatureMap) -> &[bool] {
    map.observed()
}

/// Where the feature map comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A map sent with the request.
    Inline(Box<FeatureMap>),
    /// A robot's fused map.
    Fused(String),
    /// A robot's latest single-scan prediction.
    Latest(String),
    /// A world box of a robot's fused map and its tiles
    /// ([`crate::region`]), at the map's cell size or coarser.
    Region(String, crate::core::fusion::region::RegionSpec),
}

impl Source {
    /// `inline`, `fused` or `latest`.
    pub fn kind(&self) -> &'static str {
        match self {
            Source::Inline(_) => "inline",
            Source::Fused(_) => "fused",
            Source::Latest(_) => "latest",
            Source::Region(..) => "region",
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
    /// What cells without points within the horizon are.
    pub unknown: Option<UnknownPolicy>,
    /// How long a cell stays measured after its latest scan with points, s
    /// (robot's clock, before the map's latest scan), in (0, 3600].
    pub unknown_horizon_s: Option<f64>,
}

/// A validated traversability query: the limits resolved into a profile,
/// the risk checked, every default applied (see the module docs). Built
/// only by [`TravQuery::new`].
#[derive(Debug, Clone)]
pub struct TravQuery {
    source: Source,
    profile: RobotProfile,
    method: Method,
    risk: Risk,
    encoding: Encoding,
    ros_layout: bool,
    unknown: UnknownPolicy,
    unknown_horizon_s: f64,
    deadline: Deadline,
}

impl TravQuery {
    /// Applies the defaults to `params` and checks them: the limits must be
    /// given and name a preset or valid critical values, the risk must lie
    /// in (0, 1], the unknown horizon in (0, 3600] s, an inline map must be
    /// a valid map.
    pub fn new(source: Source, params: QueryParams) -> Result<Self> {
        Self::build(params, || Ok(source))
    }

    /// [`TravQuery::new`] whose source is made only once the parameters
    /// passed their checks: a front-end decoding an inline map (an
    /// allocation of up to `limits.max_inline_map_cells`) does it in
    /// `source`, after the cheap fields were refused or accepted, each
    /// checked once.
    pub fn build(params: QueryParams, source: impl FnOnce() -> Result<Source>) -> Result<Self> {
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
        let risk = Risk::new(params.risk_tolerance.unwrap_or(DEFAULT_RISK_TOLERANCE))?;
        let unknown_horizon_s = params
            .unknown_horizon_s
            .unwrap_or(DEFAULT_UNKNOWN_HORIZON_S);
        validate_unknown_horizon("unknown_horizon_s", unknown_horizon_s)?;
        let source = source()?;
        // an inline map's sizes hold by its type; its values are checked here
        if let Source::Inline(map) = &source {
            if params.unknown.is_some_and(UnknownPolicy::needs_view) {
                return Err(Error::invalid(
                    "unknown",
                    "`in_view` reads a robot's latest scan; an inline map has none: ask a robot's map",
                ));
            }
            map.validate_values()?;
        }
        Ok(Self {
            source,
            profile,
            method: params.method.unwrap_or(DEFAULT_METHOD),
            risk,
            encoding: params.encoding.unwrap_or(DEFAULT_ENCODING),
            ros_layout: params.ros_layout.unwrap_or(false),
            unknown: params.unknown.unwrap_or(DEFAULT_UNKNOWN_POLICY),
            unknown_horizon_s,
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
        self.risk.get()
    }

    /// The risk tolerance, checked.
    pub fn risk(&self) -> Risk {
        self.risk
    }

    /// The encoding of the answer.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Whether cells are returned in ROS order.
    pub fn ros_layout(&self) -> bool {
        self.ros_layout
    }

    /// What unmeasured cells are.
    pub fn unknown(&self) -> UnknownPolicy {
        self.unknown
    }

    /// How long a cell of a fused map stays measured after its latest scan
    /// with points, s.
    pub fn unknown_horizon_s(&self) -> f64 {
        self.unknown_horizon_s
    }

    /// Whether `other` asks the same of the same robot's fused map, so that
    /// one answer serves both: every parameter but the deadline equal
    /// (floats bit for bit). Only fused sources: an inline map is the
    /// caller's, and latest and region answers are not cached.
    pub fn same_fused_question(&self, other: &TravQuery) -> bool {
        matches!((&self.source, &other.source), (Source::Fused(a), Source::Fused(b)) if a == b)
            && self.profile == other.profile
            && self.method == other.method
            && self.risk == other.risk
            && self.encoding == other.encoding
            && self.ros_layout == other.ros_layout
            && self.unknown == other.unknown
            && self.unknown_horizon_s.to_bits() == other.unknown_horizon_s.to_bits()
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
    /// The unknown-cell policy used.
    pub unknown: UnknownPolicy,
    /// The unknown horizon used, s.
    pub unknown_horizon_s: f64,
    /// Cells of the answer that are unknown (NaN, Nav2 255, OccupancyGrid
    /// -1): unmeasured cells under `unknown`, and cells without a value.
    pub unknown_cells: usize,
    /// Cells that were not measured (the policy decided them).
    pub unmeasured_cells: usize,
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

/// The cells of a query and what the policy did.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The cells, encoded and laid out as asked.
    pub cells: Cells,
    /// Cells of the answer that are unknown (NaN, 255, -1).
    pub unknown_cells: usize,
    /// Cells that were not measured.
    pub unmeasured_cells: usize,
}

/// The traversability probability of each cell of `map` (grid order) for
/// query `q`, with the unknown-cell policy applied to the cells that are not
/// `measured` (grid order, one per cell). `in_view` (grid order) marks the
/// cells whose floor the robot's latest scan could see: required by the
/// `in_view` policy, ignored by the others. With `calibration` (the
/// model's, when `model.trav_calibration` is on) the probabilistic method's
/// values are computed with the calibration's feature dependence and go
/// through its map before the policy.
pub fn probability(
    map: &FeatureMap,
    measured: &[bool],
    in_view: Option<&[bool]>,
    q: &TravQuery,
    calibration: Option<&TravCalibration>,
) -> Result<Vec<f32>> {
    let n = map.grid().cell_count();
    if measured.len() != n {
        return Err(Error::internal(
            "the unknown-cell policy",
            format!("{} measured flags for {n} cells", measured.len()),
        ));
    }
    let in_view = match (q.unknown.needs_view(), in_view) {
        (false, _) => None,
        (true, Some(v)) if v.len() == n => Some(v),
        (true, v) => {
            return Err(Error::internal(
                "the in_view policy",
                format!("{:?} view flags for {n} cells", v.map(<[bool]>::len)),
            ));
        }
    };
    q.deadline.check("the traversability query")?;
    let calibration = calibration.filter(|_| q.method == Method::Probabilistic);
    let mut p = match calibration {
        Some(c) => traversability::probabilistic_with(map, &q.profile, c.dependence())?,
        None => traversability::traversability(map, &q.profile, q.method)?,
    };
    q.deadline.check("the traversability")?;
    if let Some(c) = calibration {
        c.apply_all(&mut p);
    }
    if let Some(v) = q.unknown.probability() {
        for (p, _) in p.iter_mut().zip(measured).filter(|(_, m)| !**m) {
            *p = v;
        }
    }
    if let Some(view) = in_view {
        for ((p, &m), &seen) in p.iter_mut().zip(measured).zip(view) {
            if !m && !seen {
                *p = f32::NAN;
            }
        }
    }
    Ok(p)
}

/// Encodes `p` (from [`probability`], grid order) as query `q` asks: Nav2
/// costs and OccupancyGrid values with the unmeasured cells of the
/// `lethal` policy lethal before the inflation (so they inflate as lethal,
/// whatever the risk tolerance), then the ROS order if asked.
pub fn encode(grid: &GridSpec, p: Vec<f32>, measured: &[bool], q: &TravQuery) -> Result<Cells> {
    let cells = match q.encoding {
        Encoding::Probability => Cells::Probability(p),
        Encoding::Nav2 | Encoding::Occupancy => {
            let mut nav2 = traversability::nav2_costs_until(grid, &p, q.risk, None, &q.deadline)?;
            if q.unknown == UnknownPolicy::Lethal {
                for (c, _) in nav2.iter_mut().zip(measured).filter(|(_, m)| !**m) {
                    *c = traversability::NAV2_LETHAL;
                }
            }
            if let Some(r) = q.profile.inscribed_radius_m() {
                q.deadline.check("the Nav2 costs")?;
                traversability::inflate_inscribed(grid, &mut nav2, r, &q.deadline)?;
            }
            if q.encoding == Encoding::Nav2 {
                Cells::Nav2(nav2)
            } else {
                Cells::Occupancy(traversability::occupancy_values(&nav2))
            }
        }
    };
    Ok(if q.ros_layout {
        match cells {
            Cells::Probability(v) => Cells::Probability(grid.to_ros_layout(&v)),
            Cells::Nav2(v) => Cells::Nav2(grid.to_ros_layout(&v)),
            Cells::Occupancy(v) => Cells::Occupancy(grid.to_ros_layout(&v)),
        }
    } else {
        cells
    })
}

impl Cells {
    /// Cells that are unknown: NaN, Nav2 255, OccupancyGrid -1.
    pub fn unknown_count(&self) -> usize {
        match self {
            Cells::Probability(v) => v.iter().filter(|p| p.is_nan()).count(),
            Cells::Nav2(v) => v
                .iter()
                .filter(|&&c| c == traversability::NAV2_UNKNOWN)
                .count(),
            Cells::Occupancy(v) => v.iter().filter(|&&o| o == -1).count(),
        }
    }
}

/// Computes the cells of query `q` for `map` (the pure part of a query):
/// `measured` holds, per cell in grid order, whether the cell is measured
/// (see the module docs for each source); the others follow the query's
/// unknown-cell policy.
pub fn evaluate(
    map: &FeatureMap,
    measured: &[bool],
    in_view: Option<&[bool]>,
    q: &TravQuery,
    calibration: Option<&TravCalibration>,
) -> Result<Evaluation> {
    let p = probability(map, measured, in_view, q, calibration)?;
    let cells = encode(&map.grid(), p, measured, q)?;
    Ok(Evaluation {
        unknown_cells: cells.unknown_count(),
        unmeasured_cells: measured.iter().filter(|m| !**m).count(),
        cells,
    })
}

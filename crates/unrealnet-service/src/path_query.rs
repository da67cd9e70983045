//! Path and footprint queries: "is this path safe for my robot at my
//! risk?" over a robot's fused or latest map, or an inline one, answered
//! without sending the planner the whole cost map.
//!
//! A [`PathQuery`] is a traversability query ([`TravQuery`]: source,
//! limits, method, risk, unknown-cell policy and horizon; its encoding and
//! layout are not used) plus the poses, the footprint and how the cells of
//! a footprint combine. The cells' probabilities are the cost maps' (the
//! same policy for unmeasured cells); the pure part is
//! [`crate::core::path`], whose docs give the frames, the treatment of
//! unknown cells and the two combinations ([`Combine`]).
//!
//! Bounds (`[limits]`): `max_path_poses` poses, `max_path_cells` footprint
//! cells summed over the poses (estimated from the footprint's extent
//! before any work), `max_path_unsafe_cells` cells listed in an answer.

use crate::config::LimitsConfig;
use crate::core::path::{self, Combine, Footprint, PathBounds, PathCheck, PathPose, PathSpec};
use crate::core::profile::RobotProfile;
use crate::error::{Error, Result};
use crate::query::{self, QueryParams, Source, TravQuery, UnknownPolicy};
use crate::service::Service;
use nalgebra::Isometry3;
use std::time::Instant;

/// A validated path query. Built only by [`PathQuery::build`].
#[derive(Debug, Clone)]
pub struct PathQuery {
    trav: TravQuery,
    spec: PathSpec,
}

/// The footprint a query uses when the caller sends none: the profile's
/// rectangle (`footprint_m`), else a square of side twice its inscribed
/// radius.
fn profile_footprint(profile: &RobotProfile) -> Result<Footprint> {
    if let Some([l, w]) = profile.footprint_m() {
        return Footprint::rectangle(l, w);
    }
    if let Some(r) = profile.inscribed_radius_m().filter(|r| *r > 0.0) {
        return Footprint::rectangle(2.0 * r, 2.0 * r);
    }
    Err(Error::invalid(
        "footprint",
        format!(
            "is missing and the profile `{}` has no footprint_m or inscribed_radius_m: send the \
             robot's footprint polygon",
            profile.name()
        ),
    ))
}

impl PathQuery {
    /// Checks the pose count against `limits` before anything else, then
    /// builds the traversability query (`params`, `source` as in
    /// [`TravQuery::build`]), the footprint (`footprint`, body frame m, or
    /// the profile's) and the poses' values.
    pub fn build(
        params: QueryParams,
        poses: Vec<PathPose>,
        footprint: Option<Vec<[f64; 2]>>,
        combine: Option<Combine>,
        limits: &LimitsConfig,
        source: impl FnOnce() -> Result<Source>,
    ) -> Result<Self> {
        path::check_poses(&poses, limits.max_path_poses)?;
        let footprint = footprint.map(Footprint::polygon).transpose()?;
        let trav = TravQuery::build(params, source)?;
        let footprint = match footprint {
            Some(f) => f,
            None => profile_footprint(trav.profile())?,
        };
        Ok(PathQuery {
            spec: PathSpec {
                poses,
                footprint,
                risk: trav.risk(),
                combine: combine.unwrap_or_default(),
            },
            trav,
        })
    }

    /// The same query, stopped with DEADLINE_EXCEEDED once `deadline` passes.
    pub fn with_deadline(mut self, deadline: crate::core::deadline::Deadline) -> Self {
        self.trav = self.trav.with_deadline(deadline);
        self
    }

    /// The traversability part.
    pub fn trav(&self) -> &TravQuery {
        &self.trav
    }

    /// The poses, footprint, risk and combination.
    pub fn spec(&self) -> &PathSpec {
        &self.spec
    }
}

/// The answer to a [`PathQuery`], echoing what was used.
#[derive(Debug, Clone)]
pub struct PathResult {
    /// The verdict per pose and for the path.
    pub check: PathCheck,
    /// The profile used.
    pub profile: RobotProfile,
    /// The footprint used, body frame.
    pub footprint: Footprint,
    /// How the cells combined.
    pub combine: Combine,
    /// The method used.
    pub method: crate::core::traversability::Method,
    /// The risk tolerance used.
    pub risk_tolerance: f64,
    /// The unknown-cell policy used.
    pub unknown: UnknownPolicy,
    /// The unknown horizon used, s.
    pub unknown_horizon_s: f64,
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
    /// Pose of the grid (fused: map frame; latest: map_from_G); the
    /// poses and cells are in the grid's frame.
    pub map_from_grid: Isometry3<f64>,
    /// Time spent, ms.
    pub check_ms: f64,
}

impl Service {
    /// Answers a path query (blocking: runs the maths).
    pub fn check_path(&self, q: &PathQuery) -> Result<PathResult> {
        let r = self.check_path_inner(q);
        self.count_deadline("check_path", r)
    }

    fn check_path_inner(&self, q: &PathQuery) -> Result<PathResult> {
        let t = Instant::now();
        let tq = q.trav();
        let m = self.query_map(tq)?;
        let grid = m.map.grid();
        let limits = &self.config.limits;
        let bounds = PathBounds {
            max_poses: limits.max_path_poses,
            max_cells: limits.max_path_cells,
            max_unsafe_cells: limits.max_path_unsafe_cells,
        };
        // the size bound before the probabilities are computed
        q.spec.check_bounds(&grid, &bounds)?;
        let p = query::probability(
            &m.map,
            &m.measured,
            m.in_view.as_deref(),
            tq,
            self.trav_calibration.as_ref(),
        )?;
        tq.deadline().check("the path's probabilities")?;
        // off the grid nothing is known: free only for the `free` policy
        let outside = if tq.unknown() == UnknownPolicy::Free {
            1.0
        } else {
            f32::NAN
        };
        let check = path::check_path(&grid, &p, outside, &q.spec, &bounds)?;
        let check_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("check_path", check_ms);
        Ok(PathResult {
            check,
            profile: tq.profile().clone(),
            footprint: q.spec.footprint.clone(),
            combine: q.spec.combine,
            method: tq.method(),
            risk_tolerance: tq.risk_tolerance(),
            unknown: tq.unknown(),
            unknown_horizon_s: tq.unknown_horizon_s(),
            source: tq.source().kind(),
            robot_id: m.robot_id,
            stamp_ns: m.stamp_ns,
            sequence: m.sequence,
            age_ms: m.age_ms,
            map_from_grid: m.map_from_grid,
            check_ms,
        })
    }
}

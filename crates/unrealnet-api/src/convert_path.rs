//! The path query's messages (`CheckPathRequest`, `CheckPathResponse`) to
//! and from the service's [`PathQuery`] and [`PathResult`].

use crate::config::LimitsConfig;
use crate::convert::{
    PbParams, method_to_pb, params_from_pb, pb_params, pose_to_pb, source_from_pb, source_of,
    thresholds_to_pb, unknown_policy_to_pb,
};
use crate::core::path::{Combine, PathCell, PathPose};
use crate::error::{Error, Result};
use crate::pb;
use crate::service::path_query::{PathQuery, PathResult};

/// A combination's enum value -> the core's (`None`: the default).
pub fn combine_from_pb(v: i32) -> Result<Option<Combine>> {
    match pb::PathCombine::try_from(v) {
        Ok(pb::PathCombine::Default) => Ok(None),
        Ok(pb::PathCombine::WorstCell) => Ok(Some(Combine::WorstCell)),
        Ok(pb::PathCombine::Independent) => Ok(Some(Combine::Independent)),
        Err(_) => Err(Error::invalid("combine", format!("unknown value {v}"))),
    }
}

fn combine_to_pb(c: Combine) -> pb::PathCombine {
    match c {
        Combine::WorstCell => pb::PathCombine::WorstCell,
        Combine::Independent => pb::PathCombine::Independent,
    }
}

/// Request -> query: the pose count is checked before the poses are copied,
/// the query's fields before an inline map is.
pub fn path_from_pb(r: &pb::CheckPathRequest, limits: &LimitsConfig) -> Result<PathQuery> {
    let q = r
        .query
        .as_ref()
        .ok_or_else(|| Error::invalid("query", "is missing: the map, limits and risk"))?;
    if r.poses.len() > limits.max_path_poses {
        return Err(Error::invalid(
            "poses",
            format!(
                "{} poses, more than limits.max_path_poses ({})",
                r.poses.len(),
                limits.max_path_poses
            ),
        ));
    }
    let source = source_of(q)?;
    let params = params_from_pb(pb_params!(q))?;
    let poses = r
        .poses
        .iter()
        .map(|p| PathPose {
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        })
        .collect();
    let footprint =
        (!r.footprint.is_empty()).then(|| r.footprint.iter().map(|p| [p.x_m, p.y_m]).collect());
    PathQuery::build(
        params,
        poses,
        footprint,
        combine_from_pb(r.combine)?,
        limits,
        || source_from_pb(source, limits),
    )
}

fn cell_to_pb(c: &PathCell) -> pb::PathCell {
    pb::PathCell {
        row: c.row,
        col: c.col,
        x_m: c.x_m,
        y_m: c.y_m,
        probability: c.probability,
        inside: c.inside,
    }
}

/// Result -> response.
pub fn path_to_pb(r: &PathResult) -> pb::CheckPathResponse {
    let c = &r.check;
    pb::CheckPathResponse {
        poses: c
            .poses
            .iter()
            .map(|p| pb::PoseCheck {
                probability: p.probability,
                worst_cell: Some(cell_to_pb(&p.worst)),
                cells: p.cells as u32,
                unknown_cells: p.unknown_cells as u32,
                outside_cells: p.outside_cells as u32,
                safe: p.safe,
            })
            .collect(),
        first_unsafe: c.first_unsafe.map(|i| i as u32),
        safe: c.first_unsafe.is_none(),
        path_probability: c.path_probability,
        unsafe_cells: c.unsafe_cells.iter().map(cell_to_pb).collect(),
        unsafe_cells_truncated: c.unsafe_cells_truncated,
        footprint: r
            .footprint
            .vertices_m()
            .iter()
            .map(|v| pb::FootprintPoint {
                x_m: v[0],
                y_m: v[1],
            })
            .collect(),
        combine: combine_to_pb(r.combine) as i32,
        profile_name: r.profile.name().to_string(),
        thresholds: thresholds_to_pb(&r.profile),
        method: method_to_pb(r.method) as i32,
        risk_tolerance: r.risk_tolerance,
        unknown: unknown_policy_to_pb(r.unknown) as i32,
        unknown_horizon_s: r.unknown_horizon_s,
        source: r.source.into(),
        robot_id: r.robot_id.clone(),
        stamp_ns: r.stamp_ns,
        sequence: r.sequence,
        age_ms: r.age_ms,
        map_from_grid: Some(pose_to_pb(&r.map_from_grid)),
        check_ms: r.check_ms,
    }
}

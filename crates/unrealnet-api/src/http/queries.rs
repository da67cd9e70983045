//! The HTTP doors of the path and region queries (`POST
//! /v1/robots/{robot}/path`, `GET /v1/robots/{robot}/region`), beside the
//! cost map's in the parent module, whose query-string parsing they share.

use super::{ApiResult, AppState, blocking, counted, deadline_of, layers_json, params_from_query};
use crate::core::fusion::region::RegionSpec;
use crate::core::path::{PathCell, PathPose};
use crate::error::{Error, Result};
use crate::service::path_query::{PathQuery, PathResult};
use crate::service::pose7;
use axum::Json;
use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::HashMap;

/// `x0,y0,x1,y1` (m) and an optional `cell_m` as a region's spec.
pub(super) fn region_of(text: &str, cell_m: Option<&String>) -> Result<RegionSpec> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| Error::invalid("region", format!("`{text}`: {e}")))?;
    let [x_min_m, y_min_m, x_max_m, y_max_m] = v[..] else {
        return Err(Error::invalid(
            "region",
            format!("`{text}` must be x_min,y_min,x_max,y_max (m)"),
        ));
    };
    let cell_m = cell_m
        .map(|c| {
            c.parse::<f64>()
                .map_err(|_| Error::invalid("cell_m", format!("`{c}` is not a number")))
        })
        .transpose()?;
    Ok(RegionSpec {
        x_min_m,
        y_min_m,
        x_max_m,
        y_max_m,
        cell_m,
    })
}

/// `GET /v1/robots/{robot}/region?box=x0,y0,x1,y1&cell_m=0.1`: the features
/// over a world box, beyond the window (tiles included).
pub(super) async fn region(
    State(st): State<AppState>,
    Path(robot): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> ApiResult<Json<Value>> {
    let svc = st.service.clone();
    let r = blocking(move || {
        if let Some(k) = q.keys().find(|k| !["box", "cell_m"].contains(&k.as_str())) {
            return Err(Error::invalid(
                k.as_str(),
                "unknown parameter; known: box, cell_m",
            ));
        }
        let b = q
            .get("box")
            .ok_or_else(|| Error::invalid("box", "is missing: box=x_min,y_min,x_max,y_max (m)"))?;
        let g = svc.region(&robot, &region_of(b, q.get("cell_m"))?)?;
        Ok(Json(json!({
            "robot_id": g.robot_id, "grid": g.map.grid(), "observed_cells": g.map.observed_cells(),
            "stamp_ns": g.stamp_ns, "sequence": g.sequence, "region_ms": g.region_ms,
            "layers": layers_json(&g.map),
            "observed": g.map.observed().iter().map(|&o| u8::from(o)).collect::<Vec<_>>(),
        })))
    })
    .await;
    counted(&st.service, r)
}

/// `POST /v1/robots/{robot}/path`: the body's poses.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PathBody {
    /// `[x_m, y_m, yaw_rad]` per pose, the grid's frame.
    poses: Vec<[f64; 3]>,
    /// `[x_m, y_m]` per footprint vertex, body frame; absent: the profile's.
    #[serde(default)]
    footprint: Option<Vec<[f64; 2]>>,
}

/// Is this path safe? The query string as for the cost map (`profile` or
/// `critical`, `risk`, `unknown`, `source`, ...) plus `combine`; the body
/// `{"poses": [[x, y, yaw], ...], "footprint": [[x, y], ...]}`.
pub(super) async fn check_path(
    State(st): State<AppState>,
    Path(robot): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
    body: Bytes,
) -> ApiResult<Json<Value>> {
    let svc = st.service.clone();
    let r = blocking(move || {
        let deadline = deadline_of(&svc, &headers)?;
        let (source, params) = params_from_query(&robot, &q, &["combine"])?;
        let combine = q.get("combine").map(|c| c.parse()).transpose()?;
        let b: PathBody = serde_json::from_slice(&body)
            .map_err(|e| Error::invalid("body", format!("not a path ({{\"poses\": [[x, y, yaw], ...], \"footprint\": [[x, y], ...]}}): {e}")))?;
        let poses = b
            .poses
            .iter()
            .map(|p| PathPose { x_m: p[0], y_m: p[1], yaw_rad: p[2] })
            .collect();
        let query = PathQuery::build(params, poses, b.footprint, combine, &svc.config().limits, || Ok(source))?
            .with_deadline(deadline);
        Ok(Json(path_json(&svc.check_path(&query)?)))
    })
    .await;
    counted(&st.service, r)
}

fn cell_json(c: &PathCell) -> Value {
    json!({
        "row": c.row, "col": c.col, "x_m": c.x_m, "y_m": c.y_m, "inside": c.inside,
        "probability": if c.probability.is_finite() { json!(c.probability) } else { Value::Null },
    })
}

fn path_json(r: &PathResult) -> Value {
    let c = &r.check;
    let poses: Vec<Value> = c
        .poses
        .iter()
        .map(|p| {
            json!({
                "probability": p.probability, "safe": p.safe, "cells": p.cells,
                "unknown_cells": p.unknown_cells, "outside_cells": p.outside_cells,
                "worst_cell": cell_json(&p.worst),
            })
        })
        .collect();
    json!({
        "poses": poses, "first_unsafe": c.first_unsafe, "safe": c.first_unsafe.is_none(),
        "path_probability": c.path_probability,
        "unsafe_cells": c.unsafe_cells.iter().map(cell_json).collect::<Vec<_>>(),
        "unsafe_cells_truncated": c.unsafe_cells_truncated,
        "footprint": r.footprint.vertices_m(), "combine": r.combine,
        "profile": { "name": r.profile.name(), "critical": r.profile.critical_by_name(), "footprint_m": r.profile.footprint_m() },
        "method": r.method, "risk_tolerance": r.risk_tolerance,
        "unknown": r.unknown, "unknown_horizon_s": r.unknown_horizon_s,
        "source": r.source, "robot_id": r.robot_id,
        "stamp_ns": r.stamp_ns, "sequence": r.sequence, "age_ms": r.age_ms,
        "map_from_grid": pose7(&r.map_from_grid), "check_ms": r.check_ms,
    })
}

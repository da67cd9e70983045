//! `unrealnet query ...`: ask a running service over gRPC, through the Rust
//! client crate `clients/rust` (`unrealnet-client`).

use clap::{Args, Subcommand};
use serde_json::json;
use std::path::PathBuf;
use unrealnet_client::{Client, Source, pb};

/// Arguments of `unrealnet query`.
#[derive(Debug, Args)]
pub struct QueryArgs {
    /// The service's gRPC address (`--grpc` too; before or after the
    /// query's name; `host:port` means `http://host:port`).
    #[arg(
        long,
        visible_alias = "grpc",
        global = true,
        default_value = "http://127.0.0.1:50051"
    )]
    pub addr: String,
    /// What to ask.
    #[command(subcommand)]
    pub what: QueryWhat,
}

/// The queries.
#[derive(Debug, Subcommand)]
pub enum QueryWhat {
    /// The robots and their pipeline counters.
    Robots,
    /// The loaded model.
    Model,
    /// A cost map of a robot's fused map: summary as JSON.
    Costmap {
        /// Robot id.
        #[arg(long)]
        robot: String,
        /// Preset profile.
        #[arg(long, default_value = "spot")]
        profile: String,
        /// Risk tolerance in (0, 1].
        #[arg(long, default_value_t = 0.1)]
        risk: f64,
        /// Use the latest single-scan prediction instead of the fused map.
        #[arg(long)]
        latest: bool,
    },
    /// Is a path safe? Per-pose probabilities that the robot's footprint is
    /// traversable and the first unsafe pose, as JSON.
    Path {
        /// Robot id.
        #[arg(long)]
        robot: String,
        /// Preset profile (its footprint unless --footprint).
        #[arg(long, default_value = "spot")]
        profile: String,
        /// Risk tolerance in (0, 1].
        #[arg(long, default_value_t = 0.1)]
        risk: f64,
        /// What unmeasured cells are: unknown, lethal, inferred, free or in_view.
        #[arg(long, default_value = "unknown")]
        unknown: String,
        /// Poses `x,y,yaw;x,y,yaw;...` (m, m, rad; the map frame).
        #[arg(long)]
        poses: String,
        /// Footprint polygon `x,y;x,y;x,y;...` (m, body frame).
        #[arg(long)]
        footprint: Option<String>,
        /// Multiply the cells' probabilities (independent cells) instead of
        /// taking the worst.
        #[arg(long)]
        independent: bool,
        /// Use the latest single-scan prediction instead of the fused map.
        #[arg(long)]
        latest: bool,
    },
    /// A robot's fused map: summary as JSON.
    FusedMap {
        /// Robot id.
        #[arg(long)]
        robot: String,
    },
    /// Export a robot's map (a region, or its current window): a Nav2
    /// map_server map (R.yaml + R.pgm) of the profile's cost map and the
    /// features as a float32 GeoTIFF (R_features.tif + R_features.json);
    /// prints a summary as JSON (docs/export.md).
    MapExport(super::export::MapExportArgs),
    /// Predict the features of a cloud file (sent as is, sensor frame).
    Predict {
        /// The cloud.
        #[arg(long)]
        cloud: PathBuf,
    },
}

fn status_err(s: tonic::Status) -> anyhow::Error {
    anyhow::anyhow!("{:?}: {}", s.code(), s.message())
}

/// Runs `unrealnet query`; prints one JSON object.
pub fn run(a: &QueryArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Runtime::new()?;
    let out = rt.block_on(async {
        let addr = if a.addr.contains("://") { a.addr.clone() } else { format!("http://{}", a.addr) };
        let mut c = Client::connect(addr.clone()).await.map_err(|e| anyhow::anyhow!("cannot connect to {addr}: {e}"))?;
        let v = match &a.what {
            QueryWhat::Robots => {
                let rs = c.robots().await.map_err(status_err)?;
                json!({ "robots": rs.iter().map(|r| json!({ "robot_id": r.robot_id, "scans_fused": r.scans_fused,
                    "scans_dropped": r.scans_dropped, "scans_rejected": r.scans_rejected, "sequence": r.sequence,
                    "last_error": r.last_error })).collect::<Vec<_>>() })
            }
            QueryWhat::Model => {
                let m = c.model_info().await.map_err(status_err)?;
                json!({ "name": m.name, "model_version": m.model_version, "features": m.features, "sha256": m.sha256,
                    "trav_calibration_applied": m.trav_calibration_applied, "trav_dependence": m.trav_dependence })
            }
            QueryWhat::Costmap { robot, profile, risk, latest } => {
                let src = if *latest { Source::Latest(robot.clone()) } else { Source::Fused(robot.clone()) };
                let t = c.cost_map(src, profile, *risk, pb::CostEncoding::Nav2).await.map_err(status_err)?;
                let count = |f: &dyn Fn(u8) -> bool| t.nav2_cost.iter().filter(|&&v| f(v)).count();
                json!({ "robot_id": t.robot_id, "profile": t.profile_name, "risk_tolerance": t.risk_tolerance,
                    "sequence": t.sequence, "stamp_ns": t.stamp_ns, "age_ms": t.age_ms, "cells": t.nav2_cost.len(),
                    "free": count(&|v| v == 0), "graded": count(&|v| (1..=252).contains(&v)), "inscribed": count(&|v| v == 253),
                    "lethal": count(&|v| v == 254), "unknown": count(&|v| v == 255) })
            }
            QueryWhat::Path { robot, profile, risk, unknown, poses, footprint, independent, latest } => {
                let src = if *latest { Source::Latest(robot.clone()) } else { Source::Fused(robot.clone()) };
                let poses: Vec<(f64, f64, f64)> = super::numbers("--poses", poses, 3)?.into_iter().map(|v| (v[0], v[1], v[2])).collect();
                let footprint: Vec<(f64, f64)> = match footprint {
                    Some(f) => super::numbers("--footprint", f, 2)?.into_iter().map(|v| (v[0], v[1])).collect(),
                    None => Vec::new(),
                };
                let unknown = match unknown.as_str() {
                    "unknown" => pb::UnknownPolicy::Unknown,
                    "lethal" => pb::UnknownPolicy::Lethal,
                    "inferred" => pb::UnknownPolicy::Inferred,
                    "free" => pb::UnknownPolicy::Free,
                    "in_view" => pb::UnknownPolicy::InView,
                    u => anyhow::bail!("--unknown `{u}` must be unknown, lethal, inferred, free or in_view"),
                };
                let combine = if *independent { pb::PathCombine::Independent } else { pb::PathCombine::WorstCell };
                let r = c.check_path(src, profile, *risk, unknown, &poses, &footprint, combine).await.map_err(status_err)?;
                json!({ "robot_id": r.robot_id, "profile": r.profile_name, "risk_tolerance": r.risk_tolerance,
                    "sequence": r.sequence, "safe": r.safe, "first_unsafe": r.first_unsafe,
                    "path_probability": r.path_probability,
                    "probabilities": r.poses.iter().map(|p| p.probability).collect::<Vec<_>>(),
                    "unsafe_cells": r.unsafe_cells.iter().map(|c| json!([c.x_m, c.y_m, c.probability])).collect::<Vec<_>>(),
                    "check_ms": r.check_ms })
            }
            QueryWhat::FusedMap { robot } => {
                let f = c.fused_map(robot).await.map_err(status_err)?;
                let observed = f.observation_count.iter().filter(|&&n| n > 0).count();
                json!({ "robot_id": f.robot_id, "sequence": f.sequence, "stamp_ns": f.stamp_ns,
                    "cells": f.observation_count.len(), "observed_cells": observed })
            }
            QueryWhat::MapExport(x) => super::export::run(&mut c, x).await?,
            QueryWhat::Predict { cloud } => {
                let pc = crate::io::read_cloud(cloud, None)?;
                let p = c.predict(pc.xyz().iter().flatten().copied().collect()).await.map_err(status_err)?;
                json!({ "points_used": p.points_used, "points_outside_grid": p.points_outside_grid,
                    "layers": p.map.map_or(0, |m| m.layers.len()), "model_version": p.model_version })
            }
        };
        anyhow::Ok(v)
    })?;
    println!("{out}");
    Ok(())
}

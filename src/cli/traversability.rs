//! `unrealnet traversability`: robot-specific traversability and costs from a
//! saved feature map.

use crate::cli::{create_out_dir, ms_since, write_json};
use crate::core::profile::RobotProfile;
use crate::core::traversability::{
    Method, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_MAX_GRADED, NAV2_UNKNOWN, nav2_costs,
    occupancy_values, traversability,
};
use crate::error::Error;
use crate::map_file;
use crate::render::{nav2_rgb, scale_for, write_layer_png_in, write_png_rgb};
use clap::{Args, ValueEnum};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The traversability function, on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    /// Product of Gaussian CDFs (the paper's eq. prob_trav2).
    Probabilistic,
    /// Fankhauser / Chilian weighted sum.
    Deterministic,
}

/// Arguments of `unrealnet traversability`.
#[derive(Debug, Args)]
pub struct TraversabilityArgs {
    /// Folder written by `unrealnet features` (holds features.safetensors).
    #[arg(long)]
    pub features: PathBuf,
    /// Robot: a preset (spot, aliengo) or a profile TOML file.
    #[arg(long)]
    pub robot: String,
    /// Largest accepted probability of a cell being untraversable, (0, 1].
    #[arg(long, default_value_t = 0.2)]
    pub risk: f64,
    /// Traversability function.
    #[arg(long, value_enum, default_value_t = MethodArg::Probabilistic)]
    pub method: MethodArg,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// A preset name or a TOML file path.
pub fn load_profile(robot: &str) -> crate::Result<RobotProfile> {
    let path = Path::new(robot);
    if robot.ends_with(".toml") || path.exists() {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        RobotProfile::from_toml(&text, robot)
    } else {
        RobotProfile::preset(robot)
    }
}

/// Runs `unrealnet traversability`.
pub fn run(a: &TraversabilityArgs) -> anyhow::Result<()> {
    let profile = load_profile(&a.robot)?;
    let risk = crate::core::traversability::Risk::new(a.risk)?;
    let map = map_file::load(&a.features.join("features.safetensors"))?;
    create_out_dir(&a.out)?;
    let method = match a.method {
        MethodArg::Probabilistic => Method::Probabilistic,
        MethodArg::Deterministic => Method::Deterministic,
    };
    let t = Instant::now();
    let p = traversability(&map, &profile, method)?;
    let trav_ms = ms_since(t);
    let t = Instant::now();
    let costs = nav2_costs(&map.grid(), &p, risk, profile.inscribed_radius_m())?;
    let cost_ms = ms_since(t);
    let side = map.grid().cells_per_side();
    write_layer_png_in(&a.out.join("traversability.png"), &p, side, (0.0, 1.0))?;
    let scale = scale_for(side);
    let mut rgb = Vec::with_capacity(side * side * scale * scale * 3);
    for r in 0..side * scale {
        for c in 0..side * scale {
            rgb.extend_from_slice(&nav2_rgb(costs[(r / scale) * side + c / scale]));
        }
    }
    write_png_rgb(
        &a.out.join("nav2_costs.png"),
        side * scale,
        side * scale,
        &rgb,
    )?;
    let count = |pred: &dyn Fn(u8) -> bool| costs.iter().filter(|&&c| pred(c)).count();
    let report = json!({
        "grid": map.grid(),
        "robot": { "name": profile.name(), "critical": profile.critical_by_name(), "inscribed_radius_m": profile.inscribed_radius_m() },
        "method": method,
        "risk_tolerance": a.risk,
        "cells": {
            "unknown": count(&|c| c == NAV2_UNKNOWN), "lethal": count(&|c| c == NAV2_LETHAL),
            "inscribed": count(&|c| c == NAV2_INSCRIBED), "free": count(&|c| c == 0),
            "graded": count(&|c| c > 0 && c <= NAV2_MAX_GRADED),
        },
        "timings_ms": { "traversability": trav_ms, "costs": cost_ms },
        "layout": "probability and nav2_costs in grid order (row 0 = largest x, col 0 = largest y); occupancy_ros in ROS OccupancyGrid order (origin = ros_origin_xy_m, x along rows)",
        "ros_origin_xy_m": map.grid().ros_origin_xy_m(),
        "probability": p.iter().map(|&v| if v.is_finite() { Some(v) } else { None }).collect::<Vec<_>>(),
        "nav2_costs": costs,
        "occupancy_ros": map.grid().to_ros_layout(&occupancy_values(&costs)),
    });
    write_json(&a.out.join("traversability.json"), &report)?;
    println!(
        "{} ({:?}, risk {}): traversability in {:.3} ms, costs in {:.3} ms -> {}",
        profile.name(),
        method,
        a.risk,
        trav_ms,
        cost_ms,
        a.out.display()
    );
    Ok(())
}

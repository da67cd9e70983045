//! `unrealnet features`: the mapping baseline on one cloud file.

use crate::cli::{create_out_dir, ms_since, threads_or_all_cores, write_json};
use crate::core::feature_map::{Feature, LayerSummary};
use crate::core::features::{MappingParams, compute_features_threaded};
use crate::core::grid::GridSpec;
use crate::io::{CloudFormat, read_cloud};
use crate::map_file;
use crate::render::{write_layer_png, write_layer_png_in};
use clap::Args;
use nalgebra::Isometry3;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `unrealnet features`.
#[derive(Debug, Args)]
pub struct FeaturesArgs {
    /// The cloud file (KITTI .bin, sidecar .bin + .json, PCD, PLY, LAS/LAZ, E57).
    #[arg(long)]
    pub cloud: PathBuf,
    /// Format, when the extension does not tell: kitti|bin|pcd|ply|las|e57.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// Edge of the square, sensor-centred grid (m).
    #[arg(long, default_value_t = crate::core::grid::DEFAULT_EXTENT_M)]
    pub extent_m: f64,
    /// Edge of one cell (m).
    #[arg(long, default_value_t = crate::core::grid::DEFAULT_CELL_SIZE_M)]
    pub cell_m: f64,
    /// Drop points more than this far above the sensor (m).
    #[arg(long, default_value_t = MappingParams::default().max_height_above_sensor_m)]
    pub max_height_above_sensor_m: f64,
    /// Radius of the foothold disc for local slope and roughness (m).
    #[arg(long, default_value_t = MappingParams::default().foothold_radius_m)]
    pub foothold_radius_m: f64,
    /// Radius of the footprint disc for slope and roughness (m).
    #[arg(long, default_value_t = MappingParams::default().footprint_radius_m)]
    pub footprint_radius_m: f64,
    /// Remove points with NaN/Inf coordinates (and report how many) instead
    /// of refusing the cloud.
    #[arg(long)]
    pub drop_nonfinite: bool,
    /// Threads for the features (default: all cores); the result does not
    /// depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `unrealnet features`.
pub fn run(a: &FeaturesArgs) -> anyhow::Result<()> {
    let grid = GridSpec::new(a.extent_m, a.cell_m)?;
    let params = MappingParams {
        max_height_above_sensor_m: a.max_height_above_sensor_m,
        foothold_radius_m: a.foothold_radius_m,
        footprint_radius_m: a.footprint_radius_m,
        ..MappingParams::default()
    };
    params.validate()?;
    create_out_dir(&a.out)?;

    let t = Instant::now();
    let mut cloud = read_cloud(&a.cloud, a.format)?;
    let read_ms = ms_since(t);
    let dropped_nonfinite = if a.drop_nonfinite {
        cloud.remove_nonfinite()
    } else {
        0
    };

    let t = Instant::now();
    let threads = threads_or_all_cores(a.threads);
    let (map, stats) =
        compute_features_threaded(&cloud, &Isometry3::identity(), &grid, &params, threads)?;
    let features_ms = ms_since(t);

    let t = Instant::now();
    let side = grid.cells_per_side();
    let mut summary = serde_json::Map::new();
    for f in Feature::ALL {
        let layer = map.layer(f);
        let s = LayerSummary::of(layer, map.observed());
        let range = write_layer_png(&a.out.join(format!("{}.png", f.name())), layer, side)?;
        summary.insert(
            f.name().to_string(),
            json!({
                "min": s.map(|s| s.min), "median": s.map(|s| s.median), "max": s.map(|s| s.max),
                "cells": s.map_or(0, |s| s.cells), "unit": f.unit(), "png_range": [range.0, range.1],
            }),
        );
    }
    let observed: Vec<f32> = map
        .observed()
        .iter()
        .map(|&o| f32::from(u8::from(o)))
        .collect();
    write_layer_png_in(&a.out.join("observed.png"), &observed, side, (0.0, 1.0))?;
    map_file::save(&a.out.join("features.safetensors"), &map)?;
    let write_ms = ms_since(t);

    let report = json!({
        "input": { "cloud": a.cloud, "points": cloud.len() + dropped_nonfinite, "dropped_nonfinite": dropped_nonfinite },
        "grid": grid,
        "params": params,
        "points": stats,
        "observed_cells": map.observed_cells(),
        "features": summary,
        "timings_ms": { "read": read_ms, "features": features_ms, "write": write_ms },
        "threads": threads,
        "files": {
            "map": "features.safetensors",
            "pngs": Feature::ALL.iter().map(|f| format!("{}.png", f.name())).chain(["observed.png".to_string()]).collect::<Vec<_>>(),
        },
        "layout": "layers [feature][row][col]; row 0 = largest x (forward), col 0 = largest y (left); NaN = no value",
    });
    write_json(&a.out.join("features.json"), &report)?;
    println!(
        "{}: {} points ({} outside grid, {} above height cap), {} observed cells of {}; features in {:.2} ms -> {}",
        a.cloud.display(),
        stats.points_in,
        stats.points_outside_grid,
        stats.points_above_height_cap,
        map.observed_cells(),
        grid.cell_count(),
        features_ms,
        a.out.display()
    );
    Ok(())
}

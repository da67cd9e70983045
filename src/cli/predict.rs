//! `unrealnet predict`: the learned features of one cloud file.

use crate::cli::{create_out_dir, write_json};
use crate::config::resolve_data_path;
use crate::core::feature_map::{Feature, LayerSummary};
use crate::core::grid::GridSpec;
use crate::error::Error;
use crate::io::CloudFormat;
use crate::model::Model;
use crate::render::write_layer_png;
use crate::service::cloud::read_points;
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};

/// A cloud file and the model to run on it (shared by `predict` and `bench`).
#[derive(Debug, Args)]
pub struct CloudModelArgs {
    /// The cloud, in a level sensor frame (x forward, y left, z up).
    #[arg(long)]
    pub cloud: PathBuf,
    /// Format, when the extension does not tell.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// The ONNX model.
    #[arg(long, default_value = "models/unrealnet-v1.onnx")]
    pub model: PathBuf,
    /// Cores for inference.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Remove NaN/Inf points (and report how many) instead of refusing the cloud.
    #[arg(long)]
    pub drop_nonfinite: bool,
}

/// Arguments of `unrealnet predict`. Writes `prediction.json` (summaries,
/// timings), `prediction.safetensors` (every cell: `mean`, `stddev`
/// `[7, N, N]`, `observed`) and a PNG per layer.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Cloud and model.
    #[command(flatten)]
    pub input: CloudModelArgs,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Finds a model file by a path that may be relative to the install or
/// source tree.
pub fn resolve_model(path: &Path) -> crate::Result<PathBuf> {
    resolve_data_path(path).ok_or_else(|| Error::Unavailable {
        what: format!("model file `{}` not found", path.display()),
    })
}

/// Loads a model by a path that may be relative to the install or source tree.
pub fn load_model(path: &Path, threads: usize) -> crate::Result<Model> {
    Model::load(&resolve_model(path)?, &GridSpec::default(), threads)
}

/// Runs `unrealnet predict`.
pub fn run(a: &PredictArgs) -> anyhow::Result<()> {
    let i = &a.input;
    let model = load_model(&i.model, i.threads)?;
    let (points, dropped) = read_points(&i.cloud, i.format, i.drop_nonfinite)?;
    create_out_dir(&a.out)?;
    let p = model.predict(&points)?;
    let side = p.map.grid().cells_per_side();
    let n = p.map.grid().cell_count();
    let mut features = serde_json::Map::new();
    for f in Feature::ALL {
        let std = p
            .map
            .stddev_layer(f)
            .map(<[f32]>::to_vec)
            .unwrap_or_default();
        // the network predicts every cell: summarise over all of them
        let all = vec![true; n];
        let mean_range = write_layer_png(
            &a.out.join(format!("{}_mean.png", f.name())),
            p.map.layer(f),
            side,
        )?;
        let std_range =
            write_layer_png(&a.out.join(format!("{}_stddev.png", f.name())), &std, side)?;
        features.insert(
            f.name().into(),
            json!({ "unit": f.unit(), "mean": LayerSummary::of(p.map.layer(f), &all), "stddev": LayerSummary::of(&std, &all),
                "png_range": { "mean": [mean_range.0, mean_range.1], "stddev": [std_range.0, std_range.1] } }),
        );
    }
    let obs: Vec<f32> = p
        .map
        .observed()
        .iter()
        .map(|&o| f32::from(u8::from(o)))
        .collect();
    crate::render::write_layer_png_in(&a.out.join("observed.png"), &obs, side, (0.0, 1.0))?;
    let report = json!({
        "cloud": i.cloud, "model": { "path": model.path(), "sha256": model.sha256(), "name": model.metadata().name, "version": model.metadata().model_version },
        "grid": p.map.grid(), "frame": "G (the cloud taken as level: x forward, y left, z up; heights relative to the sensor)",
        "points_in": points.len(), "points_dropped_nonfinite": dropped, "points_used": p.points_used,
        "points_outside_grid": p.points_outside_grid, "points_outside_height_range": p.points_outside_height_range,
        "observed_cells": p.map.observed_cells(), "features": features,
        "timings_ms": { "preprocess": p.preprocess_ms, "inference": p.inference_ms },
    });
    write_json(&a.out.join("prediction.json"), &report)?;
    // every cell's mean and stddev, for parity checks and further analysis
    crate::map_file::save(&a.out.join("prediction.safetensors"), &p.map)?;
    eprintln!(
        "{} points -> {} cells observed, preprocess {:.2} ms, inference {:.2} ms -> {}",
        points.len(),
        p.map.observed_cells(),
        p.preprocess_ms,
        p.inference_ms,
        a.out.display()
    );
    Ok(())
}

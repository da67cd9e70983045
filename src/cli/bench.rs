//! `unrealnet bench`: the whole per-scan pipeline, many times, in the
//! paper's timing table (Appendix "Timing Information").
//!
//! Stages per scan: preprocess (pillarise), inference (ONNX Runtime),
//! serialize (the prediction as the gRPC `PredictFeaturesResponse` bytes: the
//! paper's stage converted outputs to ROS messages), traversability (the
//! probabilistic function for the Spot preset, then Nav2 costs).

use crate::api::convert::prediction_to_pb;
use crate::cli::predict::{CloudModelArgs, load_model, read_points};
use crate::core::profile::RobotProfile;
use crate::core::traversability::{Method, nav2_costs, traversability};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use prost::Message;
use serde_json::json;
use std::time::Instant;

/// Arguments of `unrealnet bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Cloud (e.g. the real Ouster frame) and model.
    #[command(flatten)]
    pub input: CloudModelArgs,
    /// Timed runs (after 5 warm-up runs).
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Median and 95th percentile of `v` (ms).
fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.95))
}

/// Runs `unrealnet bench`.
pub fn run(a: &BenchArgs) -> anyhow::Result<()> {
    let i = &a.input;
    let model = load_model(&i.model, i.threads)?;
    let (points, _) = read_points(&i.cloud, i.format, i.drop_nonfinite)?;
    let profile = RobotProfile::preset("spot")?;
    let iterations = a.iterations.max(1);
    let mut t = [Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((iterations + 5) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scans {per_sec}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for i in 0..iterations + 5 {
        let start = Instant::now();
        let p = model.predict(&points)?;
        let s = Instant::now();
        let bytes = prediction_to_pb(&p, &model.metadata().model_version, 0.0).encode_to_vec();
        let serialize_ms = s.elapsed().as_secs_f64() * 1e3;
        let s = Instant::now();
        let prob = traversability(&p.map, &profile, Method::Probabilistic)?;
        let costs = nav2_costs(&p.map.grid, &prob, 0.1, profile.inscribed_radius_m())?;
        let trav_ms = s.elapsed().as_secs_f64() * 1e3;
        let total_ms = start.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box((bytes.len(), costs.len()));
        if i >= 5 {
            for (v, x) in t.iter_mut().zip([
                p.preprocess_ms,
                p.inference_ms,
                serialize_ms,
                trav_ms,
                total_ms,
            ]) {
                v.push(x);
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let names = [
        "preprocess_ms",
        "inference_ms",
        "serialize_ms",
        "traversability_ms",
        "total_ms",
    ];
    let paper = [75.82, 29.09, 30.25, 4.47, 139.63];
    let mut out = serde_json::Map::new();
    let mut rows = Vec::new();
    for ((name, v), paper) in names.iter().zip(t.iter_mut()).zip(paper) {
        let (median, p95) = stats(v);
        out.insert((*name).into(), json!({ "median": median, "p95": p95 }));
        rows.push((name.trim_end_matches("_ms"), median, p95, paper));
    }
    if a.json {
        println!("{}", serde_json::Value::Object(out));
    } else {
        println!(
            "{} points, {} runs, model {}, {} inference threads",
            points.len(),
            iterations,
            model.metadata().name,
            i.threads
        );
        println!(
            "{:<16} {:>10} {:>10} {:>22}",
            "stage", "median ms", "p95 ms", "paper (Ryzen+RTX3060)"
        );
        for (name, median, p95, paper) in rows {
            println!("{name:<16} {median:>10.2} {p95:>10.2} {paper:>22.2}");
        }
    }
    Ok(())
}

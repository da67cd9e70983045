//! `unrealnet bench`: the whole per-scan pipeline, many times, for one or
//! more clouds side by side, in the stages of the paper's timing table
//! (Appendix "Timing Information").
//!
//! Stages per scan: preprocess (pillarise, then the PointNet and cell
//! max-pool in Rust; `pointnet` is that part alone), inference (ONNX
//! Runtime, the network from the pooled grid on), serialize (the prediction
//! as the gRPC `PredictFeaturesResponse` bytes: the paper's stage converted
//! outputs to ROS messages), traversability (the probabilistic function for
//! the Spot preset, then Nav2 costs). With `--reference` the whole exported
//! graph in ONNX Runtime (what the service ran before the split) is timed
//! on the same clouds.
//!
//! The clouds' runs are interleaved (cloud A, B, C, A, B, C, ...), so every
//! row sees the same phase of a shared machine and the rows compare. With
//! `--baseline OTHER.onnx` each cloud also runs through that model, scan by
//! scan after the first (A new, A baseline, B new, B baseline, ...): before
//! and after in one sitting.

use crate::api::convert::prediction_to_pb;
use crate::cli::predict::resolve_model;
use crate::core::grid::GridSpec;
use crate::core::profile::RobotProfile;
use crate::core::traversability::{Method, Risk, nav2_costs, traversability};
use crate::error::Error;
use crate::io::CloudFormat;
use crate::model::{Model, OrtSettings, ReferenceGraph};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use prost::Message;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::Instant;

/// Most clouds one run compares.
pub const MAX_BENCH_CLOUDS: usize = 16;
/// Most timed runs per cloud.
pub const MAX_BENCH_ITERATIONS: usize = 100_000;

/// Arguments of `unrealnet bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// A cloud to time; repeat for several (at most 16), timed side by side.
    /// `PATH@F` scales x, y, z by F (e.g. `frame0.bin@0.25` puts ~68k real
    /// points on the grid); `sim` or `sim:SEED` is a simulated legged-robot
    /// scan (OS1-128 at 1024 columns, 0.6 m above the terrain of procedural
    /// environment SEED, default 5).
    #[arg(long, required = true)]
    pub cloud: Vec<String>,
    /// Format of the cloud files, when the extension does not tell.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// The ONNX model.
    #[arg(long, default_value = "models/unrealnet-v1.onnx")]
    pub model: PathBuf,
    /// Another ONNX model timed on the same clouds, its scans alternating
    /// with `--model`'s (e.g. the model file before a change); its rows are
    /// marked `baseline`.
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// ONNX Runtime threads per inference.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Let ONNX Runtime's idle threads spin between runs (the service does
    /// not: its cores are shared).
    #[arg(long)]
    pub spinning: bool,
    /// Timed runs per cloud (after 5 warm-up runs), at most 100000.
    #[arg(long, default_value_t = 100)]
    pub iterations: usize,
    /// Also time the whole exported graph in ONNX Runtime per cloud.
    #[arg(long)]
    pub reference: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One cloud to time.
#[derive(Clone)]
struct BenchCloud {
    label: String,
    /// Which model runs it: 0 `--model`, 1 `--baseline`.
    model: usize,
    points: Vec<[f32; 3]>,
    /// ms per stage, per timed run.
    times: [Vec<f64>; STAGES.len()],
    points_on_grid: usize,
    reference_ms: Vec<f64>,
}

const STAGES: [&str; 6] = [
    "preprocess_ms",
    "pointnet_ms",
    "inference_ms",
    "serialize_ms",
    "traversability_ms",
    "total_ms",
];
/// The paper's Table (Ryzen + RTX 3060), per stage; none for `pointnet`.
const PAPER_MS: [Option<f64>; STAGES.len()] = [
    Some(75.82),
    None,
    Some(29.09),
    Some(30.25),
    Some(4.47),
    Some(139.63),
];

/// Median and 95th percentile of `v` (ms).
fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.95))
}

/// Reads one `--cloud` value (see [`BenchArgs::cloud`]).
fn load_cloud(spec: &str, format: Option<CloudFormat>) -> crate::Result<BenchCloud> {
    Ok(BenchCloud {
        label: spec.to_string(),
        model: 0,
        points: unrealnet_tools::cloud_spec::read_bench_cloud(spec, format)?,
        times: Default::default(),
        points_on_grid: 0,
        reference_ms: Vec::new(),
    })
}

/// One scan through every stage; the stage times in [`STAGES`] order.
fn one_scan(model: &Model, profile: &RobotProfile, c: &mut BenchCloud) -> crate::Result<[f64; 6]> {
    let start = Instant::now();
    let p = model.predict(&c.points)?;
    let s = Instant::now();
    let bytes = prediction_to_pb(&p, &model.metadata().model_version, 0.0).encode_to_vec();
    let serialize_ms = crate::cli::ms_since(s);
    let s = Instant::now();
    let prob = traversability(&p.map, profile, Method::Probabilistic)?;
    let costs = nav2_costs(
        &p.map.grid(),
        &prob,
        Risk::new(0.1)?,
        profile.inscribed_radius_m(),
    )?;
    let trav_ms = crate::cli::ms_since(s);
    std::hint::black_box((bytes.len(), costs.len()));
    c.points_on_grid = p.points_used;
    Ok([
        p.preprocess_ms,
        p.pointnet_ms,
        p.inference_ms,
        serialize_ms,
        trav_ms,
        crate::cli::ms_since(start),
    ])
}

fn check_args(a: &BenchArgs) -> crate::Result<()> {
    if a.cloud.len() > MAX_BENCH_CLOUDS {
        return Err(Error::invalid(
            "--cloud",
            format!(
                "at most {MAX_BENCH_CLOUDS} clouds per run, got {}",
                a.cloud.len()
            ),
        ));
    }
    if !(1..=MAX_BENCH_ITERATIONS).contains(&a.iterations) {
        return Err(Error::invalid(
            "--iterations",
            format!(
                "must be in 1..={MAX_BENCH_ITERATIONS}, got {}",
                a.iterations
            ),
        ));
    }
    if a.threads == 0 {
        return Err(Error::invalid("--threads", "must be at least 1"));
    }
    Ok(())
}

/// Runs `unrealnet bench`.
pub fn run(a: &BenchArgs) -> anyhow::Result<()> {
    check_args(a)?;
    let mut clouds = a
        .cloud
        .iter()
        .map(|s| load_cloud(s, a.format))
        .collect::<crate::Result<Vec<_>>>()?;
    let ort = OrtSettings {
        intra_threads: a.threads,
        spinning: a.spinning,
        sessions: 1,
    };
    let path = resolve_model(&a.model)?;
    let model = Model::load_with(&path, &GridSpec::default(), &ort)?;
    let mut models = vec![model];
    if let Some(b) = &a.baseline {
        models.push(Model::load_with(
            &resolve_model(b)?,
            &GridSpec::default(),
            &ort,
        )?);
        clouds = clouds
            .into_iter()
            .flat_map(|c| {
                let mut base = c.clone();
                base.model = 1;
                [c, base]
            })
            .collect();
    }
    let model = &models[0];
    let reference = if a.reference {
        Some(ReferenceGraph::load(&path, &GridSpec::default(), &ort)?)
    } else {
        None
    };
    let profile = RobotProfile::preset("spot")?;
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(((a.iterations + 5) * clouds.len()) as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} scans {per_sec}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    for i in 0..a.iterations + 5 {
        for c in clouds.iter_mut() {
            let t = one_scan(&models[c.model], &profile, c)?;
            if let Some(r) = reference.as_ref().filter(|_| c.model == 0) {
                let (_, _, ms) = r.predict(&c.points)?;
                if i >= 5 {
                    c.reference_ms.push(ms);
                }
            }
            if i >= 5 {
                c.times.iter_mut().zip(t).for_each(|(v, x)| v.push(x));
            }
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let report = report(a, &models, &mut clouds);
    if a.json {
        println!("{report}");
    } else {
        print_table(a, model, &report);
    }
    Ok(())
}

/// The machine the figures come from: CPU model, cores, vector units.
fn machine() -> Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo.lines().find_map(|l| {
        l.strip_prefix("model name")
            .and_then(|r| r.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    });
    #[cfg(target_arch = "x86_64")]
    let units: Vec<&str> = [
        ("avx2", std::arch::is_x86_feature_detected!("avx2")),
        ("fma", std::arch::is_x86_feature_detected!("fma")),
        ("avx512f", std::arch::is_x86_feature_detected!("avx512f")),
        (
            "avx512vnni",
            std::arch::is_x86_feature_detected!("avx512vnni"),
        ),
        ("amx-int8", cpuinfo.contains(" amx_int8")),
    ]
    .into_iter()
    .filter_map(|(n, has)| has.then_some(n))
    .collect();
    #[cfg(not(target_arch = "x86_64"))]
    let units: Vec<&str> = Vec::new();
    json!({
        "cpu": model,
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "vector_units": units,
    })
}

/// The JSON report: machine, settings, and per cloud the stage medians and
/// p95, points on the grid and the total relative to the first cloud's.
fn report(a: &BenchArgs, models: &[Model], clouds: &mut [BenchCloud]) -> Value {
    let mut rows = Vec::new();
    let mut first_total = [None, None];
    for c in clouds.iter_mut() {
        let mut row = serde_json::Map::new();
        row.insert("cloud".into(), c.label.clone().into());
        let m = models[c.model].metadata();
        let role = ["model", "baseline"][c.model];
        row.insert(
            "model".into(),
            json!({ "role": role, "name": m.name, "version": m.model_version }),
        );
        row.insert("points".into(), c.points.len().into());
        row.insert("points_on_grid".into(), c.points_on_grid.into());
        for (name, v) in STAGES.iter().zip(c.times.iter_mut()) {
            let (median, p95) = stats(v);
            row.insert((*name).into(), json!({ "median": median, "p95": p95 }));
            if *name == "total_ms" {
                let base = *first_total[c.model].get_or_insert(median);
                row.insert("total_vs_first".into(), (median / base).into());
            }
        }
        if !c.reference_ms.is_empty() {
            let (median, p95) = stats(&mut c.reference_ms);
            row.insert(
                "whole_graph_ms".into(),
                json!({ "median": median, "p95": p95 }),
            );
        }
        rows.push(Value::Object(row));
    }
    json!({
        "machine": machine(),
        "model": models[0].metadata().name,
        "baseline": a.baseline.as_ref().map(|p| p.display().to_string()),
        "inference_threads": a.threads,
        "spinning": a.spinning,
        "iterations": a.iterations,
        "clouds": rows,
    })
}

fn print_table(a: &BenchArgs, model: &Model, report: &Value) {
    let m = &report["machine"];
    println!(
        "model {}, {} inference threads{}, {} runs per cloud, {} ({} cores, {})",
        model.metadata().name,
        a.threads,
        if a.spinning { " (spinning)" } else { "" },
        a.iterations,
        m["cpu"].as_str().unwrap_or("unknown CPU"),
        m["cores"],
        m["vector_units"]
    );
    for row in report["clouds"].as_array().into_iter().flatten() {
        let role = row["model"]["role"].as_str().unwrap_or("model");
        println!(
            "\n{}{}: {} points, {} on the grid, total x{:.2} of the first cloud's",
            row["cloud"].as_str().unwrap_or(""),
            if role == "baseline" {
                format!(
                    " [baseline {} {}]",
                    row["model"]["name"].as_str().unwrap_or(""),
                    row["model"]["version"].as_str().unwrap_or("")
                )
            } else {
                String::new()
            },
            row["points"],
            row["points_on_grid"],
            row["total_vs_first"].as_f64().unwrap_or(f64::NAN)
        );
        println!(
            "  {:<16} {:>10} {:>10} {:>22}",
            "stage", "median ms", "p95 ms", "paper (Ryzen+RTX3060)"
        );
        let mut stages: Vec<(&str, Option<f64>)> = STAGES.iter().copied().zip(PAPER_MS).collect();
        stages.push(("whole_graph_ms", None));
        for (name, paper) in stages {
            let Some(s) = row.get(name) else { continue };
            let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
            let paper = paper.map_or("-".to_string(), |p| format!("{p:.2}"));
            println!(
                "  {:<16} {:>10.2} {:>10.2} {:>22}",
                name.trim_end_matches("_ms"),
                f("median"),
                f("p95"),
                paper
            );
        }
    }
}

//! Path queries (`cargo bench --bench path`): a 100-pose path with Spot's
//! 1.1 x 0.5 m footprint over the service's default 200 x 200 fused grid
//! (10 m at 5 cm), issue 28's target (<= 2 ms on the 2-core machine).
//!
//! * `core_check/*`: the pure check (footprints laid down and combined) over
//!   probabilities computed beforehand;
//! * `core_probability_and_check`: Spot's probabilities of every cell, then
//!   the check (the query's maths); `/comonotone`: the probabilities as the
//!   calibrated service computes them (`min_f Φ_f`, model 2.4.1);
//! * `service_check_path_fused`: `Service::check_path` on a robot's fused
//!   map of the real Ouster frame (the snapshot copy, the unknown-cell
//!   policy, the probabilities and the check: what a gRPC call costs besides
//!   its transport), under the `inferred` and the `in_view` policies, with
//!   the default calibration and (`/product`) without it;
//! * `floor_in_view_200x200`: the `in_view` policy's view of the latest
//!   scan (`core::sensor_view::floor_in_view`) over the fused grid.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Isometry3;
use std::hint::black_box;
use std::path::Path;
use unrealnet::core::feature_map::{FEATURE_COUNT, FeatureMap};
use unrealnet::core::grid::GridSpec;
use unrealnet::core::path::{Combine, Footprint, PathBounds, PathPose, PathSpec, check_path};
use unrealnet::core::profile::RobotProfile;
use unrealnet::core::sensor_view::{SensorView, floor_in_view};
use unrealnet::core::traversability::{Dependence, Risk, probabilistic, probabilistic_with};
use unrealnet::service::Service;
use unrealnet::service::cloud::ValidatedCloud;
use unrealnet::service::path_query::PathQuery;
use unrealnet::service::query::{Limits, QueryParams, Source, UnknownPolicy};

const BOUNDS: PathBounds = PathBounds {
    max_poses: 10_000,
    max_cells: 4_000_000,
    max_unsafe_cells: 1_000,
};

/// 100 poses over 4 m, turning a quarter circle (every heading exercised).
fn poses() -> Vec<PathPose> {
    (0..100)
        .map(|i| {
            let t = i as f64 / 99.0;
            let a = t * std::f64::consts::FRAC_PI_2;
            PathPose {
                x_m: 2.5 * a.sin() - 1.0,
                y_m: 2.5 * (1.0 - a.cos()) - 1.0,
                yaw_rad: a,
            }
        })
        .collect()
}

/// A dense map with plausible values (deterministic LCG), every cell measured.
fn dense_map(grid: GridSpec) -> FeatureMap {
    let n = grid.cell_count();
    let mut state = 7u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mean = (0..FEATURE_COUNT * n).map(|_| next() * 0.05).collect();
    let stddev = (0..FEATURE_COUNT * n)
        .map(|_| 0.01 + next() * 0.02)
        .collect();
    FeatureMap::new(grid, mean, Some(stddev), vec![true; n]).expect("layer sizes")
}

fn core(c: &mut Criterion) {
    let grid = GridSpec::new(10.0, 0.05).expect("grid");
    let map = dense_map(grid);
    let spot = RobotProfile::preset("spot").expect("spot");
    let [l, w] = spot.footprint_m().expect("spot's footprint");
    let spec = |combine| PathSpec {
        poses: poses(),
        footprint: Footprint::rectangle(l, w).expect("footprint"),
        risk: Risk::new(0.1).expect("risk"),
        combine,
    };
    let p = probabilistic(&map, &spot).expect("p");
    let mut g = c.benchmark_group("path_spot_100_poses_200x200");
    for combine in [Combine::WorstCell, Combine::Independent] {
        let s = spec(combine);
        g.bench_function(format!("core_check/{}", combine.name()), |b| {
            b.iter(|| check_path(&grid, black_box(&p), f32::NAN, &s, &BOUNDS).expect("check"))
        });
    }
    let s = spec(Combine::WorstCell);
    g.bench_function("core_probability_and_check", |b| {
        b.iter(|| {
            let p = probabilistic(black_box(&map), &spot).expect("p");
            check_path(&grid, &p, f32::NAN, &s, &BOUNDS).expect("check")
        })
    });
    // the probabilities as the calibrated service computes them (model 2.4.1)
    g.bench_function("core_probability_and_check/comonotone", |b| {
        b.iter(|| {
            let p = probabilistic_with(black_box(&map), &spot, Dependence::Comonotone).expect("p");
            check_path(&grid, &p, f32::NAN, &s, &BOUNDS).expect("check")
        })
    });
    g.finish();
}

fn service(c: &mut Criterion) {
    // the default (calibrated: comonotone p through the model's map), and
    // the paper's product unmapped (`model.trav_calibration = false`)
    for (calibrated, suffix) in [(true, ""), (false, "/product")] {
        service_with(c, calibrated, suffix);
    }
}

fn service_with(c: &mut Criterion, calibrated: bool, suffix: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cfg = unrealnet::config::Config::default();
    cfg.model.trav_calibration = calibrated;
    cfg.model.path = root.join("models/unrealnet-v1.onnx");
    cfg.zenoh.enabled = false;
    cfg.limits.max_points = 150_000;
    cfg.robots.entry("bench".into()).or_default().sensor_view = Some(SensorView {
        lowest_beam_deg: -22.5,
        height_above_ground_m: 0.6,
    });
    let svc = Service::from_config(cfg.into_valid().expect("config")).expect("service");
    let cloud = unrealnet::io::read_cloud(
        &root.join("../shared/data/real/ouster_os1_128_seq/frame0.bin"),
        None,
    )
    .expect("the real Ouster frame in ../shared/data/real");
    let limits = svc.config().limits.clone();
    let v = ValidatedCloud::new(
        cloud.into_xyz(),
        1,
        Some(Isometry3::identity()),
        "cloud",
        &limits,
    )
    .expect("cloud");
    let rt = tokio::runtime::Runtime::new().expect("runtime");
    rt.block_on(async { svc.ingest("bench", v).expect("ingest").await })
        .expect("worker")
        .expect("fused");
    for (policy, name) in [
        (UnknownPolicy::Inferred, "service_check_path_fused"),
        (UnknownPolicy::InView, "service_check_path_fused_in_view"),
    ] {
        let q = PathQuery::build(
            QueryParams {
                limits: Some(Limits::Profile("spot".into())),
                risk_tolerance: Some(0.1),
                unknown: Some(policy),
                ..QueryParams::default()
            },
            poses(),
            None,
            None,
            &limits,
            || Ok(Source::Fused("bench".into())),
        )
        .expect("query");
        c.bench_function(
            &format!("path_spot_100_poses_200x200/{name}{suffix}"),
            |b| b.iter(|| svc.check_path(black_box(&q)).expect("check")),
        );
    }
}

fn view(c: &mut Criterion) {
    let fused = GridSpec::new(10.0, 0.05).expect("grid");
    let scan = GridSpec::new(7.0, 0.05).expect("grid");
    let sensor = Isometry3::new(
        nalgebra::Vector3::new(0.3, -0.2, 0.6),
        nalgebra::Vector3::new(0.02, 0.05, 0.7),
    );
    let view = SensorView {
        lowest_beam_deg: -22.5,
        height_above_ground_m: 0.6,
    };
    // the scan's grid G: the sensor's position and yaw only
    let g = Isometry3::new(
        sensor.translation.vector,
        nalgebra::Vector3::new(0.0, 0.0, 0.7),
    );
    let id = Isometry3::identity();
    c.bench_function("floor_in_view_200x200", |b| {
        b.iter(|| floor_in_view(&fused, &id, black_box(&sensor), &scan, &g, &view))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = core, service, view
}
criterion_main!(benches);

//! Stable fuzzing of the protobuf paths: the messages the front-ends decode
//! from untrusted bytes (`RobotCloud`, `RobotPose` over Zenoh,
//! `TraversabilityRequest` over Zenoh and gRPC, `PredictFeaturesRequest`,
//! `SubscribeCostMapsRequest`), each decoded by prost and, where the
//! conversion is a pure function, converted (`api::convert`, pose
//! covariances included), under
//! `catch_unwind`. The mutator is the core crate's
//! (`crates/unrealnet-core/tests/fuzz/mutator.rs`); `UNREALNET_FUZZ_CASES`
//! and `UNREALNET_FUZZ_SEED` as there (default 2000 cases a message).

#[allow(dead_code)]
#[path = "../../crates/unrealnet-core/tests/fuzz/mutator.rs"]
mod mutator;

use prost::Message;
use std::panic::{AssertUnwindSafe, catch_unwind};
use unrealnet::api::{convert, pb};
use unrealnet::config::LimitsConfig;
use unrealnet::core::feature_map::Feature;

fn pose() -> pb::Pose {
    pb::Pose {
        x_m: 1.0,
        y_m: -2.0,
        z_m: 0.5,
        qx: 0.0,
        qy: 0.0,
        qz: 0.0,
        qw: 1.0,
    }
}

/// A valid pose covariance, row-major: a diagonal and one correlation.
fn covariance() -> Vec<f64> {
    let mut m = vec![0.0; 36];
    for (k, v) in [0.04, 0.04, 0.0025, 0.0012, 0.0012, 0.03]
        .into_iter()
        .enumerate()
    {
        m[k * 7] = v;
    }
    m[1] = 0.01;
    m[6] = 0.01;
    m
}

fn cloud() -> pb::PointCloud {
    pb::PointCloud {
        xyz_m: (0..60).map(|i| i as f32 * 0.1).collect(),
        stamp_ns: 1_700_000_000_000_000_000,
        frame_id: "os_sensor".into(),
    }
}

fn inline_map() -> pb::FeatureMap {
    let n = 16;
    pb::FeatureMap {
        grid: Some(pb::GridSpec {
            cell_size_m: 0.25,
            cells_per_side: 4,
            centre_x_m: 0.0,
            centre_y_m: 0.0,
        }),
        layers: Feature::ALL
            .iter()
            .map(|f| pb::FeatureLayer {
                name: f.name().into(),
                unit: String::new(),
                mean: vec![0.1; n],
                stddev: vec![0.01; n],
            })
            .collect(),
        observed: vec![1; n],
    }
}

fn limits() -> pb::RobotLimits {
    pb::RobotLimits {
        limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
    }
}

/// (message name, valid encoded seeds).
fn seeds() -> Vec<(&'static str, Vec<Vec<u8>>)> {
    vec![
        (
            "RobotCloud",
            vec![
                pb::RobotCloud {
                    robot_id: "robot1".into(),
                    cloud: Some(cloud()),
                    map_from_sensor: Some(pose()),
                    sequence: 7,
                    ..Default::default()
                }
                .encode_to_vec(),
                pb::RobotCloud {
                    robot_id: "robot1".into(),
                    cloud: Some(cloud()),
                    map_from_sensor: Some(pose()),
                    sequence: 8,
                    map_from_sensor_covariance: covariance(),
                }
                .encode_to_vec(),
            ],
        ),
        (
            "RobotPose",
            vec![
                pb::RobotPose {
                    robot_id: "robot1".into(),
                    stamp_ns: 5,
                    map_from_sensor: Some(pose()),
                    ..Default::default()
                }
                .encode_to_vec(),
                pb::RobotPose {
                    robot_id: "robot1".into(),
                    stamp_ns: 6,
                    map_from_sensor: Some(pose()),
                    map_from_sensor_covariance: covariance(),
                }
                .encode_to_vec(),
            ],
        ),
        (
            "TraversabilityRequest",
            vec![
                pb::TraversabilityRequest {
                    source: Some(pb::traversability_request::Source::InlineMap(inline_map())),
                    limits: Some(limits()),
                    method: 0,
                    risk_tolerance: 0.1,
                    encoding: 0,
                    ros_layout: false,
                    ..Default::default()
                }
                .encode_to_vec(),
                pb::TraversabilityRequest {
                    source: Some(pb::traversability_request::Source::FusedRobot(
                        "robot1".into(),
                    )),
                    limits: Some(limits()),
                    method: 1,
                    risk_tolerance: 0.2,
                    encoding: 1,
                    ros_layout: true,
                    ..Default::default()
                }
                .encode_to_vec(),
            ],
        ),
        (
            "PredictFeaturesRequest",
            vec![
                pb::PredictFeaturesRequest {
                    cloud: Some(cloud()),
                    map_from_sensor: Some(pose()),
                }
                .encode_to_vec(),
            ],
        ),
        (
            "SubscribeCostMapsRequest",
            vec![
                pb::SubscribeCostMapsRequest {
                    robot_id: "robot1".into(),
                    limits: Some(limits()),
                    method: 0,
                    risk_tolerance: 0.1,
                    encoding: 2,
                    ros_layout: false,
                    ..Default::default()
                }
                .encode_to_vec(),
            ],
        ),
    ]
}

/// Decodes `data` as `name` and converts it where that is pure; returns
/// whether it decoded (panics propagate).
fn decode(name: &str, data: &[u8], lim: &LimitsConfig) -> bool {
    match name {
        "RobotCloud" => pb::RobotCloud::decode(data)
            .map(|m| {
                if let Some(p) = &m.map_from_sensor {
                    let _ = convert::pose_from_pb(p, "map_from_sensor");
                }
                let _ = convert::pose_covariance_from_pb(&m.map_from_sensor_covariance, "c");
            })
            .is_ok(),
        "RobotPose" => pb::RobotPose::decode(data)
            .map(|m| {
                if let Some(p) = &m.map_from_sensor {
                    let _ = convert::pose_from_pb(p, "map_from_sensor");
                }
                let _ = convert::pose_covariance_from_pb(&m.map_from_sensor_covariance, "c");
            })
            .is_ok(),
        "TraversabilityRequest" => pb::TraversabilityRequest::decode(data)
            .map(|m| {
                let _ = convert::query_from_pb(&m, lim);
            })
            .is_ok(),
        "PredictFeaturesRequest" => pb::PredictFeaturesRequest::decode(data)
            .map(|m| {
                if let Some(p) = &m.map_from_sensor {
                    let _ = convert::pose_from_pb(p, "map_from_sensor");
                }
            })
            .is_ok(),
        _ => pb::SubscribeCostMapsRequest::decode(data)
            .map(|m| {
                let _ = convert::subscription_from_pb(&m);
            })
            .is_ok(),
    }
}

#[test]
fn fuzz_protobuf_paths() {
    let cases: u64 = std::env::var("UNREALNET_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000);
    let seed: u64 = std::env::var("UNREALNET_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let lim = LimitsConfig::default();
    let mut failures = Vec::new();
    for (name, corpus) in seeds() {
        for s in &corpus {
            assert!(decode(name, s, &lim), "{name} seed does not decode");
        }
        let mut decoded = 0;
        for case in 0..cases {
            let base = &corpus[case as usize % corpus.len()];
            let data = mutator::mutate(base, base, seed, case);
            match catch_unwind(AssertUnwindSafe(|| decode(name, &data, &lim))) {
                Ok(true) => decoded += 1,
                Ok(false) => {}
                Err(_) => failures.push(format!(
                    "{name}: seed {seed} case {case} panicked ({} bytes: {data:02x?})",
                    data.len()
                )),
            }
        }
        eprintln!("fuzz {name}: {cases} cases, seed {seed}, {decoded} decoded");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

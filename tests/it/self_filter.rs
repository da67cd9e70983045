//! The robot's own body is not an obstacle: a `self_filter` box around the
//! vehicle drops its returns before the model, on the ROS 2 path (the same
//! `handle` the Zenoh subscriber calls) and on the protobuf path, counted
//! per robot in `/metrics`. Driven with the real Ouster OS1-128 frames,
//! whose vehicle leaves returns 1.1 m behind and 0.5 m right of the sensor,
//! 1.5 m above the street.

use super::common::real_data;
use super::ros2_out::{put, rmw_key, service};
use super::service::metric;
use nalgebra::{Isometry3, Point3};
use std::sync::Arc;
use unrealnet::config::{Config, MountConfig, RobotConfig, SelfBox};
use unrealnet::io::read_cloud;
use unrealnet::ros::{encode, rmw};
use unrealnet::service::Service;
use unrealnet::service::query::{Limits, QueryParams, Source, TravQuery};

/// Stamp of the first frame, ns.
const T0_NS: u64 = 1_700_000_000_000_000_000;
/// The Ouster sits this high above the street (its ground ring reads
/// z = -1.9 to -2.1 m in the sensor frame), m.
const SENSOR_HEIGHT_M: f64 = 1.95;

/// The car, in its base frame (on the street under the sensor; x forward,
/// y left, z up): 4 m long, 2.2 m wide, from 0.2 m (above the street's
/// returns) to the sensor's own height.
fn car() -> SelfBox {
    SelfBox {
        min_m: [-2.5, -1.1, 0.2],
        max_m: [1.5, 1.1, SENSOR_HEIGHT_M + 0.1],
    }
}

fn base_from_sensor() -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, SENSOR_HEIGHT_M)
}

fn frame(k: usize) -> Vec<[f32; 3]> {
    read_cloud(
        &real_data(&format!("ouster_os1_128_seq/frame{k}.bin")),
        None,
    )
    .unwrap()
    .into_xyz()
}

/// Both robots carry the sensor on the car's roof; only `car` filters.
fn config() -> Config {
    let mount = MountConfig {
        translation_m: [0.0, 0.0, SENSOR_HEIGHT_M],
        rotation_rpy_deg: None,
        rotation_xyzw: None,
    };
    let robot = |self_filter| RobotConfig {
        base_from_sensor: Some(mount.clone()),
        sensor_frame: Some("os_sensor".into()),
        self_filter,
        ..Default::default()
    };
    Config {
        robots: [
            ("car".to_string(), robot(Some(vec![car()]))),
            ("car-raw".to_string(), robot(None)),
        ]
        .into(),
        ..Config::default()
    }
}

/// Odometry of the base (on the street at the origin) around `stamp_ns`,
/// then the frame as a PointCloud2 in `os_sensor`.
fn send_ros(svc: &Arc<Service>, robot: &str, points: &[[f32; 3]], stamp_ns: u64) {
    for t in [stamp_ns - 50_000_000, stamp_ns + 50_000_000] {
        let odom = encode::encode_odometry(t, "odom", "base_link", &Isometry3::identity()).unwrap();
        put(
            svc,
            &rmw_key(&format!("{robot}/odom"), &rmw::ODOMETRY),
            &odom,
        )
        .unwrap();
    }
    let cloud = encode::encode_point_cloud2(stamp_ns, "os_sensor", points).unwrap();
    put(
        svc,
        &rmw_key(&format!("{robot}/points"), &rmw::POINT_CLOUD2),
        &cloud,
    )
    .unwrap();
}

/// Cells of `robot`'s latest single-scan Spot Nav2 map (risk 0.1, the
/// default unknown policy) over the car's footprint that are lethal or
/// inscribed (>= 253).
fn blocked_on_the_car(svc: &Service, robot: &str) -> usize {
    let q = TravQuery::new(
        Source::Latest(robot.into()),
        QueryParams {
            limits: Some(Limits::Profile("spot".into())),
            risk_tolerance: Some(0.1),
            encoding: Some(unrealnet::service::query::Encoding::Nav2),
            ..Default::default()
        },
    )
    .unwrap();
    let t = svc.traversability(&q).unwrap();
    let unrealnet::service::query::Cells::Nav2(cost) = &t.cells else {
        panic!("nav2 cells expected")
    };
    let n = t.grid.cells_per_side();
    let b = car();
    let mut blocked = 0;
    for row in 0..n {
        for col in 0..n {
            let [x, y] = t.grid.cell_centre(row, col);
            // the grid's frame to the map's (= the base's: odometry identity)
            let p = t.map_from_grid * Point3::new(x, y, 0.0);
            let on_car = (b.min_m[0]..=b.max_m[0]).contains(&p.x)
                && (b.min_m[1]..=b.max_m[1]).contains(&p.y);
            let c = cost[row * n + col];
            if on_car && (253..=254).contains(&c) {
                blocked += 1;
            }
        }
    }
    blocked
}

/// `robot`'s (scans fused, scans refused, last error); zeros before its
/// first scan.
fn status(svc: &Service, robot: &str) -> (u64, u64, String) {
    svc.robots()
        .unwrap()
        .into_iter()
        .find(|s| s.robot_id == robot)
        .map_or((0, 0, String::new()), |s| {
            (s.scans_fused, s.scans_rejected, s.last_error)
        })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_self_box_around_the_car_clears_its_returns_from_the_real_ouster_frames() {
    let svc = service(config());
    let box_ = car();
    let mut dropped = 0usize;
    let mut rejected_before = 0;
    for k in 0..3 {
        let points = frame(k);
        let inside = points
            .iter()
            .filter(|p| {
                let q = base_from_sensor()
                    * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                box_.contains([q.x, q.y, q.z])
            })
            .count();
        assert!(
            inside > 0,
            "frame {k}: the car's own returns are in the box"
        );
        dropped += inside;
        let stamp = T0_NS + k as u64 * 100_000_000;
        let mut outcome = Vec::new();
        for robot in ["car", "car-raw"] {
            let before = status(&svc, robot);
            send_ros(&svc, robot, &points, stamp);
            let s2 = svc.clone();
            let seen = before.0 + before.1;
            super::service::eventually(30, "the scan", move || {
                let (f, r, _) = status(&s2, robot);
                f + r > seen
            })
            .await;
            outcome.push(status(&svc, robot));
        }
        let (raw_fused, raw_rejected, _) = outcome[1];
        assert_eq!(
            (raw_fused, raw_rejected),
            (k as u64 + 1, 0),
            "car-raw fuses every frame"
        );
        let raw = blocked_on_the_car(&svc, "car-raw");
        assert!(
            raw > 0,
            "frame {k}: without the filter the car is an obstacle"
        );
        let (fused_now, rejected, last_error) = &outcome[0];
        if *rejected > rejected_before {
            // the car's returns were the only points on the model's 7 m
            // window (the street starts 4 m out): refused, saying so; the
            // latest map stays the previous, car-free one
            assert!(
                last_error.contains("no point lies on the model's"),
                "frame {k}: {last_error}"
            );
            rejected_before = *rejected;
        }
        let filtered = blocked_on_the_car(&svc, "car");
        eprintln!(
            "frame {k}: {inside} points in the car box; blocked cells on the car: unfiltered {raw}, filtered {filtered} ({fused_now} fused, {rejected} refused)"
        );
        assert_eq!(
            filtered, 0,
            "frame {k}: with the filter nothing on the car is blocked"
        );
    }
    assert!(
        status(&svc, "car").0 >= 1,
        "at least one filtered frame fused"
    );
    assert_eq!(
        metric(
            &svc,
            "unrealnet_self_filtered_points_total",
            "robot=\"car\""
        ),
        dropped as f64,
        "every dropped point counted for its robot"
    );
    assert_eq!(
        metric(
            &svc,
            "unrealnet_self_filtered_points_total",
            "robot=\"car-raw\""
        ),
        0.0
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protobuf_clouds_are_filtered_in_the_configured_mount_and_a_cloud_all_inside_is_refused() {
    let svc = service(config());
    // a protobuf cloud's pose is the sensor's own; the boxes are in the base
    // frame, reached through the configured base_from_sensor
    let points = frame(0);
    let pose = base_from_sensor();
    let cloud = unrealnet::service::cloud::ValidatedCloud::new(
        points.clone(),
        T0_NS,
        Some(pose),
        "cloud",
        &svc.config().limits,
    )
    .unwrap();
    let o = svc.ingest("car", cloud).unwrap().await.unwrap().unwrap();
    assert_eq!(o.sequence, 1);
    let want = points
        .iter()
        .filter(|p| {
            let q = pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            car().contains([q.x, q.y, q.z])
        })
        .count();
    assert!(want > 0);
    assert_eq!(
        metric(
            &svc,
            "unrealnet_self_filtered_points_total",
            "robot=\"car\""
        ),
        want as f64
    );
    // every point on the car: refused, naming the filter, and the robot
    // keeps serving
    let on_car = vec![[-1.0f32, 0.0, -0.5]; 50];
    let cloud = unrealnet::service::cloud::ValidatedCloud::new(
        on_car,
        T0_NS + 100_000_000,
        Some(pose),
        "cloud",
        &svc.config().limits,
    )
    .unwrap();
    let e = svc
        .ingest("car", cloud)
        .unwrap()
        .await
        .unwrap()
        .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("robots.car.self_filter") && msg.contains("all 50 points"),
        "{msg}"
    );
    let cloud = unrealnet::service::cloud::ValidatedCloud::new(
        points,
        T0_NS + 200_000_000,
        Some(pose),
        "cloud",
        &svc.config().limits,
    )
    .unwrap();
    let o = svc.ingest("car", cloud).unwrap().await.unwrap().unwrap();
    assert_eq!(o.sequence, 2, "the robot goes on after a refused scan");
}

//! A pose that comes with a covariance makes the fused heights less
//! certain, the more so the further a cell lies from the sensor (height
//! error from position and attitude uncertainty, Fankhauser et al.): on the
//! protobuf path (`RobotCloud.map_from_sensor_covariance`) and on the ROS 2
//! path (`nav_msgs/Odometry` pose covariance), with the real Ouster frame.
//! Without a covariance the map is what it was.

use super::common::real_data;
use super::ros2_out::{fused, put, rmw_key, service};
use nalgebra::Isometry3;
use std::sync::Arc;
use unrealnet::config::{Config, MountConfig, RobotConfig};
use unrealnet::core::feature_map::Feature;
use unrealnet::core::pose_covariance::PoseCovariance;
use unrealnet::io::read_cloud;
use unrealnet::ros::{encode, rmw};
use unrealnet::service::Service;
use unrealnet::service::cloud::ValidatedCloud;

const T0_NS: u64 = 1_700_000_000_000_000_000;
const SENSOR_HEIGHT_M: f64 = 1.95;

fn ouster() -> Vec<[f32; 3]> {
    read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None)
        .unwrap()
        .into_xyz()
}

/// 5 cm of height, 3 cm of position and 1 degree of roll and pitch.
fn shaky() -> PoseCovariance {
    let deg = 1f64.to_radians();
    PoseCovariance::diagonal(
        [0.03 * 0.03, 0.03 * 0.03, 0.05 * 0.05],
        [deg * deg, deg * deg, 0.01],
    )
    .unwrap()
}

/// Per fused cell where both maps have an elevation: (offset from the
/// sensor [x, y] m, extra variance of `b` over `a` m²).
fn extra_variance(svc: &Service, a: &str, b: &str, sensor_xy: [f64; 2]) -> Vec<([f64; 2], f64)> {
    let (sa, sb) = (svc.fused_map(a).unwrap(), svc.fused_map(b).unwrap());
    assert_eq!(sa.map.grid(), sb.map.grid());
    let grid = sa.map.grid();
    let (va, vb) = (
        sa.map.stddev_layer(Feature::Elevation).unwrap(),
        sb.map.stddev_layer(Feature::Elevation).unwrap(),
    );
    let n = grid.cells_per_side();
    let mut out = Vec::new();
    for row in 0..n {
        for col in 0..n {
            let i = row * n + col;
            if !(va[i].is_finite() && vb[i].is_finite()) {
                continue;
            }
            let [x, y] = grid.cell_centre(row, col);
            let extra = f64::from(vb[i]).powi(2) - f64::from(va[i]).powi(2);
            out.push(([x - sensor_xy[0], y - sensor_xy[1]], extra));
        }
    }
    assert!(out.len() > 10_000, "{} cells", out.len());
    out
}

/// The extra variance is the pose's height variance at each cell: within
/// 2 % + 1e-5 m², and it grows with the distance from the sensor.
fn check_inflation(cells: &[([f64; 2], f64)], cov: &PoseCovariance) {
    let (mut near, mut far) = (Vec::new(), Vec::new());
    for &(offset, extra) in cells {
        let want = cov.height_variance_m2(offset);
        assert!(
            (extra - want).abs() <= 0.02 * want + 1e-5,
            "at {offset:?}: extra variance {extra} m², the pose gives {want} m²"
        );
        let r = offset[0].hypot(offset[1]);
        if r < 1.5 {
            near.push(extra);
        } else if r > 4.0 {
            far.push(extra);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (near, far) = (mean(&near), mean(&far));
    eprintln!("extra elevation variance: {near:.5} m² within 1.5 m, {far:.5} m² beyond 4 m");
    assert!(
        near >= 0.0025 * 0.98,
        "the height variance is there at the sensor: {near}"
    );
    assert!(
        far > 2.0 * near,
        "attitude error grows with the lever arm: {far} vs {near}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cloud_pose_covariance_inflates_the_fused_height_sigma_with_distance() {
    let svc = service(Config::default());
    let pose = Isometry3::translation(0.0, 0.0, SENSOR_HEIGHT_M);
    let limits = &svc.config().limits;
    for (robot, cov) in [("exact", None), ("shaky", Some(shaky()))] {
        let cloud = ValidatedCloud::new(ouster(), T0_NS, Some(pose), "cloud", limits)
            .unwrap()
            .with_pose_covariance(cov, "map_from_sensor_covariance")
            .unwrap();
        svc.ingest(robot, cloud).unwrap().await.unwrap().unwrap();
    }
    check_inflation(
        &extra_variance(&svc, "exact", "shaky", [0.0, 0.0]),
        &shaky(),
    );
    // the other layers are untouched: slopes do not depend on the height
    let (a, b) = (
        svc.fused_map("exact").unwrap(),
        svc.fused_map("shaky").unwrap(),
    );
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        bits(a.map.stddev_layer(Feature::Slope).unwrap())
            == bits(b.map.stddev_layer(Feature::Slope).unwrap()),
        "the slope's sigma does not depend on the pose's height error"
    );
    assert!(
        bits(a.map.layer(Feature::Elevation)) == bits(b.map.layer(Feature::Elevation)),
        "one scan: the same means"
    );
    // a covariance without a pose is refused, naming the field
    let e = ValidatedCloud::new(ouster(), T0_NS, None, "cloud", limits)
        .unwrap()
        .with_pose_covariance(Some(shaky()), "map_from_sensor_covariance")
        .unwrap_err()
        .to_string();
    assert!(e.contains("map_from_sensor_covariance"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros_odometry_covariance_inflates_the_fused_height_sigma() {
    let mount = MountConfig {
        translation_m: [0.0, 0.0, SENSOR_HEIGHT_M],
        rotation_rpy_deg: None,
        rotation_xyzw: None,
    };
    let robot = RobotConfig {
        base_from_sensor: Some(mount),
        sensor_frame: Some("os_sensor".into()),
        ..Default::default()
    };
    let svc: Arc<Service> = service(Config {
        robot_defaults: robot,
        ..Config::default()
    });
    let cov = shaky();
    for (robot, c) in [("odom-exact", [0.0; 36]), ("odom-shaky", *cov.as_array())] {
        for t in [T0_NS - 50_000_000, T0_NS + 50_000_000] {
            let odom = encode::encode_odometry_with_covariance(
                t,
                "odom",
                "base_link",
                &Isometry3::identity(),
                &c,
            )
            .unwrap();
            put(
                &svc,
                &rmw_key(&format!("{robot}/odom"), &rmw::ODOMETRY),
                &odom,
            )
            .unwrap();
        }
        let cloud = encode::encode_point_cloud2(T0_NS, "os_sensor", &ouster()).unwrap();
        put(
            &svc,
            &rmw_key(&format!("{robot}/points"), &rmw::POINT_CLOUD2),
            &cloud,
        )
        .unwrap();
        fused(&svc, robot, 1).await;
    }
    // the base's covariance, about the base's position (see process_inner)
    check_inflation(
        &extra_variance(&svc, "odom-exact", "odom-shaky", [0.0, 0.0]),
        &cov,
    );
}

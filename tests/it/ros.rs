//! ROS 2 CDR decoding and Zenoh key parsing against fixtures made by an
//! independent encoder (Python `rosbags`, see
//! `tests/fixtures/ros/make_ros_fixtures.py`).

use super::common::Rng;
use serde_json::Value;
use std::path::PathBuf;
use unrealnet::ros::keys::{
    self, KeyShape, KindRule, TopicKey, TopicKind, TopicKinds, parse_bridge, parse_key,
    parse_rmw_zenoh,
};
use unrealnet::ros::{odometry, pointcloud2};

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ros")
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(dir().join(format!("{name}.cdr"))).unwrap()
}

fn expected(name: &str) -> Value {
    let text = std::fs::read_to_string(dir().join("expected.json")).unwrap();
    let all: Value = serde_json::from_str(&text).unwrap();
    all[name].clone()
}

/// A JSON number as f32, null as NaN (JSON holds the exact f32 values).
fn f32_of(v: &Value) -> f32 {
    v.as_f64().map_or(f32::NAN, |x| x as f32)
}

fn same_f32(a: f32, b: f32) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

const CLOUDS: [&str; 5] = [
    "cloud_organised",
    "cloud_f64",
    "cloud_be",
    "cloud_be_data",
    "cloud_nan",
];

fn check_cloud(name: &str) {
    let bytes = fixture(name);
    let e = expected(name);
    assert_eq!(bytes.len() as u64, e["bytes"].as_u64().unwrap(), "{name}");
    let m = pointcloud2::decode(&bytes).unwrap_or_else(|err| panic!("{name}: {err}"));
    assert_eq!(m.stamp_ns, e["stamp_ns"].as_u64().unwrap(), "{name}");
    assert_eq!(m.frame_id, e["frame_id"].as_str().unwrap(), "{name}");
    assert_eq!(u64::from(m.height), e["height"].as_u64().unwrap(), "{name}");
    assert_eq!(u64::from(m.width), e["width"].as_u64().unwrap(), "{name}");
    assert_eq!(m.is_dense, e["is_dense"].as_bool().unwrap(), "{name}");
    let names: Vec<&str> = m.fields.iter().map(|f| f.name.as_str()).collect();
    let want: Vec<&str> = e["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(names, want, "{name}");
    let xyz = e["xyz"].as_array().unwrap();
    assert_eq!(m.cloud.len(), xyz.len(), "{name}");
    for (i, (got, want)) in m.cloud.xyz().iter().zip(xyz).enumerate() {
        for k in 0..3 {
            let w = f32_of(&want[k]);
            assert!(
                same_f32(got[k], w),
                "{name} point {i}[{k}]: {} != {w}",
                got[k]
            );
        }
    }
    match (&m.cloud.intensity(), e["intensity"].as_array()) {
        (None, None) => {}
        (Some(got), Some(want)) => {
            assert_eq!(got.len(), want.len(), "{name}");
            for (i, (g, w)) in got.iter().zip(want).enumerate() {
                assert!(same_f32(*g, f32_of(w)), "{name} intensity {i}: {g} != {w}");
            }
        }
        (got, want) => panic!("{name}: intensity {got:?} vs expected {want:?}"),
    }
    assert_eq!(
        m.nonfinite as u64,
        e["nonfinite"].as_u64().unwrap(),
        "{name}"
    );
}

#[test]
fn ros_pointcloud2_organised_with_padding() {
    check_cloud("cloud_organised");
    let m = pointcloud2::decode(&fixture("cloud_organised")).unwrap();
    assert_eq!((m.height, m.width, m.cloud.len()), (3, 4, 12));
    assert_eq!(m.nonfinite, 0);
}

#[test]
fn ros_pointcloud2_float64_xyz_uint16_intensity() {
    check_cloud("cloud_f64");
}

#[test]
fn ros_pointcloud2_big_endian_cdr_and_data() {
    check_cloud("cloud_be");
    check_cloud("cloud_be_data");
}

#[test]
fn ros_pointcloud2_nan_point_kept_and_counted() {
    check_cloud("cloud_nan");
    let mut m = pointcloud2::decode(&fixture("cloud_nan")).unwrap();
    assert_eq!((m.cloud.len(), m.nonfinite), (4, 1));
    assert!(m.cloud.xyz()[1].iter().all(|v| v.is_nan()));
    assert!(!m.is_dense);
    assert_eq!(m.cloud.remove_nonfinite(), 1);
}

fn check_pose(name: &str, iso: &nalgebra::Isometry3<f64>, e: &Value) {
    let p = f64s(&e["position"]);
    let t = iso.translation.vector;
    assert_eq!([t.x, t.y, t.z], [p[0], p[1], p[2]], "{name}");
    let q = f64s(&e["orientation_xyzw"]);
    let r = iso.rotation;
    let got = [r.i, r.j, r.k, r.w];
    for k in 0..4 {
        assert!((got[k] - q[k]).abs() < 1e-12, "{name}: {got:?} vs {q:?}");
    }
    assert!((r.norm() - 1.0).abs() < 1e-12);
}

#[test]
fn ros_odometry_little_and_big_endian() {
    for name in ["odometry", "odometry_be"] {
        let bytes = fixture(name);
        let e = expected(name);
        assert_eq!(bytes.len() as u64, e["bytes"].as_u64().unwrap());
        let o = odometry::decode_odometry(&bytes).unwrap_or_else(|err| panic!("{name}: {err}"));
        assert_eq!(o.stamp_ns, e["stamp_ns"].as_u64().unwrap(), "{name}");
        assert_eq!(o.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
        check_pose(name, &o.map_from_child, &e);
        assert_eq!(o.pose_covariance.to_vec(), f64s(&e["pose_covariance"]));
        assert_eq!(o.twist_covariance.to_vec(), f64s(&e["twist_covariance"]));
        assert_eq!(o.linear_velocity.as_slice(), f64s(&e["linear"]).as_slice());
        assert_eq!(
            o.angular_velocity.as_slice(),
            f64s(&e["angular"]).as_slice()
        );
    }
}

#[test]
fn ros_pose_stamped() {
    let e = expected("pose_stamped");
    let p = odometry::decode_pose_stamped(&fixture("pose_stamped")).unwrap();
    assert_eq!(p.stamp_ns, 42_000_000_007);
    assert_eq!(p.stamp_ns, e["stamp_ns"].as_u64().unwrap());
    assert_eq!(p.frame_id, "map");
    check_pose("pose_stamped", &p.map_from_body, &e);
}

#[test]
fn ros_pose_with_covariance_stamped_little_and_big_endian() {
    for name in [
        "pose_with_covariance_stamped",
        "pose_with_covariance_stamped_be",
    ] {
        let bytes = fixture(name);
        let e = expected(name);
        assert_eq!(bytes.len() as u64, e["bytes"].as_u64().unwrap());
        let p = odometry::decode_pose_with_covariance_stamped(&bytes)
            .unwrap_or_else(|err| panic!("{name}: {err}"));
        assert_eq!(p.stamp_ns, e["stamp_ns"].as_u64().unwrap(), "{name}");
        assert_eq!(p.frame_id, "map");
        check_pose(name, &p.map_from_body, &e);
        assert_eq!(p.pose_covariance.to_vec(), f64s(&e["pose_covariance"]));
        // read by the ROS conventions: a valid covariance, kept as sent
        let c = odometry::pose_covariance(&p.pose_covariance, "c")
            .unwrap()
            .unwrap();
        assert_eq!(c.as_array(), &p.pose_covariance);
        // a bridge key does not name the type: told apart by length
        assert_eq!(odometry::decode_pose_untyped(&bytes).unwrap(), p);
    }
    let ps = odometry::decode_pose_untyped(&fixture("pose_stamped")).unwrap();
    assert_eq!(ps.pose_covariance, [0.0; 36]);
    assert_eq!(ps.stamp_ns, 42_000_000_007);
    // the odometry fixture's covariance (0, 0.01, 0.02, ...) is not
    // symmetric: refused, naming the field
    let o = odometry::decode_odometry(&fixture("odometry")).unwrap();
    let e = odometry::pose_covariance(&o.pose_covariance, "Odometry.pose.covariance")
        .unwrap_err()
        .to_string();
    has_all(&e, &["Odometry.pose.covariance", "not symmetric"]);
}

type Decoder = fn(&[u8]) -> Result<(), unrealnet::Error>;

fn decoders() -> Vec<(&'static str, Decoder)> {
    let cloud: Decoder = |b| pointcloud2::decode(b).map(|_| ());
    let odom: Decoder = |b| odometry::decode_odometry(b).map(|_| ());
    let pose: Decoder = |b| odometry::decode_pose_stamped(b).map(|_| ());
    let pwcs: Decoder = |b| odometry::decode_pose_with_covariance_stamped(b).map(|_| ());
    let mut out: Vec<(&'static str, Decoder)> = CLOUDS.iter().map(|n| (*n, cloud)).collect();
    out.push(("odometry", odom));
    out.push(("odometry_be", odom));
    out.push(("pose_stamped", pose));
    out.push(("pose_with_covariance_stamped", pwcs));
    out.push(("pose_with_covariance_stamped_be", pwcs));
    out
}

#[test]
fn ros_every_truncation_is_an_error() {
    for (name, decode) in decoders() {
        let bytes = fixture(name);
        assert!(decode(&bytes).is_ok(), "{name}");
        for n in 0..bytes.len() {
            let err = decode(&bytes[..n]);
            assert!(err.is_err(), "{name} truncated to {n} bytes decoded");
        }
    }
    let e = pointcloud2::decode(&fixture("cloud_organised")[..100])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sensor_msgs/msg/PointCloud2") && e.contains("message has 100"),
        "{e}"
    );
}

#[test]
fn ros_mutated_bytes_never_panic() {
    let mut rng = Rng(0x5eed);
    for (name, decode) in decoders() {
        let good = fixture(name);
        for _ in 0..3000 {
            let mut b = good.clone();
            for _ in 0..1 + rng.next_u64() % 4 {
                let i = (rng.next_u64() % b.len() as u64) as usize;
                b[i] = rng.next_u64() as u8;
            }
            let _ = decode(&b);
        }
        // Also a wrong decoder for the bytes, and pure noise.
        let _ = odometry::decode_odometry(&good);
        let _ = pointcloud2::decode(&good);
        let noise: Vec<u8> = (0..good.len()).map(|_| rng.next_u64() as u8).collect();
        let _ = decode(&noise);
    }
}

fn cloud_err(name: &str) -> String {
    match pointcloud2::decode(&fixture(name)) {
        Ok(_) => panic!("{name} decoded"),
        Err(e) => e.to_string(),
    }
}

fn has_all(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "`{msg}` lacks `{p}`");
    }
}

#[test]
fn ros_wrong_encapsulation() {
    let mut b = fixture("cloud_organised");
    b[1] = 0x07;
    let e = pointcloud2::decode(&b).unwrap_err().to_string();
    has_all(
        &e,
        &["encapsulation", "0x00 0x07", "XCDR2", "CDR little-endian"],
    );
    b[0] = 0x12;
    let e = odometry::decode_odometry(&b).unwrap_err().to_string();
    has_all(&e, &["nav_msgs/msg/Odometry", "0x12 0x07"]);
}

#[test]
fn ros_pointcloud2_layout_errors_name_the_problem() {
    has_all(
        &cloud_err("bad_missing_z"),
        &["at fields:", "missing z", "[x, y, w, intensity, t]"],
    );
    has_all(
        &cloud_err("bad_data_length"),
        &["at data:", "3 * 104 = 312 bytes, got 304"],
    );
    has_all(
        &cloud_err("bad_datatype"),
        &[
            "`x`",
            "unsupported datatype 3 (INT16)",
            "FLOAT32 (7) or FLOAT64 (8)",
        ],
    );
    has_all(
        &cloud_err("bad_datatype_unknown"),
        &[
            "`intensity`",
            "unsupported datatype 13 (not a PointField datatype)",
        ],
    );
    has_all(&cloud_err("bad_count"), &["`intensity`", "count 1, got 3"]);
    has_all(
        &cloud_err("bad_offset"),
        &[
            "`intensity`",
            "within point_step 24",
            "offset 22 + 4 bytes = 26",
        ],
    );
    has_all(
        &cloud_err("bad_row_step"),
        &["at row_step:", "4 * 24 = 96, got 90"],
    );
    has_all(
        &cloud_err("bad_negative_stamp"),
        &["header.stamp", "sec = -5"],
    );
}

#[test]
fn ros_odometry_pose_errors() {
    let e = odometry::decode_odometry(&fixture("bad_quaternion"))
        .unwrap_err()
        .to_string();
    has_all(
        &e,
        &["pose.pose.orientation", "unit quaternion", "norm 2.000"],
    );
    let e = odometry::decode_odometry(&fixture("bad_position_nan"))
        .unwrap_err()
        .to_string();
    has_all(&e, &["pose.pose.position.y", "finite", "NaN"]);
}

fn key(topic: &str, robot: Option<&str>, kind: Option<TopicKind>, shape: KeyShape) -> TopicKey {
    TopicKey {
        topic: topic.to_owned(),
        robot: robot.map(str::to_owned),
        kind,
        shape,
    }
}

fn rmw(domain_id: u32, dds_type: &str, type_hash: &str) -> KeyShape {
    KeyShape::RmwZenoh {
        domain_id,
        dds_type: dds_type.to_owned(),
        type_hash: type_hash.to_owned(),
    }
}

#[test]
fn ros_keys_rmw_zenoh() {
    let hash = "RIHS01_9a4cbbd0a5c1b1e4ee9d2ad1d3ad9c2b6f1a2c3d4e5f60718293a4b5c6d7e8f9";
    let pc = "sensor_msgs::msg::dds_::PointCloud2_";
    let k = format!("0/robot1/points/{pc}/{hash}");
    assert_eq!(
        parse_rmw_zenoh(&k).unwrap(),
        key(
            "robot1/points",
            Some("robot1"),
            Some(TopicKind::Cloud),
            rmw(0, pc, hash)
        )
    );
    // Humble, another domain, a deeper topic.
    let od = "nav_msgs::msg::dds_::Odometry_";
    let k = format!("42/robot2/state/odom/{od}/TypeHashNotSupported");
    let got = parse_key(&k, None, &TopicKinds::default()).unwrap();
    assert_eq!(
        got,
        key(
            "robot2/state/odom",
            Some("robot2"),
            Some(TopicKind::Odometry),
            rmw(42, od, "TypeHashNotSupported")
        )
    );
    // No namespace; PoseStamped.
    let ps = "geometry_msgs::msg::dds_::PoseStamped_";
    let got = parse_rmw_zenoh(&format!("0/pose/{ps}/RIHS01_00")).unwrap();
    assert_eq!(got.robot, None);
    assert_eq!(got.kind, Some(TopicKind::Pose));
    // A type the service does not read, named by a rule-matching topic: the
    // type wins.
    let got = parse_key(
        "0/robot1/points/std_msgs::msg::dds_::String_/RIHS01_1",
        None,
        &TopicKinds::default(),
    )
    .unwrap();
    assert_eq!(got.kind, None);
    // Malformed.
    for bad in [
        "0/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_1",
        "x/robot1/points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_1",
        "0/robot1/points/PointCloud2/RIHS01_1",
        "0//points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_1",
    ] {
        assert!(parse_rmw_zenoh(bad).is_err(), "{bad}");
    }
    let e = parse_rmw_zenoh("0/robot1//x::y/h").unwrap_err().to_string();
    assert!(e.contains("segment 2 is empty"), "{e}");
}

#[test]
fn ros_keys_bridge() {
    let kinds = TopicKinds::default();
    assert_eq!(
        parse_key("robot1/points", None, &kinds).unwrap(),
        key(
            "robot1/points",
            Some("robot1"),
            Some(TopicKind::Cloud),
            KeyShape::Bridge
        )
    );
    let got = parse_key("points", None, &kinds).unwrap();
    assert_eq!((got.robot, got.kind), (None, Some(TopicKind::Cloud)));
    let got = parse_key("robot3/velodyne_points", None, &kinds).unwrap();
    assert_eq!(got.kind, Some(TopicKind::Cloud));
    let got = parse_key("robot3/lidar/cloud", None, &kinds).unwrap();
    assert_eq!(
        (got.robot.as_deref(), got.kind),
        (Some("robot3"), Some(TopicKind::Cloud))
    );
    assert_eq!(
        parse_key("robot3/odom", None, &kinds).unwrap().kind,
        Some(TopicKind::Odometry)
    );
    assert_eq!(
        parse_key("robot3/odometry", None, &kinds).unwrap().kind,
        Some(TopicKind::Odometry)
    );
    assert_eq!(
        parse_key("robot3/pose", None, &kinds).unwrap().kind,
        Some(TopicKind::Pose)
    );
    for topic in ["robot3/amcl_pose", "robot3/pose_with_covariance"] {
        assert_eq!(
            parse_key(topic, None, &kinds).unwrap().kind,
            Some(TopicKind::PoseWithCovariance),
            "{topic}"
        );
    }
    let got = parse_key(
        "0/robot3/amcl_pose/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
        None,
        &kinds,
    )
    .unwrap();
    assert_eq!(
        (got.robot.as_deref(), got.kind),
        (Some("robot3"), Some(TopicKind::PoseWithCovariance))
    );
    assert_eq!(
        parse_key("robot3/cmd_vel", None, &kinds).unwrap().kind,
        None
    );
    // With a prefix.
    let got = parse_bridge("fleet/robot1/points", Some("fleet/"), &kinds).unwrap();
    assert_eq!(
        got,
        key(
            "robot1/points",
            Some("robot1"),
            Some(TopicKind::Cloud),
            KeyShape::Bridge
        )
    );
    let got = parse_key("fleet/site/odom", Some("fleet/site"), &kinds).unwrap();
    assert_eq!((got.topic.as_str(), got.robot), ("odom", None));
    let e = parse_bridge("fleets/robot1/points", Some("fleet"), &kinds)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not under the configured prefix `fleet/`"),
        "{e}"
    );
    assert!(parse_bridge("fleet", Some("fleet"), &kinds).is_err());
    assert!(parse_bridge("", None, &kinds).is_err());
    // Configured rules: a full topic path, first match wins.
    let custom = TopicKinds {
        rules: vec![
            KindRule {
                pattern: "robot1/front/scan".into(),
                kind: TopicKind::Cloud,
            },
            KindRule {
                pattern: "*_pose".into(),
                kind: TopicKind::Pose,
            },
        ],
    };
    assert_eq!(custom.kind_of("/robot1/front/scan"), Some(TopicKind::Cloud));
    assert_eq!(custom.kind_of("robot2/front/scan"), None);
    assert_eq!(custom.kind_of("robot2/slam_pose"), Some(TopicKind::Pose));
    assert_eq!(custom.kind_of("robot2/points"), None);
    assert!(keys::is_rmw_zenoh_key(
        "0/a/sensor_msgs::msg::dds_::PointCloud2_/TypeHashNotSupported"
    ));
    assert!(!keys::is_rmw_zenoh_key("robot1/points"));
}

#[test]
fn ros_topic_kinds_from_config_and_type_names() {
    let kinds: TopicKinds =
        serde_json::from_str(r#"{"rules":[{"pattern":"*lidar*","kind":"cloud"}]}"#).unwrap();
    assert_eq!(kinds.kind_of("r/front_lidar"), Some(TopicKind::Cloud));
    for k in TopicKind::ALL {
        assert_eq!(TopicKind::from_dds_type(k.dds_type()), Some(k));
        assert_eq!(TopicKind::from_ros_type(k.ros_type()), Some(k));
    }
}

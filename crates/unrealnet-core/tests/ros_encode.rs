//! The ROS 2 encoders, rmw_zenoh naming and the transform tree against an
//! independent implementation: `rosbags` (tests/fixtures/ros_out/make.py)
//! serialised the same inputs and computed the type hashes.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;
use std::path::{Path, PathBuf};
use unrealnet_core::error::Error;
use unrealnet_core::ros::encode::{
    self, GridMapMsg, OccupancyGridMsg, column_major, encode_grid_map, encode_occupancy_grid,
    encode_odometry, encode_point_cloud2, encode_tf_message,
};
use unrealnet_core::ros::rmw::{self, RosType};
use unrealnet_core::ros::tf::{
    FrameTree, MAX_TRANSFORMS_PER_MESSAGE, TransformStamped, decode_tf_message,
};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/ros_out")
}

fn fixture(name: &str) -> Vec<u8> {
    let p = dir().join(format!("{name}.cdr"));
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn expected() -> Value {
    let p = dir().join("expected.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).expect("expected.json is JSON")
}

/// A float of expected.json: a string with its exact repr (JSON number
/// parsing need not round correctly), null for NaN.
fn f64_of(v: &Value) -> f64 {
    match v {
        Value::Null => f64::NAN,
        Value::String(s) => s.parse().expect("a float's repr"),
        v => v.as_f64().expect("a number"),
    }
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().expect("an array").iter().map(f64_of).collect()
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64().expect("an unsigned integer")
}

fn str_of(v: &Value) -> &str {
    v.as_str().expect("a string")
}

/// The isometry of a position and an (already unit) quaternion x, y, z, w,
/// bit for bit (no renormalisation).
fn iso(p: &[f64], q: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::new_unchecked(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

fn max_diff(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}

/// A byte-for-byte comparison with the first differing offset in the message.
fn assert_same_bytes(ours: &[u8], theirs: &[u8], what: &str) {
    if ours != theirs {
        let at = ours
            .iter()
            .zip(theirs)
            .position(|(a, b)| a != b)
            .unwrap_or(ours.len().min(theirs.len()));
        panic!(
            "{what}: {} bytes vs rosbags' {}, first difference at byte {at}",
            ours.len(),
            theirs.len()
        );
    }
}

#[test]
fn ros_encode_occupancy_grid_matches_rosbags() {
    let x = &expected()["occupancy_grid"];
    let data: Vec<i8> = x["data"]
        .as_array()
        .expect("data")
        .iter()
        .map(|v| v.as_i64().expect("int") as i8)
        .collect();
    let msg = OccupancyGridMsg {
        stamp_ns: u64_of(&x["stamp_ns"]),
        frame_id: str_of(&x["frame_id"]),
        resolution_m: f64_of(&x["resolution_m"]) as f32,
        width: u64_of(&x["width"]) as u32,
        height: u64_of(&x["height"]) as u32,
        origin: iso(
            &f64s(&x["origin_position"]),
            &f64s(&x["origin_orientation_xyzw"]),
        ),
        data: &data,
    };
    let ours = encode_occupancy_grid(&msg).unwrap();
    assert_same_bytes(&ours, &fixture("occupancy_grid"), "OccupancyGrid");
}

#[test]
fn ros_encode_grid_map_matches_rosbags() {
    let x = &expected()["grid_map"];
    let (rows, cols) = (u64_of(&x["rows"]) as u32, u64_of(&x["cols"]) as u32);
    let names: Vec<&str> = x["layer_order"]
        .as_array()
        .expect("layer_order")
        .iter()
        .map(str_of)
        .collect();
    let data: Vec<Vec<f32>> = names
        .iter()
        .map(|n| {
            let row_major: Vec<f32> = x["layers"][n]
                .as_array()
                .expect("rows")
                .iter()
                .flat_map(|row| f64s(row).into_iter().map(|v| v as f32))
                .collect();
            column_major(&row_major, rows, cols)
        })
        .collect();
    assert!(data[1].iter().any(|v| v.is_nan()), "the fixture has a NaN");
    let layers: Vec<(&str, &[f32])> = names
        .iter()
        .zip(&data)
        .map(|(n, d)| (*n, d.as_slice()))
        .collect();
    let basic: Vec<&str> = x["basic_layers"]
        .as_array()
        .expect("basic_layers")
        .iter()
        .map(str_of)
        .collect();
    let msg = GridMapMsg {
        stamp_ns: u64_of(&x["stamp_ns"]),
        frame_id: str_of(&x["frame_id"]),
        resolution_m: f64_of(&x["resolution_m"]),
        length_x_m: f64_of(&x["length_x_m"]),
        length_y_m: f64_of(&x["length_y_m"]),
        pose: iso(&f64s(&x["position"]), &[0.0, 0.0, 0.0, 1.0]),
        layers: &layers,
        rows,
        cols,
        basic_layers: &basic,
        outer_start_index: u64_of(&x["outer_start_index"]) as u16,
        inner_start_index: u64_of(&x["inner_start_index"]) as u16,
    };
    let ours = encode_grid_map(&msg).unwrap();
    assert_same_bytes(&ours, &fixture("grid_map"), "GridMap");
}

#[test]
fn ros_encode_point_cloud2_matches_rosbags() {
    let x = &expected()["point_cloud2"];
    let xyz: Vec<[f32; 3]> = x["xyz"]
        .as_array()
        .expect("xyz")
        .iter()
        .map(|p| {
            let v = f64s(p);
            [v[0] as f32, v[1] as f32, v[2] as f32]
        })
        .collect();
    let ours = encode_point_cloud2(u64_of(&x["stamp_ns"]), str_of(&x["frame_id"]), &xyz).unwrap();
    assert_same_bytes(&ours, &fixture("point_cloud2"), "PointCloud2");
    let back = unrealnet_core::ros::pointcloud2::decode(&ours).unwrap();
    assert_eq!(back.cloud.xyz(), xyz);
}

#[test]
fn ros_encode_odometry_matches_rosbags() {
    let x = &expected()["odometry"];
    let pose = iso(&f64s(&x["position"]), &f64s(&x["orientation_xyzw"]));
    let ours = encode_odometry(
        u64_of(&x["stamp_ns"]),
        str_of(&x["frame_id"]),
        str_of(&x["child_frame_id"]),
        &pose,
    )
    .unwrap();
    assert_same_bytes(&ours, &fixture("odometry"), "Odometry");
}

/// The fixture's transforms, frame ids as sent (not normalised).
fn fixture_transforms() -> Vec<TransformStamped> {
    expected()["tf_message"]["transforms"]
        .as_array()
        .expect("transforms")
        .iter()
        .map(|t| TransformStamped {
            stamp_ns: u64_of(&t["stamp_ns"]),
            parent_frame: str_of(&t["parent"]).to_owned(),
            child_frame: str_of(&t["child"]).to_owned(),
            parent_from_child: iso(&f64s(&t["translation"]), &f64s(&t["rotation_xyzw"])),
        })
        .collect()
}

#[test]
fn ros_encode_tf_message_matches_rosbags() {
    let ours = encode_tf_message(&fixture_transforms()).unwrap();
    assert_same_bytes(&ours, &fixture("tf_message"), "TFMessage");
}

#[test]
fn ros_rmw_hashes_match_rosbags() {
    let x = expected();
    assert_eq!(
        str_of(&x["rihs01_std_msgs_string"]),
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    let hashes = x["rihs01"].as_object().expect("rihs01");
    assert_eq!(hashes.len(), rmw::ALL_TYPES.len());
    for ty in rmw::ALL_TYPES {
        assert_eq!(
            hashes.get(ty.ros_name).map(str_of),
            Some(ty.rihs01),
            "{}",
            ty.ros_name
        );
        // dds name: pkg::msg::dds_::Type_
        let (pkg, name) = ty.ros_name.split_once("/msg/").expect("pkg/msg/Type");
        assert_eq!(ty.dds_name, format!("{pkg}::msg::dds_::{name}_"));
    }
    assert_eq!(rmw::OCCUPANCY_GRID.ros_name, encode::OCCUPANCY_GRID_TYPE);
    assert_eq!(rmw::GRID_MAP.ros_name, encode::GRID_MAP_TYPE);
}

#[test]
fn ros_tf_decodes_the_rosbags_fixture() {
    let got = decode_tf_message(&fixture("tf_message")).unwrap();
    let sent = fixture_transforms();
    assert_eq!(got.len(), 2);
    // tf2's leading slash is stripped.
    assert_eq!(sent[0].parent_frame, "/base_link");
    assert_eq!(got[0].parent_frame, "base_link");
    assert_eq!(got[0].child_frame, "torso");
    assert_eq!(got[1].parent_frame, "torso");
    assert_eq!(got[1].child_frame, "lidar_mount");
    for (g, s) in got.iter().zip(&sent) {
        assert_eq!(g.stamp_ns, s.stamp_ns);
        assert!(max_diff(&g.parent_from_child, &s.parent_from_child) < 1e-12);
    }
}

/// A rotation matrix about z (yaw) or y (pitch), by hand.
fn rz(a: f64) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(a.cos(), -a.sin(), 0.0, a.sin(), a.cos(), 0.0, 0.0, 0.0, 1.0)
}

fn ry(a: f64) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(a.cos(), 0.0, a.sin(), 0.0, 1.0, 0.0, -a.sin(), 0.0, a.cos())
}

/// A 4x4 rigid transform from a rotation matrix and a translation.
fn homogeneous(r: nalgebra::Matrix3<f64>, t: [f64; 3]) -> nalgebra::Matrix4<f64> {
    let mut m = nalgebra::Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = t[0];
    m[(1, 3)] = t[1];
    m[(2, 3)] = t[2];
    m
}

fn tf(parent: &str, child: &str, iso: Isometry3<f64>) -> TransformStamped {
    TransformStamped {
        stamp_ns: 1,
        parent_frame: parent.into(),
        child_frame: child.into(),
        parent_from_child: iso,
    }
}

#[test]
fn ros_tf_tree_composes_a_three_level_chain() {
    let mut tree = FrameTree::new(16);
    for t in decode_tf_message(&fixture("tf_message")).unwrap() {
        tree.insert(&t).unwrap();
    }
    // odom -> base_link above the fixture's base_link -> torso -> lidar_mount,
    // and a camera beside the lidar.
    let odom_from_base = Isometry3::new(Vector3::new(5.0, -1.0, 0.0), Vector3::z() * 0.5);
    tree.insert(&tf("odom", "base_link", odom_from_base))
        .unwrap();
    let torso_from_camera = Isometry3::new(Vector3::new(0.1, 0.0, 0.0), Vector3::x() * 0.3);
    tree.insert(&tf("torso", "camera", torso_from_camera))
        .unwrap();
    assert_eq!(tree.len(), 5);
    assert_eq!(
        tree.frames(),
        ["base_link", "camera", "lidar_mount", "odom", "torso"]
    );

    // By hand: base_from_torso lifts 0.25 m; torso_from_lidar is
    // Rz(90°) Ry(10°) then (0.3, -0.05, 0.2).
    let base_from_torso = homogeneous(nalgebra::Matrix3::identity(), [0.0, 0.0, 0.25]);
    let torso_from_lidar = homogeneous(
        rz(90f64.to_radians()) * ry(10f64.to_radians()),
        [0.3, -0.05, 0.2],
    );
    let base_from_lidar = base_from_torso * torso_from_lidar;
    let got = tree.lookup("base_link", "lidar_mount").unwrap();
    assert!((got.to_homogeneous() - base_from_lidar).abs().max() < 1e-9);
    // A point 1 m ahead of the lidar: Ry(10°) tilts it down, Rz(90°) turns it
    // to +y.
    let (s, c) = 10f64.to_radians().sin_cos();
    let p = got * Point3::new(1.0, 0.0, 0.0);
    assert!(
        (p - Point3::new(0.3, c - 0.05, 0.45 - s)).norm() < 1e-9,
        "{p}"
    );
    // The other way round, with a leading slash.
    let back = tree.lookup("/lidar_mount", "base_link").unwrap();
    assert!(
        (back.to_homogeneous() - base_from_lidar.try_inverse().unwrap())
            .abs()
            .max()
            < 1e-9
    );
    // Through the root.
    let want = odom_from_base.to_homogeneous() * base_from_lidar;
    let got = tree.lookup("odom", "lidar_mount").unwrap();
    assert!((got.to_homogeneous() - want).abs().max() < 1e-9);
    // Siblings: camera_from_lidar = camera_from_torso * torso_from_lidar.
    let want = torso_from_camera.inverse().to_homogeneous() * torso_from_lidar;
    let got = tree.lookup("camera", "lidar_mount").unwrap();
    assert!((got.to_homogeneous() - want).abs().max() < 1e-9);
    // Same frame, known or not.
    assert_eq!(
        tree.lookup("torso", "torso").unwrap(),
        Isometry3::identity()
    );
    assert_eq!(tree.lookup("x", "/x").unwrap(), Isometry3::identity());
}

#[test]
fn ros_tf_tree_errors_name_the_frames() {
    let mut tree = FrameTree::new(8);
    tree.insert(&tf("base_link", "torso", Isometry3::identity()))
        .unwrap();
    tree.insert(&tf("torso", "lidar_mount", Isometry3::identity()))
        .unwrap();
    tree.insert(&tf("map", "dock", Isometry3::identity()))
        .unwrap();

    // No chain: an unknown frame, then two known but disconnected ones.
    let e = tree.lookup("base_link", "velodyne").unwrap_err();
    assert!(matches!(e, Error::InvalidArgument { ref field, .. } if field == "frame_id"));
    let e = e.to_string();
    assert!(
        e.contains("no transform chain from `velodyne` to `base_link`"),
        "{e}"
    );
    assert!(e.contains("`velodyne` is not a known frame"), "{e}");
    assert!(
        e.contains("known frames: `base_link`, `dock`, `lidar_mount`, `map`, `torso`"),
        "{e}"
    );
    let e = tree.lookup("dock", "lidar_mount").unwrap_err().to_string();
    assert!(
        e.contains("from `lidar_mount` to `dock`; known frames"),
        "{e}"
    );

    // A cycle: base_link under lidar_mount, which descends from base_link.
    let e = tree
        .insert(&tf("lidar_mount", "base_link", Isometry3::identity()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`lidar_mount` -> `base_link` would make a cycle"),
        "{e}"
    );
    assert!(e.contains("`base_link` -> `torso` -> `lidar_mount`"), "{e}");
    // A frame its own parent.
    let e = tree
        .insert(&tf("torso", "torso", Isometry3::identity()))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`torso` cannot be its own parent"), "{e}");
    // The tree is unchanged.
    assert_eq!(tree.parent("base_link"), None);
    assert!(tree.lookup("base_link", "lidar_mount").is_ok());

    // Too many frames, and the error list of a big tree is capped.
    let mut big = FrameTree::new(20);
    for i in 0..19 {
        big.insert(&tf("root", &format!("f{i:02}"), Isometry3::identity()))
            .unwrap();
    }
    assert_eq!(big.len(), 20);
    let e = big
        .insert(&tf("f18", "f19", Isometry3::identity()))
        .unwrap_err();
    assert!(matches!(e, Error::ResourceExhausted { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("`f18` -> `f19` would make 21 frames, the limit is 20"),
        "{e}"
    );
    let e = big.lookup("root", "nowhere").unwrap_err().to_string();
    assert!(e.contains("and 4 more"), "{e}");
}

#[test]
fn ros_rmw_keys_tokens_and_attachment() {
    let zid = "a1b2c3d4e5f60718293a4b5c6d7e8f90";
    let occ = rmw::OCCUPANCY_GRID;
    assert_eq!(
        rmw::data_key(0, "/rosbot/traversability/occupancy", &occ),
        "0/rosbot/traversability/occupancy/nav_msgs::msg::dds_::OccupancyGrid_/\
         RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7"
    );
    assert_eq!(
        rmw::data_key(7, "rosbot/traversability/grid_map", &rmw::GRID_MAP),
        format!(
            "7/rosbot/traversability/grid_map/grid_map_msgs::msg::dds_::GridMap_/{}",
            rmw::GRID_MAP.rihs01
        )
    );
    assert_eq!(rmw::mangle("/rosbot/a/b"), "%rosbot%a%b");
    assert_eq!(
        rmw::node_token(0, zid, "unrealnet"),
        "@ros2_lv/0/a1b2c3d4e5f60718293a4b5c6d7e8f90/0/0/NN/%/%/unrealnet"
    );
    let want = "@ros2_lv/0/a1b2c3d4e5f60718293a4b5c6d7e8f90/0/3/MP/%/%/unrealnet/\
                %rosbot%traversability%occupancy/nav_msgs::msg::dds_::OccupancyGrid_/\
                RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7/\
                ::,:,:,:,,";
    let node = rmw::RmwNode {
        domain_id: 0,
        zid,
        node_id: 0,
        node_name: "unrealnet",
    };
    for topic in [
        "/rosbot/traversability/occupancy",
        "rosbot/traversability/occupancy",
    ] {
        assert_eq!(
            rmw::publisher_token(&node, 3, topic, &occ, rmw::DEFAULT_QOS),
            want
        );
    }
    // Latched: durability TRANSIENT_LOCAL (1), depth 1, the rest defaults;
    // rmw_zenoh's keyexpr_to_qos splits on `:` and then `,`.
    let latched = rmw::publisher_token(
        &node,
        3,
        "/rosbot/traversability/occupancy",
        &occ,
        rmw::TRANSIENT_LOCAL_QOS,
    );
    let qos = latched.rsplit('/').next().unwrap();
    let parts: Vec<&str> = qos.split(':').collect();
    assert_eq!(parts, ["", "1", ",1", ",", ",", ",,"], "{latched}");
    assert_eq!(
        latched.strip_suffix(qos),
        want.strip_suffix(rmw::DEFAULT_QOS)
    );
    // The data key parses back, kind included.
    let k = unrealnet_core::ros::keys::parse_rmw_zenoh(&rmw::data_key(0, "r/tf", &rmw::TF_MESSAGE))
        .unwrap();
    assert_eq!(
        k.kind,
        Some(unrealnet_core::ros::keys::TopicKind::Transforms)
    );
    assert_eq!(
        RosType::of_kind(unrealnet_core::ros::keys::TopicKind::Transforms),
        rmw::TF_MESSAGE
    );

    let gid = rmw::gid_of(want);
    assert_eq!(gid, rmw::gid_of(&String::from(want)), "stable");
    assert_ne!(gid, rmw::gid_of(&rmw::node_token(0, zid, "unrealnet")));
    let a = rmw::attachment(1, 1_700_000_000_123_456_789, gid);
    assert_eq!(a.len(), 33);
    assert_eq!(a[16], 0x10);
    assert_eq!(a[..8], 1i64.to_le_bytes());
    assert_eq!(a[8..16], 1_700_000_000_123_456_789i64.to_le_bytes());
    assert_eq!(a[17..], gid);
    assert_eq!(
        rmw::parse_attachment(&a).unwrap(),
        (1, 1_700_000_000_123_456_789, gid)
    );
    assert!(rmw::parse_attachment(&[]).is_err());
    assert!(rmw::parse_attachment(&[0; 34]).is_err());
}

#[test]
fn ros_tf_hostile_inputs_are_errors() {
    let good = fixture("tf_message");
    // Every truncation.
    for n in 0..good.len() {
        assert!(
            decode_tf_message(&good[..n]).is_err(),
            "prefix of {n} bytes"
        );
    }
    // A count the payload cannot hold.
    let mut p = good.clone();
    p[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = decode_tf_message(&p).unwrap_err().to_string();
    assert!(e.contains("transforms length"), "{e}");
    // A count over the limit, with every transform present.
    let many: Vec<TransformStamped> = (0..=MAX_TRANSFORMS_PER_MESSAGE)
        .map(|i| tf("base_link", &format!("f{i}"), Isometry3::identity()))
        .collect();
    let p = encode_tf_message(&many).unwrap();
    let e = decode_tf_message(&p).unwrap_err().to_string();
    assert!(e.contains("at most 1024 transforms, got 1025"), "{e}");
    assert_eq!(
        decode_tf_message(&encode_tf_message(&many[..MAX_TRANSFORMS_PER_MESSAGE]).unwrap())
            .unwrap()
            .len(),
        MAX_TRANSFORMS_PER_MESSAGE
    );
    // A NaN quaternion, a quaternion of norm 2 and an infinite translation.
    let bad = |q: Quaternion<f64>, t: Vector3<f64>| {
        let iso = Isometry3::from_parts(t.into(), UnitQuaternion::new_unchecked(q));
        let p = encode_tf_message(&[tf("a", "b", iso)]).unwrap();
        decode_tf_message(&p).unwrap_err().to_string()
    };
    let e = bad(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0), Vector3::zeros());
    assert!(e.contains("transforms[0].transform.rotation.w"), "{e}");
    assert!(e.contains("a finite number, got NaN"), "{e}");
    let e = bad(Quaternion::new(2.0, 0.0, 0.0, 0.0), Vector3::zeros());
    assert!(e.contains("a unit quaternion"), "{e}");
    let e = bad(
        Quaternion::identity(),
        Vector3::new(0.0, f64::INFINITY, 0.0),
    );
    assert!(e.contains("translation.y"), "{e}");
    // Not CDR at all.
    assert!(decode_tf_message(&[0x00, 0x07, 0, 0]).is_err());
}

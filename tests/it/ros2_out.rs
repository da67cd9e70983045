//! ROS 2 robots: the sensor's mount (extrinsics from /tf_static or the
//! config), odometry interpolated at the cloud's stamp, and the maps coming
//! back as rmw_zenoh publications (OccupancyGrid, GridMap). The messages
//! sent here are built with the core's encoders, which are byte-checked
//! against the Python `rosbags` package (crates/unrealnet-core/tests/ros_encode.rs);
//! clients/python/tests/test_ros2.py drives the same paths with rosbags
//! itself.

use super::service::{eventually, free_port, metric, test_config, zenoh_peer};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use std::sync::Arc;
use std::time::Duration;
use unrealnet::api::zenoh_ros::handle;
use unrealnet::config::{Config, MountConfig, RobotConfig};
use unrealnet::core::feature_map::Feature;
use unrealnet::ros::keys::TopicKinds;
use unrealnet::ros::tf::TransformStamped;
use unrealnet::ros::{encode, rmw};
use unrealnet::service::Service;
use unrealnet::service::sender::Sender;
use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};

/// Stamp of the first cloud, ns.
const T0_NS: u64 = 1_700_000_000_000_000_000;
/// The base stands this high above the ground (z = 0), m.
const BASE_HEIGHT_M: f64 = 0.55;

/// The lidar's mount of issue 16: 0.3 m forward, 0.2 m up, pitched 10
/// degrees down.
fn mount() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.3, 0.0, 0.2),
        UnitQuaternion::from_euler_angles(0.0, 10f64.to_radians(), 0.0),
    )
}

fn map_from_base() -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, BASE_HEIGHT_M)
}

/// Flat ground at z = 0 (0.03 m lattice within 3.5 m of the base, a box
/// 0.3 m high 1.5 m ahead), in the frame `map_from_frame` puts it in.
fn ground_in(map_from_frame: &Isometry3<f64>) -> Vec<[f32; 3]> {
    let frame_from_map = map_from_frame.inverse();
    let mut pts = Vec::new();
    let n = (3.5f64 / 0.03) as i32;
    for i in -n..=n {
        for j in -n..=n {
            let (x, y) = (f64::from(i) * 0.03, f64::from(j) * 0.03);
            if x * x + y * y > 3.5 * 3.5 {
                continue;
            }
            let z = if (x - 1.5).abs() < 0.25 && y.abs() < 0.25 {
                0.3
            } else {
                0.0
            };
            let p = frame_from_map * Point3::new(x, y, z);
            pts.push([p.x as f32, p.y as f32, p.z as f32]);
        }
    }
    pts
}

pub fn service(config: Config) -> Arc<Service> {
    let mut c = config;
    c.model.path = test_config(None).model.path.clone();
    c.limits.max_points = 150_000;
    c.zenoh.enabled = false;
    Service::from_config(c.into_valid().unwrap()).unwrap()
}

pub fn put(svc: &Arc<Service>, key: &str, payload: &[u8]) -> unrealnet::Result<Option<String>> {
    handle(svc, &Sender::Local, key, payload, &TopicKinds::default())
}

pub fn rmw_key(topic: &str, ty: &rmw::RosType) -> String {
    rmw::data_key(0, topic, ty)
}

/// Odometry of `robot`'s base 50 ms before and after `stamp_ns`, then its
/// cloud in `frame` (the lidar seen from `map_from_frame`).
async fn send_scan(
    svc: &Arc<Service>,
    robot: &str,
    frame: &str,
    map_from_frame: &Isometry3<f64>,
    stamp_ns: u64,
) -> unrealnet::Result<()> {
    for t in [stamp_ns - 50_000_000, stamp_ns + 50_000_000] {
        let odom = encode::encode_odometry(t, "odom", "base_link", &map_from_base()).unwrap();
        put(
            svc,
            &rmw_key(&format!("{robot}/odom"), &rmw::ODOMETRY),
            &odom,
        )?;
    }
    let cloud = encode::encode_point_cloud2(stamp_ns, frame, &ground_in(map_from_frame)).unwrap();
    put(
        svc,
        &rmw_key(&format!("{robot}/points"), &rmw::POINT_CLOUD2),
        &cloud,
    )?;
    Ok(())
}

/// The fused elevation near the robot: (median height, front minus back
/// mean height over 1..2.5 m either side of the sensor).
fn ground_shape(svc: &Service, robot: &str) -> (f32, f32) {
    let snap = svc.fused_map(robot).unwrap();
    let grid = snap.map.grid();
    let elevation = snap.map.layer(Feature::Elevation);
    let n = grid.cells_per_side();
    let (mut all, mut front, mut back) = (Vec::new(), Vec::new(), Vec::new());
    for row in 0..n {
        for col in 0..n {
            let v = elevation[row * n + col];
            let [x, y] = grid.cell_centre(row, col);
            let dx = x - 0.3;
            // the box and the cells right under the sensor are left out
            if !v.is_finite() || y.abs() > 1.5 || (dx - 1.2).abs() < 0.5 {
                continue;
            }
            if dx.hypot(y) < 2.5 {
                all.push(v);
            }
            if (1.0..2.5).contains(&dx) {
                front.push(v);
            } else if (-2.5..-1.0).contains(&dx) {
                back.push(v);
            }
        }
    }
    assert!(
        all.len() > 500 && front.len() > 50 && back.len() > 50,
        "{} cells",
        all.len()
    );
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    (super::common::median(all), mean(&front) - mean(&back))
}

/// Flat and at its height: within 0.1 m of z = 0 and of level over 3 m.
/// The shipped model reads this ground about 0.08 m high with the mount
/// (its own bias, docs/results.md); without the mount the ground comes out
/// 0.13 m low and 0.6 m higher in front than behind.
fn flat_and_level((height, tilt): (f32, f32)) -> bool {
    height.abs() < 0.1 && tilt.abs() < 0.1
}

pub async fn fused(svc: &Arc<Service>, robot: &str, scans: u64) {
    let s2 = svc.clone();
    let id = robot.to_string();
    eventually(60, &format!("{robot} fused {scans}"), move || {
        s2.robots()
            .unwrap()
            .iter()
            .any(|s| s.robot_id == id && s.scans_fused >= scans)
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ground_is_flat_and_at_its_height_only_with_the_sensor_mount() {
    let svc = service(Config {
        robots: [(
            "cfgbot".to_string(),
            RobotConfig {
                base_from_sensor: Some(MountConfig {
                    translation_m: [0.3, 0.0, 0.2],
                    rotation_rpy_deg: Some([0.0, 10.0, 0.0]),
                    rotation_xyzw: None,
                }),
                sensor_frame: Some("lidar".into()),
                ..Default::default()
            },
        )]
        .into(),
        ..Config::default()
    });
    let map_from_lidar = map_from_base() * mount();

    // 1. the mount from the robot's own /tf_static
    let tf = encode::encode_tf_message(&[TransformStamped {
        stamp_ns: T0_NS,
        parent_frame: "base_link".into(),
        child_frame: "lidar".into(),
        parent_from_child: mount(),
    }])
    .unwrap();
    put(&svc, &rmw_key("tfbot/tf_static", &rmw::TF_MESSAGE), &tf).unwrap();
    // 2. the mount from [robots.cfgbot]
    // 3. the same clouds taken as the base's own (what the service did
    //    before: odometry as the sensor's pose)
    for (robot, frame) in [
        ("tfbot", "lidar"),
        ("cfgbot", "lidar"),
        ("nomount", "base_link"),
    ] {
        for k in 0..3u64 {
            send_scan(&svc, robot, frame, &map_from_lidar, T0_NS + k * 100_000_000)
                .await
                .unwrap();
            fused(&svc, robot, k + 1).await;
        }
    }
    let with_tf = ground_shape(&svc, "tfbot");
    let with_config = ground_shape(&svc, "cfgbot");
    let without = ground_shape(&svc, "nomount");
    eprintln!(
        "ground (median height m, front-back m): tf {with_tf:?} config {with_config:?} without mount {without:?}"
    );
    assert!(flat_and_level(with_tf), "with /tf_static: {with_tf:?}");
    assert!(
        flat_and_level(with_config),
        "with the config: {with_config:?}"
    );
    assert!(
        !flat_and_level(without),
        "without the mount the ground is off: {without:?}"
    );
    // the pose used is map_from_base * base_from_sensor
    let status = svc.robots().unwrap();
    let tfbot = status.iter().find(|s| s.robot_id == "tfbot").unwrap();
    let t = map_from_lidar.translation.vector;
    for (k, want) in [t.x, t.y, t.z].into_iter().enumerate() {
        assert!(
            (tfbot.map_from_sensor[k] - want).abs() < 1e-9,
            "{:?}",
            tfbot.map_from_sensor
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cloud_in_a_frame_with_no_transform_is_refused_naming_the_frames() {
    let svc = service(Config::default());
    let err = send_scan(&svc, "lost", "os_sensor", &mount(), T0_NS)
        .await
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("`base_link`") && err.contains("`os_sensor`"),
        "{err}"
    );
    let s = svc.robots().unwrap();
    let lost = s.iter().find(|s| s.robot_id == "lost").unwrap();
    assert_eq!((lost.scans_fused, lost.scans_rejected), (0, 1));
    assert!(lost.last_error.contains("os_sensor"), "{}", lost.last_error);
    assert!(
        svc.metrics
            .encode()
            .contains("unrealnet_ros_unknown_frame_total{robot=\"lost\"} 1"),
    );
    // a transform for another frame does not help; one for this frame does
    let tf = |child: &str| {
        encode::encode_tf_message(&[TransformStamped {
            stamp_ns: T0_NS,
            parent_frame: "base_link".into(),
            child_frame: child.into(),
            parent_from_child: mount(),
        }])
        .unwrap()
    };
    put(
        &svc,
        &rmw_key("lost/tf_static", &rmw::TF_MESSAGE),
        &tf("imu"),
    )
    .unwrap();
    let err = send_scan(&svc, "lost", "os_sensor", &mount(), T0_NS + 100_000_000)
        .await
        .unwrap_err()
        .to_string();
    assert!(err.contains("imu"), "known frames are listed: {err}");
    // a message with one bad transform is refused whole: the good one in
    // it (this sensor's mount) is not kept
    let bad = TransformStamped {
        stamp_ns: T0_NS,
        parent_frame: "imu".into(),
        child_frame: "imu".into(),
        parent_from_child: mount(),
    };
    let mut good = bad.clone();
    (good.parent_frame, good.child_frame) = ("base_link".into(), "os_sensor".into());
    let mixed = encode::encode_tf_message(&[good, bad]).unwrap();
    let err = put(&svc, &rmw_key("lost/tf_static", &rmw::TF_MESSAGE), &mixed)
        .unwrap_err()
        .to_string();
    assert!(err.contains("`imu` cannot be its own parent"), "{err}");
    let err = send_scan(&svc, "lost", "os_sensor", &mount(), T0_NS + 150_000_000)
        .await
        .unwrap_err()
        .to_string();
    assert!(err.contains("`os_sensor`"), "{err}");
    put(
        &svc,
        &rmw_key("lost/tf_static", &rmw::TF_MESSAGE),
        &tf("os_sensor"),
    )
    .unwrap();
    send_scan(&svc, "lost", "os_sensor", &mount(), T0_NS + 200_000_000)
        .await
        .unwrap();
    fused(&svc, "lost", 1).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn odometry_is_interpolated_at_the_clouds_stamp() {
    let svc = service(Config::default());
    let at = |x: f64, yaw_deg: f64| {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, BASE_HEIGHT_M),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
        )
    };
    for (t, pose) in [(T0_NS, at(0.0, 0.0)), (T0_NS + 100_000_000, at(1.0, 90.0))] {
        let odom = encode::encode_odometry(t, "odom", "base_link", &pose).unwrap();
        put(&svc, &rmw_key("walker/odom", &rmw::ODOMETRY), &odom).unwrap();
    }
    // 25 ms after the first message: a quarter of the way
    let cloud =
        encode::encode_point_cloud2(T0_NS + 25_000_000, "base_link", &ground_in(&at(0.25, 22.5)))
            .unwrap();
    put(&svc, &rmw_key("walker/points", &rmw::POINT_CLOUD2), &cloud).unwrap();
    fused(&svc, "walker", 1).await;
    let s = svc.robots().unwrap();
    let p = &s
        .iter()
        .find(|s| s.robot_id == "walker")
        .unwrap()
        .map_from_sensor;
    let got = Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(p[6], p[3], p[4], p[5])),
    );
    let want = at(0.25, 22.5);
    assert!(
        (got.translation.vector - want.translation.vector).norm() < 1e-9,
        "{got}"
    );
    assert!(got.rotation.angle_to(&want.rotation) < 1e-9, "{got}");
    // past the newest message by more than fusion.max_pose_age_ms: refused
    let late =
        encode::encode_point_cloud2(T0_NS + 400_000_000, "base_link", &[[1.0, 0.0, 0.0]]).unwrap();
    let err = put(&svc, &rmw_key("walker/points", &rmw::POINT_CLOUD2), &late);
    // the refusal happens in the robot's worker: seen as a rejected scan
    assert!(err.is_ok());
    let s2 = svc.clone();
    eventually(30, "late cloud refused", move || {
        s2.robots().unwrap().iter().any(|s| {
            s.robot_id == "walker"
                && s.scans_rejected == 1
                && s.last_error.contains("max_pose_age_ms")
        })
    })
    .await;
}

/// The first sample a transient-local subscriber on `key` gets, declared
/// as rmw_zenoh_cpp declares a reliable TRANSIENT_LOCAL subscription of
/// depth 1 (history with late-publisher detection, heartbeat recovery,
/// subscriber detection); `None` after `wait`.
pub(super) async fn latched_sample(
    session: &zenoh::Session,
    key: &str,
    wait: Duration,
) -> Option<zenoh::sample::Sample> {
    let sub = session
        .declare_subscriber(key.to_string())
        .history(
            HistoryConfig::default()
                .detect_late_publishers()
                .max_samples(1),
        )
        .recovery(RecoveryConfig::default().heartbeat())
        .subscriber_detection()
        .query_timeout(wait)
        .await
        .unwrap();
    tokio::time::timeout(wait, sub.recv_async())
        .await
        .ok()?
        .ok()
}

/// `unrealnet_ros_published_total{kind}`: the ROS 2 maps of that kind the
/// service has sent.
fn published(svc: &Service, kind: &str) -> f64 {
    metric(
        svc,
        "unrealnet_ros_published_total",
        &format!("kind=\"{kind}\""),
    )
}

/// The next sample of `s`, within 60 s.
async fn recv(
    s: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> zenoh::sample::Sample {
    tokio::time::timeout(Duration::from_secs(60), s.recv_async())
        .await
        .expect("no publication within 60 s")
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_come_back_as_rmw_zenoh_publications_with_tokens_and_attachments() {
    let port = free_port();
    let mut c = (*test_config(Some(port))).clone();
    c.ros2.max_rate_hz = 20.0;
    let r = unrealnet::server::start(c.into_valid().unwrap())
        .await
        .unwrap();
    let node = zenoh_peer(port).await;
    let occ_key = rmw::data_key(0, "rosbot/traversability/occupancy", &rmw::OCCUPANCY_GRID);
    let gm_key = rmw::data_key(0, "rosbot/traversability/grid_map", &rmw::GRID_MAP);
    let occ = node.declare_subscriber(occ_key.clone()).await.unwrap();
    let gm = node.declare_subscriber(gm_key.clone()).await.unwrap();
    let bare = node
        .declare_subscriber("rosbot/traversability/occupancy")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let odom = encode::encode_odometry(T0_NS, "odom", "base_link", &map_from_base()).unwrap();
    node.put(rmw_key("rosbot/odom", &rmw::ODOMETRY), odom)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let cloud =
        encode::encode_point_cloud2(T0_NS, "base_link", &ground_in(&map_from_base())).unwrap();
    node.put(rmw_key("rosbot/points", &rmw::POINT_CLOUD2), cloud)
        .await
        .unwrap();
    let o = recv(&occ).await;
    let g = recv(&gm).await;
    let b = recv(&bare).await;
    let o_bytes = o.payload().to_bytes();
    assert_eq!(o_bytes[..4], [0, 1, 0, 0], "CDR little-endian");
    assert_eq!(
        o_bytes.len(),
        b.payload().to_bytes().len(),
        "bridge key: same message"
    );
    // 200 x 200 cells of one byte, plus the header and metadata
    assert!(
        o_bytes.len() > 40_000 && o_bytes.len() < 40_200,
        "{}",
        o_bytes.len()
    );
    // 15 layers of 40,000 floats
    assert!(g.payload().len() > 15 * 160_000, "{}", g.payload().len());
    for s in [&o, &g] {
        let a = s.attachment().expect("rmw_zenoh attachment").to_bytes();
        let (sequence, stamp_ns, _gid) = rmw::parse_attachment(&a).unwrap();
        assert_eq!((a.len(), sequence), (33, 1));
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as i64;
        assert!((now - stamp_ns).abs() < 60_000_000_000, "{stamp_ns}");
    }
    let replies = node.liveliness().get("@ros2_lv/0/**").await.unwrap();
    let mut tokens = Vec::new();
    while let Ok(Ok(reply)) =
        tokio::time::timeout(Duration::from_secs(3), replies.recv_async()).await
    {
        if let Ok(s) = reply.result() {
            tokens.push(s.key_expr().as_str().to_string());
        }
    }
    let zid = r
        .zenoh
        .as_ref()
        .expect("zenoh on")
        .session
        .zid()
        .to_string();
    let want_node = rmw::node_token(0, &zid, "unrealnet");
    assert!(tokens.contains(&want_node), "{want_node} not in {tokens:?}");
    let publisher = tokens
        .iter()
        .find(|t| t.contains("/MP/") && t.contains("%rosbot%traversability%occupancy"))
        .unwrap_or_else(|| panic!("no publisher token in {tokens:?}"));
    assert!(
        publisher.ends_with(&format!(
            "nav_msgs::msg::dds_::OccupancyGrid_/{}/{}",
            rmw::OCCUPANCY_GRID.rihs01,
            rmw::TRANSIENT_LOCAL_QOS
        )),
        "transient-local, keep last 1: {publisher}"
    );

    // transient-local: a subscriber that joins after the map went out, as
    // rmw_zenoh declares a TRANSIENT_LOCAL one (Nav2's StaticLayer, depth
    // 1), gets that map from the publisher's cache, with its attachment;
    // the service sends nothing new (rosbot sent one scan, and its map
    // already had a reader)
    assert_eq!(published(&r.service, "occupancy_grid"), 1.0);
    let cached = latched_sample(&node, &occ_key, Duration::from_secs(60))
        .await
        .expect("the cached OccupancyGrid within 60 s");
    assert_eq!(cached.payload().to_bytes(), o_bytes, "the latest map");
    assert_eq!(
        cached.attachment().map(|a| a.to_bytes().to_vec()),
        o.attachment().map(|a| a.to_bytes().to_vec()),
        "with the attachment it went out with"
    );
    assert_eq!(
        published(&r.service, "occupancy_grid"),
        1.0,
        "from the cache"
    );

    // a robot nobody reads: nothing is sent; a subscriber that joins later
    // gets its current map without a new scan
    let cloud =
        encode::encode_point_cloud2(T0_NS, "base_link", &ground_in(&map_from_base())).unwrap();
    node.put(rmw_key("late/points", &rmw::POINT_CLOUD2), cloud)
        .await
        .unwrap();
    let svc = r.service.clone();
    eventually(60, "late fused", move || {
        svc.robots()
            .unwrap()
            .iter()
            .any(|s| s.robot_id == "late" && s.scans_fused == 1)
    })
    .await;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let before = published(&r.service, "grid_map");
    assert_eq!(before, 1.0, "only rosbot's map went out");
    let late = node
        .declare_subscriber(rmw::data_key(
            0,
            "late/traversability/grid_map",
            &rmw::GRID_MAP,
        ))
        .await
        .unwrap();
    let g = recv(&late).await;
    assert!(g.payload().len() > 15 * 160_000);
    node.close().await.unwrap();
    r.shutdown().await;
}

/// Issue 29 (found by the fleet topology run): a map restored from a
/// checkpoint is published at start, not at the robot's next scan, so a
/// map server that subscribes (transient local) after a restart gets it
/// from a robot that has stopped sending. The old code published nothing
/// until a new scan was fused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_map_restored_at_start_is_published_before_the_next_scan() {
    use super::changing_world::{fuse, scan, scene, sensor_at};
    let dir = tempfile::tempdir().unwrap();
    let config = |port: u16| {
        let mut c = (*test_config(Some(port))).clone();
        c.state.dir = Some(dir.path().to_path_buf());
        c.into_valid().unwrap()
    };
    let r = unrealnet::server::start(config(free_port())).await.unwrap();
    let pose = sensor_at(0.0, 0.0);
    fuse(
        &r.service,
        "rosbot",
        scan(&scene(&[], None), &pose),
        0,
        pose,
    )
    .await;
    r.service.checkpoint_all().unwrap();
    r.shutdown().await;
    let port = free_port();
    let again = unrealnet::server::start(config(port)).await.unwrap();
    let node = zenoh_peer(port).await;
    let key = rmw::data_key(0, "rosbot/traversability/occupancy", &rmw::OCCUPANCY_GRID);
    let sample = latched_sample(&node, &key, Duration::from_secs(30))
        .await
        .expect("no OccupancyGrid of the restored map within 30 s");
    assert_eq!(sample.payload().to_bytes()[..4], [0, 1, 0, 0]);
    assert!(published(&again.service, "occupancy_grid") >= 1.0);
    node.close().await.unwrap();
    again.shutdown().await;
}

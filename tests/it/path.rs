//! Path queries (issue 28): "is this path safe for my robot at my risk?"
//! over a fused map of a scene ray-cast by the project's simulated lidar (a
//! 0.6 x 0.6 x 0.8 m box on a flat floor, the robot walking towards it),
//! asked over gRPC, HTTP and Zenoh of the real server with the real model.

use super::changing_world::{Block, fuse, scan, scene, sensor_at};
use super::service::{client, free_port, test_config, zenoh_peer};
use prost::Message;
use std::time::Duration;
use unrealnet::api::pb;
use unrealnet::server::{self, Running};

/// The box: near face at x = 1.5 m, centred on y = 0.
const BOX: Block = Block {
    centre_xy_m: [1.8, 0.0],
    half_xy_m: [0.3, 0.3],
    height_m: 0.8,
};
/// Half of Spot's 1.1 m body length (its footprint's front edge).
const SPOT_HALF_LENGTH_M: f64 = 0.55;

/// The server with robot `r`'s map: 17 scans of the box scene from
/// x = -4 m walking to x = 0 (so the floor along the paths is measured), and
/// robot `one`'s: a single scan from the origin (the lidar's blind circle,
/// about 1.4 m around it, never observed).
async fn mapped(zenoh_port: Option<u16>) -> Running {
    let r = server::start(test_config(zenoh_port)).await.unwrap();
    let index = scene(&[BOX], None);
    for k in 0..17u64 {
        let pose = sensor_at(-4.0 + 0.25 * k as f64, 0.0);
        fuse(&r.service, "r", scan(&index, &pose), k, pose).await;
    }
    let pose = sensor_at(0.0, 0.0);
    fuse(&r.service, "one", scan(&index, &pose), 0, pose).await;
    r
}

/// Poses every 5 cm along +x from `x0` to `x1` at `y`, heading +x (the
/// paths end with Spot's front edge inside the 3.5 m the network predicts
/// ahead of the last scan).
fn line(x0: f64, x1: f64, y: f64) -> Vec<pb::PathPose> {
    let n = ((x1 - x0) / 0.05).round() as usize;
    (0..=n)
        .map(|i| pb::PathPose {
            x_m: x0 + 0.05 * i as f64,
            y_m: y,
            yaw_rad: 0.0,
        })
        .collect()
}

fn request(
    robot: &str,
    poses: Vec<pb::PathPose>,
    unknown: pb::UnknownPolicy,
) -> pb::CheckPathRequest {
    pb::CheckPathRequest {
        query: Some(pb::TraversabilityRequest {
            source: Some(pb::traversability_request::Source::FusedRobot(robot.into())),
            limits: Some(pb::RobotLimits {
                limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
            }),
            risk_tolerance: 0.1,
            unknown: unknown as i32,
            ..Default::default()
        }),
        poses,
        ..Default::default()
    }
}

/// With the `inferred` policy: beyond ~2.5 m the lidar's rings lie more
/// than a 5 cm cell apart on the floor, so single cells between them have
/// no points; `lethal` would block them, `inferred` costs them from the
/// network's values (what a planner driving on this map would ask).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_path_through_a_box_is_unsafe_where_the_footprint_meets_it_and_beside_it_safe() {
    let r = mapped(None).await;
    let mut c = client(&r).await;
    let through = line(-1.0, 2.8, 0.0);
    let a = c
        .check_path(request("r", through.clone(), pb::UnknownPolicy::Inferred))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(a.poses.len(), through.len());
    assert_eq!(a.profile_name, "spot");
    assert_eq!(a.footprint.len(), 4, "Spot's rectangle");
    let i = a.first_unsafe.expect("the path through the box was safe") as usize;
    // The box as the map has it: the cells the cost map (same profile, risk
    // and policy) puts below 1 - risk. The first pose whose footprint holds
    // one of them is the first unsafe pose, within one cell.
    let mut q = request("r", Vec::new(), pb::UnknownPolicy::Inferred)
        .query
        .unwrap();
    q.encoding = pb::CostEncoding::Probability as i32;
    let m = c.query_traversability(q).await.unwrap().into_inner();
    let g = m.grid.unwrap();
    let (n, cs) = (g.cells_per_side as usize, g.cell_size_m);
    let (cx, cy) = (g.centre_x_m, g.centre_y_m);
    let half = 0.5 * n as f64 * cs;
    let blocked: Vec<[f64; 2]> = (0..n * n)
        .filter(|&k| m.probability[k].is_nan() || m.probability[k] < 0.9)
        .map(|k| {
            [
                cx + half - ((k / n) as f64 + 0.5) * cs,
                cy + half - ((k % n) as f64 + 0.5) * cs,
            ]
        })
        .collect();
    let meets = through
        .iter()
        .position(|p| {
            blocked
                .iter()
                .any(|b| (b[0] - p.x_m).abs() < SPOT_HALF_LENGTH_M && (b[1] - p.y_m).abs() < 0.25)
        })
        .expect("the cost map has no box");
    let front = through[i].x_m + SPOT_HALF_LENGTH_M;
    let probabilities: Vec<f64> = a
        .poses
        .iter()
        .map(|p| (p.probability * 1000.0).round() / 1000.0)
        .collect();
    assert!(
        i.abs_diff(meets) <= 1,
        "first unsafe pose {i} (front edge {front:.3} m), first pose over the cost map's box {meets}; {probabilities:?}"
    );
    // and that is the box: its face at 1.5 m, seen up to the 0.30 m window of
    // the slope and roughness features before it
    assert!(
        (1.5 - 0.30 - 0.05..=1.5 + 0.05).contains(&front),
        "first unsafe pose {i}: front edge at {front:.3} m, the box's face at 1.5 m; {probabilities:?}"
    );
    assert!(!a.safe);
    assert!(a.path_probability < 0.1, "{}", a.path_probability);
    assert!(!a.unsafe_cells.is_empty());
    // the cells that made it unsafe are at the box: within the features'
    // 0.30 m window of it, plus two cells of the net's blur (model 2.3.0
    // puts p 0.78 on a cell centred 0.375 m before the face; 2.2.0 kept to
    // one cell)
    for cell in &a.unsafe_cells {
        assert!(
            cell.x_m >= 1.5 - 0.40 && cell.y_m.abs() <= 0.3 + 0.40,
            "{cell:?}"
        );
    }
    // 1.3 m to the side: safe
    let beside = line(-1.0, 2.8, 1.3);
    let b = c
        .check_path(request("r", beside, pb::UnknownPolicy::Inferred))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        b.first_unsafe,
        None,
        "worst pose {:?}",
        b.poses
            .iter()
            .min_by(|x, y| x.probability.total_cmp(&y.probability))
    );
    assert!(b.path_probability >= 0.9, "{}", b.path_probability);
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_path_over_unobserved_cells_is_unsafe_unless_unknown_is_free() {
    let r = mapped(None).await;
    let mut c = client(&r).await;
    // inside the single scan's blind circle
    let blind = line(-0.4, 0.4, 0.0);
    let lethal = c
        .check_path(request("one", blind.clone(), pb::UnknownPolicy::Lethal))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(lethal.first_unsafe, Some(0));
    let default = c
        .check_path(request("one", blind.clone(), pb::UnknownPolicy::Unknown))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(default.first_unsafe, Some(0));
    assert!(default.poses[0].unknown_cells > 0);
    let free = c
        .check_path(request("one", blind, pb::UnknownPolicy::Free))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(free.first_unsafe, None);
    assert_eq!(free.path_probability, 1.0);
    // bounds and bad input, named
    let mut bad = request("r", line(0.0, 1.0, 0.0), pb::UnknownPolicy::Lethal);
    bad.poses[3].yaw_rad = f64::NAN;
    let e = c.check_path(bad).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("poses[3]"), "{}", e.message());
    let mut tri = request("r", line(0.0, 1.0, 0.0), pb::UnknownPolicy::Lethal);
    tri.footprint = vec![pb::FootprintPoint { x_m: 0.0, y_m: 0.0 }; 2];
    let e = c.check_path(tri).await.unwrap_err();
    assert!(e.message().contains("footprint"), "{}", e.message());
    let none = request("r", Vec::new(), pb::UnknownPolicy::Lethal);
    let e = c.check_path(none).await.unwrap_err();
    assert!(e.message().contains("poses"), "{}", e.message());
    let mut far = request("ghost", line(0.0, 1.0, 0.0), pb::UnknownPolicy::Lethal);
    far.poses.truncate(1);
    assert_eq!(
        c.check_path(far).await.unwrap_err().code(),
        tonic::Code::NotFound
    );
    r.shutdown().await;
}

/// HTTP and Zenoh give the gRPC answer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_and_zenoh_answer_the_same_path_query() {
    let port = free_port();
    let r = mapped(Some(port)).await;
    let mut c = client(&r).await;
    let through = line(-1.0, 2.8, 0.0);
    let g = c
        .check_path(request("r", through.clone(), pb::UnknownPolicy::Lethal))
        .await
        .unwrap()
        .into_inner();
    // HTTP
    let body = serde_json::json!({
        "poses": through.iter().map(|p| [p.x_m, p.y_m, p.yaw_rad]).collect::<Vec<_>>(),
    });
    let url = format!(
        "http://{}/v1/robots/r/path?profile=spot&risk=0.1&unknown=lethal",
        r.http_addr
    );
    let h: serde_json::Value = reqwest_post(&url, &body).await;
    assert_eq!(
        h["first_unsafe"].as_u64(),
        g.first_unsafe.map(u64::from),
        "{h}"
    );
    assert_eq!(h["poses"].as_array().unwrap().len(), through.len());
    let hp = h["path_probability"].as_f64().unwrap();
    assert!(
        (hp - g.path_probability).abs() < 1e-9,
        "{hp} vs {}",
        g.path_probability
    );
    // a bad body is refused naming it
    let bad: serde_json::Value =
        reqwest_post(&url, &serde_json::json!({ "poses": [[0.0, 0.0]] })).await;
    assert!(bad.to_string().contains("body"), "{bad}");
    // Zenoh
    let z = zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let replies = z
        .get("unrealnet/query/path")
        .payload(request("r", through, pb::UnknownPolicy::Lethal).encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(20), replies.recv_async())
        .await
        .expect("a reply within 20 s")
        .unwrap();
    let zr = pb::CheckPathResponse::decode(&*reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(zr.first_unsafe, g.first_unsafe);
    z.close().await.unwrap();
    r.shutdown().await;
}

/// POSTs JSON over a plain TCP HTTP/1.1 request; the JSON answer.
async fn reqwest_post(url: &str, body: &serde_json::Value) -> serde_json::Value {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let rest = url.strip_prefix("http://").unwrap();
    let (host, path) = rest.split_at(rest.find('/').unwrap());
    let body = body.to_string();
    let mut s = tokio::net::TcpStream::connect(host).await.unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(body.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    serde_json::from_slice(&buf[split + 4..]).unwrap_or(serde_json::Value::Null)
}

/// A path past `limits.max_path_poses` or `limits.max_path_cells` is
/// refused naming the key, before any cell is looked at (the check's stage
/// never runs), while a path within them is answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_path_past_its_limits_is_refused_before_any_work() {
    let mut cfg: unrealnet::config::Config = (*test_config(None)).clone();
    cfg.limits.max_path_poses = 50;
    cfg.limits.max_path_cells = 20_000;
    let r = server::start(cfg.into_valid().unwrap()).await.unwrap();
    let index = scene(&[BOX], None);
    let pose = sensor_at(0.0, 0.0);
    fuse(&r.service, "r", scan(&index, &pose), 0, pose).await;
    let mut c = client(&r).await;
    let runs = || {
        super::service::metric(
            &r.service,
            "unrealnet_stage_seconds_count",
            "stage=\"check_path\"",
        )
    };
    // 51 poses
    let e = c
        .check_path(request("r", line(0.0, 2.5, 0.0), pb::UnknownPolicy::Free))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("limits.max_path_poses"),
        "{}",
        e.message()
    );
    // 41 poses of Spot's ~600-cell bounding square: past 20,000 cells
    let e = c
        .check_path(request("r", line(0.0, 2.0, 0.0), pb::UnknownPolicy::Free))
        .await
        .unwrap_err();
    assert!(
        e.message().contains("limits.max_path_cells"),
        "{}",
        e.message()
    );
    assert_eq!(runs(), 0.0, "a refused path was checked");
    // within both
    c.check_path(request("r", line(0.0, 0.5, 0.0), pb::UnknownPolicy::Free))
        .await
        .unwrap();
    assert_eq!(runs(), 1.0);
    r.shutdown().await;
}

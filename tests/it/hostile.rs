//! Hostile input (issue 18): requests whose sizes would make the server
//! allocate or compute without bound, clouds read with the wrong stride, and
//! absurd poses. Each is refused on every front-end, naming the field and the
//! limit, and leaves the robots' maps as they were.

use crate::it::service::{
    client, cloud, free_port, ingest, ouster_xyz, pose, test_config, zenoh_peer,
};
use prost::Message;
use std::time::{Duration, Instant};
use unrealnet::api::pb;
use unrealnet::config::Config;
use unrealnet::core::feature_map::Feature;
use unrealnet::server;

/// The process's peak resident set (VmHWM), bytes.
fn peak_rss_bytes() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace()
        .nth(1)
        .unwrap()
        .parse::<u64>()
        .unwrap()
        * 1024
}

/// The process's resident set now (/proc/self/statm), bytes.
fn rss_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    statm
        .split_whitespace()
        .nth(1)
        .unwrap()
        .parse::<u64>()
        .unwrap()
        * 4096
}

/// The 24-byte request of the issue: an inline map that declares 8192 x 8192
/// cells and sends no layers.
fn tiny_huge_request() -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(pb::traversability_request::Source::InlineMap(
            pb::FeatureMap {
                grid: Some(pb::GridSpec {
                    cell_size_m: 0.05,
                    cells_per_side: 8192,
                    centre_x_m: 0.0,
                    centre_y_m: 0.0,
                }),
                layers: vec![],
                observed: vec![],
            },
        )),
        limits: Some(pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
        }),
        ..Default::default()
    }
}

/// An inline map of `side` x `side` cells of `cell_m`, every layer 0.
pub fn inline_map(side: u32, cell_m: f64) -> pb::FeatureMap {
    let n = (side * side) as usize;
    pb::FeatureMap {
        grid: Some(pb::GridSpec {
            cell_size_m: cell_m,
            cells_per_side: side,
            centre_x_m: 0.0,
            centre_y_m: 0.0,
        }),
        layers: Feature::ALL
            .iter()
            .map(|f| pb::FeatureLayer {
                name: f.name().into(),
                unit: f.unit().into(),
                mean: vec![0.0; n],
                stddev: vec![],
            })
            .collect(),
        observed: vec![],
    }
}

pub fn custom_radius(radius_m: f64) -> pb::RobotLimits {
    pb::RobotLimits {
        limits: Some(pb::robot_limits::Limits::Custom(pb::CustomLimits {
            thresholds: vec![pb::FeatureThreshold {
                feature: "step".into(),
                critical: 0.3,
                weight: 0.0,
            }],
            inscribed_radius_m: radius_m,
        })),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inline_map_sizes_are_refused_before_allocating_on_grpc_and_zenoh() {
    let port = free_port();
    let r = server::start(test_config(Some(port))).await.unwrap();
    let mut c = client(&r).await;
    let req = tiny_huge_request();
    assert_eq!(req.encode_to_vec().len(), 24, "the issue's 24-byte request");

    // gRPC: refused at once, naming the field and the limit, nothing big allocated
    let (peak0, rss0) = (peak_rss_bytes(), rss_bytes());
    let t = Instant::now();
    let e = c.query_traversability(req.clone()).await.unwrap_err();
    let took = t.elapsed();
    let (peak1, rss1) = (peak_rss_bytes(), rss_bytes());
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("inline_map.grid.cells_per_side")
            && e.message().contains("limits.max_inline_map_cells"),
        "{}",
        e.message()
    );
    assert!(
        e.message().contains("250000"),
        "names the limit's value: {}",
        e.message()
    );
    assert!(took < Duration::from_secs(1), "took {took:?}");
    // the unguarded path wrote 7 x 8192² NaNs (1.9 GB) before looking at the layers
    assert!(
        peak1.saturating_sub(peak0) < 256 << 20,
        "peak RSS grew by {} MB",
        (peak1 - peak0) >> 20
    );
    assert!(
        rss1.saturating_sub(rss0) < 50 << 20,
        "RSS grew by {} MB",
        (rss1 - rss0) >> 20
    );

    // within the cell limit but layers that cannot fill the declared grid
    let mut m = inline_map(10, 0.05);
    m.grid.as_mut().unwrap().cells_per_side = 400;
    let mut q = tiny_huge_request();
    q.source = Some(pb::traversability_request::Source::InlineMap(m));
    let e = c.query_traversability(q).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains("inline_map.layers[0].mean") && e.message().contains("160000 cells"),
        "{}",
        e.message()
    );

    // an inscribed radius of 5 m on 1 mm cells (5000 cells): refused; 10 cells: answered
    let mut q = tiny_huge_request();
    q.source = Some(pb::traversability_request::Source::InlineMap(inline_map(
        50, 0.001,
    )));
    q.limits = Some(custom_radius(5.0));
    q.encoding = pb::CostEncoding::Nav2 as i32;
    let e = c.query_traversability(q.clone()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains("inscribed_radius_m")
            && e.message().contains("limits.max_inscribed_radius_cells")
            && e.message().contains("5000 cells"),
        "{}",
        e.message()
    );
    q.limits = Some(custom_radius(0.01));
    let t = c.query_traversability(q).await.unwrap().into_inner();
    assert_eq!(t.nav2_cost.len(), 2500);
    // a stream asking for 5 m on the fused maps' 0.05 m cells: refused when opened
    let sub = pb::SubscribeCostMapsRequest {
        robot_id: "nobody".into(),
        limits: Some(custom_radius(5.0)),
        encoding: pb::CostEncoding::Nav2 as i32,
        ..Default::default()
    };
    let e = c.subscribe_cost_maps(sub).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains("100 cells")
            && e.message().contains("limits.max_inscribed_radius_cells"),
        "{}",
        e.message()
    );

    // the same 24 bytes as a Zenoh query: the same refusal
    let planner = zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await; // let the peers meet
    let (peak0, rss0) = (peak_rss_bytes(), rss_bytes());
    let t = Instant::now();
    let replies = planner
        .get("unrealnet/query/costmap")
        .payload(req.encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(10), replies.recv_async())
        .await
        .unwrap()
        .unwrap();
    let took = t.elapsed();
    let err = String::from_utf8(reply.result().unwrap_err().payload().to_bytes().to_vec()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&err).unwrap();
    assert_eq!(v["code"], "resource_exhausted", "{err}");
    assert!(
        v["message"]
            .as_str()
            .unwrap()
            .contains("limits.max_inline_map_cells"),
        "{err}"
    );
    assert!(took < Duration::from_secs(1), "took {took:?}");
    assert!(peak_rss_bytes().saturating_sub(peak0) < 256 << 20);
    assert!(rss_bytes().saturating_sub(rss0) < 50 << 20);
    planner.close().await.unwrap();
    r.shutdown().await;
}

/// One request over a fresh connection: (status, body).
async fn http(
    addr: std::net::SocketAddr,
    path: &str,
    ctype: &str,
    body: &[u8],
) -> (u16, serde_json::Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(body).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let header = String::from_utf8_lossy(&buf[..split]).to_ascii_lowercase();
    assert!(!header.contains("transfer-encoding: chunked"), "{header}");
    let code = header.split_whitespace().nth(1).unwrap().parse().unwrap();
    (
        code,
        serde_json::from_slice(&buf[split + 4..]).unwrap_or(serde_json::Value::Null),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_cloud_reads_the_fields_parameter() {
    let r = server::start(test_config(None)).await.unwrap();
    let xyz = ouster_xyz();
    let le = |v: &[f32]| v.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>();
    let as3 = le(&xyz);
    // x, y, z, intensity: the intensity far from any coordinate of the frame
    let with_i: Vec<f32> = xyz
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 1000.0])
        .collect();
    let as4 = le(&with_i);
    let oct = "application/octet-stream";
    let (c3, v3) = http(r.http_addr, "/v1/robots/f3/cloud", oct, &as3).await;
    assert_eq!(c3, 200, "{v3}");
    let (c4, v4) = http(r.http_addr, "/v1/robots/f4/cloud?fields=4", oct, &as4).await;
    assert_eq!(c4, 200, "{v4}");
    assert_eq!(
        v4["cells_updated"], v3["cells_updated"],
        "fields=4 reads the same points as xyz"
    );
    let (m3, m4) = (
        r.service.fused_map("f3").unwrap().map,
        r.service.fused_map("f4").unwrap().map,
    );
    assert!(m3.observed_cells() > 0);
    assert_eq!(m3.observed(), m4.observed());
    assert!(
        m3.mean()
            .iter()
            .zip(m4.mean())
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "the same fused means"
    );
    // a body that is not whole points of `fields` floats, and fields out of range
    let (code, v) = http(
        r.http_addr,
        "/v1/robots/f4/cloud?fields=4",
        oct,
        &as4[..as4.len() - 4],
    )
    .await;
    assert_eq!(code, 400, "{v}");
    let msg = v["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("fields=4") && msg.contains("16 bytes"),
        "{msg}"
    );
    for f in [2, 17] {
        let (code, v) = http(
            r.http_addr,
            &format!("/v1/robots/f4/cloud?fields={f}"),
            oct,
            &as4,
        )
        .await;
        assert_eq!(code, 400, "{v}");
        assert!(
            v["error"]["message"].as_str().unwrap().contains("fields"),
            "{v}"
        );
    }
    // JSON is x, y, z triples: fields=4 there is refused, not ignored
    let body = serde_json::to_vec(&serde_json::json!({ "xyz_m": &xyz[..30] })).unwrap();
    let (code, v) = http(
        r.http_addr,
        "/v1/robots/f4/cloud?fields=4",
        "application/json",
        &body,
    )
    .await;
    assert_eq!(code, 400, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("octet-stream"),
        "{v}"
    );
    let f4 = r
        .service
        .robots()
        .unwrap()
        .into_iter()
        .find(|s| s.robot_id == "f4")
        .unwrap();
    assert_eq!((f4.scans_fused, f4.scans_rejected), (1, 4));
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn absurd_poses_are_refused_and_the_map_is_kept() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut c = client(&r).await;
    let xyz = ouster_xyz();
    assert_eq!(ingest(&mut c, "p1", xyz.clone(), 1, 0.0).await.sequence, 1);
    let before = r.service.fused_map("p1").unwrap();
    assert!(before.counts.iter().filter(|&&c| c > 0).count() > 1000);

    let bad = |x: f64, z: f64, qw: f64| pb::Pose {
        z_m: z,
        qw,
        ..pose(x, 0.0)
    };
    let cases = [
        (
            bad(1e30, 0.0, 1.0),
            "map_from_sensor.x_m",
            "limits.world_box_m",
        ),
        (
            bad(150_000.0, 0.0, 1.0),
            "map_from_sensor.x_m",
            "limits.world_box_m",
        ),
        (
            bad(0.0, 1e30, 1.0),
            "map_from_sensor.z_m",
            "limits.world_box_z_m",
        ),
        (bad(f64::INFINITY, 0.0, 1.0), "map_from_sensor", "infinite"),
        (bad(0.0, 0.0, 2.0), "map_from_sensor", "quaternion"),
    ];
    for (i, (p, field, needle)) in cases.iter().enumerate() {
        let msg = pb::RobotCloud {
            robot_id: "p1".into(),
            cloud: Some(cloud(xyz.clone(), 10 + i as u64)),
            map_from_sensor: Some(*p),
            sequence: 0,
            ..Default::default()
        };
        let e = c.ingest_cloud(msg).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
        assert!(
            e.message().contains(field) && e.message().contains(needle),
            "{}",
            e.message()
        );
    }
    // the map is the one before
    let after = r.service.fused_map("p1").unwrap();
    assert_eq!((after.sequence, after.stamp_ns), (1, 1));
    assert_eq!(after.counts, before.counts);
    assert_eq!(after.map.observed(), before.map.observed());
    assert_eq!(after.map.grid(), before.map.grid());
    assert_eq!(after.map_from_sensor, before.map_from_sensor);
    // counted as rejections
    let s = r
        .service
        .robots()
        .unwrap()
        .into_iter()
        .find(|s| s.robot_id == "p1")
        .unwrap();
    assert_eq!((s.scans_fused, s.scans_rejected), (1, cases.len() as u64));
    assert!(r.service.metrics.encode().contains(&format!(
        "unrealnet_scans_rejected_total{{robot=\"p1\"}} {}",
        cases.len()
    )));

    // HTTP JSON and pose messages (Zenoh, ROS odometry) go through the same check
    let body = serde_json::to_vec(
        &serde_json::json!({ "xyz_m": &xyz[..300], "map_from_sensor": [1e30, 0, 0, 0, 0, 0, 1] }),
    )
    .unwrap();
    let (code, v) = http(
        r.http_addr,
        "/v1/robots/p1/cloud",
        "application/json",
        &body,
    )
    .await;
    assert_eq!(code, 400, "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .contains("limits.world_box_m"),
        "{v}"
    );
    let far = nalgebra::Isometry3::translation(0.0, -2e5, 0.0);
    let e = r.service.record_pose("p1", 5, far).unwrap_err().to_string();
    assert!(
        e.contains("map_from_sensor.y_m") && e.contains("world_box_m"),
        "{e}"
    );
    // a pose inside the box is still fused
    assert_eq!(ingest(&mut c, "p1", xyz, 20, 1.0).await.sequence, 2);
    assert_eq!(
        r.service
            .fused_map("p1")
            .unwrap()
            .map_from_sensor
            .translation
            .x,
        1.0
    );
    r.shutdown().await;
}

#[test]
fn limits_config_defaults_and_validation() {
    let l = Config::default().limits;
    assert_eq!(
        (l.max_inline_map_cells, l.max_inscribed_radius_cells),
        (250_000, 40)
    );
    assert_eq!((l.world_box_m, l.world_box_z_m), (100_000.0, 10_000.0));
    for (toml, field) in [
        ("[limits]\nworld_box_m = -1.0", "limits.world_box_m"),
        ("[limits]\nworld_box_z_m = 0.0", "limits.world_box_z_m"),
        (
            "[limits]\nmax_inline_map_cells = 0",
            "limits.max_inline_map_cells",
        ),
        (
            "[limits]\nmax_inscribed_radius_cells = 0",
            "limits.max_inscribed_radius_cells",
        ),
    ] {
        let c: Config = toml::from_str(toml).unwrap();
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}

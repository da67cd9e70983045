//! The service over real connections: gRPC and HTTP on 127.0.0.1:0, Zenoh
//! sessions on loopback (multicast scouting off), the shipped ONNX model
//! through ort, and the real Ouster frame.

use crate::it::common::real_data;
use prost::Message;
use std::sync::Arc;
use std::time::Duration;
use unrealnet::api::pb::{self, unrealnet_client::UnrealnetClient};
use unrealnet::config::Config;
use unrealnet::io::read_cloud;
use unrealnet::server::{self, Running};

fn model_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx")
}

/// The real Ouster frame's xyz (sensor frame), flattened.
pub fn ouster_xyz() -> Vec<f32> {
    let cloud = read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None).unwrap();
    cloud.xyz().iter().flatten().copied().collect()
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A config on ephemeral ports; Zenoh listening on `zenoh_port` when given.
pub fn test_config(zenoh_port: Option<u16>) -> unrealnet::config::ValidConfig {
    test_config_with(zenoh_port, |_| {})
}

/// [`test_config`] with `edit` applied before validation.
pub fn test_config_with(
    zenoh_port: Option<u16>,
    edit: impl FnOnce(&mut Config),
) -> unrealnet::config::ValidConfig {
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path = model_path();
    c.limits.max_points = 150_000;
    match zenoh_port {
        Some(p) => c.zenoh.listen = vec![format!("tcp/127.0.0.1:{p}")],
        None => c.zenoh.enabled = false,
    }
    edit(&mut c);
    c.into_valid().unwrap()
}

pub async fn client(r: &Running) -> UnrealnetClient<tonic::transport::Channel> {
    UnrealnetClient::connect(format!("http://{}", r.grpc_addr))
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20)
}

pub fn cloud(xyz: Vec<f32>, stamp_ns: u64) -> pb::PointCloud {
    pb::PointCloud {
        xyz_m: xyz,
        stamp_ns,
        frame_id: "os_sensor".into(),
    }
}

pub fn pose(x: f64, y: f64) -> pb::Pose {
    pb::Pose {
        x_m: x,
        y_m: y,
        z_m: 0.0,
        qx: 0.0,
        qy: 0.0,
        qz: 0.0,
        qw: 1.0,
    }
}

pub fn spot_nav2(robot: &str) -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(pb::traversability_request::Source::FusedRobot(robot.into())),
        limits: Some(pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
        }),
        method: pb::TraversabilityMethod::Probabilistic as i32,
        risk_tolerance: 0.2,
        encoding: pb::CostEncoding::Nav2 as i32,
        ros_layout: false,
        ..Default::default()
    }
}

pub async fn ingest(
    c: &mut UnrealnetClient<tonic::transport::Channel>,
    robot: &str,
    xyz: Vec<f32>,
    stamp: u64,
    x: f64,
) -> pb::IngestCloudResponse {
    c.ingest_cloud(pb::RobotCloud {
        robot_id: robot.into(),
        cloud: Some(cloud(xyz, stamp)),
        map_from_sensor: Some(pose(x, 0.0)),
        sequence: 0,
        ..Default::default()
    })
    .await
    .unwrap()
    .into_inner()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_predict_matches_the_model_run_directly() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut c = client(&r).await;
    let xyz = ouster_xyz();
    let resp = c
        .predict_features(pb::PredictFeaturesRequest {
            cloud: Some(cloud(xyz.clone(), 1)),
            map_from_sensor: None,
        })
        .await
        .unwrap()
        .into_inner();
    let map = resp.map.unwrap();
    assert_eq!(map.grid.unwrap().cells_per_side, 140);
    assert_eq!(map.layers.len(), 7);
    assert!(resp.points_used > 0, "{}", resp.points_used);
    assert_eq!(
        resp.points_used + resp.points_outside_grid + resp.points_outside_height_range,
        (xyz.len() / 3) as u64
    );
    // the same numbers as the model called in-process
    let points: Vec<[f32; 3]> = xyz.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    let direct = r.service.model().predict(&points).unwrap();
    for (f, layer) in map.layers.iter().enumerate() {
        assert_eq!(
            layer.mean.as_slice(),
            &direct.map.mean()[f * 19600..(f + 1) * 19600]
        );
        assert!(
            layer.stddev.iter().all(|s| s.is_finite() && *s > 0.0),
            "{} stddev",
            layer.name
        );
    }
    // health and model info
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", r.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let h = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: "unrealnet.v1.Unrealnet".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        h.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    let info = c
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.features.len(), 7);
    assert_eq!(info.sha256.len(), 64);
    // what the probabilistic answers mean, as served (the default config)
    assert!(info.trav_calibration_applied);
    assert_eq!(info.trav_dependence, "comonotone");
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_fuse_independently_and_bad_input_leaves_others_served() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut c = client(&r).await;
    let xyz = ouster_xyz();
    // robot a: two scans at x = 0 and x = 1 m; robot b: one scan at x = -3 m
    let a1 = ingest(&mut c, "a", xyz.clone(), 1, 0.0).await;
    let a2 = ingest(&mut c, "a", xyz.clone(), 2, 1.0).await;
    let b1 = ingest(&mut c, "b", xyz.clone(), 3, -3.0).await;
    assert_eq!((a1.sequence, a2.sequence, b1.sequence), (1, 2, 1));
    let fa = c
        .get_fused_map(pb::GetFusedMapRequest {
            robot_id: "a".into(),
        })
        .await
        .unwrap()
        .into_inner();
    let fb = c
        .get_fused_map(pb::GetFusedMapRequest {
            robot_id: "b".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(fa.sequence, 2);
    assert_eq!(fb.sequence, 1);
    assert!(
        fa.observation_count.iter().any(|&n| n >= 2),
        "robot a fused two scans somewhere"
    );
    assert!(
        fb.observation_count.iter().all(|&n| n <= 1),
        "robot b saw one scan only"
    );
    let (ga, gb) = (fa.map.unwrap().grid.unwrap(), fb.map.unwrap().grid.unwrap());
    assert!(
        (ga.centre_x_m - 1.0).abs() < 0.06 && (gb.centre_x_m + 3.0).abs() < 0.06,
        "maps follow their own robot"
    );

    let good = |c: &mut UnrealnetClient<tonic::transport::Channel>| {
        let mut c = c.clone();
        async move {
            let t = c
                .query_traversability(spot_nav2("a"))
                .await
                .unwrap()
                .into_inner();
            assert_eq!(t.nav2_cost.len(), 200 * 200);
            assert_eq!(t.sequence, 2);
            assert_eq!(t.profile_name, "spot");
        }
    };
    good(&mut c).await;
    let code = |e: tonic::Status| (e.code(), e.message().to_string());

    // NaN point
    let mut bad = xyz.clone();
    bad[4] = f32::NAN;
    let e = code(
        c.ingest_cloud(pb::RobotCloud {
            robot_id: "b".into(),
            cloud: Some(cloud(bad, 4)),
            map_from_sensor: None,
            sequence: 0,
            ..Default::default()
        })
        .await
        .unwrap_err(),
    );
    assert_eq!(e.0, tonic::Code::InvalidArgument);
    assert!(
        e.1.contains("cloud.xyz_m") && e.1.contains("point 1"),
        "{}",
        e.1
    );
    good(&mut c).await;
    // empty cloud
    let e = code(
        c.predict_features(pb::PredictFeaturesRequest {
            cloud: Some(cloud(vec![], 0)),
            map_from_sensor: None,
        })
        .await
        .unwrap_err(),
    );
    assert_eq!(e.0, tonic::Code::InvalidArgument);
    assert!(e.1.contains("empty"), "{}", e.1);
    // over the point limit (150k)
    let mut big = xyz.clone();
    big.extend_from_slice(&xyz[..3 * 60_000]);
    let e = code(
        c.predict_features(pb::PredictFeaturesRequest {
            cloud: Some(cloud(big, 0)),
            map_from_sensor: None,
        })
        .await
        .unwrap_err(),
    );
    assert_eq!(e.0, tonic::Code::ResourceExhausted);
    assert!(e.1.contains("max_points"), "{}", e.1);
    good(&mut c).await;
    // unknown robot
    let e = code(
        c.get_fused_map(pb::GetFusedMapRequest {
            robot_id: "nobody".into(),
        })
        .await
        .unwrap_err(),
    );
    assert_eq!(e.0, tonic::Code::NotFound);
    assert!(e.1.contains("nobody") && e.1.contains("a, b"), "{}", e.1);
    // negative threshold, unknown feature
    for (feature, critical, needle) in [("step", -0.1, "step"), ("stepp", 0.3, "stepp")] {
        let mut q = spot_nav2("a");
        q.limits = Some(pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Custom(pb::CustomLimits {
                thresholds: vec![pb::FeatureThreshold {
                    feature: feature.into(),
                    critical,
                    weight: 0.0,
                }],
                inscribed_radius_m: 0.0,
            })),
        });
        let e = code(c.query_traversability(q).await.unwrap_err());
        assert_eq!(e.0, tonic::Code::InvalidArgument, "{}", e.1);
        assert!(e.1.contains(needle), "{}", e.1);
    }
    // risk out of range
    let mut q = spot_nav2("a");
    q.risk_tolerance = 1.5;
    assert_eq!(
        c.query_traversability(q).await.unwrap_err().code(),
        tonic::Code::InvalidArgument
    );
    // a malformed protobuf body, sent as raw bytes
    let mut raw = tonic::client::Grpc::new(
        tonic::transport::Channel::from_shared(format!("http://{}", r.grpc_addr))
            .unwrap()
            .connect()
            .await
            .unwrap(),
    );
    raw.ready().await.unwrap();
    let path = tonic::codegen::http::uri::PathAndQuery::from_static(
        "/unrealnet.v1.Unrealnet/PredictFeatures",
    );
    let e = raw
        .unary::<_, pb::PredictFeaturesResponse, _>(
            tonic::Request::new(RawBytes(vec![0x0a, 0xff, 0xff, 0xff])),
            path,
            RawCodec,
        )
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("protobuf"), "{}", e.message());
    good(&mut c).await;
    let robots = c
        .list_robots(pb::ListRobotsRequest {})
        .await
        .unwrap()
        .into_inner()
        .robots;
    let b = robots.iter().find(|s| s.robot_id == "b").unwrap();
    assert_eq!((b.scans_fused, b.scans_rejected), (1, 1));
    assert!(b.last_error.contains("NaN"), "{}", b.last_error);
    // every fused scan waited in its robot's queue first, and was timed
    let fused: u64 = robots.iter().map(|s| s.scans_fused).sum();
    let waited = metric(
        &r.service,
        "unrealnet_stage_seconds_count",
        "stage=\"queue_wait\"",
    );
    assert!(
        fused >= 3 && waited >= fused as f64,
        "{waited} timed, {fused} fused"
    );
    r.shutdown().await;
}

/// Bytes sent as they are (to send malformed protobuf).
#[derive(Debug, Clone)]
struct RawBytes(Vec<u8>);
#[derive(Debug, Clone, Default)]
struct RawCodec;
impl tonic::codec::Codec for RawCodec {
    type Encode = RawBytes;
    type Decode = pb::PredictFeaturesResponse;
    type Encoder = RawEnc;
    type Decoder = tonic_prost::ProstDecoder<pb::PredictFeaturesResponse>;
    fn encoder(&mut self) -> RawEnc {
        RawEnc
    }
    fn decoder(&mut self) -> Self::Decoder {
        tonic_prost::ProstDecoder::default()
    }
}
#[derive(Debug, Clone)]
struct RawEnc;
impl tonic::codec::Encoder for RawEnc {
    type Item = RawBytes;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: RawBytes,
        dst: &mut tonic::codec::EncodeBuf<'_>,
    ) -> Result<(), tonic::Status> {
        use prost::bytes::BufMut;
        dst.put_slice(&item.0);
        Ok(())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_json_png_metrics_and_errors() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut c = client(&r).await;
    ingest(&mut c, "h1", ouster_xyz(), 7, 0.0).await;
    let base = format!("http://{}", r.http_addr);
    let http = HttpClient::new();
    assert_eq!(http.get(&format!("{base}/healthz")).await.0, 200);
    let (code, body) = http.get(&format!("{base}/v1/robots")).await;
    assert_eq!(code, 200);
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["robots"][0]["robot_id"], "h1");
    let (code, body) = http
        .get(&format!(
            "{base}/v1/robots/h1/costmap?profile=aliengo&risk=0.3&encoding=occupancy"
        ))
        .await;
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&body));
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["cells"].as_array().unwrap().len(), 40_000);
    assert_eq!(v["profile"]["name"], "aliengo");
    assert_eq!(v["risk_tolerance"], 0.3);
    let (code, png) = http
        .get(&format!("{base}/v1/robots/h1/layers/elevation.png"))
        .await;
    assert_eq!(code, 200);
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let (code, body) = http
        .get(&format!("{base}/v1/robots/h1/costmap?critical=step:-1"))
        .await;
    assert_eq!(code, 400);
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["error"]["code"], "invalid_argument");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("step"),
        "{v}"
    );
    let (code, body) = http.get(&format!("{base}/v1/robots/ghost/map")).await;
    assert_eq!(code, 404, "{}", String::from_utf8_lossy(&body));
    // predict over HTTP with a raw float32 body (x, y, z, intensity)
    let cloud = read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None).unwrap();
    let raw: Vec<u8> = cloud
        .xyz()
        .iter()
        .flat_map(|p| [p[0], p[1], p[2], 0.0])
        .flat_map(f32::to_le_bytes)
        .collect();
    let (code, body) = http
        .post(
            &format!("{base}/v1/predict?fields=4"),
            "application/octet-stream",
            raw,
        )
        .await;
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&body));
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert!(v["points_used"].as_u64().unwrap() > 0);
    let (code, body) = http
        .post(
            &format!("{base}/v1/predict"),
            "application/json",
            b"{\"xyz_m\": [1, 2]}".to_vec(),
        )
        .await;
    assert_eq!(code, 400);
    assert!(String::from_utf8_lossy(&body).contains("multiple of 3"));
    let (_, body) = http.get(&format!("{base}/metrics")).await;
    let text = String::from_utf8_lossy(&body);
    assert!(
        text.contains("unrealnet_stage_seconds_bucket") && text.contains("stage=\"inference\""),
        "{text}"
    );
    assert!(
        text.contains("unrealnet_requests_total{frontend=\"http\",outcome=\"invalid_argument\"}"),
        "{text}"
    );
    r.shutdown().await;
}

/// A minimal HTTP/1.1 client over tokio (one request per connection).
pub struct HttpClient;
impl HttpClient {
    pub fn new() -> Self {
        HttpClient
    }
    pub async fn get(&self, url: &str) -> (u16, Vec<u8>) {
        self.request("GET", url, "", Vec::new()).await
    }
    pub async fn post(&self, url: &str, ctype: &str, body: Vec<u8>) -> (u16, Vec<u8>) {
        self.request("POST", url, ctype, body).await
    }
    pub async fn request(
        &self,
        method: &str,
        url: &str,
        ctype: &str,
        body: Vec<u8>,
    ) -> (u16, Vec<u8>) {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let rest = url.strip_prefix("http://").unwrap();
        let (host, path) = rest.split_at(rest.find('/').unwrap());
        let mut s = tokio::net::TcpStream::connect(host).await.unwrap();
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\n\r\n",
            body.len()
        );
        s.write_all(head.as_bytes()).await.unwrap();
        s.write_all(&body).await.unwrap();
        let mut buf = Vec::new();
        s.read_to_end(&mut buf).await.unwrap();
        let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
        let header = String::from_utf8_lossy(&buf[..split]).to_string();
        let code: u16 = header.split_whitespace().nth(1).unwrap().parse().unwrap();
        let mut payload = buf[split + 4..].to_vec();
        if header
            .to_ascii_lowercase()
            .contains("transfer-encoding: chunked")
        {
            payload = dechunk(&payload);
        }
        (code, payload)
    }
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let line_end = b.windows(2).position(|w| w == b"\r\n").unwrap();
        let n =
            usize::from_str_radix(std::str::from_utf8(&b[..line_end]).unwrap().trim(), 16).unwrap();
        if n == 0 {
            return out;
        }
        out.extend_from_slice(&b[line_end + 2..line_end + 2 + n]);
        b = &b[line_end + 4 + n..];
    }
}

/// A Zenoh peer session connecting to `port` on loopback.
pub async fn zenoh_peer(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).await.unwrap()
}

/// Sum of the series of metric `name` whose labels contain `labels`, read
/// from the service's text exposition (0 when absent).
pub fn metric(svc: &unrealnet::service::Service, name: &str, labels: &str) -> f64 {
    svc.metrics
        .encode()
        .lines()
        .filter(|l| l.starts_with(name) && l.contains(labels))
        .filter(|l| l[name.len()..].starts_with([' ', '{']))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// Waits until `f` is true (polling), failing after `secs`.
pub async fn eventually(secs: u64, what: &str, mut f: impl FnMut() -> bool) {
    let until = std::time::Instant::now() + Duration::from_secs(secs);
    while !f() {
        assert!(
            std::time::Instant::now() < until,
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zenoh_clouds_in_costmaps_out_queries_answered() {
    let port = free_port();
    let r = server::start(test_config(Some(port))).await.unwrap();
    let robot = zenoh_peer(port).await;
    let svc = r.service.clone();
    let costmaps = robot
        .declare_subscriber("unrealnet/robots/zr1/costmap")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await; // let the peers meet
    // a malformed payload is refused and counted, the good one after it fused
    robot
        .put("unrealnet/robots/zr1/cloud", vec![0xff, 0x01, 0x02])
        .await
        .unwrap();
    let msg = pb::RobotCloud {
        robot_id: "zr1".into(),
        cloud: Some(cloud(ouster_xyz(), 11)),
        map_from_sensor: Some(pose(2.0, 1.0)),
        sequence: 0,
        ..Default::default()
    };
    robot
        .put("unrealnet/robots/zr1/cloud", msg.encode_to_vec())
        .await
        .unwrap();
    let status = |svc: &Arc<unrealnet::service::Service>| {
        svc.robots()
            .unwrap()
            .into_iter()
            .find(|s| s.robot_id == "zr1")
    };
    eventually(30, "zr1 fused over zenoh", || {
        status(&svc).is_some_and(|s| s.scans_fused == 1)
    })
    .await;
    let s = status(&svc).unwrap();
    assert_eq!(s.scans_rejected, 1, "the malformed payload is counted");
    assert!(s.last_error.contains("RobotCloud"), "{}", s.last_error);
    assert!((s.map_from_sensor[0] - 2.0).abs() < 1e-9);
    // the published cost map
    let sample = tokio::time::timeout(Duration::from_secs(10), costmaps.recv_async())
        .await
        .unwrap()
        .unwrap();
    let t = pb::TraversabilityResponse::decode(&*sample.payload().to_bytes()).unwrap();
    assert_eq!(t.robot_id, "zr1");
    assert_eq!(t.nav2_cost.len(), 40_000);
    // a planner's query over zenoh, and a bad one
    let replies = robot
        .get("unrealnet/query/costmap")
        .payload(spot_nav2("zr1").encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(10), replies.recv_async())
        .await
        .unwrap()
        .unwrap();
    let t =
        pb::TraversabilityResponse::decode(&*reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!((t.sequence, t.profile_name.as_str()), (1, "spot"));
    let replies = robot
        .get("unrealnet/query/costmap")
        .payload(spot_nav2("nobody").encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(10), replies.recv_async())
        .await
        .unwrap()
        .unwrap();
    let err = String::from_utf8(reply.result().unwrap_err().payload().to_bytes().to_vec()).unwrap();
    assert!(err.contains("not_found") && err.contains("nobody"), "{err}");
    robot.close().await.unwrap();
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2_pointcloud2_and_odometry_over_zenoh() {
    let port = free_port();
    let r = server::start(test_config(Some(port))).await.unwrap();
    let ros = zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let fixture = |name: &str| {
        std::fs::read(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures/ros_service")
                .join(name),
        )
        .unwrap()
    };
    let svc = r.service.clone();
    let status = |id: &str| svc.robots().unwrap().into_iter().find(|s| s.robot_id == id);
    // rmw_zenoh (Humble: no type hash): odometry first, then the cloud, which takes its pose
    ros.put(
        "0/rosbot/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported",
        fixture("odometry_x1.cdr"),
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    ros.put(
        "0/rosbot/points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_0123abcd",
        fixture("organised_cloud.cdr"),
    )
    .await
    .unwrap();
    eventually(30, "rosbot fused", || {
        status("rosbot").is_some_and(|s| s.scans_fused == 1)
    })
    .await;
    let s = status("rosbot").unwrap();
    assert!(
        (s.map_from_sensor[0] - 1.0).abs() < 1e-9,
        "the odometry pose was used: {:?}",
        s.map_from_sensor
    );
    // zenoh-bridge-ros2dds: the bare topic name; a malformed message is refused and counted
    // (Block: under a loaded test run Zenoh's default, Drop, may drop the
    // second put of a burst, and the refusal would never be counted)
    ros.put("bridged/points", fixture("organised_cloud.cdr"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let mut truncated = fixture("organised_cloud.cdr");
    truncated.truncate(truncated.len() / 2);
    ros.put("bridged/points", truncated)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    eventually(30, "bridged robot fused, bad message counted", || {
        status("bridged").is_some_and(|s| s.scans_fused == 1 && s.scans_rejected == 1)
    })
    .await;
    assert!(
        status("bridged")
            .unwrap()
            .last_error
            .contains("PointCloud2"),
        "{}",
        status("bridged").unwrap().last_error
    );
    // the rosbot's map is still served
    let t = r.service.traversability(
        &unrealnet::service::query::TravQuery::new(
            unrealnet::service::query::Source::Fused("rosbot".into()),
            unrealnet::service::query::QueryParams {
                limits: Some(unrealnet::service::query::Limits::Profile("spot".into())),
                ros_layout: Some(true),
                ..Default::default()
            },
        )
        .unwrap(),
    );
    assert!(t.is_ok());
    let metrics = r.service.metrics.encode();
    assert!(
        metrics.contains("unrealnet_ros_nonfinite_points_removed_total{robot=\"rosbot\"} 482"),
        "{metrics}"
    );
    ros.close().await.unwrap();
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rust_client_crate_and_query_subcommand() {
    let r = server::start(test_config(None)).await.unwrap();
    let addr = format!("http://{}", r.grpc_addr);
    let mut c = unrealnet_client::Client::connect(addr.clone())
        .await
        .unwrap();
    c.raw()
        .ingest_cloud(unrealnet_client::pb::RobotCloud {
            robot_id: "q1".into(),
            cloud: Some(unrealnet_client::pb::PointCloud {
                xyz_m: ouster_xyz(),
                stamp_ns: 5,
                frame_id: String::new(),
            }),
            map_from_sensor: None,
            sequence: 0,
            ..Default::default()
        })
        .await
        .unwrap();
    let t = c
        .cost_map(
            unrealnet_client::Source::Fused("q1".into()),
            "aliengo",
            0.3,
            unrealnet_client::pb::CostEncoding::Nav2,
        )
        .await
        .unwrap();
    assert_eq!(
        (t.profile_name.as_str(), t.sequence, t.nav2_cost.len()),
        ("aliengo", 1, 40_000)
    );
    let e = c.fused_map("nope").await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    // the CLI subcommand, as a user runs it
    let out = tokio::process::Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args([
            "query",
            "--addr",
            &addr,
            "costmap",
            "--robot",
            "q1",
            "--profile",
            "spot",
        ])
        .output()
        .await
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["profile"], "spot");
    assert_eq!(v["cells"], 40_000);
    let sum: u64 = ["free", "graded", "inscribed", "lethal", "unknown"]
        .iter()
        .map(|k| v[*k].as_u64().unwrap())
        .sum();
    assert_eq!(sum, 40_000);
    r.shutdown().await;
}

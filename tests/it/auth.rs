//! Bearer tokens and roles on the real server (gRPC and HTTP on
//! 127.0.0.1:0, `[auth]` on): no or an unknown token is UNAUTHENTICATED /
//! 401, a robot token cannot touch another robot, a planner cannot ingest,
//! an admin can do everything, the health and metrics routes stay open.

use crate::it::common::lattice;
use crate::it::service::{client, cloud, pose, spot_nav2, test_config};
use std::net::SocketAddr;
use tonic::Code;
use unrealnet::api::pb;
use unrealnet::config::Config;
use unrealnet::server::{self, Running};
use unrealnet::service::auth::token_sha256_hex;

pub(super) const ROBOT_A: &str = "unrealnet_test_robot_a";
pub(super) const FLEET: &str = "unrealnet_test_fleet";
const PLANNER: &str = "unrealnet_test_planner";
pub(super) const ADMIN: &str = "unrealnet_test_admin";

pub(super) fn tokens_file(dir: &std::path::Path) -> std::path::PathBuf {
    let entry = |name: &str, token: &str, role: &str, robots: &str| {
        format!(
            "[[tokens]]\nname = \"{name}\"\nsha256 = \"{}\"\nrole = \"{role}\"\n{robots}\n",
            token_sha256_hex(token)
        )
    };
    let text = [
        entry("robot-a", ROBOT_A, "robot", "robots = [\"a\"]"),
        entry("fleet", FLEET, "robot", "robots = [\"fleet-*\"]"),
        entry("planner", PLANNER, "planner", ""),
        entry("admin", ADMIN, "admin", ""),
    ]
    .concat();
    let p = dir.join("tokens.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// The server with auth on (and the tokens file's folder, kept alive).
async fn authed_server() -> (Running, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let mut c: Config = (*test_config(None)).clone();
    c.auth.enabled = true;
    c.auth.tokens_file = Some(tokens_file(dir.path()));
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    assert!(r.service.auth().enabled());
    (r, dir)
}

pub(super) fn xyz() -> Vec<f32> {
    lattice(2.0, 0.1, |x, _| 0.1 * x)
        .xyz()
        .iter()
        .flatten()
        .copied()
        .collect()
}

pub(super) fn req<T>(msg: T, auth: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    if let Some(a) = auth {
        r.metadata_mut().insert("authorization", a.parse().unwrap());
    }
    r
}

pub(super) fn bearer(token: &str) -> Option<String> {
    Some(format!("Bearer {token}"))
}

pub(super) fn robot_cloud(robot: &str) -> pb::RobotCloud {
    pb::RobotCloud {
        robot_id: robot.into(),
        cloud: Some(cloud(xyz(), 1)),
        map_from_sensor: Some(pose(0.0, 0.0)),
        sequence: 0,
        ..Default::default()
    }
}

fn code<T: std::fmt::Debug>(r: Result<tonic::Response<T>, tonic::Status>) -> Code {
    match r {
        Ok(_) => Code::Ok,
        Err(s) => s.code(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_tokens_roles_and_robot_scopes() {
    let (r, _dir) = authed_server().await;
    let mut c = client(&r).await;
    let [robot_a, fleet, planner, admin] = [ROBOT_A, FLEET, PLANNER, ADMIN].map(bearer);
    let (robot_a, fleet, planner, admin) = (
        robot_a.as_deref(),
        fleet.as_deref(),
        planner.as_deref(),
        admin.as_deref(),
    );

    // no, malformed or unknown credentials
    for auth in [
        None,
        Some("Bearer nope"),
        Some(ROBOT_A),
        Some("Basic dXNlcg=="),
    ] {
        let e = c
            .ingest_cloud(req(robot_cloud("a"), auth))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{auth:?}: {e:?}");
        assert!(!e.message().contains(ROBOT_A), "{}", e.message());
    }
    let e = c
        .list_robots(req(pb::ListRobotsRequest {}, None))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    assert!(r.service.robots().unwrap().is_empty());
    // the robot list: planners and admins (listed before any robot exists)
    for (auth, want) in [
        (planner, Code::Ok),
        (admin, Code::Ok),
        (robot_a, Code::PermissionDenied),
    ] {
        let got = code(c.list_robots(req(pb::ListRobotsRequest {}, auth)).await);
        assert_eq!(got, want, "{auth:?}");
    }

    // a robot token for robot a, ingesting for b: refused, b's map not made
    let e = c
        .ingest_cloud(req(robot_cloud("b"), robot_a))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    assert!(e.message().contains("robot-a"), "{}", e.message());
    let e = c
        .get_fused_map(req(
            pb::GetFusedMapRequest {
                robot_id: "b".into(),
            },
            admin,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // ... and for a: fused
    let out = c
        .ingest_cloud(req(robot_cloud("a"), robot_a))
        .await
        .unwrap()
        .into_inner();
    assert!(out.cells_updated > 0);
    // the glob scope
    assert_eq!(
        code(c.ingest_cloud(req(robot_cloud("fleet-7"), fleet)).await),
        Code::Ok
    );
    assert_eq!(
        code(c.ingest_cloud(req(robot_cloud("fleex-7"), fleet)).await),
        Code::PermissionDenied
    );
    assert_eq!(
        code(c.ingest_cloud(req(robot_cloud("a"), fleet)).await),
        Code::PermissionDenied
    );

    // a robot reads its own robots only
    let own = pb::GetFusedMapRequest {
        robot_id: "a".into(),
    };
    assert_eq!(
        code(c.get_fused_map(req(own.clone(), robot_a)).await),
        Code::Ok
    );
    assert_eq!(
        code(c.get_fused_map(req(own.clone(), fleet)).await),
        Code::PermissionDenied
    );
    assert_eq!(
        code(c.query_traversability(req(spot_nav2("a"), robot_a)).await),
        Code::Ok
    );
    assert_eq!(
        code(
            c.query_traversability(req(spot_nav2("fleet-7"), robot_a))
                .await
        ),
        Code::PermissionDenied
    );
    let sub = |robot: &str| pb::SubscribeCostMapsRequest {
        robot_id: robot.into(),
        limits: spot_nav2(robot).limits,
        method: pb::TraversabilityMethod::Probabilistic as i32,
        risk_tolerance: 0.2,
        encoding: pb::CostEncoding::Nav2 as i32,
        ..Default::default()
    };
    assert_eq!(
        code(c.subscribe_cost_maps(req(sub("fleet-7"), robot_a)).await),
        Code::PermissionDenied
    );
    assert_eq!(
        code(c.list_robots(req(pb::ListRobotsRequest {}, robot_a)).await),
        Code::PermissionDenied
    );
    let predict = || pb::PredictFeaturesRequest {
        cloud: Some(cloud(xyz(), 1)),
        map_from_sensor: None,
    };
    assert_eq!(
        code(c.predict_features(req(predict(), robot_a)).await),
        Code::PermissionDenied
    );
    assert_eq!(
        code(
            c.get_model_info(req(pb::GetModelInfoRequest {}, robot_a))
                .await
        ),
        Code::Ok
    );

    // a planner queries and reads, never ingests
    let seq = r.service.fused_map("a").unwrap().sequence;
    assert_eq!(
        code(c.ingest_cloud(req(robot_cloud("a"), planner)).await),
        Code::PermissionDenied
    );
    assert_eq!(r.service.fused_map("a").unwrap().sequence, seq);
    assert_eq!(
        code(
            c.query_traversability(req(spot_nav2("fleet-7"), planner))
                .await
        ),
        Code::Ok
    );
    assert_eq!(
        code(c.get_fused_map(req(own.clone(), planner)).await),
        Code::Ok
    );
    assert_eq!(
        code(c.predict_features(req(predict(), planner)).await),
        Code::Ok
    );
    let mut stream = c
        .subscribe_cost_maps(req(sub("a"), planner))
        .await
        .unwrap()
        .into_inner();

    // an admin does everything
    assert_eq!(
        code(c.ingest_cloud(req(robot_cloud("a"), admin)).await),
        Code::Ok
    );
    let first = tokio::time::timeout(std::time::Duration::from_secs(60), stream.message())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(first.robot_id, "a");
    drop(stream);

    // grpc.health stays open
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", r.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let h = tonic_health::pb::health_client::HealthClient::new(channel)
        .check(tonic_health::pb::HealthCheckRequest {
            service: String::new(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        h.status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    r.shutdown().await;
}

/// One HTTP/1.1 request over a fresh connection: (status, head, body).
pub(super) async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    auth: Option<&str>,
    body: &[u8],
) -> (u16, String, serde_json::Value) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let auth = auth.map_or(String::new(), |a| format!("Authorization: {a}\r\n"));
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).await.unwrap();
    s.write_all(body).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let header = String::from_utf8_lossy(&buf[..split]).to_ascii_lowercase();
    let code = header.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body = serde_json::from_slice(&buf[split + 4..]).unwrap_or(serde_json::Value::Null);
    (code, header, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn http_tokens_roles_and_robot_scopes() {
    let (r, _dir) = authed_server().await;
    let a = r.http_addr;
    let [robot_a, planner, admin] = [ROBOT_A, PLANNER, ADMIN].map(bearer);
    let (robot_a, planner, admin) = (robot_a.as_deref(), planner.as_deref(), admin.as_deref());
    let body = serde_json::to_vec(&serde_json::json!({
        "xyz_m": xyz(), "map_from_sensor": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "stamp_ns": 1
    }))
    .unwrap();

    // no, malformed or unknown credentials: 401 with WWW-Authenticate, before the body is read
    for auth in [None, Some("Bearer nope"), Some(ROBOT_A)] {
        let (code, head, json) = http(a, "POST", "/v1/robots/a/cloud", auth, &body).await;
        assert_eq!(code, 401, "{auth:?}: {json}");
        assert!(head.contains("www-authenticate: bearer"), "{head}");
        assert_eq!(json["error"]["code"], "unauthenticated", "{json}");
        assert!(!json.to_string().contains(ROBOT_A), "{json}");
    }
    for path in [
        "/v1/robots",
        "/v1/model",
        "/v1/robots/a/map",
        "/v1/nothing-here",
    ] {
        assert_eq!(http(a, "GET", path, None, b"").await.0, 401, "{path}");
    }
    assert!(r.service.robots().unwrap().is_empty());
    // the robot list: planners and admins (listed before any robot exists)
    let (code, _, json) = http(a, "GET", "/v1/robots", planner, b"").await;
    assert_eq!(code, 200, "{json}");
    assert_eq!(json["robots"], serde_json::json!([]), "{json}");
    assert_eq!(http(a, "GET", "/v1/robots", admin, b"").await.0, 200);

    // robot a's token ingesting for b: 403, b's map not made
    let (code, _, json) = http(a, "POST", "/v1/robots/b/cloud", robot_a, &body).await;
    assert_eq!(code, 403, "{json}");
    assert_eq!(json["error"]["code"], "permission_denied", "{json}");
    assert_eq!(http(a, "GET", "/v1/robots/b/map", admin, b"").await.0, 404);
    // an escaped id could match a scope its decoded form does not
    assert_eq!(
        http(a, "POST", "/v1/robots/%61/cloud", robot_a, &body)
            .await
            .0,
        403
    );
    // ... and for a: fused
    let (code, _, json) = http(a, "POST", "/v1/robots/a/cloud", robot_a, &body).await;
    assert_eq!(code, 200, "{json}");
    assert!(json["cells_updated"].as_u64().unwrap() > 0);
    assert_eq!(
        http(a, "GET", "/v1/robots/a/map", robot_a, b"").await.0,
        200
    );
    let costmap = "/v1/robots/a/costmap?profile=spot&encoding=nav2";
    assert_eq!(http(a, "GET", costmap, robot_a, b"").await.0, 200);
    assert_eq!(http(a, "GET", "/v1/robots", robot_a, b"").await.0, 403);
    assert_eq!(http(a, "POST", "/v1/predict", robot_a, &body).await.0, 403);
    assert_eq!(http(a, "GET", "/v1/model", robot_a, b"").await.0, 200);

    // a planner: reads and queries, no ingestion
    let seq = r.service.fused_map("a").unwrap().sequence;
    assert_eq!(
        http(a, "POST", "/v1/robots/a/cloud", planner, &body)
            .await
            .0,
        403
    );
    assert_eq!(r.service.fused_map("a").unwrap().sequence, seq);
    assert_eq!(http(a, "GET", costmap, planner, b"").await.0, 200);
    assert_eq!(
        http(a, "GET", "/v1/robots/a/layers/slope.png", planner, b"")
            .await
            .0,
        200
    );
    assert_eq!(http(a, "POST", "/v1/predict", planner, &body).await.0, 200);
    // the browser view's ?access_token= (taken out before the handler's own
    // parameter check, which refuses unknown parameters)
    let q = format!("/v1/robots/a/costmap?profile=spot&access_token={PLANNER}&encoding=nav2");
    let (code, _, json) = http(a, "GET", &q, None, b"").await;
    assert_eq!(code, 200, "{json}");
    let q = format!("/v1/robots?access_token={ROBOT_A}");
    assert_eq!(http(a, "GET", &q, None, b"").await.0, 403);
    assert_eq!(
        http(a, "GET", "/v1/robots?access_token=nope", None, b"")
            .await
            .0,
        401
    );

    // an admin: everything
    assert_eq!(
        http(a, "POST", "/v1/robots/c/cloud", admin, &body).await.0,
        200
    );
    assert_eq!(http(a, "GET", "/v1/nothing-here", admin, b"").await.0, 404);

    // open routes
    for path in ["/", "/healthz", "/readyz", "/metrics"] {
        assert_eq!(http(a, "GET", path, None, b"").await.0, 200, "{path}");
    }
    let text = r.service.metrics.encode();
    assert!(
        text.contains("unrealnet_requests_total{frontend=\"http\",outcome=\"unauthenticated\"}"),
        "{text}"
    );
    assert!(
        text.contains("unrealnet_requests_total{frontend=\"http\",outcome=\"permission_denied\"}"),
        "{text}"
    );
    r.shutdown().await;
}

#[test]
fn auth_is_off_by_default_and_bad_settings_are_named() {
    let c = Config::default();
    assert!(!c.auth.enabled && c.auth.tokens_file.is_none());
    c.clone().into_valid().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let good = tokens_file(dir.path());
    let mut on = c.clone();
    on.auth.enabled = true;
    let e = on.clone().into_valid().unwrap_err().to_string();
    assert!(e.contains("auth.tokens_file"), "{e}");
    // the environment names the file
    on.apply_vars(|k| (k == "UNREALNET_AUTH_TOKENS_FILE").then(|| good.display().to_string()))
        .unwrap();
    assert_eq!(on.auth.tokens_file.as_deref(), Some(good.as_path()));
    on.clone().into_valid().unwrap();
    for (text, field) in [
        (
            "[[tokens]]\nname = \"x\"\nsha256 = \"00\"\nrole = \"admin\"\n",
            "tokens[0].sha256",
        ),
        (
            &format!(
                "[[tokens]]\nname = \"x\"\nsha256 = \"{}\"\nrole = \"root\"\n",
                token_sha256_hex("t")
            ),
            "tokens[0].role",
        ),
        (
            &format!(
                "[[tokens]]\nname = \"x\"\nsha256 = \"{}\"\nrole = \"robot\"\n",
                token_sha256_hex("t")
            ),
            "tokens[0].robots",
        ),
        ("tokens = 3", "auth.tokens_file"),
    ] {
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, text).unwrap();
        on.auth.tokens_file = Some(p);
        let e = on.clone().into_valid().unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    // the deploy profiles turn auth on
    for f in ["deploy/unrealnet.toml", "deploy/unrealnet-robot.toml"] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
        let c = Config::from_file(&p).unwrap();
        assert!(c.auth.enabled && c.auth.tokens_file.is_some(), "{f}");
    }
}

/// One HTTP/2 frame: 9-byte header (length, type, flags, stream) + payload.
fn h2_frame(kind: u8, flags: u8, stream: u32, payload: &[u8]) -> Vec<u8> {
    let n = payload.len() as u32;
    let mut f = vec![(n >> 16) as u8, (n >> 8) as u8, n as u8, kind, flags];
    f.extend_from_slice(&stream.to_be_bytes());
    f.extend_from_slice(payload);
    f
}

/// An HPACK string literal (no Huffman coding; short strings only).
fn hpack_str(s: &str) -> Vec<u8> {
    assert!(s.len() < 127);
    let mut v = vec![s.len() as u8];
    v.extend_from_slice(s.as_bytes());
    v
}

/// Issue 27: an anonymous call is refused from its headers, before its
/// message is read. Over a raw HTTP/2 connection, an `IngestCloud` call
/// without a token announces a 60 MB message and sends only its first
/// bytes: the server answers it at once (a HEADERS frame on the call's
/// stream, UNAUTHENTICATED) instead of waiting for (and buffering) the
/// rest. (Not shown to fail on the code before the check moved: in this
/// setup that code answered early as well; the check in front of the
/// handlers makes it a rule, whatever the handler or codec does.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_anonymous_grpc_call_is_refused_before_its_body_is_read() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let (r, _dir) = authed_server().await;
    let mut s = tokio::net::TcpStream::connect(r.grpc_addr).await.unwrap();
    let mut out = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n".to_vec();
    out.extend(h2_frame(0x4, 0, 0, &[])); // SETTINGS
    let mut block = vec![0x83, 0x86]; // :method POST, :scheme http
    block.push(0x04); // :path, literal value
    block.extend(hpack_str("/unrealnet.v1.Unrealnet/IngestCloud"));
    block.push(0x01); // :authority
    block.extend(hpack_str(&r.grpc_addr.to_string()));
    block.extend([0x0f, 0x10]); // content-type (static index 31)
    block.extend(hpack_str("application/grpc"));
    block.push(0x00); // te: trailers (new name)
    block.extend(hpack_str("te"));
    block.extend(hpack_str("trailers"));
    out.extend(h2_frame(0x1, 0x4, 1, &block)); // HEADERS, END_HEADERS
    // the gRPC message prefix: not compressed, 60,000,000 bytes; then 16 of them
    let mut data = vec![0u8];
    data.extend(60_000_000u32.to_be_bytes());
    data.extend([0u8; 16]);
    out.extend(h2_frame(0x0, 0, 1, &data)); // DATA, stream stays open
    s.write_all(&out).await.unwrap();
    // read frames until a HEADERS frame on stream 1 (or 3 s pass)
    let mut buf = Vec::new();
    let answered = tokio::time::timeout(std::time::Duration::from_secs(3), async {
        let mut chunk = [0u8; 4096];
        loop {
            let n = s.read(&mut chunk).await.unwrap();
            assert!(n > 0, "the server closed the connection");
            buf.extend_from_slice(&chunk[..n]);
            let mut at = 0;
            while buf.len() >= at + 9 {
                let len = (usize::from(buf[at]) << 16)
                    | (usize::from(buf[at + 1]) << 8)
                    | usize::from(buf[at + 2]);
                let (kind, stream) = (
                    buf[at + 3],
                    u32::from_be_bytes([buf[at + 5], buf[at + 6], buf[at + 7], buf[at + 8]])
                        & 0x7fff_ffff,
                );
                if kind == 0x1 && stream == 1 {
                    return;
                }
                at += 9 + len;
            }
        }
    })
    .await;
    assert!(
        answered.is_ok(),
        "no answer on the call's stream within 3 s: the server waits for the body"
    );
    assert_eq!(
        crate::it::service::metric(
            &r.service,
            "unrealnet_requests_total",
            "outcome=\"unauthenticated\""
        ),
        1.0
    );
    r.shutdown().await;
}

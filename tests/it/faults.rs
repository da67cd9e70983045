//! Faults and bounded work (issue 18): deadlines that stop the server's
//! work, connection limits and timeouts, bounded cost-map streams, and a
//! SIGTERM that ends open streams and half-sent requests within the grace
//! period.

use crate::it::hostile::{custom_radius, inline_map};
use crate::it::service::{HttpClient, client, free_port, ingest, ouster_xyz, spot_nav2};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use unrealnet::api::pb;
use unrealnet::config::Config;
use unrealnet::server;

fn base_config() -> Config {
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    c.zenoh.enabled = false;
    c
}

/// The value of the metric line starting with `prefix` (0 when absent).
async fn metric(http: std::net::SocketAddr, prefix: &str) -> f64 {
    let (code, body) = HttpClient::new()
        .get(&format!("http://{http}/metrics"))
        .await;
    assert_eq!(code, 200);
    String::from_utf8(body)
        .unwrap()
        .lines()
        .find(|l| l.starts_with(prefix))
        .map_or(0.0, |l| l.rsplit(' ').next().unwrap().parse().unwrap())
}

/// An inline map of `side` x `side` flat, free cells of `cell_m` whose Nav2
/// answer with an inscribed radius of `radius_m` costs seconds of inflation.
fn slow_query(side: u32, cell_m: f64, radius_m: f64) -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(pb::traversability_request::Source::InlineMap(inline_map(
            side, cell_m,
        ))),
        limits: Some(custom_radius(radius_m)),
        encoding: pb::CostEncoding::Nav2 as i32,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_past_its_deadline_stops_its_work() {
    let mut c = base_config();
    c.limits.max_inline_map_cells = 1_000_000;
    c.limits.max_inscribed_radius_cells = 400;
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let mut g = client(&r).await;
    // 800 x 800 cells of 1.25 cm, 5 m = 400 cells of inflation: seconds
    let q = slow_query(800, 0.0125, 5.0);
    let mut req = tonic::Request::new(q.clone());
    req.set_timeout(Duration::from_millis(300));
    let t = Instant::now();
    let e = g.query_traversability(req).await.unwrap_err();
    // the client's own timer and the server's answer race
    assert!(
        matches!(
            e.code(),
            tonic::Code::DeadlineExceeded | tonic::Code::Cancelled
        ),
        "{e:?}"
    );
    // the server, not only the client, gave up: its stage counter says so,
    // and no traversability was finished for it
    let stopped = "unrealnet_deadline_exceeded_total{stage=\"traversability\"}";
    let mut waited = 0;
    while metric(r.http_addr, stopped).await < 1.0 {
        assert!(waited < 100, "the server did not stop the query's work");
        tokio::time::sleep(Duration::from_millis(50)).await;
        waited += 1;
    }
    let took = t.elapsed();
    assert!(took < Duration::from_secs(3), "stopped after {took:?}");
    assert_eq!(
        metric(
            r.http_addr,
            "unrealnet_stage_seconds_count{stage=\"traversability\"}"
        )
        .await,
        0.0
    );
    // the server is free again at once: a small query is answered
    let small = slow_query(20, 0.05, 0.2);
    let t = Instant::now();
    let ok = g.query_traversability(small).await.unwrap().into_inner();
    assert_eq!(ok.nav2_cost.len(), 400);
    assert!(t.elapsed() < Duration::from_secs(2));

    // HTTP: a malformed timeout header is refused by name, a tiny one stops
    // the query on the fused map
    ingest(&mut g, "d1", ouster_xyz(), 1, 0.0).await;
    let (code, body) = HttpClient::new()
        .get(&format!(
            "http://{}/v1/robots/d1/costmap?profile=spot",
            r.http_addr
        ))
        .await;
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&body));
    let raw = |timeout: &'static str| {
        let addr = r.http_addr;
        async move {
            let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
            let head = format!(
                "GET /v1/robots/d1/costmap?profile=spot HTTP/1.1\r\nHost: x\r\nConnection: close\r\nx-request-timeout-ms: {timeout}\r\n\r\n"
            );
            s.write_all(head.as_bytes()).await.unwrap();
            let mut buf = Vec::new();
            s.read_to_end(&mut buf).await.unwrap();
            String::from_utf8_lossy(&buf).to_string()
        }
    };
    let bad = raw("soon").await;
    assert!(
        bad.starts_with("HTTP/1.1 400") && bad.contains("x-request-timeout-ms"),
        "{bad}"
    );
    let late = raw("0").await;
    assert!(
        late.starts_with("HTTP/1.1 504") && late.contains("deadline_exceeded"),
        "{late}"
    );
    r.shutdown().await;
}

/// Reads from `s` until EOF or an error; true when the server closed it.
async fn closed_by_server(s: &mut tokio::net::TcpStream, within: Duration) -> bool {
    let mut buf = [0u8; 256];
    match tokio::time::timeout(within, s.read(&mut buf)).await {
        Ok(Ok(0)) | Ok(Err(_)) => true,
        Ok(Ok(_)) | Err(_) => false,
    }
}

/// A keep-alive HTTP connection to `addr` that sent a request and got its
/// answer: in use, so never evicted for a newcomer.
async fn busy_connection(addr: std::net::SocketAddr) -> tokio::net::TcpStream {
    let mut b = tokio::net::TcpStream::connect(addr).await.unwrap();
    b.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = [0u8; 256];
    let n = tokio::io::AsyncReadExt::read(&mut b, &mut buf)
        .await
        .unwrap();
    assert!(
        buf[..n].starts_with(b"HTTP/1.1 200"),
        "{:?}",
        String::from_utf8_lossy(&buf[..n])
    );
    b
}

/// Issue 27: the health listener (`server.health_addr`) has connection
/// limits of its own. With every per-IP slot of the API's listener held by
/// connections in use (they sent a request, so none is evicted), a probe
/// from that address is refused there but answered on the health listener,
/// and so is a scrape of `/metrics`; the API's routes are not served there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_health_listener_answers_when_the_api_is_full() {
    let mut c = base_config();
    c.server.max_connections_per_ip = 3;
    c.server.health_addr = "127.0.0.1:0".into();
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let (addr, health) = (r.http_addr, r.health_addr.expect("a health listener"));
    let mut busy = Vec::new();
    for _ in 0..3 {
        busy.push(busy_connection(addr).await);
    }
    let mut locked_out = tokio::net::TcpStream::connect(addr).await.unwrap();
    assert!(closed_by_server(&mut locked_out, Duration::from_millis(500)).await);
    let t = Instant::now();
    let (code, body) = HttpClient::new()
        .get(&format!("http://{health}/healthz"))
        .await;
    let took = t.elapsed();
    assert_eq!((code, body.as_slice()), (200, b"ok\n".as_slice()));
    assert!(took < Duration::from_millis(500), "{took:?}");
    let (code, body) = HttpClient::new()
        .get(&format!("http://{health}/metrics"))
        .await;
    assert_eq!(code, 200);
    assert!(
        String::from_utf8(body)
            .unwrap()
            .contains("unrealnet_connections_closed_total")
    );
    let (code, _) = HttpClient::new()
        .get(&format!("http://{health}/readyz"))
        .await;
    assert_eq!(code, 200);
    let (code, _) = HttpClient::new()
        .get(&format!("http://{health}/v1/robots"))
        .await;
    assert_eq!(code, 404, "the API is not served on the health listener");
    drop(busy);
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_are_limited_and_silent_ones_time_out() {
    let mut c = base_config();
    c.server.max_connections_per_ip = 3;
    c.server.header_timeout_s = 1.0;
    c.server.keepalive_s = 1.0;
    c.server.idle_timeout_s = 2.0;
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let addr = r.http_addr;
    let mut silent = Vec::new();
    for _ in 0..3 {
        silent.push(tokio::net::TcpStream::connect(addr).await.unwrap());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    // the limit is full of sockets that never sent a byte: a fourth from the
    // same address (a health probe) evicts the oldest of them instead of
    // being locked out (issue 27)
    let (code, _) = HttpClient::new()
        .get(&format!("http://{addr}/healthz"))
        .await;
    assert_eq!(code, 200, "a probe gets through idle sockets");
    assert!(closed_by_server(&mut silent[0], Duration::from_millis(500)).await);
    // the other silent ones are closed after header_timeout_s
    let t = Instant::now();
    for s in &mut silent[1..] {
        assert!(closed_by_server(s, Duration::from_secs(3)).await);
    }
    let waited = t.elapsed();
    assert!(
        waited > Duration::from_millis(500),
        "closed after {waited:?}"
    );
    // connections that are in use are not evicted: with three keep-alive
    // connections that sent a request, a fourth is closed at once
    let mut busy = Vec::new();
    for _ in 0..3 {
        busy.push(busy_connection(addr).await);
    }
    let mut fourth = tokio::net::TcpStream::connect(addr).await.unwrap();
    assert!(closed_by_server(&mut fourth, Duration::from_millis(500)).await);
    drop(busy);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (code, _) = HttpClient::new()
        .get(&format!("http://{addr}/healthz"))
        .await;
    assert_eq!(code, 200);
    // a slow-loris request (headers never finished) is cut too
    let mut slow = tokio::net::TcpStream::connect(addr).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    assert!(closed_by_server(&mut slow, Duration::from_secs(3)).await);
    let text = |reason: &str| {
        format!("unrealnet_connections_closed_total{{frontend=\"http\",reason=\"{reason}\"}}")
    };
    assert!(metric(addr, &text("limit_per_ip")).await >= 1.0);
    let firsts = metric(addr, &text("first_byte_timeout")).await
        + metric(addr, &text("header_timeout")).await;
    let (_, all) = HttpClient::new()
        .get(&format!("http://{addr}/metrics"))
        .await;
    let all = String::from_utf8(all).unwrap();
    let closed: Vec<&str> = all
        .lines()
        .filter(|l| l.contains("connections_closed"))
        .collect();
    // two silent ones timed out, one was evicted; and the slow loris
    assert!(firsts >= 3.0, "{closed:?}");
    assert!(metric(addr, &text("evicted")).await >= 1.0, "{closed:?}");
    // gRPC shares the loop: a silent connection there is closed as well
    let mut g = tokio::net::TcpStream::connect(r.grpc_addr).await.unwrap();
    assert!(closed_by_server(&mut g, Duration::from_secs(3)).await);
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cost_map_streams_are_bounded_and_freed_when_abandoned() {
    let mut c = base_config();
    c.server.max_subscriptions = 2;
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let mut g = client(&r).await;
    ingest(&mut g, "s1", ouster_xyz(), 1, 0.0).await;
    let sub = || {
        let q = spot_nav2("s1");
        pb::SubscribeCostMapsRequest {
            robot_id: "s1".into(),
            limits: q.limits,
            method: q.method,
            risk_tolerance: q.risk_tolerance,
            encoding: q.encoding,
            ros_layout: false,
            ..Default::default()
        }
    };
    let a = g.subscribe_cost_maps(sub()).await.unwrap().into_inner();
    let b = g.subscribe_cost_maps(sub()).await.unwrap().into_inner();
    let e = g.subscribe_cost_maps(sub()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("server.max_subscriptions"), "{e:?}");
    // a client that walks away frees its place without any map update
    drop(a);
    let mut waited = 0;
    let third = loop {
        match g.subscribe_cost_maps(sub()).await {
            Ok(s) => break s.into_inner(),
            Err(e) => {
                assert_eq!(e.code(), tonic::Code::ResourceExhausted);
                assert!(waited < 50, "the abandoned stream kept its place");
                tokio::time::sleep(Duration::from_millis(100)).await;
                waited += 1;
            }
        }
    };
    drop((b, third));
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_ends_streams_and_half_sent_requests_and_exits_within_grace() {
    let (http, grpc) = (free_port(), free_port());
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("unrealnet.toml");
    std::fs::write(
        &cfg,
        format!(
            "[server]\nhttp_addr = \"127.0.0.1:{http}\"\ngrpc_addr = \"127.0.0.1:{grpc}\"\nshutdown_grace_s = 2.0\n[zenoh]\nenabled = false\n"
        ),
    )
    .unwrap();
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args(["serve", "--config"])
        .arg(&cfg)
        .arg("--model")
        .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx"))
        .stderr(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let url = format!("http://127.0.0.1:{grpc}");
    let mut g = loop {
        match pb::unrealnet_client::UnrealnetClient::connect(url.clone()).await {
            Ok(c) => break c.max_encoding_message_size(64 << 20),
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    };
    ingest(&mut g, "t1", ouster_xyz(), 1, 0.0).await;
    let q = spot_nav2("t1");
    let mut stream = g
        .subscribe_cost_maps(pb::SubscribeCostMapsRequest {
            robot_id: "t1".into(),
            limits: q.limits,
            method: q.method,
            risk_tolerance: q.risk_tolerance,
            encoding: q.encoding,
            ros_layout: false,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    // a request whose body never finishes
    let mut half = tokio::net::TcpStream::connect(("127.0.0.1", http))
        .await
        .unwrap();
    half.write_all(
        b"POST /v1/predict HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\nContent-Length: 1200\r\n\r\n0123456789",
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let pid = child.id().unwrap().to_string();
    let t = Instant::now();
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    assert!(kill.success());
    // the stream ends with a final status naming the shutdown
    let end = tokio::time::timeout(Duration::from_secs(2), stream.message())
        .await
        .expect("the stream was not ended at shutdown");
    let e = end.expect_err("a status, not a message");
    assert_eq!(e.code(), tonic::Code::Unavailable, "{e:?}");
    assert!(e.message().contains("shutting down"), "{e:?}");
    let status = tokio::time::timeout(Duration::from_secs(6), child.wait())
        .await
        .expect("still running 6 s after SIGTERM (grace 2 s)")
        .unwrap();
    let took = t.elapsed();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .await
        .unwrap();
    assert!(status.success(), "exit {status:?}: {err}");
    assert!(
        took < Duration::from_secs(4),
        "exited after {took:?}: {err}"
    );
    // the half-sent request's connection was dropped, not left hanging
    assert!(closed_by_server(&mut half, Duration::from_secs(1)).await);
}

/// Robot `id` as ListRobots shows it.
async fn listed(
    g: &mut pb::unrealnet_client::UnrealnetClient<tonic::transport::Channel>,
    id: &str,
) -> pb::RobotStatus {
    g.list_robots(pb::ListRobotsRequest {})
        .await
        .unwrap()
        .into_inner()
        .robots
        .into_iter()
        .find(|s| s.robot_id == id)
        .unwrap()
}

/// Issue 27: request bodies in flight share one budget
/// (`server.max_request_bytes_in_flight`). An HTTP upload that has sent
/// 1.5 of its 2 MB holds that much; a gRPC scan of 1.3 MB beside it would
/// pass the 2 MiB budget and is refused RESOURCE_EXHAUSTED, naming it,
/// instead of both summing in memory (the old code buffered both). Once the
/// upload is gone the same scan is fused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_bytes_in_flight_share_one_budget() {
    let mut c = base_config();
    c.server.max_message_bytes = 2 << 20;
    c.server.max_request_bytes_in_flight = 2 << 20;
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let mut upload = tokio::net::TcpStream::connect(r.http_addr).await.unwrap();
    upload
        .write_all(
            b"POST /v1/robots/big/cloud HTTP/1.1\r\nHost: x\r\n\
              Content-Type: application/octet-stream\r\nContent-Length: 2000000\r\n\r\n",
        )
        .await
        .unwrap();
    upload.write_all(&vec![0u8; 1_500_000]).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut g = client(&r).await;
    let scan = || pb::RobotCloud {
        robot_id: "beside".into(),
        cloud: Some(crate::it::service::cloud(ouster_xyz(), 1)),
        map_from_sensor: Some(crate::it::service::pose(0.0, 0.0)),
        ..Default::default()
    };
    let e = g.ingest_cloud(scan()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("server.max_request_bytes_in_flight"),
        "{e:?}"
    );
    drop(upload);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let ok = g.ingest_cloud(scan()).await.unwrap().into_inner();
    assert_eq!(ok.robot_id, "beside");
    assert_eq!(
        r.service.request_bytes().available_permits(),
        2 << 20,
        "every byte given back"
    );
    r.shutdown().await;
}

/// A sender's absurd sequence number (2^64 - 1 after 2, then 2^63: the
/// poison of issue 27) is a restart of its numbering, counted apart; the
/// loss counter keeps reading the real gaps and never goes down.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_absurd_sequence_number_does_not_poison_the_loss_counter() {
    let r = server::start(base_config().into_valid().unwrap())
        .await
        .unwrap();
    let mut g = client(&r).await;
    let xyz = ouster_xyz();
    for (k, seq) in [1, 2, u64::MAX, 1 << 63, (1 << 63) + 3]
        .into_iter()
        .enumerate()
    {
        g.ingest_cloud(pb::RobotCloud {
            robot_id: "seq1".into(),
            cloud: Some(crate::it::service::cloud(xyz.clone(), 1 + k as u64)),
            map_from_sensor: Some(crate::it::service::pose(0.0, 0.0)),
            sequence: seq,
            ..Default::default()
        })
        .await
        .unwrap();
    }
    let s = &listed(&mut g, "seq1").await;
    assert_eq!(
        s.scans_lost_in_transport, 2,
        "only 2^63 + 1 and + 2 are missing: {s:?}"
    );
    let lost = metric(
        r.http_addr,
        "unrealnet_scans_lost_in_transport_total{robot=\"seq1\"}",
    )
    .await;
    let restarts = metric(
        r.http_addr,
        "unrealnet_sequence_restarts_total{robot=\"seq1\"}",
    )
    .await;
    assert_eq!((lost, restarts), (2.0, 1.0));
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rate_limits_sequence_gaps_and_oversize_payloads_are_counted() {
    let port = free_port();
    let mut c = base_config();
    // one scan per 5 s (bursts of 1): the third scan in a row is refused
    c.limits.max_scans_per_s = 0.2;
    c.server.max_message_bytes = 4 << 20;
    c.zenoh.enabled = true;
    c.zenoh.listen = vec![format!("tcp/127.0.0.1:{port}")];
    let r = server::start(c.into_valid().unwrap()).await.unwrap();
    let mut g = client(&r).await;
    let scan = |seq: u64| pb::RobotCloud {
        robot_id: "r1".into(),
        cloud: Some(crate::it::service::cloud(ouster_xyz(), seq)),
        map_from_sensor: Some(crate::it::service::pose(0.0, 0.0)),
        sequence: seq,
        ..Default::default()
    };
    g.ingest_cloud(scan(1)).await.unwrap();
    // a burst past 1 scan/s: refused by name, the robot's map untouched
    g.ingest_cloud(scan(2)).await.unwrap();
    let e = g.ingest_cloud(scan(3)).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("limits.max_scans_per_s"), "{e:?}");
    // number 4 never arrives
    tokio::time::sleep(Duration::from_millis(5200)).await;
    g.ingest_cloud(scan(5)).await.unwrap();
    let r1 = &listed(&mut g, "r1").await;
    assert!(r1.scans_rate_limited >= 1, "{r1:?}");
    // 3 was refused by the limit but arrived; 4 is the lost one
    assert_eq!(r1.scans_lost_in_transport, 1, "{r1:?}");
    assert_eq!(r1.scans_rate_limited, 1, "{r1:?}");
    assert_eq!(r1.scans_rejected, 0, "{r1:?}");
    let lost = metric(
        r.http_addr,
        "unrealnet_scans_lost_in_transport_total{robot=\"r1\"}",
    )
    .await;
    assert_eq!(lost, r1.scans_lost_in_transport as f64);

    // a Zenoh payload over server.max_message_bytes: dropped and counted
    let peer = crate::it::service::zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let big = vec![0u8; r.service.config().server.max_message_bytes + 1];
    peer.put("unrealnet/robots/r2/cloud", big).await.unwrap();
    let mut waited = 0;
    while metric(r.http_addr, "unrealnet_zenoh_oversize_payloads_total").await < 1.0 {
        assert!(waited < 100, "the oversize payload was not counted");
        tokio::time::sleep(Duration::from_millis(100)).await;
        waited += 1;
    }
    // and made no robot
    assert!(r.service.robot("r2").is_err());
    peer.close().await.unwrap();
    r.shutdown().await;
}

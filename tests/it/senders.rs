//! Admission per sender as well as per robot id (issue 27, item 1): one
//! token, one peer address without auth, or the anonymous Zenoh peers
//! together may bring at most `limits.max_robots_per_source` robots, so
//! one caller cannot take every slot of `limits.max_robots` with made-up
//! ids (the old code let a single caller fill all 64). Over real gRPC and
//! HTTP on loopback.

use super::auth::{ADMIN, FLEET, ROBOT_A, bearer, http, req, robot_cloud, tokens_file, xyz};
use crate::it::service::{client, metric, test_config};
use tonic::Code;
use unrealnet::config::Config;
use unrealnet::server;

fn config(auth: Option<&std::path::Path>) -> Config {
    let mut c: Config = (*test_config(None)).clone();
    c.limits.max_robots = 8;
    c.limits.max_robots_per_source = 3;
    if let Some(dir) = auth {
        c.auth.enabled = true;
        c.auth.tokens_file = Some(tokens_file(dir));
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_token_cannot_take_every_robot_slot() {
    let dir = tempfile::tempdir().unwrap();
    let r = server::start(config(Some(dir.path())).into_valid().unwrap())
        .await
        .unwrap();
    let mut c = client(&r).await;
    let fleet = bearer(FLEET);
    for i in 0..3 {
        c.ingest_cloud(req(robot_cloud(&format!("fleet-{i}")), fleet.as_deref()))
            .await
            .unwrap();
    }
    // the fleet token's fourth new robot: refused, naming the limit
    let e = c
        .ingest_cloud(req(robot_cloud("fleet-3"), fleet.as_deref()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(
        e.message().contains("limits.max_robots_per_source") && e.message().contains("fleet-3"),
        "{}",
        e.message()
    );
    // its known robots still ingest; other senders still get slots
    c.ingest_cloud(req(robot_cloud("fleet-0"), fleet.as_deref()))
        .await
        .unwrap();
    c.ingest_cloud(req(robot_cloud("a"), bearer(ROBOT_A).as_deref()))
        .await
        .unwrap();
    // over HTTP the same token is the same sender
    let body = serde_json::to_vec(&serde_json::json!({
        "xyz_m": xyz(), "map_from_sensor": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "stamp_ns": 1
    }))
    .unwrap();
    let (code, _, json) = http(
        r.http_addr,
        "POST",
        "/v1/robots/fleet-4/cloud",
        fleet.as_deref(),
        &body,
    )
    .await;
    // (HTTP's one mapping of RESOURCE_EXHAUSTED)
    assert_eq!(code, 413, "{json}");
    assert!(json.to_string().contains("max_robots_per_source"), "{json}");
    let (code, _, json) = http(
        r.http_addr,
        "POST",
        "/v1/robots/fleet-4/cloud",
        bearer(ADMIN).as_deref(),
        &body,
    )
    .await;
    assert_eq!(code, 200, "{json}");
    assert_eq!(
        metric(&r.service, "unrealnet_robots_refused_per_source_total", ""),
        2.0
    );
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_auth_one_peer_address_cannot_take_every_robot_slot() {
    let r = server::start(config(None).into_valid().unwrap())
        .await
        .unwrap();
    let mut c = client(&r).await;
    for i in 0..3 {
        c.ingest_cloud(req(robot_cloud(&format!("r{i}")), None))
            .await
            .unwrap();
    }
    let e = c
        .ingest_cloud(req(robot_cloud("r3"), None))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("127.0.0.1"), "{}", e.message());
    // the robots it brought keep ingesting
    c.ingest_cloud(req(robot_cloud("r1"), None)).await.unwrap();
    assert_eq!(r.service.robots().unwrap().len(), 3);
    r.shutdown().await;
}

#[test]
fn a_zero_cap_is_refused_naming_the_key() {
    let mut c = Config::default();
    c.limits.max_robots_per_source = 0;
    let e = c.into_valid().unwrap_err().to_string();
    assert!(e.contains("limits.max_robots_per_source"), "{e}");
}

//! Zenoh authentication and access control (issue 18): the deploy example
//! `deploy/zenoh/router-acl.json5` itself (only its listen endpoint and the
//! path of its credentials file replaced), with the example credentials,
//! `robot-client.json5` and `service-client.json5`, on loopback with
//! multicast scouting off. A robot's session may put clouds for its own id
//! only: a put for another robot never reaches the service, while its own
//! put, sent after it on the same link, is fused; its cost map and the
//! answer to its query come back through the router. Sessions with a wrong
//! password or none are refused at the handshake. (The TLS sections of the
//! examples are commented out and not exercised here.)

use super::service::{cloud, eventually, free_port, ouster_xyz, pose, spot_nav2};
use prost::Message;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use unrealnet::api::pb;
use unrealnet::config::{Config, ValidConfig, ZenohConfig};
use unrealnet::server;
use unrealnet::service::Service;

fn deploy(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("deploy/zenoh")
        .join(name)
}

/// A user's password in the example credentials file.
fn password(user: &str) -> String {
    let text = std::fs::read_to_string(deploy("credentials.example.txt")).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(&format!("{user}:")))
        .unwrap_or_else(|| panic!("no `{user}` in credentials.example.txt"))
        .trim()
        .to_string()
}

/// `router-acl.json5` as text, its credentials file replaced by the example.
fn router_acl_text() -> String {
    let text = std::fs::read_to_string(deploy("router-acl.json5")).unwrap();
    let dict = "\"/etc/zenoh/credentials.txt\"";
    assert_eq!(
        text.matches(dict).count(),
        1,
        "router-acl.json5 no longer names {dict} once: update this test"
    );
    let example = deploy("credentials.example.txt");
    text.replace(dict, &serde_json::to_string(&example).unwrap())
}

fn endpoints(e: &str) -> String {
    serde_json::to_string(&[e]).unwrap()
}

/// The example router, in process, listening on `endpoint` only.
async fn router(endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::from_json5(&router_acl_text()).unwrap();
    c.insert_json5("listen/endpoints", &endpoints(endpoint))
        .unwrap();
    zenoh::open(c).await.unwrap()
}

/// `robot-client.json5` (robot fleet-a-01) connecting to `endpoint`; with
/// `login`, another user name and password.
async fn robot(endpoint: &str, login: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::from_file(deploy("robot-client.json5")).unwrap();
    c.insert_json5("connect/endpoints", &endpoints(endpoint))
        .unwrap();
    if let Some((user, pwd)) = login {
        c.insert_json5("transport/auth/usrpwd/user", &serde_json::to_string(user)?)?;
        c.insert_json5(
            "transport/auth/usrpwd/password",
            &serde_json::to_string(pwd)?,
        )?;
    }
    zenoh::open(c).await
}

/// A client without any credentials.
async fn anonymous(endpoint: &str) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"")?;
    c.insert_json5("connect/endpoints", &endpoints(endpoint))?;
    c.insert_json5("scouting/multicast/enabled", "false")?;
    zenoh::open(c).await
}

/// The service on ephemeral gRPC/HTTP ports, its Zenoh section set by `z`.
fn service_config(z: impl FnOnce(&mut ZenohConfig)) -> ValidConfig {
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    c.limits.max_points = 150_000;
    z(&mut c.zenoh);
    c.into_valid().unwrap()
}

/// The real Ouster frame as `robot`'s `RobotCloud`.
pub(super) fn robot_cloud(robot: &str, stamp_ns: u64) -> Vec<u8> {
    pb::RobotCloud {
        robot_id: robot.into(),
        cloud: Some(cloud(ouster_xyz(), stamp_ns)),
        map_from_sensor: Some(pose(0.0, 0.0)),
        ..Default::default()
    }
    .encode_to_vec()
}

/// Scans fused for `robot` (its map's update sequence); `None`: the service
/// does not know the robot (its slot is made when its first cloud is
/// decoded, before any fusion).
pub(super) fn fused(svc: &Arc<Service>, robot: &str) -> Option<u64> {
    svc.subscribe(robot).ok().map(|rx| *rx.borrow())
}

/// From fleet-a-01's session: a cloud for fleet-a-02, then its own. Its own
/// is fused; fleet-a-02 is then still unknown to the service. The service
/// handles the clouds of one subscriber in order and lists a robot as soon
/// as its cloud is decoded, so had fleet-a-02's (earlier, same link) cloud
/// come through, fleet-a-02 would be listed by now: without the ACL this
/// fails.
pub(super) async fn publish_for_self_and_other(a: &zenoh::Session, svc: &Arc<Service>) {
    a.put(
        "unrealnet/robots/fleet-a-02/cloud",
        robot_cloud("fleet-a-02", 1),
    )
    .await
    .unwrap();
    a.put(
        "unrealnet/robots/fleet-a-01/cloud",
        robot_cloud("fleet-a-01", 2),
    )
    .await
    .unwrap();
    eventually(60, "fleet-a-01's own cloud fused", || {
        fused(svc, "fleet-a-01").is_some_and(|n| n >= 1)
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        fused(svc, "fleet-a-02"),
        None,
        "a cloud for fleet-a-02 from fleet-a-01's session reached the service"
    );
}

/// The deployment: robots, the service (a client, `zenoh.config_file =
/// deploy/zenoh/service-client.json5`) and the router with access control.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_acl_confines_each_robot_to_its_own_keys() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let router = router(&endpoint).await;
    let cfg = service_config(|z| {
        z.mode = "client".into();
        z.connect = vec![endpoint.clone()];
        z.listen = Vec::new();
        z.config_file = Some(deploy("service-client.json5"));
    });
    let r = server::start(cfg).await.unwrap();
    let svc = r.service.clone();

    let a = robot(&endpoint, None).await.unwrap();
    let costmaps = a
        .declare_subscriber("unrealnet/robots/fleet-a-01/costmap")
        .await
        .unwrap();
    // its ROS 2 output, as a ROS node on that robot subscribes to it
    let occupancy = a
        .declare_subscriber(unrealnet::ros::rmw::data_key(
            0,
            "fleet-a-01/traversability/occupancy",
            &unrealnet::ros::rmw::OCCUPANCY_GRID,
        ))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await; // declarations
    publish_for_self_and_other(&a, &svc).await;
    // the cost map comes back to the robot through the router
    let sample = tokio::time::timeout(Duration::from_secs(20), costmaps.recv_async())
        .await
        .expect("fleet-a-01's cost map within 20 s")
        .unwrap();
    let t = pb::TraversabilityResponse::decode(&*sample.payload().to_bytes()).unwrap();
    assert_eq!(t.robot_id, "fleet-a-01");
    // so does its OccupancyGrid (the service-publishes-ros2 rule), with
    // rmw_zenoh's attachment
    let sample = tokio::time::timeout(Duration::from_secs(20), occupancy.recv_async())
        .await
        .unwrap_or_else(|_| {
            let m = svc.metrics.encode();
            let published: Vec<&str> = m.lines().filter(|l| l.contains("ros_published")).collect();
            panic!(
                "no OccupancyGrid for fleet-a-01 within 20 s; the service's counters: {published:?}"
            )
        })
        .unwrap();
    assert_eq!(sample.attachment().map(|a| a.len()), Some(33));
    // a transient-local subscriber on the robot that joins later (as
    // rmw_zenoh declares one) gets that map from the service's cache through
    // the router (the robot's and service's `@adv` history rules)
    let key = unrealnet::ros::rmw::data_key(
        0,
        "fleet-a-01/traversability/occupancy",
        &unrealnet::ros::rmw::OCCUPANCY_GRID,
    );
    let cached = super::ros2_out::latched_sample(&a, &key, Duration::from_secs(20))
        .await
        .expect("fleet-a-01's cached OccupancyGrid through the router within 20 s");
    assert_eq!(cached.payload().to_bytes(), sample.payload().to_bytes());
    // and so does the answer to its query
    let replies = a
        .get("unrealnet/query/costmap")
        .payload(spot_nav2("fleet-a-01").encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(20), replies.recv_async())
        .await
        .expect("a reply to fleet-a-01's query within 20 s")
        .unwrap();
    let t =
        pb::TraversabilityResponse::decode(&*reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(t.robot_id, "fleet-a-01");

    // the control: the very same message from fleet-a-02's own session is fused
    let b = robot(&endpoint, Some(("fleet-a-02", &password("fleet-a-02"))))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    b.put(
        "unrealnet/robots/fleet-a-02/cloud",
        robot_cloud("fleet-a-02", 1),
    )
    .await
    .unwrap();
    eventually(60, "fleet-a-02's cloud from its own session fused", || {
        fused(&svc, "fleet-a-02").is_some_and(|n| n >= 1)
    })
    .await;

    // a wrong password, or none, is refused at the handshake
    assert!(
        robot(&endpoint, Some(("fleet-a-01", "not-the-password")))
            .await
            .is_err(),
        "a wrong password opened a session"
    );
    assert!(
        anonymous(&endpoint).await.is_err(),
        "a session without credentials was let in"
    );

    a.close().await.unwrap();
    b.close().await.unwrap();
    r.shutdown().await;
    router.close().await.unwrap();
}

/// No router: the service's own peer session loads the router's file as
/// `zenoh.config_file` (its mode and endpoints replaced by the service
/// config) and enforces the same rules on the robots connecting to it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn service_peer_enforces_the_example_acl_itself() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("unrealnet-zenoh.json5");
    std::fs::write(&file, router_acl_text()).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = service_config(|z| {
        z.listen = vec![endpoint.clone()];
        z.config_file = Some(file.clone());
    });
    assert_eq!(cfg.zenoh.mode, "peer");
    let r = server::start(cfg).await.unwrap();
    let svc = r.service.clone();
    let a = robot(&endpoint, None).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    publish_for_self_and_other(&a, &svc).await;
    assert!(
        anonymous(&endpoint).await.is_err(),
        "a session without credentials was let in"
    );
    a.close().await.unwrap();
    r.shutdown().await;
}

#[test]
fn a_missing_or_broken_zenoh_config_file_is_refused_by_validation() {
    let mut c = Config::default();
    c.zenoh.config_file = Some(PathBuf::from("/nonexistent/zenoh.json5"));
    let e = unrealnet::api::validate(c.clone()).unwrap_err().to_string();
    assert!(
        e.contains("zenoh.config_file") && e.contains("/nonexistent/zenoh.json5"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json5");
    std::fs::write(&bad, "{ mode: \"peer\", access_control: { enabled: 3 } }").unwrap();
    c.zenoh.config_file = Some(bad);
    let e = unrealnet::api::validate(c.clone()).unwrap_err().to_string();
    assert!(e.contains("zenoh.config_file"), "{e}");
    // every deploy example loads, and our fields win over the file's
    for f in [
        "router-acl.json5",
        "robot-client.json5",
        "service-client.json5",
    ] {
        c.zenoh.config_file = Some(deploy(f));
        c.zenoh.listen = vec!["tcp/127.0.0.1:17447".into()];
        let z = unrealnet::api::zenoh::session_config(&c.zenoh).unwrap();
        assert_eq!(z.get_json("mode").unwrap(), "\"peer\"", "{f}");
        assert!(
            z.get_json("listen/endpoints")
                .unwrap()
                .contains("tcp/127.0.0.1:17447"),
            "{f}"
        );
        c.clone().into_valid().unwrap();
    }
    // disabled Zenoh does not look at the file
    c.zenoh.enabled = false;
    c.zenoh.config_file = Some(PathBuf::from("/nonexistent/zenoh.json5"));
    c.into_valid().unwrap();
}

/// Rules that parse but do not hold together fail when the session opens,
/// not silently.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_policy_naming_an_unknown_rule_fails_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("broken-acl.json5");
    let text = router_acl_text();
    let good = "\"fleet-a-01-publishes\", \"fleet-a-01-subscribes\"";
    assert_eq!(text.matches(good).count(), 1);
    std::fs::write(
        &file,
        text.replace(good, "\"no-such-rule\", \"fleet-a-01-subscribes\""),
    )
    .unwrap();
    let cfg = service_config(|z| z.config_file = Some(file.clone()));
    let e = unrealnet::api::zenoh::open(&cfg.zenoh, None)
        .await
        .map(drop)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Zenoh session"), "{e}");
}

/// A tokens file whose entries are named as the Zenoh users of
/// deploy/zenoh/credentials.example.txt: robots fleet-a-01 and fleet-a-02,
/// each for itself, and a planner. The dictionary's `unrealnet` user has no
/// entry.
pub(super) fn zenoh_tokens_file(dir: &std::path::Path) -> PathBuf {
    let entry = |name: &str, role: &str, robots: &str| {
        format!(
            "[[tokens]]\nname = \"{name}\"\nsha256 = \"{}\"\nrole = \"{role}\"\n{robots}\n",
            unrealnet::service::auth::token_sha256_hex(&format!("{name}-grpc-token"))
        )
    };
    let text = [
        entry("fleet-a-01", "robot", "robots = [\"fleet-a-01\"]"),
        entry("fleet-a-02", "robot", "robots = [\"fleet-a-02\"]"),
        entry("planner", "planner", ""),
    ]
    .concat();
    let p = dir.join("zenoh-tokens.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A config with `[auth]` on (the Zenoh users' tokens file) and the service a Zenoh peer
/// listening on `endpoint`, its session's base `zenoh_file` (if any).
fn authed_listener(dir: &std::path::Path, endpoint: &str, zenoh_file: Option<PathBuf>) -> Config {
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    c.limits.max_points = 150_000;
    c.auth.enabled = true;
    c.auth.tokens_file = Some(zenoh_tokens_file(dir));
    c.zenoh.mode = "peer".into();
    c.zenoh.listen = vec![endpoint.to_string()];
    c.zenoh.config_file = zenoh_file;
    c
}

/// A Zenoh config whose listener asks every peer for a login from
/// deploy/zenoh/credentials.example.txt.
fn login_listener_file(dir: &std::path::Path) -> PathBuf {
    let p = dir.join("listener.json5");
    let dict = serde_json::to_string(&deploy("credentials.example.txt")).unwrap();
    std::fs::write(
        &p,
        format!("{{ transport: {{ auth: {{ usrpwd: {{ dictionary_file: {dict} }} }} }} }}"),
    )
    .unwrap();
    p
}

/// Issue 27: with `[auth]` on, a Zenoh listener that lets anyone in is
/// refused at start (the old code served it: an anonymous put was fused
/// into any robot's map), unless the config says so explicitly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auth_on_with_an_anonymous_zenoh_listener_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let open = authed_listener(dir.path(), &endpoint, None);
    let e = unrealnet::api::validate(open.clone())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("zenoh.allow_anonymous") && e.contains(&endpoint),
        "{e}"
    );
    // server::start checks it too, before anything binds
    let e = server::start(open.clone().into_valid().unwrap())
        .await
        .err()
        .expect("started with an anonymous listener")
        .to_string();
    assert!(e.contains("zenoh.allow_anonymous"), "{e}");
    // said explicitly: allowed
    let mut allowed = open.clone();
    allowed.zenoh.allow_anonymous = true;
    unrealnet::api::validate(allowed).unwrap();
    // a listener that asks for a login, or none (client behind a router)
    let login = authed_listener(dir.path(), &endpoint, Some(login_listener_file(dir.path())));
    unrealnet::api::validate(login).unwrap();
    let mut client = open.clone();
    client.zenoh.mode = "client".into();
    client.zenoh.listen = Vec::new();
    client.zenoh.connect = vec![endpoint.clone()];
    unrealnet::api::validate(client).unwrap();
    // auth off: nothing to protect with it
    let mut off = open;
    off.auth.enabled = false;
    unrealnet::api::validate(off).unwrap();
}

/// Issue 27, over real Zenoh sessions: with `[auth]` on and the listener
/// asking for a login, an anonymous peer's cloud is never fused; a robot
/// that logs in is.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_auth_on_only_a_zenoh_peer_that_logs_in_is_fused() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = authed_listener(dir.path(), &endpoint, Some(login_listener_file(dir.path())));
    let r = server::start(unrealnet::api::validate(cfg).unwrap())
        .await
        .unwrap();
    let svc = r.service.clone();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // anonymous: the session is refused, or its put goes nowhere
    if let Ok(anon) = anonymous(&endpoint).await {
        anon.put(
            "unrealnet/robots/fleet-a-01/cloud",
            robot_cloud("fleet-a-01", 1),
        )
        .await
        .unwrap();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let _ = anon.close().await;
    }
    assert_eq!(
        fused(&svc, "fleet-a-01"),
        None,
        "an anonymous Zenoh put was fused with auth on"
    );
    // the robot logs in with its credentials
    let pwd = password("fleet-a-01");
    let a = robot(&endpoint, Some(("fleet-a-01", &pwd))).await.unwrap();
    a.put(
        "unrealnet/robots/fleet-a-01/cloud",
        robot_cloud("fleet-a-01", 2),
    )
    .await
    .unwrap();
    eventually(60, "the logged-in robot's cloud fused", || {
        fused(&svc, "fleet-a-01").is_some_and(|n| n >= 1)
    })
    .await;
    let _ = a.close().await;
    r.shutdown().await;
}

/// Issue 27: with `[auth]` on and no access control in its Zenoh config,
/// the service's listener holds every peer that logs in to the robots of
/// its tokens-file entry (the old code let any logged-in peer put for any
/// robot): fleet-a-01 cannot put fleet-a-02's cloud, nor can the planner or
/// the `unrealnet` user (in the Zenoh dictionary, not in the tokens file);
/// fleet-a-01's own cloud is fused, its cost map and its query's answer
/// come back; fleet-a-02's own session is fused (the control).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_auth_on_zenoh_peers_are_held_to_their_tokens_file_robots() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = authed_listener(dir.path(), &endpoint, Some(login_listener_file(dir.path())));
    let r = server::start(unrealnet::api::validate(cfg).unwrap())
        .await
        .unwrap();
    let svc = r.service.clone();
    for user in ["planner", "unrealnet"] {
        let s = robot(&endpoint, Some((user, &password(user))))
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        s.put(
            "unrealnet/robots/fleet-a-02/cloud",
            robot_cloud("fleet-a-02", 1),
        )
        .await
        .unwrap();
        tokio::time::sleep(Duration::from_millis(800)).await;
        assert_eq!(
            fused(&svc, "fleet-a-02"),
            None,
            "`{user}` put a cloud for fleet-a-02 over Zenoh"
        );
        s.close().await.unwrap();
    }
    let a = robot(&endpoint, None).await.unwrap(); // fleet-a-01
    let costmaps = a
        .declare_subscriber("unrealnet/robots/fleet-a-01/costmap")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await; // declarations
    publish_for_self_and_other(&a, &svc).await;
    let sample = tokio::time::timeout(Duration::from_secs(20), costmaps.recv_async())
        .await
        .expect("fleet-a-01's cost map within 20 s")
        .unwrap();
    let t = pb::TraversabilityResponse::decode(&*sample.payload().to_bytes()).unwrap();
    assert_eq!(t.robot_id, "fleet-a-01");
    let replies = a
        .get("unrealnet/query/costmap")
        .payload(spot_nav2("fleet-a-01").encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(20), replies.recv_async())
        .await
        .expect("a reply to fleet-a-01's query within 20 s")
        .unwrap();
    assert!(reply.result().is_ok());
    let b = robot(&endpoint, Some(("fleet-a-02", &password("fleet-a-02"))))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    b.put(
        "unrealnet/robots/fleet-a-02/cloud",
        robot_cloud("fleet-a-02", 3),
    )
    .await
    .unwrap();
    eventually(60, "fleet-a-02's cloud from its own session fused", || {
        fused(&svc, "fleet-a-02").is_some_and(|n| n >= 1)
    })
    .await;
    a.close().await.unwrap();
    b.close().await.unwrap();
    r.shutdown().await;
}

/// With `[auth]` on, a listener whose peers get the tokens file's access
/// control and a `zenoh.connect` beside it (whose router would match no
/// entry) is refused by validation, naming the key.
#[test]
fn a_tokens_acl_listener_that_also_connects_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut c = authed_listener(dir.path(), &endpoint, Some(login_listener_file(dir.path())));
    c.zenoh.connect = vec!["tcp/127.0.0.1:7447".into()];
    let e = unrealnet::api::validate(c).unwrap_err().to_string();
    assert!(e.contains("zenoh.connect"), "{e}");
}

//! The same cost-map question asked through gRPC, HTTP and Zenoh gets the
//! same answer: the query model (defaults and checks) lives in the service,
//! the front-ends only translate fields.

use super::service::{
    HttpClient, client, free_port, ingest, ouster_xyz, test_config, test_config_with, zenoh_peer,
};
use prost::Message;
use std::time::Duration;
use unrealnet::api::pb;
use unrealnet::server;

/// One answer, whatever door it came through: cells as `Option<f32>` (NaN
/// / null = unknown) or Nav2 bytes, and what the service says it used.
#[derive(Debug, PartialEq)]
struct Answer {
    probability: Vec<Option<f32>>,
    nav2: Vec<u8>,
    profile: String,
    method: String,
    risk_tolerance: f64,
    ros_layout: bool,
    sequence: u64,
    unknown: String,
    unknown_horizon_s: f64,
    unknown_cells: u64,
    unmeasured_cells: u64,
}

fn from_pb(t: &pb::TraversabilityResponse) -> Answer {
    Answer {
        probability: t
            .probability
            .iter()
            .map(|&p| p.is_finite().then_some(p))
            .collect(),
        nav2: t.nav2_cost.clone(),
        profile: t.profile_name.clone(),
        method: match t.method() {
            pb::TraversabilityMethod::Probabilistic => "probabilistic".into(),
            pb::TraversabilityMethod::Deterministic => "deterministic".into(),
        },
        risk_tolerance: t.risk_tolerance,
        ros_layout: t.ros_layout,
        sequence: t.sequence,
        unknown: match t.unknown() {
            pb::UnknownPolicy::Default => "default".into(),
            pb::UnknownPolicy::Unknown => "unknown".into(),
            pb::UnknownPolicy::Lethal => "lethal".into(),
            pb::UnknownPolicy::Inferred => "inferred".into(),
            pb::UnknownPolicy::Free => "free".into(),
            pb::UnknownPolicy::InView => "in_view".into(),
        },
        unknown_horizon_s: t.unknown_horizon_s,
        unknown_cells: t.unknown_cells,
        unmeasured_cells: t.unmeasured_cells,
    }
}

fn from_json(v: &serde_json::Value) -> Answer {
    let cells = v["cells"].as_array().expect("cells");
    let (probability, nav2) = if v["encoding"] == "nav2" {
        (
            Vec::new(),
            cells.iter().map(|c| c.as_u64().unwrap() as u8).collect(),
        )
    } else {
        (
            cells.iter().map(|c| c.as_f64().map(|p| p as f32)).collect(),
            Vec::new(),
        )
    };
    Answer {
        probability,
        nav2,
        profile: v["profile"]["name"].as_str().unwrap().into(),
        method: v["method"].as_str().unwrap().into(),
        risk_tolerance: v["risk_tolerance"].as_f64().unwrap(),
        ros_layout: v["ros_layout"].as_bool().unwrap(),
        sequence: v["sequence"].as_u64().unwrap(),
        unknown: v["unknown"].as_str().unwrap().into(),
        unknown_horizon_s: v["unknown_horizon_s"].as_f64().unwrap(),
        unknown_cells: v["unknown_cells"].as_u64().unwrap(),
        unmeasured_cells: v["unmeasured_cells"].as_u64().unwrap(),
    }
}

/// The gRPC / Zenoh form of a question about robot `robot`'s fused map.
fn request(robot: &str, profile: Option<&str>) -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(pb::traversability_request::Source::FusedRobot(robot.into())),
        limits: profile.map(|p| pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Profile(p.into())),
        }),
        ..Default::default()
    }
}

/// Asks over Zenoh's `unrealnet/query/costmap`: the answer or the error body.
async fn zenoh_ask(
    z: &zenoh::Session,
    req: &pb::TraversabilityRequest,
) -> Result<pb::TraversabilityResponse, String> {
    let replies = z
        .get("unrealnet/query/costmap")
        .payload(req.encode_to_vec())
        .await
        .unwrap();
    let reply = tokio::time::timeout(Duration::from_secs(10), replies.recv_async())
        .await
        .expect("a zenoh reply within 10 s")
        .unwrap();
    match reply.result() {
        Ok(s) => Ok(pb::TraversabilityResponse::decode(&*s.payload().to_bytes()).unwrap()),
        Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
    }
}

/// Asks `req` over gRPC and Zenoh and `query` over HTTP (robot `same1`),
/// checks that the three answers are equal, and returns the gRPC one.
async fn ask_every_door(
    r: &server::Running,
    z: &zenoh::Session,
    req: pb::TraversabilityRequest,
    query: &str,
) -> Answer {
    let mut grpc = client(r).await;
    let by_grpc = from_pb(
        &grpc
            .query_traversability(req.clone())
            .await
            .unwrap()
            .into_inner(),
    );
    let by_zenoh = from_pb(&zenoh_ask(z, &req).await.unwrap());
    let url = format!("http://{}/v1/robots/same1/costmap?{query}", r.http_addr);
    let (code, body) = HttpClient::new().get(&url).await;
    assert_eq!(code, 200, "{}", String::from_utf8_lossy(&body));
    let by_http = from_json(&serde_json::from_slice(&body).unwrap());
    assert_eq!(by_grpc, by_http, "gRPC and HTTP differ");
    assert_eq!(by_grpc, by_zenoh, "gRPC and Zenoh differ");
    by_grpc
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_question_one_answer_on_grpc_http_and_zenoh() {
    let port = free_port();
    let r = server::start(test_config(Some(port))).await.unwrap();
    let mut grpc = client(&r).await;
    ingest(&mut grpc, "same1", ouster_xyz(), 3, 0.5).await;
    let z = zenoh_peer(port).await;
    let http = HttpClient::new();
    let base = format!("http://{}/v1/robots/same1/costmap", r.http_addr);
    // let the Zenoh peers meet before the first get
    tokio::time::sleep(Duration::from_millis(500)).await;

    // 1. only the limits given: every other field takes the one default
    let by_grpc =
        ask_every_door(&r, &z, request("same1", Some("aliengo")), "profile=aliengo").await;
    assert_eq!(
        by_grpc.probability.len(),
        40_000,
        "probability is the default encoding"
    );
    assert!(by_grpc.probability.iter().any(Option::is_some));
    let echoed = (
        by_grpc.method.as_str(),
        by_grpc.risk_tolerance,
        by_grpc.ros_layout,
    );
    assert_eq!(echoed, ("probabilistic", 0.1, false));

    // 2. every field given
    let mut req = request("same1", Some("spot"));
    req.method = pb::TraversabilityMethod::Deterministic as i32;
    req.risk_tolerance = 0.3;
    req.encoding = pb::CostEncoding::Nav2 as i32;
    req.ros_layout = true;
    let query = "profile=spot&method=deterministic&risk=0.3&encoding=nav2&ros_layout=true";
    let by_grpc = ask_every_door(&r, &z, req, query).await;
    assert_eq!(by_grpc.nav2.len(), 40_000);
    let echoed = (
        by_grpc.method.as_str(),
        by_grpc.risk_tolerance,
        by_grpc.ros_layout,
    );
    assert_eq!(echoed, ("deterministic", 0.3, true));

    // 3. no limits: refused the same way by every door (no silent profile)
    let req = request("same1", None);
    let e = grpc.query_traversability(req.clone()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("limits") && e.message().contains("spot"),
        "{e}"
    );
    let ze = zenoh_ask(&z, &req).await.unwrap_err();
    assert!(
        ze.contains("invalid_argument") && ze.contains("limits"),
        "{ze}"
    );
    let (code, body) = http.get(&base).await;
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(code, 400);
    assert_eq!(v["error"]["code"], "invalid_argument");
    assert_eq!(
        v["error"]["message"].as_str().unwrap(),
        e.message(),
        "the same message on both doors"
    );
    z.close().await.unwrap();
    r.shutdown().await;
}

/// The unknown-cell policy asked through every door: the same answer on
/// each, and each policy does what it says to the cells without points
/// within the horizon while the measured cells keep their values.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_unknown_policy_one_answer_on_grpc_http_and_zenoh() {
    let port = free_port();
    let r = server::start(test_config(Some(port))).await.unwrap();
    let mut grpc = client(&r).await;
    // two scans 20 s apart, the second 3 m further on: the first scan's own
    // cells are 20 s old when asked
    ingest(&mut grpc, "same1", ouster_xyz(), 1_000_000_000, 0.0).await;
    ingest(&mut grpc, "same1", ouster_xyz(), 21_000_000_000, 3.0).await;
    let z = zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await;

    let ask = |unknown: pb::UnknownPolicy, horizon_s: f64, encoding: pb::CostEncoding| {
        let mut req = request("same1", Some("spot"));
        req.unknown = unknown as i32;
        req.unknown_horizon_s = horizon_s;
        req.encoding = encoding as i32;
        let name = match unknown {
            pb::UnknownPolicy::Default => "",
            pb::UnknownPolicy::Unknown => "unknown",
            pb::UnknownPolicy::Lethal => "lethal",
            pb::UnknownPolicy::Inferred => "inferred",
            pb::UnknownPolicy::Free => "free",
            pb::UnknownPolicy::InView => "in_view",
        };
        let mut query = "profile=spot".to_string();
        if !name.is_empty() {
            query += &format!("&unknown={name}");
        }
        if horizon_s != 0.0 {
            query += &format!("&unknown_horizon_s={horizon_s}");
        }
        if encoding == pb::CostEncoding::Nav2 {
            query += "&encoding=nav2";
        }
        (req, query)
    };
    use pb::CostEncoding::{Nav2, Probability};
    use pb::UnknownPolicy as U;
    let mut by_policy = Vec::new();
    for policy in [U::Default, U::Unknown, U::Lethal, U::Inferred, U::Free] {
        let (req, query) = ask(policy, 0.0, Probability);
        by_policy.push(ask_every_door(&r, &z, req, &query).await);
    }
    let [default, unknown, lethal, inferred, free] = <[Answer; 5]>::try_from(by_policy).unwrap();
    assert_eq!(
        (default.unknown.as_str(), default.unknown_horizon_s),
        ("unknown", 10.0),
        "the default policy and horizon are echoed"
    );
    assert_eq!(default.probability, unknown.probability);
    let n = unknown.probability.len();
    let unmeasured = unknown.unmeasured_cells as usize;
    assert!(
        unmeasured > n / 2 && unmeasured < n,
        "most of the window is inferred, some measured: {unmeasured} of {n}"
    );
    for a in [&unknown, &lethal, &inferred, &free] {
        assert_eq!(
            a.unmeasured_cells, unknown.unmeasured_cells,
            "{}",
            a.unknown
        );
    }
    // a cell the `unknown` answer leaves unknown is an unmeasured cell (with
    // or without an inferred value): lethal and free decide it; every other
    // cell is measured and keeps its value under every policy
    let mut decided = 0;
    for k in 0..n {
        match unknown.probability[k] {
            None => {
                decided += 1;
                assert_eq!(lethal.probability[k], Some(0.0), "cell {k}");
                assert_eq!(free.probability[k], Some(1.0), "cell {k}");
            }
            u => {
                assert_eq!(
                    inferred.probability[k], u,
                    "cell {k}: a measured cell keeps its value"
                );
                assert_eq!(lethal.probability[k], u, "cell {k}");
                assert_eq!(free.probability[k], u, "cell {k}");
            }
        }
    }
    assert_eq!(
        decided, unmeasured,
        "the unknown cells are the unmeasured ones"
    );
    assert_eq!(unknown.unknown_cells as usize, unmeasured);
    assert_eq!((lethal.unknown_cells, free.unknown_cells), (0, 0));
    let inferred_nan = inferred.probability.iter().filter(|p| p.is_none()).count();
    assert_eq!(inferred.unknown_cells as usize, inferred_nan);
    assert!(
        inferred_nan < unmeasured,
        "the inferred values cost most unmeasured cells"
    );

    // Nav2: unknown is 255, lethal unmeasured cells are 254 (and inflate)
    let (req, query) = ask(U::Unknown, 0.0, Nav2);
    let nav_unknown = ask_every_door(&r, &z, req, &query).await;
    let (req, query) = ask(U::Lethal, 0.0, Nav2);
    let nav_lethal = ask_every_door(&r, &z, req, &query).await;
    let n255 = nav_unknown.nav2.iter().filter(|&&c| c == 255).count();
    assert_eq!(n255, unmeasured);
    assert!(nav_lethal.nav2.iter().all(|&c| c != 255));
    for k in 0..n {
        if nav_unknown.nav2[k] == 255 {
            assert_eq!(nav_lethal.nav2[k], 254, "cell {k}");
        }
    }

    // the horizon: an hour keeps the first scan's cells measured
    let (req, query) = ask(U::Unknown, 3600.0, Probability);
    let long = ask_every_door(&r, &z, req, &query).await;
    assert_eq!(long.unknown_horizon_s, 3600.0);
    assert!(
        long.unmeasured_cells < unknown.unmeasured_cells,
        "the first scan's cells (20 s old) count within an hour: {} vs {}",
        long.unmeasured_cells,
        unknown.unmeasured_cells
    );

    // bad values are refused the same way by every door
    for (policy, horizon, query, field) in [
        (7, 0.0, "profile=spot&unknown=maybe", "unknown"),
        (
            1,
            -1.0,
            "profile=spot&unknown_horizon_s=-1",
            "unknown_horizon_s",
        ),
        (
            1,
            3601.0,
            "profile=spot&unknown_horizon_s=3601",
            "unknown_horizon_s",
        ),
    ] {
        let mut req = request("same1", Some("spot"));
        req.unknown = policy;
        req.unknown_horizon_s = horizon;
        let e = grpc.query_traversability(req.clone()).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
        assert!(e.message().contains(field), "{e}");
        let ze = zenoh_ask(&z, &req).await.unwrap_err();
        assert!(
            ze.contains("invalid_argument") && ze.contains(field),
            "{ze}"
        );
        let url = format!("http://{}/v1/robots/same1/costmap?{query}", r.http_addr);
        let (code, body) = HttpClient::new().get(&url).await;
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(code, 400, "{v}");
        assert!(
            v["error"]["message"].as_str().unwrap().contains(field),
            "{v}"
        );
    }
    z.close().await.unwrap();
    r.shutdown().await;
}

/// The evidence layers of one fused map read the same over gRPC
/// (`GetFusedMap`) and HTTP (`/map?layers=true`): scans with points per
/// cell, seconds since (never: +inf / null), and the measured cells the
/// default horizon counts, which a cost map's `unmeasured_cells` mirrors.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evidence_layers_are_the_same_on_grpc_and_http() {
    let r = server::start(test_config(None)).await.unwrap();
    let mut grpc = client(&r).await;
    // the first scan's own cells are 20 s old at the second
    ingest(&mut grpc, "ev1", ouster_xyz(), 1_000_000_000, 0.0).await;
    ingest(&mut grpc, "ev1", ouster_xyz(), 21_000_000_000, 3.0).await;
    let m = grpc
        .get_fused_map(pb::GetFusedMapRequest {
            robot_id: "ev1".into(),
        })
        .await
        .unwrap()
        .into_inner();
    let n = m.observation_count.len();
    assert_eq!((m.seen_count.len(), m.seen_age_s.len()), (n, n));
    let url = format!("http://{}/v1/robots/ev1/map?layers=true", r.http_addr);
    let (code, body) = HttpClient::new().get(&url).await;
    assert_eq!(code, 200);
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let http_count: Vec<u32> = v["seen_count"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap() as u32)
        .collect();
    assert_eq!(http_count, m.seen_count);
    let ages = v["seen_age_s"].as_array().unwrap();
    let (mut twice, mut old, mut fresh) = (0, 0, 0);
    for (k, json_age) in ages.iter().enumerate() {
        let (count, age) = (m.seen_count[k], m.seen_age_s[k]);
        match json_age.as_f64() {
            None => assert!(
                count == 0 && age == f32::INFINITY,
                "cell {k}: {count} {age}"
            ),
            Some(a) => {
                assert!(count > 0 && (a as f32 - age).abs() < 1e-6, "cell {k}");
                match (count, age) {
                    (2, 0.0) => twice += 1,
                    (1, a) if (a - 20.0).abs() < 1e-3 => old += 1,
                    (1, 0.0) => fresh += 1,
                    other => panic!("cell {k}: {other:?}"),
                }
            }
        }
    }
    assert!(
        old > 0 && fresh > 0,
        "cells of one scan each: {old} old, {fresh} fresh, {twice} both"
    );
    let measured = m.seen_age_s.iter().filter(|a| **a <= 10.0).count() as u64;
    assert_eq!(m.measured_cells, measured);
    assert_eq!(v["measured_cells"].as_u64().unwrap(), measured);
    let t = grpc
        .query_traversability(request("ev1", Some("spot")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(t.unmeasured_cells, n as u64 - measured);
    r.shutdown().await;
}

/// The `in_view` policy through every door: measured cells keep their
/// values, unmeasured cells take their inferred values where the floor lies
/// in view of the latest scan and are unknown in the blind disc under the
/// lidar and off the scan's grid; refused, by name, for a robot without a
/// `sensor_view` and for an inline map.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_view_costs_the_inferred_cells_in_view_and_leaves_the_blind_disc_unknown() {
    use unrealnet::core::sensor_view::SensorView;
    // an OS0-like lowest beam (-45 deg) 1.5 m above the ground: the floor is
    // in view from 1.5 m out, on the scan's 7 m grid
    let view = SensorView {
        lowest_beam_deg: -45.0,
        height_above_ground_m: 1.5,
    };
    let port = free_port();
    let cfg = test_config_with(Some(port), |c| {
        c.robots.entry("same1".into()).or_default().sensor_view = Some(view);
    });
    let r = server::start(cfg).await.unwrap();
    let mut grpc = client(&r).await;
    let sensor_x = 0.4; // level, at z = 0, facing +x
    ingest(&mut grpc, "same1", ouster_xyz(), 1_000_000_000, sensor_x).await;
    ingest(&mut grpc, "blind1", ouster_xyz(), 1_000_000_000, 0.0).await;
    let z = zenoh_peer(port).await;
    tokio::time::sleep(Duration::from_millis(500)).await;

    let ask = |policy: pb::UnknownPolicy, name: &str| {
        let mut req = request("same1", Some("spot"));
        req.unknown = policy as i32;
        (req, format!("profile=spot&unknown={name}"))
    };
    let (req, q) = ask(pb::UnknownPolicy::Unknown, "unknown");
    let unknown = ask_every_door(&r, &z, req, &q).await;
    let (req, q) = ask(pb::UnknownPolicy::Inferred, "inferred");
    let inferred = ask_every_door(&r, &z, req.clone(), &q).await;
    let (req, q) = ask(pb::UnknownPolicy::InView, "in_view");
    let in_view = ask_every_door(&r, &z, req.clone(), &q).await;
    assert_eq!(in_view.unknown, "in_view");
    assert_eq!(in_view.unmeasured_cells, unknown.unmeasured_cells);

    // where each cell's centre lies, from the answer's grid
    let grid = grpc
        .query_traversability(req)
        .await
        .unwrap()
        .into_inner()
        .grid
        .unwrap();
    let (n, cell) = (grid.cells_per_side as usize, grid.cell_size_m);
    let half = 0.5 * n as f64 * cell;
    let blind_m = view.blind_radius_m();
    let (mut seen, mut blind, mut off) = (0, 0, 0);
    for k in 0..n * n {
        let x = grid.centre_x_m + half - ((k / n) as f64 + 0.5) * cell - sensor_x;
        let y = grid.centre_y_m + half - ((k % n) as f64 + 0.5) * cell;
        let (d, edge) = (x.hypot(y), 3.5 - x.abs().max(y.abs()));
        if unknown.probability[k].is_some() {
            assert_eq!(
                in_view.probability[k], unknown.probability[k],
                "measured cell {k}"
            );
        } else if edge > 0.03 && d > blind_m + 0.03 {
            seen += 1;
            assert_eq!(
                in_view.probability[k], inferred.probability[k],
                "cell {k} in view"
            );
        } else if edge < -0.03 || d < blind_m - 0.03 {
            if edge < -0.03 {
                off += 1
            } else {
                blind += 1
            }
            assert_eq!(
                in_view.probability[k], None,
                "cell {k}, {d:.2} m out, not in view"
            );
        }
    }
    assert!(
        seen > 1000 && blind > 500 && off > 1000,
        "{seen} in view, {blind} blind, {off} off the grid"
    );
    let in_view_unknown = in_view.probability.iter().filter(|p| p.is_none()).count();
    assert_eq!(in_view.unknown_cells as usize, in_view_unknown);
    assert!(in_view_unknown > inferred.unknown_cells as usize);
    assert!(in_view_unknown < unknown.unknown_cells as usize);

    // the latest single-scan prediction (grid in G): the same split
    let latest = |policy: pb::UnknownPolicy| {
        let mut req = request("same1", Some("spot"));
        req.source = Some(pb::traversability_request::Source::LatestRobot(
            "same1".into(),
        ));
        req.unknown = policy as i32;
        req
    };
    let mut counts = Vec::new();
    for policy in [
        pb::UnknownPolicy::Inferred,
        pb::UnknownPolicy::InView,
        pb::UnknownPolicy::Unknown,
    ] {
        let t = grpc
            .query_traversability(latest(policy))
            .await
            .unwrap()
            .into_inner();
        counts.push(t.unknown_cells);
    }
    assert!(
        counts[0] < counts[1] && counts[1] < counts[2],
        "latest: inferred < in_view < unknown cells unknown: {counts:?}"
    );

    // a robot without a sensor_view, and an inline map: refused by name
    let mut no_view = request("blind1", Some("spot"));
    no_view.unknown = pb::UnknownPolicy::InView as i32;
    let e = grpc
        .query_traversability(no_view.clone())
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
    assert!(
        e.message().contains("sensor_view") && e.message().contains("blind1"),
        "{e}"
    );
    let ze = zenoh_ask(&z, &no_view).await.unwrap_err();
    assert!(
        ze.contains("invalid_argument") && ze.contains("sensor_view"),
        "{ze}"
    );
    let url = format!(
        "http://{}/v1/robots/blind1/costmap?profile=spot&unknown=in_view",
        r.http_addr
    );
    let (code, body) = HttpClient::new().get(&url).await;
    assert_eq!(code, 400, "{}", String::from_utf8_lossy(&body));
    assert!(String::from_utf8_lossy(&body).contains("sensor_view"));
    let fm = grpc
        .predict_features(pb::PredictFeaturesRequest {
            cloud: Some(super::service::cloud(ouster_xyz(), 1)),
            map_from_sensor: None,
        })
        .await
        .unwrap()
        .into_inner()
        .map
        .unwrap();
    let mut inline = request("same1", Some("spot"));
    inline.source = Some(pb::traversability_request::Source::InlineMap(fm));
    inline.unknown = pb::UnknownPolicy::InView as i32;
    let e = grpc.query_traversability(inline).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
    assert!(
        e.message().contains("in_view") && e.message().contains("inline"),
        "{e}"
    );
    z.close().await.unwrap();
    r.shutdown().await;
}

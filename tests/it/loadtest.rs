//! `unrealnet loadtest` as a user runs it: a small fleet against the
//! in-process service on the real Ouster frame, and its refusals.

use crate::it::common::real_data;
use std::process::Command;

fn loadtest(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .arg("loadtest")
        .args(args)
        .output()
        .expect("run unrealnet loadtest")
}

#[test]
fn loadtest_two_robots_account_for_every_scan() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let out = loadtest(&[
        "--robots",
        "2",
        "--hz",
        "5",
        "--duration",
        "3",
        "--cloud",
        cloud.to_str().unwrap(),
        "--json",
    ]);
    let r = report(&out);
    assert_eq!(r["target"], "in-process");
    assert!(r["cloud_points"].as_u64().unwrap() > 100_000, "{r}");
    let robots = r["per_robot"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    for (i, x) in robots.iter().enumerate() {
        assert_eq!(x["robot_id"], format!("load-{i}"));
        assert_fused(x, "unrealnet");
        assert!(x["fused_hz"].as_f64().unwrap() > 0.0, "{x}");
    }
    let c = &r["costmap"];
    assert!(c["ok"].as_u64().unwrap() > 0, "{c}");
    let l = &c["latency_ms"];
    let (p50, p99, max) = (
        l["p50"].as_f64().unwrap(),
        l["p99"].as_f64().unwrap(),
        l["max"].as_f64().unwrap(),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{l}");
    assert!(c["errors"].as_u64().is_some(), "{c}");
    assert!(r["rss"]["start_mib"].as_f64().unwrap() > 0.0, "{r}");
    assert!(r["rss"]["growth_pct"].as_f64().is_some(), "{r}");
    assert_eq!(r["phases"], "aligned", "{r}");
    assert!(
        r["zenoh_cost_maps_received"].is_null(),
        "no listeners asked: {r}"
    );
}

#[test]
fn loadtest_spread_phases_account_for_every_scan_hear_their_cost_maps_and_report_the_circuit() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let out = loadtest(&[
        "--robots",
        "2",
        "--hz",
        "5",
        "--duration",
        "3",
        "--cloud",
        cloud.to_str().unwrap(),
        "--spread-phases",
        "--zenoh-listeners",
        "--json",
    ]);
    let r = report(&out);
    assert_eq!(r["phases"], "spread", "{r}");
    for x in r["per_robot"].as_array().unwrap() {
        assert_fused(x, "unrealnet");
    }
    // each robot heard its own cost maps, at most one per fused scan
    let heard = r["zenoh_cost_maps_received"].as_u64().unwrap();
    let fused = r["total"]["fused"].as_u64().unwrap();
    assert!(
        0 < heard && heard <= fused,
        "{heard} cost maps for {fused} scans: {r}"
    );
    // the 5 m circle at 0.5 m/s: 2 pi 5 / 0.5 s; a 3 s run ends long before
    let rss = &r["rss"];
    let circuit = rss["circuit_s"].as_f64().unwrap();
    assert!(
        (circuit - 20.0 * std::f64::consts::PI).abs() < 1e-9,
        "{rss}"
    );
    assert!(
        rss["after_circuit_mib"].is_null() && rss["growth_after_circuit_pct"].is_null(),
        "{rss}"
    );
}

#[test]
fn loadtest_refuses_out_of_bounds_arguments_and_unreadable_clouds() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = cloud.to_str().unwrap();
    for (args, says) in [
        (vec!["--robots", "0"], "`--robots`: must be 1 to 256, got 0"),
        (vec!["--robots", "257"], "`--robots`: must be 1 to 256"),
        (vec!["--hz", "0"], "`--hz`: must be above 0 and at most 100"),
        (vec!["--hz", "NaN"], "`--hz`"),
        (vec!["--duration", "3601"], "`--duration`"),
        (vec!["--planner-hz=-1"], "`--planner-hz`"),
    ] {
        let out = loadtest(&[&["--cloud", cloud], args.as_slice()].concat());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(says),
            "{args:?}: {stderr}"
        );
    }
    let out = loadtest(&["--cloud", "/nonexistent/scan.bin", "--duration", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("/nonexistent/scan.bin"),
        "{stderr}"
    );
    // --connect without --grpc is a usage error
    let out = loadtest(&["--cloud", cloud, "--connect", "tcp/127.0.0.1:7447"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--grpc"));
}

/// A `unrealnet loadtest --json` run's report (panics, with stderr, when it
/// failed).
fn report(out: &std::process::Output) -> serde_json::Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

/// The robot `x` of a report fused scans and every scan of it is accounted
/// for: `published = fused + dropped + rejected + lost`.
fn assert_fused(x: &serde_json::Value, transport: &str) {
    let n = |k: &str| x[k].as_i64().unwrap_or_else(|| panic!("{k} in {x}"));
    assert_eq!(x["transport"], transport, "{x}");
    assert!(n("published") > 0 && n("fused") > 0, "{x}");
    assert_eq!(n("rejected"), 0, "{x}");
    assert_eq!(
        n("published"),
        n("fused") + n("dropped") + n("rejected") + n("lost"),
        "{x}"
    );
}

/// Files of an in-process service with `[auth]` on and a Zenoh listener
/// that asks for a login (so the tokens file's ACL holds each login to its
/// entry's robots): the config, the robots' Zenoh config (user
/// `load-fleet`, a robot entry for `load-*`) and the planner's token file.
struct AuthFiles {
    config: String,
    robot_zenoh: String,
    planner_token: String,
}

fn auth_files(d: &std::path::Path) -> AuthFiles {
    use unrealnet::service::auth::token_sha256_hex;
    let entry = |name: &str, token: &str, role: &str, robots: &str| {
        format!(
            "[[tokens]]\nname = \"{name}\"\nsha256 = \"{}\"\nrole = \"{role}\"\n{robots}\n",
            token_sha256_hex(token)
        )
    };
    let tokens = write(
        d,
        "tokens.toml",
        &[
            entry(
                "load-fleet",
                "fleet-grpc-token",
                "robot",
                "robots = [\"load-*\"]",
            ),
            entry("load-planner", "planner-token", "planner", ""),
        ]
        .concat(),
    );
    let dict = write(d, "zenoh-dict.txt", "load-fleet:fleet-zenoh-password\n");
    let listener = write(
        d,
        "listener.json5",
        &format!("{{ transport: {{ auth: {{ usrpwd: {{ dictionary_file: {dict:?} }} }} }} }}"),
    );
    AuthFiles {
        config: write(
            d,
            "auth.toml",
            &format!(
                "[server]\nheader_timeout_s = 1.0\n\n[auth]\nenabled = true\ntokens_file = {tokens:?}\n\n\
                 [zenoh]\nconfig_file = {listener:?}\n"
            ),
        ),
        robot_zenoh: write(
            d,
            "robot.json5",
            "{ transport: { auth: { usrpwd: { user: \"load-fleet\", password: \"fleet-zenoh-password\" } } } }",
        ),
        planner_token: write(d, "planner.token", "planner-token\n"),
    }
}

/// Issue 27: the in-process service with `[auth]` on and a Zenoh listener
/// that asks for a login: the planner token on the gRPC calls and the
/// fleet's Zenoh login (`--zenoh-config`) get both robots fused and their
/// cost maps and stream; without the token the run stops at its first gRPC
/// call, naming --token.
#[test]
fn loadtest_with_auth_on_sends_its_token_and_zenoh_login() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = format!("{}@0.25", cloud.display());
    let dir = tempfile::tempdir().unwrap();
    let f = auth_files(dir.path());
    let base = [
        "--robots",
        "2",
        "--hz",
        "5",
        "--duration",
        "3",
        "--cloud",
        &cloud,
        "--config",
        &f.config,
        "--zenoh-config",
        &f.robot_zenoh,
        "--json",
    ];
    let r = report(&loadtest(
        &[&base[..], &["--token-file", &f.planner_token, "--stream"]].concat(),
    ));
    assert_eq!(r["token"], true, "{r}");
    for x in r["per_robot"].as_array().unwrap() {
        assert_fused(x, "unrealnet");
    }
    let c = &r["costmap"];
    assert!(c["ok"].as_u64().unwrap() > 0, "{c}");
    assert_eq!(c["errors"], 0, "{c}");
    let s = &r["hostile"]["stream"];
    assert_eq!(s["errors"], 0, "{s}");
    assert!(s["messages"].as_u64().unwrap() > 0, "{s}");
    // no token: refused at the first call, the flag named
    let out = loadtest(&base);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("Unauthenticated") && stderr.contains("--token"),
        "{stderr}"
    );
}

/// Issue 27, the hostile Zenoh traffic with auth on: anonymous garbage and
/// flood sessions never get past the login (no peer, no junk or flood id
/// admitted); with `--hostile-login` (an insider with the fleet's login,
/// robots `load-*`) they connect, yet the tokens file's ACL drops every put
/// for `junk-*` and `flood-*` at Zenoh's ingress: the service still lists
/// only the fleet, which is fused.
#[test]
fn loadtest_hostile_zenoh_traffic_is_refused_with_auth_on() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = format!("{}@0.25", cloud.display());
    let dir = tempfile::tempdir().unwrap();
    let f = auth_files(dir.path());
    let run = |login: &[&str]| {
        let base = [
            "--robots",
            "1",
            "--hz",
            "5",
            "--duration",
            "3",
            "--cloud",
            &cloud,
            "--config",
            &f.config,
            "--zenoh-config",
            &f.robot_zenoh,
            "--token-file",
            &f.planner_token,
            "--hostile",
            "--slow-connections",
            "4",
            "--flood-per-s",
            "20",
            "--garbage-hz",
            "10",
            "--sample-s",
            "1",
            "--json",
        ];
        report(&loadtest(&[&base[..], login].concat()))
    };
    for (login, connected) in [(&[][..], false), (&["--hostile-login"][..], true)] {
        let r = run(login);
        let h = &r["hostile"];
        assert_eq!(h["zenoh"]["login"], connected, "{h}");
        assert_eq!(h["zenoh"]["connected_at_start"], connected, "{h}");
        assert_eq!(
            h["zenoh"]["peers_at_end"].as_u64().unwrap() > 0,
            connected,
            "{h}"
        );
        assert!(h["flood"]["new_ids"].as_u64().unwrap() > 10, "{h}");
        assert!(h["garbage"]["random_bytes"].as_u64().unwrap() > 3, "{h}");
        assert_fused(&r["per_robot"][0], "unrealnet");
        for s in r["samples"].as_array().unwrap() {
            assert_eq!(s["robots_listed"], 1, "{login:?}: {s}");
        }
        let lines = h["metrics_end"]["lines"].as_array().unwrap();
        assert!(
            !lines.iter().any(|l| {
                l.as_str().unwrap().contains("flood-") || l.as_str().unwrap().contains("junk-")
            }),
            "{login:?}: {lines:?}"
        );
    }
}

/// A CA and a server certificate for localhost / 127.0.0.1 (PEM: CA,
/// certificate, key).
fn test_pki() -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name
        .push(rcgen::DnType::CommonName, "loadtest CA");
    let ca = CertifiedIssuer::self_signed(p, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let leaf = CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])
        .unwrap()
        .signed_by(&key, &ca)
        .unwrap();
    (ca.pem(), leaf.pem(), key.serialize_pem())
}

/// Issue 27: mixed fleet over TLS: `load-0` publishes ROS 2 (PointCloud2 +
/// Odometry on rmw_zenoh keys), `load-1` RobotCloud; the in-process service
/// has `[tls]` on, the planner and the stream verify it against
/// `--tls-ca`. Both robots' scans are fused (the ROS 2 one only if its keys,
/// CDR and frames are right) and the cost maps come over TLS; without
/// --tls-ca the run is refused before the service starts.
#[test]
fn loadtest_mixes_ros2_and_robotcloud_robots_over_tls() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = format!("{}@0.25", cloud.display());
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (ca, cert, key) = test_pki();
    let ca = write(d, "ca.pem", &ca);
    let cert = write(d, "tls.crt", &cert);
    let key = write(d, "tls.key", &key);
    let config = write(
        d,
        "tls.toml",
        &format!("[tls]\nenabled = true\ncert_file = {cert:?}\nkey_file = {key:?}\n"),
    );
    let base = [
        "--robots",
        "2",
        "--ros2-robots",
        "1",
        "--hz",
        "5",
        "--duration",
        "3",
        "--cloud",
        &cloud,
        "--config",
        &config,
        "--json",
    ];
    let r = report(&loadtest(
        &[&base[..], &["--tls-ca", &ca, "--stream"]].concat(),
    ));
    assert_eq!(
        (&r["tls"], &r["ros2_robots"]),
        (&true.into(), &1.into()),
        "{r}"
    );
    let robots = r["per_robot"].as_array().unwrap();
    assert_fused(&robots[0], "ros2");
    assert_fused(&robots[1], "unrealnet");
    let kinds: Vec<_> = r["by_transport"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["transport"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["unrealnet", "ros2"], "{r}");
    let c = &r["costmap"];
    assert!(c["ok"].as_u64().unwrap() > 0, "{c}");
    assert_eq!(c["errors"], 0, "{c}");
    assert!(
        r["hostile"]["stream"]["messages"].as_u64().unwrap() > 0,
        "{r}"
    );
    let out = loadtest(&base);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("`--tls-ca`") && stderr.contains("[tls]"),
        "{stderr}"
    );
}

#[test]
fn loadtest_refuses_bad_token_tls_zenoh_and_ros2_flags() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = cloud.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let not_pem = write(d, "not.pem", "hello\n");
    let two_lines = write(d, "two.token", "a\nb\n");
    let big = write(d, "big.token", &"x".repeat(9000));
    let bad_json = write(d, "bad.json5", "{ transport: ");
    let ca = write(d, "ca.pem", &test_pki().0);
    for (args, says) in [
        (
            vec!["--token", ""],
            "`--token`: the token must be 1 to 4096 bytes",
        ),
        (
            vec!["--token", "a b"],
            "`--token`: the token must be printable ASCII",
        ),
        (
            vec!["--token-file", "/nonexistent/t"],
            "`--token-file`: cannot read `/nonexistent/t`",
        ),
        (vec!["--token-file", &two_lines], "more than one line"),
        (vec!["--token-file", &big], "over the 8192 allowed"),
        (vec!["--tls-ca", &not_pem], "`--tls-ca`"),
        (
            vec!["--tls-ca", &ca, "--tls-domain", "a b"],
            "`--tls-domain`",
        ),
        (
            vec!["--zenoh-config", "/nonexistent/z.json5"],
            "`--zenoh-config`",
        ),
        (
            vec!["--zenoh-config", &bad_json],
            "is not a valid Zenoh config",
        ),
        (
            vec!["--robots", "2", "--ros2-robots", "3"],
            "`--ros2-robots`: must be 0 to --robots (2)",
        ),
        (
            vec!["--walk-m-s", "0"],
            "`--walk-m-s`: must be above 0 and at most 5",
        ),
        (
            vec!["--walk-m-s", "1", "--walk-leg-m", "0.5"],
            "`--walk-leg-m`: must be 1 to 10000",
        ),
        (
            vec![
                "--connect",
                "tcp/127.0.0.1:1",
                "--grpc",
                "http://127.0.0.1:1",
                "--tls-ca",
                &ca,
            ],
            "`--grpc`: `http://127.0.0.1:1` is plaintext",
        ),
        // usage errors
        (vec!["--ros2", "--ros2-robots", "1"], "--ros2"),
        (vec!["--token", "a", "--token-file", &ca], "--token"),
        (vec!["--tls-domain", "localhost"], "--tls-ca"),
        (vec!["--hostile", "--hostile-login"], "--zenoh-config"),
    ] {
        let out = loadtest(&[&["--cloud", cloud, "--duration", "1"], args.as_slice()].concat());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(says),
            "{args:?}: {stderr}"
        );
    }
}

//! `unrealnet loadtest --hostile` (the soak of issue 18) end to end: one
//! robot for 5 s with garbage, a flood of ids, slow and idle connections and
//! a cost-map stream; the report must show each attack, the samples and the
//! server's counters.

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
fn loadtest_hostile_reports_every_attack_and_the_samples() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("soak.toml");
    // a short header timeout, so the server closes the slow connections
    // within the run
    std::fs::write(&cfg, "[server]\nheader_timeout_s = 1.0\n").unwrap();
    let out = loadtest(&[
        "--robots",
        "1",
        "--hz",
        "5",
        "--duration",
        "5",
        "--cloud",
        &format!("{}@0.25", cloud.display()),
        "--config",
        cfg.to_str().unwrap(),
        "--hostile",
        "--slow-connections",
        "8",
        "--sample-s",
        "2",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    let n = |v: &serde_json::Value, k: &str| {
        v[k].as_u64()
            .unwrap_or_else(|| panic!("{k} missing in {v}"))
    };
    // the fleet still worked
    assert!(n(&r["total"], "fused") > 0, "{}", r["total"]);
    // samples at 2, 4 and the end (5 s), each with the process figures
    let samples = r["samples"].as_array().unwrap();
    assert!(samples.len() >= 3, "{samples:?}");
    for s in samples {
        assert!(s["rss_mib"].as_f64().unwrap() > 0.0, "{s}");
        assert!(n(s, "threads") > 1 && n(s, "fds") > 3, "{s}");
        assert!(
            s["fused"].as_u64().is_some() && s["dropped"].as_u64().is_some(),
            "{s}"
        );
        assert!(s["hostile_open"].as_u64().is_some(), "{s}");
    }
    let last = samples.last().unwrap();
    assert!((last["t_s"].as_f64().unwrap() - 5.0).abs() < 0.5, "{last}");
    assert!(
        samples
            .iter()
            .any(|s| s["costmap_p99_ms"].as_f64().is_some()),
        "{samples:?}"
    );
    let h = &r["hostile"];
    let g = &h["garbage"];
    assert!(
        n(g, "random_bytes") > 0 && n(g, "truncated_protobuf") > 0 && n(g, "spoofed_robot_id") > 0,
        "{g}"
    );
    assert!(n(&h["flood"], "new_ids") >= 40, "{}", h["flood"]);
    let conns = h["connections"].as_array().unwrap();
    assert_eq!(conns.len(), 4, "{conns:?}");
    for c in conns {
        assert_eq!(n(c, "held"), 2, "{c}");
        assert!(n(c, "opened") >= 2, "{c}");
    }
    let closed: u64 = conns.iter().map(|c| n(c, "closed_by_server")).sum();
    assert!(
        closed > 0,
        "no slow connection closed by the server: {conns:?}"
    );
    assert!(n(last, "hostile_closed_by_server") > 0, "{last}");
    let stream = &h["stream"];
    assert!(
        n(stream, "subscribed") >= 1 && n(stream, "messages") > 0,
        "{stream}"
    );
    assert!(n(last, "stream_messages") > 0, "{last}");
    // the server's own counters of what it did with the attacks
    let m = &h["metrics_end"];
    assert!(n(m, "bytes") > 0, "{m}");
    let lines: Vec<&str> = m["lines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap())
        .collect();
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("unrealnet_connections_closed_total")),
        "{lines:?}"
    );
    assert!(
        lines.iter().any(|l| l.contains("robots=\"load-*\"")),
        "{lines:?}"
    );
}

#[test]
fn loadtest_refuses_bad_hostile_and_sampling_flags() {
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let cloud = cloud.to_str().unwrap();
    for (args, says) in [
        (
            vec!["--sample-s", "0"],
            "`--sample-s`: must be 1 to 600, got 0",
        ),
        (vec!["--sample-s", "NaN"], "`--sample-s`"),
        (
            vec!["--hostile", "--slow-connections", "1001"],
            "`--slow-connections`: must be 0 to 1000",
        ),
        (vec!["--hostile", "--flood-per-s", "201"], "`--flood-per-s`"),
        (vec!["--hostile", "--flood-per-s", "NaN"], "`--flood-per-s`"),
        (vec!["--hostile", "--garbage-hz=-1"], "`--garbage-hz`"),
        (
            vec![
                "--hostile",
                "--connect",
                "tcp/127.0.0.1:1",
                "--grpc",
                "127.0.0.1:1",
            ],
            "`--http`",
        ),
        (
            vec![
                "--connect",
                "tcp/127.0.0.1:1",
                "--grpc",
                "127.0.0.1:1",
                "--server-pid",
                "4294967295",
            ],
            "`--server-pid`: no process 4294967295",
        ),
        // the attack flags only with --hostile, the remote ones only with --connect
        (vec!["--slow-connections", "5"], "--hostile"),
        (vec!["--server-pid", "1"], "--connect"),
    ] {
        let out = loadtest(&[&["--cloud", cloud, "--duration", "1"], args.as_slice()].concat());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(says),
            "{args:?}: {stderr}"
        );
    }
}

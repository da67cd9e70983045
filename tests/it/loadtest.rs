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
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(r["target"], "in-process");
    assert!(r["cloud_points"].as_u64().unwrap() > 100_000, "{r}");
    let robots = r["per_robot"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    for (i, x) in robots.iter().enumerate() {
        assert_eq!(x["robot_id"], format!("load-{i}"));
        let n = |k: &str| x[k].as_i64().unwrap_or_else(|| panic!("{k} in {x}"));
        assert!(n("published") > 0 && n("fused") > 0, "{x}");
        assert_eq!(
            n("published"),
            n("fused") + n("dropped") + n("rejected") + n("lost"),
            "{x}"
        );
        assert_eq!(n("rejected"), 0, "{x}");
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

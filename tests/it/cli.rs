//! The `unrealnet` binary, run as a user runs it.

use crate::it::common::real_data;
use std::process::Command;

fn unrealnet(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args(args)
        .output()
        .expect("run unrealnet")
}

fn png_size(path: &std::path::Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("png"),
    ));
    let reader = decoder.read_info().expect("valid png");
    let info = reader.info();
    (info.width, info.height)
}

#[test]
fn features_then_traversability_on_the_real_ouster_frame() {
    let dir = tempfile::tempdir().unwrap();
    let feat = dir.path().join("f");
    let cloud = real_data("ouster_os1_128_seq/frame0.bin");
    let out = unrealnet(&[
        "features",
        "--cloud",
        cloud.to_str().unwrap(),
        "--extent-m",
        "20",
        "--cell-m",
        "0.1",
        "--out",
        feat.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(feat.join("features.json")).unwrap()).unwrap();
    assert_eq!(json["grid"]["cells_per_side"], 200);
    assert!(json["observed_cells"].as_u64().unwrap() > 5000);
    for name in [
        "terrain",
        "elevation",
        "step",
        "local_slope",
        "local_rough",
        "slope",
        "rough",
    ] {
        let f = &json["features"][name];
        let (min, med, max) = (
            f["min"].as_f64().unwrap(),
            f["median"].as_f64().unwrap(),
            f["max"].as_f64().unwrap(),
        );
        assert!(min <= med && med <= max, "{name}: {min} {med} {max}");
        assert_eq!(png_size(&feat.join(format!("{name}.png"))), (400, 400));
    }
    // the street under the vehicle-mounted sensor: median terrain about -1.9 m
    let terrain = json["features"]["terrain"]["median"].as_f64().unwrap();
    assert!((-2.2..-1.5).contains(&terrain), "terrain median {terrain}");
    assert!(json["timings_ms"]["features"].as_f64().unwrap() > 0.0);
    assert!(feat.join("observed.png").exists());
    // --threads 1 (the default is every core) gives the same map
    let one = dir.path().join("f1");
    let out = unrealnet(&[
        "features",
        "--cloud",
        cloud.to_str().unwrap(),
        "--extent-m",
        "20",
        "--cell-m",
        "0.1",
        "--threads",
        "1",
        "--out",
        one.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json1: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("features.json")).unwrap()).unwrap();
    assert_eq!(json1["threads"], 1);
    assert!(json["threads"].as_u64().unwrap() >= 1);
    assert_eq!(json1["features"], json["features"]);
    assert_eq!(json1["observed_cells"], json["observed_cells"]);

    let trav = dir.path().join("t");
    for robot in ["spot", "aliengo"] {
        let out = unrealnet(&[
            "traversability",
            "--features",
            feat.to_str().unwrap(),
            "--robot",
            robot,
            "--risk",
            "0.3",
            "--out",
            trav.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let t: serde_json::Value =
            serde_json::from_slice(&std::fs::read(trav.join("traversability.json")).unwrap())
                .unwrap();
        assert_eq!(t["robot"]["name"], robot);
        assert_eq!(t["risk_tolerance"], 0.3);
        let costs = t["nav2_costs"].as_array().unwrap();
        assert_eq!(costs.len(), 40_000);
        let unknown = costs.iter().filter(|c| c.as_u64() == Some(255)).count() as u64;
        assert_eq!(unknown, t["cells"]["unknown"].as_u64().unwrap());
        assert!(
            t["cells"]["free"].as_u64().unwrap() > 1000,
            "a street is mostly walkable"
        );
        assert!(
            t["cells"]["lethal"].as_u64().unwrap() > 100,
            "cars, kerbs and walls are not"
        );
        assert_eq!(png_size(&trav.join("nav2_costs.png")), (400, 400));
    }
}

#[test]
fn bad_input_gets_a_one_line_error_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.pcd");
    let out = unrealnet(&[
        "features",
        "--cloud",
        missing.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope.pcd"), "{err}");

    let out = unrealnet(&[
        "features", "--cloud", "x.bin", "--cell-m", "0.03", "--out", "o",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("extent_m"), "{err}");

    let out = unrealnet(&[
        "traversability",
        "--features",
        dir.path().to_str().unwrap(),
        "--robot",
        "hexapod",
        "--out",
        "o",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("hexapod") && err.contains("presets"),
        "{err}"
    );

    let room = real_data("pcl_room_scan1.bin");
    let out_dir = dir.path().join("dg");
    for (z, says) in [
        ("--env-max-z-m=NaN", "finite"),
        ("--env-max-z-m=-5", "no point of the environment"),
    ] {
        let out = unrealnet(&[
            "datagen",
            "--env",
            room.to_str().unwrap(),
            "--samples",
            "1",
            z,
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains("env_max_z_m") && err.contains(says),
            "{err}"
        );
    }
}

/// `unrealnet bench --json` of the sparse `frame` and its `dense` scaling,
/// two runs each on one thread, with `extra` arguments.
fn bench_json(frame: &str, dense: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "bench",
        "--cloud",
        frame,
        "--cloud",
        dense,
        "--iterations",
        "2",
        "--threads",
        "1",
        "--json",
    ];
    args.extend_from_slice(extra);
    unrealnet(&args)
}

/// The one JSON object a successful `--json` run printed.
fn json_report(out: std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn bench_times_several_clouds_side_by_side_and_reports_points_on_the_grid() {
    let frame = real_data("ouster_os1_128_seq/frame0.bin");
    let frame = frame.to_str().unwrap();
    let dense = format!("{frame}@0.25");
    let report = json_report(bench_json(frame, &dense, &[]));
    let rows = report["clouds"].as_array().expect("clouds");
    assert_eq!(rows.len(), 2);
    let on_grid: Vec<u64> = rows
        .iter()
        .map(|r| r["points_on_grid"].as_u64().unwrap())
        .collect();
    // the vehicle frame leaves the 7 m grid nearly empty; scaled by 1/4 it
    // puts tens of thousands of real points on it
    assert!(on_grid[0] < 100 && on_grid[1] > 60_000, "{on_grid:?}");
    for r in rows {
        for stage in ["preprocess_ms", "pointnet_ms", "inference_ms", "total_ms"] {
            let median = r[stage]["median"].as_f64().unwrap();
            assert!(median > 0.0 && median.is_finite(), "{stage}: {median}");
        }
    }
    assert_eq!(rows[0]["total_vs_first"].as_f64(), Some(1.0));
    assert!(report["machine"]["cores"].as_u64().unwrap() >= 1);
    let bad = unrealnet(&["bench", "--cloud", &format!("{frame}@0"), "--json"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("scale must be > 0"));
}

#[test]
fn bench_times_a_baseline_model_beside_the_model_cloud_by_cloud() {
    let frame = real_data("ouster_os1_128_seq/frame0.bin");
    let frame = frame.to_str().unwrap();
    let dense = format!("{frame}@0.25");
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    let model = model.to_str().unwrap();
    let report = json_report(bench_json(frame, &dense, &["--baseline", model]));
    let rows = report["clouds"].as_array().expect("clouds");
    // each cloud twice, the model's row then the baseline's
    let roles: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| {
            (
                r["cloud"].as_str().unwrap(),
                r["model"]["role"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        roles,
        [
            (frame, "model"),
            (frame, "baseline"),
            (dense.as_str(), "model"),
            (dense.as_str(), "baseline")
        ]
    );
    // each model's rows are relative to its own first cloud
    assert_eq!(rows[0]["total_vs_first"].as_f64(), Some(1.0));
    assert_eq!(rows[1]["total_vs_first"].as_f64(), Some(1.0));
    assert_eq!(rows[1]["points_on_grid"], rows[0]["points_on_grid"]);
    let bad = bench_json(frame, &dense, &["--baseline", "no/such/model.onnx"]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("no/such/model.onnx"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}

//! `unrealnet datagen` end to end: shards, manifest, reproducibility, errors.

use std::process::Command;

fn datagen(out: &std::path::Path, seed: &str, threads: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args([
            "datagen",
            "--env",
            "procedural:1",
            "--env-size-m",
            "12",
            "--env-spacing-m",
            "0.02",
            "--samples",
            "6",
            "--shard-size",
            "4",
            "--seed",
            seed,
            "--columns",
            "512",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("run unrealnet")
}

#[test]
fn same_arguments_give_the_same_shard_bytes_whatever_the_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    for (out, seed, threads) in [(&a, "3", "1"), (&b, "3", "2"), (&c, "4", "2")] {
        let o = datagen(out, seed, threads);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["samples"], 6);
    assert_eq!(manifest["shards"].as_array().unwrap().len(), 2);
    assert_eq!(manifest["noise"]["salt_pepper_keep_p"], 0.999);
    assert_eq!(manifest["sensor"]["name"], "os1-64");
    for shard in ["shard-00000.safetensors", "shard-00001.safetensors"] {
        let (x, y, z) = (
            std::fs::read(a.join(shard)).unwrap(),
            std::fs::read(b.join(shard)).unwrap(),
            std::fs::read(c.join(shard)).unwrap(),
        );
        assert!(x == y, "{shard} differs between 1 and 2 threads");
        assert!(x != z, "{shard} is the same for another seed");
    }
    // the shard reads back with the documented tensors and shapes
    let bytes = std::fs::read(a.join("shard-00000.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.tensor("label_mean").unwrap().shape(), [4, 7, 140, 140]);
    assert_eq!(st.tensor("label_mask").unwrap().shape(), [4, 140, 140]);
    assert_eq!(st.tensor("pose").unwrap().shape(), [4, 7]);
    let offsets = st.tensor("point_offsets").unwrap();
    let last = i64::from_le_bytes(offsets.data()[32..40].try_into().unwrap());
    assert_eq!(st.tensor("points").unwrap().shape(), [last as usize, 3]);
    assert!(last > 1000, "{last} points in 4 samples");
}

#[test]
fn bad_environments_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for (env, needle) in [
        ("procedural:abc", "integer seed"),
        ("/nonexistent/site.e57", "site.e57"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_unrealnet"))
            .args([
                "datagen",
                "--env",
                env,
                "--samples",
                "1",
                "--out",
                dir.path().to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{env}: {err}");
    }
}

/// `--single-view SEED`: the shards are built on one survey scan of the
/// environment, and the manifest says where the scanner stood and how much
/// of the environment it kept.
#[test]
fn single_view_builds_the_samples_on_one_survey_scan() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &std::path::Path, view: Option<&str>| {
        let mut args = vec![
            "datagen",
            "--env",
            "procedural:100020",
            "--env-size-m",
            "12",
            "--env-spacing-m",
            "0.02",
            "--samples",
            "2",
            "--columns",
            "512",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(v) = view {
            args.extend(["--single-view", v]);
        }
        let o = Command::new(env!("CARGO_BIN_EXE_unrealnet"))
            .args(&args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
        m["environment"].clone()
    };
    let (whole, view) = (dir.path().join("whole"), dir.path().join("view"));
    assert!(run(&whole, None).get("single_view").is_none());
    let env = run(&view, Some("7"));
    let sv = &env["single_view"];
    assert_eq!(sv["seed"], 7);
    let (kept, before) = (
        sv["points"].as_u64().unwrap(),
        sv["points_before"].as_u64().unwrap(),
    );
    assert!(kept > 1000 && kept < before, "{kept} of {before} points");
    let h = sv["height_m"].as_f64().unwrap();
    assert!((0.3..=1.7).contains(&h), "scanner {h} m up");
    let a = std::fs::read(whole.join("shard-00000.safetensors")).unwrap();
    let b = std::fs::read(view.join("shard-00000.safetensors")).unwrap();
    assert!(a != b, "the survey scan changed nothing");
}

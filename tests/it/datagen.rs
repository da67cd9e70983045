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

//! Integrity (issue 18, item 6): a pinned model hash refuses any other file
//! before it is parsed, and an ONNX Runtime library named in the environment
//! that is not there is an error, not a silent fall-back.

use crate::it::common::real_data;
use unrealnet::config::Config;
use unrealnet::service::Service;

fn model_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx")
}

/// The default config (no Zenoh) with `model` pinned to `pin`.
fn pinned(pin: &str, model: &std::path::Path) -> Config {
    let mut c = Config::default();
    c.zenoh.enabled = false;
    c.model.path = model.to_path_buf();
    c.model.sha256 = Some(pin.to_string());
    c
}

#[test]
fn a_pinned_model_hash_refuses_a_changed_file_and_accepts_the_pinned_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(model_path()).unwrap();
    let good = unrealnet::util::sha256_hex(&bytes);
    // one flipped byte deep in the weights: the file still parses
    let at = bytes.len() / 2;
    bytes[at] ^= 0x40;
    let flipped = dir.path().join("flipped.onnx");
    std::fs::write(&flipped, &bytes).unwrap();
    let bad = unrealnet::util::sha256_hex(&bytes);

    let cfg = pinned(&good, &flipped).into_valid().unwrap();
    let err = Service::from_config(cfg).unwrap_err().to_string();
    assert!(
        err.contains("model.sha256") && err.contains(&bad) && err.contains(&good),
        "{err}"
    );
    let cfg = pinned(&good.to_uppercase(), &model_path())
        .into_valid()
        .unwrap();
    Service::from_config(cfg).expect("the pinned file loads");
    let err = pinned("abc123", &model_path())
        .into_valid()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("model.sha256") && err.contains("64 hex digits"),
        "{err}"
    );
}

#[test]
fn an_ort_library_named_in_the_environment_that_is_missing_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args([
            "predict",
            "--cloud",
            real_data("ouster_os1_128_seq/frame0.bin").to_str().unwrap(),
            "--out",
            dir.path().join("p").to_str().unwrap(),
        ])
        .env("UNREALNET_ORT_LIB", "/nonexistent/libonnxruntime.so")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("UNREALNET_ORT_LIB") && err.contains("/nonexistent/libonnxruntime.so"),
        "{err}"
    );
}

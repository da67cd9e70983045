//! Robot slots expire (issue 18, item 3): a flood of one-off robot ids fills
//! `limits.max_robots`, but once they have been idle for
//! `limits.robot_idle_expiry_s` a real new robot gets a slot, and the
//! expired robots' maps and metric series are gone.

use nalgebra::Isometry3;
use std::sync::Arc;
use unrealnet::config::Config;
use unrealnet::core::grid::GridSpec;
use unrealnet::model::Model;
use unrealnet::service::Service;

fn service(max_robots: usize, expiry_s: f64) -> Arc<Service> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    let model = Arc::new(Model::load(&path, &GridSpec::default(), 1).unwrap());
    let mut c = Config::default();
    c.zenoh.enabled = false;
    c.limits.max_robots = max_robots;
    c.limits.robot_idle_expiry_s = expiry_s;
    Service::new(model, c.into_valid().unwrap()).unwrap()
}

fn ids(svc: &Service) -> Vec<String> {
    svc.robots()
        .unwrap()
        .into_iter()
        .map(|r| r.robot_id)
        .collect()
}

#[tokio::test]
async fn a_flood_of_ids_does_not_lock_out_a_new_robot_after_the_idle_expiry() {
    let svc = service(3, 0.3);
    let pose = Isometry3::identity();
    for i in 0..3 {
        svc.record_pose(&format!("flood-{i}"), 1, pose).unwrap();
    }
    svc.metrics
        .scans_rejected
        .get_or_create(&unrealnet::service::metrics::robot("flood-0"))
        .inc();
    let err = svc
        .record_pose("real-robot", 1, pose)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("max_robots") && err.contains("robot_idle_expiry_s"),
        "{err}"
    );
    // a robot that keeps sending keeps its slot
    for _ in 0..4 {
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        svc.record_pose("flood-2", 2, pose).unwrap();
    }
    svc.record_pose("real-robot", 1, pose)
        .expect("a slot after the idle ones expired");
    let mut now = ids(&svc);
    now.sort();
    assert_eq!(now, ["flood-2", "real-robot"]);
    assert!(
        svc.robot("flood-0").is_err(),
        "the expired robot's map is gone"
    );
    let text = svc.metrics.encode();
    assert!(
        !text.contains("flood-0"),
        "flood-0's metric series outlived its slot"
    );
    let listed = svc.robots().unwrap();
    let flood2 = listed.iter().find(|r| r.robot_id == "flood-2").unwrap();
    assert!(flood2.idle_s < 0.3, "{}", flood2.idle_s);
}

#[tokio::test]
async fn ids_that_never_got_a_scan_fused_expire_sooner() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    let model = Arc::new(Model::load(&path, &GridSpec::default(), 1).unwrap());
    let mut c = Config::default();
    c.zenoh.enabled = false;
    c.limits.max_robots = 3;
    c.limits.robot_idle_expiry_s = 600.0;
    c.limits.unfused_robot_expiry_s = 0.3;
    let svc = Service::new(model, c.into_valid().unwrap()).unwrap();
    let junk = unrealnet::Error::invalid("cloud.xyz_m", "a NaN point");
    for i in 0..3 {
        svc.record_rejection(
            &format!("junk-{i}"),
            &unrealnet::service::sender::Sender::Local,
            &junk,
        );
    }
    assert_eq!(ids(&svc).len(), 3);
    let pose = Isometry3::identity();
    assert!(svc.record_pose("real-robot", 1, pose).is_err());
    tokio::time::sleep(std::time::Duration::from_millis(400)).await;
    // 0.4 s < robot_idle_expiry_s, but none of the junk ids fused a scan
    svc.record_pose("real-robot", 1, pose)
        .expect("the junk ids' slots expired after unfused_robot_expiry_s");
    assert_eq!(ids(&svc), ["real-robot"]);
}

#[test]
fn the_expiry_must_be_a_positive_number_of_seconds() {
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let mut c = Config::default();
        c.limits.robot_idle_expiry_s = bad;
        let err = c.into_valid().unwrap_err().to_string();
        assert!(err.contains("limits.robot_idle_expiry_s"), "{bad}: {err}");
    }
}

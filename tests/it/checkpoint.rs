//! Fused maps survive restarts (issue 18, item 4): with `state.dir` set the
//! service checkpoints every robot's map (on an interval and at shutdown)
//! and a new server on the same directory has the same robots with the same
//! maps, bit for bit; corrupt, truncated, other-version and other-grid
//! checkpoints are counted and skipped, never fatal; with `state.dir` unset
//! nothing is written.

use crate::it::service::{client, eventually, ingest, metric, ouster_xyz};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use unrealnet::config::Config;
use unrealnet::core::fused_file::{self, RobotRecord};
use unrealnet::core::fusion::FusedMap;
use unrealnet::core::grid::GridSpec;
use unrealnet::server::{self, Running};
use unrealnet::service::checkpoint::{self, ENVELOPE_VERSION, HEADER_LEN};
use unrealnet::service::robot::FusedSnapshot;

fn model_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx")
}

/// The service's test config (ephemeral ports, no Zenoh) with `state.dir`.
fn config(state_dir: Option<&Path>) -> Config {
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path = model_path();
    c.limits.max_points = 150_000;
    c.zenoh.enabled = false;
    c.state.dir = state_dir.map(Path::to_path_buf);
    c
}

async fn start(c: Config) -> Running {
    server::start(c.into_valid().unwrap()).await.unwrap()
}

/// The ids of the robots `r` serves.
fn robot_ids(r: &Running) -> Vec<String> {
    r.service
        .robots()
        .unwrap()
        .into_iter()
        .map(|s| s.robot_id)
        .collect()
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_same_map(a: &FusedSnapshot, b: &FusedSnapshot) {
    assert_eq!(a.map.grid(), b.map.grid(), "grid and centre");
    assert_eq!(bits(a.map.mean()), bits(b.map.mean()), "means");
    assert_eq!(
        bits(a.map.stddev().unwrap()),
        bits(b.map.stddev().unwrap()),
        "stddevs"
    );
    assert_eq!(a.map.observed(), b.map.observed(), "observed cells");
    assert_eq!(a.counts, b.counts, "counts");
    assert_eq!(
        (&a.seen_count, &a.last_seen_ns),
        (&b.seen_count, &b.last_seen_ns),
        "evidence: scans with points and when"
    );
    assert_eq!(
        (a.stamp_ns, a.sequence, a.map_from_sensor),
        (b.stamp_ns, b.sequence, b.map_from_sensor)
    );
}

/// Ingests the real Ouster frame for each robot (at two poses, so that the
/// map has scrolled) and shuts the server down; the snapshots before.
async fn fuse_and_stop(dir: &Path, robots: &[&str]) -> Vec<FusedSnapshot> {
    let r = start(config(Some(dir))).await;
    let mut c = client(&r).await;
    let xyz = ouster_xyz();
    for id in robots {
        ingest(&mut c, id, xyz.clone(), 100, 0.0).await;
        ingest(&mut c, id, xyz.clone(), 200, 0.73).await;
    }
    let before: Vec<FusedSnapshot> = robots
        .iter()
        .map(|id| r.service.fused_map(id).unwrap())
        .collect();
    r.shutdown().await;
    before
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fused_map_reloads_bit_for_bit_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let before = fuse_and_stop(dir.path(), &["ckpt-1"]).await.remove(0);
    assert!(before.counts.iter().filter(|&&c| c > 0).count() > 1000);
    assert_ne!(
        before.map.grid().centre_xy_m(),
        [0.0, 0.0],
        "the map scrolled"
    );
    assert_eq!(files(dir.path()), ["ckpt-1.unrealnet-map"]);

    let r = start(config(Some(dir.path()))).await;
    let listed = r.service.robots().unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].robot_id, "ckpt-1");
    assert_eq!(listed[0].scans_fused, 2);
    let after = r.service.fused_map("ckpt-1").unwrap();
    assert_same_map(&before, &after);
    assert_eq!(
        metric(&r.service, "unrealnet_checkpoints_restored_total", ""),
        1.0
    );
    // the restored map is served and goes on fusing
    let mut c = client(&r).await;
    let resp = c
        .get_fused_map(unrealnet::api::pb::GetFusedMapRequest {
            robot_id: "ckpt-1".into(),
        })
        .await;
    assert!(resp.is_ok(), "{resp:?}");
    let out = ingest(&mut c, "ckpt-1", ouster_xyz(), 300, 1.1).await;
    assert_eq!(out.sequence, before.sequence + 1);
    // unchanged maps are not rewritten; this one changed
    let report = r.service.checkpoint_all().unwrap();
    assert!(report.enabled);
    assert_eq!((report.written, report.unchanged, report.failed), (1, 0, 0));
    let report = r.service.checkpoint_all().unwrap();
    assert_eq!((report.written, report.unchanged), (0, 1));
    r.shutdown().await;
}

/// A valid checkpoint file for `id` on `grid`, with an empty map.
fn synthetic(id: &str, grid: GridSpec) -> Vec<u8> {
    let map = FusedMap::new(grid).unwrap();
    let record = RobotRecord {
        robot_id: id.into(),
        stamp_ns: 5,
        sequence: 1,
        scans_fused: 1,
        map_from_sensor: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    };
    checkpoint::encode_file(&fused_file::to_bytes(&map, &record).unwrap())
}

/// A state dir turned against the server (issue 27): a checkpoint name
/// that is a symlink to `/dev/zero`, a FIFO and a directory. The service
/// starts at once with those skipped and counted, and the good checkpoint
/// loads; a state dir it cannot write is refused at start, by name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn symlinks_fifos_and_directories_in_the_state_dir_are_skipped_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let before = fuse_and_stop(dir.path(), &["good"]).await;
    let path = |id: &str| dir.path().join(format!("{id}.unrealnet-map"));
    std::os::unix::fs::symlink("/dev/zero", path("zero")).unwrap();
    // a link to a good checkpoint is refused too: links are not followed
    std::os::unix::fs::symlink(path("good"), path("link")).unwrap();
    let made = std::process::Command::new("mkfifo")
        .arg(path("fifo"))
        .status()
        .unwrap();
    assert!(made.success(), "mkfifo");
    std::fs::create_dir(path("folder")).unwrap();

    let t = std::time::Instant::now();
    let r = start(config(Some(dir.path()))).await;
    let took = t.elapsed();
    let ids = robot_ids(&r);
    assert_eq!(ids, ["good"]);
    assert_same_map(&before[0], &r.service.fused_map("good").unwrap());
    let not_regular = metric(
        &r.service,
        "unrealnet_checkpoints_skipped_total",
        "reason=\"not_regular\"",
    );
    assert_eq!(not_regular, 4.0, "{}", r.service.metrics.encode());
    assert!(
        took < std::time::Duration::from_secs(2),
        "start took {took:?}"
    );
    r.shutdown().await;

    // a state dir that cannot be written: refused at start, naming it
    let ro = tempfile::tempdir().unwrap();
    let mut perms = std::fs::metadata(ro.path()).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o500);
    std::fs::set_permissions(ro.path(), perms).unwrap();
    let probe = ro.path().join("x");
    if std::fs::write(&probe, b"").is_ok() {
        // running as root: permissions do not stop the write; nothing to test
        let _ = std::fs::remove_file(&probe);
    } else {
        let e = server::start(config(Some(ro.path())).into_valid().unwrap())
            .await
            .err()
            .expect("a read-only state.dir is refused");
        let msg = e.to_string();
        assert!(
            msg.contains("state.dir") && msg.contains("not writable"),
            "{msg}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corrupt_truncated_and_foreign_checkpoints_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let before = fuse_and_stop(dir.path(), &["good", "flipped", "cut"]).await;
    let path = |id: &str| dir.path().join(format!("{id}.unrealnet-map"));
    // one flipped byte in the middle of the payload
    let mut b = std::fs::read(path("flipped")).unwrap();
    let mid = HEADER_LEN + (b.len() - HEADER_LEN) / 2;
    b[mid] ^= 0x10;
    std::fs::write(path("flipped"), b).unwrap();
    // cut short, as a crash without the atomic rename would leave it
    let b = std::fs::read(path("cut")).unwrap();
    std::fs::write(path("cut"), &b[..b.len() * 2 / 3]).unwrap();
    // another fusion grid (100 cells of 0.05 m instead of 200)
    let small = GridSpec::new(5.0, 0.05).unwrap();
    std::fs::write(path("othergrid"), synthetic("othergrid", small)).unwrap();
    // a future envelope version
    let mut b = synthetic("future", GridSpec::new(10.0, 0.05).unwrap());
    b[8..12].copy_from_slice(&(ENVELOPE_VERSION + 1).to_le_bytes());
    std::fs::write(path("future"), b).unwrap();
    // not a checkpoint at all
    std::fs::write(path("junk"), b"hello").unwrap();
    // a file named for another robot than it holds
    std::fs::copy(path("good"), path("impostor")).unwrap();

    let r = start(config(Some(dir.path()))).await;
    let ids = robot_ids(&r);
    assert_eq!(ids, ["good"], "only the good checkpoint loads");
    assert_same_map(&before[0], &r.service.fused_map("good").unwrap());
    let skipped = |reason: &str| {
        metric(
            &r.service,
            "unrealnet_checkpoints_skipped_total",
            &format!("reason=\"{reason}\""),
        )
    };
    assert_eq!(skipped("checksum"), 1.0, "{}", r.service.metrics.encode());
    assert_eq!(skipped("truncated"), 2.0, "cut and junk");
    assert_eq!(skipped("grid"), 1.0);
    assert_eq!(skipped("version"), 1.0);
    assert_eq!(skipped("robot_id"), 1.0);
    assert_eq!(
        metric(&r.service, "unrealnet_checkpoints_skipped_total", ""),
        6.0
    );
    // the service runs: the skipped robots start afresh when they send
    let mut c = client(&r).await;
    let out = ingest(&mut c, "flipped", ouster_xyz(), 300, 0.0).await;
    assert_eq!(out.sequence, 1);
    r.shutdown().await;
    // and their next checkpoint replaces the bad file
    let b = std::fs::read(path("flipped")).unwrap();
    assert!(checkpoint::decode_file(&b).is_ok());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restoring_respects_max_robots_and_needs_no_model_run() {
    let dir = tempfile::tempdir().unwrap();
    let grid = GridSpec::new(10.0, 0.05).unwrap();
    for id in ["r1", "r2", "r3"] {
        std::fs::write(
            dir.path().join(format!("{id}.unrealnet-map")),
            synthetic(id, grid),
        )
        .unwrap();
    }
    // a temporary file of a write cut short by a crash is removed
    std::fs::write(dir.path().join(".r1.unrealnet-map.99.tmp"), b"x").unwrap();
    let mut c = config(Some(dir.path()));
    c.limits.max_robots = 2;
    let model =
        Arc::new(unrealnet::model::Model::load(&model_path(), &GridSpec::default(), 1).unwrap());
    let svc = unrealnet::service::Service::new(model, c.into_valid().unwrap()).unwrap();
    assert_eq!(svc.robots().unwrap().len(), 2);
    assert_eq!(
        metric(
            &svc,
            "unrealnet_checkpoints_skipped_total",
            "reason=\"max_robots\""
        ),
        1.0
    );
    assert_eq!(
        files(dir.path()),
        ["r1.unrealnet-map", "r2.unrealnet-map", "r3.unrealnet-map"]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_are_checkpointed_on_the_interval() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(Some(dir.path()));
    cfg.state.checkpoint_interval_s = 1.0;
    let r = start(cfg).await;
    let mut c = client(&r).await;
    ingest(&mut c, "tick", ouster_xyz(), 1, 0.0).await;
    let file = dir.path().join("tick.unrealnet-map");
    let svc = r.service.clone();
    // the counter goes up after the file is renamed into place: wait on the
    // counter, not the file, or the read below can race the increment
    eventually(10, "the interval checkpoint", || {
        metric(&svc, "unrealnet_checkpoints_written_total", "") >= 1.0
    })
    .await;
    assert!(file.exists());
    // the map did not change: the next ticks write nothing
    let written = metric(&svc, "unrealnet_checkpoints_written_total", "");
    tokio::time::sleep(std::time::Duration::from_millis(2500)).await;
    assert_eq!(
        metric(&svc, "unrealnet_checkpoints_written_total", ""),
        written
    );
    let bytes = std::fs::read(&file).unwrap();
    let payload = checkpoint::decode_file(&bytes).unwrap();
    let cp = fused_file::from_bytes(payload).unwrap();
    assert_eq!(cp.robot.robot_id, "tick");
    assert_eq!(cp.robot.sequence, 1);
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_no_state_dir_nothing_is_written() {
    let cwd_before = files(Path::new("."));
    let r = start(config(None)).await;
    let mut c = client(&r).await;
    ingest(&mut c, "volatile", ouster_xyz(), 1, 0.0).await;
    let report = r.service.checkpoint_all().unwrap();
    assert!(!report.enabled);
    assert_eq!(report.written, 0);
    let svc = r.service.clone();
    r.shutdown().await;
    assert_eq!(metric(&svc, "unrealnet_checkpoints_written_total", ""), 0.0);
    assert!(
        !files(Path::new("."))
            .iter()
            .any(|f| f.ends_with(".unrealnet-map") && !cwd_before.contains(f))
    );
}

#[test]
fn the_state_section_is_validated_and_read_from_the_environment() {
    let mut c = Config::default();
    assert_eq!(c.state.dir, None, "off by default");
    c.apply_vars(|k| (k == "UNREALNET_STATE_DIR").then(|| "/var/lib/unrealnet".into()))
        .unwrap();
    assert_eq!(
        c.state.dir.as_deref(),
        Some(Path::new("/var/lib/unrealnet"))
    );
    c.apply_vars(|k| (k == "UNREALNET_STATE_DIR").then(String::new))
        .unwrap();
    assert_eq!(c.state.dir, None, "an empty value turns it off");
    for bad in [0.0, -1.0, f64::NAN, 1e9] {
        let mut c = Config::default();
        c.state.checkpoint_interval_s = bad;
        let e = c.into_valid().unwrap_err().to_string();
        assert!(e.contains("state.checkpoint_interval_s"), "{bad}: {e}");
    }
    let c: Config =
        toml::from_str("[state]\ndir = \"/tmp/x\"\ncheckpoint_interval_s = 5.0").unwrap();
    assert_eq!(c.state.checkpoint_interval_s, 5.0);
}

/// A fleet group restores only the robots its `zenoh.robots` serves (a
/// shared state dir, or a group whose expression changed, must not serve
/// another group's robots); the others are skipped as `not_served` and
/// left in place.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_group_restores_only_its_own_robots() {
    let dir = tempfile::tempdir().unwrap();
    fuse_and_stop(dir.path(), &["fleet-a-01", "fleet-b-01"]).await;
    let mut c = config(Some(dir.path()));
    c.zenoh.enabled = true;
    c.zenoh.listen = vec![format!("tcp/127.0.0.1:{}", super::service::free_port())];
    c.zenoh.robots = "fleet-a-*".into();
    let r = start(c).await;
    assert_eq!(robot_ids(&r), vec!["fleet-a-01".to_string()]);
    assert_eq!(
        super::service::metric(
            &r.service,
            "unrealnet_checkpoints_skipped_total",
            "not_served"
        ),
        1.0
    );
    assert!(
        files(dir.path())
            .iter()
            .any(|f| f.starts_with("fleet-b-01"))
    );
    r.shutdown().await;
}

//! Cloud readers against fixtures written by independent Python libraries
//! (tests/fixtures/make_fixtures.py), the real data in shared/, and broken files.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::Error;
use unrealnet_core::io::{CloudFormat, bin_sidecar, e57, read_cloud};

const N: usize = 300;
const REAL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/real");

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(name)
}

/// The grid make_fixtures.py writes: point i and its intensity.
fn grid(i: usize) -> ([f32; 3], f32) {
    let x = (i % 20) as f32 * 0.25 - 2.5;
    let y = (i / 20) as f32 * 0.5 - 3.0;
    let z = ((i * 7) % 13) as f32 * 0.125 - 0.75;
    (([x, y, z]), ((i * 37) % 256) as f32)
}

/// Checks `cloud` is the grid, within `tol`, with intensity `scale * grid` or none.
fn assert_grid(cloud: &PointCloud, tol: f32, intensity_scale: Option<f32>) {
    assert_eq!(cloud.len(), N);
    for (i, p) in cloud.xyz().iter().enumerate() {
        let (q, _) = grid(i);
        for k in 0..3 {
            assert!((p[k] - q[k]).abs() <= tol, "point {i}: {p:?} != {q:?}");
        }
    }
    match (intensity_scale, &cloud.intensity()) {
        (None, None) => {}
        (Some(s), Some(v)) => {
            assert_eq!(v.len(), N);
            for (i, &got) in v.iter().enumerate() {
                assert_eq!(got, grid(i).1 * s, "intensity of point {i}");
            }
        }
        (want, got) => panic!("intensity: expected {want:?}, got {:?}", got.is_some()),
    }
}

fn read_fixture(name: &str) -> PointCloud {
    read_cloud(&fixture(name), None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn format_names_parse() {
    for (s, f) in [
        ("kitti", CloudFormat::Kitti),
        ("bin", CloudFormat::Bin),
        ("PCD", CloudFormat::Pcd),
        ("ply", CloudFormat::Ply),
        ("las", CloudFormat::Las),
        ("laz", CloudFormat::Las),
        ("e57", CloudFormat::E57),
    ] {
        assert_eq!(CloudFormat::from_str(s).ok(), Some(f), "{s}");
    }
    let e = CloudFormat::from_str("xyz")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("xyz") && e.contains("kitti, bin, pcd, ply, las, laz, e57"),
        "{e}"
    );
}

#[test]
fn format_from_extension() {
    let f = |p: &str| CloudFormat::from_path(Path::new(p)).ok();
    assert_eq!(f("a/b.PCD"), Some(CloudFormat::Pcd));
    assert_eq!(f("b.Ply"), Some(CloudFormat::Ply));
    assert_eq!(f("b.laz"), Some(CloudFormat::Las));
    assert_eq!(f("b.LAS"), Some(CloudFormat::Las));
    assert_eq!(f("b.e57"), Some(CloudFormat::E57));
    let kitti = fixture("cloud.kitti.bin");
    let sidecar = fixture("cloud_sidecar.bin");
    assert_eq!(
        CloudFormat::from_path(&kitti).ok(),
        Some(CloudFormat::Kitti)
    );
    assert_eq!(
        CloudFormat::from_path(&sidecar).ok(),
        Some(CloudFormat::Bin)
    );
    for bad in ["scan.xyz", "scan"] {
        let e = CloudFormat::from_path(Path::new(bad))
            .err()
            .map(|e| e.to_string());
        let e = e.unwrap_or_default();
        assert!(
            e.contains(bad) && e.contains("--format") && e.contains(".pcd"),
            "{e}"
        );
    }
}

#[test]
fn kitti_fixture() {
    assert_grid(&read_fixture("cloud.kitti.bin"), 0.0, Some(1.0));
}

#[test]
fn sidecar_fixture() {
    assert_grid(&read_fixture("cloud_sidecar.bin"), 0.0, Some(1.0));
}

#[test]
fn pcd_fixtures() {
    for name in [
        "cloud_ascii.pcd",
        "cloud_binary.pcd",
        "cloud_binary_compressed.pcd",
    ] {
        assert_grid(&read_fixture(name), 0.0, Some(1.0));
    }
}

#[test]
fn ply_fixtures() {
    assert_grid(&read_fixture("cloud_ascii.ply"), 0.0, Some(1.0));
    assert_grid(&read_fixture("cloud_binary_le.ply"), 0.0, Some(1.0));
    assert_grid(&read_fixture("cloud_binary_be.ply"), 0.0, None);
}

#[test]
fn las_and_laz_fixtures() {
    // Stored as integers at 1 mm scale; intensity written as 100 * grid.
    assert_grid(&read_fixture("cloud.las"), 1e-6, Some(100.0));
    assert_grid(&read_fixture("cloud.laz"), 1e-6, Some(100.0));
}

#[test]
fn e57_fixture_matches_pye57() {
    let text = std::fs::read_to_string(fixture("cloud.e57.expected.json")).expect("expected.json");
    let want: serde_json::Value = serde_json::from_str(&text).expect("json");
    let pts = want["points"].as_array().expect("points");
    let inten = want["intensity"].as_array().expect("intensity");
    let r = e57::read_counted(&fixture("cloud.e57")).expect("cloud.e57");
    assert_eq!(r.scans, 2);
    assert_eq!(
        r.skipped_invalid as u64,
        want["skipped_invalid"].as_u64().expect("skipped")
    );
    assert_eq!(r.cloud.len(), pts.len());
    let got_i = r.cloud.intensity().expect("intensity");
    for (i, (p, q)) in r.cloud.xyz().iter().zip(pts).enumerate() {
        for k in 0..3 {
            let q = q[k].as_f64().expect("number") as f32;
            assert!((p[k] - q).abs() < 1e-5, "point {i}: {p:?} vs {:?}", pts[i]);
        }
        let qi = inten[i].as_f64().expect("number") as f32;
        assert!((got_i[i] - qi).abs() < 1e-6, "intensity {i}");
    }
    assert_eq!(read_fixture("cloud.e57"), r.cloud);
}

/// Reads a real file and checks it against its sidecar: count, fields, bounds.
fn check_real(rel: &str, with_intensity: bool) {
    let path = Path::new(REAL).join(rel);
    assert!(
        path.exists(),
        "{} missing: shared/ must lie next to the crate",
        path.display()
    );
    let car = bin_sidecar::read_sidecar(&path).expect("sidecar");
    let cloud = read_cloud(&path, None).expect("real cloud");
    assert_eq!(cloud.len(), car.point_count);
    assert_eq!(cloud.intensity().is_some(), with_intensity);
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(bin_sidecar::sidecar_path(&path)).expect("json"),
    )
    .expect("json");
    for k in 0..3 {
        let lo = cloud
            .xyz()
            .iter()
            .map(|p| p[k])
            .fold(f32::INFINITY, f32::min);
        let hi = cloud
            .xyz()
            .iter()
            .map(|p| p[k])
            .fold(f32::NEG_INFINITY, f32::max);
        // The sidecar prints the f32 bounds as f64; compare as f32.
        assert_eq!(
            lo,
            meta["bounds_min"][k].as_f64().expect("bounds_min") as f32
        );
        assert_eq!(
            hi,
            meta["bounds_max"][k].as_f64().expect("bounds_max") as f32
        );
    }
}

#[test]
fn real_ouster_frame() {
    check_real("ouster_os1_128_seq/frame0.bin", true);
}

#[test]
fn real_pcl_room_scan() {
    check_real("pcl_room_scan1.bin", false);
}

#[test]
fn pcd_old_header_without_count_viewpoint_points() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("old.pcd");
    let text = "# .PCD v.5 - Point Cloud Data file format\nVERSION .5\nCOLUMNS x y z\nSIZE 4 4 4\n\
                TYPE F F F\nWIDTH 2\nHEIGHT 1\nDATA ascii\n1 2 3\n\n-4.5 nan 6e-1\n";
    std::fs::write(&path, text).expect("write");
    let c = read_cloud(&path, None).expect("old pcd");
    assert_eq!(c.len(), 2);
    assert_eq!(c.xyz()[0], [1.0, 2.0, 3.0]);
    assert!(c.xyz()[1][1].is_nan() && c.xyz()[1][0] == -4.5 && c.xyz()[1][2] == 0.6);
    assert!(c.intensity().is_none());
}

// ---- broken files: each is an Error::Format naming the file and what was expected

/// Writes `bytes` as `name` in a fresh directory and reads it.
fn read_broken(name: &str, bytes: &[u8], format: Option<CloudFormat>) -> String {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).expect("write");
    broken_at(&path, format)
}

fn broken_at(path: &Path, format: Option<CloudFormat>) -> String {
    let e = match read_cloud(path, format) {
        Ok(c) => panic!(
            "{} read {} points, expected an error",
            path.display(),
            c.len()
        ),
        Err(e) => e,
    };
    assert!(matches!(e, Error::Format { .. }), "{e:?}");
    let msg = e.to_string();
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    assert!(msg.contains(name), "message does not name the file: {msg}");
    msg
}

fn fixture_bytes(name: &str) -> Vec<u8> {
    std::fs::read(fixture(name)).expect("fixture")
}

fn cut(mut bytes: Vec<u8>, n: usize) -> Vec<u8> {
    bytes.truncate(bytes.len() - n);
    bytes
}

#[test]
fn truncated_binary_pcd() {
    let msg = read_broken(
        "short.pcd",
        &cut(fixture_bytes("cloud_binary.pcd"), 10),
        None,
    );
    assert!(
        msg.contains("bytes of binary data") && msg.contains("POINTS 300"),
        "{msg}"
    );
}

#[test]
fn truncated_binary_compressed_pcd() {
    let bytes = fixture_bytes("cloud_binary_compressed.pcd");
    let msg = read_broken("short.pcd", &cut(bytes.clone(), 10), None);
    assert!(msg.contains("LZF data"), "{msg}");
    // cut inside the two size words
    let header_end = bytes
        .windows(18)
        .position(|w| w == b"binary_compressed\n")
        .expect("DATA")
        + 18;
    let msg = read_broken("short.pcd", &bytes[..header_end + 5], None);
    assert!(msg.contains("uncompressed size"), "{msg}");
}

#[test]
fn truncated_ascii_pcd() {
    let text = String::from_utf8(fixture_bytes("cloud_ascii.pcd")).expect("utf8");
    let short: Vec<&str> = text.lines().take(10 + 200).collect();
    let msg = read_broken("short.pcd", short.join("\n").as_bytes(), None);
    assert!(msg.contains("POINTS 300 point lines, found 200"), "{msg}");
    let bad = text.replacen("-2.2500000000", "-2.25x", 1);
    let msg = read_broken("bad.pcd", bad.as_bytes(), None);
    assert!(msg.contains("line 12") && msg.contains("-2.25x"), "{msg}");
}

#[test]
fn pcd_header_missing_key() {
    let text = String::from_utf8(fixture_bytes("cloud_ascii.pcd")).expect("utf8");
    let no_size: String = text
        .lines()
        .filter(|l| !l.starts_with("SIZE"))
        .map(|l| format!("{l}\n"))
        .collect();
    let msg = read_broken("nosize.pcd", no_size.as_bytes(), None);
    assert!(msg.contains("header key SIZE"), "{msg}");
    let no_data = text.replace("DATA ascii", "");
    let msg = read_broken("nodata.pcd", no_data.as_bytes(), None);
    assert!(msg.contains("DATA"), "{msg}");
    let no_z = text.replace("FIELDS x y z", "FIELDS x y w");
    let msg = read_broken("noz.pcd", no_z.as_bytes(), None);
    assert!(msg.contains("x, y and z"), "{msg}");
}

#[test]
fn kitti_with_17_bytes() {
    let msg = read_broken("scan.bin", &[0u8; 17], None);
    assert!(
        msg.contains("17 bytes") && msg.contains("multiple of 16"),
        "{msg}"
    );
}

#[test]
fn ply_with_bad_header() {
    let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\nend_header\n1\n";
    let msg = read_broken("bad.ply", text, None);
    assert!(msg.contains("PLY header"), "{msg}");
    let no_z = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n";
    let msg = read_broken("noz.ply", no_z, None);
    assert!(msg.contains("`z`"), "{msg}");
    let msg = read_broken(
        "short.ply",
        &cut(fixture_bytes("cloud_binary_le.ply"), 7),
        None,
    );
    assert!(msg.contains("300 `vertex` elements"), "{msg}");
}

#[test]
fn sidecar_shorter_than_point_count() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bin = dir.path().join("short.bin");
    std::fs::write(&bin, [0u8; 12 * 10]).expect("bin");
    let json = r#"{"fields": ["x", "y", "z"], "stride_bytes": 12, "point_count": 20}"#;
    std::fs::write(dir.path().join("short.json"), json).expect("json");
    assert_eq!(CloudFormat::from_path(&bin).ok(), Some(CloudFormat::Bin));
    let msg = broken_at(&bin, None);
    assert!(
        msg.contains("point_count 20") && msg.contains("240 bytes") && msg.contains("found 120"),
        "{msg}"
    );

    let json = r#"{"fields": ["x", "y", "i"], "stride_bytes": 12, "point_count": 10}"#;
    std::fs::write(dir.path().join("short.json"), json).expect("json");
    let e = read_cloud(&bin, None)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("short.json") && e.contains("x, y and z"), "{e}");
}

#[test]
fn truncated_las_laz_e57() {
    for (name, n) in [("cloud.las", 100), ("cloud.laz", 100), ("cloud.e57", 3000)] {
        let ext = name.rsplit('.').next().unwrap_or_default();
        read_broken(&format!("short.{ext}"), &cut(fixture_bytes(name), n), None);
    }
}

#[test]
fn missing_file_is_io_error() {
    let e = read_cloud(Path::new("/nonexistent/cloud.pcd"), None).err();
    assert!(matches!(e, Some(Error::Io { .. })), "{e:?}");
}

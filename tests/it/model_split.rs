//! The service's cut of the model (PointNet + cell max-pool in Rust, the rest
//! in ONNX Runtime) gives the whole exported graph's numbers on real frames,
//! and a model whose `split` metadata is missing or does not describe its
//! graph is refused, naming the field.

use crate::it::common::real_data;
use std::path::{Path, PathBuf};
use unrealnet::core::feature_map::{FEATURE_COUNT, Feature};
use unrealnet::core::grid::GridSpec;
use unrealnet::io::read_cloud;
use unrealnet::model::metadata::METADATA_KEY;
use unrealnet::model::onnx_file;
use unrealnet::model::{Model, OrtSettings, ReferenceGraph};

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx")
}

/// The real frames of ../shared/data/real, and the Ouster frame scaled by
/// 1/4 (about 68k real points on the grid: a legged robot's load).
fn real_frames() -> Vec<(String, Vec<[f32; 3]>)> {
    let mut frames: Vec<(String, Vec<[f32; 3]>)> = (0..3)
        .map(|k| {
            let name = format!("ouster_os1_128_seq/frame{k}.bin");
            (
                name.clone(),
                read_cloud(&real_data(&name), None).unwrap().into_xyz(),
            )
        })
        .collect();
    let room = read_cloud(&real_data("pcl_room_scan1.bin"), None)
        .unwrap()
        .into_xyz();
    frames.push(("pcl_room_scan1.bin".into(), room));
    let dense = frames[0].1.iter().map(|p| p.map(|v| v / 4.0)).collect();
    frames.push(("frame0 scaled by 1/4".into(), dense));
    frames
}

/// Largest |a - b| / max(|b|, floor) per feature layer, with `floor` 1 % of
/// the layer's largest |b| (so cells where a feature is ~0, e.g. a flat
/// floor's roughness, are compared at the layer's scale, not at 1e-9).
fn max_relative(a: &[f32], b: &[f32], cells: usize) -> f64 {
    let mut worst = 0.0f64;
    for (la, lb) in a.chunks_exact(cells).zip(b.chunks_exact(cells)) {
        let top = lb.iter().fold(0.0f64, |m, v| m.max(f64::from(v.abs())));
        let floor = (0.01 * top).max(f64::MIN_POSITIVE);
        for (x, y) in la.iter().zip(lb) {
            let d = (f64::from(*x) - f64::from(*y)).abs() / f64::from(y.abs()).max(floor);
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn the_cut_model_gives_the_whole_graphs_numbers_on_real_frames() {
    let path = shipped_path();
    let ort = OrtSettings::threads(1);
    let model = Model::load_with(&path, &GridSpec::default(), &ort).unwrap();
    let whole = ReferenceGraph::load(&path, &GridSpec::default(), &ort).unwrap();
    let cells = model.pillar_spec().grid.cell_count();
    let mut dense_points = 0;
    for (name, xyz) in real_frames() {
        let p = model.predict(&xyz).unwrap();
        let (mean, stddev, _) = whole.predict(&xyz).unwrap();
        let sd = p.map.stddev().unwrap();
        assert_eq!(
            (p.map.mean().len(), sd.len()),
            (FEATURE_COUNT * cells, FEATURE_COUNT * cells)
        );
        let (rm, rs) = (
            max_relative(p.map.mean(), &mean, cells),
            max_relative(sd, &stddev, cells),
        );
        // The service pools the points with the PointNet's map split into a
        // part per point and a part per cell (unrealnet_core's
        // `cell_split.rs`): its grid differs from the graph's by rounding
        // (under 1e-6 of a channel's largest value on these frames). How far
        // the network carries that is measured on the whole graph itself:
        // every z one ulp higher (no point changes cell).
        let nudged: Vec<[f32; 3]> = xyz.iter().map(|p| [p[0], p[1], p[2].next_up()]).collect();
        let (mean_n, stddev_n, _) = whole.predict(&nudged).unwrap();
        let (nm, ns) = (
            max_relative(&mean_n, &mean, cells),
            max_relative(&stddev_n, &stddev, cells),
        );
        eprintln!(
            "{name}: {} points on the grid, max relative difference mean {rm:.2e}, stddev {rs:.2e}; the whole graph with z one ulp up: {nm:.2e}, {ns:.2e}",
            p.points_used
        );
        // 1e-5, or 3 x the graph's own move from one ulp where that is more
        // (the real room: 1.4e-5 for the ulp, 2.5e-5 for the cut)
        let (tm, ts) = (1e-5f64.max(3.0 * nm), 1e-5f64.max(3.0 * ns));
        assert!(
            rm <= tm && rs <= ts,
            "{name}: mean {rm:.3e} > {tm:.1e} or stddev {rs:.3e} > {ts:.1e}"
        );
        // a wrong pool (e.g. the grid transposed) moves the terrain by
        // decimetres: the comparison above would see it
        let terrain = Feature::Terrain.index() * cells;
        assert!(mean[terrain..terrain + cells].iter().any(|v| *v != 0.0));
        if name.contains("1/4") {
            dense_points = p.points_used;
        }
    }
    assert!(
        dense_points > 60_000,
        "the dense frame has {dense_points} points on the grid"
    );
}

/// The shipped model with its metadata's `split` edited: the value at the
/// JSON pointer `at` (inside `split`) set to `value`, or `split` removed
/// when `at` is `None`; written to a temporary file.
fn with_split(dir: &Path, at: Option<&str>, value: serde_json::Value) -> PathBuf {
    let bytes = std::fs::read(shipped_path()).unwrap();
    let md = onnx_file::metadata(&bytes).unwrap();
    let json = &md.iter().find(|(k, _)| k == METADATA_KEY).unwrap().1;
    let mut meta: serde_json::Value = serde_json::from_str(json).unwrap();
    match at {
        Some(at) => *meta["split"].pointer_mut(at).expect("a field of split") = value,
        None => drop(meta.as_object_mut().unwrap().remove("split")),
    }
    let out = dir.join("edited.onnx");
    let bytes = onnx_file::with_metadata(&bytes, METADATA_KEY, Some(&meta.to_string())).unwrap();
    std::fs::write(&out, bytes).unwrap();
    out
}

fn load_error(path: &Path) -> String {
    Model::load(path, &GridSpec::default(), 1)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_model_without_or_with_a_wrong_split_is_refused_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let err = load_error(&with_split(dir.path(), None, serde_json::Value::Null));
    assert!(
        err.contains("split") && err.contains("--annotate-split"),
        "{err}"
    );
    let cases: [(&str, serde_json::Value, &[&str]); 4] = [
        (
            "/pointnet/weight",
            "model.down1.0.bias".into(),
            &["split.pointnet", "Gemm", "model.down1.0.bias"],
        ),
        (
            "/grid/tensor",
            "permute".into(),
            &["split.grid.tensor", "ScatterElements", "permute"],
        ),
        (
            "/pointnet/channels",
            16.into(),
            &["split.pointnet", "32 channels", "got 8 and 16"],
        ),
        ("/version", 2.into(), &["split.version", "got 2"]),
    ];
    for (at, value, words) in cases {
        let err = load_error(&with_split(dir.path(), Some(at), value));
        for w in words {
            assert!(err.contains(w), "{at}: `{w}` not in: {err}");
        }
    }
    // the same file with the split as shipped loads
    let same = with_split(dir.path(), Some("/version"), 1.into());
    Model::load(&same, &GridSpec::default(), 1).unwrap();
}

//! The real Ouster OS1-128 sequence (three frames, 10 Hz, with their
//! poses) fused by the service: the cells under the sensor have no points
//! (the street's first returns are 4 m out), so every frame's value there
//! is the network's inference, whose error repeats from frame to frame
//! (+0.3 to +0.4 m). Fusing them must not make that guess look more certain
//! than one frame of it: the fused terrain sigma there stays at least the
//! smallest single-frame sigma (the paper's filter shrank it from 0.33 to
//! 0.24 m with the bias unchanged).

use super::common::real_data;
use super::ros2_out::service;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use unrealnet::config::Config;
use unrealnet::core::feature_map::Feature;
use unrealnet::io::read_cloud;
use unrealnet::service::Service;
use unrealnet::service::cloud::ValidatedCloud;

const T0_NS: u64 = 1_700_000_000_000_000_000;
const SENSOR_HEIGHT_M: f64 = 1.95;

/// The sequence's sensor poses (KITTI 3 x 4 rows, frame 0 the origin),
/// lifted to the sensor's height above the street.
fn poses() -> Vec<Isometry3<f64>> {
    let text = std::fs::read_to_string(real_data("ouster_os1_128_seq/poses_kitti.txt")).unwrap();
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 12);
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            Isometry3::from_parts(Translation3::new(v[3], v[7], v[11] + SENSOR_HEIGHT_M), q)
        })
        .collect()
}

fn ingest(
    svc: &std::sync::Arc<Service>,
    robot: &str,
    k: usize,
    pose: Isometry3<f64>,
) -> impl std::future::Future<Output = ()> {
    let points = read_cloud(
        &real_data(&format!("ouster_os1_128_seq/frame{k}.bin")),
        None,
    )
    .unwrap()
    .into_xyz();
    let cloud = ValidatedCloud::new(
        points,
        T0_NS + k as u64 * 100_000_000,
        Some(pose),
        "cloud",
        &svc.config().limits,
    )
    .unwrap();
    let rx = svc.ingest(robot, cloud).unwrap();
    async move {
        rx.await.unwrap().unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fusing_the_real_sequence_keeps_the_inferred_terrain_sigma_under_the_sensor() {
    let svc = service(Config::default());
    let poses = poses();
    assert_eq!(poses.len(), 3);
    for (k, pose) in poses.iter().enumerate() {
        ingest(&svc, "seq", k, *pose).await;
        ingest(&svc, &format!("single{k}"), k, *pose).await;
    }
    let fused = svc.fused_map("seq").unwrap();
    let singles: Vec<_> = (0..3)
        .map(|k| svc.fused_map(&format!("single{k}")).unwrap())
        .collect();
    let grid = fused.map.grid();
    let sensor = poses[2].translation.vector;
    let sigma = |s: &unrealnet::service::robot::FusedSnapshot, row: usize, col: usize| {
        // the singles' grids are centred elsewhere: look the cell up by
        // its world position
        let [x, y] = grid.cell_centre(row, col);
        let (r, c) = s.map.grid().cell_of(x, y)?;
        let v = s.map.stddev_layer(Feature::Terrain)?[s.map.grid().index(r, c)];
        v.is_finite().then_some(v)
    };
    let n = grid.cells_per_side();
    let (mut fused_sigmas, mut single_min) = (Vec::new(), Vec::new());
    for row in 0..n {
        for col in 0..n {
            let [x, y] = grid.cell_centre(row, col);
            if (x - sensor.x).hypot(y - sensor.y) > 1.5
                || fused.seen_count[grid.index(row, col)] > 0
            {
                continue;
            }
            let Some(f) = sigma(&fused, row, col) else {
                continue;
            };
            let s: Vec<f32> = singles.iter().filter_map(|m| sigma(m, row, col)).collect();
            if s.len() < 3 {
                continue;
            }
            fused_sigmas.push(f);
            single_min.push(s.iter().copied().fold(f32::INFINITY, f32::min));
        }
    }
    assert!(
        fused_sigmas.len() > 1000,
        "{} cells under the sensor",
        fused_sigmas.len()
    );
    let below = fused_sigmas
        .iter()
        .zip(&single_min)
        .filter(|(f, s)| **f < **s * 0.999)
        .count();
    let median = |v: &[f32]| {
        let mut v = v.to_vec();
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    eprintln!(
        "{} inferred cells within 1.5 m of the sensor: fused terrain sigma median {:.3} m, smallest single frame's {:.3} m; {below} below it",
        fused_sigmas.len(),
        median(&fused_sigmas),
        median(&single_min)
    );
    assert_eq!(
        below, 0,
        "fusing repeated guesses made them look more certain"
    );
}

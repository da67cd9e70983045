//! Samples per second of the datagen pipeline on a synthetic 24 m room at
//! 1 cm spacing (for development; the benchmark is `cargo bench --bench datagen`).
use std::time::Instant;
use unrealnet::PointCloud;
use unrealnet::sim::dataset::{DatasetParams, Prepared, Split, generate_sample};
use unrealnet::sim::lidar::LidarModel;
use unrealnet::sim::noise::NoiseConfig;
use unrealnet::sim::rng::Rng;

fn main() {
    let mut xyz = Vec::new();
    let n = 2400;
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (i as f32 * 0.01, j as f32 * 0.01);
            xyz.push([x, y, 0.05 * (x * 0.5).sin()]);
        }
    }
    let cloud = PointCloud::from_xyz(xyz);
    let t = Instant::now();
    let params = DatasetParams::default();
    let env = Prepared::new(&cloud, &params).unwrap();
    println!("prepare {:.2} s", t.elapsed().as_secs_f64());
    let cells = env.pose_cells(Split::Train);
    let model = LidarModel::os1_64(1024).unwrap();
    let mut rng = Rng::new(1);
    let t = Instant::now();
    let k = 20;
    for _ in 0..k {
        generate_sample(&env, &params, &model, &NoiseConfig::default(), Split::Train, &cells, &mut rng).unwrap();
    }
    println!("{:.1} samples/s single thread", k as f64 / t.elapsed().as_secs_f64());
}

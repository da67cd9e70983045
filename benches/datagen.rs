//! Training-sample generation speed (`cargo bench --bench datagen`): one
//! sample = pose sampling, simulated OS1-64 scan at 1024 columns, noising
//! pipeline, label crop, on a 24 m procedural environment at 1 cm spacing.
//! The whole-process figure (environment, ground truth, shards on disk, both
//! cores) is what `unrealnet datagen` prints at the end of a run.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use unrealnet::sim::dataset::{DatasetParams, Prepared, Split, generate_sample};
use unrealnet::sim::env::{ProceduralParams, procedural};
use unrealnet::sim::lidar::LidarModel;
use unrealnet::sim::noise::NoiseConfig;
use unrealnet::sim::rng::Rng;

fn datagen(c: &mut Criterion) {
    let params = DatasetParams::default();
    let model = LidarModel::os1_64(1024).expect("model");
    let noise = NoiseConfig::default();
    let mut g = c.benchmark_group("datagen_sample_os1-64_1024");
    g.throughput(Throughput::Elements(1));
    for seed in [0u64, 2] {
        let env = procedural(seed, &ProceduralParams::default()).expect("environment");
        let prepared = Prepared::new(&env.cloud, &params).expect("ground truth");
        let cells = prepared.pose_cells(Split::Train, &params);
        let mut rng = Rng::new(7);
        g.bench_function(format!("{}_{}", env.kind, env.cloud.len()), |b| {
            b.iter(|| {
                generate_sample(
                    &prepared,
                    &params,
                    &model,
                    &noise,
                    Split::Train,
                    &cells,
                    &mut rng,
                )
                .expect("sample")
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(5));
    targets = datagen
}
criterion_main!(benches);

//! World tiles (`cargo bench --bench tiles`, issue 29): what scrolling costs
//! a fused map that keeps what leaves its window, and a 1 km walk's memory.
//!
//! * `fusion_200x200_walking_0.1m_per_scan/*`: one Kalman update of the
//!   service's default 200 x 200 fused map per scan while the robot walks
//!   +x at 0.1 m a scan (1 m/s at 10 Hz: two rows of cells leave and two
//!   enter each scan), `tiles_in_memory` 128 (the default) against 1 tile
//!   held (everything spilled at once: the price of the stowing itself is
//!   the same, the bookkeeping of many tiles is not);
//! * before the benchmarks, a 1 km walk (10,000 scans at 0.1 m) printing
//!   the tiles held, spilled and their bytes: the memory bound holds.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3};
use std::hint::black_box;
use unrealnet::core::feature_map::{FEATURE_COUNT, FeatureMap};
use unrealnet::core::fusion::tiles::Tile;
use unrealnet::core::fusion::{FusedMap, ScanUpdate};
use unrealnet::core::grid::GridSpec;

fn prediction() -> FeatureMap {
    let grid = GridSpec::default();
    let n = grid.cell_count();
    let mean = (0..FEATURE_COUNT * n)
        .map(|i| (i % 97) as f32 * 0.001)
        .collect();
    let stddev = vec![0.05; FEATURE_COUNT * n];
    FeatureMap::new(grid, mean, Some(stddev), vec![true; n]).expect("prediction")
}

fn walk_1km() {
    let pred = prediction();
    let mut map =
        FusedMap::new(GridSpec::from_parts(0.05, 200, [0.0, 0.0]).expect("grid")).expect("map");
    map.tiles_mut().set_max_tiles(128);
    let (mut spilled, mut peak) = (0usize, 0usize);
    let t = std::time::Instant::now();
    for k in 0..10_000u64 {
        let pose = Isometry3::from_parts(
            Translation3::new(0.1 * k as f64, 0.0, 0.5),
            Default::default(),
        );
        map.fuse(&ScanUpdate::new(&pred, pose, (k + 1) * 100_000_000))
            .expect("fuse");
        spilled += map.tiles_mut().take_spilled().len();
        peak = peak.max(map.tiles().len());
    }
    println!(
        "1 km walk: 10000 scans in {:.1} s; tiles held at most {peak} ({:.1} MiB, bound 128 = {:.1} MiB), {spilled} spilled ({:.1} MiB, to state.dir in the service)",
        t.elapsed().as_secs_f64(),
        (peak * Tile::BYTES) as f64 / 1048576.0,
        (128 * Tile::BYTES) as f64 / 1048576.0,
        (spilled * Tile::BYTES) as f64 / 1048576.0,
    );
}

fn walking(c: &mut Criterion) {
    // the record only under `cargo bench` (criterion's `--bench`), not when
    // `cargo test --all-targets` runs the benches once
    if std::env::args().any(|a| a == "--bench") {
        walk_1km();
    }
    let pred = prediction();
    let mut g = c.benchmark_group("fusion_200x200_walking_0.1m_per_scan");
    for held in [128usize, 64] {
        let mut map =
            FusedMap::new(GridSpec::from_parts(0.05, 200, [0.0, 0.0]).expect("grid")).expect("map");
        map.tiles_mut().set_max_tiles(held);
        let mut k = 0u64;
        g.bench_function(format!("tiles_in_memory_{held}"), |b| {
            b.iter(|| {
                k += 1;
                let pose = Isometry3::from_parts(
                    Translation3::new(0.1 * k as f64, 0.0, 0.5),
                    Default::default(),
                );
                let s = map
                    .fuse(&ScanUpdate::new(black_box(&pred), pose, k * 100_000_000))
                    .expect("fuse");
                drop(map.tiles_mut().take_spilled());
                s
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = walking
}
criterion_main!(benches);

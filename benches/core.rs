//! Benchmarks of the pure core on this machine (`cargo bench --bench core`).
//!
//! * features on the real Ouster OS1-128 frame (107k points): on a 20 m grid
//!   at 0.1 m (where the vehicle-mounted sensor sees the ground) and on the
//!   paper's 7 m grid at 5 cm, on one thread and split over two;
//! * the network's input (pillarisation) of the real frame on the model's
//!   7 m grid, the PointNet's max-pool of it into the grid, and the two in
//!   one (the service's pooled pass): as recorded (12 points on the grid) and scaled by 1/4 (67,842
//!   of its 107k points on the grid, `unrealnet bench`'s dense cloud);
//! * probabilistic and deterministic traversability over 140 x 140 x 7 cells;
//! * one Kalman update of the whole 140 x 140 x 7 fused map, and one scan
//!   of the service's default 200 x 200 fused map with visibility clearing
//!   (2.5-D ray casting) of the real Ouster frame's 107k returns;
//! * the ROS 2 messages of a fused map at the service's default 200 x 200
//!   cells (`[ros2]`, published up to `max_rate_hz` per robot): the
//!   OccupancyGrid and the 15-layer GridMap (transposes and CDR);
//! * decoding a robot's scan message (`RobotCloud` of the real frame, 1.3 MB
//!   of points): prost's own decoder and the service's
//!   (`unrealnet_proto::points`).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::hint::black_box;
use std::path::Path;
use unrealnet::core::feature_map::{FEATURE_COUNT, FeatureMap};
use unrealnet::core::features::{MappingParams, compute_features, compute_features_threaded};
use unrealnet::core::fusion::{FusedMap, Rays, ScanUpdate};
use unrealnet::core::grid::GridSpec;
use unrealnet::core::profile::RobotProfile;
use unrealnet::core::traversability::{Risk, deterministic, nav2_costs, probabilistic};

fn ouster_frame() -> unrealnet::PointCloud {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/real/ouster_os1_128_seq/frame0.bin");
    unrealnet::io::read_cloud(&path, None).expect("the real Ouster frame in ../shared/data/real")
}

/// A dense probabilistic map with plausible values (deterministic LCG).
fn dense_map(grid: GridSpec) -> FeatureMap {
    let n = grid.cell_count();
    let mut state = 1u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mean = (0..FEATURE_COUNT * n).map(|_| next() * 0.5).collect();
    let stddev = (0..FEATURE_COUNT * n)
        .map(|_| 0.01 + next() * 0.1)
        .collect();
    FeatureMap::new(grid, mean, Some(stddev), vec![true; n]).expect("layer sizes")
}

fn features(c: &mut Criterion) {
    let cloud = ouster_frame();
    let params = MappingParams::default();
    let mut g = c.benchmark_group("features");
    for (name, extent, cell) in [
        ("ouster_107k_20m_0.10", 20.0, 0.1),
        ("ouster_107k_7m_0.05", 7.0, 0.05),
    ] {
        let grid = GridSpec::new(extent, cell).expect("grid");
        g.bench_function(format!("{name}/1_thread"), |b| {
            b.iter(|| {
                compute_features(black_box(&cloud), &Isometry3::identity(), &grid, &params)
                    .expect("features")
            })
        });
        g.bench_function(format!("{name}/2_threads"), |b| {
            b.iter(|| {
                compute_features_threaded(
                    black_box(&cloud),
                    &Isometry3::identity(),
                    &grid,
                    &params,
                    2,
                )
                .expect("features")
            })
        });
    }
    g.finish();
}

fn pillarize(c: &mut Criterion) {
    use unrealnet::core::pillar::{PILLAR_FEATURES, PillarSpec, PillarWork};
    use unrealnet::core::pointnet::{POINTNET_CHANNELS, PointNet};
    let cloud = ouster_frame();
    let weight: Vec<f32> = (0..PILLAR_FEATURES * POINTNET_CHANNELS)
        .map(|i| ((i * 37 % 17) as f32 - 8.0) / 8.0)
        .collect();
    let pointnet = PointNet::new(&[1.0; PILLAR_FEATURES], &weight, &[0.1; POINTNET_CHANNELS])
        .expect("weights");
    let spec = PillarSpec::default();
    let mut g = c.benchmark_group("pillarize");
    for (name, scale) in [("ouster_107k", 1.0f32), ("ouster_107k_at_0.25", 0.25)] {
        let points: Vec<[f32; 3]> = cloud.xyz().iter().map(|p| p.map(|v| v * scale)).collect();
        let mut work = PillarWork::default();
        let on_grid = spec.pillarize(&points, &mut work).cell_index.len();
        for threads in [1, 2] {
            g.bench_function(format!("{name}/{on_grid}_on_grid/{threads}_threads"), |b| {
                b.iter(|| {
                    let p = spec.pillarize_on(black_box(&points), &mut work, threads);
                    work.recycle(black_box(p));
                })
            });
        }
        // the PointNet and its max-pool into the grid from the per-point
        // features (the reference path; a grid reused scan after scan); the
        // weights' values do not change the cost
        let pillars = spec.pillarize(&points, &mut PillarWork::default());
        let cells = spec.grid.cell_count();
        let mut grid = vec![0.0; PointNet::grid_len(cells)];
        let mut dirty = Vec::new();
        for threads in [1, 2] {
            g.bench_function(
                format!("{name}/{on_grid}_on_grid/pool/{threads}_threads"),
                |b| {
                    b.iter(|| {
                        pointnet
                            .pool_reusing_on(
                                black_box(&pillars),
                                cells,
                                &mut grid,
                                &mut dirty,
                                threads,
                            )
                            .expect("pool")
                    })
                },
            );
        }
        // what the service runs: the points straight into the pooled grid
        // (the two above together, without the per-point features)
        let mut work = PillarWork::default();
        for threads in [1, 2] {
            g.bench_function(
                format!("{name}/{on_grid}_on_grid/pooled/{threads}_threads"),
                |b| {
                    b.iter(|| {
                        spec.pillarize_pooled_on(
                            black_box(&points),
                            &mut work,
                            &pointnet,
                            &mut grid,
                            &mut dirty,
                            threads,
                        )
                        .expect("pooled")
                    })
                },
            );
        }
    }
    g.finish();
}

fn scan_decode(c: &mut Criterion) {
    use prost::Message;
    use unrealnet_proto::pb;
    let msg = pb::RobotCloud {
        robot_id: "ouster".into(),
        cloud: Some(pb::PointCloud {
            xyz_m: ouster_frame().xyz().iter().flatten().copied().collect(),
            stamp_ns: 1,
            frame_id: "os_sensor".into(),
        }),
        sequence: 1,
        ..Default::default()
    };
    let bytes = msg.encode_to_vec();
    let mut g = c.benchmark_group("robot_cloud_decode_ouster_107k");
    g.bench_function("prost", |b| {
        b.iter(|| pb::RobotCloud::decode(black_box(bytes.as_slice())))
    });
    g.bench_function("points_in_one_pass", |b| {
        b.iter(|| unrealnet_proto::points::decode_robot_cloud(black_box(&bytes)))
    });
    g.finish();
}

fn traversability(c: &mut Criterion) {
    let grid = GridSpec::default();
    let map = dense_map(grid);
    let mut all = std::collections::BTreeMap::new();
    for f in unrealnet::core::feature_map::Feature::ALL {
        all.insert(f.name().to_string(), 0.3);
    }
    let seven = RobotProfile::new("all7", &all, &Default::default(), None).expect("profile");
    let spot = RobotProfile::preset("spot").expect("spot");
    let mut g = c.benchmark_group("traversability_140x140");
    g.bench_function("probabilistic_7_features", |b| {
        b.iter(|| probabilistic(black_box(&map), &seven))
    });
    g.bench_function("probabilistic_spot_5_features", |b| {
        b.iter(|| probabilistic(black_box(&map), &spot))
    });
    g.bench_function("deterministic_7_features", |b| {
        b.iter(|| deterministic(black_box(&map), &seven))
    });
    let p = probabilistic(&map, &spot).expect("p");
    g.bench_function("nav2_costs_inscribed", |b| {
        let risk = Risk::new(0.2).expect("risk");
        b.iter(|| nav2_costs(&grid, black_box(&p), risk, spot.inscribed_radius_m()))
    });
    g.finish();
}

fn fusion(c: &mut Criterion) {
    let grid = GridSpec::default();
    let pred = dense_map(grid);
    let mut fused = FusedMap::new(grid).expect("map");
    let mut k = 0u32;
    c.bench_function("fusion_140x140x7_kalman_update", |b| {
        b.iter(|| {
            // a new pose each update: the window scrolls, the lookup rotates
            k += 1;
            let yaw = f64::from(k % 100) * 0.01;
            let pose = Isometry3::from_parts(
                Translation3::new(f64::from(k % 7) * 0.05, 0.0, 0.5),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
            fused
                .fuse(&ScanUpdate::new(
                    black_box(&pred),
                    pose,
                    u64::from(k) * 100_000_000,
                ))
                .expect("fuse")
        })
    });
    // The service's default fused map (200 x 200 cells of 5 cm) and a scan
    // of the real Ouster frame: the network's 140 x 140 prediction plus
    // visibility clearing along its 107k returns (the sensor 1.7 m above the
    // street, as on the car; the dense map's elevations lie above the street,
    // so rays clear cells every update, the expensive case).
    let cloud = ouster_frame();
    let mut big =
        FusedMap::new(GridSpec::from_parts(0.05, 200, [0.0, 0.0]).expect("grid")).expect("map");
    let mut k = 0u64;
    let mut cleared = 0usize;
    let mut traced = 0usize;
    c.bench_function("fusion_200x200x7_raycast_ouster_107k", |b| {
        b.iter(|| {
            k += 1;
            let yaw = (k % 100) as f64 * 0.01;
            let pose = Isometry3::from_parts(
                Translation3::new((k % 7) as f64 * 0.05, 0.0, 1.7),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            );
            let stats = big
                .fuse(&ScanUpdate {
                    rays: Some(Rays {
                        world_from_sensor: pose,
                        points_sensor_m: black_box(cloud.xyz()),
                    }),
                    sensor_xy_m: Some([pose.translation.x, pose.translation.y]),
                    ..ScanUpdate::new(black_box(&pred), pose, k * 100_000_000)
                })
                .expect("fuse");
            cleared = stats.cells_cleared;
            traced = stats.rays_traced;
        })
    });
    println!("  (last update: {traced} rays traced, {cleared} cells cleared)");
}

fn ros2_messages(c: &mut Criterion) {
    use unrealnet::ros::encode::{self, GridMapMsg, OccupancyGridMsg};
    let grid = GridSpec::from_parts(0.05, 200, [0.0, 0.0]).expect("grid");
    let map = dense_map(grid);
    let n = grid.cell_count();
    let occupancy: Vec<i8> = (0..n).map(|i| (i % 101) as i8).collect();
    let side = grid.cells_per_side() as u32;
    let mut g = c.benchmark_group("ros2_200x200");
    g.bench_function("occupancy_grid", |b| {
        b.iter(|| {
            encode::encode_occupancy_grid(&OccupancyGridMsg {
                stamp_ns: 1,
                frame_id: "map",
                resolution_m: 0.05,
                width: side,
                height: side,
                origin: Isometry3::identity(),
                data: black_box(&occupancy),
            })
            .expect("encode")
        })
    });
    g.bench_function("grid_map_15_layers", |b| {
        b.iter(|| {
            let columns: Vec<Vec<f32>> = (0..15)
                .map(|k| {
                    encode::column_major(&map.mean()[(k % 7) * n..(k % 7 + 1) * n], side, side)
                })
                .collect();
            let layers: Vec<(&str, &[f32])> =
                columns.iter().map(|c| ("layer", c.as_slice())).collect();
            encode::encode_grid_map(&GridMapMsg {
                stamp_ns: 1,
                frame_id: "map",
                resolution_m: 0.05,
                length_x_m: 10.0,
                length_y_m: 10.0,
                pose: Isometry3::identity(),
                layers: black_box(&layers),
                rows: side,
                cols: side,
                basic_layers: &["elevation"],
                outer_start_index: 0,
                inner_start_index: 0,
            })
            .expect("encode")
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_secs(1));
    targets = features, pillarize, scan_decode, traversability, fusion, ros2_messages
}
criterion_main!(benches);

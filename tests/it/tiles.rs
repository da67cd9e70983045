//! Maps beyond the window (issue 29): a robot walks 30 m past a 0.6 m box
//! (the project's simulated OS1-128 on a long floor, fused by the real
//! service with the real model); the box scrolls out of its 10 m window
//! into world tiles, and a region query over gRPC still finds it and the
//! floor around it, with the tiles held in memory, spilled past
//! `fusion.tiles_in_memory` to `state.dir`, and after a restart.

use super::changing_world::{Block, fuse, scan, sensor_at};
use super::service::{client, metric, test_config};
use std::sync::Arc;
use unrealnet::api::pb;
use unrealnet::core::cloud::PointCloud;
use unrealnet::core::feature_map::Feature;
use unrealnet::server::{self, Running};
use unrealnet::service::Service;
use unrealnet::sim::lidar::SpatialIndex;

/// The box: 0.6 x 0.6 x 0.8 m, near face at x = 1.5 m.
const BOX: Block = Block {
    centre_xy_m: [1.8, 0.0],
    half_xy_m: [0.3, 0.3],
    height_m: 0.8,
};

/// A 44 m x 10 m floor (x from -6 to 38) with the box on it.
fn long_scene() -> SpatialIndex {
    let s = 0.04;
    let mut xyz: Vec<[f32; 3]> = Vec::new();
    for i in 0..=(44.0 / s) as i64 {
        for j in 0..=(10.0 / s) as i64 {
            let (x, y) = (-6.0 + i as f64 * s, -5.0 + j as f64 * s);
            if !BOX.contains(x, y) {
                xyz.push([x as f32, y as f32, 0.0]);
            }
        }
    }
    let [cx, cy] = BOX.centre_xy_m;
    let [hx, hy] = BOX.half_xy_m;
    let n = 30;
    for i in 0..=n {
        for j in 0..=n {
            let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
            let (x, y) = (cx - hx + 2.0 * hx * u, cy - hy + 2.0 * hy * v);
            xyz.push([x as f32, y as f32, BOX.height_m as f32]);
            let z = BOX.height_m * v;
            for (fx, fy) in [(cx - hx, y), (cx + hx, y), (x, cy - hy), (x, cy + hy)] {
                xyz.push([fx as f32, fy as f32, z as f32]);
            }
        }
    }
    SpatialIndex::new(&PointCloud::from_xyz(xyz), 1.0).unwrap()
}

/// A server whose robot `r` walked from x = -2 m to x = 32 m in 0.5 m
/// steps along y = 0, with `state_dir` and `tiles_in_memory` as given, and
/// the elevation its window had over each cell of the box's area the last
/// time that cell was inside the window.
async fn walked(
    state_dir: Option<&std::path::Path>,
    tiles_in_memory: usize,
) -> (Running, Vec<(f64, f64, f32)>) {
    let r = server_with(state_dir, |c| c.fusion.tiles_in_memory = tiles_in_memory).await;
    let (seen, _) = walk(&r, "r", &long_scene()).await;
    (r, seen)
}

/// A server of the test config with `state_dir`, changed by `set`.
async fn server_with(
    state_dir: Option<&std::path::Path>,
    set: impl FnOnce(&mut unrealnet::config::Config),
) -> Running {
    let mut c: unrealnet::config::Config = (*test_config(None)).clone();
    c.state.dir = state_dir.map(|d| d.to_path_buf());
    set(&mut c);
    server::start(c.into_valid().unwrap()).await.unwrap()
}

/// Robot `robot` of `r` walks from x = -2 m to x = 32 m in 0.5 m steps
/// along y = 0; returns the elevation its window had over each cell of the
/// box's area the last time that cell was inside the window, and the most
/// tiles all robots held in memory after a step.
async fn walk(r: &Running, robot: &str, index: &SpatialIndex) -> (Vec<(f64, f64, f32)>, f64) {
    let mut most_held: f64 = 0.0;
    // per world cell of the box's area: its value the last time it was in
    // the window
    let mut last = std::collections::BTreeMap::new();
    for k in 0..=68u64 {
        let x = -2.0 + 0.5 * k as f64;
        let pose = sensor_at(x, 0.0);
        fuse(&r.service, robot, scan(index, &pose), k, pose).await;
        most_held = most_held.max(metric(&r.service, "unrealnet_tiles_in_memory", ""));
        let m = r.service.fused_map(robot).unwrap().map;
        let g = m.grid();
        let n = g.cells_per_side();
        for row in 0..n {
            for col in 0..n {
                let [cx, cy] = g.cell_centre(row, col);
                if (0.5..=3.5).contains(&cx) && (-1.5..=1.5).contains(&cy) {
                    let key = ((cx * 40.0).round() as i64, (cy * 40.0).round() as i64);
                    last.insert(
                        key,
                        (cx, cy, m.layer(Feature::Elevation)[g.index(row, col)]),
                    );
                }
            }
        }
    }
    (last.into_values().collect(), most_held)
}

/// GetRegion over the box's area (x 0.5..3.5, y -1.5..1.5) at `cell_m`.
async fn box_region(r: &Running, cell_m: f64) -> pb::RegionResponse {
    box_region_of(r, "r", cell_m).await
}

/// GetRegion of `robot` over the box's area at `cell_m`.
async fn box_region_of(r: &Running, robot: &str, cell_m: f64) -> pb::RegionResponse {
    let mut c = client(r).await;
    c.get_region(pb::GetRegionRequest {
        robot_id: robot.into(),
        r#box: Some(pb::RegionBox {
            x_min_m: 0.5,
            y_min_m: -1.5,
            x_max_m: 3.5,
            y_max_m: 1.5,
            cell_m,
        }),
    })
    .await
    .unwrap()
    .into_inner()
}

/// Elevation means (m) of the region's cells inside the box's footprint
/// (shrunk by 0.1 m) and on the floor at least 0.5 m from it.
fn box_and_floor(g: &pb::RegionResponse) -> (Vec<f32>, Vec<f32>) {
    let m = g.map.as_ref().unwrap();
    let grid = m.grid.as_ref().unwrap();
    let (n, cs) = (grid.cells_per_side as usize, grid.cell_size_m);
    let half = 0.5 * n as f64 * cs;
    let elevation = &m.layers[Feature::Elevation.index()].mean;
    let (mut on, mut off) = (Vec::new(), Vec::new());
    for r in 0..n {
        for c in 0..n {
            let x = grid.centre_x_m + half - (r as f64 + 0.5) * cs;
            let y = grid.centre_y_m + half - (c as f64 + 0.5) * cs;
            let (dx, dy) = (
                (x - BOX.centre_xy_m[0]).abs(),
                (y - BOX.centre_xy_m[1]).abs(),
            );
            let v = elevation[r * n + c];
            if dx < 0.2 && dy < 0.2 {
                on.push(v);
            } else if dx > 0.8 || dy > 0.8 {
                off.push(v);
            }
        }
    }
    (on, off)
}

/// The region's elevation at world point `(x, y)`.
fn elevation_at(g: &pb::RegionResponse, x: f64, y: f64) -> f32 {
    let m = g.map.as_ref().unwrap();
    let grid = m.grid.as_ref().unwrap();
    let (n, cs) = (grid.cells_per_side as usize, grid.cell_size_m);
    let half = 0.5 * n as f64 * cs;
    let r = ((grid.centre_x_m + half - x) / cs).floor() as usize;
    let c = ((grid.centre_y_m + half - y) / cs).floor() as usize;
    m.layers[Feature::Elevation.index()].mean[r * n + c]
}

/// The box and the floor around it are in the region as the window had
/// them when the robot passed (within 0.1 m, cell by cell), and the box
/// stands out of the floor.
fn assert_box_found(g: &pb::RegionResponse, seen: &[(f64, f64, f32)], what: &str) {
    let mut compared = 0;
    for &(x, y, was) in seen.iter().filter(|s| s.2.is_finite()) {
        let now = elevation_at(g, x, y);
        assert!(
            (now - was).abs() <= 0.1,
            "{what}: elevation at ({x:.3}, {y:.3}) {now} (the window had {was})"
        );
        compared += 1;
    }
    assert!(
        compared * 10 >= seen.len() * 9,
        "{what}: {compared} of {} cells",
        seen.len()
    );
    let (on, off) = box_and_floor(g);
    let mean = |v: &[f32]| {
        let k: Vec<f32> = v.iter().copied().filter(|x| x.is_finite()).collect();
        k.iter().sum::<f32>() / k.len() as f32
    };
    let (on, off) = (mean(&on), mean(&off));
    assert!(
        on > 0.4 && off.abs() < 0.1,
        "{what}: box {on} m, floor {off} m"
    );
}

fn window_centre_x(svc: &Arc<Service>) -> f64 {
    svc.fused_map("r").unwrap().map.grid().centre_xy_m()[0]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn thirty_metres_past_a_box_a_region_query_still_finds_it() {
    let (r, seen) = walked(None, 128).await;
    // the box is 30 m behind: out of the 10 m window
    assert!(window_centre_x(&r.service) - 1.8 > 25.0);
    let fine = box_region(&r, 0.0).await;
    assert_eq!(
        fine.map
            .as_ref()
            .unwrap()
            .grid
            .as_ref()
            .unwrap()
            .cell_size_m,
        0.05
    );
    assert_box_found(&fine, &seen, "at 5 cm");
    let coarse = box_region(&r, 0.1).await;
    let (nf, nc) = (
        fine.map
            .as_ref()
            .unwrap()
            .grid
            .as_ref()
            .unwrap()
            .cells_per_side,
        coarse
            .map
            .as_ref()
            .unwrap()
            .grid
            .as_ref()
            .unwrap()
            .cells_per_side,
    );
    // blocks of 2 x 2 cells (one more where the box ends inside a block)
    assert!(
        nc * 2 >= nf && nc * 2 <= nf + 2,
        "{nc} blocks for {nf} cells"
    );
    let (on, off) = box_and_floor(&coarse);
    let mean = |v: &[f32]| v.iter().filter(|x| x.is_finite()).sum::<f32>() / v.len().max(1) as f32;
    assert!(
        mean(&on) > 0.4 && mean(&off).abs() < 0.1,
        "at 10 cm: box {}, floor {}",
        mean(&on),
        mean(&off)
    );
    // bad boxes and cell sizes are refused, naming the field
    let mut c = client(&r).await;
    let bad = |x_max_m: f64, cell_m: f64| pb::GetRegionRequest {
        robot_id: "r".into(),
        r#box: Some(pb::RegionBox {
            x_min_m: 0.5,
            y_min_m: -1.5,
            x_max_m,
            y_max_m: 1.5,
            cell_m,
        }),
    };
    let e = c.get_region(bad(0.0, 0.0)).await.unwrap_err();
    assert!(e.message().contains("region"), "{}", e.message());
    let e = c.get_region(bad(3.5, 0.07)).await.unwrap_err();
    assert!(e.message().contains("cell_m"), "{}", e.message());
    let e = c.get_region(bad(3000.5, 0.0)).await.unwrap_err();
    assert!(e.message().contains("limits.max_region"), "{}", e.message());
    r.shutdown().await;
}

/// At the least `fusion.tiles_in_memory` the walk spills tiles to
/// `state.dir`; the region query reads them from there; after a restart on
/// the same `state.dir` the box is still found.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spilled_tiles_and_a_restart_keep_the_box() {
    let dir = tempfile::tempdir().unwrap();
    let (r, seen) = walked(Some(dir.path()), 64).await;
    assert!(
        metric(&r.service, "unrealnet_tiles_spilled_total", "") > 0.0,
        "nothing spilled"
    );
    assert_eq!(metric(&r.service, "unrealnet_tiles_dropped_total", ""), 0.0);
    assert_box_found(&box_region(&r, 0.0).await, &seen, "spilled");
    r.service.checkpoint_all().unwrap();
    r.shutdown().await;
    // a new process on the same state dir
    let again = server_with(Some(dir.path()), |c| c.fusion.tiles_in_memory = 64).await;
    assert_box_found(&box_region(&again, 0.0).await, &seen, "after the restart");
    again.shutdown().await;
}

/// Tile files of `robot` in `state_dir`.
fn tile_files(state_dir: &std::path::Path, robot: &str) -> usize {
    std::fs::read_dir(state_dir.join("tiles").join(robot)).map_or(0, |d| {
        d.flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".unrealnet-tile"))
            .count()
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_together_hold_at_most_tiles_in_memory_total() {
    let dir = tempfile::tempdir().unwrap();
    let r = server_with(Some(dir.path()), |c| {
        c.limits.max_robots = 2;
        c.fusion.tiles_in_memory = 128;
        c.fusion.tiles_in_memory_total = 128;
    })
    .await;
    let index = long_scene();
    let (seen, _) = walk(&r, "a", &index).await;
    let held_a = metric(&r.service, "unrealnet_tiles_in_memory", "");
    // alone, `a` may hold its whole 128: more than a share of two robots
    assert!(
        held_a > 64.0,
        "`a` holds only {held_a} tiles: the test needs more than 64"
    );
    let files_a = tile_files(dir.path(), "a");
    // a second robot walks: each robot's share is now 128 / 2, and `b`'s
    // tiles push `a` down to it
    let (_, most_held) = walk(&r, "b", &index).await;
    assert!(
        most_held <= 128.0,
        "the robots held {most_held} tiles after a scan, over the total of 128"
    );
    assert!(
        tile_files(dir.path(), "a") >= files_a + (held_a as usize - 64),
        "`a` did not spill down to its share of 64 tiles ({} files, {files_a} before)",
        tile_files(dir.path(), "a")
    );
    assert_eq!(metric(&r.service, "unrealnet_tiles_dropped_total", ""), 0.0);
    // what `a` spilled is still its map
    assert_box_found(
        &box_region_of(&r, "a", 0.0).await,
        &seen,
        "after `a` spilled to its share",
    );
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn past_tile_files_per_robot_the_farthest_area_is_forgotten_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let r = server_with(Some(dir.path()), |c| {
        c.fusion.tiles_in_memory = 64;
        c.fusion.tile_files_per_robot = 16;
    })
    .await;
    let _ = walk(&r, "r", &long_scene()).await;
    assert!(
        metric(&r.service, "unrealnet_tiles_spilled_total", "") > 16.0,
        "too few tiles spilled to reach the bound"
    );
    assert_eq!(tile_files(dir.path(), "r"), 16);
    let forgotten = metric(&r.service, "unrealnet_tiles_forgotten_total", "");
    let spilled = metric(&r.service, "unrealnet_tiles_spilled_total", "");
    assert_eq!(
        forgotten,
        spilled - 16.0,
        "every spilled file past the bound is counted"
    );
    // the box, 30 m behind the robot, was the farthest: it is gone from
    // the region (unknown), not made up
    let g = box_region(&r, 0.0).await;
    let elevation = &g.map.as_ref().unwrap().layers[Feature::Elevation.index()].mean;
    let known = elevation.iter().filter(|v| v.is_finite()).count();
    assert_eq!(
        known, 0,
        "{known} cells of the forgotten area still have a value"
    );
    r.shutdown().await;
}

//! Ground truth of dense scans with ceilings: the height cap taken from the
//! local floor (`MappingParams::cap_above_terrain_m`, issue 14 item 5).
//!
//! Each test builds a cloud, runs `Prepared::new` with the dataset's default
//! parameters and checks the terrain layer against what the cloud holds.
//! "Own terrain" below is the rule before issue 14: a cell's 1st percentile
//! of all its heights, with no cap at all.

use crate::common::{lattice, median, real_data};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::feature_map::{Feature, FeatureMap};
use unrealnet_core::features::{FLOOR_RADIUS_M, compute_features};
use unrealnet_core::grid::GridSpec;
use unrealnet_sim::dataset::{DatasetParams, Prepared, Split, crop_label};
use unrealnet_sim::env::{ProceduralParams, procedural};
use unrealnet_sim::lidar::{self, LidarModel};

/// Points on a vertical wall from `a` to `b` (x, y), heights `z0..=z1`.
pub(crate) fn wall(out: &mut Vec<[f32; 3]>, a: [f64; 2], b: [f64; 2], z: [f64; 2], s: f64) {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let (nu, nz) = (
        (len / s).round() as usize,
        ((z[1] - z[0]) / s).round() as usize,
    );
    for i in 0..=nu {
        let t = i as f64 / nu.max(1) as f64;
        let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
        for k in 0..=nz {
            out.push([x as f32, y as f32, (z[0] + k as f64 * s) as f32]);
        }
    }
}

/// Points on a horizontal rectangle `x` x `y` at height `z`.
pub(crate) fn panel(out: &mut Vec<[f32; 3]>, x: [f64; 2], y: [f64; 2], z: f64, s: f64) {
    let (nx, ny) = (
        ((x[1] - x[0]) / s).round() as usize,
        ((y[1] - y[0]) / s).round() as usize,
    );
    for i in 0..=nx {
        for j in 0..=ny {
            let (px, py) = (x[0] + i as f64 * s, y[0] + j as f64 * s);
            out.push([px as f32, py as f32, z as f32]);
        }
    }
}

/// A box `x` x `y` x `[0, h]`: its top and its four sides.
pub(crate) fn solid_box(out: &mut Vec<[f32; 3]>, x: [f64; 2], y: [f64; 2], h: f64, s: f64) {
    panel(out, x, y, h, s);
    for (a, b) in [
        ([x[0], y[0]], [x[1], y[0]]),
        ([x[1], y[0]], [x[1], y[1]]),
        ([x[1], y[1]], [x[0], y[1]]),
        ([x[0], y[1]], [x[0], y[0]]),
    ] {
        wall(out, a, b, [0.0, h], s);
    }
}

/// The four walls of the square `[-half, half]²`, up to `top`.
pub(crate) fn room_walls(out: &mut Vec<[f32; 3]>, half: f64, top: f64, s: f64) {
    let c = [[-half, -half], [half, -half], [half, half], [-half, half]];
    for k in 0..4 {
        wall(out, c[k], c[(k + 1) % 4], [0.0, top], s);
    }
}

fn prepare(cloud: &PointCloud) -> Prepared {
    Prepared::new(cloud, &DatasetParams::default()).unwrap()
}

/// Per cell of `grid`: the 1st percentile (nearest rank, as the baseline)
/// of all the cloud's heights in it, NaN where it has none.
fn own_terrain(cloud: &PointCloud, grid: &GridSpec) -> Vec<f32> {
    own_maps(cloud, grid).0
}

/// Own terrain and the elevation of the rule before issue 14: the 99th
/// percentile of the heights at most 1.6 m above the own terrain.
fn own_maps(cloud: &PointCloud, grid: &GridSpec) -> (Vec<f32>, Vec<f32>) {
    let mut per_cell: Vec<Vec<f32>> = vec![Vec::new(); grid.cell_count()];
    for p in cloud.xyz() {
        if let Some((r, c)) = grid.cell_of(f64::from(p[0]), f64::from(p[1])) {
            per_cell[grid.index(r, c)].push(p[2]);
        }
    }
    let rank = |q: f64, n: usize| (q * (n - 1) as f64 + 0.5) as usize;
    per_cell
        .into_iter()
        .map(|mut v| {
            if v.is_empty() {
                return (f32::NAN, f32::NAN);
            }
            v.sort_unstable_by(f32::total_cmp);
            let t = v[rank(0.01, v.len())];
            let kept = v.partition_point(|&z| z <= t + 1.6f32);
            (t, v[rank(0.99, kept)])
        })
        .unzip()
}

/// World x, y of every cell of `map`, with its index.
fn cells(map: &FeatureMap) -> impl Iterator<Item = (usize, [f64; 2])> + '_ {
    let g = map.grid();
    (0..g.cell_count()).map(move |i| {
        (
            i,
            g.cell_centre(i / g.cells_per_side(), i % g.cells_per_side()),
        )
    })
}

fn inside(p: [f64; 2], x: [f64; 2], y: [f64; 2], margin: f64) -> bool {
    p[0] > x[0] + margin && p[0] < x[1] - margin && p[1] > y[0] + margin && p[1] < y[1] - margin
}

#[test]
fn a_ceiling_over_a_hidden_floor_never_becomes_terrain() {
    // an 8 m room, ceiling at 2.6 m; the floor is missing (never scanned)
    // over a 3 m square, with a lamp hanging 0.4 m below the ceiling there
    // and another over the floor; a 1 m box stands on the floor
    const HALF: f64 = 4.0;
    let (hole_x, hole_y) = ([0.5, 3.5], [-1.5, 1.5]);
    let (box_x, box_y) = ([-2.5, -1.5], [-2.5, -1.5]);
    let floor = lattice(HALF, 0.02, |_, _| 0.0);
    let mut xyz: Vec<[f32; 3]> = floor
        .into_xyz()
        .into_iter()
        .filter(|p| {
            let xy = [f64::from(p[0]), f64::from(p[1])];
            !inside(xy, hole_x, hole_y, 0.0) && !inside(xy, box_x, box_y, 0.0)
        })
        .collect();
    room_walls(&mut xyz, HALF, 2.6, 0.02);
    panel(&mut xyz, [-HALF, HALF], [-HALF, HALF], 2.6, 0.03);
    panel(&mut xyz, [1.7, 2.3], [0.2, 0.8], 2.2, 0.02);
    panel(&mut xyz, [-2.3, -1.7], [1.7, 2.3], 2.2, 0.02);
    solid_box(&mut xyz, box_x, box_y, 1.0, 0.02);
    let cloud = PointCloud::from_xyz(xyz);
    let env = prepare(&cloud);
    let (terrain, elevation) = (
        env.truth.layer(Feature::Terrain),
        env.truth.layer(Feature::Elevation),
    );

    // the rule before: the hole's cells took the ceiling (or the lamp) as terrain
    let own = own_terrain(&cloud, &env.truth.grid());
    let ceiling_cells = own.iter().filter(|&&t| t > 2.0).count();
    assert!(
        ceiling_cells > 3000,
        "{ceiling_cells} cells with the ceiling as own terrain"
    );

    let (mut hole, mut floor_cells) = (0, 0);
    for (i, xy) in cells(&env.truth) {
        if !env.truth.observed()[i] {
            continue;
        }
        if inside(xy, box_x, box_y, -0.05) {
            assert!(
                terrain[i] <= 1.05,
                "box cell {xy:?}: terrain {}",
                terrain[i]
            );
        } else {
            assert!(
                terrain[i] <= 0.5,
                "cell {xy:?}: terrain {} (ceiling as terrain)",
                terrain[i]
            );
        }
    }
    for (i, xy) in cells(&env.truth) {
        if inside(xy, hole_x, hole_y, 0.1) {
            hole += 1;
            assert!(
                !env.truth.observed()[i],
                "hole cell {xy:?} observed, terrain {}",
                terrain[i]
            );
        } else if inside(xy, [-HALF, HALF], [-HALF, HALF], 0.2)
            && !inside(xy, hole_x, hole_y, -0.1)
            && !inside(xy, box_x, box_y, -0.1)
        {
            floor_cells += 1;
            assert!(env.truth.observed()[i], "floor cell {xy:?} unobserved");
            assert!(
                terrain[i].abs() < 1e-6,
                "floor cell {xy:?}: terrain {}",
                terrain[i]
            );
            // neither the ceiling nor the lamp is within the cap
            assert!(
                elevation[i].abs() < 1e-6,
                "floor cell {xy:?}: elevation {}",
                elevation[i]
            );
        } else if inside(xy, box_x, box_y, 0.1) {
            assert!(
                (terrain[i] - 1.0).abs() < 1e-6,
                "box top {xy:?}: terrain {}",
                terrain[i]
            );
            assert!(
                (elevation[i] - 1.0).abs() < 1e-6,
                "box top {xy:?}: elevation {}",
                elevation[i]
            );
        }
    }
    assert!(
        hole > 3000 && floor_cells > 10_000,
        "{hole} hole cells, {floor_cells} floor cells"
    );

    let params = DatasetParams::default();
    let poses = env.pose_cells(Split::All, &params);
    assert!(poses.len() > 5000, "{} pose cells", poses.len());
    let g = env.truth.grid();
    for &i in &poses {
        let xy = g.cell_centre(i / g.cells_per_side(), i % g.cells_per_side());
        assert!(
            terrain[i] <= 0.3,
            "pose cell {xy:?} at terrain {}",
            terrain[i]
        );
        assert!(
            !inside(xy, hole_x, hole_y, 0.05),
            "pose cell {xy:?} in the hole"
        );
    }
}

/// Height of a flight of `steps` risers of `riser` m, treads `tread` m deep
/// from x = `x0` along +x, between a floor at 0 and a landing at the top.
fn flight(x: f64, x0: f64, steps: u32, riser: f64, tread: f64) -> f64 {
    if x < x0 {
        0.0
    } else {
        (((x - x0) / tread).floor() + 1.0).min(f64::from(steps)) * riser
    }
}

#[test]
fn stairs_rising_two_metres_keep_every_tread() {
    // 10 risers of 0.2 m on treads of 0.28 m (a slope of 0.71, a 1.8 m rise
    // within FLOOR_RADIUS_M), with and without a ceiling 2.2 m above the
    // landing, i.e. 4.2 m above the floor
    const HALF: f64 = 4.0;
    let (x0, steps, riser, tread) = (-1.4, 10u32, 0.2, 0.28);
    assert!(
        FLOOR_RADIUS_M * riser / tread > 1.6,
        "the flight must rise more than the cap within the radius"
    );
    for ceiling in [None, Some(4.2)] {
        let mut xyz = lattice(HALF, 0.02, |x, _| flight(x, x0, steps, riser, tread)).into_xyz();
        // the risers and a side wall along the flight
        for k in 0..steps {
            let x = x0 + f64::from(k) * tread;
            wall(
                &mut xyz,
                [x, -HALF],
                [x, HALF],
                [f64::from(k) * riser, f64::from(k + 1) * riser],
                0.02,
            );
        }
        wall(&mut xyz, [-HALF, -1.0], [HALF, -1.0], [0.0, 1.0], 0.02);
        if let Some(z) = ceiling {
            panel(&mut xyz, [-HALF, HALF], [-HALF, HALF], z, 0.05);
        }
        let cloud = PointCloud::from_xyz(xyz);
        let env = prepare(&cloud);
        let terrain = env.truth.layer(Feature::Terrain);
        let own = own_terrain(&cloud, &env.truth.grid());
        for (i, xy) in cells(&env.truth) {
            assert_eq!(
                env.truth.observed()[i],
                own[i].is_finite(),
                "{ceiling:?}: cell {xy:?}"
            );
            if own[i].is_finite() {
                assert_eq!(terrain[i], own[i], "{ceiling:?}: cell {xy:?}");
            }
        }
        // each tread, the landing included, at its height mid-tread
        let g = env.truth.grid();
        for k in 0..steps {
            let x = x0 + (f64::from(k) + 0.5) * tread;
            let (r, c) = g.cell_of(x, 0.5).unwrap();
            let want = f64::from(k + 1) * riser;
            let got = f64::from(terrain[g.index(r, c)]);
            assert!(
                (got - want).abs() < 1e-5,
                "{ceiling:?}: tread {k} at {got}, want {want}"
            );
        }
        let (r, c) = g.cell_of(3.0, 0.5).unwrap();
        assert!(
            (terrain[g.index(r, c)] - 2.0).abs() < 1e-5,
            "{ceiling:?}: landing"
        );
    }
}

#[test]
fn the_ground_around_a_deep_pit_keeps_its_terrain_and_loads_keep_their_tops() {
    // an open pit 2.5 m deep (no overhang anywhere: nothing changes), and a
    // pit 1.5 m deep under a ceiling at 3 m with a 1.4 m load 0.3 m from its
    // edge: the load's top is not overhead
    const HALF: f64 = 5.0;
    let pit = [-1.5, 1.5];
    for (depth, ceiling) in [(2.5, None), (1.5, Some(3.0))] {
        let (load_x, load_y) = ([1.8, 2.8], [-0.5, 0.5]);
        let mut xyz: Vec<[f32; 3]> = lattice(HALF, 0.02, |x, y| {
            if inside([x, y], pit, pit, 0.0) {
                -depth
            } else {
                0.0
            }
        })
        .into_xyz()
        .into_iter()
        .filter(|p| !inside([f64::from(p[0]), f64::from(p[1])], load_x, load_y, 0.0))
        .collect();
        let c = [
            [pit[0], pit[0]],
            [pit[1], pit[0]],
            [pit[1], pit[1]],
            [pit[0], pit[1]],
        ];
        for k in 0..4 {
            wall(&mut xyz, c[k], c[(k + 1) % 4], [-depth, 0.0], 0.02);
        }
        solid_box(&mut xyz, load_x, load_y, 1.4, 0.02);
        if let Some(z) = ceiling {
            panel(&mut xyz, [-HALF, HALF], [-HALF, HALF], z, 0.05);
        }
        let cloud = PointCloud::from_xyz(xyz);
        let env = prepare(&cloud);
        let terrain = env.truth.layer(Feature::Terrain);
        let own = own_terrain(&cloud, &env.truth.grid());
        for (i, xy) in cells(&env.truth) {
            assert_eq!(
                env.truth.observed()[i],
                own[i].is_finite(),
                "depth {depth}: cell {xy:?}"
            );
            if own[i].is_finite() {
                assert_eq!(terrain[i], own[i], "depth {depth}: cell {xy:?}");
            }
            if inside(xy, load_x, load_y, 0.1) {
                assert!(
                    (terrain[i] - 1.4).abs() < 1e-6,
                    "depth {depth}: load top {xy:?}"
                );
            }
        }
    }
}

/// Cells of `map` whose terrain differs from the own terrain `own` (same
/// grid): `(changed, of them dropped with an own terrain of 2 m or more, of
/// them dropped below 2 m, cells observed by either)`. Every change must be
/// a cell dropped (made unobserved) with an own terrain more than the cap
/// above the floor at z = 0 (less the floor noise); terrain values are
/// otherwise unchanged.
fn terrain_changes(map: &FeatureMap, own: &[f32]) -> (usize, usize, usize, usize) {
    let t = map.layer(Feature::Terrain);
    let (mut changed, mut high, mut low, mut total) = (0, 0, 0, 0);
    for i in 0..own.len() {
        if !(map.observed()[i] || own[i].is_finite()) {
            continue;
        }
        total += 1;
        if map.observed()[i] && t[i] == own[i] {
            continue;
        }
        changed += 1;
        assert!(
            !map.observed()[i] && own[i] > 1.55,
            "cell {i}: own terrain {}, now {}",
            own[i],
            t[i]
        );
        if own[i] >= 2.0 {
            high += 1;
        } else {
            low += 1;
        }
    }
    (changed, high, low, total)
}

/// The six procedural kinds (seeds `base..base + 6`) at 12 m and 2 cm:
/// name and [`terrain_changes`].
fn procedural_terrain_changes(base: u64) -> Vec<(String, [usize; 4])> {
    let params = ProceduralParams {
        spacing_m: 0.02,
        size_m: 12.0,
        ..ProceduralParams::default()
    };
    (base..base + 6)
        .map(|seed| {
            let env = procedural(seed, &params).unwrap();
            let prepared = prepare(&env.cloud);
            let (own, own_elevation) = own_maps(&env.cloud, &prepared.truth.grid());
            let (changed, high, low, total) = terrain_changes(&prepared.truth, &own);
            let elevation = prepared.truth.layer(Feature::Elevation);
            let both =
                (0..own.len()).filter(|&i| prepared.truth.observed()[i] && own[i].is_finite());
            let (mut kept, mut lower) = (0, 0);
            for i in both {
                kept += 1;
                if elevation[i] != own_elevation[i] {
                    assert!(elevation[i] < own_elevation[i], "cell {i}: elevation rose");
                    lower += 1;
                }
            }
            let name = env.name;
            println!(
                "{name}: terrain changed in {changed} of {total} cells ({:.3} %): {high} ceiling \
                 cells (own terrain >= 2 m) and {low} tops 1.6-2 m up, now unobserved; \
                 elevation lower in {lower} of {kept} ({:.3} %)",
                100.0 * changed as f64 / total as f64,
                100.0 * lower as f64 / kept as f64
            );
            (name, [changed, high, low, total])
        })
        .collect()
}

#[test]
fn procedural_terrain_changes_only_where_a_ceiling_was_terrain() {
    for (name, [_, _, low, total]) in procedural_terrain_changes(0) {
        assert!(
            (low as f64) < 0.002 * total as f64,
            "{name}: {low} of {total} cells 1.6-2 m up dropped"
        );
    }
}

/// More layouts (seeds 6..29) for the report; slow in the debug profile.
#[test]
#[ignore = "report: cargo test --test tests ground_truth -- --ignored --nocapture"]
fn procedural_terrain_changes_report() {
    let mut sum = [0usize; 4];
    for base in [6, 12, 18, 24] {
        for (_, v) in procedural_terrain_changes(base) {
            for k in 0..4 {
                sum[k] += v[k];
            }
        }
    }
    println!(
        "all: {} of {} ({:.3} %), {} ceiling cells, {} tops 1.6-2 m up",
        sum[0],
        sum[3],
        100.0 * sum[0] as f64 / sum[3] as f64,
        sum[1],
        sum[2]
    );
}

/// The shared real room scan (scanner frame, z up, floor near z = -1.28 m).
fn real_room() -> PointCloud {
    let path = real_data("pcl_room_scan1.bin");
    let mut cloud = unrealnet_core::io::read_cloud(&path, None).unwrap();
    cloud.remove_nonfinite();
    cloud
}

/// What `datagen --env-max-z-m 0.3` keeps.
fn cropped(cloud: &PointCloud, max_z: f32) -> PointCloud {
    let mut c = cloud.clone();
    c.retain(|p| p[2] <= max_z);
    c
}

/// Agreement of two maps on one grid: IoU of the observed cells, median and
/// 99th percentile of |terrain difference| over the common ones.
fn agreement(a: &FeatureMap, b: &FeatureMap) -> (f64, f32, f32) {
    let (ta, tb) = (a.layer(Feature::Terrain), b.layer(Feature::Terrain));
    let (mut both, mut either) = (0usize, 0usize);
    let mut diff = Vec::new();
    for i in 0..ta.len() {
        if a.observed()[i] || b.observed()[i] {
            either += 1;
        }
        if a.observed()[i] && b.observed()[i] {
            both += 1;
            diff.push((ta[i] - tb[i]).abs());
        }
    }
    diff.sort_unstable_by(f32::total_cmp);
    let p99 = diff[((diff.len() - 1) as f64 * 0.99) as usize];
    (both as f64 / either as f64, median(diff), p99)
}

#[test]
fn the_real_room_without_a_crop_agrees_with_the_cropped_one() {
    let cloud = real_room();
    let params = DatasetParams::default();
    let env = prepare(&cloud);
    let grid = env.truth.grid();
    // the cropped room on the same grid (Prepared would size its own grid
    // from the cropped bounds)
    let crop = cropped(&cloud, 0.3);
    let (crop_truth, _) =
        compute_features(&crop, &Isometry3::identity(), &grid, &params.mapping).unwrap();
    let (iou, med, p99) = agreement(&env.truth, &crop_truth);
    let own = own_terrain(&cloud, &grid);
    let before = own.iter().filter(|t| t.is_finite()).count();
    let high_before = own.iter().filter(|&&t| t > 0.3).count();
    let terrain = env.truth.layer(Feature::Terrain);
    let observed = env.truth.observed().iter().filter(|&&o| o).count();
    let high = (0..terrain.len())
        .filter(|&i| env.truth.observed()[i] && terrain[i] > 0.3)
        .count();
    let crop_observed = crop_truth.observed().iter().filter(|&&o| o).count();
    println!(
        "real room: observed {observed} cells (cropped {crop_observed}, own-terrain rule {before}); \
         terrain above z = 0.3: {high} (own-terrain rule {high_before}); \
         IoU {iou:.4}, |terrain diff| median {med:.5} m, p99 {p99:.4} m"
    );
    assert!(iou >= 0.95, "IoU of the observed cells {iou}");
    assert!(med < 0.01, "median |terrain difference| {med} m");

    let poses = env.pose_cells(Split::All, &params);
    assert!(!poses.is_empty());
    let worst = poses
        .iter()
        .map(|&i| terrain[i])
        .fold(f32::NEG_INFINITY, f32::max);
    println!(
        "real room: {} pose cells, highest terrain {worst} m",
        poses.len()
    );
    assert!(worst <= 0.3, "a pose cell at terrain {worst} m");
}

/// RMSE of the mapping baseline on a clean simulated scan against the label,
/// per feature, over `poses` (world frame, sensor 0.5 m above the terrain).
fn baseline_rmse(env: &Prepared, poses: &[Isometry3<f64>], params: &DatasetParams) -> [f64; 7] {
    let model = LidarModel::os1_64(1024).unwrap();
    let grid = params.grid;
    let n = grid.cell_count();
    let (mut sum, mut count) = ([0f64; 7], [0usize; 7]);
    for pose in poses {
        let crop_m = 0.5 * grid.extent_m() * std::f64::consts::SQRT_2 + 0.1;
        let scan = lidar::simulate(&model, &env.index, pose, crop_m, env.point_spacing_m);
        let points = scan.to_gravity_aligned(pose);
        let (baseline, _) =
            compute_features(&points, &Isometry3::identity(), &grid, &params.mapping).unwrap();
        let (label, mask) = crop_label(
            env,
            &grid,
            &unrealnet_core::frames::world_from_gravity_aligned(pose),
            Split::All,
        );
        for f in Feature::ALL {
            let k = f.index();
            for i in 0..n {
                if mask[i] == 1 {
                    let b = baseline.mean()[k * n + i];
                    let b = if b.is_finite() { b } else { 0.0 };
                    sum[k] += f64::from(b - label[k * n + i]).powi(2);
                    count[k] += 1;
                }
            }
        }
    }
    std::array::from_fn(|k| (sum[k] / count[k].max(1) as f64).sqrt())
}

#[test]
fn the_real_room_baseline_rmse_agrees_with_the_cropped_one() {
    // 24 poses on the uncropped room's pose cells, sensor 0.5 m up; the
    // same poses in the cropped room (its own grid, labels by world position)
    let cloud = real_room();
    let params = DatasetParams::default();
    let env = prepare(&cloud);
    let crop_env = prepare(&cropped(&cloud, 0.3));
    let cells = env.pose_cells(Split::All, &params);
    let g = env.truth.grid();
    let terrain = env.truth.layer(Feature::Terrain);
    let poses: Vec<Isometry3<f64>> = (0..24)
        .map(|k| {
            let i = cells[k * cells.len() / 24];
            let [x, y] = g.cell_centre(i / g.cells_per_side(), i % g.cells_per_side());
            let yaw = f64::from(k as u32) * 0.7;
            Isometry3::from_parts(
                Translation3::new(x, y, f64::from(terrain[i]) + 0.5),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            )
        })
        .collect();
    let full = baseline_rmse(&env, &poses, &params);
    let crop = baseline_rmse(&crop_env, &poses, &params);
    let mean = |v: &[f64; 7]| v.iter().sum::<f64>() / 7.0;
    println!(
        "baseline RMSE per feature, uncropped {full:.4?} (mean {:.4})",
        mean(&full)
    );
    println!(
        "baseline RMSE per feature, cropped   {crop:.4?} (mean {:.4})",
        mean(&crop)
    );
    let ratio = mean(&full) / mean(&crop);
    assert!((ratio - 1.0).abs() < 0.05, "mean RMSE ratio {ratio}");
}

#[test]
fn the_real_rooms_flat_floor_is_never_labelled_vertical() {
    // The room's far floor is rows of single cells (a tilting 2-D scanner's
    // lines). A foothold disc holding one such row gets no plane; before
    // 2026-12-25 it got the vertical one through the row (local slope π/2).
    let env = prepare(&real_room());
    let map = &env.truth;
    let g = map.grid();
    let n = g.cells_per_side();
    let (elevation, local_slope) = (
        map.layer(Feature::Elevation),
        map.layer(Feature::LocalSlope),
    );
    let reach = 2; // the foothold disc: 0.10 m over 0.05 m cells
    let (mut flat, mut unlabelled_lines, mut vertical) = (0usize, 0usize, Vec::new());
    for r in reach..n - reach {
        for c in reach..n - reach {
            let i = g.index(r, c);
            if !map.observed()[i] {
                continue;
            }
            let disc: Vec<(usize, usize, f32)> = (r - reach..=r + reach)
                .flat_map(|rr| (c - reach..=c + reach).map(move |cc| (rr, cc)))
                .filter(|&(rr, cc)| {
                    let (dr, dc) = (rr.abs_diff(r), cc.abs_diff(c));
                    dr * dr + dc * dc <= reach * reach
                })
                .map(|(rr, cc)| (rr, cc, elevation[g.index(rr, cc)]))
                .filter(|e| e.2.is_finite())
                .collect();
            let (lo, hi) = disc
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), e| {
                    (a.min(e.2), b.max(e.2))
                });
            // flat to 2 cm over the disc, and at least 3 cells: a plane would be level
            if disc.len() < 3 || hi - lo > 0.02 {
                continue;
            }
            flat += 1;
            let one_row = disc.iter().all(|e| e.0 == r) || disc.iter().all(|e| e.1 == c);
            if local_slope[i].is_nan() && one_row {
                unlabelled_lines += 1;
            }
            if local_slope[i] > 1.0 {
                vertical.push((r, c, local_slope[i]));
            }
        }
    }
    println!(
        "real room: {flat} flat foothold discs, {unlabelled_lines} of them one row or column \
         of cells (no plane), {} labelled steeper than 1 rad",
        vertical.len()
    );
    assert!(flat > 1000, "only {flat} flat discs: is the floor there?");
    assert!(
        unlabelled_lines > 0,
        "no single-row discs: the case this test guards is gone"
    );
    assert!(
        vertical.is_empty(),
        "flat discs labelled vertical: {:?}",
        &vertical[..vertical.len().min(5)]
    );
}

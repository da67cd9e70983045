//! The fused map in a world that changes (issue 25): scenes ray-cast by the
//! project's own simulated lidar (an OS1-128 0.6 m above a flat floor, as on
//! a legged robot), fused by the real service with the real model, and read
//! back as the fused Spot cost map (Nav2 encoding, risk 0.1) a planner gets.
//!
//! Each scene also runs with the filter as it was before (no process noise,
//! no innovation test, no visibility clearing: `old_filter`), side by side,
//! to show what the new one changes.

use crate::it::service::test_config;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::sync::Arc;
use unrealnet::core::cloud::PointCloud;
use unrealnet::core::traversability::{NAV2_INSCRIBED, NAV2_UNKNOWN};
use unrealnet::service::Service;
use unrealnet::service::cloud::ValidatedCloud;
use unrealnet::service::query::{
    Cells, Encoding, Limits, QueryParams, Source, TravQuery, TravResult, UnknownPolicy,
};
use unrealnet::sim::lidar::{LidarModel, SpatialIndex, simulate};

/// Sensor height above the floor, m.
const SENSOR_Z_M: f64 = 0.6;
/// Point spacing of the scene clouds, m.
const SPACING_M: f64 = 0.02;
/// Scan period, ns (10 Hz).
const PERIOD_NS: u64 = 100_000_000;

/// An axis-aligned box standing on the floor: centre x, y, half extents, height (m, world).
#[derive(Debug, Clone, Copy)]
pub(super) struct Block {
    pub(super) centre_xy_m: [f64; 2],
    pub(super) half_xy_m: [f64; 2],
    pub(super) height_m: f64,
}

impl Block {
    pub(super) fn contains(&self, x: f64, y: f64) -> bool {
        (x - self.centre_xy_m[0]).abs() < self.half_xy_m[0]
            && (y - self.centre_xy_m[1]).abs() < self.half_xy_m[1]
    }
}

/// A square pit: near edge x, y centre, edge, depth (m, world).
#[derive(Debug, Clone, Copy)]
pub(super) struct Pit {
    x0_m: f64,
    y_m: f64,
    edge_m: f64,
    depth_m: f64,
}

impl Pit {
    pub(super) fn contains(&self, x: f64, y: f64) -> bool {
        x > self.x0_m && x < self.x0_m + self.edge_m && (y - self.y_m).abs() < 0.5 * self.edge_m
    }
}

/// A dense cloud of a 14 m floor with `blocks` on it and `pit` in it.
pub(super) fn scene(blocks: &[Block], pit: Option<Pit>) -> SpatialIndex {
    let s = SPACING_M;
    let mut xyz: Vec<[f32; 3]> = Vec::new();
    let n = (14.0 / s) as i64;
    for i in 0..=n {
        for j in 0..=n {
            let (x, y) = (-7.0 + i as f64 * s, -7.0 + j as f64 * s);
            if pit.is_some_and(|p| p.contains(x, y)) {
                continue;
            }
            xyz.push([x as f32, y as f32, 0.0]);
        }
    }
    if let Some(p) = pit {
        let m = (p.edge_m / s) as i64;
        let d = (p.depth_m / s) as i64;
        for a in 0..=m {
            let u = a as f64 * s;
            for b in 0..=m {
                // the bottom
                let v = b as f64 * s;
                xyz.push([
                    (p.x0_m + u) as f32,
                    (p.y_m - 0.5 * p.edge_m + v) as f32,
                    -p.depth_m as f32,
                ]);
            }
            for k in 0..=d {
                let z = -(k as f64) * s;
                // the four walls
                let (x0, x1) = (p.x0_m, p.x0_m + p.edge_m);
                let (y0, y1) = (p.y_m - 0.5 * p.edge_m, p.y_m + 0.5 * p.edge_m);
                for (x, y) in [(x0, y0 + u), (x1, y0 + u), (x0 + u, y0), (x0 + u, y1)] {
                    xyz.push([x as f32, y as f32, z as f32]);
                }
            }
        }
    }
    for b in blocks {
        let [cx, cy] = b.centre_xy_m;
        let [hx, hy] = b.half_xy_m;
        let (nx, ny, nz) = (
            (2.0 * hx / s) as i64,
            (2.0 * hy / s) as i64,
            (b.height_m / s) as i64,
        );
        let (x0, y0) = (cx - hx, cy - hy);
        for i in 0..=nx {
            for j in 0..=ny {
                let (x, y) = (x0 + i as f64 * s, y0 + j as f64 * s);
                xyz.push([x as f32, y as f32, b.height_m as f32]);
            }
        }
        for k in 0..=nz {
            let z = k as f64 * s;
            for i in 0..=nx {
                let x = x0 + i as f64 * s;
                xyz.push([x as f32, y0 as f32, z as f32]);
                xyz.push([x as f32, (cy + hy) as f32, z as f32]);
            }
            for j in 0..=ny {
                let y = y0 + j as f64 * s;
                xyz.push([x0 as f32, y as f32, z as f32]);
                xyz.push([(cx + hx) as f32, y as f32, z as f32]);
            }
        }
    }
    SpatialIndex::new(&PointCloud::from_xyz(xyz), 1.0).unwrap()
}

/// `world_from_sensor` of a level sensor at (x, y, SENSOR_Z_M), facing +x.
pub(super) fn sensor_at(x: f64, y: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, SENSOR_Z_M),
        UnitQuaternion::identity(),
    )
}

/// The returns of one simulated revolution (sensor frame).
pub(super) fn scan(index: &SpatialIndex, world_from_sensor: &Isometry3<f64>) -> Vec<[f32; 3]> {
    let lidar = LidarModel::os1_128(1024).unwrap();
    let s = simulate(&lidar, index, world_from_sensor, 12.0, SPACING_M);
    s.range_m
        .iter()
        .zip(&s.xyz_sensor)
        .filter(|(r, _)| **r > 0.0)
        .map(|(_, p)| *p)
        .collect()
}

/// A service with the new fusion (`old_filter` false) or the filter as it
/// was before (no process noise, no innovation test, no clearing).
fn service(old_filter: bool) -> Arc<Service> {
    let mut c: unrealnet::config::Config = (*test_config(None)).clone();
    if old_filter {
        c.fusion.innovation_gate = f32::INFINITY;
        c.fusion.clearing = false;
        c.fusion.observed_hold_s = 0.0;
        for f in unrealnet::core::feature_map::Feature::ALL {
            c.fusion.process_noise.insert(f.name().into(), 0.0);
        }
    }
    Service::from_config(c.into_valid().unwrap()).unwrap()
}

/// Fuses one scan taken at `world_from_sensor` into `robot`'s map.
pub(super) async fn fuse(
    svc: &Arc<Service>,
    robot: &str,
    points: Vec<[f32; 3]>,
    k: u64,
    pose: Isometry3<f64>,
) {
    let limits = &svc.config().limits;
    let cloud =
        ValidatedCloud::new(points, (k + 1) * PERIOD_NS, Some(pose), "cloud", limits).unwrap();
    svc.ingest(robot, cloud).unwrap().await.unwrap().unwrap();
}

/// The fused Spot Nav2 cost map (risk 0.1) of `robot` with the default
/// unknown-cell policy.
fn costmap(svc: &Service, robot: &str) -> (TravResult, Vec<u8>) {
    costmap_with(svc, robot, None)
}

/// [`costmap`] with the unknown-cell policy `unknown` (`None`: the default).
fn costmap_with(
    svc: &Service,
    robot: &str,
    unknown: Option<UnknownPolicy>,
) -> (TravResult, Vec<u8>) {
    let q = TravQuery::new(
        Source::Fused(robot.into()),
        QueryParams {
            limits: Some(Limits::Profile("spot".into())),
            risk_tolerance: Some(0.1),
            encoding: Some(Encoding::Nav2),
            unknown,
            ..QueryParams::default()
        },
    )
    .unwrap();
    let t = svc.traversability(&q).unwrap();
    let Cells::Nav2(cells) = t.cells.clone() else {
        panic!("nav2 cells")
    };
    (t, cells)
}

/// Nav2 costs of the cells whose centres satisfy `inside`.
fn cells_where(t: &TravResult, cells: &[u8], inside: impl Fn(f64, f64) -> bool) -> Vec<u8> {
    let g = t.grid;
    let mut out = Vec::new();
    for r in 0..g.cells_per_side() {
        for c in 0..g.cells_per_side() {
            let [x, y] = g.cell_centre(r, c);
            if inside(x, y) {
                out.push(cells[g.index(r, c)]);
            }
        }
    }
    out
}

/// Fraction of `v` that is inscribed or lethal (253, 254).
fn blocked(v: &[u8]) -> f64 {
    v.iter()
        .filter(|&&c| c == NAV2_INSCRIBED || c == 254)
        .count() as f64
        / v.len() as f64
}

/// Fraction of `v` that is free to plan through (graded 0..=252).
fn free(v: &[u8]) -> f64 {
    v.iter().filter(|&&c| c < NAV2_INSCRIBED).count() as f64 / v.len() as f64
}

/// The 0.6 x 0.6 x 0.8 m box of the issue, its near face 1.5 m ahead of a
/// robot at `x_robot`.
fn the_box(x_robot: f64) -> Block {
    Block {
        centre_xy_m: [x_robot + 1.8, 0.0],
        half_xy_m: [0.3, 0.3],
        height_m: 0.8,
    }
}

/// Box appears on floor mapped free for 10 scans; returns the blocked
/// fraction of its footprint after each of 3 scans with it. `walk_m_s`: the
/// robot's speed along +x (0: standing still).
async fn appear(old: bool, walk_m_s: f64) -> Vec<f64> {
    let svc = service(old);
    let block = the_box(0.0 + 13.0 * 0.1 * walk_m_s);
    let (empty, with_box) = (scene(&[], None), scene(&[block], None));
    let mut out = Vec::new();
    for k in 0..13u64 {
        let x = k as f64 * 0.1 * walk_m_s;
        let pose = sensor_at(x, 0.0);
        let index = if k < 10 { &empty } else { &with_box };
        fuse(&svc, "r", scan(index, &pose), k, pose).await;
        if k >= 10 {
            let (t, c) = costmap(&svc, "r");
            out.push(blocked(&cells_where(&t, &c, |x, y| block.contains(x, y))));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_box_placed_on_mapped_floor_appears_within_three_scans() {
    for walk in [0.0, 0.5] {
        let new = appear(false, walk).await;
        let old = appear(true, walk).await;
        println!(
            "box appears (robot at {walk} m/s): blocked footprint per scan new {new:.2?}, old {old:.2?}"
        );
        assert!(new[2] >= 0.8, "new fusion, {walk} m/s: {new:?}");
        assert!(old[2] < 0.8, "the old filter hid it: {old:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_removed_box_clears_and_empty_floor_stays_free() {
    for walk in [0.0, 0.5] {
        let svc = service(false);
        let block = the_box(13.0 * 0.1 * walk);
        let (empty, with_box) = (scene(&[], None), scene(&[block], None));
        let mut after = Vec::new();
        for k in 0..13u64 {
            let pose = sensor_at(k as f64 * 0.1 * walk, 0.0);
            let index = if k < 10 { &with_box } else { &empty };
            fuse(&svc, "r", scan(index, &pose), k, pose).await;
            if k >= 10 {
                let (t, c) = costmap(&svc, "r");
                after.push(free(&cells_where(&t, &c, |x, y| block.contains(x, y))));
            }
        }
        println!("box removed ({walk} m/s): free footprint per scan {after:.2?}");
        assert!(after[2] >= 0.95, "{walk} m/s: {after:?}");
    }
    // empty floor, robot walking: every measured cell within 3 m stays free
    let svc = service(false);
    let empty = scene(&[], None);
    for k in 0..15u64 {
        let pose = sensor_at(k as f64 * 0.05, 0.0);
        fuse(&svc, "floor", scan(&empty, &pose), k, pose).await;
    }
    let (t, c) = costmap(&svc, "floor");
    let x_now = 14.0 * 0.05;
    let near = cells_where(&t, &c, |x, y| {
        let d = ((x - x_now).powi(2) + y * y).sqrt();
        (0.8..3.0).contains(&d)
    });
    let known: Vec<u8> = near
        .iter()
        .copied()
        .filter(|&v| v != NAV2_UNKNOWN)
        .collect();
    println!(
        "empty floor: {} of {} cells within 0.8-3 m measured, {:.3} of them free",
        known.len(),
        near.len(),
        free(&known)
    );
    assert!(known.len() > near.len() / 2);
    assert!(free(&known) >= 0.98, "{}", free(&known));
}

/// A 0.4 x 0.4 x 1.7 m person crossing 2 m ahead at 1.5 m/s: per scan the
/// blocked fraction of its footprint and the lethal cells left more than
/// 0.5 m behind it.
async fn walking_person(old: bool) -> Vec<(f64, usize)> {
    let svc = service(old);
    let empty = scene(&[], None);
    let pose = sensor_at(0.0, 0.0);
    for k in 0..5u64 {
        fuse(&svc, "p", scan(&empty, &pose), k, pose).await;
    }
    let mut out = Vec::new();
    for step in 0..20u64 {
        let y = 2.0 - 0.15 * step as f64;
        let person = Block {
            centre_xy_m: [2.2, y],
            half_xy_m: [0.2, 0.2],
            height_m: 1.7,
        };
        let index = scene(&[person], None);
        fuse(&svc, "p", scan(&index, &pose), 5 + step, pose).await;
        let (t, c) = costmap(&svc, "p");
        let on = blocked(&cells_where(&t, &c, |x, yy| person.contains(x, yy)));
        // behind it: the band it walked through, more than 0.5 m from it
        let trail = cells_where(&t, &c, |x, yy| {
            (x - 2.2).abs() < 0.5 && yy > y + 0.2 + 0.5 && yy < 2.5
        });
        out.push((on, trail.iter().filter(|&&v| v == 254).count()));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_walking_person_stays_visible_and_leaves_no_trail() {
    let new = walking_person(false).await;
    let old = walking_person(true).await;
    println!(
        "walking person, (blocked footprint, lethal trail cells) per scan:\n new {new:.2?}\n old {old:.2?}"
    );
    for (i, &(on, trail)) in new.iter().enumerate().skip(2) {
        assert!(on >= 0.5, "scan {}: footprint blocked {on:.2}", i + 1);
        assert!(trail <= 10, "scan {}: {trail} lethal cells behind", i + 1);
    }
    assert!(
        old.iter().skip(2).any(|&(on, _)| on < 0.5),
        "the old filter lost it"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pit_is_unknown_or_blocked_not_free_floor() {
    let pit = Pit {
        x0_m: 1.5,
        y_m: 0.0,
        edge_m: 1.0,
        depth_m: 1.0,
    };
    let index = scene(&[], Some(pit));
    let svc = service(false);
    let pose = sensor_at(0.0, 0.0);
    for k in 0..5u64 {
        fuse(&svc, "pit", scan(&index, &pose), k, pose).await;
    }
    let (t, c) = costmap(&svc, "pit");
    let inside = cells_where(&t, &c, |x, y| pit.contains(x, y));
    let unknown = inside.iter().filter(|&&v| v == NAV2_UNKNOWN).count();
    let bad = inside.iter().filter(|&&v| v >= NAV2_INSCRIBED).count();
    println!(
        "pit: {} cells, {unknown} unknown, {} blocked, {} free",
        inside.len(),
        bad - unknown,
        inside.len() - bad
    );
    assert!(
        bad as f64 >= 0.9 * inside.len() as f64,
        "{bad} of {}",
        inside.len()
    );
    // a planner that asks for unknown cells as lethal gets the pit blocked
    let (t, c) = costmap_with(&svc, "pit", Some(UnknownPolicy::Lethal));
    let inside = cells_where(&t, &c, |x, y| pit.contains(x, y));
    let blocked_share = blocked(&inside);
    println!("pit, unknown=lethal: {blocked_share:.2} of its cells blocked");
    assert!(blocked_share >= 0.9, "{blocked_share}");
    // and the optimistic map says free where it knows nothing
    let (t, c) = costmap_with(&svc, "pit", Some(UnknownPolicy::Free));
    assert_eq!(t.unknown_cells, 0);
    assert!(c.iter().all(|&v| v != NAV2_UNKNOWN));
}

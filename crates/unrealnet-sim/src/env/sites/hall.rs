//! The `hall` kind: a large hall with a pillar grid and a loading dock.

use crate::env::field::PALLET_HALF_M;
use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::{Contents, Door, Layout};
use crate::env::levels::{Way, ramp_length};

/// A large hall: a pillar grid, a loading dock along the east wall
/// (canonical frame) reached by a ramp and maybe stairs, an inspection pit,
/// rows of loaded pallets, boxes, clutter, cables, a ceiling.
pub(in crate::env) fn hall(l: &mut Layout) {
    let s = l.size;
    let top = l.rng.range(2.9, 3.2);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let mut doors: [Vec<Door>; 4] = Default::default();
    for _ in 0..l.some(1, 3) {
        let side = l.rng.below(3) as usize; // the east side holds the dock
        let door = l.random_door(0.0, s - 2.0 * t);
        doors[side].extend(door);
    }
    l.perimeter(spec, doors);
    let dock = l.rng.range(2.0, 3.5).min(0.3 * s);
    let x_edge = s - dock;
    let z_dock = l.rng.range(0.5, 1.0);
    let dock_floor = Rect2::axis_aligned(Aabb::new(x_edge, 0.0, s, s));
    l.level(dock_floor, z_dock);
    let ramp_len = ramp_length(&mut l.rng, z_dock, (5.0, 20.0), 0.4 * s);
    let ramp_w = l.rng.range(2.0, 3.0);
    let ramp_y = l
        .rng
        .range(t + 0.6 + ramp_w / 2.0, s - t - 0.6 - ramp_w / 2.0);
    let ramp = Way::Ramp {
        len: ramp_len,
        z_low: 0.0,
        z_high: z_dock,
    };
    l.way_to_edge([x_edge, ramp_y], 0.0, ramp_w, ramp);
    if l.rng.chance(0.5) {
        let flight = l.flight(z_dock);
        let run = f64::from(flight.0) * flight.2;
        let region = Aabb::new(x_edge - run, t, x_edge, s - t);
        // a free stretch of the edge, by find_spot (which draws x too)
        if let Some(r) = l.find_spot(region, [run / 2.0, 0.6], Some(0.0), 0.3) {
            l.stairs(r.centre, 0.0, 1.2, 0.0, flight);
        }
    }
    l.reserve_edges(&dock_floor, 0.3);
    let floor = Aabb::new(t, t, x_edge, s - t).expand(-0.05);
    let pit_len = l.rng.range(3.0, 5.0).min(0.35 * s);
    l.random_pit(floor, (0.8, 1.0), (pit_len, pit_len), (1.0, 1.5));
    // a grid of 5-7.5 m (closer in a small hall); grid points on the ramp,
    // the pit or a doorway are left out, and at least one pillar stands
    let pitch = l.rng.range(5.0, 7.5).min(s / 3.0);
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.6);
    let x0 = t + l.rng.range(1.5, pitch);
    let y0 = t + l.rng.range(1.5, pitch);
    let columns = ((x_edge - 1.0 - x0) / pitch).ceil().max(0.0) as usize;
    let rows = ((s - t - 1.0 - y0) / pitch).ceil().max(0.0) as usize;
    let mut pillars = 0;
    for i in 0..columns {
        for j in 0..rows {
            let centre = [x0 + i as f64 * pitch, y0 + j as f64 * pitch];
            pillars += usize::from(l.pillar(centre, width, round, spec));
        }
    }
    if pillars == 0
        && let Some(r) = l.find_spot(floor, [width / 2.0; 2], Some(0.0), 0.6)
    {
        l.pillar(r.centre, width, round, spec);
    }
    for _ in 0..l.some(1, 2) {
        pallet_row(l, floor);
    }
    let upper = Aabb::new(x_edge, t, s - t, s - t).expand(-0.05);
    for (region, boxes) in [(floor, l.some(2, 4)), (upper, l.some(1, 2))] {
        let contents = Contents {
            clear_floors: 1,
            box_stacks: boxes,
            pallets: 1,
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.15),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    let n = l.some(3, 5);
    l.cables(floor, n);
    l.cables(upper, 1);
    l.ceiling(l.footprint(), top);
}

/// A row of pallets along y, 0.9-1.1 m apart, where there is room.
fn pallet_row(l: &mut Layout, region: Aabb) {
    let x = l.rng.range(
        region.min[0] + 0.8,
        (region.max[0] - 0.8).max(region.min[0] + 0.8),
    );
    let pitch = l.rng.range(0.9, 1.1);
    let count = l.some(3, 6);
    let mut y = l.rng.range(
        region.min[1] + 0.5,
        (region.max[1] - 0.5).max(region.min[1] + 0.5),
    );
    for _ in 0..count {
        let r = Rect2::new([x, y], PALLET_HALF_M, 0.0);
        if !region.contains(r.aabb().min) || !region.contains(r.aabb().max) {
            break;
        }
        if l.is_free(&r.aabb().expand(0.05)) {
            l.pallet_at(r);
        }
        y += pitch;
    }
}

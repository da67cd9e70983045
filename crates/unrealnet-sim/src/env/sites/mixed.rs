//! The `mixed` kind: a building on a slab above a yard.

use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::{Contents, Door, Layout};
use crate::env::levels::{Way, ramp_length};
use std::f64::consts::PI;

/// Half building, half yard: a building on a slab at z = 0 (west, canonical
/// frame) with two rooms, a pillar, a floor opening and a ceiling; a terrace
/// and a drop-off to a yard 0.3-0.6 m lower, reached by stairs and a ramp;
/// heaps, pallets, pipes, a trench and clutter in the yard.
pub(in crate::env) fn mixed(l: &mut Layout) {
    let s = l.size;
    let bx = s * l.rng.range(0.4, 0.5);
    let x_slab = bx + l.rng.range(0.8, 1.5);
    let yard_len = s - x_slab;
    let ramp_max = 0.45 * yard_len;
    let drop = l
        .rng
        .range(0.3, 0.6)
        .min(ramp_max * 18f64.to_radians().tan());
    let amplitude = l.rng.range(0.05, 0.12);
    let grit = l.rng.range(0.002, 0.005);
    l.set_terrain(amplitude, -drop, grit);
    let slab = Rect2::axis_aligned(Aabb::new(0.0, 0.0, x_slab, s));
    l.level(slab, 0.0);
    let top = l.rng.range(2.6, 3.0);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    l.wall([t / 2.0, 0.0], [t / 2.0, s], spec, &[]);
    l.wall([t, t / 2.0], [bx, t / 2.0], spec, &[]);
    l.wall([t, s - t / 2.0], [bx, s - t / 2.0], spec, &[]);
    let yw = s * l.rng.range(0.4, 0.6);
    let inner_doors: Vec<Door> = l.random_door(0.0, bx - 2.0 * t).into_iter().collect();
    l.wall([t, yw], [bx - t, yw], spec, &inner_doors);
    let door_south = l.random_door(0.0, yw - 2.0 * t);
    let door_north = l.random_door(yw - t, s - 2.0 * t);
    let facade: Vec<Door> = door_south.into_iter().chain(door_north).collect();
    l.wall([bx - t / 2.0, t], [bx - t / 2.0, s - t], spec, &facade);
    l.ceiling(Aabb::new(0.0, 0.0, bx, s), top);
    // stairs down from the terrace in front of the south door, a ramp in
    // front of the north one
    let riser = l.rng.range(0.15, 0.2);
    let steps = ((drop / riser).round() as u32).max(2);
    let tread = l.rng.range(0.25, 0.3);
    let stairs_y = door_south
        .map_or(0.25 * s, |d| t + d.at)
        .clamp(t + 1.0, s - t - 1.0);
    let stairs = Way::Stairs {
        z_low: -f64::from(steps) * riser,
        flight: (steps, riser, tread),
    };
    l.way_to_edge([x_slab, stairs_y], PI, 1.2, stairs);
    let ramp_len = ramp_length(&mut l.rng, drop, (5.0, 18.0), ramp_max);
    let ramp_w = l.rng.range(1.5, 2.2);
    let ramp_y = door_north
        .map_or(0.75 * s, |d| t + d.at)
        .clamp(t + 0.5 + ramp_w / 2.0, s - t - 0.5 - ramp_w / 2.0);
    if (ramp_y - stairs_y).abs() > 0.5 * ramp_w + 1.0 {
        let ramp = Way::Ramp {
            len: ramp_len,
            z_low: -drop,
            z_high: 0.0,
        };
        l.way_to_edge([x_slab, ramp_y], PI, ramp_w, ramp);
    }
    l.reserve_edges(&slab, 0.3);
    let rooms = [
        Aabb::new(t, t, bx - t, yw - t / 2.0).expand(-0.05),
        Aabb::new(t, yw + t / 2.0, bx - t, s - t).expand(-0.05),
    ];
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.5);
    if let Some(r) = l.find_spot(rooms[0], [width / 2.0; 2], Some(0.0), 0.6) {
        l.pillar(r.centre, width, round, spec);
    }
    l.random_pit(rooms[1], (0.5, 1.0), (0.5, 1.0), (0.3, 0.6));
    for (k, room) in rooms.into_iter().enumerate() {
        let contents = Contents {
            clear_floors: usize::from(k == 0),
            pallets: usize::from(l.rng.chance(0.5)),
            box_stacks: l.some(1, 2),
            clutter: l.clutter_count(room, 0.3),
            ..Contents::default()
        };
        l.furnish(room, contents);
    }
    let outside = Aabb::new(x_slab, 0.0, s, s).expand(-0.2);
    if l.rng.chance(0.5) {
        l.trench(outside, (0.4, 0.7), (1.5, 0.3 * s), (0.4, 0.9));
    }
    let contents = Contents {
        heaps: l.some(1, 2),
        pallets: l.some(1, 2),
        pipes: l.some(1, 2),
        clutter: l.clutter_count(outside, 0.12),
        ..Contents::default()
    };
    l.furnish(outside, contents);
    for room in rooms {
        let n = l.some(1, 2);
        l.cables(room, n);
    }
    let n = l.some(1, 3);
    l.cables(outside, n);
}

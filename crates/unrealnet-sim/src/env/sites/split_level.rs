//! The `split_level` kind: a lower and a raised floor joined by a ramp and
//! stairs.

use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::{Contents, Door, Layout};
use crate::env::levels::Way;

/// A split-level interior: a raised floor along the east side (canonical
/// frame) joined to the lower floor by a ramp and a flight of stairs, the rest
/// of its edge an unguarded drop-off; a partition across both levels, pillars
/// and a pit on the lower floor, content on both, a ceiling.
pub(in crate::env) fn split_level(l: &mut Layout) {
    let s = l.size;
    let depth = s * l.rng.range(0.35, 0.45);
    let x_edge = s - depth;
    let ramp_max = (x_edge - 1.5).min(0.6 * s);
    let angle = l.rng.range(5.0f64, 20.0).to_radians();
    let z_up = l.rng.range(0.6, 1.2).min(ramp_max * angle.tan()).max(0.45);
    let top = z_up + l.rng.range(2.5, 2.9);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let mut doors: [Vec<Door>; 4] = Default::default();
    doors[2].extend(l.random_door(0.0, s - 2.0 * t));
    l.perimeter(spec, doors);
    let upper_floor = Rect2::axis_aligned(Aabb::new(x_edge, 0.0, s, s));
    l.level(upper_floor, z_up);
    let yw = s * l.rng.range(0.45, 0.55);
    let partition_doors: Vec<Door> = [
        l.random_door(0.3, x_edge - t - 2.0),
        l.random_door(x_edge - t + 0.5, s - 2.0 * t),
    ]
    .into_iter()
    .flatten()
    .collect();
    l.wall([t, yw], [s - t, yw], spec, &partition_doors);
    // ramp in the north half, stairs in the south half, both ending at the edge
    let ramp_len = (z_up / angle.tan()).min(ramp_max);
    let ramp_w = l.rng.range(1.5, 2.4).min(s - t - yw - 1.2);
    let ramp_y = l
        .rng
        .range(yw + 0.6 + ramp_w / 2.0, s - t - 0.6 - ramp_w / 2.0);
    let ramp = Way::Ramp {
        len: ramp_len,
        z_low: 0.0,
        z_high: z_up,
    };
    l.way_to_edge([x_edge, ramp_y], 0.0, ramp_w, ramp);
    let flight = l.flight(z_up);
    let stairs_w = l.rng.range(1.0, 1.6);
    let stairs_y = l
        .rng
        .range(t + 0.6 + stairs_w / 2.0, yw - 0.6 - stairs_w / 2.0);
    let stairs = Way::Stairs { z_low: 0.0, flight };
    l.way_to_edge([x_edge, stairs_y], 0.0, stairs_w, stairs);
    l.reserve_edges(&upper_floor, 0.3);
    let lower = Aabb::new(t, t, x_edge, s - t).expand(-0.05);
    let upper = Aabb::new(x_edge, t, s - t, s - t).expand(-0.05);
    l.random_pit(lower, (1.0, 2.5), (1.0, 2.0), (0.4, 1.0));
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.6);
    for _ in 0..l.some(2, 3) {
        if let Some(r) = l.find_spot(lower, [width / 2.0; 2], Some(0.0), 0.6) {
            l.pillar(r.centre, width, round, spec);
        }
    }
    for region in [lower, upper] {
        let contents = Contents {
            clear_floors: 1,
            pallets: l.some(0, 2),
            box_stacks: l.some(1, 3),
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.3),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    let n = l.some(2, 4);
    l.cables(lower, n);
    let n = l.some(1, 2);
    l.cables(upper, n);
    l.ceiling(l.footprint(), top);
}

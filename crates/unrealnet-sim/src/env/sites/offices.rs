//! The `offices` kind: offices under construction off a corridor.

use crate::env::geometry::Aabb;
use crate::env::layout::{Contents, Door, Layout};
use crate::rng::Rng;

/// Offices under construction: a corridor along x with rooms either side,
/// doorways into the corridor and between rooms, a ceiling; boxes, pallets,
/// pipes, clutter, cables and floor ducts in the rooms.
pub(in crate::env) fn offices(l: &mut Layout) {
    let s = l.size;
    let top = l.rng.range(2.6, 3.0);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let corridor = l.rng.range(1.6, 2.2);
    let yc = s * l.rng.range(0.4, 0.6);
    let (y_lo, y_hi) = (yc - corridor / 2.0, yc + corridor / 2.0);
    let mut doors: [Vec<Door>; 4] = Default::default();
    let end = if l.rng.chance(0.5) { 2 } else { 3 };
    doors[end].extend(l.random_door(y_lo - t, y_hi - t));
    l.perimeter(spec, doors);
    let mut rooms = Vec::new();
    for (y_wall, y0, y1) in [
        (y_lo - t / 2.0, t, y_lo - t),
        (y_hi + t / 2.0, y_hi + t, s - t),
    ] {
        let spans = room_spans(&mut l.rng, t, s - t, t);
        let mut corridor_doors = Vec::new();
        for (k, &(x0, x1)) in spans.iter().enumerate() {
            corridor_doors.extend(l.random_door(x0 - t, x1 - t));
            if k + 1 < spans.len() {
                let cross_doors: Vec<Door> = if l.rng.chance(0.5) {
                    l.random_door(0.0, y1 - y0).into_iter().collect()
                } else {
                    Vec::new()
                };
                l.wall([x1 + t / 2.0, y0], [x1 + t / 2.0, y1], spec, &cross_doors);
            }
            rooms.push(Aabb::new(x0, y0, x1, y1).expand(-0.05));
        }
        l.wall([t, y_wall], [s - t, y_wall], spec, &corridor_doors);
    }
    let hall = Aabb::new(t, y_lo, s - t, y_hi).expand(-0.05);
    for (k, &room) in rooms.iter().enumerate() {
        let contents = Contents {
            clear_floors: usize::from(k == 0 || l.rng.chance(0.4)),
            pallets: usize::from(l.rng.chance(0.4)),
            box_stacks: l.some(0, 2),
            pipes: l.some(0, 1),
            clutter: l.clutter_count(room, 0.5),
            ..Contents::default()
        };
        l.furnish(room, contents);
        if l.rng.chance(0.35) {
            l.random_pit(room, (0.2, 0.4), (1.2, 3.0), (0.1, 0.3));
        }
    }
    let n = l.clutter_count(hall, 0.1);
    l.furnish(
        hall,
        Contents {
            clutter: n,
            ..Contents::default()
        },
    );
    for room in rooms {
        let n = l.some(1, 3);
        l.cables(room, n);
    }
    let n = l.some(1, 2);
    l.cables(hall, n);
    l.ceiling(l.footprint(), top);
}

/// Rooms along `lo..hi` (m): spans 3.5-6 m wide separated by walls of
/// thickness `t`, the last one taking what is left (at least 3 m).
fn room_spans(rng: &mut Rng, lo: f64, hi: f64, t: f64) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut x0 = lo;
    loop {
        let w = rng.range(3.5, 6.0);
        if x0 + w + t + 3.0 > hi {
            spans.push((x0, hi));
            return spans;
        }
        spans.push((x0, x0 + w));
        x0 += w + t;
    }
}

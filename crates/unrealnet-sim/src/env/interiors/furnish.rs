//! Furnishing one room of an interior by its use.

use super::{FURNITURE_MAX_M, OVERHEAD_CLEAR_M, Room, Use, WALL_GAP_M};
use crate::env::MountedItem;
use crate::env::geometry::Rect2;
use crate::env::layout::{Contents, Layout, WallSpec};

/// Fills `room` for its use `u` (ceiling at `top`).
pub(super) fn furnish_room(l: &mut Layout, room: &Room, u: Use, top: f64) {
    let region = room.floor_area();
    let area = room.inner.area();
    let ext = room.exterior_sides();
    let spec = WallSpec {
        thickness: 0.0,
        top,
        ceiling: true,
    };
    if u == Use::Plant {
        l.platform(room);
        for _ in 0..l.some(1, 3) {
            l.riser(room, spec.top);
        }
        for _ in 0..l.some(1, 3) {
            l.tank(region);
        }
    }
    // services low along the walls before the furniture: the floor under
    // them stays clear
    if u == Use::Plant || (u == Use::Workshop && l.rng.chance(0.5)) {
        for _ in 0..l.some(1, 2) {
            let count = l.some(1, 3);
            let low = l.rng.range(1.05, 2.0);
            l.pipes_along_wall(room, count, (0.04, 0.15), low);
        }
    }
    let homely = matches!(
        u,
        Use::Living | Use::Kitchen | Use::Bedroom | Use::Bathroom | Use::Study
    );
    let offices = matches!(u, Use::OpenPlan | Use::Meeting | Use::SmallOffice);
    let c = l.crowding;
    if (homely || offices) && !ext.is_empty() {
        for _ in 0..l.some(1, 2) {
            l.wall_fixture(room, &ext, MountedItem::Radiator);
        }
    }
    match u {
        Use::OpenPlan => {
            let blocks = ((area / 18.0 * c).round() as usize).clamp(1, (8.0 * c) as usize);
            let mut placed = 0;
            for _ in 0..blocks {
                placed += usize::from(l.desk_block(region));
            }
            if placed == 0 {
                l.desk_on_wall(room);
            }
            for _ in 0..l.some(1, 2) {
                let cased = l.rng.chance(0.5);
                l.shelves_in(room, cased);
            }
            for _ in 0..l.some(0, 2) {
                let dims = (
                    l.rng.range(0.4, 0.8),
                    l.rng.range(0.45, 0.6),
                    l.rng.range(0.7, 1.3),
                );
                l.wall_block(room, dims, 0.5);
            }
        }
        Use::Meeting => {
            let [w, d] = room.inner.size();
            let len = l.rng.range(1.8, 3.6).min(w.max(d) - 2.0).max(1.2);
            let per_side = ((len / 0.7).floor() as usize).max(1);
            let top_h = l.rng.range(0.72, 0.76);
            let depth = l.rng.range(0.9, 1.2);
            if !l.table_with_chairs(region, (len, depth, top_h), per_side, true) {
                l.table_with_chairs(region, (1.2, 0.8, top_h), 1, true);
            }
            l.wall_fixture(room, &[], MountedItem::Board);
            let dims = (l.rng.range(1.2, 1.8), 0.45, l.rng.range(0.75, 0.9));
            l.wall_block(room, dims, 0.4);
        }
        Use::SmallOffice | Use::Study => {
            let desks = if u == Use::Study || area < 12.0 { 1 } else { 2 };
            for _ in 0..desks {
                l.desk_on_wall(room);
            }
            l.shelves_in(room, true);
            if l.rng.chance(0.6) {
                let dims = (
                    l.rng.range(0.4, 0.8),
                    l.rng.range(0.45, 0.6),
                    l.rng.range(0.7, 1.3),
                );
                l.wall_block(room, dims, 0.4);
            }
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
            if u == Use::Study {
                l.wall_fixture(room, &[], MountedItem::Coats);
                if l.rng.chance(0.6) {
                    let len = l.rng.range(0.6, 1.0);
                    if let Some((r, _)) = l.spot_on_wall(room, &[], (len, 0.3, WALL_GAP_M), 0.3) {
                        l.reserve(r.aabb().expand(0.02), true);
                        let h = l.rng.range(0.4, 0.5);
                        let lowest = l.rng.range(0.06, 0.1);
                        l.shelving(r, h, 2, lowest, false);
                    }
                }
            }
        }
        Use::Kitchen => {
            l.kitchen_run(room);
            let dims = (0.6, 0.65, l.rng.range(1.75, 1.95));
            l.wall_block(room, dims, 0.3);
            let seats = l.some(1, 2);
            let len = 0.8 + 0.6 * (seats - 1) as f64 + l.rng.range(0.0, 0.2);
            let top_h = l.rng.range(0.72, 0.76);
            let depth = l.rng.range(0.75, 0.9);
            l.table_with_chairs(region, (len, depth, top_h), seats, false);
        }
        Use::Living => {
            l.sofa_set(room);
            if l.rng.chance(0.6) {
                let len = l.rng.range(0.8, 0.95);
                l.sofa(room, len);
            }
            l.tv_sideboard(room);
            for _ in 0..l.some(1, 2) {
                l.shelves_in(room, true);
            }
            l.floor_lamp(region);
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
        }
        Use::Bedroom => {
            l.bed(room);
            let dims = (
                l.rng.range(1.0, 2.0),
                l.rng.range(0.55, 0.62),
                l.rng.range(1.8, FURNITURE_MAX_M),
            );
            l.wall_block(room, dims, 0.6);
            if l.rng.chance(0.5) {
                l.desk_on_wall(room);
            }
            if l.rng.chance(0.4) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
        }
        Use::Bathroom => {
            if l.rng.chance(0.7) {
                l.bathtub(room);
            } else {
                let dims = (0.9, 0.9, 0.04);
                l.wall_block(room, dims, 0.05);
            }
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Toilet);
            } else {
                l.toilet(room);
            }
            if let Some(basin) = l.wall_fixture(room, &[], MountedItem::Basin) {
                // a mirror cabinet above it
                let c = Rect2::new(
                    basin.world(0.0, -basin.half[1] + 0.07),
                    [basin.half[0], 0.07],
                    basin.heading(),
                );
                let z0 = l.rng.range(1.2, 1.3);
                let h = l.rng.range(0.5, 0.65);
                l.wall_item(c, z0, z0 + h, MountedItem::Cabinet);
            }
            if l.rng.chance(0.5) {
                l.wall_block(room, (0.6, 0.6, 0.85), 0.1);
            }
        }
        Use::Plant => {
            l.workbench(room);
            for _ in 0..l.some(1, 3) {
                l.machine(region);
            }
            for _ in 0..l.some(1, 2) {
                let dims = (
                    l.rng.range(0.6, 2.4),
                    l.rng.range(0.4, 0.6),
                    l.rng.range(1.8, FURNITURE_MAX_M),
                );
                l.wall_block(room, dims, 0.6);
            }
            l.shelves_in(room, false);
            for _ in 0..l.some(1, 3) {
                l.wall_fixture(room, &[], MountedItem::Box);
            }
        }
        Use::Workshop => {
            let benches = ((area / 20.0).round() as usize).clamp(1, 3);
            for _ in 0..benches {
                l.workbench(room);
            }
            for _ in 0..l.some(1, 3) {
                l.shelves_in(room, false);
            }
            for _ in 0..l.some(0, 2) {
                let dims = (l.rng.range(0.6, 1.0), 0.5, l.rng.range(0.9, 1.0));
                l.wall_block(room, dims, 0.4);
            }
            for _ in 0..l.some(1, 2) {
                l.wall_fixture(room, &[], MountedItem::Box);
            }
        }
        Use::Store => {
            for _ in 0..l.some(2, 4) {
                l.shelves_in(room, false);
            }
        }
    }
    if u != Use::Bathroom && l.rng.chance(0.5) {
        l.wall_fixture(room, &[], MountedItem::Box);
    }
    // open floor between the furniture, then what lies about
    l.clear_floor(region);
    if homely || offices {
        let per_m2 = if homely { 0.15 } else { 0.1 };
        for _ in 0..l.clutter_count(region, per_m2 * c) {
            l.room_clutter(region);
        }
    } else {
        let contents = Contents {
            pallets: l.some(0, 1) + usize::from(u == Use::Store),
            box_stacks: l.some(0, 2),
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.15 * c),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    if c > 1.0 {
        crowd(l, region, offices, homely);
    }
    let n = l.some(1, 2);
    l.cables(region, n);
    // overhead, clear of everything standing
    match u {
        Use::OpenPlan | Use::Meeting | Use::SmallOffice if l.rng.chance(0.4) => {
            l.beam_across(room, top);
        }
        Use::Living if l.rng.chance(0.3) => l.beam_across(room, top),
        Use::Kitchen | Use::Bathroom if l.rng.chance(0.6) => {
            // an exposed pipe along a wall just under the ceiling
            let d = l.rng.range(0.02, 0.05);
            let low = (top - l.rng.range(0.12, 0.25) - d).clamp(OVERHEAD_CLEAR_M, 2.45);
            let side = l.rng.below(4) as usize;
            let a = room.inner;
            let off = 0.05 + d / 2.0;
            let line = match side {
                0 => ([a.min[0], a.min[1] + off], [a.max[0], a.min[1] + off]),
                1 => ([a.min[0], a.max[1] - off], [a.max[0], a.max[1] - off]),
                2 => ([a.min[0] + off, a.min[1]], [a.min[0] + off, a.max[1]]),
                _ => ([a.max[0] - off, a.min[1]], [a.max[0] - off, a.max[1]]),
            };
            l.pipe_run(line, 1, (d, d), low, low, false);
        }
        _ => {}
    }
}

/// What a crowded room ([`Layout::crowding`] above 1) holds besides its
/// furniture: chairs pushed away from their desks and tables, and in rooms
/// not lived or worked in at desks, more box stacks and pallets; all of it
/// `crowding - 1` times an ordinary room's clutter per square metre.
fn crowd(l: &mut Layout, region: crate::env::geometry::Aabb, offices: bool, homely: bool) {
    let extra = l.crowding - 1.0;
    if offices || homely {
        for _ in 0..l.clutter_count(region, 0.12 * extra) {
            if let Some(r) = l.find_spot(region, [0.26, 0.26], Some(0.0), 0.03) {
                l.reserve(r.aabb(), true);
                let heading = l.rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                l.chair(r.centre, heading, offices);
            }
        }
    } else {
        let contents = Contents {
            box_stacks: l.clutter_count(region, 0.05 * extra),
            pallets: l.clutter_count(region, 0.02 * extra),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
}

//! The `apartment` interior kind, with its stairs up to the floor above.

use super::furnish::furnish_room;
use super::plan::{room_uses, shell};
use super::{Room, Use};
use crate::env::LandmarkKind;
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2, lerp, wrap_angle};
use crate::env::layout::{Layout, WallSpec};
use crate::env::sampling::{Tube, band_factor};
use std::f64::consts::PI;

/// A home: outer walls, rooms through doorways with frames and open doors,
/// stairs to the floor above through an opening in the ceiling (2.4-2.7
/// m); a living room (sofa and armchair, coffee table on a rug, TV on a
/// sideboard, bookcases, a floor lamp), a kitchen (worktop and wall
/// cabinets, fridge, dining table and chairs), bedrooms (beds on legs,
/// bedside tables, wardrobes, a desk), a bathroom (bath, toilet, basin,
/// mirror cabinet), a study or hall (desk, bookcases, coats on hooks, a shoe
/// rack); radiators, shelves on the walls, exposed pipes and beams
/// overhead, toys, shoes, bags, bins and cables on the floor.
pub(in crate::env) fn apartment(l: &mut Layout) {
    let top = l.rng.range(2.4, 2.7);
    let outer = WallSpec {
        thickness: l.rng.range(0.25, 0.35),
        top,
        ceiling: true,
    };
    let inner = WallSpec {
        thickness: l.rng.range(0.08, 0.12),
        top,
        ceiling: true,
    };
    let rooms = shell(
        l,
        (outer, inner),
        (1, (0.9, 1.0)),
        (2.5, 7.0, 0.25),
        (0.8, 0.9),
        0.75,
    );
    let slab = l.rng.range(0.18, 0.25);
    let hole = l.stairs_up(&rooms, top, slab);
    let uses = room_uses(
        rooms.len(),
        &[Use::Living, Use::Kitchen, Use::Bedroom],
        &[
            Use::Bedroom,
            Use::Bathroom,
            Use::Study,
            Use::Kitchen,
            Use::Bedroom,
            Use::Living,
        ],
        Some(Use::Bathroom),
    );
    for (k, (room, u)) in rooms.iter().zip(uses).enumerate() {
        furnish_room(l, room, u, top);
        if rooms.len() == 1 && k == 0 {
            // one room: living and kitchen in it
            furnish_room(l, room, Use::Kitchen, top);
        }
    }
    l.ceiling_around(l.footprint(), hole, top, slab);
}

impl Layout {
    /// Stairs up to the floor above (`top` the ceiling, `slab` its
    /// thickness) along a wall of the first of `rooms` with room for them
    /// and a landing, a handrail on the open side; returns the stairwell to
    /// leave open in the ceiling.
    fn stairs_up(&mut self, rooms: &[Room], top: f64, slab: f64) -> Option<Aabb> {
        let flight = self.flight(top + slab);
        let (steps, riser, tread) = flight;
        let run = f64::from(steps) * tread;
        let width = self.rng.range(0.85, 1.0);
        let up = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
        for landing in [0.9, 0.6] {
            for room in rooms {
                let Some((r, _)) = self.spot_on_wall(room, &[], (run + landing, width, 0.0), 0.05)
                else {
                    continue;
                };
                // the flight at the far end from the landing, rising along
                // +u (up = 1) or -u
                let centre = r.world(up * landing / 2.0, 0.0);
                let heading = wrap_angle(r.heading() + if up > 0.0 { 0.0 } else { PI });
                let z_low = self.height_at(centre);
                self.stairs(centre, heading, width, z_low, flight);
                self.reserve(r.aabb(), true);
                let f = Rect2::new(centre, [run / 2.0, width / 2.0], heading);
                // the open side is the room's (+v of r)
                let v = up * (width / 2.0 - 0.05);
                let z0 = z_low + riser + 0.9;
                let z1 = z_low + f64::from(steps) * riser + 0.9;
                // up to the ceiling, where the upper floor's rail would go on
                let t = ((z_low + top - z0) / (z1 - z0)).clamp(0.0, 1.0);
                let a = f.world(-run / 2.0 + tread / 2.0, v);
                let b = f.world(-run / 2.0 + tread / 2.0 + t * (run - tread), v);
                self.tubes.push(Tube {
                    path: vec![[a[0], a[1], z0], [b[0], b[1], lerp(z0, z1, t)]],
                    radius: 0.02,
                    full: true,
                    coarseness: band_factor(0.9),
                });
                let post = Area::Disc {
                    centre: a,
                    radius: 0.025,
                };
                self.add_shape(post, Form::Flat(z0), Layer::Solid, true);
                let rail = Rect2::new(
                    [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
                    [0.5 * t * (run - tread), 0.025],
                    heading,
                );
                self.mark(LandmarkKind::Railing, &rail, z_low + riser, lerp(z0, z1, t));
                return Some(f.aabb().expand(0.05));
            }
        }
        None
    }
}

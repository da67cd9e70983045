//! The `plant_room` interior kind, with what only plant rooms hold: the
//! raised platform (stairs and maybe a ramp onto it, guard rails), tanks,
//! pump sets and risers.

use super::furnish::furnish_room;
use super::plan::{room_uses, shell};
use super::{FURNITURE_MAX_M, OVERHEAD_CLEAR_M, Room, Use};
use crate::env::LandmarkKind;
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2, lerp};
use crate::env::layout::{Layout, WallSpec};
use crate::env::levels::{Way, ramp_length};
use crate::env::sampling::{Tube, band_factor};
use std::f64::consts::{FRAC_PI_2, PI};

/// A plant room and workshop: thick outer walls, rooms through wide
/// doorways, a ceiling at 2.8-3.0 m; pipe racks, ducts, cable trays and
/// beams overhead at 2.05-2.5 m, pipes along the walls at 1.05-2.0 m,
/// risers; in the plant room a raised platform with stairs (and maybe a
/// ramp) and guard rails, tanks, pump sets on plinths, electrical cabinets,
/// control boxes on the walls; workshops with workbenches, tool boards,
/// shelving racks, tool cabinets; stores with racks, pallets and box stacks;
/// debris, offcuts and cables on the floor.
pub(in crate::env) fn plant_room(l: &mut Layout) {
    let top = l.rng.range(2.8, 3.0);
    let outer = WallSpec {
        thickness: l.rng.range(0.25, 0.35),
        top,
        ceiling: true,
    };
    let inner = WallSpec {
        thickness: l.rng.range(0.15, 0.25),
        top,
        ceiling: true,
    };
    let doors = l.some(1, 2);
    let rooms = shell(
        l,
        (outer, inner),
        (doors, (1.0, 1.6)),
        (4.0, 14.0, 0.3),
        (1.0, 1.4),
        0.5,
    );
    let uses = room_uses(
        rooms.len(),
        &[Use::Plant],
        &[Use::Workshop, Use::Store, Use::Plant],
        None,
    );
    for (room, u) in rooms.iter().zip(uses) {
        furnish_room(l, room, u, top);
    }
    // services across the whole floor, above everything standing
    let t = outer.thickness;
    let inside = Aabb::new(t, t, l.size - t, l.size - t);
    let floor = 0.0;
    let racks = ((inside.area() / 80.0).round() as usize).clamp(1, 6);
    for _ in 0..racks {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let count = l.some(2, 5);
        let low = l.rng.range(OVERHEAD_CLEAR_M, 2.45).min(top - 0.35);
        l.pipe_run(line, count, (0.05, 0.25), floor + low, floor + low, false);
    }
    for _ in 0..l.some(0, 2) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.8);
        let (w, h) = (l.rng.range(0.4, 1.0), l.rng.range(0.25, 0.45));
        let z0 = l.rng.range(OVERHEAD_CLEAR_M, 2.3).min(top - h - 0.05);
        l.overhead_box(line, w, (z0, z0 + h), true, floor);
    }
    if l.rng.chance(0.6) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let z0 = l.rng.range(2.1, 2.4);
        let w = l.rng.range(0.3, 0.6);
        l.overhead_box(line, w, (z0, z0 + 0.08), true, floor);
    }
    for _ in 0..l.some(1, 3) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let under = l.rng.range(2.2, 2.5);
        let w = l.rng.range(0.15, 0.3);
        l.overhead_box(line, w, (under, top), false, floor);
    }
    l.ceiling(l.footprint(), top);
}

impl Layout {
    /// A standing tank, boiler or cylinder.
    pub(super) fn tank(&mut self, region: Aabb) {
        let radius = self.rng.range(0.3, 0.7);
        if let Some(r) = self.find_spot(region, [radius; 2], Some(0.0), 0.5) {
            let floor = self.max_height_under(&r);
            let top = floor + self.rng.range(1.2, FURNITURE_MAX_M);
            let area = Area::Disc {
                centre: r.centre,
                radius,
            };
            self.add_shape(area, Form::Flat(top), Layer::Solid, true);
            self.mark(LandmarkKind::Tank, &r, floor, top);
            self.reserve(r.aabb().expand(0.05), true);
        }
    }

    /// A pump or fan set: a plinth, a body, maybe a motor beside it.
    pub(super) fn machine(&mut self, region: Aabb) {
        let half = [self.rng.range(0.4, 0.7), self.rng.range(0.3, 0.5)];
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        let Some(r) = self.find_spot(region, half, Some(heading), 0.5) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let plinth = self.rng.range(0.1, 0.15);
        self.add_box(r, floor, plinth);
        let body = Rect2 {
            half: [
                half[0] * self.rng.range(0.5, 0.8),
                half[1] * self.rng.range(0.6, 0.9),
            ],
            ..r
        };
        let h = self.rng.range(0.3, 0.8);
        self.add_box(body, floor + plinth, h);
        self.reserve(r.aabb().expand(0.05), true);
    }

    /// A riser: a vertical pipe by a wall from the floor to the ceiling.
    pub(super) fn riser(&mut self, room: &Room, top: f64) {
        let d = self.rng.range(0.05, 0.2);
        if let Some((r, _)) = self.spot_on_wall(room, &[], (d, d, 0.05), 0.05) {
            let spec = WallSpec {
                thickness: 0.0,
                top,
                ceiling: true,
            };
            self.pillar_here(r.centre, d, spec);
        }
    }

    /// A round pillar of diameter `d` at `centre`, without the free-space
    /// check of [`Layout::pillar`].
    fn pillar_here(&mut self, centre: [f64; 2], d: f64, spec: WallSpec) {
        let r = Rect2::new(centre, [d / 2.0; 2], 0.0);
        let floor = self.height_at(centre);
        let area = Area::Disc {
            centre,
            radius: d / 2.0,
        };
        self.add_shape(area, Form::Flat(spec.top), Layer::Solid, !spec.ceiling);
        self.mark(LandmarkKind::Pillar { round: true }, &r, floor, spec.top);
        self.reserve(r.aabb().expand(0.05), true);
    }

    // ---- rails and the platform ------------------------------------------

    /// A guard rail along `a -> b` standing at `z`: posts every 1.2 m or less
    /// and two rails, at 0.5 and 1.0 m.
    pub(super) fn railing(&mut self, a: [f64; 2], b: [f64; 2], z: f64) {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < 0.3 {
            return;
        }
        let n = (len / 1.2).ceil() as usize;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let c = [lerp(a[0], b[0], t), lerp(a[1], b[1], t)];
            let post = Area::Disc {
                centre: c,
                radius: 0.025,
            };
            self.add_shape(post, Form::Flat(z + 1.0), Layer::Solid, true);
        }
        for h in [0.5, 0.98] {
            self.tubes.push(Tube {
                path: vec![[a[0], a[1], z + h], [b[0], b[1], z + h]],
                radius: 0.02,
                full: true,
                coarseness: band_factor(h),
            });
        }
        let r = Rect2::new(
            [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
            [len / 2.0, 0.025],
            (b[1] - a[1]).atan2(b[0] - a[0]),
        );
        self.mark(LandmarkKind::Railing, &r, z, z + 1.0);
    }

    /// A raised platform in a corner of `room`, reached by stairs and maybe
    /// a ramp, guard rails along its open edges, a machine on it.
    pub(super) fn platform(&mut self, room: &Room) -> bool {
        let a = room.inner;
        let [w, d] = a.size();
        let pw = self.rng.range(2.5, 4.5).min(0.45 * w);
        let pd = self.rng.range(2.0, 3.0).min(0.45 * d);
        if pw < 1.8 || pd < 1.6 {
            return false;
        }
        let z = self.rng.range(0.6, 1.2);
        let floor = self.ground.level;
        let (west, south) = (self.rng.chance(0.5), self.rng.chance(0.5));
        let (x0, x1) = if west {
            (a.min[0], a.min[0] + pw)
        } else {
            (a.max[0] - pw, a.max[0])
        };
        let (y0, y1) = if south {
            (a.min[1], a.min[1] + pd)
        } else {
            (a.max[1] - pd, a.max[1])
        };
        let plat = Aabb::new(x0, y0, x1, y1);
        // the open edges: at x = xe (facing the room along x), y = ye
        let (xe, ye) = (if west { x1 } else { x0 }, if south { y1 } else { y0 });
        let (y_wall, x_wall) = (if south { y0 } else { y1 }, if west { x0 } else { x1 });
        if !self.is_free_off_walls(&plat.expand(-0.05)) {
            return false;
        }
        let machine = Rect2::new(
            [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
            [0.3 * pw, 0.25 * pd],
            0.0,
        );
        self.level(Rect2::axis_aligned(plat), floor + z);
        // stairs down the x-facing edge, rising towards the platform
        let flight = self.flight(z);
        let run = f64::from(flight.0) * flight.2;
        let sw = self.rng.range(0.8, 1.0);
        let stairs = Way::Stairs {
            z_low: floor,
            flight,
        };
        let heading = if west { PI } else { 0.0 };
        let y_lo = y0.min(y1) + sw / 2.0 + 0.15;
        let y_hi = y0.max(y1) - sw / 2.0 - 0.15;
        let mut stair_span = None;
        if w - pw > run + 1.0 && y_hi > y_lo {
            let ys = self.rng.range(y_lo, y_hi);
            self.way_to_edge([xe, ys], heading, sw, stairs);
            stair_span = Some((ys - sw / 2.0, ys + sw / 2.0));
        }
        // maybe a ramp down the y-facing edge
        let mut ramp_span = None;
        let ramp_len = ramp_length(&mut self.rng, z, (8.0, 15.0), 0.6 * (d - pd));
        let rw = self.rng.range(1.0, 1.4);
        if self.rng.chance(0.4) && (z / ramp_len).atan() <= 20f64.to_radians() && pw > rw + 0.6 {
            let xr = self
                .rng
                .range(x0.min(x1) + rw / 2.0 + 0.2, x0.max(x1) - rw / 2.0 - 0.2);
            let heading = if south { -FRAC_PI_2 } else { FRAC_PI_2 };
            let ramp = Way::Ramp {
                len: ramp_len,
                z_low: floor,
                z_high: floor + z,
            };
            self.way_to_edge([xr, ye], heading, rw, ramp);
            ramp_span = Some((xr - rw / 2.0, xr + rw / 2.0));
        }
        if stair_span.is_none() && ramp_span.is_none() {
            // no way up: stairs along the y-facing edge instead
            let x_lo = x0.min(x1) + sw / 2.0 + 0.15;
            let x_hi = x0.max(x1) - sw / 2.0 - 0.15;
            if d - pd > run + 1.0 && x_hi > x_lo {
                let xs = self.rng.range(x_lo, x_hi);
                let heading = if south { -FRAC_PI_2 } else { FRAC_PI_2 };
                self.way_to_edge([xs, ye], heading, sw, stairs);
                ramp_span = Some((xs - sw / 2.0, xs + sw / 2.0));
            }
        }
        // guard rails 5 cm in from the open edges, broken for the way up
        let zr = floor + z;
        let inset_x = if west { -0.05 } else { 0.05 };
        let inset_y = if south { -0.05 } else { 0.05 };
        let (xa, xb) = (xe + inset_x, x_wall);
        let (ya, yb) = (ye + inset_y, y_wall);
        let mut x_edge = vec![(ya, yb)];
        if let Some((lo, hi)) = stair_span {
            x_edge = split_span((ya, yb), (lo, hi));
        }
        for (p, q) in x_edge {
            self.railing([xa, p], [xa, q], zr);
        }
        let mut y_edge = vec![(xa, xb)];
        if let Some((lo, hi)) = ramp_span {
            y_edge = split_span((xa, xb), (lo, hi));
        }
        for (p, q) in y_edge {
            self.railing([p, ya], [q, ya], zr);
        }
        let h = self.rng.range(0.4, 0.8);
        self.add_box(machine, zr, h);
        self.reserve_edges(&Rect2::axis_aligned(plat), 0.3);
        self.reserve(plat.expand(0.05), true);
        true
    }
}

/// `whole` without `cut` (both spans of one line): what is left either side.
fn split_span(whole: (f64, f64), cut: (f64, f64)) -> Vec<(f64, f64)> {
    let (lo, hi) = (whole.0.min(whole.1), whole.0.max(whole.1));
    let mut out = Vec::new();
    if cut.0 > lo {
        out.push((lo, cut.0.min(hi)));
    }
    if cut.1 < hi {
        out.push((cut.1.max(lo), hi));
    }
    out
}

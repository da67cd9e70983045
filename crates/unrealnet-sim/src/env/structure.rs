//! Structure: walls with doorways and lintels, the perimeter, ceilings and
//! pillars (m, world frame, z up).

use super::COARSE_SPACING_FACTOR;
use super::LandmarkKind;
use super::field::{Area, Form, Layer};
use super::geometry::{Aabb, Rect2};
use super::layout::{Door, Layout, WallSpec};
use super::sampling::Panel;

impl Layout {
    /// A doorway of random width 0.8-1.2 m centred somewhere in `lo..hi` (m
    /// along a wall), or none if that span is too short.
    pub(super) fn random_door(&mut self, lo: f64, hi: f64) -> Option<Door> {
        let width = self.rng.range(0.8, 1.2);
        if hi - lo < width + 0.4 {
            return None;
        }
        let at = self
            .rng
            .range(lo + 0.2 + width / 2.0, hi - 0.2 - width / 2.0);
        Some(Door { at, width })
    }

    /// A straight wall along its centreline `from -> to`, with doorways.
    pub(super) fn wall(&mut self, from: [f64; 2], to: [f64; 2], spec: WallSpec, doors: &[Door]) {
        let d = [to[0] - from[0], to[1] - from[1]];
        let len = d[0].hypot(d[1]);
        if len < 1e-6 {
            return;
        }
        let dir = [d[0] / len, d[1] / len];
        let mut doors = doors.to_vec();
        doors.sort_by(|a, b| a.at.total_cmp(&b.at));
        let mut start = 0.0;
        for door in doors {
            let (a, b) = (door.at - door.width / 2.0, door.at + door.width / 2.0);
            if a < start || b > len {
                continue;
            }
            self.wall_piece(from, dir, (start, a), spec);
            self.doorway(from, dir, door, spec);
            start = b;
        }
        self.wall_piece(from, dir, (start, len), spec);
    }

    fn wall_piece(&mut self, from: [f64; 2], dir: [f64; 2], (a, b): (f64, f64), spec: WallSpec) {
        if b - a < 0.02 {
            return;
        }
        let m = 0.5 * (a + b);
        let r = Rect2 {
            centre: [from[0] + dir[0] * m, from[1] + dir[1] * m],
            half: [0.5 * (b - a), 0.5 * spec.thickness],
            cos: dir[0],
            sin: dir[1],
        };
        let floor = self.height_at(r.centre);
        self.add_shape(
            Area::Rect(r),
            Form::Flat(spec.top),
            Layer::Solid,
            !spec.ceiling,
        );
        self.mark(LandmarkKind::Wall, &r, floor, spec.top);
        self.reserve(r.aabb().expand(0.05), true);
        if let Some(last) = self.reserved.last_mut() {
            last.wall = true;
        }
    }

    pub(super) fn doorway(&mut self, from: [f64; 2], dir: [f64; 2], door: Door, spec: WallSpec) {
        let gap = Rect2 {
            centre: [from[0] + dir[0] * door.at, from[1] + dir[1] * door.at],
            half: [0.5 * door.width, 0.5 * spec.thickness],
            cos: dir[0],
            sin: dir[1],
        };
        let floor = self.height_at(gap.centre);
        let head = if spec.ceiling {
            // a lintel 2.0-2.1 m above this floor, unless that leaves no wall
            (floor + self.rng.range(2.0, 2.1)).min(spec.top)
        } else {
            spec.top
        };
        self.mark(LandmarkKind::Doorway, &gap, floor, head);
        let passage = Rect2 {
            half: [gap.half[0], gap.half[1] + 0.8],
            ..gap
        };
        self.reserve(passage.aabb(), false);
        if spec.ceiling && head < spec.top - 0.05 {
            self.lintel(&gap, head, spec.top);
        }
    }

    /// The wall above a doorway: its underside and both faces.
    pub(super) fn lintel(&mut self, gap: &Rect2, head: f64, top: f64) {
        let [hu, hv] = gap.half;
        let corner = |u: f64, v: f64, z: f64| {
            let p = gap.world(u, v);
            [p[0], p[1], z]
        };
        let along = [2.0 * hu * gap.cos, 2.0 * hu * gap.sin, 0.0];
        let across = [-2.0 * hv * gap.sin, 2.0 * hv * gap.cos, 0.0];
        let up = [0.0, 0.0, top - head];
        let coarseness = COARSE_SPACING_FACTOR;
        self.panels.push(Panel {
            origin: corner(-hu, -hv, head),
            e1: along,
            e2: across,
            coarseness,
        });
        for v in [-hv, hv] {
            self.panels.push(Panel {
                origin: corner(-hu, v, head),
                e1: along,
                e2: up,
                coarseness,
            });
        }
    }

    /// Walls along the four sides of the footprint, inside it; doors per side
    /// (south, north, west, east), measured from the west / south end.
    pub(super) fn perimeter(&mut self, spec: WallSpec, doors: [Vec<Door>; 4]) {
        let (s, t) = (self.size, spec.thickness);
        let [south, north, west, east] = doors;
        self.wall([0.0, t / 2.0], [s, t / 2.0], spec, &south);
        self.wall([0.0, s - t / 2.0], [s, s - t / 2.0], spec, &north);
        self.wall([t / 2.0, t], [t / 2.0, s - t], spec, &west);
        self.wall([s - t / 2.0, t], [s - t / 2.0, s - t], spec, &east);
    }

    pub(super) fn ceiling(&mut self, area: Aabb, z: f64) {
        let [w, d] = area.size();
        self.panels.push(Panel {
            origin: [area.min[0], area.min[1], z],
            e1: [w, 0.0, 0.0],
            e2: [0.0, d, 0.0],
            coarseness: COARSE_SPACING_FACTOR,
        });
        self.mark(LandmarkKind::Ceiling, &Rect2::axis_aligned(area), z, z);
    }

    pub(super) fn pillar(
        &mut self,
        centre: [f64; 2],
        width: f64,
        round: bool,
        spec: WallSpec,
    ) -> bool {
        let r = Rect2::new(centre, [width / 2.0, width / 2.0], 0.0);
        if !self.is_free(&r.aabb().expand(0.3)) {
            return false;
        }
        let floor = self.height_at(centre);
        let area = if round {
            Area::Disc {
                centre,
                radius: width / 2.0,
            }
        } else {
            Area::Rect(r)
        };
        self.add_shape(area, Form::Flat(spec.top), Layer::Solid, !spec.ceiling);
        self.mark(LandmarkKind::Pillar { round }, &r, floor, spec.top);
        self.reserve(r.aabb().expand(0.05), true);
        true
    }
}

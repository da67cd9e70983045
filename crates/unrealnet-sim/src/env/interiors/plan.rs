//! The building shell of an interior: outer walls with doors, a floor plan
//! of rooms through doorways, door frames and open leaves, a ceiling with a
//! stairwell, and the rooms' uses.

use super::{DoorSpan, PlanWall, Room, Use};
use crate::env::COARSE_SPACING_FACTOR;
use crate::env::LandmarkKind;
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2, wrap_angle};
use crate::env::layout::{Door, Layout, WallSpec};
use crate::env::sampling::Panel;

impl Layout {
    /// A ceiling at `z` over `area` but for an opening `hole` (a stairwell),
    /// whose edges are the upper floor's slab, `slab` thick.
    pub(super) fn ceiling_around(&mut self, area: Aabb, hole: Option<Aabb>, z: f64, slab: f64) {
        let Some(h) = hole else {
            self.ceiling(area, z);
            return;
        };
        let h = Aabb::new(
            h.min[0].max(area.min[0]),
            h.min[1].max(area.min[1]),
            h.max[0].min(area.max[0]),
            h.max[1].min(area.max[1]),
        );
        let pieces = [
            Aabb::new(area.min[0], area.min[1], area.max[0], h.min[1]),
            Aabb::new(area.min[0], h.max[1], area.max[0], area.max[1]),
            Aabb::new(area.min[0], h.min[1], h.min[0], h.max[1]),
            Aabb::new(h.max[0], h.min[1], area.max[0], h.max[1]),
        ];
        for p in pieces {
            let [w, d] = p.size();
            if w > 0.01 && d > 0.01 {
                self.ceiling(p, z);
            }
        }
        let corners = [
            [h.min[0], h.min[1]],
            [h.max[0], h.min[1]],
            [h.max[0], h.max[1]],
            [h.min[0], h.max[1]],
        ];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            self.panels.push(Panel {
                origin: [a[0], a[1], z],
                e1: [b[0] - a[0], b[1] - a[1], 0.0],
                e2: [0.0, 0.0, slab],
                coarseness: COARSE_SPACING_FACTOR,
            });
        }
    }

    // ---- doors -----------------------------------------------------------

    /// Frames in the doorways marked since landmark `from`, and open leaves
    /// in a share `leaf_chance` of them, swung towards `towards` if given
    /// (into the building, for outer doors), else either way.
    fn door_fittings(&mut self, from: usize, leaf_chance: f64, towards: Option<[f64; 2]>) {
        let gaps: Vec<(Rect2, f64, f64)> = self.landmarks[from..]
            .iter()
            .filter(|l| l.kind == LandmarkKind::Doorway)
            .map(|l| {
                let r = Rect2::new(l.centre_xy, l.half_extent_xy, l.heading_rad);
                (r, l.z_min, l.z_max)
            })
            .collect();
        for (gap, floor, head) in gaps {
            let frame = self.rng.range(0.04, 0.06);
            let proud = self.rng.range(0.01, 0.02);
            let [hw, ht] = gap.half;
            for su in [-1.0, 1.0] {
                let jamb = Rect2::new(
                    gap.world(su * (hw - frame / 2.0), 0.0),
                    [frame / 2.0, ht + proud],
                    gap.heading(),
                );
                self.add_shape(Area::Rect(jamb), Form::Flat(head), Layer::Solid, false);
            }
            let outline = Rect2 {
                half: [hw, ht + proud],
                ..gap
            };
            self.mark(LandmarkKind::DoorFrame, &outline, floor, head);
            if !self.rng.chance(leaf_chance) {
                continue;
            }
            let side = match towards {
                Some(p) => {
                    if gap.local(p[0], p[1])[1] >= 0.0 {
                        1.0
                    } else {
                        -1.0
                    }
                }
                None => {
                    if self.rng.chance(0.5) {
                        1.0
                    } else {
                        -1.0
                    }
                }
            };
            let hinge_u = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
            let angle = self.rng.range(60f64, 100.0).to_radians();
            let len = 2.0 * (hw - frame) - 0.01;
            let hinge = [hinge_u * (hw - frame), side * (ht + proud)];
            // closed, the leaf would run from the hinge across the gap
            let dir = [-hinge_u * angle.cos(), side * angle.sin()];
            let centre = gap.world(hinge[0] + dir[0] * len / 2.0, hinge[1] + dir[1] * len / 2.0);
            let heading = wrap_angle(gap.heading() + dir[1].atan2(dir[0]));
            let leaf = Rect2::new(centre, [len / 2.0, 0.02], heading);
            let probe = Rect2 {
                half: [len / 2.0 - 0.03, 0.02],
                ..leaf
            };
            if self.max_height_under(&probe) > floor + 0.01 {
                continue; // a wall, a frame or another leaf in the way
            }
            let top = head - 0.01;
            self.add_shape(Area::Rect(leaf), Form::Flat(top), Layer::Solid, true);
            self.mark(LandmarkKind::DoorLeaf, &leaf, floor, top);
            self.reserve(leaf.aabb().expand(0.05), true);
        }
    }
}

/// Outer walls of `spec` round the footprint with `count` doors `width`
/// wide (sides drawn at random): the area inside and the doors' spans.
fn outer_walls(
    l: &mut Layout,
    spec: WallSpec,
    count: usize,
    width: (f64, f64),
) -> (Aabb, Vec<DoorSpan>) {
    let (s, t) = (l.size, spec.thickness);
    let mut doors: [Vec<Door>; 4] = Default::default();
    let mut spans = Vec::new();
    for _ in 0..count {
        let side = l.rng.below(4) as usize;
        let w = l.rng.range(width.0, width.1);
        // along the wall's own coordinate (see Layout::perimeter)
        let (lo, hi) = if side < 2 {
            (t, s - t)
        } else {
            (0.0, s - 2.0 * t)
        };
        if hi - lo < w + 0.8 {
            continue;
        }
        let at = l.rng.range(lo + 0.4 + w / 2.0, hi - 0.4 - w / 2.0);
        if doors[side]
            .iter()
            .any(|d| (d.at - at).abs() < (d.width + w) / 2.0 + 0.4)
        {
            continue;
        }
        doors[side].push(Door { at, width: w });
        let (along_x, faces, centre) = match side {
            0 => (true, (0.0, t), at),
            1 => (true, (s - t, s), at),
            2 => (false, (0.0, t), t + at),
            _ => (false, (s - t, s), t + at),
        };
        spans.push(DoorSpan {
            along_x,
            faces,
            span: (centre - w / 2.0, centre + w / 2.0),
        });
    }
    l.perimeter(spec, doors);
    (Aabb::new(t, t, s - t, s - t), spans)
}

/// Splits `area` (between the outer walls' faces) into rooms by walls
/// `t` thick, each with one door `door_width` wide, recursively, so that
/// every room can be reached: a region splits while longer than
/// `max_room`, else by `split_chance`, into rooms at least `min_room`
/// across, never with a new wall ending in a doorway of the walls round it
/// (`doors`: theirs).
fn floor_plan(
    l: &mut Layout,
    area: Aabb,
    t: f64,
    (min_room, max_room, split_chance): (f64, f64, f64),
    door_width: (f64, f64),
    mut doors: Vec<DoorSpan>,
) -> (Vec<Room>, Vec<PlanWall>) {
    const EPS: f64 = 1e-6;
    let room_of = |r: Aabb| Room {
        inner: r,
        exterior: [
            (r.min[1] - area.min[1]).abs() < EPS,
            (r.max[1] - area.max[1]).abs() < EPS,
            (r.min[0] - area.min[0]).abs() < EPS,
            (r.max[0] - area.max[0]).abs() < EPS,
        ],
    };
    let mut stack = vec![area];
    let (mut rooms, mut walls) = (Vec::new(), Vec::new());
    while let Some(r) = stack.pop() {
        let [w, d] = r.size();
        let fits = |len: f64| len >= 2.0 * min_room + t;
        let want = w.max(d) > max_room || l.rng.chance(split_chance);
        if !want || !(fits(w) || fits(d)) {
            rooms.push(room_of(r));
            continue;
        }
        // across the longer side where it can: a wall along y cuts x
        let cut_x = if w >= d { fits(w) } else { !fits(d) };
        let (k, o) = if cut_x { (0, 1) } else { (1, 0) };
        let mut cut = None;
        for _ in 0..20 {
            let c = l
                .rng
                .range(r.min[k] + min_room + t / 2.0, r.max[k] - min_room - t / 2.0);
            let m = t / 2.0 + 0.2;
            let blocked = doors.iter().any(|dd| {
                dd.along_x == cut_x
                    && ((dd.faces.1 - r.min[o]).abs() < EPS || (dd.faces.0 - r.max[o]).abs() < EPS)
                    && dd.span.0 - m < c
                    && c < dd.span.1 + m
            });
            if !blocked {
                cut = Some(c);
                break;
            }
        }
        let Some(c) = cut else {
            rooms.push(room_of(r));
            continue;
        };
        let span = r.max[o] - r.min[o];
        let width = l.rng.range(door_width.0, door_width.1).min(span - 0.6);
        let at = l.rng.range(0.3 + width / 2.0, span - 0.3 - width / 2.0);
        let mut from = [0.0; 2];
        from[k] = c;
        from[o] = r.min[o];
        let mut to = from;
        to[o] = r.max[o];
        walls.push(PlanWall {
            from,
            to,
            door: Door { at, width },
        });
        doors.push(DoorSpan {
            along_x: !cut_x,
            faces: (c - t / 2.0, c + t / 2.0),
            span: (r.min[o] + at - width / 2.0, r.min[o] + at + width / 2.0),
        });
        let (mut a, mut b) = (r, r);
        a.max[k] = c - t / 2.0;
        b.min[k] = c + t / 2.0;
        stack.push(a);
        stack.push(b);
    }
    (rooms, walls)
}

/// The building shell of an interior: outer walls with `outer_doors`, a
/// floor plan inside, door frames and open leaves; the rooms, largest
/// first.
pub(super) fn shell(
    l: &mut Layout,
    (outer, inner): (WallSpec, WallSpec),
    outer_doors: (usize, (f64, f64)),
    plan: (f64, f64, f64),
    door_width: (f64, f64),
    leaf_chance: f64,
) -> Vec<Room> {
    let first = l.landmarks.len();
    let (area, spans) = outer_walls(l, outer, outer_doors.0, outer_doors.1);
    let centre = [l.size / 2.0; 2];
    l.door_fittings(first, leaf_chance, Some(centre));
    let (mut rooms, walls) = floor_plan(l, area, inner.thickness, plan, door_width, spans);
    let first = l.landmarks.len();
    for w in &walls {
        l.wall(w.from, w.to, inner, &[w.door]);
    }
    l.door_fittings(first, leaf_chance, None);
    rooms.sort_by(|a, b| b.inner.area().total_cmp(&a.inner.area()));
    rooms
}

/// Uses for the rooms of an interior, largest first: `first` in order for
/// the largest ones, then `rest` in turn; the smallest takes `smallest` if
/// given and there are more rooms than `first`.
pub(super) fn room_uses(n: usize, first: &[Use], rest: &[Use], smallest: Option<Use>) -> Vec<Use> {
    let mut uses: Vec<Use> = (0..n)
        .map(|k| {
            if k < first.len() {
                first[k]
            } else {
                rest[(k - first.len()) % rest.len()]
            }
        })
        .collect();
    if let Some(u) = smallest
        && n > first.len()
    {
        uses[n - 1] = u;
    }
    uses
}

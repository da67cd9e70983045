//! Loose content on the floor: clear patches, slabs, heaps, boxes and box
//! stacks, pallets, pipes and pipe bundles, clutter, bricks and cables (m,
//! world frame, z up).

use super::LandmarkKind;
use super::field::{Area, Form, Layer, PALLET_HALF_M, PALLET_HEIGHT_M};
use super::geometry::{Aabb, Rect2, lerp};
use super::layout::{CABLE_STEP_M, Contents, Layout};
use super::sampling::Tube;
use std::f64::consts::{PI, TAU};

impl Layout {
    pub(super) fn furnish(&mut self, region: Aabb, c: Contents) {
        for _ in 0..c.clear_floors {
            self.clear_floor(region);
        }
        for _ in 0..c.heaps {
            self.heap(region);
        }
        for _ in 0..c.pallets {
            self.pallet(region);
        }
        for _ in 0..c.box_stacks {
            self.box_stack(region);
        }
        for _ in 0..c.pipes {
            self.pipe(region, (0.03, 0.15), (0.5, 2.5));
        }
        for _ in 0..c.clutter {
            self.clutter(region);
        }
    }

    /// A flat patch kept free of everything, on the (flat) floor.
    pub(super) fn clear_floor(&mut self, region: Aabb) {
        let [w, d] = region.size();
        let side = self.rng.range(1.2, 2.5).min(w.min(d) - 0.3);
        if side < 0.6 {
            return;
        }
        let half = [side / 2.0; 2];
        if let Some((r, _)) = self.find_spot_shrinking(region, half, Some(0.0), 0.1, 0.6 / side) {
            let z = self.height_at(r.centre);
            self.mark(LandmarkKind::ClearFloor, &r, z, z);
            self.reserve(r.aabb(), true);
        }
    }

    /// A concrete slab on uneven ground, kept clear: flat, its top 2-5 cm
    /// above the highest ground under it.
    pub(super) fn slab(&mut self, region: Aabb, side: (f64, f64)) {
        let half = [
            0.5 * self.rng.range(side.0, side.1),
            0.5 * self.rng.range(side.0, side.1),
        ];
        if let Some(r) = self.find_spot(region, half, Some(0.0), 0.3) {
            let z = self.max_height_under(&r) + self.rng.range(0.02, 0.05);
            self.add_shape(Area::Rect(r), Form::Flat(z), Layer::Ground, true);
            self.mark(LandmarkKind::ClearFloor, &r, z, z);
            self.reserve(r.aabb().expand(0.05), true);
        }
    }

    /// A heap of loose material 0.3-1.5 m high.
    pub(super) fn heap(&mut self, region: Aabb) {
        let height = self.rng.range(0.3, 1.5);
        let spread = self.rng.range(1.5, 2.4);
        let bound = height * spread * 1.2;
        let min_scale = 0.3 / height;
        let Some((r, scale)) =
            self.find_spot_shrinking(region, [bound, bound], Some(0.0), 0.2, min_scale)
        else {
            return;
        };
        let (height, radius, bound) = (height * scale, height * scale * spread, bound * scale);
        let z_base = self.min_height_under(&r) - 0.02;
        let wobble = [
            self.rng.range(0.0, 0.12),
            self.rng.range(0.0, TAU),
            self.rng.range(0.0, 0.08),
            self.rng.range(0.0, TAU),
        ];
        let texture = self.rng.range(0.005, 0.02);
        let form = Form::Heap {
            z_base,
            height,
            radius,
            wobble,
            texture,
        };
        let area = Area::Disc {
            centre: r.centre,
            radius: bound,
        };
        self.add_shape(area, form, Layer::Heap, true);
        let outline = Rect2::new(r.centre, [radius, radius], 0.0);
        self.mark(LandmarkKind::Heap, &outline, z_base, z_base + height);
        self.reserve(r.aabb(), true);
    }

    /// A box of `half` extents and height `h` with its underside at `z`.
    pub(super) fn add_box(&mut self, r: Rect2, z: f64, h: f64) {
        self.add_shape(Area::Rect(r), Form::Flat(z + h), Layer::Solid, true);
        self.mark(LandmarkKind::Box, &r, z, z + h);
    }

    /// Boxes stacked on `support` from height `z`, each within the one below,
    /// the stack at most `max_top` high; the first box fills `support` if
    /// `fill_first`.
    fn boxes_on(&mut self, support: Rect2, z: f64, layers: usize, fill_first: bool, max_top: f64) {
        let (mut support, mut z) = (support, z);
        for k in 0..layers {
            let h = self.rng.range(0.2, 0.7);
            if z + h > max_top {
                break;
            }
            let r = if k == 0 && fill_first {
                support
            } else {
                let half = [
                    support.half[0] * self.rng.range(0.55, 1.0),
                    support.half[1] * self.rng.range(0.55, 1.0),
                ];
                let off = [
                    self.rng.range(-1.0, 1.0) * (support.half[0] - half[0]),
                    self.rng.range(-1.0, 1.0) * (support.half[1] - half[1]),
                ];
                let heading = support.heading() + self.rng.range(-0.15, 0.15);
                Rect2::new(support.world(off[0], off[1]), half, heading)
            };
            self.add_box(r, z, h);
            (support, z) = (r, z + h);
        }
    }

    /// A stack of 1-3 boxes of random sizes, at most 1.8 m high.
    fn box_stack(&mut self, region: Aabb) {
        let half = [self.rng.range(0.15, 0.6), self.rng.range(0.15, 0.5)];
        let Some(r) = self.find_spot(region, half, None, 0.15) else {
            return;
        };
        let floor = self.max_height_under(&r);
        self.reserve(r.aabb().expand(0.05), true);
        let layers = 1 + self.rng.below(3) as usize;
        self.boxes_on(r, floor, layers, true, floor + 1.8);
    }

    /// A pallet somewhere in `region`.
    pub(super) fn pallet(&mut self, region: Aabb) {
        if let Some(r) = self.find_spot(region, PALLET_HALF_M, None, 0.15) {
            self.pallet_at(r);
        }
    }

    /// An EUR pallet (or a stack of 2-5 empty ones) at `r`, maybe loaded with
    /// boxes.
    pub(super) fn pallet_at(&mut self, r: Rect2) {
        let floor = self.max_height_under(&r);
        let stack = if self.rng.chance(0.3) {
            2 + self.rng.below(4)
        } else {
            1
        };
        for k in 0..stack {
            let z_base = floor + k as f64 * PALLET_HEIGHT_M;
            self.add_shape(Area::Rect(r), Form::Pallet { z_base }, Layer::Solid, true);
        }
        let top = floor + stack as f64 * PALLET_HEIGHT_M;
        self.mark(LandmarkKind::Pallet, &r, floor, top);
        self.reserve(r.aabb().expand(0.05), true);
        if stack == 1 && self.rng.chance(0.6) {
            let cargo = Rect2 {
                half: [0.55, 0.37],
                ..r
            };
            let layers = 1 + self.rng.below(2) as usize;
            self.boxes_on(cargo, top, layers, false, floor + 1.8);
        }
    }

    /// A straight pipe lying on the ground.
    pub(super) fn pipe(&mut self, region: Aabb, diameter: (f64, f64), length: (f64, f64)) {
        let d = self.rng.range(diameter.0, diameter.1);
        let len = self.rng.range(length.0, length.1);
        // shorter where there is no room for the whole length
        let spot = [1.0, 0.7, 0.5]
            .into_iter()
            .find_map(|k| self.find_spot(region, [k * len / 2.0, d / 2.0], None, 0.05));
        if let Some(r) = spot {
            let z = self.max_height_under(&r);
            self.add_pipe(&r, z, d);
            self.reserve(r.aabb().expand(0.02), true);
        }
    }

    /// A pipe of diameter `d` along the u axis of `r`, resting at height `z`.
    fn add_pipe(&mut self, r: &Rect2, z: f64, d: f64) {
        let c = z + d / 2.0;
        let (a, b) = (r.world(-r.half[0], 0.0), r.world(r.half[0], 0.0));
        self.tubes.push(Tube {
            path: vec![[a[0], a[1], c], [b[0], b[1], c]],
            radius: d / 2.0,
            full: false,
            coarseness: 1.0,
        });
        let outline = Rect2 {
            half: [r.half[0], d / 2.0],
            ..*r
        };
        self.mark(LandmarkKind::Pipe { diameter_m: d }, &outline, z, z + d);
    }

    /// 3-6 pipes side by side with a second layer in the grooves.
    pub(super) fn pipe_bundle(&mut self, region: Aabb, diameter: (f64, f64)) {
        let d = self.rng.range(diameter.0, diameter.1);
        let n = 3 + self.rng.below(4) as usize;
        let len = self.rng.range(2.0, 5.0).min(0.4 * self.size);
        let width = n as f64 * d / 2.0;
        let spot = [1.0, 0.7, 0.5]
            .into_iter()
            .find_map(|k| self.find_spot(region, [k * len / 2.0, width], None, 0.2));
        let Some(r) = spot else {
            return;
        };
        let z = self.max_height_under(&r);
        self.reserve(r.aabb().expand(0.05), true);
        for layer in 0..2 {
            let count = n - layer;
            for k in 0..count {
                let v = (k as f64 - 0.5 * (count as f64 - 1.0)) * d;
                let pipe = Rect2 {
                    centre: r.world(0.0, v),
                    ..r
                };
                self.add_pipe(&pipe, z + layer as f64 * d * 0.866, d);
            }
        }
    }

    /// One piece of low clutter: a brick, a pile of bricks, debris, a plank
    /// offcut or a short pipe.
    pub(super) fn clutter(&mut self, region: Aabb) {
        match self.rng.below(10) {
            0..=3 => {
                let heading = self.rng.range(-PI, PI);
                if let Some(r) = self.find_spot(region, BRICK_HALF_M, Some(heading), 0.03) {
                    self.small_block(r, BRICK_HEIGHT_M);
                }
            }
            4 | 5 => self.brick_pile(region),
            6 | 7 => {
                let half = [self.rng.range(0.01, 0.075), self.rng.range(0.01, 0.075)];
                let h = self.rng.range(0.02, 0.15);
                if let Some(r) = self.find_spot(region, half, None, 0.03) {
                    self.small_block(r, h);
                }
            }
            8 => {
                let half = [self.rng.range(0.15, 0.6), self.rng.range(0.025, 0.1)];
                let h = self.rng.range(0.02, 0.05);
                if let Some(r) = self.find_spot(region, half, None, 0.03) {
                    self.small_block(r, h);
                }
            }
            _ => self.pipe(region, (0.03, 0.12), (0.3, 1.2)),
        }
    }

    /// A small block of height `h` on the ground at `r`.
    pub(super) fn small_block(&mut self, r: Rect2, h: f64) {
        let z = self.max_height_under(&r);
        self.add_shape(Area::Rect(r), Form::Flat(z + h), Layer::Solid, true);
        self.mark(LandmarkKind::Clutter, &r, z, z + h);
        self.reserve(r.aabb().expand(0.01), true);
    }

    /// 3-8 bricks dropped in a small area, lying on each other where they
    /// overlap.
    fn brick_pile(&mut self, region: Aabb) {
        let half = [self.rng.range(0.2, 0.4), self.rng.range(0.15, 0.3)];
        let Some(pile) = self.find_spot(region, half, None, 0.05) else {
            return;
        };
        self.reserve(pile.aabb().expand(0.02), true);
        for _ in 0..3 + self.rng.below(6) {
            let (u, v) = (
                self.rng.range(-1.0, 1.0) * (half[0] - BRICK_HALF_M[0]).max(0.0),
                self.rng.range(-1.0, 1.0) * (half[1] - BRICK_HALF_M[0]).max(0.0),
            );
            let heading = self.rng.range(-PI, PI);
            let brick = Rect2::new(pile.world(u, v), BRICK_HALF_M, heading);
            let z = self.max_height_under(&brick);
            self.add_shape(
                Area::Rect(brick),
                Form::Flat(z + BRICK_HEIGHT_M),
                Layer::Solid,
                true,
            );
            self.mark(LandmarkKind::Clutter, &brick, z, z + BRICK_HEIGHT_M);
        }
    }

    /// `count` loose cables in `region`.
    pub(super) fn cables(&mut self, region: Aabb, count: usize) {
        for _ in 0..count {
            self.cable(region);
        }
    }

    /// A loose cable, 1-3 cm thick, along a smooth random curve on the floor
    /// from a free start point until it has its length or meets an obstacle,
    /// an edge or the region's border.
    pub(super) fn cable(&mut self, region: Aabb) {
        let d = self.rng.range(0.01, 0.03);
        let r = d / 2.0;
        let target = self.rng.range(2.0, 12.0).min(0.8 * self.size);
        let inner = region.expand(-0.05);
        for _ in 0..20 {
            let start = [
                self.rng.range(inner.min[0], inner.max[0]),
                self.rng.range(inner.min[1], inner.max[1]),
            ];
            if !self.cable_free(start, r) {
                continue;
            }
            let path = self.cable_path(start, r, target, inner);
            if path.len() >= 20 {
                self.add_cable(path, d);
                return;
            }
        }
    }

    fn cable_path(&mut self, start: [f64; 2], r: f64, target: f64, inner: Aabb) -> Vec<[f64; 3]> {
        let mut heading = self.rng.range(-PI, PI);
        let mut curvature = 0.0;
        let mut floor = self.height_at(start);
        let mut path = vec![[start[0], start[1], self.cable_rest(start, floor, r)]];
        let steps = (target / CABLE_STEP_M) as usize;
        for _ in 0..steps {
            // curvature (1/m) follows an Ornstein-Uhlenbeck walk: smooth bends
            curvature = (0.92 * curvature + 0.6 * self.rng.normal()).clamp(-3.0, 3.0);
            heading += curvature * CABLE_STEP_M;
            let [x, y, _] = path[path.len() - 1];
            let p = [
                x + CABLE_STEP_M * heading.cos(),
                y + CABLE_STEP_M * heading.sin(),
            ];
            if !inner.contains(p) || !self.cable_free(p, r) {
                break;
            }
            let floor_p = self.height_at(p);
            if (floor_p - floor).abs() > 0.02 {
                break; // an edge: cables here do not hang over drops
            }
            floor = floor_p;
            path.push([p[0], p[1], self.cable_rest(p, floor, r)]);
        }
        path
    }

    /// Height of the centre of a cable of radius `r` at `p`: on the floor, or
    /// on top of an earlier cable it crosses.
    fn cable_rest(&self, p: [f64; 2], floor: f64, r: f64) -> f64 {
        let mut z = floor + r;
        for tube in &self.tubes {
            let reach = r + tube.radius;
            for seg in tube.path.windows(2) {
                let (a, b) = (seg[0], seg[1]);
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy)
                    / (dx * dx + dy * dy).max(1e-12))
                .clamp(0.0, 1.0);
                let d = (a[0] + t * dx - p[0]).hypot(a[1] + t * dy - p[1]);
                if d < reach {
                    z = z.max(lerp(a[2], b[2], t) + (reach * reach - d * d).sqrt());
                }
            }
        }
        z
    }

    fn add_cable(&mut self, path: Vec<[f64; 3]>, d: f64) {
        let r = d / 2.0;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &path {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let outline = Rect2::axis_aligned(Aabb::new(lo[0], lo[1], hi[0], hi[1]).expand(r));
        self.tubes.push(Tube {
            path: path.clone(),
            radius: r,
            full: false,
            coarseness: 1.0,
        });
        let kind = LandmarkKind::Cable {
            diameter_m: d,
            path,
        };
        self.mark(kind, &outline, lo[2] - r, hi[2] + r);
    }
}

const BRICK_HALF_M: [f64; 2] = [0.1075, 0.05125];
const BRICK_HEIGHT_M: f64 = 0.065;

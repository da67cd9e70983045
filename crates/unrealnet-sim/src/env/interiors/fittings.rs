//! Fittings and furniture against the walls (wall-mounted items, cabinets,
//! sofas, beds, bathroom and kitchen fittings, workbenches) and small
//! things on the floor (bins, bags, toys, floor lamps).

use super::{FACES_ALL, FACES_FRONT, FURNITURE_MAX_M, Room, WALL_GAP_M};
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::Layout;
use crate::env::{LandmarkKind, MountedItem};

impl Layout {
    /// Something fixed to a wall at `r` (the back at -v), `z0` to `z1` above
    /// the building's floor (the ground level).
    pub(super) fn wall_item(&mut self, r: Rect2, z0: f64, z1: f64, item: MountedItem) {
        let floor = self.ground.level;
        self.hover_box(&r, floor + z0, floor + z1, FACES_FRONT, floor);
        self.mark(
            LandmarkKind::WallMounted { item },
            &r,
            floor + z0,
            floor + z1,
        );
    }

    /// A fitting of `item`'s usual size and height on a free stretch of
    /// `room`'s walls (`sides`, any if empty).
    pub(super) fn wall_fixture(
        &mut self,
        room: &Room,
        sides: &[usize],
        item: MountedItem,
    ) -> Option<Rect2> {
        let r = |l: &mut Layout, a: f64, b: f64| l.rng.range(a, b);
        let (len, depth, gap, z0, z1) = match item {
            MountedItem::Radiator => {
                let z0 = r(self, 0.1, 0.2);
                let z1 = z0 + r(self, 0.4, 0.7);
                (r(self, 0.6, 1.6), r(self, 0.08, 0.12), 0.04, z0, z1)
            }
            MountedItem::Cabinet => {
                let z0 = r(self, 1.4, 1.55);
                (
                    r(self, 0.6, 1.2),
                    r(self, 0.3, 0.36),
                    0.005,
                    z0,
                    r(self, 1.9, 2.0),
                )
            }
            MountedItem::Box => {
                let z0 = r(self, 0.8, 1.6);
                let z1 = (z0 + r(self, 0.25, 0.6)).min(FURNITURE_MAX_M);
                (r(self, 0.25, 0.6), r(self, 0.1, 0.25), 0.0, z0, z1)
            }
            MountedItem::Shelf => {
                let z0 = r(self, 1.0, 1.7);
                (
                    r(self, 0.6, 1.2),
                    r(self, 0.2, 0.3),
                    0.0,
                    z0,
                    z0 + r(self, 0.02, 0.03),
                )
            }
            MountedItem::Basin => {
                let z0 = r(self, 0.66, 0.72);
                (
                    r(self, 0.45, 0.6),
                    r(self, 0.4, 0.5),
                    0.0,
                    z0,
                    r(self, 0.82, 0.88),
                )
            }
            MountedItem::Board => {
                let z0 = r(self, 0.9, 1.05);
                (
                    r(self, 0.9, 2.0),
                    r(self, 0.02, 0.03),
                    0.0,
                    z0,
                    r(self, 1.8, 2.0),
                )
            }
            MountedItem::Coats => {
                let z0 = r(self, 0.9, 1.1);
                (
                    r(self, 0.6, 1.2),
                    r(self, 0.3, 0.4),
                    0.0,
                    z0,
                    r(self, 1.65, 1.8),
                )
            }
            MountedItem::Toilet => {
                let z0 = r(self, 0.2, 0.25);
                (
                    r(self, 0.36, 0.4),
                    r(self, 0.5, 0.56),
                    0.0,
                    z0,
                    r(self, 0.4, 0.43),
                )
            }
        };
        let (rect, _) = self.spot_on_wall(room, sides, (len, depth, gap), 0.05)?;
        self.wall_item(rect, z0, z1, item);
        self.reserve(rect.aabb(), item != MountedItem::Board);
        Some(rect)
    }

    /// A solid piece of furniture (cabinet, wardrobe, counter, fridge,
    /// machine) on a free stretch of `room`'s walls, `len` along the wall,
    /// `depth` deep and `height` high, keeping `margin` clear around it.
    pub(super) fn wall_block(
        &mut self,
        room: &Room,
        (len, depth, height): (f64, f64, f64),
        margin: f64,
    ) -> Option<Rect2> {
        let (r, _) = self.spot_on_wall(room, &[], (len, depth, WALL_GAP_M), margin)?;
        let floor = self.max_height_under(&r);
        self.add_box(r, floor, height);
        self.reserve(r.aabb().expand(0.02), true);
        Some(r)
    }

    /// A sofa (or an armchair) `len` long against a wall: a seat, a back, arms.
    pub(super) fn sofa(&mut self, room: &Room, len: f64) -> Option<Rect2> {
        let depth = self.rng.range(0.8, 0.95);
        let (r, _) = self.spot_on_wall(room, &[], (len, depth, WALL_GAP_M), 0.1)?;
        let floor = self.max_height_under(&r);
        let [hu, hv] = r.half;
        let back = self.rng.range(0.15, 0.22);
        let arm = self.rng.range(0.12, 0.2);
        let seat = self.rng.range(0.4, 0.46);
        self.add_box(r, floor, seat);
        let b = Rect2::new(
            r.world(0.0, -hv + back / 2.0),
            [hu, back / 2.0],
            r.heading(),
        );
        let back_top = self.rng.range(0.78, 0.9);
        self.add_box(b, floor, back_top);
        let arm_top = self.rng.range(0.55, 0.65);
        for su in [-1.0, 1.0] {
            let a = Rect2::new(
                r.world(su * (hu - arm / 2.0), 0.0),
                [arm / 2.0, hv],
                r.heading(),
            );
            self.add_box(a, floor, arm_top);
        }
        self.reserve(r.aabb().expand(0.02), true);
        Some(r)
    }

    /// A sofa with a coffee table on a rug in front of it.
    pub(super) fn sofa_set(&mut self, room: &Room) {
        let len = self.rng.range(1.6, 2.4);
        let Some(sofa) = self.sofa(room, len) else {
            return;
        };
        let (hu, hv) = (
            self.rng.range(0.4, 0.6).min(0.35 * len),
            self.rng.range(0.25, 0.35),
        );
        let off = sofa.half[1] + self.rng.range(0.35, 0.5) + hv;
        let table = Rect2::new(sofa.world(0.0, off), [hu, hv], sofa.heading());
        let rug = Rect2 {
            half: [hu + 0.4, hv + 0.35],
            ..table
        };
        if !self.is_free(&rug.aabb().expand(0.05)) {
            return;
        }
        let floor = self.max_height_under(&rug);
        let z = floor + self.rng.range(0.008, 0.015);
        self.add_shape(Area::Rect(rug), Form::Flat(z), Layer::Solid, true);
        self.mark(LandmarkKind::Clutter, &rug, floor, z);
        self.reserve(rug.aabb().expand(0.05), true);
        let top = self.rng.range(0.38, 0.46);
        let th = self.rng.range(0.03, 0.05);
        self.table(table, top, th, 0.04);
    }

    /// A TV on a low sideboard against a wall.
    pub(super) fn tv_sideboard(&mut self, room: &Room) {
        let len = self.rng.range(1.2, 2.0);
        let dims = (len, self.rng.range(0.4, 0.5), self.rng.range(0.45, 0.6));
        let Some(r) = self.wall_block(room, dims, 0.3) else {
            return;
        };
        let floor = self.height_at(r.centre);
        let z = floor + dims.2;
        let (tw, th) = (
            self.rng.range(0.45, 0.7).min(r.half[0]),
            self.rng.range(0.55, 0.8),
        );
        let stand = Rect2::new(r.world(0.0, -0.05), [0.15, 0.1], r.heading());
        self.thing_on(stand, z, 0.08, floor);
        let screen = Rect2::new(r.world(0.0, -0.08), [tw, 0.025], r.heading());
        self.thing_on(
            screen,
            z + 0.08,
            th.min(floor + FURNITURE_MAX_M - z - 0.08),
            floor,
        );
    }

    /// A bed on legs, its head against a wall, with bedside tables.
    pub(super) fn bed(&mut self, room: &Room) {
        let width = if self.rng.chance(0.5) {
            self.rng.range(0.9, 1.0)
        } else {
            self.rng.range(1.4, 1.8)
        };
        let length = self.rng.range(2.0, 2.1);
        let Some((r, _)) = self.spot_on_wall(room, &[], (width, length, WALL_GAP_M), 0.3) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let under = floor + self.rng.range(0.15, 0.35);
        let top = floor + self.rng.range(0.45, 0.6);
        self.legs(&r, 0.05, under);
        self.hover_box(&r, under, top, FACES_ALL, floor);
        self.mark(LandmarkKind::Bed { underside_m: under }, &r, floor, top);
        let head = Rect2::new(
            r.world(0.0, -r.half[1] + 0.03),
            [r.half[0], 0.03],
            r.heading(),
        );
        let head_top = self.rng.range(0.9, 1.1);
        self.add_box(head, floor, head_top);
        self.reserve(r.aabb().expand(0.02), true);
        for su in [-1.0, 1.0] {
            if !self.rng.chance(0.7) {
                continue;
            }
            let c = r.world(su * (r.half[0] + 0.05 + 0.22), -r.half[1] + 0.21);
            let side = Rect2::new(c, [0.22, 0.2], r.heading());
            if self.is_free_off_walls(&side.aabb().expand(0.01)) {
                let h = self.rng.range(0.45, 0.6);
                self.add_box(side, floor, h);
                self.reserve(side.aabb().expand(0.01), true);
            }
        }
    }

    /// A bath against a wall: a rim round a hollow.
    pub(super) fn bathtub(&mut self, room: &Room) {
        let dims = (
            self.rng.range(1.5, 1.8),
            self.rng.range(0.7, 0.8),
            WALL_GAP_M,
        );
        let Some((r, _)) = self.spot_on_wall(room, &[], dims, 0.05) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let rim_top = floor + self.rng.range(0.55, 0.6);
        let [hu, hv] = r.half;
        let rim = 0.06;
        for (u, v, a, b) in [
            (0.0, -hv + rim / 2.0, hu, rim / 2.0),
            (0.0, hv - rim / 2.0, hu, rim / 2.0),
            (-hu + rim / 2.0, 0.0, rim / 2.0, hv),
            (hu - rim / 2.0, 0.0, rim / 2.0, hv),
        ] {
            let piece = Rect2::new(r.world(u, v), [a, b], r.heading());
            self.add_shape(Area::Rect(piece), Form::Flat(rim_top), Layer::Solid, true);
        }
        let bottom = Rect2 {
            half: [hu - rim, hv - rim],
            ..r
        };
        self.add_shape(
            Area::Rect(bottom),
            Form::Flat(floor + 0.12),
            Layer::Solid,
            true,
        );
        self.mark(LandmarkKind::Box, &r, floor, rim_top);
        self.reserve(r.aabb().expand(0.02), true);
    }

    /// A floor-standing toilet: a cistern against the wall, a bowl.
    pub(super) fn toilet(&mut self, room: &Room) {
        let Some((r, _)) = self.spot_on_wall(room, &[], (0.4, 0.68, WALL_GAP_M), 0.15) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let cistern = Rect2::new(r.world(0.0, -r.half[1] + 0.09), [0.2, 0.09], r.heading());
        let h = self.rng.range(0.78, 0.85);
        self.add_box(cistern, floor, h);
        let bowl = Rect2::new(r.world(0.0, 0.09), [0.18, r.half[1] - 0.09], r.heading());
        let h = self.rng.range(0.38, 0.42);
        self.add_box(bowl, floor, h);
        self.reserve(r.aabb().expand(0.02), true);
    }

    /// A kitchen run against a wall: base units with a worktop, wall
    /// cabinets above.
    pub(super) fn kitchen_run(&mut self, room: &Room) {
        let len = self.rng.range(1.8, 3.6);
        let h = self.rng.range(0.88, 0.92);
        let fitted = [1.0, 0.75, 0.55]
            .into_iter()
            .find_map(|k| self.wall_block(room, (k * len, 0.6, h), 0.3));
        let Some(r) = fitted else {
            return;
        };
        let z0 = self.rng.range(1.45, 1.55);
        let z1 = self.rng.range(1.9, 2.0);
        let units = 1 + (r.half[0] / 0.6) as usize;
        let pitch = 2.0 * r.half[0] / units as f64;
        for k in 0..units {
            if !self.rng.chance(0.75) {
                continue;
            }
            let u = -r.half[0] + (k as f64 + 0.5) * pitch;
            let c = r.world(u, -r.half[1] + 0.165 - WALL_GAP_M / 2.0);
            let cab = Rect2::new(c, [pitch / 2.0 - 0.005, 0.165], r.heading());
            self.wall_item(cab, z0, z1, MountedItem::Cabinet);
        }
    }

    /// A workbench against a wall: a top on legs, a shelf under it, tools
    /// on it, a tool board on the wall above.
    pub(super) fn workbench(&mut self, room: &Room) -> bool {
        let (len, depth) = (self.rng.range(1.5, 2.5), self.rng.range(0.7, 0.8));
        let spot = [1.0, 0.7, 0.5]
            .into_iter()
            .find_map(|k| self.spot_on_wall(room, &[], (k * len, depth, WALL_GAP_M), 0.3));
        let Some((r, _)) = spot else {
            return false;
        };
        self.reserve(r.aabb().expand(0.02), true);
        let top = self.rng.range(0.85, 0.92);
        let th = self.rng.range(0.04, 0.06);
        let z = self.table(r, top, th, 0.06);
        let floor = self.height_at(r.centre);
        if self.rng.chance(0.7) {
            let shelf = Rect2 {
                half: [r.half[0] - 0.09, r.half[1] - 0.09],
                ..r
            };
            let zs = floor + self.rng.range(0.15, 0.25);
            self.hover_box(&shelf, zs - 0.02, zs, FACES_ALL, floor);
            let kind = LandmarkKind::Shelf {
                board_tops_m: vec![zs],
                board_thickness_m: 0.02,
            };
            self.mark(kind, &shelf, floor, zs);
            if self.rng.chance(0.6) {
                let b = Rect2::new(
                    shelf.world(self.rng.range(-0.3, 0.3) * shelf.half[0], 0.0),
                    [0.25, 0.2],
                    r.heading(),
                );
                let h = self.rng.range(0.1, 0.3);
                self.thing_on(b, zs, h, floor);
            }
        }
        for _ in 0..self.some(1, 3) {
            let (a, b) = (self.rng.range(0.08, 0.3), self.rng.range(0.08, 0.2));
            let u = self.rng.range(-1.0, 1.0) * (r.half[0] - a);
            let v = self.rng.range(-1.0, 1.0) * (r.half[1] - b);
            let t = Rect2::new(
                r.world(u, v),
                [a, b],
                r.heading() + self.rng.range(-0.3, 0.3),
            );
            let h = self.rng.range(0.05, 0.3);
            self.thing_on(t, z, h, floor);
        }
        if self.rng.chance(0.7) {
            let board = Rect2::new(
                r.world(0.0, -r.half[1] - WALL_GAP_M + 0.0125),
                [r.half[0] * 0.9, 0.0125],
                r.heading(),
            );
            let z1 = self.rng.range(1.8, 2.0);
            self.wall_item(board, top + 0.15, z1, MountedItem::Board);
        }
        true
    }

    /// A small round thing on the floor (bin, plant pot, bucket).
    fn small_disc(&mut self, region: Aabb, radius: f64, h: f64) {
        if let Some(r) = self.find_spot(region, [radius; 2], Some(0.0), 0.05) {
            let floor = self.max_height_under(&r);
            let area = Area::Disc {
                centre: r.centre,
                radius,
            };
            self.add_shape(area, Form::Flat(floor + h), Layer::Solid, true);
            self.mark(LandmarkKind::Clutter, &r, floor, floor + h);
            self.reserve(r.aabb().expand(0.02), true);
        }
    }

    /// One piece of what lies about in rooms in use: a bin, a bag, a box,
    /// shoes, a toy, a plant pot, a pile of paper, a floor lamp.
    pub(super) fn room_clutter(&mut self, region: Aabb) {
        let block = |l: &mut Layout, a: (f64, f64), b: (f64, f64), h: (f64, f64)| {
            let half = [l.rng.range(a.0, a.1), l.rng.range(b.0, b.1)];
            let h = l.rng.range(h.0, h.1);
            if let Some(r) = l.find_spot(region, half, None, 0.05) {
                l.small_block(r, h);
            }
        };
        match self.rng.below(8) {
            0 => {
                let (r, h) = (self.rng.range(0.12, 0.18), self.rng.range(0.3, 0.4));
                self.small_disc(region, r, h);
            }
            1 => block(self, (0.15, 0.25), (0.1, 0.15), (0.3, 0.45)),
            2 => block(self, (0.15, 0.3), (0.12, 0.25), (0.15, 0.45)),
            3 => block(self, (0.13, 0.16), (0.09, 0.12), (0.08, 0.12)),
            4 => block(self, (0.03, 0.1), (0.03, 0.1), (0.03, 0.12)),
            5 => {
                let (r, h) = (self.rng.range(0.12, 0.25), self.rng.range(0.25, 0.5));
                self.small_disc(region, r, h);
            }
            6 => block(self, (0.1, 0.2), (0.08, 0.15), (0.05, 0.2)),
            _ => self.floor_lamp(region),
        }
    }

    /// A floor lamp: a base, a thin pole, a shade.
    pub(super) fn floor_lamp(&mut self, region: Aabb) {
        let Some(r) = self.find_spot(region, [0.2; 2], Some(0.0), 0.1) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let top = floor + self.rng.range(1.5, 1.7);
        let base = Area::Disc {
            centre: r.centre,
            radius: 0.14,
        };
        self.add_shape(base, Form::Flat(floor + 0.03), Layer::Solid, true);
        let pole = Area::Disc {
            centre: r.centre,
            radius: 0.013,
        };
        self.add_shape(pole, Form::Flat(top - 0.2), Layer::Solid, false);
        let shade = Rect2::new(r.centre, [0.17; 2], 0.0);
        self.hover_box(&shade, top - 0.25, top, FACES_ALL, floor);
        self.mark(LandmarkKind::Clutter, &r, floor, top);
        self.reserve(r.aabb(), true);
    }
}

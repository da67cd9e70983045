//! Free-standing furniture: tables on legs, chairs, shelving, desks and
//! blocks of desks, tables with chairs (m above the floor under them).

use super::{FACE_BOTTOM, FACES_ALL, FURNITURE_MAX_M, Room, WALL_GAP_M};
use crate::env::LandmarkKind;
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::Layout;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

impl Layout {
    /// Legs `leg` square at the corners of `r`, set in by 3 cm, from the floor
    /// up to `z` (hidden under what they carry).
    pub(super) fn legs(&mut self, r: &Rect2, leg: f64, z: f64) {
        let [hu, hv] = r.half;
        let inset = 0.03 + leg / 2.0;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            let c = r.world(su * (hu - inset), sv * (hv - inset));
            let foot = Rect2::new(c, [leg / 2.0; 2], r.heading());
            self.add_shape(Area::Rect(foot), Form::Flat(z), Layer::Solid, false);
        }
    }

    /// A table (desk, workbench) over `r`: a top `thickness` thick whose
    /// surface is `top` above the floor, on four legs `leg` square, free
    /// floor under it. Returns the surface's height.
    pub(super) fn table(&mut self, r: Rect2, top: f64, thickness: f64, leg: f64) -> f64 {
        let floor = self.max_height_under(&r);
        let (z_top, under) = (floor + top, floor + top - thickness);
        self.legs(&r, leg, under);
        self.hover_box(&r, under, z_top, FACES_ALL, floor);
        let kind = LandmarkKind::Table {
            top_thickness_m: thickness,
        };
        self.mark(kind, &r, floor, z_top);
        z_top
    }

    /// A small thing (monitor, toolbox, lamp) standing on a surface at `z`.
    pub(super) fn thing_on(&mut self, r: Rect2, z: f64, h: f64, floor: f64) {
        self.hover_box(&r, z, z + h, FACES_ALL & !FACE_BOTTOM, floor);
        self.mark(LandmarkKind::Box, &r, z, z + h);
    }

    /// A chair at `centre` facing `heading`: four legs, or an office chair's
    /// five-armed base and column; a seat, a backrest.
    pub(super) fn chair(&mut self, centre: [f64; 2], heading: f64, office: bool) {
        let w = self.rng.range(0.42, 0.5);
        let seat = self.rng.range(0.43, 0.5);
        let th = if office {
            self.rng.range(0.06, 0.09)
        } else {
            self.rng.range(0.03, 0.05)
        };
        let back_top = self.rng.range(0.8, if office { 1.05 } else { 0.95 });
        let r = Rect2::new(centre, [w / 2.0; 2], heading);
        let floor = self.max_height_under(&r);
        let under = floor + seat - th;
        if office {
            let spin = self.rng.range(0.0, TAU);
            for k in 0..5 {
                let a = spin + f64::from(k) * TAU / 5.0;
                let c = [centre[0] + 0.15 * a.cos(), centre[1] + 0.15 * a.sin()];
                let arm = Rect2::new(c, [0.15, 0.025], a);
                self.add_shape(
                    Area::Rect(arm),
                    Form::Flat(floor + 0.07),
                    Layer::Solid,
                    true,
                );
            }
            let column = Area::Disc {
                centre,
                radius: 0.03,
            };
            self.add_shape(column, Form::Flat(under), Layer::Solid, false);
        } else {
            self.legs(
                &Rect2 {
                    half: [w / 2.0 - 0.01; 2],
                    ..r
                },
                0.03,
                under,
            );
        }
        self.hover_box(&r, under, floor + seat, FACES_ALL, floor);
        let back = Rect2::new(r.world(-w / 2.0 + 0.025, 0.0), [0.025, 0.45 * w], heading);
        let back_foot = floor + seat + if office { 0.08 } else { 0.0 };
        self.hover_box(&back, back_foot, floor + back_top, FACES_ALL, floor);
        self.mark(
            LandmarkKind::Chair { seat_m: seat },
            &r,
            floor,
            floor + back_top,
        );
    }

    /// Shelving over `r` (u along it, v its depth, the back at -v): `boards`
    /// boards, the lowest one's surface `lowest` and the top one's `height`
    /// above the floor, on four posts or (`cased`) between side panels with a
    /// back; things on the boards; free floor under the lowest board.
    pub(super) fn shelving(
        &mut self,
        r: Rect2,
        height: f64,
        boards: usize,
        lowest: f64,
        cased: bool,
    ) {
        let floor = self.max_height_under(&r);
        let [hu, hv] = r.half;
        let h = r.heading();
        let th = self.rng.range(0.018, 0.03);
        let inner = if cased {
            for su in [-1.0, 1.0] {
                let side = Rect2::new(r.world(su * (hu - 0.01), 0.0), [0.01, hv], h);
                self.add_shape(
                    Area::Rect(side),
                    Form::Flat(floor + height),
                    Layer::Solid,
                    true,
                );
            }
            let back = Rect2::new(r.world(0.0, -hv + 0.01), [hu, 0.01], h);
            self.add_shape(
                Area::Rect(back),
                Form::Flat(floor + height),
                Layer::Solid,
                true,
            );
            Rect2::new(r.world(0.0, 0.01), [hu - 0.02, hv - 0.01], h)
        } else {
            let post = self.rng.range(0.03, 0.04);
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let c = r.world(su * (hu - post / 2.0), sv * (hv - post / 2.0));
                let p = Rect2::new(c, [post / 2.0; 2], h);
                self.add_shape(
                    Area::Rect(p),
                    Form::Flat(floor + height),
                    Layer::Solid,
                    true,
                );
            }
            r
        };
        let boards = boards.max(1);
        let tops: Vec<f64> = (0..boards)
            .map(|k| {
                if boards == 1 {
                    floor + lowest
                } else {
                    floor + lowest + (height - lowest) * k as f64 / (boards - 1) as f64
                }
            })
            .collect();
        for &z in &tops {
            self.hover_box(&inner, z - th, z, FACES_ALL, floor);
        }
        // boxes, files and books, pushed to the back
        for k in 0..boards {
            let room_above = if k + 1 < boards {
                tops[k + 1] - th - tops[k] - 0.03
            } else {
                (floor + FURNITURE_MAX_M - tops[k]).min(0.35)
            };
            if room_above < 0.08 {
                continue;
            }
            let mut u = -inner.half[0] + 0.02;
            loop {
                let len = self.rng.range(0.08, 0.45);
                if u + len > inner.half[0] - 0.02 {
                    break;
                }
                if self.rng.chance(0.7) {
                    let depth = 2.0 * inner.half[1] * self.rng.range(0.6, 0.95);
                    let hh = self.rng.range(0.06, room_above.min(0.4));
                    let c = inner.world(u + len / 2.0, -inner.half[1] + depth / 2.0);
                    let item = Rect2::new(c, [len / 2.0, depth / 2.0], h);
                    self.thing_on(item, tops[k], hh, floor);
                }
                u += len + self.rng.range(0.0, 0.1);
            }
        }
        let kind = LandmarkKind::Shelf {
            board_tops_m: tops,
            board_thickness_m: th,
        };
        self.mark(kind, &r, floor, floor + height);
    }

    /// A desk against a wall with a chair in front of it, maybe a monitor.
    pub(super) fn desk_on_wall(&mut self, room: &Room) -> bool {
        let (len, depth) = (self.rng.range(1.2, 1.6), self.rng.range(0.65, 0.8));
        let Some((r, _)) = self.spot_on_wall(room, &[], (len, depth + 0.8, WALL_GAP_M), 0.05)
        else {
            return false;
        };
        self.reserve(r.aabb(), true);
        let desk = Rect2::new(r.world(0.0, -0.4), [len / 2.0, depth / 2.0], r.heading());
        let top = self.rng.range(0.72, 0.76);
        let th = self.rng.range(0.025, 0.035);
        let z = self.table(desk, top, th, 0.04);
        if self.rng.chance(0.6) {
            self.monitor(&desk, z, -1.0);
        }
        let c = desk.world(
            self.rng.range(-0.2, 0.2),
            depth / 2.0 + self.rng.range(0.15, 0.4),
        );
        let facing = desk.heading() - FRAC_PI_2 + self.rng.range(-0.4, 0.4);
        self.chair(c, facing, true);
        true
    }

    /// A monitor on desk `desk` (top at `z`), towards its `back` side (-1:
    /// -v, 1: +v).
    fn monitor(&mut self, desk: &Rect2, z: f64, back: f64) {
        let floor = z - 0.75;
        let u = self.rng.range(-0.3, 0.3) * desk.half[0];
        let v = back * (desk.half[1] - 0.12);
        let stand = Rect2::new(desk.world(u, v), [0.1, 0.08], desk.heading());
        self.hover_box(&stand, z, z + 0.015, FACES_ALL & !FACE_BOTTOM, floor);
        let screen = Rect2::new(desk.world(u, v), [0.27, 0.02], desk.heading());
        let h = self.rng.range(0.3, 0.4);
        self.thing_on(screen, z + 0.1, h, floor);
    }

    /// A block of desks in `region`: 2-4 side by side, in one row or two back
    /// to back, a chair at each, drawer pedestals and monitors, walkways
    /// round it.
    pub(super) fn desk_block(&mut self, region: Aabb) -> bool {
        let (w, d) = (self.rng.range(1.2, 1.6), self.rng.range(0.7, 0.8));
        let (mut n, mut rows) = (self.some(2, 4), self.some(1, 2));
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        // fewer desks where the block does not fit
        // walkways round it, narrower in a crowded room
        let margin = 0.5 / self.crowding;
        let zone = loop {
            let half = [n as f64 * w / 2.0, rows as f64 * d / 2.0 + 0.75];
            let spot = self
                .find_spot(region, half, Some(heading), margin)
                .or_else(|| self.find_spot(region, half, Some(heading + FRAC_PI_2), margin));
            match spot {
                Some(zone) => break zone,
                None if n > 1 => n -= 1,
                None if rows > 1 => (n, rows) = (2, 1),
                None => return false,
            }
        };
        self.reserve(zone.aabb(), true);
        let top = self.rng.range(0.72, 0.76);
        let th = self.rng.range(0.025, 0.035);
        for row in 0..rows {
            // the chair side: -v for a single row and the first of two
            let front = if row == 0 { -1.0 } else { 1.0 };
            let v = if rows == 2 {
                (row as f64 - 0.5) * d
            } else {
                0.0
            };
            for k in 0..n {
                let u = -(n as f64) * w / 2.0 + (k as f64 + 0.5) * w;
                let desk = Rect2::new(
                    zone.world(u, v),
                    [w / 2.0 - 0.005, d / 2.0 - 0.005],
                    zone.heading(),
                );
                let floor = self.max_height_under(&desk);
                if self.rng.chance(0.5) {
                    let su = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
                    let ped = Rect2::new(
                        desk.world(su * (desk.half[0] - 0.23), 0.0),
                        [0.2, desk.half[1] - 0.05],
                        desk.heading(),
                    );
                    let z = floor + top - th - 0.01;
                    self.add_shape(Area::Rect(ped), Form::Flat(z), Layer::Solid, false);
                    self.mark(LandmarkKind::Box, &ped, floor, z);
                }
                let z = self.table(desk, top, th, 0.04);
                if self.rng.chance(0.6) {
                    self.monitor(&desk, z, -front);
                }
                if self.rng.chance(0.9) {
                    let c = desk.world(
                        self.rng.range(-0.2, 0.2),
                        front * (d / 2.0 + self.rng.range(0.15, 0.45)),
                    );
                    let facing = desk.heading() - front * FRAC_PI_2 + self.rng.range(-0.5, 0.5);
                    self.chair(c, facing, true);
                }
            }
        }
        true
    }

    /// A table `len` x `depth` with chairs round it (`per_side` on each long
    /// side, maybe one at each end) somewhere free in `region`.
    pub(super) fn table_with_chairs(
        &mut self,
        region: Aabb,
        (len, depth, top): (f64, f64, f64),
        per_side: usize,
        office: bool,
    ) -> bool {
        let ends = len >= 1.6 && self.rng.chance(0.5);
        let half = [
            len / 2.0 + if ends { 0.7 } else { 0.15 },
            depth / 2.0 + 0.65,
        ];
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        let Some(zone) = self.find_spot(region, half, Some(heading), 0.15) else {
            return false;
        };
        self.reserve(zone.aabb(), true);
        let r = Rect2 {
            half: [len / 2.0, depth / 2.0],
            ..zone
        };
        let th = self.rng.range(0.03, 0.05);
        let leg = self.rng.range(0.04, 0.06);
        self.table(r, top, th, leg);
        for sv in [-1.0, 1.0] {
            for k in 0..per_side {
                if !self.rng.chance(0.85) {
                    continue;
                }
                let u = ((k as f64 + 0.5) / per_side as f64 - 0.5) * len;
                let c = r.world(
                    u + self.rng.range(-0.05, 0.05),
                    sv * (depth / 2.0 + self.rng.range(0.2, 0.3)),
                );
                let facing = r.heading() - sv * FRAC_PI_2 + self.rng.range(-0.3, 0.3);
                self.chair(c, facing, office);
            }
        }
        if ends {
            for su in [-1.0, 1.0] {
                let c = r.world(su * (len / 2.0 + self.rng.range(0.2, 0.3)), 0.0);
                let facing = r.heading() + if su > 0.0 { PI } else { 0.0 };
                let turn = self.rng.range(-0.3, 0.3);
                self.chair(c, facing + turn, office);
            }
        }
        true
    }

    /// Shelving on a free stretch of wall, or free-standing in the room.
    pub(super) fn shelves_in(&mut self, room: &Room, cased: bool) -> bool {
        let len = self.rng.range(0.8, 2.0);
        let depth = if cased {
            self.rng.range(0.3, 0.4)
        } else {
            self.rng.range(0.4, 0.6)
        };
        let height = self.rng.range(1.2, FURNITURE_MAX_M);
        let boards = self.some(3, 5);
        let lowest = if cased {
            self.rng.range(0.05, 0.12)
        } else {
            self.rng.range(0.12, 0.35)
        };
        let spot = if cased || self.rng.chance(0.6) {
            self.spot_on_wall(room, &[], (len, depth, WALL_GAP_M), 0.3)
                .map(|(r, _)| r)
        } else {
            let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
            self.find_spot(
                room.floor_area(),
                [len / 2.0, depth / 2.0],
                Some(heading),
                0.7,
            )
        };
        let Some(r) = spot else {
            return false;
        };
        self.reserve(r.aabb().expand(0.02), true);
        self.shelving(r, height, boards, lowest, cased);
        true
    }
}

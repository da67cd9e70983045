//! Services overhead: pipe runs, beams, ducts and cable trays, clipped
//! where they would meet walls, doorways' lintels or what stands on the
//! floor.

use super::{FACE_BOTTOM, FACE_TOP, FACE_V_NEG, FACE_V_POS, OVERHEAD_CLEAR_M, Room};
use crate::env::field::Field;
use crate::env::geometry::{Aabb, Rect2, lerp};
use crate::env::layout::Layout;
use crate::env::sampling::{Tube, band_factor};
use crate::env::{Landmark, LandmarkKind};

impl Layout {
    /// Pieces of the segment `p -> q` (at least 0.3 m long) that stay clear
    /// of the height field at and above `z_block`, of doorways (their
    /// lintels) and, if `avoid_passages`, of the passages through doorways.
    fn clear_spans(
        &self,
        p: [f64; 2],
        q: [f64; 2],
        z_block: f64,
        avoid_passages: bool,
    ) -> Vec<([f64; 2], [f64; 2])> {
        let len = (q[0] - p[0]).hypot(q[1] - p[1]);
        let n = (len / 0.01).ceil().max(1.0) as usize;
        let field = Field {
            ground: &self.ground,
            shapes: &self.shapes,
        };
        let idx = field.shapes_in(&Aabb::new(p[0], p[1], q[0], q[1]).expand(0.05));
        let doorways: Vec<&Landmark> = self.landmarks_of(&LandmarkKind::Doorway);
        let at = |t: f64| [lerp(p[0], q[0], t), lerp(p[1], q[1], t)];
        let clear = |t: f64| {
            let c = at(t);
            field.height(&idx, c[0], c[1]).0 < z_block
                && doorways.iter().all(|d| !d.contains_xy(c[0], c[1], -0.03))
                && (!avoid_passages
                    || self
                        .reserved
                        .iter()
                        .all(|r| r.blocks_cables || !r.aabb.contains(c)))
        };
        let mut out = Vec::new();
        let mut start: Option<f64> = None;
        let mut last = 0.0;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            match (clear(t), start) {
                (true, None) => start = Some(t),
                (false, Some(s0)) => {
                    out.push((s0, last));
                    start = None;
                }
                _ => {}
            }
            last = t;
        }
        if let Some(s0) = start {
            out.push((s0, 1.0));
        }
        out.into_iter()
            .filter(|(a, b)| (b - a) * len >= 0.3)
            .map(|(a, b)| (at(a), at(b)))
            .collect()
    }

    fn landmarks_of(&self, kind: &LandmarkKind) -> Vec<&Landmark> {
        self.landmarks.iter().filter(|l| l.kind == *kind).collect()
    }

    /// Pipes side by side along `p -> q` (the first centred on it, the others
    /// to its left), diameters drawn from `d`, their undersides at `low`;
    /// clipped as [`Layout::clear_spans`] at `z_block`. Returns the strip
    /// they cover.
    pub(super) fn pipe_run(
        &mut self,
        (p, q): ([f64; 2], [f64; 2]),
        count: usize,
        d: (f64, f64),
        low: f64,
        z_block: f64,
        avoid_passages: bool,
    ) -> Option<Rect2> {
        let len = (q[0] - p[0]).hypot(q[1] - p[1]);
        if len < 0.3 {
            return None;
        }
        let dir = [(q[0] - p[0]) / len, (q[1] - p[1]) / len];
        let n = [-dir[1], dir[0]];
        let mut offset = 0.0;
        let mut width = 0.0;
        for k in 0..count {
            let dk = self.rng.range(d.0, d.1);
            if k > 0 {
                offset += self.rng.range(0.05, 0.12) + dk / 2.0;
            }
            let (a, b) = (
                [p[0] + n[0] * offset, p[1] + n[1] * offset],
                [q[0] + n[0] * offset, q[1] + n[1] * offset],
            );
            let z = low + dk / 2.0;
            for (sa, sb) in self.clear_spans(a, b, z_block, avoid_passages) {
                self.tubes.push(Tube {
                    path: vec![[sa[0], sa[1], z], [sb[0], sb[1], z]],
                    radius: dk / 2.0,
                    full: true,
                    coarseness: band_factor(low - self.ground.level),
                });
                let seg = (sb[0] - sa[0]).hypot(sb[1] - sa[1]);
                let r = Rect2::new(
                    [0.5 * (sa[0] + sb[0]), 0.5 * (sa[1] + sb[1])],
                    [seg / 2.0, dk / 2.0],
                    dir[1].atan2(dir[0]),
                );
                self.mark(
                    LandmarkKind::OverheadPipe { diameter_m: dk },
                    &r,
                    low,
                    low + dk,
                );
            }
            width = offset + dk / 2.0;
            offset += dk / 2.0;
        }
        let c = [
            0.5 * (p[0] + q[0]) + n[0] * (width - 0.1) / 2.0,
            0.5 * (p[1] + q[1]) + n[1] * (width - 0.1) / 2.0,
        ];
        Some(Rect2::new(
            c,
            [len / 2.0, (width + 0.1) / 2.0],
            dir[1].atan2(dir[0]),
        ))
    }

    /// A beam (its top at the ceiling) or a duct or cable tray (`duct`)
    /// along `p -> q`, `width` wide, from `z0` to `z1`, clipped at walls and
    /// doorways.
    pub(super) fn overhead_box(
        &mut self,
        (p, q): ([f64; 2], [f64; 2]),
        width: f64,
        (z0, z1): (f64, f64),
        duct: bool,
        floor: f64,
    ) {
        for (a, b) in self.clear_spans(p, q, z0, false) {
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let r = Rect2::new(
                [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
                [len / 2.0, width / 2.0],
                (b[1] - a[1]).atan2(b[0] - a[0]),
            );
            let faces = FACE_BOTTOM | FACE_V_NEG | FACE_V_POS | if duct { FACE_TOP } else { 0 };
            self.hover_box(&r, z0, z1, faces, floor);
            let kind = if duct {
                LandmarkKind::Duct
            } else {
                LandmarkKind::Beam
            };
            self.mark(kind, &r, z0, z1);
        }
    }

    /// A line across `area` along x (`along_x`) or y, at a random position
    /// `margin` in from its sides.
    pub(super) fn line_across(
        &mut self,
        area: Aabb,
        along_x: bool,
        margin: f64,
    ) -> ([f64; 2], [f64; 2]) {
        if along_x {
            let y = self.rng.range(
                area.min[1] + margin,
                (area.max[1] - margin).max(area.min[1] + margin),
            );
            ([area.min[0], y], [area.max[0], y])
        } else {
            let x = self.rng.range(
                area.min[0] + margin,
                (area.max[0] - margin).max(area.min[0] + margin),
            );
            ([x, area.min[1]], [x, area.max[1]])
        }
    }

    /// A beam across `room` (the short way) under the ceiling at `top`.
    pub(super) fn beam_across(&mut self, room: &Room, top: f64) {
        let depth = self.rng.range(0.3, 0.5);
        let under = (top - depth).clamp(OVERHEAD_CLEAR_M, 2.5);
        let width = self.rng.range(0.2, 0.35);
        let floor = self.ground.level;
        let line = self.line_across(room.inner, room.narrow_along_x(), 0.6);
        self.overhead_box(line, width, (under, top), false, floor);
    }

    /// Pipes along a wall of `room`, `off` from it, their undersides `low`
    /// above the floor, stopping at what stands on the floor and at
    /// doorways; the floor under them is kept clear.
    pub(super) fn pipes_along_wall(&mut self, room: &Room, count: usize, d: (f64, f64), low: f64) {
        let side = self.rng.below(4) as usize;
        let a = room.inner;
        let off = self.rng.range(0.08, 0.3);
        let (p, q) = match side {
            0 => ([a.min[0], a.min[1] + off], [a.max[0], a.min[1] + off]),
            1 => ([a.max[0], a.max[1] - off], [a.min[0], a.max[1] - off]),
            2 => ([a.min[0] + off, a.max[1]], [a.min[0] + off, a.min[1]]),
            _ => ([a.max[0] - off, a.min[1]], [a.max[0] - off, a.max[1]]),
        };
        // the first pipe nearest the wall, the others further into the room
        let floor = self.ground.level;
        if let Some(strip) = self.pipe_run((p, q), count, d, floor + low, floor + 0.05, true) {
            // from the wall to 5 cm beyond the last pipe
            let width = 2.0 * strip.half[1] - 0.1;
            let depth = off + width + 0.05;
            let n = [-strip.sin, strip.cos];
            let mid = [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])];
            let centre = [
                mid[0] + n[0] * (depth / 2.0 - off),
                mid[1] + n[1] * (depth / 2.0 - off),
            ];
            let band = Rect2 {
                centre,
                half: [strip.half[0], depth / 2.0],
                ..strip
            };
            self.reserve(band.aabb(), false);
        }
    }
}

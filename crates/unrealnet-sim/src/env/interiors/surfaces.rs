//! Placing against walls, and surfaces off the height field: boxes
//! floating over the floor and upright panels, sampled by the density
//! bands above their floor.

use super::{FACE_BOTTOM, FACE_TOP, FACE_U_NEG, FACE_U_POS, FACE_V_NEG, FACE_V_POS, Room, against};
use crate::env::geometry::{Aabb, Rect2, norm3};
use crate::env::layout::{Layout, PLACEMENT_TRIES};
use crate::env::sampling::{FACE_BANDS, Panel};
use crate::env::{COARSE_SPACING_FACTOR, MID_FACE_HEIGHT_M};

impl Layout {
    // ---- placing against walls ------------------------------------------

    /// As [`Layout::is_free`], but walls' reservations do not count.
    pub(super) fn is_free_off_walls(&self, a: &Aabb) -> bool {
        let f = self.footprint().expand(1e-9);
        f.contains(a.min)
            && f.contains(a.max)
            && self.reserved.iter().all(|r| r.wall || !r.aabb.overlaps(a))
    }

    /// A free stretch of `room`'s walls (on one of `sides`, any if empty) for
    /// something `len` along the wall and `depth` deep, `gap` off it, keeping
    /// `margin` from everything but walls: the rectangle (see [`against`])
    /// and its side.
    pub(super) fn spot_on_wall(
        &mut self,
        room: &Room,
        sides: &[usize],
        (len, depth, gap): (f64, f64, f64),
        margin: f64,
    ) -> Option<(Rect2, usize)> {
        let [w, d] = room.inner.size();
        for _ in 0..PLACEMENT_TRIES {
            let side = if sides.is_empty() {
                self.rng.below(4) as usize
            } else {
                sides[self.rng.below(sides.len() as u64) as usize]
            };
            let (edge, across) = if side < 2 { (w, d) } else { (d, w) };
            if edge < len + 0.04 || across < depth + gap + 0.4 {
                continue;
            }
            let at = self.rng.range(len / 2.0 + 0.02, edge - len / 2.0 - 0.02);
            let r = against(&room.inner, side, at, len, depth, gap);
            // the margin within the room: beyond its walls is another's
            let a = r.aabb().expand(margin);
            let inside = Aabb::new(
                a.min[0].max(room.inner.min[0]),
                a.min[1].max(room.inner.min[1]),
                a.max[0].min(room.inner.max[0]),
                a.max[1].min(room.inner.max[1]),
            );
            if self.is_free_off_walls(&inside) {
                return Some((r, side));
            }
        }
        None
    }

    // ---- surfaces off the height field ----------------------------------

    /// A box floating over the height field from `z0` to `z1` (m), its
    /// `faces` sampled as panels; the floor under it stays in the height
    /// field. Tops within 2 m of `floor` are sampled at the spacing, higher
    /// ones coarse; undersides at twice the spacing up to
    /// [`MID_FACE_HEIGHT_M`] above `floor`, coarse above; sides by the bands
    /// of the vertical faces.
    pub(super) fn hover_box(&mut self, r: &Rect2, z0: f64, z1: f64, faces: u8, floor: f64) {
        let [hu, hv] = r.half;
        let along = [2.0 * hu * r.cos, 2.0 * hu * r.sin, 0.0];
        let across = [-2.0 * hv * r.sin, 2.0 * hv * r.cos, 0.0];
        let o = r.world(-hu, -hv);
        if faces & FACE_TOP != 0 {
            let coarseness = if z1 - floor <= 2.0 {
                1.0
            } else {
                COARSE_SPACING_FACTOR
            };
            self.panels.push(Panel {
                origin: [o[0], o[1], z1],
                e1: along,
                e2: across,
                coarseness,
            });
        }
        if faces & FACE_BOTTOM != 0 {
            let coarseness = if z0 - floor <= MID_FACE_HEIGHT_M {
                2.0
            } else {
                COARSE_SPACING_FACTOR
            };
            self.panels.push(Panel {
                origin: [o[0], o[1], z0],
                e1: along,
                e2: across,
                coarseness,
            });
        }
        let sides = [
            (FACE_U_NEG, (-hu, -hv), (-hu, hv)),
            (FACE_U_POS, (hu, -hv), (hu, hv)),
            (FACE_V_NEG, (-hu, -hv), (hu, -hv)),
            (FACE_V_POS, (-hu, hv), (hu, hv)),
        ];
        for (bit, a, b) in sides {
            if faces & bit != 0 {
                self.upright_panel(r.world(a.0, a.1), r.world(b.0, b.1), z0, z1, floor);
            }
        }
    }

    /// A vertical rectangle over the segment `a -> b` from `z0` to `z1`,
    /// sampled by the bands of [`FACE_BANDS`] above `floor`.
    fn upright_panel(&mut self, a: [f64; 2], b: [f64; 2], z0: f64, z1: f64, floor: f64) {
        let e1 = [b[0] - a[0], b[1] - a[1], 0.0];
        if norm3(e1) < 1e-6 {
            return;
        }
        let mut band_lo = f64::NEG_INFINITY;
        for (band_top, factor) in FACE_BANDS {
            let (lo, hi) = (z0.max(floor + band_lo), z1.min(floor + band_top));
            if hi - lo > 1e-3 {
                self.panels.push(Panel {
                    origin: [a[0], a[1], lo],
                    e1,
                    e2: [0.0, 0.0, hi - lo],
                    coarseness: factor,
                });
            }
            band_lo = band_top;
        }
    }
}

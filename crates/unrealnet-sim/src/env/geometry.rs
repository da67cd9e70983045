//! Plane geometry (axis-aligned and oriented rectangles, headings, the
//! symmetries of the square footprint) and small 3-D vector helpers, in the
//! site's world frame: metres, z up, headings in radians counter-clockwise
//! from +x.

use super::{Landmark, LandmarkKind};
use crate::rng::Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// An axis-aligned rectangle in the x-y plane (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Aabb {
    pub(super) min: [f64; 2],
    pub(super) max: [f64; 2],
}

impl Aabb {
    pub(super) fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self {
            min: [x0.min(x1), y0.min(y1)],
            max: [x0.max(x1), y0.max(y1)],
        }
    }

    /// Grown by `m` on every side (shrunk for negative `m`).
    pub(super) fn expand(self, m: f64) -> Self {
        Self {
            min: [self.min[0] - m, self.min[1] - m],
            max: [self.max[0] + m, self.max[1] + m],
        }
    }

    pub(super) fn size(&self) -> [f64; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }

    pub(super) fn area(&self) -> f64 {
        let [w, h] = self.size();
        w.max(0.0) * h.max(0.0)
    }

    pub(super) fn overlaps(&self, o: &Aabb) -> bool {
        self.min[0] < o.max[0]
            && o.min[0] < self.max[0]
            && self.min[1] < o.max[1]
            && o.min[1] < self.max[1]
    }

    pub(super) fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }
}

/// An oriented rectangle: centre, half extents along its axes u and v, and
/// the direction of u.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Rect2 {
    pub(super) centre: [f64; 2],
    pub(super) half: [f64; 2],
    pub(super) cos: f64,
    pub(super) sin: f64,
}

impl Rect2 {
    pub(super) fn new(centre: [f64; 2], half: [f64; 2], heading: f64) -> Self {
        let (sin, cos) = heading.sin_cos();
        Self {
            centre,
            half,
            cos,
            sin,
        }
    }

    pub(super) fn axis_aligned(a: Aabb) -> Self {
        Self {
            centre: [0.5 * (a.min[0] + a.max[0]), 0.5 * (a.min[1] + a.max[1])],
            half: [0.5 * (a.max[0] - a.min[0]), 0.5 * (a.max[1] - a.min[1])],
            cos: 1.0,
            sin: 0.0,
        }
    }

    pub(super) fn heading(&self) -> f64 {
        self.sin.atan2(self.cos)
    }

    pub(super) fn local(&self, x: f64, y: f64) -> [f64; 2] {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        [
            dx * self.cos + dy * self.sin,
            -dx * self.sin + dy * self.cos,
        ]
    }

    pub(super) fn inside(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let [u, v] = self.local(x, y);
        (u.abs() <= self.half[0] && v.abs() <= self.half[1]).then_some([u, v])
    }

    pub(super) fn world(&self, u: f64, v: f64) -> [f64; 2] {
        [
            self.centre[0] + u * self.cos - v * self.sin,
            self.centre[1] + u * self.sin + v * self.cos,
        ]
    }

    pub(super) fn aabb(&self) -> Aabb {
        let ex = self.cos.abs() * self.half[0] + self.sin.abs() * self.half[1];
        let ey = self.sin.abs() * self.half[0] + self.cos.abs() * self.half[1];
        Aabb::new(
            self.centre[0] - ex,
            self.centre[1] - ey,
            self.centre[0] + ex,
            self.centre[1] + ey,
        )
    }

    /// Centre, corners and edge midpoints: where to probe the ground under it.
    pub(super) fn probes(&self) -> [[f64; 2]; 9] {
        let [hu, hv] = self.half;
        let mut out = [[0.0; 2]; 9];
        let mut k = 0;
        for u in [-hu, 0.0, hu] {
            for v in [-hv, 0.0, hv] {
                out[k] = self.world(u, v);
                k += 1;
            }
        }
        out
    }
}

/// The unit vector of `heading`, exact for the four axis directions.
pub(super) fn axis_dir(heading: f64) -> [f64; 2] {
    if heading == 0.0 {
        [1.0, 0.0]
    } else if heading == PI || heading == -PI {
        [-1.0, 0.0]
    } else if heading == FRAC_PI_2 {
        [0.0, 1.0]
    } else if heading == -FRAC_PI_2 {
        [0.0, -1.0]
    } else {
        let (s, c) = heading.sin_cos();
        [c, s]
    }
}

pub(super) fn wrap_angle(a: f64) -> f64 {
    let a = a.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

/// One of the eight symmetries of the square `[0, size]²`: an optional mirror
/// (y -> size - y) followed by `quarter_turns` counter-clockwise quarter
/// turns about the centre.
#[derive(Debug, Clone, Copy)]
pub(super) struct Symmetry {
    quarter_turns: u8,
    pub(super) mirror: bool,
    pub(super) size: f64,
}

impl Symmetry {
    pub(super) fn draw(rng: &mut Rng, size: f64) -> Self {
        let k = rng.below(8);
        Self {
            quarter_turns: (k % 4) as u8,
            mirror: k >= 4,
            size,
        }
    }

    pub(super) fn point(&self, x: f64, y: f64) -> (f64, f64) {
        let s = self.size;
        let (x, y) = if self.mirror { (x, s - y) } else { (x, y) };
        match self.quarter_turns {
            0 => (x, y),
            1 => (s - y, x),
            2 => (s - x, s - y),
            _ => (y, s - x),
        }
    }

    pub(super) fn heading(&self, h: f64) -> f64 {
        let h = if self.mirror { -h } else { h };
        wrap_angle(h + f64::from(self.quarter_turns) * FRAC_PI_2)
    }

    pub(super) fn landmark(&self, mut l: Landmark) -> Landmark {
        let (x, y) = self.point(l.centre_xy[0], l.centre_xy[1]);
        l.centre_xy = [x, y];
        l.heading_rad = self.heading(l.heading_rad);
        if let LandmarkKind::Cable { path, .. } = &mut l.kind {
            for p in path.iter_mut() {
                (p[0], p[1]) = self.point(p[0], p[1]);
            }
        }
        l
    }
}

pub(super) fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

pub(super) fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub(super) fn norm3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

pub(super) fn cross3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(super) fn axpy3(p: [f64; 3], s: f64, d: [f64; 3]) -> [f64; 3] {
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetries_map_the_square_onto_itself_with_headings() {
        for k in 0..8u8 {
            let sym = Symmetry {
                quarter_turns: k % 4,
                mirror: k >= 4,
                size: 10.0,
            };
            for (x, y) in [(0.0, 0.0), (10.0, 0.0), (2.0, 7.0)] {
                let (u, v) = sym.point(x, y);
                assert!((0.0..=10.0).contains(&u) && (0.0..=10.0).contains(&v));
            }
            // a heading maps like the direction between two mapped points
            let h = 0.3f64;
            let (a, b) = (sym.point(5.0, 5.0), sym.point(5.0 + h.cos(), 5.0 + h.sin()));
            let mapped = (b.1 - a.1).atan2(b.0 - a.0);
            assert!(
                wrap_angle(sym.heading(h) - mapped).abs() < 1e-9,
                "symmetry {k}"
            );
        }
    }
}

//! The ground and the shapes on it, which together form the 2.5-D height
//! field: value-noise terrain, flat, lowered, ramped and stepped areas,
//! pallet decks and heaps (heights in m, world frame, z up).

use super::geometry::{Aabb, Rect2, lerp};
use crate::rng::Rng;

/// Smooth 2-D value noise in [-1, 1] on a square lattice of `cell` metres.
#[derive(Debug, Clone)]
pub(super) struct ValueNoise {
    pub(super) n: usize,
    inv_cell: f64,
    pub(super) values: Vec<f32>,
}

impl ValueNoise {
    pub(super) fn new(rng: &mut Rng, extent_m: f64, cell_m: f64) -> Self {
        let n = (extent_m / cell_m).ceil() as usize + 4;
        let values = (0..n * n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        Self {
            n,
            inv_cell: 1.0 / cell_m,
            values,
        }
    }

    pub(super) fn at(&self, x: f64, y: f64) -> f64 {
        let lim = (self.n - 2) as f64;
        let fx = (x * self.inv_cell + 1.0).clamp(0.0, lim);
        let fy = (y * self.inv_cell + 1.0).clamp(0.0, lim);
        let (ix, iy) = (fx as usize, fy as usize);
        let (tx, ty) = (fade(fx - ix as f64), fade(fy - iy as f64));
        let v = |i: usize, j: usize| f64::from(self.values[j * self.n + i]);
        let a = lerp(v(ix, iy), v(ix + 1, iy), tx);
        let b = lerp(v(ix, iy + 1), v(ix + 1, iy + 1), tx);
        lerp(a, b, ty)
    }
}

fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// The bare ground: a level, optionally with smooth terrain and fine grit.
#[derive(Debug, Clone)]
pub(super) struct Ground {
    /// Mean level (m).
    pub(super) level: f64,
    /// Terrain octaves: noise and amplitude (m).
    pub(super) octaves: Vec<(ValueNoise, f64)>,
    /// Fine texture (6 cm cells), also used on heaps.
    pub(super) texture: ValueNoise,
    /// Amplitude of the texture on the bare ground (m).
    pub(super) grit: f64,
}

impl Ground {
    pub(super) fn height(&self, x: f64, y: f64) -> f64 {
        let mut z = self.level;
        for (noise, amp) in &self.octaves {
            z += amp * noise.at(x, y);
        }
        if self.grit > 0.0 {
            z += self.grit * self.texture.at(x, y);
        }
        z
    }
}

/// How a shape combines with what lies below it: ground shapes replace the
/// height so far (in placement order), heaps and solids raise it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Layer {
    Ground,
    Heap,
    Solid,
}

#[derive(Debug, Clone, Copy)]
pub(super) enum Area {
    Rect(Rect2),
    Disc { centre: [f64; 2], radius: f64 },
}

/// The height of a shape over its area.
#[derive(Debug, Clone, Copy)]
pub(super) enum Form {
    /// At a fixed height.
    Flat(f64),
    /// This far below the height so far (trenches in terrain).
    Lowered(f64),
    /// Rising linearly along u across the rectangle.
    Ramp { z_low: f64, z_high: f64 },
    /// Steps rising along u.
    Stairs {
        z_low: f64,
        riser: f64,
        tread: f64,
        steps: u32,
    },
    /// The deck of an EUR pallet whose underside is at `z_base`.
    Pallet { z_base: f64 },
    /// A rounded cone with a wobbly outline and textured surface.
    Heap {
        z_base: f64,
        height: f64,
        radius: f64,
        wobble: [f64; 4],
        texture: f64,
    },
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Shape {
    pub(super) area: Area,
    pub(super) form: Form,
    pub(super) layer: Layer,
    /// False for tops hidden in the ceiling (walls, pillars).
    pub(super) top_visible: bool,
    pub(super) aabb: Aabb,
}

impl Shape {
    pub(super) fn new(area: Area, form: Form, layer: Layer, top_visible: bool) -> Self {
        let aabb = match area {
            Area::Rect(r) => r.aabb(),
            Area::Disc { centre, radius } => Aabb::new(
                centre[0] - radius,
                centre[1] - radius,
                centre[0] + radius,
                centre[1] + radius,
            ),
        };
        Self {
            area,
            form,
            layer,
            top_visible,
            aabb,
        }
    }

    /// Height of the shape at `(x, y)`, given the height `below` so far;
    /// `None` outside it (or in a gap of it).
    pub(super) fn height(&self, x: f64, y: f64, below: f64, ground: &Ground) -> Option<f64> {
        let (local, half) = match self.area {
            Area::Rect(r) => (r.inside(x, y)?, r.half),
            Area::Disc { centre, radius } => {
                let d = [x - centre[0], y - centre[1]];
                if d[0] * d[0] + d[1] * d[1] > radius * radius {
                    return None;
                }
                (d, [radius, radius])
            }
        };
        let along = (local[0] + half[0]) / (2.0 * half[0]).max(1e-9);
        Some(match self.form {
            Form::Flat(z) => z,
            Form::Lowered(depth) => below - depth,
            Form::Ramp { z_low, z_high } => lerp(z_low, z_high, along.clamp(0.0, 1.0)),
            Form::Stairs {
                z_low,
                riser,
                tread,
                steps,
            } => {
                let k = ((local[0] + half[0]) / tread)
                    .floor()
                    .clamp(0.0, f64::from(steps) - 1.0);
                z_low + (k + 1.0) * riser
            }
            Form::Pallet { z_base } => z_base + pallet_deck(local)?,
            Form::Heap {
                z_base,
                height,
                radius,
                wobble,
                texture,
            } => {
                let theta = local[1].atan2(local[0]);
                let outline = radius
                    * (1.0
                        + wobble[0] * (2.0 * theta + wobble[1]).sin()
                        + wobble[2] * (3.0 * theta + wobble[3]).sin());
                let rho = local[0].hypot(local[1]) / outline;
                if rho >= 1.0 {
                    return None;
                }
                let profile = 1.0 - rho.powf(1.5);
                z_base + height * profile + texture * profile.sqrt() * ground.texture.at(x, y)
            }
        })
    }
}

/// EUR pallet (EN 13698-1) seen from above, local `[u, v]` with u along the
/// 1.2 m side: the height of the deck above the pallet's underside, or
/// `None` in a gap down to the floor.
fn pallet_deck([u, v]: [f64; 2]) -> Option<f64> {
    /// Top deck boards across v: 145, 100, 145, 100, 145 mm, equal gaps.
    const TOP_BOARDS: [(f64, f64); 5] = [
        (-0.4, -0.255),
        (-0.21375, -0.11375),
        (-0.0725, 0.0725),
        (0.11375, 0.21375),
        (0.255, 0.4),
    ];
    /// Cross boards under the top deck, across u: 145 mm each.
    const CROSS_BOARDS: [(f64, f64); 3] = [(-0.6, -0.455), (-0.0725, 0.0725), (0.455, 0.6)];
    if TOP_BOARDS.iter().any(|&(a, b)| (a..=b).contains(&v)) {
        Some(PALLET_HEIGHT_M)
    } else if CROSS_BOARDS.iter().any(|&(a, b)| (a..=b).contains(&u)) {
        Some(PALLET_HEIGHT_M - 0.022)
    } else {
        None
    }
}

pub(super) const PALLET_HALF_M: [f64; 2] = [0.6, 0.4];
pub(super) const PALLET_HEIGHT_M: f64 = 0.144;

/// The ground plus shapes sorted by layer: the height field.
pub(super) struct Field<'a> {
    pub(super) ground: &'a Ground,
    pub(super) shapes: &'a [Shape],
}

impl Field<'_> {
    /// Height at `(x, y)` from the shapes listed in `idx` (ascending), and
    /// whether the top there is visible.
    pub(super) fn height(&self, idx: &[u32], x: f64, y: f64) -> (f64, bool) {
        self.combine(idx.iter().map(|&k| &self.shapes[k as usize]), x, y)
    }

    /// Height at `(x, y)` from all shapes.
    pub(super) fn height_all(&self, x: f64, y: f64) -> f64 {
        self.combine(self.shapes.iter(), x, y).0
    }

    fn combine<'s>(&self, shapes: impl Iterator<Item = &'s Shape>, x: f64, y: f64) -> (f64, bool) {
        let mut z = self.ground.height(x, y);
        let mut visible = true;
        for s in shapes {
            if let Some(h) = s.height(x, y, z, self.ground)
                && (s.layer == Layer::Ground || h > z)
            {
                z = h;
                visible = s.top_visible;
            }
        }
        (z, visible)
    }

    /// Indices of the shapes whose bounding box meets `region`.
    pub(super) fn shapes_in(&self, region: &Aabb) -> Vec<u32> {
        (0..self.shapes.len() as u32)
            .filter(|&k| self.shapes[k as usize].aabb.overlaps(region))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pallet_deck_has_gaps_between_its_top_boards() {
        assert_eq!(pallet_deck([0.3, 0.0]), Some(PALLET_HEIGHT_M));
        // between the first two top boards: a cross board at an end, the floor elsewhere
        assert_eq!(pallet_deck([0.58, -0.23]), Some(PALLET_HEIGHT_M - 0.022));
        assert_eq!(pallet_deck([0.3, -0.23]), None);
    }
}

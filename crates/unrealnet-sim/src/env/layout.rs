//! The layout being composed: the ground, the shapes of the height field,
//! tubes, panels, landmarks and the reserved footprints later objects keep
//! off, with the queries every kind places things by (heights so far, free
//! spots) and rendering into points. Walls and doorways are in
//! `structure`, levels, ramps, stairs and pits in `levels`, loose content
//! in `content`, the interiors' furniture and services in `interiors`.

use super::field::{Area, Field, Form, Ground, Layer, Shape, ValueNoise};
use super::geometry::{Aabb, Rect2, wrap_angle};
use super::landmark::{Landmark, LandmarkKind};
use super::params::ProceduralParams;
use super::sampling::{Lattice, Panel, Tube, sample_height_field, sample_panel, sample_tube};
use crate::rng::Rng;
use std::f64::consts::PI;

/// A footprint later objects must keep off.
#[derive(Debug, Clone, Copy)]
pub(super) struct Reserved {
    pub(super) aabb: Aabb,
    /// Cables stop at it too (false for the passage through a doorway).
    pub(super) blocks_cables: bool,
    /// A wall's: things placed against a wall ([`Layout::spot_on_wall`])
    /// may stand in it.
    pub(super) wall: bool,
}

/// A wall's build: thickness, top height, and whether the top meets the
/// ceiling (and so is hidden, and doorways get lintels).
#[derive(Debug, Clone, Copy)]
pub(super) struct WallSpec {
    pub(super) thickness: f64,
    pub(super) top: f64,
    pub(super) ceiling: bool,
}

/// A doorway in a wall: centre (m along the wall from its start) and width.
#[derive(Debug, Clone, Copy)]
pub(super) struct Door {
    pub(super) at: f64,
    pub(super) width: f64,
}

/// What to put in a region.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Contents {
    pub(super) clear_floors: usize,
    pub(super) heaps: usize,
    pub(super) pallets: usize,
    pub(super) box_stacks: usize,
    pub(super) pipes: usize,
    pub(super) clutter: usize,
}

/// Attempts at finding a free spot before giving up on an object.
pub(super) const PLACEMENT_TRIES: usize = 60;
/// Step along a cable's centreline (m).
pub(super) const CABLE_STEP_M: f64 = 0.05;

/// An environment being composed, in the canonical frame (before the
/// symmetry).
pub(super) struct Layout {
    pub(super) size: f64,
    pub(super) rng: Rng,
    pub(super) ground: Ground,
    /// Sorted by layer, placement order within a layer.
    pub(super) shapes: Vec<Shape>,
    pub(super) tubes: Vec<Tube>,
    pub(super) panels: Vec<Panel>,
    pub(super) landmarks: Vec<Landmark>,
    pub(super) reserved: Vec<Reserved>,
    /// How crowded the interior's rooms are ([`super::crowding`]): 1, or a
    /// factor above it for a crowded interior.
    pub(super) crowding: f64,
}

impl Layout {
    pub(super) fn new(size: f64, mut rng: Rng) -> Self {
        let texture = ValueNoise::new(&mut rng, size, 0.06);
        Self {
            size,
            rng,
            ground: Ground {
                level: 0.0,
                octaves: Vec::new(),
                texture,
                grit: 0.0,
            },
            shapes: Vec::new(),
            tubes: Vec::new(),
            panels: Vec::new(),
            landmarks: Vec::new(),
            reserved: Vec::new(),
            crowding: 1.0,
        }
    }

    /// Samples everything into points (canonical frame, inside the footprint).
    pub(super) fn render(&self, params: &ProceduralParams, rng: &Rng) -> Vec<[f32; 3]> {
        let n = (self.size / params.spacing_m).round().max(1.0) as usize;
        let lattice = Lattice {
            n,
            step: self.size / n as f64,
        };
        let field = Field {
            ground: &self.ground,
            shapes: &self.shapes,
        };
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
        let mut xyz = sample_height_field(&field, lattice, params.noise_m, &rng.fork(1), threads);
        let mut r = rng.fork(2);
        for p in &self.panels {
            sample_panel(p, lattice.step, params.noise_m, &mut r, &mut xyz);
        }
        let mut r = rng.fork(3);
        for t in &self.tubes {
            sample_tube(t, lattice.step, params.noise_m, &mut r, &mut xyz);
        }
        let s = self.size as f32;
        xyz.retain(|p| (0.0..=s).contains(&p[0]) && (0.0..=s).contains(&p[1]));
        xyz
    }

    // ---- the ground and the height field so far -------------------------

    pub(super) fn footprint(&self) -> Aabb {
        Aabb::new(0.0, 0.0, self.size, self.size)
    }

    /// Uneven ground: smooth terrain of peak `amplitude` about `level`, with
    /// fine `grit`.
    pub(super) fn set_terrain(&mut self, amplitude: f64, level: f64, grit: f64) {
        let mut octaves = Vec::new();
        for (cell, weight) in [(7.0, 0.6), (3.0, 0.3), (1.2, 0.1)] {
            octaves.push((
                ValueNoise::new(&mut self.rng, self.size, cell),
                amplitude * weight,
            ));
        }
        self.ground.level = level;
        self.ground.octaves = octaves;
        self.ground.grit = grit;
        self.landmarks.push(landmark(
            LandmarkKind::RoughGround {
                amplitude_m: amplitude,
            },
            &Rect2::axis_aligned(self.footprint()),
            level - amplitude,
            level + amplitude,
        ));
    }

    pub(super) fn height_at(&self, p: [f64; 2]) -> f64 {
        let field = Field {
            ground: &self.ground,
            shapes: &self.shapes,
        };
        field.height_all(p[0], p[1])
    }

    pub(super) fn max_height_under(&self, r: &Rect2) -> f64 {
        r.probes()
            .iter()
            .map(|&p| self.height_at(p))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    pub(super) fn min_height_under(&self, r: &Rect2) -> f64 {
        r.probes()
            .iter()
            .map(|&p| self.height_at(p))
            .fold(f64::INFINITY, f64::min)
    }

    pub(super) fn add_shape(&mut self, area: Area, form: Form, layer: Layer, top_visible: bool) {
        let at = self.shapes.partition_point(|s| s.layer <= layer);
        self.shapes
            .insert(at, Shape::new(area, form, layer, top_visible));
    }

    pub(super) fn mark(&mut self, kind: LandmarkKind, r: &Rect2, z_min: f64, z_max: f64) {
        self.landmarks.push(landmark(kind, r, z_min, z_max));
    }

    // ---- free space ------------------------------------------------------

    pub(super) fn is_free(&self, a: &Aabb) -> bool {
        self.footprint().expand(1e-9).contains(a.min)
            && self.footprint().expand(1e-9).contains(a.max)
            && self.reserved.iter().all(|r| !r.aabb.overlaps(a))
    }

    pub(super) fn reserve(&mut self, aabb: Aabb, blocks_cables: bool) {
        self.reserved.push(Reserved {
            aabb,
            blocks_cables,
            wall: false,
        });
    }

    /// Keeps a strip either side of each edge of `r` free (drop-offs, pit
    /// rims), so nothing straddles an edge.
    pub(super) fn reserve_edges(&mut self, r: &Rect2, margin: f64) {
        let [hu, hv] = r.half;
        for (u, v, du, dv) in [
            (hu, 0.0, margin, hv),
            (-hu, 0.0, margin, hv),
            (0.0, hv, hu, margin),
            (0.0, -hv, hu, margin),
        ] {
            let strip = Rect2 {
                centre: r.world(u, v),
                half: [du, dv],
                ..*r
            };
            self.reserve(strip.aabb(), true);
        }
    }

    pub(super) fn cable_free(&self, p: [f64; 2], radius: f64) -> bool {
        self.reserved
            .iter()
            .all(|r| !r.blocks_cables || !r.aabb.expand(radius).contains(p))
    }

    /// A free spot in `region` for a rectangle of half extents `half`, keeping
    /// `margin` from everything reserved; random heading unless given.
    pub(super) fn find_spot(
        &mut self,
        region: Aabb,
        half: [f64; 2],
        heading: Option<f64>,
        margin: f64,
    ) -> Option<Rect2> {
        for _ in 0..PLACEMENT_TRIES {
            let h = match heading {
                Some(h) => h,
                None => self.rng.range(-PI, PI),
            };
            let probe = Rect2::new([0.0, 0.0], half, h).aabb();
            let [ex, ey] = [probe.max[0], probe.max[1]];
            let [w, d] = region.size();
            if w + 1e-9 < 2.0 * ex || d + 1e-9 < 2.0 * ey {
                continue;
            }
            let c = [
                self.rng.range(region.min[0] + ex, region.max[0] - ex),
                self.rng.range(region.min[1] + ey, region.max[1] - ey),
            ];
            let r = Rect2::new(c, half, h);
            if self.is_free(&r.aabb().expand(margin)) {
                return Some(r);
            }
        }
        None
    }

    /// As [`Layout::find_spot`], shrinking the rectangle by a quarter after
    /// each round of failed tries, down to `min_scale` of its size; returns
    /// the spot and the scale it was found at.
    pub(super) fn find_spot_shrinking(
        &mut self,
        region: Aabb,
        half: [f64; 2],
        heading: Option<f64>,
        margin: f64,
        min_scale: f64,
    ) -> Option<(Rect2, f64)> {
        let mut scale = 1.0;
        while scale >= min_scale - 1e-9 {
            let half = [half[0] * scale, half[1] * scale];
            if let Some(r) = self.find_spot(region, half, heading, margin) {
                return Some((r, scale));
            }
            scale *= 0.75;
        }
        None
    }

    // ---- helpers shared by the kinds --------------------------------------

    pub(super) fn wall_spec(&mut self, top: f64, ceiling: bool) -> WallSpec {
        WallSpec {
            thickness: self.rng.range(0.1, 0.2),
            top,
            ceiling,
        }
    }

    /// Clutter pieces for a region: `per_m2` of its area.
    pub(super) fn clutter_count(&mut self, region: Aabb, per_m2: f64) -> usize {
        let mean = region.area() * per_m2;
        (mean * self.rng.range(0.7, 1.3)).round() as usize
    }

    pub(super) fn some(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.rng.below((hi - lo + 1) as u64) as usize
    }
}

pub(super) fn landmark(kind: LandmarkKind, r: &Rect2, z_min: f64, z_max: f64) -> Landmark {
    Landmark {
        kind,
        centre_xy: r.centre,
        half_extent_xy: r.half,
        heading_rad: wrap_angle(r.heading()),
        z_min,
        z_max,
    }
}

//! Procedural construction-site and interior environments: dense,
//! scanner-like point clouds standing in for the paper's registered FARO /
//! Leica scans (section "Creating a High-Quality, Real-World Dataset"), from
//! which ground-truth maps are computed and a simulated lidar samples from
//! poses in free space.
//!
//! # Kinds and seeds
//! `procedural(seed, params)` builds one kind per seed ([`procedural_kind`]):
//! * seeds in [`INTERIOR_SEEDS`] (100000-199999): the furnished interiors
//!   [`INTERIOR_KINDS`] (`office`, `apartment`, `plant_room`), by
//!   `(seed - 100000) % 3`: `procedural:100000` is an office,
//!   `procedural:100001` an apartment, `procedural:100002` a plant room;
//! * every other seed: the construction sites [`PROCEDURAL_KINDS`], by
//!   `seed % 6`. These seeds define existing datasets and test sets and keep
//!   producing the same environments bit for bit (the integration test
//!   `sim_interiors::old_seeds_keep_their_environments` pins them).
//!
//! # Frame and units
//! Every coordinate is in the site's world frame: metres, z up, x and y in
//! `[0, size_m]`. The main floor lies at z = 0; outdoor terrain undulates
//! about its level, pits and trenches go below it, raised floors above it.
//! Angles are radians, headings counter-clockwise from +x.
//!
//! # How an environment is built
//! 1. *Composition*, one function per kind, places things with a seeded
//!    [`Rng`]: levels, ramps, stairs, pits and trenches reshape the ground;
//!    heaps, walls, pillars, boxes, pallets and clutter stand on it; cables and
//!    pipes are tubes lying on it; ceilings and door lintels are flat panels.
//!    The interiors add a floor plan (rooms through doorways with frames and
//!    open door leaves) and furniture, fittings and services that overhang
//!    the floor: table tops, chair seats, shelf boards, beds, wall-mounted
//!    radiators, cabinets and basins, beams and ducts are boxes of panels
//!    floating over the height field (their legs, posts and side panels
//!    stand in it); overhead pipes and rails are tubes sampled all round.
//!    Each placed thing is also recorded as a [`Landmark`].
//! 2. *Sampling*: the ground and everything standing on it form one 2.5-D
//!    height field, sampled on a jittered lattice of `spacing_m`. Where two
//!    neighbouring samples differ by more than a step, the vertical face
//!    between them is found by bisection and sampled as a column of points
//!    (walls, box sides, risers, pit walls, kerbs). Tubes and panels are
//!    sampled on their own surfaces. Gaussian noise of `noise_m` is added along
//!    z on the height field and along the surface normal elsewhere.
//! 3. One of the eight symmetries of the square footprint (quarter turns and
//!    a mirror) is applied, so the orientation of a layout varies too.
//!
//! # Density
//! Everything a legged robot walks on or bumps into is sampled at
//! `spacing_m`: the height field (floors, tops, heaps, terrain), tubes lying
//! on the floor, the tops of floating boxes up to 2 m above their floor, and
//! the lowest [`FINE_FACE_HEIGHT_M`] of every vertical face. Higher up, faces
//! thin out: 2 x spacing up to [`MID_FACE_HEIGHT_M`] above their foot,
//! [`COARSE_SPACING_FACTOR`] x above; the sides of floating boxes and
//! tubes hung above the floor follow the same bands by their height above
//! the floor, undersides use 2 x up to [`MID_FACE_HEIGHT_M`] and
//! [`COARSE_SPACING_FACTOR`] x above; ceilings and lintels use
//! [`COARSE_SPACING_FACTOR`] x. Those surfaces only occlude and bound the
//! lidar (the mapping baseline drops points more than 1 m above the sensor),
//! and an office floor of walls at 1 cm would be 20-30 M points. A consumer
//! that splats points (the lidar simulation) should allow for the coarser
//! spacing on walls above 0.3 m, on undersides, overhead and on ceilings.
//!
//! # What a height field cannot hold
//! Overhangs other than ceilings and lintels: the sides of a stacked box that
//! overhangs the box below, and the fork openings of a pallet, are filled
//! down to the ground, as a scanner looking from afar would nearly see them.
//! The construction sites never sample undersides (a terrestrial scanner
//! stands on the floor). The interiors hold real overhangs instead, for a
//! sensor 0.3-2 m above the floor that sees them from below: the floor under
//! a table, a bed, a shelf's lowest board, a radiator or basin, a pipe, beam
//! or duct stays in the height field, and the overhang's top, underside and
//! sides are sampled, so a ground-truth cell holds both (terrain the floor,
//! elevation the top). Closed furniture (cabinets, wardrobes, worktops,
//! sofas, machines, tanks) is solid down to the floor, as a scan sees it.

use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::error::{Error, Result};

/// The six procedural environment kinds, in the order `procedural(seed)`
/// picks them (`seed % 6`); the layout within a kind varies with the seed.
///
/// * `offices`: rooms off a corridor, doorways, ceiling; boxes, pallets,
///   cables, clutter, floor ducts.
/// * `split_level`: a lower and a raised floor joined by a ramp and stairs,
///   an unguarded drop-off, a pit, pillars, partitions, ceiling.
/// * `yard`: uneven outdoor ground with gravel/sand heaps, concrete slabs, a
///   site container, pallet stacks, pipe bundles, bricks, cables, a trench.
/// * `hall`: a large hall with a pillar grid, a loading dock reached by a
///   ramp, an inspection pit, rows of loaded pallets, ceiling.
/// * `excavation`: uneven ground around a deep pit reached by an earth ramp
///   and stairs, trenches, spoil heaps, large pipes.
/// * `mixed`: a building (rooms, pillar, ceiling) on a slab above a yard,
///   with stairs and a ramp down, heaps, pallets and clutter outside.
pub const PROCEDURAL_KINDS: [&str; 6] = [
    "offices",
    "split_level",
    "yard",
    "hall",
    "excavation",
    "mixed",
];

/// The three interior kinds, furnished rooms as a scanner finds buildings
/// in use, generated for the seeds in [`INTERIOR_SEEDS`]:
/// `INTERIOR_KINDS[(seed - 100_000) % 3]`, so `procedural:100000` is an
/// office, `procedural:100001` an apartment, `procedural:100002` a plant
/// room, `procedural:100003` another office.
///
/// * `office`: an open-plan room with blocks of desks (drawer pedestals,
///   monitors) and office chairs, a meeting room with a long table ringed by
///   chairs and a whiteboard, small offices, a kitchenette; shelving,
///   cabinets, radiators, boxes on the walls, beams under the ceiling,
///   doorways with frames and open doors.
/// * `apartment`: a living room (sofa, coffee table on a rug, TV on a
///   sideboard, bookcases, floor lamp), kitchen (worktop, wall cabinets,
///   fridge, dining table and chairs), bedrooms (beds on legs, wardrobes), a
///   bathroom (bath, toilet, wall-hung basin), a study or hall (coats on
///   hooks, shoe rack); stairs up through an opening in the ceiling,
///   radiators, wall shelves, exposed pipes, toys and shoes on the floor.
/// * `plant_room`: pipe racks, ducts, cable trays and beams overhead at
///   2.05-2.5 m, pipes along the walls at 1.05-2 m, risers; a raised
///   platform with stairs (maybe a ramp) and guard rails, tanks, pump sets,
///   electrical cabinets, workbenches with tool boards, shelving racks,
///   pallets and debris.
pub const INTERIOR_KINDS: [&str; 3] = ["office", "apartment", "plant_room"];

/// The seeds of the [`INTERIOR_KINDS`]; every other seed keeps its
/// construction-site kind `PROCEDURAL_KINDS[seed % 6]`.
pub const INTERIOR_SEEDS: std::ops::Range<u64> = 100_000..200_000;

/// The kind `procedural(seed, _)` generates: one of [`PROCEDURAL_KINDS`], or
/// of [`INTERIOR_KINDS`] for a seed in [`INTERIOR_SEEDS`].
pub fn procedural_kind(seed: u64) -> &'static str {
    kind_and_composer(seed).0
}

fn kind_and_composer(seed: u64) -> (&'static str, fn(&mut Layout)) {
    if INTERIOR_SEEDS.contains(&seed) {
        let k = ((seed - INTERIOR_SEEDS.start) % INTERIOR_COMPOSERS.len() as u64) as usize;
        (INTERIOR_KINDS[k], INTERIOR_COMPOSERS[k])
    } else {
        let k = (seed % COMPOSERS.len() as u64) as usize;
        (PROCEDURAL_KINDS[k], COMPOSERS[k])
    }
}

/// Smallest accepted footprint edge (m).
pub const MIN_SIZE_M: f64 = 8.0;
/// Largest accepted footprint edge (m).
pub const MAX_SIZE_M: f64 = 100.0;
/// Largest accepted number of height-field lattice points, `(size_m / spacing_m)²`.
pub const MAX_LATTICE_POINTS: f64 = 6.4e7;
/// Height (m) above its foot up to which a vertical face is sampled at
/// `spacing_m`.
pub const FINE_FACE_HEIGHT_M: f64 = 0.3;
/// Height (m) above its foot up to which a vertical face is sampled at
/// 2 x `spacing_m` (above [`FINE_FACE_HEIGHT_M`]).
pub const MID_FACE_HEIGHT_M: f64 = 1.5;
/// Spacing multiplier of the coarsest surfaces: faces more than
/// [`MID_FACE_HEIGHT_M`] above their foot, ceilings and lintels.
pub const COARSE_SPACING_FACTOR: f64 = 4.0;

/// Parameters of a procedural environment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProceduralParams {
    /// Point spacing on the sampled surfaces (m), as in a registered and
    /// subsampled scanner cloud. Default 0.01 m; accepted 0.002-0.2 m.
    pub spacing_m: f64,
    /// Standard deviation of the Gaussian noise added to every point along z
    /// (height field) or the surface normal (faces, tubes, panels), in m.
    /// Default 0.002 m (a FARO Focus at 10-25 m); accepted 0-0.05 m.
    pub noise_m: f64,
    /// Edge of the square footprint (m). Default 24 m; accepted 8-100 m.
    pub size_m: f64,
}

impl Default for ProceduralParams {
    fn default() -> Self {
        Self {
            spacing_m: 0.01,
            noise_m: 0.002,
            size_m: 24.0,
        }
    }
}

impl ProceduralParams {
    /// Checks ranges and the point budget; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        if !(0.002..=0.2).contains(&self.spacing_m) {
            return Err(Error::invalid(
                "spacing_m",
                format!("must be in [0.002, 0.2] m, got {}", self.spacing_m),
            ));
        }
        if !(0.0..=0.05).contains(&self.noise_m) {
            return Err(Error::invalid(
                "noise_m",
                format!("must be in [0, 0.05] m, got {}", self.noise_m),
            ));
        }
        if !(MIN_SIZE_M..=MAX_SIZE_M).contains(&self.size_m) {
            return Err(Error::invalid(
                "size_m",
                format!(
                    "must be in [{MIN_SIZE_M}, {MAX_SIZE_M}] m, got {}",
                    self.size_m
                ),
            ));
        }
        let lattice = (self.size_m / self.spacing_m).powi(2);
        if lattice > MAX_LATTICE_POINTS {
            return Err(Error::invalid(
                "spacing_m",
                format!(
                    "{} m over a {} m footprint would sample {:.0} M ground points, more than \
                     the {:.0} M accepted; use a coarser spacing or a smaller size_m",
                    self.spacing_m,
                    self.size_m,
                    lattice / 1e6,
                    MAX_LATTICE_POINTS / 1e6
                ),
            ));
        }
        Ok(())
    }
}

/// A generated environment: a dense cloud and what was placed in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    /// Display name, e.g. `procedural:7 (split_level)`.
    pub name: String,
    /// The kind, one of [`PROCEDURAL_KINDS`] or [`INTERIOR_KINDS`].
    pub kind: String,
    /// The seed it was generated from.
    pub seed: u64,
    /// The parameters it was generated with.
    pub params: ProceduralParams,
    /// The points, world frame (m, z up, x and y in `[0, size_m]`).
    pub cloud: PointCloud,
    /// Smallest x, y, z over the points (m, world frame).
    pub bounds_min: [f64; 3],
    /// Largest x, y, z over the points (m, world frame).
    pub bounds_max: [f64; 3],
    /// Everything placed, in placement order, world frame.
    pub landmarks: Vec<Landmark>,
}

impl Environment {
    /// The landmarks of one kind, by name ([`LandmarkKind::name`]).
    pub fn landmarks_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Landmark> {
        self.landmarks.iter().filter(move |l| l.kind.name() == name)
    }
}

/// One placed thing, as metadata for tests, pose sampling and inspection.
///
/// Its footprint is a rectangle in the world frame: centre `centre_xy`, half
/// extents `half_extent_xy` along its own axes `u` (at `heading_rad` from +x)
/// and `v` (90° counter-clockwise from `u`). Ramps and stairs rise along +u.
#[derive(Debug, Clone, PartialEq)]
pub struct Landmark {
    /// What it is, with kind-specific dimensions.
    pub kind: LandmarkKind,
    /// Centre of the footprint, `[x, y]` in m.
    pub centre_xy: [f64; 2],
    /// Half extents along `u` and `v`, m.
    pub half_extent_xy: [f64; 2],
    /// Direction of `u`, rad counter-clockwise from +x, in (-π, π].
    pub heading_rad: f64,
    /// Lowest z of the thing (m): its foot, or for a hole its bottom at the
    /// centre.
    pub z_min: f64,
    /// Highest z of the thing (m): its top, or for a hole the rim at the
    /// centre (for a pit, the highest rim).
    pub z_max: f64,
}

impl Landmark {
    /// `[u, v]` of world point `(x, y)` in the landmark's axes (m).
    pub fn to_local(&self, x: f64, y: f64) -> [f64; 2] {
        let (s, c) = self.heading_rad.sin_cos();
        let (dx, dy) = (x - self.centre_xy[0], y - self.centre_xy[1]);
        [dx * c + dy * s, -dx * s + dy * c]
    }

    /// World `[x, y]` of local `(u, v)` (m).
    pub fn to_world(&self, u: f64, v: f64) -> [f64; 2] {
        let (s, c) = self.heading_rad.sin_cos();
        [
            self.centre_xy[0] + u * c - v * s,
            self.centre_xy[1] + u * s + v * c,
        ]
    }

    /// True when `(x, y)` lies in the footprint shrunk by `margin_m` on every
    /// side (a negative margin grows it).
    pub fn contains_xy(&self, x: f64, y: f64, margin_m: f64) -> bool {
        let [u, v] = self.to_local(x, y);
        u.abs() <= self.half_extent_xy[0] - margin_m && v.abs() <= self.half_extent_xy[1] - margin_m
    }
}

/// The kinds of [`Landmark`].
#[derive(Debug, Clone, PartialEq)]
pub enum LandmarkKind {
    /// A flat patch of floor kept free of everything (cables included):
    /// `z_min == z_max` is its height.
    ClearFloor,
    /// A raised or lowered floor (mezzanine, loading dock, building slab) at
    /// `z_max`, with at least one unguarded edge (a drop-off).
    Level,
    /// A plane ramp rising along +u from `z_min` to `z_max`.
    Ramp {
        /// Inclination from the horizontal (rad).
        angle_rad: f64,
    },
    /// A straight flight rising along +u from `z_min` to `z_max`; step `k`
    /// (0-based) covers `u` in `[-half + k tread, -half + (k+1) tread)` at
    /// `z_min + (k + 1) riser`, the last one flush with the upper floor.
    Stairs {
        /// Height of one step (m).
        riser_m: f64,
        /// Depth of one step (m).
        tread_m: f64,
        /// Number of risers.
        steps: u32,
    },
    /// A piece of wall between doorways (`half_extent_xy[1]` is half its
    /// thickness), standing on the floor up to `z_max`.
    Wall,
    /// The gap of a doorway: `z_min` is the floor, `z_max` the head (the
    /// lintel's underside, or the wall top where there is no ceiling).
    Doorway,
    /// A ceiling panel at `z_max`.
    Ceiling,
    /// A pillar from the floor to `z_max`.
    Pillar {
        /// Round (diameter `2 half_extent_xy[0]`) rather than square.
        round: bool,
    },
    /// A heap of loose material (gravel, sand, spoil): a rounded cone of
    /// footprint radius `half_extent_xy[0]` from `z_min` to about `z_max`.
    Heap,
    /// A box (`z_min` its underside, `z_max` its top); stacks are one
    /// landmark per box.
    Box,
    /// One EUR pallet or a stack of them (1.2 x 0.8 m, 0.144 m each, with
    /// gaps between the top boards).
    Pallet,
    /// A loose cable lying on the floor.
    Cable {
        /// Diameter (m).
        diameter_m: f64,
        /// Centreline points (m, world frame), about 5 cm apart.
        path: Vec<[f64; 3]>,
    },
    /// A straight pipe lying on the floor along u.
    Pipe {
        /// Diameter (m).
        diameter_m: f64,
    },
    /// A small solid piece of clutter: brick, debris, plank offcut; in the
    /// interiors also bins, bags, shoes, toys, plant pots, rugs, floor lamps.
    Clutter,
    /// A pit, trench or floor duct: `z_min` its bottom, `z_max` its rim.
    Hole,
    /// The whole footprint has uneven outdoor ground.
    RoughGround {
        /// Largest deviation of the smooth terrain from its mean level (m).
        amplitude_m: f64,
    },
    /// A table, desk or workbench: a top whose surface is at `z_max`, on
    /// legs, with free floor (`z_min`) under it.
    Table {
        /// Thickness of the top (m): its underside is this below `z_max`.
        top_thickness_m: f64,
    },
    /// A chair facing +u: four legs or an office chair's base and column, a
    /// seat, a backrest up to `z_max`.
    Chair {
        /// Height of the seat's surface above the floor `z_min` (m).
        seat_m: f64,
    },
    /// Shelving (u along it, v its depth, the back at -v): boards on posts
    /// or in a case, things on them, free floor under the lowest board
    /// (between the floor `z_min` and that board's underside); `z_max` is
    /// the top board.
    Shelf {
        /// Heights of the boards' surfaces, lowest first (m).
        board_tops_m: Vec<f64>,
        /// Thickness of a board (m).
        board_thickness_m: f64,
    },
    /// A bed on legs, its head at -v: the mattress at `z_max`, free floor
    /// under its frame.
    Bed {
        /// Height of the frame's underside (m, world z).
        underside_m: f64,
    },
    /// The frame of a doorway: jambs standing out of the wall either side of
    /// the gap, up to its head `z_max`.
    DoorFrame,
    /// An open door leaf (u along it), standing in the room beside its
    /// doorway from the floor `z_min` to `z_max`.
    DoorLeaf,
    /// Something fixed to a wall (its back at -v): `z_min` its underside,
    /// above the floor, `z_max` its top.
    WallMounted {
        /// What it is.
        item: MountedItem,
    },
    /// A straight pipe overhead along u (sampled all round): `z_min` the
    /// lowest point of its surface, `z_max` the highest.
    OverheadPipe {
        /// Diameter (m).
        diameter_m: f64,
    },
    /// A beam along u under the ceiling: `z_min` its underside, `z_max` the
    /// ceiling.
    Beam,
    /// A duct or cable tray hung along u: `z_min` its underside, `z_max` its
    /// top.
    Duct,
    /// A standing tank, boiler or cylinder of radius `half_extent_xy[0]`,
    /// from the floor to `z_max`.
    Tank,
    /// A guard rail or handrail along u: posts and rails from their foot
    /// `z_min` up to `z_max`.
    Railing,
}

/// What a [`LandmarkKind::WallMounted`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MountedItem {
    /// A radiator, 0.1-0.2 m above the floor.
    Radiator,
    /// A wall cabinet (over a worktop, a mirror cabinet).
    Cabinet,
    /// A fuse box, control panel, switch or extinguisher box.
    Box,
    /// A single shelf.
    Shelf,
    /// A wash basin, free floor under it.
    Basin,
    /// A whiteboard, pin board or tool board.
    Board,
    /// Coats hanging from hooks.
    Coats,
    /// A wall-hung toilet.
    Toilet,
}

impl MountedItem {
    /// snake_case name.
    pub fn name(&self) -> &'static str {
        match self {
            MountedItem::Radiator => "radiator",
            MountedItem::Cabinet => "cabinet",
            MountedItem::Box => "box",
            MountedItem::Shelf => "shelf",
            MountedItem::Basin => "basin",
            MountedItem::Board => "board",
            MountedItem::Coats => "coats",
            MountedItem::Toilet => "toilet",
        }
    }
}

impl LandmarkKind {
    /// snake_case name of the kind.
    pub fn name(&self) -> &'static str {
        match self {
            LandmarkKind::ClearFloor => "clear_floor",
            LandmarkKind::Level => "level",
            LandmarkKind::Ramp { .. } => "ramp",
            LandmarkKind::Stairs { .. } => "stairs",
            LandmarkKind::Wall => "wall",
            LandmarkKind::Doorway => "doorway",
            LandmarkKind::Ceiling => "ceiling",
            LandmarkKind::Pillar { .. } => "pillar",
            LandmarkKind::Heap => "heap",
            LandmarkKind::Box => "box",
            LandmarkKind::Pallet => "pallet",
            LandmarkKind::Cable { .. } => "cable",
            LandmarkKind::Pipe { .. } => "pipe",
            LandmarkKind::Clutter => "clutter",
            LandmarkKind::Hole => "hole",
            LandmarkKind::RoughGround { .. } => "rough_ground",
            LandmarkKind::Table { .. } => "table",
            LandmarkKind::Chair { .. } => "chair",
            LandmarkKind::Shelf { .. } => "shelf",
            LandmarkKind::Bed { .. } => "bed",
            LandmarkKind::DoorFrame => "door_frame",
            LandmarkKind::DoorLeaf => "door_leaf",
            LandmarkKind::WallMounted { .. } => "wall_mounted",
            LandmarkKind::OverheadPipe { .. } => "overhead_pipe",
            LandmarkKind::Beam => "beam",
            LandmarkKind::Duct => "duct",
            LandmarkKind::Tank => "tank",
            LandmarkKind::Railing => "railing",
        }
    }
}

/// Generates procedural environment `seed`: kind `PROCEDURAL_KINDS[seed % 6]`,
/// or an interior kind for a seed in [`INTERIOR_SEEDS`] ([`procedural_kind`]);
/// layout, content and noise all drawn from the seed, identical bit for bit
/// for the same seed and parameters.
pub fn procedural(seed: u64, params: &ProceduralParams) -> Result<Environment> {
    params.validate()?;
    let (kind, compose) = kind_and_composer(seed);
    let root = Rng::new(seed);
    let mut layout = Layout::new(params.size_m, root.fork(STREAM_LAYOUT));
    compose(&mut layout);
    let mut xyz = layout.render(params, &root.fork(STREAM_SAMPLING));
    let symmetry = Symmetry::draw(&mut root.fork(STREAM_SYMMETRY), params.size_m);
    for p in &mut xyz {
        let (x, y) = symmetry.point(f64::from(p[0]), f64::from(p[1]));
        (p[0], p[1]) = (x as f32, y as f32);
    }
    let landmarks = layout
        .landmarks
        .into_iter()
        .map(|l| symmetry.landmark(l))
        .collect();
    let (bounds_min, bounds_max) = bounds(&xyz)?;
    Ok(Environment {
        name: format!("procedural:{seed} ({kind})"),
        kind: kind.to_string(),
        seed,
        params: *params,
        cloud: PointCloud::from_xyz(xyz),
        bounds_min,
        bounds_max,
        landmarks,
    })
}

const STREAM_LAYOUT: u64 = 1;
const STREAM_SAMPLING: u64 = 2;
const STREAM_SYMMETRY: u64 = 3;

/// One composition function per kind, in [`PROCEDURAL_KINDS`] order.
const COMPOSERS: [fn(&mut Layout); 6] = [offices, split_level, yard, hall, excavation, mixed];

/// One composition function per interior kind, in [`INTERIOR_KINDS`] order.
const INTERIOR_COMPOSERS: [fn(&mut Layout); 3] = [office, apartment, plant_room];

fn bounds(xyz: &[[f32; 3]]) -> Result<([f64; 3], [f64; 3])> {
    if xyz.is_empty() {
        return Err(Error::invalid("params", "the environment has no points"));
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in xyz {
        for k in 0..3 {
            lo[k] = lo[k].min(f64::from(p[k]));
            hi[k] = hi[k].max(f64::from(p[k]));
        }
    }
    Ok((lo, hi))
}

// ---------------------------------------------------------------------------
// Plane geometry
// ---------------------------------------------------------------------------

/// An axis-aligned rectangle in the x-y plane (m).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    min: [f64; 2],
    max: [f64; 2],
}

impl Aabb {
    fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Self {
            min: [x0.min(x1), y0.min(y1)],
            max: [x0.max(x1), y0.max(y1)],
        }
    }

    /// Grown by `m` on every side (shrunk for negative `m`).
    fn expand(self, m: f64) -> Self {
        Self {
            min: [self.min[0] - m, self.min[1] - m],
            max: [self.max[0] + m, self.max[1] + m],
        }
    }

    fn size(&self) -> [f64; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }

    fn area(&self) -> f64 {
        let [w, h] = self.size();
        w.max(0.0) * h.max(0.0)
    }

    fn overlaps(&self, o: &Aabb) -> bool {
        self.min[0] < o.max[0]
            && o.min[0] < self.max[0]
            && self.min[1] < o.max[1]
            && o.min[1] < self.max[1]
    }

    fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }
}

/// An oriented rectangle: centre, half extents along its axes u and v, and
/// the direction of u.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect2 {
    centre: [f64; 2],
    half: [f64; 2],
    cos: f64,
    sin: f64,
}

impl Rect2 {
    fn new(centre: [f64; 2], half: [f64; 2], heading: f64) -> Self {
        let (sin, cos) = heading.sin_cos();
        Self {
            centre,
            half,
            cos,
            sin,
        }
    }

    fn axis_aligned(a: Aabb) -> Self {
        Self {
            centre: [0.5 * (a.min[0] + a.max[0]), 0.5 * (a.min[1] + a.max[1])],
            half: [0.5 * (a.max[0] - a.min[0]), 0.5 * (a.max[1] - a.min[1])],
            cos: 1.0,
            sin: 0.0,
        }
    }

    fn heading(&self) -> f64 {
        self.sin.atan2(self.cos)
    }

    fn local(&self, x: f64, y: f64) -> [f64; 2] {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        [
            dx * self.cos + dy * self.sin,
            -dx * self.sin + dy * self.cos,
        ]
    }

    fn inside(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let [u, v] = self.local(x, y);
        (u.abs() <= self.half[0] && v.abs() <= self.half[1]).then_some([u, v])
    }

    fn world(&self, u: f64, v: f64) -> [f64; 2] {
        [
            self.centre[0] + u * self.cos - v * self.sin,
            self.centre[1] + u * self.sin + v * self.cos,
        ]
    }

    fn aabb(&self) -> Aabb {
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
    fn probes(&self) -> [[f64; 2]; 9] {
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
fn axis_dir(heading: f64) -> [f64; 2] {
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

fn wrap_angle(a: f64) -> f64 {
    let a = a.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

/// One of the eight symmetries of the square `[0, size]²`: an optional mirror
/// (y -> size - y) followed by `quarter_turns` counter-clockwise quarter
/// turns about the centre.
#[derive(Debug, Clone, Copy)]
struct Symmetry {
    quarter_turns: u8,
    mirror: bool,
    size: f64,
}

impl Symmetry {
    fn draw(rng: &mut Rng, size: f64) -> Self {
        let k = rng.below(8);
        Self {
            quarter_turns: (k % 4) as u8,
            mirror: k >= 4,
            size,
        }
    }

    fn point(&self, x: f64, y: f64) -> (f64, f64) {
        let s = self.size;
        let (x, y) = if self.mirror { (x, s - y) } else { (x, y) };
        match self.quarter_turns {
            0 => (x, y),
            1 => (s - y, x),
            2 => (s - x, s - y),
            _ => (y, s - x),
        }
    }

    fn heading(&self, h: f64) -> f64 {
        let h = if self.mirror { -h } else { h };
        wrap_angle(h + f64::from(self.quarter_turns) * FRAC_PI_2)
    }

    fn landmark(&self, mut l: Landmark) -> Landmark {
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

// ---------------------------------------------------------------------------
// Ground and shapes: the height field
// ---------------------------------------------------------------------------

/// Smooth 2-D value noise in [-1, 1] on a square lattice of `cell` metres.
#[derive(Debug, Clone)]
struct ValueNoise {
    n: usize,
    inv_cell: f64,
    values: Vec<f32>,
}

impl ValueNoise {
    fn new(rng: &mut Rng, extent_m: f64, cell_m: f64) -> Self {
        let n = (extent_m / cell_m).ceil() as usize + 4;
        let values = (0..n * n).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        Self {
            n,
            inv_cell: 1.0 / cell_m,
            values,
        }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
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

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// The bare ground: a level, optionally with smooth terrain and fine grit.
#[derive(Debug, Clone)]
struct Ground {
    /// Mean level (m).
    level: f64,
    /// Terrain octaves: noise and amplitude (m).
    octaves: Vec<(ValueNoise, f64)>,
    /// Fine texture (6 cm cells), also used on heaps.
    texture: ValueNoise,
    /// Amplitude of the texture on the bare ground (m).
    grit: f64,
}

impl Ground {
    fn height(&self, x: f64, y: f64) -> f64 {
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
enum Layer {
    Ground,
    Heap,
    Solid,
}

#[derive(Debug, Clone, Copy)]
enum Area {
    Rect(Rect2),
    Disc { centre: [f64; 2], radius: f64 },
}

/// The height of a shape over its area.
#[derive(Debug, Clone, Copy)]
enum Form {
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
struct Shape {
    area: Area,
    form: Form,
    layer: Layer,
    /// False for tops hidden in the ceiling (walls, pillars).
    top_visible: bool,
    aabb: Aabb,
}

impl Shape {
    fn new(area: Area, form: Form, layer: Layer, top_visible: bool) -> Self {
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
    fn height(&self, x: f64, y: f64, below: f64, ground: &Ground) -> Option<f64> {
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

const PALLET_HALF_M: [f64; 2] = [0.6, 0.4];
const PALLET_HEIGHT_M: f64 = 0.144;

/// The ground plus shapes sorted by layer: the height field.
struct Field<'a> {
    ground: &'a Ground,
    shapes: &'a [Shape],
}

impl Field<'_> {
    /// Height at `(x, y)` from the shapes listed in `idx` (ascending), and
    /// whether the top there is visible.
    fn height(&self, idx: &[u32], x: f64, y: f64) -> (f64, bool) {
        self.combine(idx.iter().map(|&k| &self.shapes[k as usize]), x, y)
    }

    /// Height at `(x, y)` from all shapes.
    fn height_all(&self, x: f64, y: f64) -> f64 {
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
    fn shapes_in(&self, region: &Aabb) -> Vec<u32> {
        (0..self.shapes.len() as u32)
            .filter(|&k| self.shapes[k as usize].aabb.overlaps(region))
            .collect()
    }
}

// ---------------------------------------------------------------------------
// Surface sampling
// ---------------------------------------------------------------------------

/// Lattice points per tile side: tiles bound the shapes each point tests
/// and are the unit of parallel work.
const TILE: usize = 64;
/// Jitter of a lattice point, as a fraction of the spacing either way.
const JITTER: f64 = 0.3;
/// Bisection steps locating a vertical face between two lattice points.
const BISECTIONS: usize = 12;
/// Bands of a vertical face by height above its foot: top of the band (m)
/// and spacing multiplier.
const FACE_BANDS: [(f64, f64); 3] = [
    (FINE_FACE_HEIGHT_M, 1.0),
    (MID_FACE_HEIGHT_M, 2.0),
    (f64::INFINITY, COARSE_SPACING_FACTOR),
];

/// The jittered sampling lattice over `[0, size]²`.
#[derive(Debug, Clone, Copy)]
struct Lattice {
    /// Points per side.
    n: usize,
    /// Distance between points (m).
    step: f64,
}

/// One height-field sample.
#[derive(Debug, Clone, Copy)]
struct Sample {
    x: f64,
    y: f64,
    z: f64,
    visible: bool,
}

/// The random stream of lattice point `(i, j)`, sub-stream `k` (0: position,
/// 1: top noise, 2 and 3: faces towards +x and +y).
fn lattice_rng(base: &Rng, i: usize, j: usize, k: u64) -> Rng {
    base.fork(((i as u64) << 34) | ((j as u64) << 4) | k)
}

/// Samples the height field: its visible tops and its vertical faces.
///
/// Work is split by tiles over threads; every point's randomness comes from
/// its own lattice stream and tiles are concatenated in order, so the result
/// does not depend on the number of threads.
fn sample_height_field(
    field: &Field,
    lattice: Lattice,
    noise: f64,
    rng: &Rng,
    threads: usize,
) -> Vec<[f32; 3]> {
    let tiles_per_side = lattice.n.div_ceil(TILE);
    let tiles: Vec<(usize, usize)> = (0..tiles_per_side)
        .flat_map(|ti| (0..tiles_per_side).map(move |tj| (ti, tj)))
        .collect();
    let threads = threads.clamp(1, tiles.len());
    let chunk = tiles.len().div_ceil(threads);
    let parts: Vec<Vec<[f32; 3]>> = std::thread::scope(|scope| {
        let handles: Vec<_> = tiles
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    let mut out = Vec::new();
                    let mut buf = Vec::new();
                    for &tile in part {
                        sample_tile(field, lattice, noise, rng, tile, &mut buf, &mut out);
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    parts.concat()
}

fn sample_tile(
    field: &Field,
    lat: Lattice,
    noise: f64,
    rng: &Rng,
    (ti, tj): (usize, usize),
    buf: &mut Vec<Sample>,
    out: &mut Vec<[f32; 3]>,
) {
    let (i0, j0) = (ti * TILE, tj * TILE);
    let (i1, j1) = ((i0 + TILE).min(lat.n), (j0 + TILE).min(lat.n));
    // one more row and column: the neighbours faces are looked for towards
    let (ie, je) = ((i1 + 1).min(lat.n), (j1 + 1).min(lat.n));
    let h = lat.step;
    let region = Aabb::new(i0 as f64 * h, j0 as f64 * h, ie as f64 * h, je as f64 * h).expand(h);
    let idx = field.shapes_in(&region);
    let w = je - j0;
    buf.clear();
    for i in i0..ie {
        for j in j0..je {
            let mut r = lattice_rng(rng, i, j, 0);
            let x = (i as f64 + 0.5 + JITTER * (2.0 * r.uniform() - 1.0)) * h;
            let y = (j as f64 + 0.5 + JITTER * (2.0 * r.uniform() - 1.0)) * h;
            let (z, visible) = field.height(&idx, x, y);
            buf.push(Sample { x, y, z, visible });
        }
    }
    let cliff = 1.5 * h;
    for i in i0..i1 {
        for j in j0..j1 {
            let a = buf[(i - i0) * w + (j - j0)];
            if a.visible {
                let z = a.z + noise * lattice_rng(rng, i, j, 1).normal();
                out.push([a.x as f32, a.y as f32, z as f32]);
            }
            for (k, (di, dj)) in [(2, (1, 0)), (3, (0, 1))] {
                let (ib, jb) = (i + di, j + dj);
                if ib >= ie || jb >= je {
                    continue;
                }
                let b = buf[(ib - i0) * w + (jb - j0)];
                if (a.z - b.z).abs() > cliff {
                    let mut r = lattice_rng(rng, i, j, k);
                    sample_face(field, &idx, a, b, cliff, h, noise, &mut r, out);
                }
            }
        }
    }
}

/// Samples the vertical face between samples `a` and `b`, if there is one:
/// its position is found by bisection, its extent from the heights either
/// side of it.
#[allow(clippy::too_many_arguments)]
fn sample_face(
    field: &Field,
    idx: &[u32],
    a: Sample,
    b: Sample,
    cliff: f64,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let (mut lo, mut hi, mut z_a, mut z_b) = (0.0, 1.0, a.z, b.z);
    for _ in 0..BISECTIONS {
        let t = 0.5 * (lo + hi);
        let (z, _) = field.height(idx, lerp(a.x, b.x, t), lerp(a.y, b.y, t));
        if (z - a.z).abs() <= (z - b.z).abs() {
            (lo, z_a) = (t, z);
        } else {
            (hi, z_b) = (t, z);
        }
    }
    let (foot, top) = (z_a.min(z_b), z_a.max(z_b));
    if top - foot <= cliff {
        return; // a steep slope, not a step
    }
    let t = 0.5 * (lo + hi);
    let (x, y) = (lerp(a.x, b.x, t), lerp(a.y, b.y, t));
    let len = (b.x - a.x).hypot(b.y - a.y).max(1e-12);
    let normal = [(b.x - a.x) / len, (b.y - a.y) / len];
    sample_column([x, y], normal, foot, top, spacing, noise, rng, out);
}

/// Points on the vertical segment `foot..top` at `xy`, thinning out with
/// height by [`FACE_BANDS`]; noise along the horizontal `normal`.
#[allow(clippy::too_many_arguments)]
fn sample_column(
    xy: [f64; 2],
    normal: [f64; 2],
    foot: f64,
    top: f64,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let height = top - foot;
    let mut band_lo = 0.0;
    for (band_top, factor) in FACE_BANDS {
        let band_hi = band_top.min(height);
        if band_hi <= band_lo {
            break;
        }
        // a factor f thins both ways: every f-th column, f x spacing apart
        if factor == 1.0 || rng.chance(1.0 / factor) {
            let step = factor * spacing;
            let count = ((band_hi - band_lo) / step).ceil() as usize;
            for k in 0..count {
                let dz = band_lo + (k as f64 + rng.uniform()) * step;
                if dz < band_hi {
                    let e = noise * rng.normal();
                    out.push([
                        (xy[0] + e * normal[0]) as f32,
                        (xy[1] + e * normal[1]) as f32,
                        (foot + dz) as f32,
                    ]);
                }
            }
        }
        band_lo = band_hi;
    }
}

/// A tube (cable, pipe) along a polyline centreline.
#[derive(Debug, Clone)]
struct Tube {
    path: Vec<[f64; 3]>,
    radius: f64,
    /// Sampled all round (overhead pipes, rails); otherwise the bottom,
    /// where it rests on the floor, is left out.
    full: bool,
    /// Spacing multiplier along and around it (1 for what lies on the
    /// floor; by [`band_factor`] for what hangs higher).
    coarseness: f64,
}

/// Spacing multiplier of a surface `h` m above its floor, by the bands of
/// the vertical faces ([`FACE_BANDS`]).
fn band_factor(h: f64) -> f64 {
    FACE_BANDS
        .iter()
        .find(|(top, _)| h < *top)
        .map_or(COARSE_SPACING_FACTOR, |&(_, f)| f)
}

/// A flat parallelogram `origin + s e1 + t e2`, `s, t` in [0, 1], sampled at
/// `coarseness` x spacing.
#[derive(Debug, Clone, Copy)]
struct Panel {
    origin: [f64; 3],
    e1: [f64; 3],
    e2: [f64; 3],
    coarseness: f64,
}

fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn cross3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn axpy3(p: [f64; 3], s: f64, d: [f64; 3]) -> [f64; 3] {
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

/// Samples a panel on a jittered lattice; noise along its normal.
fn sample_panel(p: &Panel, spacing: f64, noise: f64, rng: &mut Rng, out: &mut Vec<[f32; 3]>) {
    let step = spacing * p.coarseness;
    let n1 = (norm3(p.e1) / step).ceil().max(1.0) as usize;
    let n2 = (norm3(p.e2) / step).ceil().max(1.0) as usize;
    let c = cross3(p.e1, p.e2);
    let normal = [c[0] / norm3(c), c[1] / norm3(c), c[2] / norm3(c)];
    for a in 0..n1 {
        for b in 0..n2 {
            let s = (a as f64 + 0.5 + JITTER * (2.0 * rng.uniform() - 1.0)) / n1 as f64;
            let t = (b as f64 + 0.5 + JITTER * (2.0 * rng.uniform() - 1.0)) / n2 as f64;
            let q = axpy3(axpy3(p.origin, s, p.e1), t, p.e2);
            let q = axpy3(q, noise * rng.normal(), normal);
            out.push([q[0] as f32, q[1] as f32, q[2] as f32]);
        }
    }
}

/// Samples a tube: rings `spacing` apart along the centreline, points about
/// `spacing` apart (at least 8) around each ring, leaving out the bottom
/// where it rests on the floor unless [`Tube::full`]; noise along the radius.
fn sample_tube(tube: &Tube, spacing: f64, noise: f64, rng: &mut Rng, out: &mut Vec<[f32; 3]>) {
    let spacing = spacing * tube.coarseness;
    let r = tube.radius;
    let around = ((TAU * r / spacing).ceil() as usize).max(8);
    let mut s = spacing * rng.uniform(); // arc length of the next ring along the segment
    for seg in tube.path.windows(2) {
        let d = sub3(seg[1], seg[0]);
        let len = norm3(d);
        if len < 1e-9 {
            continue;
        }
        let t = [d[0] / len, d[1] / len, d[2] / len];
        let (side, up) = if t[0].hypot(t[1]) >= 1e-6 {
            let h = t[0].hypot(t[1]).max(1e-9);
            let side = [-t[1] / h, t[0] / h, 0.0];
            (side, cross3(t, side))
        } else {
            // a vertical segment: any horizontal frame
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        };
        while s < len {
            let c = axpy3(seg[0], s, t);
            let phase = rng.uniform();
            for k in 0..around {
                let (sn, cs) = ((k as f64 + phase) / around as f64 * TAU).sin_cos();
                if sn < -0.6 && !tube.full {
                    continue;
                }
                let radial = [
                    side[0] * cs + up[0] * sn,
                    side[1] * cs + up[1] * sn,
                    up[2] * sn,
                ];
                let q = axpy3(c, r + noise * rng.normal(), radial);
                out.push([q[0] as f32, q[1] as f32, q[2] as f32]);
            }
            s += spacing;
        }
        s -= len;
    }
}

// ---------------------------------------------------------------------------
// Layout: placing things
// ---------------------------------------------------------------------------

/// A footprint later objects must keep off.
#[derive(Debug, Clone, Copy)]
struct Reserved {
    aabb: Aabb,
    /// Cables stop at it too (false for the passage through a doorway).
    blocks_cables: bool,
    /// A wall's: things placed against a wall ([`Layout::spot_on_wall`])
    /// may stand in it.
    wall: bool,
}

/// A wall's build: thickness, top height, and whether the top meets the
/// ceiling (and so is hidden, and doorways get lintels).
#[derive(Debug, Clone, Copy)]
struct WallSpec {
    thickness: f64,
    top: f64,
    ceiling: bool,
}

/// A doorway in a wall: centre (m along the wall from its start) and width.
#[derive(Debug, Clone, Copy)]
struct Door {
    at: f64,
    width: f64,
}

/// What to put in a region.
#[derive(Debug, Clone, Copy, Default)]
struct Contents {
    clear_floors: usize,
    heaps: usize,
    pallets: usize,
    box_stacks: usize,
    pipes: usize,
    clutter: usize,
}

/// Attempts at finding a free spot before giving up on an object.
const PLACEMENT_TRIES: usize = 60;
/// Step along a cable's centreline (m).
const CABLE_STEP_M: f64 = 0.05;

/// An environment being composed, in the canonical frame (before the
/// symmetry).
struct Layout {
    size: f64,
    rng: Rng,
    ground: Ground,
    /// Sorted by layer, placement order within a layer.
    shapes: Vec<Shape>,
    tubes: Vec<Tube>,
    panels: Vec<Panel>,
    landmarks: Vec<Landmark>,
    reserved: Vec<Reserved>,
}

impl Layout {
    fn new(size: f64, mut rng: Rng) -> Self {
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
        }
    }

    /// Samples everything into points (canonical frame, inside the footprint).
    fn render(&self, params: &ProceduralParams, rng: &Rng) -> Vec<[f32; 3]> {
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

    fn footprint(&self) -> Aabb {
        Aabb::new(0.0, 0.0, self.size, self.size)
    }

    /// Uneven ground: smooth terrain of peak `amplitude` about `level`, with
    /// fine `grit`.
    fn set_terrain(&mut self, amplitude: f64, level: f64, grit: f64) {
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

    fn height_at(&self, p: [f64; 2]) -> f64 {
        let field = Field {
            ground: &self.ground,
            shapes: &self.shapes,
        };
        field.height_all(p[0], p[1])
    }

    fn max_height_under(&self, r: &Rect2) -> f64 {
        r.probes()
            .iter()
            .map(|&p| self.height_at(p))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn min_height_under(&self, r: &Rect2) -> f64 {
        r.probes()
            .iter()
            .map(|&p| self.height_at(p))
            .fold(f64::INFINITY, f64::min)
    }

    fn add_shape(&mut self, area: Area, form: Form, layer: Layer, top_visible: bool) {
        let at = self.shapes.partition_point(|s| s.layer <= layer);
        self.shapes
            .insert(at, Shape::new(area, form, layer, top_visible));
    }

    fn mark(&mut self, kind: LandmarkKind, r: &Rect2, z_min: f64, z_max: f64) {
        self.landmarks.push(landmark(kind, r, z_min, z_max));
    }

    // ---- free space ------------------------------------------------------

    fn is_free(&self, a: &Aabb) -> bool {
        self.footprint().expand(1e-9).contains(a.min)
            && self.footprint().expand(1e-9).contains(a.max)
            && self.reserved.iter().all(|r| !r.aabb.overlaps(a))
    }

    fn reserve(&mut self, aabb: Aabb, blocks_cables: bool) {
        self.reserved.push(Reserved {
            aabb,
            blocks_cables,
            wall: false,
        });
    }

    /// Keeps a strip either side of each edge of `r` free (drop-offs, pit
    /// rims), so nothing straddles an edge.
    fn reserve_edges(&mut self, r: &Rect2, margin: f64) {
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

    fn cable_free(&self, p: [f64; 2], radius: f64) -> bool {
        self.reserved
            .iter()
            .all(|r| !r.blocks_cables || !r.aabb.expand(radius).contains(p))
    }

    /// A free spot in `region` for a rectangle of half extents `half`, keeping
    /// `margin` from everything reserved; random heading unless given.
    fn find_spot(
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
    fn find_spot_shrinking(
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

    // ---- structure ---------------------------------------------------------

    /// A doorway of random width 0.8-1.2 m centred somewhere in `lo..hi` (m
    /// along a wall), or none if that span is too short.
    fn random_door(&mut self, lo: f64, hi: f64) -> Option<Door> {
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
    fn wall(&mut self, from: [f64; 2], to: [f64; 2], spec: WallSpec, doors: &[Door]) {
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

    fn doorway(&mut self, from: [f64; 2], dir: [f64; 2], door: Door, spec: WallSpec) {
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
    fn lintel(&mut self, gap: &Rect2, head: f64, top: f64) {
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
    fn perimeter(&mut self, spec: WallSpec, doors: [Vec<Door>; 4]) {
        let (s, t) = (self.size, spec.thickness);
        let [south, north, west, east] = doors;
        self.wall([0.0, t / 2.0], [s, t / 2.0], spec, &south);
        self.wall([0.0, s - t / 2.0], [s, s - t / 2.0], spec, &north);
        self.wall([t / 2.0, t], [t / 2.0, s - t], spec, &west);
        self.wall([s - t / 2.0, t], [s - t / 2.0, s - t], spec, &east);
    }

    fn ceiling(&mut self, area: Aabb, z: f64) {
        let [w, d] = area.size();
        self.panels.push(Panel {
            origin: [area.min[0], area.min[1], z],
            e1: [w, 0.0, 0.0],
            e2: [0.0, d, 0.0],
            coarseness: COARSE_SPACING_FACTOR,
        });
        self.mark(LandmarkKind::Ceiling, &Rect2::axis_aligned(area), z, z);
    }

    fn pillar(&mut self, centre: [f64; 2], width: f64, round: bool, spec: WallSpec) -> bool {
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

    /// A raised or lowered floor over `r` at height `z`. Its edges are to be
    /// kept clear with [`Layout::reserve_edges`] once its ramps and stairs
    /// are placed.
    fn level(&mut self, r: Rect2, z: f64) {
        self.add_shape(Area::Rect(r), Form::Flat(z), Layer::Ground, true);
        self.mark(LandmarkKind::Level, &r, z, z);
    }

    /// A ramp over `r` rising along its u axis from `z_low` to `z_high`.
    fn ramp(&mut self, r: Rect2, z_low: f64, z_high: f64) {
        self.add_shape(
            Area::Rect(r),
            Form::Ramp { z_low, z_high },
            Layer::Ground,
            true,
        );
        let angle_rad = ((z_high - z_low) / (2.0 * r.half[0])).atan();
        self.mark(LandmarkKind::Ramp { angle_rad }, &r, z_low, z_high);
        self.reserve(r.aabb().expand(0.2), true);
    }

    /// A flight of `steps` risers from `z_low`, rising along the u axis of a
    /// rectangle centred at `centre` (its length is `steps * tread`).
    fn stairs(
        &mut self,
        centre: [f64; 2],
        heading: f64,
        width: f64,
        z_low: f64,
        (steps, riser, tread): (u32, f64, f64),
    ) {
        let r = Rect2::new(
            centre,
            [0.5 * f64::from(steps) * tread, 0.5 * width],
            heading,
        );
        self.add_shape(
            Area::Rect(r),
            Form::Stairs {
                z_low,
                riser,
                tread,
                steps,
            },
            Layer::Ground,
            true,
        );
        let kind = LandmarkKind::Stairs {
            riser_m: riser,
            tread_m: tread,
            steps,
        };
        self.mark(kind, &r, z_low, z_low + f64::from(steps) * riser);
        self.reserve(r.aabb().expand(0.2), true);
    }

    /// A flight `(steps, riser, tread)` for an exact `rise` (m): risers by
    /// [`steps_for`], a tread of 0.25-0.3 m.
    fn flight(&mut self, rise: f64) -> (u32, f64, f64) {
        let (steps, riser) = steps_for(rise);
        let tread = self.rng.range(0.25, 0.3);
        (steps, riser, tread)
    }

    /// A flight of stairs rising along `heading` whose top step ends at
    /// `top_edge` (the foot of the upper floor's edge), as [`Layout::stairs`].
    fn stairs_to_edge(
        &mut self,
        top_edge: [f64; 2],
        heading: f64,
        width: f64,
        z_low: f64,
        flight: (u32, f64, f64),
    ) {
        let run = f64::from(flight.0) * flight.2;
        let d = axis_dir(heading);
        let centre = [
            top_edge[0] - d[0] * run / 2.0,
            top_edge[1] - d[1] * run / 2.0,
        ];
        self.stairs(centre, heading, width, z_low, flight);
    }

    /// A ramp `len` long and `width` wide rising along `heading` from `z_low`
    /// to `z_high`, its top end at `top_edge`, as [`Layout::ramp`].
    fn ramp_to_edge(
        &mut self,
        top_edge: [f64; 2],
        heading: f64,
        len: f64,
        width: f64,
        z_low: f64,
        z_high: f64,
    ) {
        let d = axis_dir(heading);
        let centre = [
            top_edge[0] - d[0] * len / 2.0,
            top_edge[1] - d[1] * len / 2.0,
        ];
        let r = Rect2::new(centre, [len / 2.0, width / 2.0], heading);
        self.ramp(r, z_low, z_high);
    }

    /// A pit with a flat bottom `depth` below the floor at its centre.
    fn pit(&mut self, r: Rect2, depth: f64) {
        let rim = self.height_at(r.centre);
        self.add_shape(Area::Rect(r), Form::Flat(rim - depth), Layer::Ground, true);
        self.mark(LandmarkKind::Hole, &r, rim - depth, rim);
        self.reserve(r.aabb().expand(0.1), true);
    }

    /// A pit of random size (`a` by `b`, m, each drawn from its range) and
    /// depth somewhere in `region`.
    fn random_pit(&mut self, region: Aabb, a: (f64, f64), b: (f64, f64), depth: (f64, f64)) {
        let half = [
            0.5 * self.rng.range(a.0, a.1),
            0.5 * self.rng.range(b.0, b.1),
        ];
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        let depth = self.rng.range(depth.0, depth.1);
        if let Some((r, _)) = self.find_spot_shrinking(region, half, Some(heading), 0.3, 0.5) {
            self.pit(r, depth);
        }
    }

    /// A trench following the terrain, of random heading, in `region`.
    fn trench(&mut self, region: Aabb, width: (f64, f64), length: (f64, f64), depth: (f64, f64)) {
        let half = [
            0.5 * self.rng.range(length.0, length.1),
            0.5 * self.rng.range(width.0, width.1),
        ];
        let depth = self.rng.range(depth.0, depth.1);
        let Some(r) = self.find_spot(region, half, None, 0.3) else {
            return;
        };
        let rim = self.height_at(r.centre);
        self.add_shape(Area::Rect(r), Form::Lowered(depth), Layer::Ground, true);
        self.mark(LandmarkKind::Hole, &r, rim - depth, rim);
        self.reserve(r.aabb().expand(0.1), true);
    }

    // ---- content -----------------------------------------------------------

    fn furnish(&mut self, region: Aabb, c: Contents) {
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
    fn clear_floor(&mut self, region: Aabb) {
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
    fn slab(&mut self, region: Aabb, side: (f64, f64)) {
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
    fn heap(&mut self, region: Aabb) {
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
    fn add_box(&mut self, r: Rect2, z: f64, h: f64) {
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
    fn pallet(&mut self, region: Aabb) {
        if let Some(r) = self.find_spot(region, PALLET_HALF_M, None, 0.15) {
            self.pallet_at(r);
        }
    }

    /// An EUR pallet (or a stack of 2-5 empty ones) at `r`, maybe loaded with
    /// boxes.
    fn pallet_at(&mut self, r: Rect2) {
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
    fn pipe(&mut self, region: Aabb, diameter: (f64, f64), length: (f64, f64)) {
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
    fn pipe_bundle(&mut self, region: Aabb, diameter: (f64, f64)) {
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
    fn clutter(&mut self, region: Aabb) {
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
    fn small_block(&mut self, r: Rect2, h: f64) {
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
    fn cables(&mut self, region: Aabb, count: usize) {
        for _ in 0..count {
            self.cable(region);
        }
    }

    /// A loose cable, 1-3 cm thick, along a smooth random curve on the floor
    /// from a free start point until it has its length or meets an obstacle,
    /// an edge or the region's border.
    fn cable(&mut self, region: Aabb) {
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

    // ---- helpers shared by the kinds --------------------------------------

    fn wall_spec(&mut self, top: f64, ceiling: bool) -> WallSpec {
        WallSpec {
            thickness: self.rng.range(0.1, 0.2),
            top,
            ceiling,
        }
    }

    /// Clutter pieces for a region: `per_m2` of its area.
    fn clutter_count(&mut self, region: Aabb, per_m2: f64) -> usize {
        let mean = region.area() * per_m2;
        (mean * self.rng.range(0.7, 1.3)).round() as usize
    }

    fn some(&mut self, lo: usize, hi: usize) -> usize {
        lo + self.rng.below((hi - lo + 1) as u64) as usize
    }
}

const BRICK_HALF_M: [f64; 2] = [0.1075, 0.05125];
const BRICK_HEIGHT_M: f64 = 0.065;

fn landmark(kind: LandmarkKind, r: &Rect2, z_min: f64, z_max: f64) -> Landmark {
    Landmark {
        kind,
        centre_xy: r.centre,
        half_extent_xy: r.half,
        heading_rad: wrap_angle(r.heading()),
        z_min,
        z_max,
    }
}

/// Risers for an exact `rise` (m): the fewest steps of at most 0.2 m; for a
/// rise of at least 0.3 m the riser is then 0.15-0.2 m (except 0.4-0.45 m).
fn steps_for(rise: f64) -> (u32, f64) {
    let steps = (rise / 0.2).ceil().max(1.0);
    (steps as u32, rise / steps)
}

/// Length of a ramp climbing `rise` (m) at an angle drawn from
/// `angle_range_deg` (degrees), capped at `max_len` (m), which steepens it.
fn ramp_length(rng: &mut Rng, rise: f64, angle_range_deg: (f64, f64), max_len: f64) -> f64 {
    let angle = rng.range(angle_range_deg.0, angle_range_deg.1).to_radians();
    (rise / angle.tan()).min(max_len)
}

// ---------------------------------------------------------------------------
// The kinds
// ---------------------------------------------------------------------------

/// Offices under construction: a corridor along x with rooms either side,
/// doorways into the corridor and between rooms, a ceiling; boxes, pallets,
/// pipes, clutter, cables and floor ducts in the rooms.
fn offices(l: &mut Layout) {
    let s = l.size;
    let top = l.rng.range(2.6, 3.0);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let corridor = l.rng.range(1.6, 2.2);
    let yc = s * l.rng.range(0.4, 0.6);
    let (y_lo, y_hi) = (yc - corridor / 2.0, yc + corridor / 2.0);
    let mut doors: [Vec<Door>; 4] = Default::default();
    let end = if l.rng.chance(0.5) { 2 } else { 3 };
    doors[end].extend(l.random_door(y_lo - t, y_hi - t));
    l.perimeter(spec, doors);
    let mut rooms = Vec::new();
    for (y_wall, y0, y1) in [
        (y_lo - t / 2.0, t, y_lo - t),
        (y_hi + t / 2.0, y_hi + t, s - t),
    ] {
        let spans = room_spans(&mut l.rng, t, s - t, t);
        let mut corridor_doors = Vec::new();
        for (k, &(x0, x1)) in spans.iter().enumerate() {
            corridor_doors.extend(l.random_door(x0 - t, x1 - t));
            if k + 1 < spans.len() {
                let cross_doors: Vec<Door> = if l.rng.chance(0.5) {
                    l.random_door(0.0, y1 - y0).into_iter().collect()
                } else {
                    Vec::new()
                };
                l.wall([x1 + t / 2.0, y0], [x1 + t / 2.0, y1], spec, &cross_doors);
            }
            rooms.push(Aabb::new(x0, y0, x1, y1).expand(-0.05));
        }
        l.wall([t, y_wall], [s - t, y_wall], spec, &corridor_doors);
    }
    let hall = Aabb::new(t, y_lo, s - t, y_hi).expand(-0.05);
    for (k, &room) in rooms.iter().enumerate() {
        let contents = Contents {
            clear_floors: usize::from(k == 0 || l.rng.chance(0.4)),
            pallets: usize::from(l.rng.chance(0.4)),
            box_stacks: l.some(0, 2),
            pipes: l.some(0, 1),
            clutter: l.clutter_count(room, 0.5),
            ..Contents::default()
        };
        l.furnish(room, contents);
        if l.rng.chance(0.35) {
            l.random_pit(room, (0.2, 0.4), (1.2, 3.0), (0.1, 0.3));
        }
    }
    let n = l.clutter_count(hall, 0.1);
    l.furnish(
        hall,
        Contents {
            clutter: n,
            ..Contents::default()
        },
    );
    for room in rooms {
        let n = l.some(1, 3);
        l.cables(room, n);
    }
    let n = l.some(1, 2);
    l.cables(hall, n);
    l.ceiling(l.footprint(), top);
}

/// Rooms along `lo..hi` (m): spans 3.5-6 m wide separated by walls of
/// thickness `t`, the last one taking what is left (at least 3 m).
fn room_spans(rng: &mut Rng, lo: f64, hi: f64, t: f64) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut x0 = lo;
    loop {
        let w = rng.range(3.5, 6.0);
        if x0 + w + t + 3.0 > hi {
            spans.push((x0, hi));
            return spans;
        }
        spans.push((x0, x0 + w));
        x0 += w + t;
    }
}

/// A split-level interior: a raised floor along the east side (canonical
/// frame) joined to the lower floor by a ramp and a flight of stairs, the rest
/// of its edge an unguarded drop-off; a partition across both levels, pillars
/// and a pit on the lower floor, content on both, a ceiling.
fn split_level(l: &mut Layout) {
    let s = l.size;
    let depth = s * l.rng.range(0.35, 0.45);
    let x_edge = s - depth;
    let ramp_max = (x_edge - 1.5).min(0.6 * s);
    let angle = l.rng.range(5.0f64, 20.0).to_radians();
    let z_up = l.rng.range(0.6, 1.2).min(ramp_max * angle.tan()).max(0.45);
    let top = z_up + l.rng.range(2.5, 2.9);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let mut doors: [Vec<Door>; 4] = Default::default();
    doors[2].extend(l.random_door(0.0, s - 2.0 * t));
    l.perimeter(spec, doors);
    let upper_floor = Rect2::axis_aligned(Aabb::new(x_edge, 0.0, s, s));
    l.level(upper_floor, z_up);
    let yw = s * l.rng.range(0.45, 0.55);
    let partition_doors: Vec<Door> = [
        l.random_door(0.3, x_edge - t - 2.0),
        l.random_door(x_edge - t + 0.5, s - 2.0 * t),
    ]
    .into_iter()
    .flatten()
    .collect();
    l.wall([t, yw], [s - t, yw], spec, &partition_doors);
    // ramp in the north half, stairs in the south half, both ending at the edge
    let ramp_len = (z_up / angle.tan()).min(ramp_max);
    let ramp_w = l.rng.range(1.5, 2.4).min(s - t - yw - 1.2);
    let ramp_y = l
        .rng
        .range(yw + 0.6 + ramp_w / 2.0, s - t - 0.6 - ramp_w / 2.0);
    l.ramp_to_edge([x_edge, ramp_y], 0.0, ramp_len, ramp_w, 0.0, z_up);
    let flight = l.flight(z_up);
    let stairs_w = l.rng.range(1.0, 1.6);
    let stairs_y = l
        .rng
        .range(t + 0.6 + stairs_w / 2.0, yw - 0.6 - stairs_w / 2.0);
    l.stairs_to_edge([x_edge, stairs_y], 0.0, stairs_w, 0.0, flight);
    l.reserve_edges(&upper_floor, 0.3);
    let lower = Aabb::new(t, t, x_edge, s - t).expand(-0.05);
    let upper = Aabb::new(x_edge, t, s - t, s - t).expand(-0.05);
    l.random_pit(lower, (1.0, 2.5), (1.0, 2.0), (0.4, 1.0));
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.6);
    for _ in 0..l.some(2, 3) {
        if let Some(r) = l.find_spot(lower, [width / 2.0; 2], Some(0.0), 0.6) {
            l.pillar(r.centre, width, round, spec);
        }
    }
    for region in [lower, upper] {
        let contents = Contents {
            clear_floors: 1,
            pallets: l.some(0, 2),
            box_stacks: l.some(1, 3),
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.3),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    let n = l.some(2, 4);
    l.cables(lower, n);
    let n = l.some(1, 2);
    l.cables(upper, n);
    l.ceiling(l.footprint(), top);
}

/// An outdoor storage yard: uneven ground with concrete slabs, a site
/// container, gravel and sand heaps, pallet stacks, boxes, pipe bundles, a
/// trench, bricks and debris, cables.
fn yard(l: &mut Layout) {
    let s = l.size;
    let amplitude = l.rng.range(0.05, 0.3);
    let grit = l.rng.range(0.002, 0.006);
    l.set_terrain(amplitude, 0.0, grit);
    let all = l.footprint().expand(-0.2);
    l.slab(all, (2.5, (0.35 * s).min(6.0)));
    if l.rng.chance(0.5) {
        l.slab(all, (2.0, (0.3 * s).min(4.0)));
    }
    let length = if s >= 14.0 { 6.06 } else { 2.99 };
    if let Some(r) = l.find_spot(all, [length / 2.0, 1.22], Some(0.0), 0.5) {
        let floor = l.min_height_under(&r);
        l.add_box(r, floor, 2.59);
        l.reserve(r.aabb().expand(0.05), true);
    }
    l.trench(all, (0.4, 0.8), (0.3 * s, 0.6 * s), (0.5, 1.2));
    let contents = Contents {
        heaps: l.some(2, 4),
        pallets: l.some(2, 4),
        box_stacks: l.some(1, 2),
        pipes: l.some(1, 3),
        clutter: l.clutter_count(all, 0.12),
        ..Contents::default()
    };
    l.furnish(all, contents);
    for _ in 0..l.some(1, 2) {
        l.pipe_bundle(all, (0.1, 0.3));
    }
    let n = l.some(2, 4);
    l.cables(all, n);
}

/// A large hall: a pillar grid, a loading dock along the east wall
/// (canonical frame) reached by a ramp and maybe stairs, an inspection pit,
/// rows of loaded pallets, boxes, clutter, cables, a ceiling.
fn hall(l: &mut Layout) {
    let s = l.size;
    let top = l.rng.range(2.9, 3.2);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    let mut doors: [Vec<Door>; 4] = Default::default();
    for _ in 0..l.some(1, 3) {
        let side = l.rng.below(3) as usize; // the east side holds the dock
        let door = l.random_door(0.0, s - 2.0 * t);
        doors[side].extend(door);
    }
    l.perimeter(spec, doors);
    let dock = l.rng.range(2.0, 3.5).min(0.3 * s);
    let x_edge = s - dock;
    let z_dock = l.rng.range(0.5, 1.0);
    let dock_floor = Rect2::axis_aligned(Aabb::new(x_edge, 0.0, s, s));
    l.level(dock_floor, z_dock);
    let ramp_len = ramp_length(&mut l.rng, z_dock, (5.0, 20.0), 0.4 * s);
    let ramp_w = l.rng.range(2.0, 3.0);
    let ramp_y = l
        .rng
        .range(t + 0.6 + ramp_w / 2.0, s - t - 0.6 - ramp_w / 2.0);
    l.ramp_to_edge([x_edge, ramp_y], 0.0, ramp_len, ramp_w, 0.0, z_dock);
    if l.rng.chance(0.5) {
        let flight = l.flight(z_dock);
        let run = f64::from(flight.0) * flight.2;
        let region = Aabb::new(x_edge - run, t, x_edge, s - t);
        if let Some(r) = l.find_spot(region, [run / 2.0, 0.6], Some(0.0), 0.3) {
            l.stairs(r.centre, 0.0, 1.2, 0.0, flight);
        }
    }
    l.reserve_edges(&dock_floor, 0.3);
    let floor = Aabb::new(t, t, x_edge, s - t).expand(-0.05);
    let pit_len = l.rng.range(3.0, 5.0).min(0.35 * s);
    l.random_pit(floor, (0.8, 1.0), (pit_len, pit_len), (1.0, 1.5));
    // a grid of 5-7.5 m (closer in a small hall); grid points on the ramp,
    // the pit or a doorway are left out, and at least one pillar stands
    let pitch = l.rng.range(5.0, 7.5).min(s / 3.0);
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.6);
    let x0 = t + l.rng.range(1.5, pitch);
    let y0 = t + l.rng.range(1.5, pitch);
    let columns = ((x_edge - 1.0 - x0) / pitch).ceil().max(0.0) as usize;
    let rows = ((s - t - 1.0 - y0) / pitch).ceil().max(0.0) as usize;
    let mut pillars = 0;
    for i in 0..columns {
        for j in 0..rows {
            let centre = [x0 + i as f64 * pitch, y0 + j as f64 * pitch];
            pillars += usize::from(l.pillar(centre, width, round, spec));
        }
    }
    if pillars == 0
        && let Some(r) = l.find_spot(floor, [width / 2.0; 2], Some(0.0), 0.6)
    {
        l.pillar(r.centre, width, round, spec);
    }
    for _ in 0..l.some(1, 2) {
        pallet_row(l, floor);
    }
    let upper = Aabb::new(x_edge, t, s - t, s - t).expand(-0.05);
    for (region, boxes) in [(floor, l.some(2, 4)), (upper, l.some(1, 2))] {
        let contents = Contents {
            clear_floors: 1,
            box_stacks: boxes,
            pallets: 1,
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.15),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    let n = l.some(3, 5);
    l.cables(floor, n);
    l.cables(upper, 1);
    l.ceiling(l.footprint(), top);
}

/// A row of pallets along y, 0.9-1.1 m apart, where there is room.
fn pallet_row(l: &mut Layout, region: Aabb) {
    let x = l.rng.range(
        region.min[0] + 0.8,
        (region.max[0] - 0.8).max(region.min[0] + 0.8),
    );
    let pitch = l.rng.range(0.9, 1.1);
    let count = l.some(3, 6);
    let mut y = l.rng.range(
        region.min[1] + 0.5,
        (region.max[1] - 0.5).max(region.min[1] + 0.5),
    );
    for _ in 0..count {
        let r = Rect2::new([x, y], PALLET_HALF_M, 0.0);
        if !region.contains(r.aabb().min) || !region.contains(r.aabb().max) {
            break;
        }
        if l.is_free(&r.aabb().expand(0.05)) {
            l.pallet_at(r);
        }
        y += pitch;
    }
}

/// An excavation: uneven ground around a deep pit with sheet-pile walls,
/// reached by an earth ramp (west side, canonical frame) and stairs (east
/// side); spoil heaps, trenches, large pipes, clutter and cables around it;
/// a clear flat patch, pipes and clutter on its bottom.
fn excavation(l: &mut Layout) {
    let s = l.size;
    let amplitude = l.rng.range(0.1, 0.3);
    let grit = l.rng.range(0.004, 0.01);
    l.set_terrain(amplitude, 0.0, grit);
    // at least 4 x 3.5 m: room for a ramp, stairs and a clear patch
    let px = (s * l.rng.range(0.45, 0.6)).max(4.0);
    let py = (s * l.rng.range(0.35, 0.5)).max(3.5);
    let (x0, y0) = (
        l.rng.range(1.0, s - 1.0 - px),
        l.rng.range(1.0, s - 1.0 - py),
    );
    let pit = Rect2::axis_aligned(Aabb::new(x0, y0, x0 + px, y0 + py));
    let rim = rim_heights(l, &pit);
    let rim_low = rim.iter().copied().fold(f64::INFINITY, f64::min);
    let rim_high = rim.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let angle = l.rng.range(10.0f64, 20.0).to_radians();
    // the ramp runs along the south or north wall of the pit
    let ramp_w = l.rng.range(2.5, 3.5).min(0.5 * py);
    let ramp_y = if l.rng.chance(0.5) {
        y0 + ramp_w / 2.0
    } else {
        y0 + py - ramp_w / 2.0
    };
    let ramp_top = l.height_at([x0, ramp_y]);
    let depth = l
        .rng
        .range(1.2, 2.5)
        .min(0.5 * px * angle.tan() - (ramp_top - rim_low))
        .min(0.3 * px)
        .max(0.45);
    let bottom = rim_low - depth;
    l.add_shape(Area::Rect(pit), Form::Flat(bottom), Layer::Ground, true);
    l.mark(LandmarkKind::Hole, &pit, bottom, rim_high);
    let ramp_len = ((ramp_top - bottom) / angle.tan()).min(0.6 * px);
    l.ramp_to_edge([x0, ramp_y], PI, ramp_len, ramp_w, bottom, ramp_top);
    // stairs down the east wall, clear of the ramp
    let stairs_w = l.rng.range(1.0, 1.4);
    let x1 = x0 + px;
    let tread = l.rng.range(0.25, 0.3);
    let run = f64::from(steps_for(rim_high - bottom).0) * tread;
    let wall = Aabb::new(x1 - run, y0 + 0.3, x1, y0 + py - 0.3);
    if let Some(r) = l.find_spot(wall, [run / 2.0, stairs_w / 2.0], Some(0.0), 0.0) {
        // exact rise to the rim where the stairs arrive
        let (steps, riser) = steps_for(l.height_at([x1 + 0.05, r.centre[1]]) - bottom);
        l.stairs_to_edge(
            [x1, r.centre[1]],
            0.0,
            stairs_w,
            bottom,
            (steps, riser, tread),
        );
    }
    l.reserve_edges(&pit, 0.3);
    let inside = pit.aabb().expand(-0.35);
    let contents = Contents {
        clear_floors: 1,
        pipes: l.some(0, 2),
        clutter: l.clutter_count(inside, 0.1),
        ..Contents::default()
    };
    l.furnish(inside, contents);
    let all = l.footprint().expand(-0.2);
    for _ in 0..l.some(1, 2) {
        l.trench(all, (0.4, 0.9), (2.0, 0.5 * s), (0.4, 1.2));
    }
    let contents = Contents {
        heaps: l.some(2, 4),
        pallets: l.some(0, 1),
        clutter: l.clutter_count(all, 0.06),
        ..Contents::default()
    };
    l.furnish(all, contents);
    l.pipe_bundle(all, (0.2, 0.4));
    for _ in 0..l.some(1, 2) {
        l.pipe(all, (0.15, 0.4), (1.0, 4.0));
    }
    let n = l.some(1, 2);
    l.cables(inside, n);
    let n = l.some(1, 2);
    l.cables(all, n);
}

/// Ground heights around the rim of `r`, every 0.5 m.
fn rim_heights(l: &Layout, r: &Rect2) -> Vec<f64> {
    let a = r.aabb();
    let [w, d] = a.size();
    let (nx, ny) = ((w / 0.5).ceil() as usize, (d / 0.5).ceil() as usize);
    let mut out = Vec::new();
    for k in 0..=nx {
        let x = a.min[0] + w * k as f64 / nx as f64;
        out.push(l.height_at([x, a.min[1]]));
        out.push(l.height_at([x, a.max[1]]));
    }
    for k in 0..=ny {
        let y = a.min[1] + d * k as f64 / ny as f64;
        out.push(l.height_at([a.min[0], y]));
        out.push(l.height_at([a.max[0], y]));
    }
    out
}

/// Half building, half yard: a building on a slab at z = 0 (west, canonical
/// frame) with two rooms, a pillar, a floor opening and a ceiling; a terrace
/// and a drop-off to a yard 0.3-0.6 m lower, reached by stairs and a ramp;
/// heaps, pallets, pipes, a trench and clutter in the yard.
fn mixed(l: &mut Layout) {
    let s = l.size;
    let bx = s * l.rng.range(0.4, 0.5);
    let x_slab = bx + l.rng.range(0.8, 1.5);
    let yard_len = s - x_slab;
    let ramp_max = 0.45 * yard_len;
    let drop = l
        .rng
        .range(0.3, 0.6)
        .min(ramp_max * 18f64.to_radians().tan());
    let amplitude = l.rng.range(0.05, 0.12);
    let grit = l.rng.range(0.002, 0.005);
    l.set_terrain(amplitude, -drop, grit);
    let slab = Rect2::axis_aligned(Aabb::new(0.0, 0.0, x_slab, s));
    l.level(slab, 0.0);
    let top = l.rng.range(2.6, 3.0);
    let spec = l.wall_spec(top, true);
    let t = spec.thickness;
    l.wall([t / 2.0, 0.0], [t / 2.0, s], spec, &[]);
    l.wall([t, t / 2.0], [bx, t / 2.0], spec, &[]);
    l.wall([t, s - t / 2.0], [bx, s - t / 2.0], spec, &[]);
    let yw = s * l.rng.range(0.4, 0.6);
    let inner_doors: Vec<Door> = l.random_door(0.0, bx - 2.0 * t).into_iter().collect();
    l.wall([t, yw], [bx - t, yw], spec, &inner_doors);
    let door_south = l.random_door(0.0, yw - 2.0 * t);
    let door_north = l.random_door(yw - t, s - 2.0 * t);
    let facade: Vec<Door> = door_south.into_iter().chain(door_north).collect();
    l.wall([bx - t / 2.0, t], [bx - t / 2.0, s - t], spec, &facade);
    l.ceiling(Aabb::new(0.0, 0.0, bx, s), top);
    // stairs down from the terrace in front of the south door, a ramp in
    // front of the north one
    let riser = l.rng.range(0.15, 0.2);
    let steps = ((drop / riser).round() as u32).max(2);
    let tread = l.rng.range(0.25, 0.3);
    let stairs_y = door_south
        .map_or(0.25 * s, |d| t + d.at)
        .clamp(t + 1.0, s - t - 1.0);
    l.stairs_to_edge(
        [x_slab, stairs_y],
        PI,
        1.2,
        -f64::from(steps) * riser,
        (steps, riser, tread),
    );
    let ramp_len = ramp_length(&mut l.rng, drop, (5.0, 18.0), ramp_max);
    let ramp_w = l.rng.range(1.5, 2.2);
    let ramp_y = door_north
        .map_or(0.75 * s, |d| t + d.at)
        .clamp(t + 0.5 + ramp_w / 2.0, s - t - 0.5 - ramp_w / 2.0);
    if (ramp_y - stairs_y).abs() > 0.5 * ramp_w + 1.0 {
        l.ramp_to_edge([x_slab, ramp_y], PI, ramp_len, ramp_w, -drop, 0.0);
    }
    l.reserve_edges(&slab, 0.3);
    let rooms = [
        Aabb::new(t, t, bx - t, yw - t / 2.0).expand(-0.05),
        Aabb::new(t, yw + t / 2.0, bx - t, s - t).expand(-0.05),
    ];
    let round = l.rng.chance(0.5);
    let width = l.rng.range(0.3, 0.5);
    if let Some(r) = l.find_spot(rooms[0], [width / 2.0; 2], Some(0.0), 0.6) {
        l.pillar(r.centre, width, round, spec);
    }
    l.random_pit(rooms[1], (0.5, 1.0), (0.5, 1.0), (0.3, 0.6));
    for (k, room) in rooms.into_iter().enumerate() {
        let contents = Contents {
            clear_floors: usize::from(k == 0),
            pallets: usize::from(l.rng.chance(0.5)),
            box_stacks: l.some(1, 2),
            clutter: l.clutter_count(room, 0.3),
            ..Contents::default()
        };
        l.furnish(room, contents);
    }
    let outside = Aabb::new(x_slab, 0.0, s, s).expand(-0.2);
    if l.rng.chance(0.5) {
        l.trench(outside, (0.4, 0.7), (1.5, 0.3 * s), (0.4, 0.9));
    }
    let contents = Contents {
        heaps: l.some(1, 2),
        pallets: l.some(1, 2),
        pipes: l.some(1, 2),
        clutter: l.clutter_count(outside, 0.12),
        ..Contents::default()
    };
    l.furnish(outside, contents);
    for room in rooms {
        let n = l.some(1, 2);
        l.cables(room, n);
    }
    let n = l.some(1, 3);
    l.cables(outside, n);
}

// ---------------------------------------------------------------------------
// Interiors: floor plans, furniture, fittings and services overhead
// ---------------------------------------------------------------------------

/// Faces of a [`Layout::hover_box`], as bits: its top and underside, and
/// its sides at -u, +u, -v (the back of things against a wall) and +v.
const FACE_TOP: u8 = 1;
const FACE_BOTTOM: u8 = 2;
const FACE_U_NEG: u8 = 4;
const FACE_U_POS: u8 = 8;
const FACE_V_NEG: u8 = 16;
const FACE_V_POS: u8 = 32;
const FACES_ALL: u8 = 63;
/// All but the back, for things fixed to a wall.
const FACES_FRONT: u8 = FACES_ALL & !FACE_V_NEG;

/// Tallest furniture of the interior kinds (m above its floor).
const FURNITURE_MAX_M: f64 = 2.0;
/// Lowest underside of the services overhead that cross rooms freely (m
/// above the floor): above all furniture. Lower pipes run along walls and
/// keep the floor under them clear.
const OVERHEAD_CLEAR_M: f64 = 2.05;
/// Gap between a wall and what stands against it (m).
const WALL_GAP_M: f64 = 0.02;

/// A room of an interior floor plan.
#[derive(Debug, Clone, Copy)]
struct Room {
    /// Between the faces of its walls.
    inner: Aabb,
    /// Which sides are the building's outer wall: south, north, west, east.
    exterior: [bool; 4],
}

impl Room {
    /// Where free-standing things go: off the walls' reservations.
    fn floor_area(&self) -> Aabb {
        self.inner.expand(-0.06)
    }

    fn exterior_sides(&self) -> Vec<usize> {
        (0..4).filter(|&k| self.exterior[k]).collect()
    }

    /// The shorter extent runs along x.
    fn narrow_along_x(&self) -> bool {
        let [w, d] = self.inner.size();
        w <= d
    }
}

/// A rectangle against side `side` (0 south, 1 north, 2 west, 3 east) of
/// `room`, `len` along the wall centred `at` m from the side's west or south
/// end, `depth` deep, `gap` off the wall: u runs along the wall, v into the
/// room.
fn against(room: &Aabb, side: usize, at: f64, len: f64, depth: f64, gap: f64) -> Rect2 {
    let half = [len / 2.0, depth / 2.0];
    let off = gap + depth / 2.0;
    match side {
        0 => Rect2::new([room.min[0] + at, room.min[1] + off], half, 0.0),
        1 => Rect2::new([room.min[0] + at, room.max[1] - off], half, PI),
        2 => Rect2::new([room.min[0] + off, room.min[1] + at], half, -FRAC_PI_2),
        _ => Rect2::new([room.max[0] - off, room.min[1] + at], half, FRAC_PI_2),
    }
}

/// A doorway of the plan: the faces of its wall across the wall (`along_x`:
/// the wall runs along x, the faces are y values) and its span along it.
#[derive(Debug, Clone, Copy)]
struct DoorSpan {
    along_x: bool,
    faces: (f64, f64),
    span: (f64, f64),
}

/// A wall of a floor plan, from one wall's face to another's, with a door.
#[derive(Debug, Clone, Copy)]
struct PlanWall {
    from: [f64; 2],
    to: [f64; 2],
    door: Door,
}

/// What an interior room is used as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Use {
    OpenPlan,
    Meeting,
    SmallOffice,
    Kitchen,
    Living,
    Bedroom,
    Bathroom,
    Study,
    Plant,
    Workshop,
    Store,
}

impl Layout {
    // ---- placing against walls ------------------------------------------

    /// As [`Layout::is_free`], but walls' reservations do not count.
    fn is_free_off_walls(&self, a: &Aabb) -> bool {
        let f = self.footprint().expand(1e-9);
        f.contains(a.min)
            && f.contains(a.max)
            && self.reserved.iter().all(|r| r.wall || !r.aabb.overlaps(a))
    }

    /// A free stretch of `room`'s walls (on one of `sides`, any if empty) for
    /// something `len` along the wall and `depth` deep, `gap` off it, keeping
    /// `margin` from everything but walls: the rectangle (see [`against`])
    /// and its side.
    fn spot_on_wall(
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
    fn hover_box(&mut self, r: &Rect2, z0: f64, z1: f64, faces: u8, floor: f64) {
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

    /// A ceiling at `z` over `area` but for an opening `hole` (a stairwell),
    /// whose edges are the upper floor's slab, `slab` thick.
    fn ceiling_around(&mut self, area: Aabb, hole: Option<Aabb>, z: f64, slab: f64) {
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

    // ---- furniture -------------------------------------------------------

    /// Legs `leg` square at the corners of `r`, set in by 3 cm, from the floor
    /// up to `z` (hidden under what they carry).
    fn legs(&mut self, r: &Rect2, leg: f64, z: f64) {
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
    fn table(&mut self, r: Rect2, top: f64, thickness: f64, leg: f64) -> f64 {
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
    fn thing_on(&mut self, r: Rect2, z: f64, h: f64, floor: f64) {
        self.hover_box(&r, z, z + h, FACES_ALL & !FACE_BOTTOM, floor);
        self.mark(LandmarkKind::Box, &r, z, z + h);
    }

    /// A chair at `centre` facing `heading`: four legs, or an office chair's
    /// five-armed base and column; a seat, a backrest.
    fn chair(&mut self, centre: [f64; 2], heading: f64, office: bool) {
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
    fn shelving(&mut self, r: Rect2, height: f64, boards: usize, lowest: f64, cased: bool) {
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

    /// Something fixed to a wall at `r` (the back at -v), `z0` to `z1` above
    /// the building's floor (the ground level).
    fn wall_item(&mut self, r: Rect2, z0: f64, z1: f64, item: MountedItem) {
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
    fn wall_fixture(&mut self, room: &Room, sides: &[usize], item: MountedItem) -> Option<Rect2> {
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
    fn wall_block(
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

    /// A desk against a wall with a chair in front of it, maybe a monitor.
    fn desk_on_wall(&mut self, room: &Room) -> bool {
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
    fn desk_block(&mut self, region: Aabb) -> bool {
        let (w, d) = (self.rng.range(1.2, 1.6), self.rng.range(0.7, 0.8));
        let (mut n, mut rows) = (self.some(2, 4), self.some(1, 2));
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        // fewer desks where the block does not fit
        let zone = loop {
            let half = [n as f64 * w / 2.0, rows as f64 * d / 2.0 + 0.75];
            let spot = self
                .find_spot(region, half, Some(heading), 0.5)
                .or_else(|| self.find_spot(region, half, Some(heading + FRAC_PI_2), 0.5));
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
    fn table_with_chairs(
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

    /// A sofa (or an armchair) `len` long against a wall: a seat, a back, arms.
    fn sofa(&mut self, room: &Room, len: f64) -> Option<Rect2> {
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
    fn sofa_set(&mut self, room: &Room) {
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
    fn tv_sideboard(&mut self, room: &Room) {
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
    fn bed(&mut self, room: &Room) {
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
    fn bathtub(&mut self, room: &Room) {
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
    fn toilet(&mut self, room: &Room) {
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
    fn kitchen_run(&mut self, room: &Room) {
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
    fn workbench(&mut self, room: &Room) -> bool {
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

    /// Shelving on a free stretch of wall, or free-standing in the room.
    fn shelves_in(&mut self, room: &Room, cased: bool) -> bool {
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
    fn room_clutter(&mut self, region: Aabb) {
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
    fn floor_lamp(&mut self, region: Aabb) {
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

    /// A standing tank, boiler or cylinder.
    fn tank(&mut self, region: Aabb) {
        let radius = self.rng.range(0.3, 0.7);
        if let Some(r) = self.find_spot(region, [radius; 2], Some(0.0), 0.5) {
            let floor = self.max_height_under(&r);
            let top = floor + self.rng.range(1.2, FURNITURE_MAX_M);
            let area = Area::Disc {
                centre: r.centre,
                radius,
            };
            self.add_shape(area, Form::Flat(top), Layer::Solid, true);
            self.mark(LandmarkKind::Tank, &r, floor, top);
            self.reserve(r.aabb().expand(0.05), true);
        }
    }

    /// A pump or fan set: a plinth, a body, maybe a motor beside it.
    fn machine(&mut self, region: Aabb) {
        let half = [self.rng.range(0.4, 0.7), self.rng.range(0.3, 0.5)];
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        let Some(r) = self.find_spot(region, half, Some(heading), 0.5) else {
            return;
        };
        let floor = self.max_height_under(&r);
        let plinth = self.rng.range(0.1, 0.15);
        self.add_box(r, floor, plinth);
        let body = Rect2 {
            half: [
                half[0] * self.rng.range(0.5, 0.8),
                half[1] * self.rng.range(0.6, 0.9),
            ],
            ..r
        };
        let h = self.rng.range(0.3, 0.8);
        self.add_box(body, floor + plinth, h);
        self.reserve(r.aabb().expand(0.05), true);
    }

    /// A riser: a vertical pipe by a wall from the floor to the ceiling.
    fn riser(&mut self, room: &Room, top: f64) {
        let d = self.rng.range(0.05, 0.2);
        if let Some((r, _)) = self.spot_on_wall(room, &[], (d, d, 0.05), 0.05) {
            let spec = WallSpec {
                thickness: 0.0,
                top,
                ceiling: true,
            };
            self.pillar_here(r.centre, d, spec);
        }
    }

    /// A round pillar of diameter `d` at `centre`, without the free-space
    /// check of [`Layout::pillar`].
    fn pillar_here(&mut self, centre: [f64; 2], d: f64, spec: WallSpec) {
        let r = Rect2::new(centre, [d / 2.0; 2], 0.0);
        let floor = self.height_at(centre);
        let area = Area::Disc {
            centre,
            radius: d / 2.0,
        };
        self.add_shape(area, Form::Flat(spec.top), Layer::Solid, !spec.ceiling);
        self.mark(LandmarkKind::Pillar { round: true }, &r, floor, spec.top);
        self.reserve(r.aabb().expand(0.05), true);
    }

    // ---- rails and stairs --------------------------------------------------

    /// A guard rail along `a -> b` standing at `z`: posts every 1.2 m or less
    /// and two rails, at 0.5 and 1.0 m.
    fn railing(&mut self, a: [f64; 2], b: [f64; 2], z: f64) {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < 0.3 {
            return;
        }
        let n = (len / 1.2).ceil() as usize;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let c = [lerp(a[0], b[0], t), lerp(a[1], b[1], t)];
            let post = Area::Disc {
                centre: c,
                radius: 0.025,
            };
            self.add_shape(post, Form::Flat(z + 1.0), Layer::Solid, true);
        }
        for h in [0.5, 0.98] {
            self.tubes.push(Tube {
                path: vec![[a[0], a[1], z + h], [b[0], b[1], z + h]],
                radius: 0.02,
                full: true,
                coarseness: band_factor(h),
            });
        }
        let r = Rect2::new(
            [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
            [len / 2.0, 0.025],
            (b[1] - a[1]).atan2(b[0] - a[0]),
        );
        self.mark(LandmarkKind::Railing, &r, z, z + 1.0);
    }

    /// Stairs up to the floor above (`top` the ceiling, `slab` its
    /// thickness) along a wall of the first of `rooms` with room for them
    /// and a landing, a handrail on the open side; returns the stairwell to
    /// leave open in the ceiling.
    fn stairs_up(&mut self, rooms: &[Room], top: f64, slab: f64) -> Option<Aabb> {
        let flight = self.flight(top + slab);
        let (steps, riser, tread) = flight;
        let run = f64::from(steps) * tread;
        let width = self.rng.range(0.85, 1.0);
        let up = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
        for landing in [0.9, 0.6] {
            for room in rooms {
                let Some((r, _)) = self.spot_on_wall(room, &[], (run + landing, width, 0.0), 0.05)
                else {
                    continue;
                };
                // the flight at the far end from the landing, rising along
                // +u (up = 1) or -u
                let centre = r.world(up * landing / 2.0, 0.0);
                let heading = wrap_angle(r.heading() + if up > 0.0 { 0.0 } else { PI });
                let z_low = self.height_at(centre);
                self.stairs(centre, heading, width, z_low, flight);
                self.reserve(r.aabb(), true);
                let f = Rect2::new(centre, [run / 2.0, width / 2.0], heading);
                // the open side is the room's (+v of r)
                let v = up * (width / 2.0 - 0.05);
                let z0 = z_low + riser + 0.9;
                let z1 = z_low + f64::from(steps) * riser + 0.9;
                // up to the ceiling, where the upper floor's rail would go on
                let t = ((z_low + top - z0) / (z1 - z0)).clamp(0.0, 1.0);
                let a = f.world(-run / 2.0 + tread / 2.0, v);
                let b = f.world(-run / 2.0 + tread / 2.0 + t * (run - tread), v);
                self.tubes.push(Tube {
                    path: vec![[a[0], a[1], z0], [b[0], b[1], lerp(z0, z1, t)]],
                    radius: 0.02,
                    full: true,
                    coarseness: band_factor(0.9),
                });
                let post = Area::Disc {
                    centre: a,
                    radius: 0.025,
                };
                self.add_shape(post, Form::Flat(z0), Layer::Solid, true);
                let rail = Rect2::new(
                    [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])],
                    [0.5 * t * (run - tread), 0.025],
                    heading,
                );
                self.mark(LandmarkKind::Railing, &rail, z_low + riser, lerp(z0, z1, t));
                return Some(f.aabb().expand(0.05));
            }
        }
        None
    }

    /// A raised platform in a corner of `room`, reached by stairs and maybe
    /// a ramp, guard rails along its open edges, a machine on it.
    fn platform(&mut self, room: &Room) -> bool {
        let a = room.inner;
        let [w, d] = a.size();
        let pw = self.rng.range(2.5, 4.5).min(0.45 * w);
        let pd = self.rng.range(2.0, 3.0).min(0.45 * d);
        if pw < 1.8 || pd < 1.6 {
            return false;
        }
        let z = self.rng.range(0.6, 1.2);
        let floor = self.ground.level;
        let (west, south) = (self.rng.chance(0.5), self.rng.chance(0.5));
        let (x0, x1) = if west {
            (a.min[0], a.min[0] + pw)
        } else {
            (a.max[0] - pw, a.max[0])
        };
        let (y0, y1) = if south {
            (a.min[1], a.min[1] + pd)
        } else {
            (a.max[1] - pd, a.max[1])
        };
        let plat = Aabb::new(x0, y0, x1, y1);
        // the open edges: at x = xe (facing the room along x), y = ye
        let (xe, ye) = (if west { x1 } else { x0 }, if south { y1 } else { y0 });
        let (y_wall, x_wall) = (if south { y0 } else { y1 }, if west { x0 } else { x1 });
        if !self.is_free_off_walls(&plat.expand(-0.05)) {
            return false;
        }
        let machine = Rect2::new(
            [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
            [0.3 * pw, 0.25 * pd],
            0.0,
        );
        self.level(Rect2::axis_aligned(plat), floor + z);
        // stairs down the x-facing edge, rising towards the platform
        let flight = self.flight(z);
        let run = f64::from(flight.0) * flight.2;
        let sw = self.rng.range(0.8, 1.0);
        let heading = if west { PI } else { 0.0 };
        let y_lo = y0.min(y1) + sw / 2.0 + 0.15;
        let y_hi = y0.max(y1) - sw / 2.0 - 0.15;
        let mut stair_span = None;
        if w - pw > run + 1.0 && y_hi > y_lo {
            let ys = self.rng.range(y_lo, y_hi);
            self.stairs_to_edge([xe, ys], heading, sw, floor, flight);
            stair_span = Some((ys - sw / 2.0, ys + sw / 2.0));
        }
        // maybe a ramp down the y-facing edge
        let mut ramp_span = None;
        let ramp_len = ramp_length(&mut self.rng, z, (8.0, 15.0), 0.6 * (d - pd));
        let rw = self.rng.range(1.0, 1.4);
        if self.rng.chance(0.4) && (z / ramp_len).atan() <= 20f64.to_radians() && pw > rw + 0.6 {
            let xr = self
                .rng
                .range(x0.min(x1) + rw / 2.0 + 0.2, x0.max(x1) - rw / 2.0 - 0.2);
            let heading = if south { -FRAC_PI_2 } else { FRAC_PI_2 };
            self.ramp_to_edge([xr, ye], heading, ramp_len, rw, floor, floor + z);
            ramp_span = Some((xr - rw / 2.0, xr + rw / 2.0));
        }
        if stair_span.is_none() && ramp_span.is_none() {
            // no way up: stairs along the y-facing edge instead
            let x_lo = x0.min(x1) + sw / 2.0 + 0.15;
            let x_hi = x0.max(x1) - sw / 2.0 - 0.15;
            if d - pd > run + 1.0 && x_hi > x_lo {
                let xs = self.rng.range(x_lo, x_hi);
                let heading = if south { -FRAC_PI_2 } else { FRAC_PI_2 };
                self.stairs_to_edge([xs, ye], heading, sw, floor, flight);
                ramp_span = Some((xs - sw / 2.0, xs + sw / 2.0));
            }
        }
        // guard rails 5 cm in from the open edges, broken for the way up
        let zr = floor + z;
        let inset_x = if west { -0.05 } else { 0.05 };
        let inset_y = if south { -0.05 } else { 0.05 };
        let (xa, xb) = (xe + inset_x, x_wall);
        let (ya, yb) = (ye + inset_y, y_wall);
        let mut x_edge = vec![(ya, yb)];
        if let Some((lo, hi)) = stair_span {
            x_edge = split_span((ya, yb), (lo, hi));
        }
        for (p, q) in x_edge {
            self.railing([xa, p], [xa, q], zr);
        }
        let mut y_edge = vec![(xa, xb)];
        if let Some((lo, hi)) = ramp_span {
            y_edge = split_span((xa, xb), (lo, hi));
        }
        for (p, q) in y_edge {
            self.railing([p, ya], [q, ya], zr);
        }
        let h = self.rng.range(0.4, 0.8);
        self.add_box(machine, zr, h);
        self.reserve_edges(&Rect2::axis_aligned(plat), 0.3);
        self.reserve(plat.expand(0.05), true);
        true
    }

    // ---- services overhead -------------------------------------------------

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
    fn pipe_run(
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
    fn overhead_box(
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
    fn line_across(&mut self, area: Aabb, along_x: bool, margin: f64) -> ([f64; 2], [f64; 2]) {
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
    fn beam_across(&mut self, room: &Room, top: f64) {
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
    fn pipes_along_wall(&mut self, room: &Room, count: usize, d: (f64, f64), low: f64) {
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

/// `whole` without `cut` (both spans of one line): what is left either side.
fn split_span(whole: (f64, f64), cut: (f64, f64)) -> Vec<(f64, f64)> {
    let (lo, hi) = (whole.0.min(whole.1), whole.0.max(whole.1));
    let mut out = Vec::new();
    if cut.0 > lo {
        out.push((lo, cut.0.min(hi)));
    }
    if cut.1 < hi {
        out.push((cut.1.max(lo), hi));
    }
    out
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
fn shell(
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
fn room_uses(n: usize, first: &[Use], rest: &[Use], smallest: Option<Use>) -> Vec<Use> {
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

/// A furnished office floor: outer walls with radiators under the windows,
/// rooms off each other through doorways with frames and open doors, a
/// ceiling at 2.6-3.0 m with beams under it; the largest room open-plan
/// (blocks of desks with chairs, drawer pedestals, monitors, shelving and
/// cabinets), a meeting room (a long table ringed by chairs, a whiteboard),
/// small offices (desks against the walls, bookcases), a kitchenette
/// (worktop with wall cabinets, fridge, table and chairs); boxes on the
/// walls, bins, bags, boxes, plants, lamps and cables on the floor.
fn office(l: &mut Layout) {
    let top = l.rng.range(2.6, 3.0);
    let outer = WallSpec {
        thickness: l.rng.range(0.2, 0.3),
        top,
        ceiling: true,
    };
    let inner = WallSpec {
        thickness: l.rng.range(0.1, 0.15),
        top,
        ceiling: true,
    };
    let doors = l.some(1, 2);
    let rooms = shell(
        l,
        (outer, inner),
        (doors, (0.9, 1.2)),
        (3.0, 9.0, 0.35),
        (0.9, 1.1),
        0.6,
    );
    let uses = room_uses(
        rooms.len(),
        &[Use::OpenPlan, Use::Meeting],
        &[Use::SmallOffice, Use::OpenPlan],
        Some(Use::Kitchen),
    );
    for (room, u) in rooms.iter().zip(uses) {
        furnish_room(l, room, u, top);
    }
    l.ceiling(l.footprint(), top);
}

/// A home: outer walls, rooms through doorways with frames and open doors,
/// stairs to the floor above through an opening in the ceiling (2.4-2.7
/// m); a living room (sofa and armchair, coffee table on a rug, TV on a
/// sideboard, bookcases, a floor lamp), a kitchen (worktop and wall
/// cabinets, fridge, dining table and chairs), bedrooms (beds on legs,
/// bedside tables, wardrobes, a desk), a bathroom (bath, toilet, basin,
/// mirror cabinet), a study or hall (desk, bookcases, coats on hooks, a shoe
/// rack); radiators, shelves on the walls, exposed pipes and beams
/// overhead, toys, shoes, bags, bins and cables on the floor.
fn apartment(l: &mut Layout) {
    let top = l.rng.range(2.4, 2.7);
    let outer = WallSpec {
        thickness: l.rng.range(0.25, 0.35),
        top,
        ceiling: true,
    };
    let inner = WallSpec {
        thickness: l.rng.range(0.08, 0.12),
        top,
        ceiling: true,
    };
    let rooms = shell(
        l,
        (outer, inner),
        (1, (0.9, 1.0)),
        (2.5, 7.0, 0.25),
        (0.8, 0.9),
        0.75,
    );
    let slab = l.rng.range(0.18, 0.25);
    let hole = l.stairs_up(&rooms, top, slab);
    let uses = room_uses(
        rooms.len(),
        &[Use::Living, Use::Kitchen, Use::Bedroom],
        &[
            Use::Bedroom,
            Use::Bathroom,
            Use::Study,
            Use::Kitchen,
            Use::Bedroom,
            Use::Living,
        ],
        Some(Use::Bathroom),
    );
    for (k, (room, u)) in rooms.iter().zip(uses).enumerate() {
        furnish_room(l, room, u, top);
        if rooms.len() == 1 && k == 0 {
            // one room: living and kitchen in it
            furnish_room(l, room, Use::Kitchen, top);
        }
    }
    l.ceiling_around(l.footprint(), hole, top, slab);
}

/// A plant room and workshop: thick outer walls, rooms through wide
/// doorways, a ceiling at 2.8-3.0 m; pipe racks, ducts, cable trays and
/// beams overhead at 2.05-2.5 m, pipes along the walls at 1.05-2.0 m,
/// risers; in the plant room a raised platform with stairs (and maybe a
/// ramp) and guard rails, tanks, pump sets on plinths, electrical cabinets,
/// control boxes on the walls; workshops with workbenches, tool boards,
/// shelving racks, tool cabinets; stores with racks, pallets and box stacks;
/// debris, offcuts and cables on the floor.
fn plant_room(l: &mut Layout) {
    let top = l.rng.range(2.8, 3.0);
    let outer = WallSpec {
        thickness: l.rng.range(0.25, 0.35),
        top,
        ceiling: true,
    };
    let inner = WallSpec {
        thickness: l.rng.range(0.15, 0.25),
        top,
        ceiling: true,
    };
    let doors = l.some(1, 2);
    let rooms = shell(
        l,
        (outer, inner),
        (doors, (1.0, 1.6)),
        (4.0, 14.0, 0.3),
        (1.0, 1.4),
        0.5,
    );
    let uses = room_uses(
        rooms.len(),
        &[Use::Plant],
        &[Use::Workshop, Use::Store, Use::Plant],
        None,
    );
    for (room, u) in rooms.iter().zip(uses) {
        furnish_room(l, room, u, top);
    }
    // services across the whole floor, above everything standing
    let t = outer.thickness;
    let inside = Aabb::new(t, t, l.size - t, l.size - t);
    let floor = 0.0;
    let racks = ((inside.area() / 80.0).round() as usize).clamp(1, 6);
    for _ in 0..racks {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let count = l.some(2, 5);
        let low = l.rng.range(OVERHEAD_CLEAR_M, 2.45).min(top - 0.35);
        l.pipe_run(line, count, (0.05, 0.25), floor + low, floor + low, false);
    }
    for _ in 0..l.some(0, 2) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.8);
        let (w, h) = (l.rng.range(0.4, 1.0), l.rng.range(0.25, 0.45));
        let z0 = l.rng.range(OVERHEAD_CLEAR_M, 2.3).min(top - h - 0.05);
        l.overhead_box(line, w, (z0, z0 + h), true, floor);
    }
    if l.rng.chance(0.6) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let z0 = l.rng.range(2.1, 2.4);
        let w = l.rng.range(0.3, 0.6);
        l.overhead_box(line, w, (z0, z0 + 0.08), true, floor);
    }
    for _ in 0..l.some(1, 3) {
        let along_x = l.rng.chance(0.5);
        let line = l.line_across(inside, along_x, 0.5);
        let under = l.rng.range(2.2, 2.5);
        let w = l.rng.range(0.15, 0.3);
        l.overhead_box(line, w, (under, top), false, floor);
    }
    l.ceiling(l.footprint(), top);
}

/// Fills `room` for its use `u` (ceiling at `top`).
fn furnish_room(l: &mut Layout, room: &Room, u: Use, top: f64) {
    let region = room.floor_area();
    let area = room.inner.area();
    let ext = room.exterior_sides();
    let spec = WallSpec {
        thickness: 0.0,
        top,
        ceiling: true,
    };
    if u == Use::Plant {
        l.platform(room);
        for _ in 0..l.some(1, 3) {
            l.riser(room, spec.top);
        }
        for _ in 0..l.some(1, 3) {
            l.tank(region);
        }
    }
    // services low along the walls before the furniture: the floor under
    // them stays clear
    if u == Use::Plant || (u == Use::Workshop && l.rng.chance(0.5)) {
        for _ in 0..l.some(1, 2) {
            let count = l.some(1, 3);
            let low = l.rng.range(1.05, 2.0);
            l.pipes_along_wall(room, count, (0.04, 0.15), low);
        }
    }
    let homely = matches!(
        u,
        Use::Living | Use::Kitchen | Use::Bedroom | Use::Bathroom | Use::Study
    );
    let offices = matches!(u, Use::OpenPlan | Use::Meeting | Use::SmallOffice);
    if (homely || offices) && !ext.is_empty() {
        for _ in 0..l.some(1, 2) {
            l.wall_fixture(room, &ext, MountedItem::Radiator);
        }
    }
    match u {
        Use::OpenPlan => {
            let blocks = ((area / 18.0).round() as usize).clamp(1, 8);
            let mut placed = 0;
            for _ in 0..blocks {
                placed += usize::from(l.desk_block(region));
            }
            if placed == 0 {
                l.desk_on_wall(room);
            }
            for _ in 0..l.some(1, 2) {
                let cased = l.rng.chance(0.5);
                l.shelves_in(room, cased);
            }
            for _ in 0..l.some(0, 2) {
                let dims = (
                    l.rng.range(0.4, 0.8),
                    l.rng.range(0.45, 0.6),
                    l.rng.range(0.7, 1.3),
                );
                l.wall_block(room, dims, 0.5);
            }
        }
        Use::Meeting => {
            let [w, d] = room.inner.size();
            let len = l.rng.range(1.8, 3.6).min(w.max(d) - 2.0).max(1.2);
            let per_side = ((len / 0.7).floor() as usize).max(1);
            let top_h = l.rng.range(0.72, 0.76);
            let depth = l.rng.range(0.9, 1.2);
            if !l.table_with_chairs(region, (len, depth, top_h), per_side, true) {
                l.table_with_chairs(region, (1.2, 0.8, top_h), 1, true);
            }
            l.wall_fixture(room, &[], MountedItem::Board);
            let dims = (l.rng.range(1.2, 1.8), 0.45, l.rng.range(0.75, 0.9));
            l.wall_block(room, dims, 0.4);
        }
        Use::SmallOffice | Use::Study => {
            let desks = if u == Use::Study || area < 12.0 { 1 } else { 2 };
            for _ in 0..desks {
                l.desk_on_wall(room);
            }
            l.shelves_in(room, true);
            if l.rng.chance(0.6) {
                let dims = (
                    l.rng.range(0.4, 0.8),
                    l.rng.range(0.45, 0.6),
                    l.rng.range(0.7, 1.3),
                );
                l.wall_block(room, dims, 0.4);
            }
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
            if u == Use::Study {
                l.wall_fixture(room, &[], MountedItem::Coats);
                if l.rng.chance(0.6) {
                    let len = l.rng.range(0.6, 1.0);
                    if let Some((r, _)) = l.spot_on_wall(room, &[], (len, 0.3, WALL_GAP_M), 0.3) {
                        l.reserve(r.aabb().expand(0.02), true);
                        let h = l.rng.range(0.4, 0.5);
                        let lowest = l.rng.range(0.06, 0.1);
                        l.shelving(r, h, 2, lowest, false);
                    }
                }
            }
        }
        Use::Kitchen => {
            l.kitchen_run(room);
            let dims = (0.6, 0.65, l.rng.range(1.75, 1.95));
            l.wall_block(room, dims, 0.3);
            let seats = l.some(1, 2);
            let len = 0.8 + 0.6 * (seats - 1) as f64 + l.rng.range(0.0, 0.2);
            let top_h = l.rng.range(0.72, 0.76);
            let depth = l.rng.range(0.75, 0.9);
            l.table_with_chairs(region, (len, depth, top_h), seats, false);
        }
        Use::Living => {
            l.sofa_set(room);
            if l.rng.chance(0.6) {
                let len = l.rng.range(0.8, 0.95);
                l.sofa(room, len);
            }
            l.tv_sideboard(room);
            for _ in 0..l.some(1, 2) {
                l.shelves_in(room, true);
            }
            l.floor_lamp(region);
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
        }
        Use::Bedroom => {
            l.bed(room);
            let dims = (
                l.rng.range(1.0, 2.0),
                l.rng.range(0.55, 0.62),
                l.rng.range(1.8, FURNITURE_MAX_M),
            );
            l.wall_block(room, dims, 0.6);
            if l.rng.chance(0.5) {
                l.desk_on_wall(room);
            }
            if l.rng.chance(0.4) {
                l.wall_fixture(room, &[], MountedItem::Shelf);
            }
        }
        Use::Bathroom => {
            if l.rng.chance(0.7) {
                l.bathtub(room);
            } else {
                let dims = (0.9, 0.9, 0.04);
                l.wall_block(room, dims, 0.05);
            }
            if l.rng.chance(0.5) {
                l.wall_fixture(room, &[], MountedItem::Toilet);
            } else {
                l.toilet(room);
            }
            if let Some(basin) = l.wall_fixture(room, &[], MountedItem::Basin) {
                // a mirror cabinet above it
                let c = Rect2::new(
                    basin.world(0.0, -basin.half[1] + 0.07),
                    [basin.half[0], 0.07],
                    basin.heading(),
                );
                let z0 = l.rng.range(1.2, 1.3);
                let h = l.rng.range(0.5, 0.65);
                l.wall_item(c, z0, z0 + h, MountedItem::Cabinet);
            }
            if l.rng.chance(0.5) {
                l.wall_block(room, (0.6, 0.6, 0.85), 0.1);
            }
        }
        Use::Plant => {
            l.workbench(room);
            for _ in 0..l.some(1, 3) {
                l.machine(region);
            }
            for _ in 0..l.some(1, 2) {
                let dims = (
                    l.rng.range(0.6, 2.4),
                    l.rng.range(0.4, 0.6),
                    l.rng.range(1.8, FURNITURE_MAX_M),
                );
                l.wall_block(room, dims, 0.6);
            }
            l.shelves_in(room, false);
            for _ in 0..l.some(1, 3) {
                l.wall_fixture(room, &[], MountedItem::Box);
            }
        }
        Use::Workshop => {
            let benches = ((area / 20.0).round() as usize).clamp(1, 3);
            for _ in 0..benches {
                l.workbench(room);
            }
            for _ in 0..l.some(1, 3) {
                l.shelves_in(room, false);
            }
            for _ in 0..l.some(0, 2) {
                let dims = (l.rng.range(0.6, 1.0), 0.5, l.rng.range(0.9, 1.0));
                l.wall_block(room, dims, 0.4);
            }
            for _ in 0..l.some(1, 2) {
                l.wall_fixture(room, &[], MountedItem::Box);
            }
        }
        Use::Store => {
            for _ in 0..l.some(2, 4) {
                l.shelves_in(room, false);
            }
        }
    }
    if u != Use::Bathroom && l.rng.chance(0.5) {
        l.wall_fixture(room, &[], MountedItem::Box);
    }
    // open floor between the furniture, then what lies about
    l.clear_floor(region);
    if homely || offices {
        let per_m2 = if homely { 0.15 } else { 0.1 };
        for _ in 0..l.clutter_count(region, per_m2) {
            l.room_clutter(region);
        }
    } else {
        let contents = Contents {
            pallets: l.some(0, 1) + usize::from(u == Use::Store),
            box_stacks: l.some(0, 2),
            pipes: l.some(0, 2),
            clutter: l.clutter_count(region, 0.15),
            ..Contents::default()
        };
        l.furnish(region, contents);
    }
    let n = l.some(1, 2);
    l.cables(region, n);
    // overhead, clear of everything standing
    match u {
        Use::OpenPlan | Use::Meeting | Use::SmallOffice if l.rng.chance(0.4) => {
            l.beam_across(room, top);
        }
        Use::Living if l.rng.chance(0.3) => l.beam_across(room, top),
        Use::Kitchen | Use::Bathroom if l.rng.chance(0.6) => {
            // an exposed pipe along a wall just under the ceiling
            let d = l.rng.range(0.02, 0.05);
            let low = (top - l.rng.range(0.12, 0.25) - d).clamp(OVERHEAD_CLEAR_M, 2.45);
            let side = l.rng.below(4) as usize;
            let a = room.inner;
            let off = 0.05 + d / 2.0;
            let line = match side {
                0 => ([a.min[0], a.min[1] + off], [a.max[0], a.min[1] + off]),
                1 => ([a.min[0], a.max[1] - off], [a.max[0], a.max[1] - off]),
                2 => ([a.min[0] + off, a.min[1]], [a.min[0] + off, a.max[1]]),
                _ => ([a.max[0] - off, a.min[1]], [a.max[0] - off, a.max[1]]),
            };
            l.pipe_run(line, 1, (d, d), low, low, false);
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn height_field_does_not_depend_on_the_thread_count() {
        let mut layout = Layout::new(MIN_SIZE_M, Rng::new(5));
        split_level(&mut layout);
        let field = Field {
            ground: &layout.ground,
            shapes: &layout.shapes,
        };
        let lattice = Lattice {
            n: 200,
            step: MIN_SIZE_M / 200.0,
        };
        let rng = Rng::new(9);
        let one = sample_height_field(&field, lattice, 0.002, &rng, 1);
        let three = sample_height_field(&field, lattice, 0.002, &rng, 3);
        assert!(one.len() > 40_000);
        assert_eq!(one, three);
    }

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

    #[test]
    fn pallet_deck_has_gaps_between_its_top_boards() {
        assert_eq!(pallet_deck([0.3, 0.0]), Some(PALLET_HEIGHT_M));
        // between the first two top boards: a cross board at an end, the floor elsewhere
        assert_eq!(pallet_deck([0.58, -0.23]), Some(PALLET_HEIGHT_M - 0.022));
        assert_eq!(pallet_deck([0.3, -0.23]), None);
    }

    #[test]
    fn steps_for_gives_risers_of_15_to_20_cm() {
        for k in 0..100 {
            let rise = 0.45 + 0.03 * f64::from(k);
            let (n, r) = steps_for(rise);
            assert!((0.15..=0.2 + 1e-12).contains(&r), "rise {rise}: {n} x {r}");
            assert!((f64::from(n) * r - rise).abs() < 1e-9);
        }
    }
}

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
//! * seeds in [`CROWDED_SEEDS`] (300000-399999): the same kinds by
//!   `(seed - 300000) % 3`, *crowded*: [`crowding`] times the desks, loose
//!   chairs and clutter per square metre, closer together (a room as used,
//!   not as planned; the floor a free pose stands on is fuller);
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

// How the code is laid out: `geometry` (plane geometry, the symmetries),
// `field` (the ground and shapes: the height field), `layout` (the
// environment being composed and its placement queries) with `structure`
// (walls, doorways, ceilings, pillars), `levels` (levels and the ramps and
// stairs onto them, pits, trenches) and `content` (loose things on the
// floor); `sites` and `interiors` (the kinds, one file each, and what the
// interiors share); `sampling` (surfaces into points).
mod content;
mod field;
mod geometry;
mod interiors;
mod landmark;
mod layout;
mod levels;
mod params;
mod sampling;
mod sites;
mod structure;

pub use landmark::{Landmark, LandmarkKind, MountedItem};
pub use params::{
    COARSE_SPACING_FACTOR, FINE_FACE_HEIGHT_M, MAX_LATTICE_POINTS, MAX_SIZE_M, MID_FACE_HEIGHT_M,
    MIN_SIZE_M, ProceduralParams,
};

use crate::rng::Rng;
use geometry::Symmetry;
use interiors::{apartment, office, plant_room};
use layout::Layout;
use sites::{excavation, hall, mixed, offices, split_level, yard};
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

/// The seeds of the crowded [`INTERIOR_KINDS`]:
/// `INTERIOR_KINDS[(seed - 300_000) % 3]` with a [`crowding`] above 1.
pub const CROWDED_SEEDS: std::ops::Range<u64> = 300_000..400_000;

/// Range of the crowding factor a crowded interior draws from its seed
/// (uniform): desk blocks, loose chairs and clutter per square metre are this
/// many times an ordinary interior's, and the walkways round desk blocks that
/// much narrower.
pub const CROWDING_RANGE: (f64, f64) = (1.5, 3.0);

/// How crowded `procedural(seed, _)`'s rooms are: 1 for every seed outside
/// [`CROWDED_SEEDS`], a factor in [`CROWDING_RANGE`] drawn from the seed
/// (its own stream: the layout's draws are those of an ordinary interior
/// until the crowding adds to them) inside.
pub fn crowding(seed: u64) -> f64 {
    if CROWDED_SEEDS.contains(&seed) {
        let (lo, hi) = CROWDING_RANGE;
        Rng::new(seed).fork(STREAM_CROWDING).range(lo, hi)
    } else {
        1.0
    }
}

/// The kind `procedural(seed, _)` generates: one of [`PROCEDURAL_KINDS`], or
/// of [`INTERIOR_KINDS`] for a seed in [`INTERIOR_SEEDS`].
pub fn procedural_kind(seed: u64) -> &'static str {
    kind_and_composer(seed).0
}

fn kind_and_composer(seed: u64) -> (&'static str, fn(&mut Layout)) {
    let interior = [INTERIOR_SEEDS, CROWDED_SEEDS]
        .into_iter()
        .find(|range| range.contains(&seed));
    if let Some(range) = interior {
        let k = ((seed - range.start) % INTERIOR_COMPOSERS.len() as u64) as usize;
        (INTERIOR_KINDS[k], INTERIOR_COMPOSERS[k])
    } else {
        let k = (seed % COMPOSERS.len() as u64) as usize;
        (PROCEDURAL_KINDS[k], COMPOSERS[k])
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
    /// How crowded its rooms are ([`crowding`]; 1 for an ordinary one).
    pub crowding: f64,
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

/// Generates procedural environment `seed`: kind `PROCEDURAL_KINDS[seed % 6]`,
/// or an interior kind for a seed in [`INTERIOR_SEEDS`] ([`procedural_kind`]);
/// layout, content and noise all drawn from the seed, identical bit for bit
/// for the same seed and parameters.
pub fn procedural(seed: u64, params: &ProceduralParams) -> Result<Environment> {
    params.validate()?;
    let (kind, compose) = kind_and_composer(seed);
    let root = Rng::new(seed);
    let mut layout = Layout::new(params.size_m, root.fork(STREAM_LAYOUT));
    layout.crowding = crowding(seed);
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
    let name = if layout.crowding > 1.0 {
        format!(
            "procedural:{seed} ({kind}, crowded x{:.2})",
            layout.crowding
        )
    } else {
        format!("procedural:{seed} ({kind})")
    };
    Ok(Environment {
        name,
        kind: kind.to_string(),
        seed,
        params: *params,
        crowding: layout.crowding,
        cloud: PointCloud::from_xyz(xyz),
        bounds_min,
        bounds_max,
        landmarks,
    })
}

const STREAM_LAYOUT: u64 = 1;
const STREAM_SAMPLING: u64 = 2;
const STREAM_SYMMETRY: u64 = 3;
const STREAM_CROWDING: u64 = 4;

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

//! The landmarks an environment reports (what was placed where: steps,
//! boxes, ramps, mounted items), for the tests and the label checks.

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

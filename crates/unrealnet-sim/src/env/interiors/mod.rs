//! The interior kinds ([`super::INTERIOR_KINDS`]): floor plans, furniture,
//! fittings and services overhead, in the canonical frame (m, z up, x and y
//! in `[0, size_m]`, the floor at z = 0). What they share is here: the faces
//! of floating boxes, heights, rooms and their uses.

mod apartment;
mod fittings;
mod furnish;
mod furniture;
mod office;
mod plan;
mod plant_room;
mod services;
mod surfaces;

pub(super) use apartment::apartment;
pub(super) use office::office;
pub(super) use plant_room::plant_room;

use super::geometry::{Aabb, Rect2};
use super::layout::Door;
use std::f64::consts::{FRAC_PI_2, PI};

/// Faces of a [`Layout::hover_box`](super::layout::Layout::hover_box), as
/// bits: its top and underside, and its sides at -u, +u, -v (the back of
/// things against a wall) and +v.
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

//! The `office` interior kind.

use super::Use;
use super::furnish::furnish_room;
use super::plan::{room_uses, shell};
use crate::env::layout::{Layout, WallSpec};

/// A furnished office floor: outer walls with radiators under the windows,
/// rooms off each other through doorways with frames and open doors, a
/// ceiling at 2.6-3.0 m with beams under it; the largest room open-plan
/// (blocks of desks with chairs, drawer pedestals, monitors, shelving and
/// cabinets), a meeting room (a long table ringed by chairs, a whiteboard),
/// small offices (desks against the walls, bookcases), a kitchenette
/// (worktop with wall cabinets, fridge, table and chairs); boxes on the
/// walls, bins, bags, boxes, plants, lamps and cables on the floor.
pub(in crate::env) fn office(l: &mut Layout) {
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

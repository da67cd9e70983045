//! The construction-site kinds ([`super::PROCEDURAL_KINDS`]), one
//! composition function each, in the canonical frame (before the symmetry):
//! metres, z up, x and y in `[0, size_m]`, the main floor at z = 0.

mod excavation;
mod hall;
mod mixed;
mod offices;
mod split_level;
mod yard;

pub(super) use excavation::excavation;
pub(super) use hall::hall;
pub(super) use mixed::mixed;
pub(super) use offices::offices;
pub(super) use split_level::split_level;
pub(super) use yard::yard;

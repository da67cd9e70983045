//! The core's tests through its public API: grids, the mapping baseline,
//! traversability, fusion and the cloud readers (real data where it exists).
#![allow(clippy::unwrap_used)]
mod common;
mod features;
mod fusion;
mod grid;
mod io;
mod traversability;

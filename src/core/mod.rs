//! The pure core: geometry, features, traversability and fusion.
//!
//! Nothing in here performs I/O or awaits: every function is a deterministic
//! computation over in-memory data, which keeps it testable and lets every
//! front-end (CLI, gRPC, HTTP, Zenoh) share it. Only functions that say so
//! (`features::compute_features_threaded`) split their work over scoped
//! threads, joined before they return, with the same result whatever the
//! thread count.

pub mod cloud;
pub mod eigen3;
pub mod feature_map;
pub mod features;
pub mod fusion;
pub mod grid;
pub mod pillar;
pub mod profile;
pub mod traversability;

//! # unrealnet-sim
//!
//! Training-data simulation (the paper's "Creating a High-Quality,
//! Real-World Dataset" and Appendix "Noising Pipeline"): environments,
//! simulated lidar, noising, label crops and dataset shards, all pure
//! computation, and [`datagen`], the dataset orchestration (a thread pool
//! over samples, shard, preview and manifest files) that `unrealnet datagen`
//! runs.

#![forbid(unsafe_code)]

pub mod datagen;
pub mod dataset;
pub mod env;
pub mod lidar;
pub mod noise;
pub mod rng;
pub mod shard;
pub mod single_view;
pub mod walker;

//! # unrealnet-sim
//!
//! Training-data simulation (the paper's "Creating a High-Quality,
//! Real-World Dataset" and Appendix "Noising Pipeline"): environments,
//! simulated lidar, noising, label crops and dataset shards. Pure
//! computation: files are read and written by the CLI.

#![forbid(unsafe_code)]

pub mod dataset;
pub mod env;
pub mod lidar;
pub mod noise;
pub mod rng;
pub mod shard;
pub mod walker;

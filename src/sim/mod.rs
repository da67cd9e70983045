//! Training-data simulation (the paper's "Creating a High-Quality,
//! Real-World Dataset" and Appendix "Noising Pipeline"): environments,
//! simulated lidar, noising, label crops and dataset shards. Pure
//! computation: files are read and written by the CLI.

pub mod env;
pub mod rng;

//! The simulation's tests through its public API: environments, simulated
//! lidar, noising, label crops and ground truth (real scans where they exist).
#![allow(clippy::unwrap_used)]
#[path = "../../../unrealnet-core/tests/core/common.rs"]
mod common;
mod ground_truth;
mod sim;
mod sim_env;
mod sim_interiors;
mod single_view;

//! # unrealnet
//!
//! Traversability for legged robots after UNRealNet (Triest et al.): features
//! of the terrain around a robot, with uncertainty, turned into traversability
//! for any robot from its critical values, and fused over time.
//!
//! ## Layout
//! The workspace's crates are its layers; the compiler keeps the edges:
//! * `unrealnet-core` (re-exported here as [`core`], with [`io`], [`ros`],
//!   [`map_file`], [`render`], [`error`]): the pure core. [`core::cloud`]
//!   point clouds, [`core::grid`] grids, [`core::frames`] sensor / gravity /
//!   world frames, [`core::features`] the paper's mapping baseline,
//!   [`core::traversability`] and [`core::profile`] robot-agnostic
//!   traversability and costs, [`core::fusion`] Kalman fusion over time; cloud
//!   readers, ROS 2 message decoding, feature maps on disk and as pictures.
//! * `unrealnet-sim` (re-exported as [`sim`]): environments, simulated lidar,
//!   noising, label crops, dataset shards and the datagen orchestration.
//! * `unrealnet-proto` (re-exported as [`api::pb`]): the generated gRPC code.
//! * this crate: [`model`] (the ONNX network through `ort`), [`service`] (the
//!   one service layer every front-end shares), [`api`] (gRPC, HTTP, Zenoh),
//!   [`config`], [`server`], [`cli`].
//!
//! ## Frames and units
//! Metres, radians, seconds; timestamps are integer nanoseconds. Frames follow
//! REP-103: x forward, y left, z up. Poses are `nalgebra::Isometry3<f64>` named
//! `target_from_source`, so `p_target = target_from_source * p_source`. Grids
//! are row-major with cell (0, 0) at the front-left corner (largest x, largest
//! y); see [`core::grid`].
#![forbid(unsafe_code)]

pub mod api;
pub mod cli;
pub mod config;
pub mod logging;
pub mod model;
pub mod server;
pub mod service;
pub mod util;

pub use unrealnet_core as core;
pub use unrealnet_core::{error, io, map_file, render, ros};
pub use unrealnet_sim as sim;

pub use crate::core::cloud::PointCloud;
pub use crate::error::{Error, Result};

//! # unrealnet
//!
//! Traversability for legged robots after UNRealNet (Triest et al.): features
//! of the terrain around a robot, with uncertainty, turned into traversability
//! for any robot from its critical values, and fused over time.
//!
//! ## Layout
//! The workspace's crates are its layers, each using only those below it
//! (the compiler keeps the edges; docs/service.md, "Where things live"):
//! * `unrealnet-core` ([`core`], with [`io`], [`ros`], [`map_file`],
//!   [`render`], [`error`]): the pure core, no async and no I/O but files:
//!   clouds, grids, frames, the paper's mapping baseline, robot-agnostic
//!   traversability, Kalman fusion, cloud readers, ROS 2 messages.
//! * `unrealnet-sim` ([`sim`]): environments, simulated lidar, noising,
//!   label crops, dataset shards.
//! * `unrealnet-service` ([`service`], with [`model`], [`config`],
//!   [`logging`]): the one service layer every front-end shares.
//! * `unrealnet-proto` ([`api::pb`]): the generated gRPC code.
//! * `unrealnet-api` ([`api`], with [`server`]): gRPC, HTTP/JSON and the web
//!   view, Zenoh, ROS 2 in and out, TLS, connection handling.
//! * `unrealnet-tools` ([`tools`]): the load and soak generators.
//! * this crate: the command line ([`cli`]) and the `unrealnet` binary.
//!
//! ## Frames and units
//! Metres, radians, seconds; timestamps are integer nanoseconds. Frames follow
//! REP-103: x forward, y left, z up. Poses are `nalgebra::Isometry3<f64>` named
//! `target_from_source`, so `p_target = target_from_source * p_source`. Grids
//! are row-major with cell (0, 0) at the front-left corner (largest x, largest
//! y); see [`core::grid`].
#![forbid(unsafe_code)]

pub mod cli;

pub use unrealnet_api as api;
pub use unrealnet_api::server;
pub use unrealnet_core as core;
pub use unrealnet_core::{error, io, map_file, render, ros};
pub use unrealnet_service as service;
pub use unrealnet_service::{config, logging, model, util};
pub use unrealnet_sim as sim;
pub use unrealnet_tools as tools;

pub use crate::core::cloud::PointCloud;
pub use crate::error::{Error, Result};

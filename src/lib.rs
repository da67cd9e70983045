//! # unrealnet
//!
//! Traversability for legged robots after UNRealNet (Triest et al.): features
//! of the terrain around a robot, with uncertainty, turned into traversability
//! for any robot from its critical values, and fused over time.
//!
//! ## Layout
//! The data path, in module order:
//! * [`io`]: scan and cloud readers (KITTI, sidecar `.bin`, PCD, PLY, LAS/LAZ, E57).
//! * [`core`]: the pure core: [`core::cloud`] point clouds, [`core::grid`]
//!   grids, [`core::features`] the paper's mapping baseline,
//!   [`core::traversability`] and [`core::profile`] robot-agnostic
//!   traversability and costs, [`core::fusion`] Kalman fusion over time.
//! * [`map_file`], [`render`]: feature maps on disk and as pictures.
//!
//! ## Frames and units
//! Metres, radians, seconds; timestamps are integer nanoseconds. Frames follow
//! REP-103: x forward, y left, z up. Poses are `nalgebra::Isometry3<f64>` named
//! `target_from_source`, so `p_target = target_from_source * p_source`. Grids
//! are row-major with cell (0, 0) at the front-left corner (largest x, largest
//! y); see [`core::grid`].
pub mod api;
pub mod cli;
pub mod config;
pub mod core;
pub mod error;
pub mod io;
pub mod map_file;
pub mod model;
pub mod render;
pub mod ros;
pub mod server;
pub mod service;
pub mod sim;
pub mod util;

pub use crate::core::cloud::PointCloud;
pub use crate::error::{Error, Result};

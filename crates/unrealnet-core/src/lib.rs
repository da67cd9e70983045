//! # unrealnet-core
//!
//! The pure core of unrealnet: geometry, the paper's mapping baseline,
//! traversability, Kalman fusion, and the readers and writers of clouds,
//! ROS 2 messages, feature-map files and pictures.
//!
//! Nothing in here awaits or touches the network: every function of the
//! geometry, feature, traversability and fusion modules is a deterministic
//! computation over in-memory data, which keeps it testable and lets every
//! front-end (CLI, gRPC, HTTP, Zenoh) share it. Only functions that say so
//! (`features::compute_features_threaded`) split their work over scoped
//! threads, joined before they return, with the same result whatever the
//! thread count. File I/O lives in [`io`] (clouds), [`map_file`] (feature
//! maps) and [`render`] (PNG), each named as such.
//!
//! Every `unsafe` block of the crate is in [`simd`], next to its SAFETY
//! argument; the rest of the crate is compiled with `unsafe_code` denied.
//!
//! ## Modules
//! * [`cloud`], [`grid`], [`frames`]: point clouds, grids and the frames
//!   between sensor, gravity-aligned and world.
//! * [`pillar`], [`pointnet`], [`features`], [`eigen3`]: the pillar contract
//!   of the network input, its first layer (PointNet + cell max-pool), and
//!   the paper's geometric features (the ground-truth baseline).
//! * [`feature_map`], [`traversability`], [`profile`]: feature maps with
//!   uncertainty, robot-agnostic traversability and costs.
//! * [`fusion`]: per-cell Kalman fusion over time; [`fused_file`]: a fused
//!   map as checkpoint bytes (pure, no I/O).
//! * [`sensor_view`]: where a lidar can see the floor (the blind disc under
//!   its lowest beam).
//! * [`io`], [`ros`], [`map_file`], [`render`]: cloud files, ROS 2 CDR
//!   messages, feature maps on disk, PNG heat maps.
//!
//! ## Frames and units
//! Metres, radians, seconds; timestamps are integer nanoseconds. Frames follow
//! REP-103: x forward, y left, z up. Poses are `nalgebra::Isometry3<f64>` named
//! `target_from_source`, so `p_target = target_from_source * p_source`. Grids
//! are row-major with cell (0, 0) at the front-left corner (largest x, largest
//! y); see [`grid`].
#![deny(unsafe_code)]

pub mod cloud;
pub mod deadline;
pub mod eigen3;
pub mod error;
pub mod feature_map;
pub mod features;
pub mod frames;
pub mod fused_file;
pub mod fusion;
pub mod grid;
pub mod io;
pub mod map_file;
pub mod parts;
pub mod path;
pub mod pillar;
pub mod pointnet;
pub mod pose_covariance;
pub mod profile;
pub mod render;
pub mod robot_id;
pub mod ros;
pub mod sensor_view;
#[allow(unsafe_code)]
pub mod simd;
pub mod trav_calibration;
pub mod traversability;
pub mod visibility;

pub use crate::cloud::PointCloud;
pub use crate::error::{Error, Result};

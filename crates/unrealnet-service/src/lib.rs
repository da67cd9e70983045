//! # unrealnet-service
//!
//! The service layer every front-end shares (gRPC, HTTP, Zenoh, ROS 2, CLI):
//! the model, one [`Robot`] pipeline per robot, the fused maps and their
//! checkpoints, the request model of queries, the metrics, and the domain
//! configuration (with who may do what, [`auth`]).
//!
//! Each robot has its own worker task and a queue of one: a new scan replaces
//! a waiting one (counted as dropped), so a slow robot never delays another
//! and nobody works on stale data. Inference itself is shared: scans of all
//! robots run through the model's sessions in turn. Blocking work (inference,
//! fusion, traversability) runs on tokio's blocking pool.
//!
//! Layers: this crate uses `unrealnet-core` (the pure maths) and nothing
//! above it; no wire format (protobuf, HTTP, Zenoh, TLS) is known here. The
//! front-ends (`unrealnet-api`) decode messages into the checked types of
//! this crate and hand scans to the one door, [`Service::submit`].
//!
//! * [`service`]: the [`Service`] itself (robots, queries, subscriptions).
//! * [`ingest`]: the scan door and the pose / transform records.
//! * [`checks`]: checks of values as they enter (poses, radii, inline maps).
//! * [`cloud`]: the checked cloud; [`robot`]: one robot's pipeline state;
//!   [`intake`]: rate limits and sequence gaps; [`self_filter`]: the robot's
//!   own body; [`query`]: the query model; [`ros_out`]: the ROS 2 outputs'
//!   messages; [`checkpoint`]: fused maps on disk; [`metrics`].
//! * [`model`]: the network through ONNX Runtime; [`config`]: the typed,
//!   validated configuration; [`auth`]: tokens, roles and the rule;
//!   [`logging`].
#![forbid(unsafe_code)]

pub mod auth;
pub mod checkpoint;
pub mod checks;
pub mod cloud;
pub mod config;
pub mod ingest;
pub mod intake;
pub mod logging;
pub mod malloc;
pub mod metrics;
pub mod model;
pub mod path_query;
pub mod query;
pub mod region;
pub mod robot;
pub mod ros_out;
pub mod self_filter;
pub mod sender;
pub mod service;
pub mod tile_files;
pub mod util;

pub use checks::{
    QUATERNION_NORM_TOLERANCE, check_inline_cells, check_inscribed_radius, check_pose,
    pose_from_parts,
};
pub use robot::Robot;
pub use service::{RobotStatus, Service, pose7};
pub use unrealnet_core::error::{Error, Result};

// The core under the names the modules use (`crate::core::grid`, ...).
use unrealnet_core as core;
use unrealnet_core::{error, ros};

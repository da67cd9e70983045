//! # unrealnet-tools
//!
//! Load and soak generators of unrealnet, apart from the service they load:
//! `unrealnet loadtest` ([`loadtest`]: a simulated fleet over Zenoh and a
//! planner over gRPC), its hostile traffic ([`hostile`]: garbage, id floods,
//! slow and idle connections, a cost-map stream), the reports ([`report`]),
//! the robots' payloads ([`payload`]), ROS 2 robots ([`ros2`]), the token
//! and TLS of the gRPC and HTTP clients ([`client`]), the arguments
//! ([`args`]), the `--cloud` value shared with `unrealnet bench`
//! ([`cloud_spec`]) and the load machine's CPU time ([`host`]).
//!
//! Layers: this crate uses the front-ends (`unrealnet-api`, to start an
//! in-process server), the Rust client and the generated protobuf types;
//! nothing in the service uses it.
#![forbid(unsafe_code)]

pub mod args;
pub mod client;
pub mod cloud_spec;
pub mod host;
pub mod hostile;
pub mod loadtest;
pub mod payload;
pub mod report;
pub mod ros2;

pub use args::LoadtestArgs;
pub use unrealnet_core::error::{Error, Result};

use unrealnet_core::error;

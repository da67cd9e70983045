//! # unrealnet-api
//!
//! The front-ends over the one service layer (`unrealnet-service`): gRPC
//! ([`grpc`], tonic), HTTP/JSON and the web view ([`http`], axum), Zenoh
//! ([`zenoh`]) with ROS 2 in ([`zenoh_ros`]) and out ([`zenoh_ros_out`]);
//! the accept loop with its connection limits ([`conn`]), TLS ([`tls`]),
//! call deadlines ([`deadline`]), and [`server`], which starts and stops them
//! all over one [`Service`]. [`convert`] maps the protobuf types ([`pb`])
//! to the service's checked types; each front-end only decodes and hands
//! scans to [`Service::submit`]. The domain [`Error`] is mapped exactly once
//! to a gRPC status and once to an HTTP response ([`status`]).
//!
//! Layers: this crate uses `unrealnet-service`, `unrealnet-core` and
//! `unrealnet-proto`; nothing below it knows a wire format.
#![forbid(unsafe_code)]

pub mod budget;
pub mod conn;
pub mod convert;
pub mod convert_path;
pub mod deadline;
pub mod grpc;
pub mod http;
pub mod server;
pub mod status;
pub mod tls;
pub mod zenoh;
pub mod zenoh_acl;
pub mod zenoh_ros;
pub mod zenoh_ros_out;

/// Generated protobuf and tonic code of `proto/unrealnet/v1/unrealnet.proto`
/// (the workspace's one copy, in `unrealnet-proto`).
pub use unrealnet_proto::pb;
pub use unrealnet_service::{Error, Result, Service};

use unrealnet_core as core;
use unrealnet_core::{error, ros};
use unrealnet_service as service;
use unrealnet_service::{config, logging, model};

/// Validates a configuration for serving: the service's own checks
/// ([`config::Config::into_valid`]), then what only the front-ends can
/// check: that the TLS files read and make a server config, and that the
/// Zenoh settings (and `zenoh.config_file`) make a session config. Run
/// before anything binds ([`server::start`] runs it again).
pub fn validate(config: config::Config) -> Result<config::ValidConfig> {
    let valid = config.into_valid()?;
    check_front_ends(&valid)?;
    Ok(valid)
}

/// The front-end half of [`validate`] on an already valid config.
pub fn check_front_ends(config: &config::Config) -> Result<()> {
    tls::server_config(&config.tls)?;
    zenoh::check_config(&config.zenoh, config.auth.enabled).map(drop)
}

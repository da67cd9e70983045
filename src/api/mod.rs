//! Front-ends over the [`crate::service`] layer: gRPC ([`grpc`]), HTTP/JSON
//! and the web view ([`http`]), Zenoh ([`zenoh`]); [`pb`] holds the
//! generated protobuf types and [`convert`] the mapping to domain types.
//! Each maps the domain [`crate::Error`] exactly once ([`status`]).

pub mod auth;
pub mod conn;
pub mod convert;
pub mod deadline;
pub mod grpc;
pub mod http;
pub mod status;
pub mod tls;
pub mod zenoh;
pub mod zenoh_ros;
pub mod zenoh_ros_out;

/// Generated protobuf and tonic code of `proto/unrealnet/v1/unrealnet.proto`
/// (the workspace's one copy, in `unrealnet-proto`).
pub use unrealnet_proto::pb;

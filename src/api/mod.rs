//! Front-ends over the [`crate::service`] layer: gRPC ([`grpc`]), HTTP/JSON
//! and the web view ([`http`]), Zenoh ([`zenoh`]); [`pb`] holds the
//! generated protobuf types and [`convert`] the mapping to domain types.
//! Each maps the domain [`crate::Error`] exactly once ([`status`]).

pub mod codec;
pub mod convert;
pub mod grpc;
pub mod http;
pub mod status;
pub mod zenoh;
pub mod zenoh_ros;

/// Generated protobuf and tonic code of `proto/unrealnet/v1/unrealnet.proto`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod pb {
    tonic::include_proto!("unrealnet.v1");

    /// The file descriptor set, for gRPC server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("unrealnet_descriptor");
}

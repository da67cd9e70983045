//! # unrealnet-proto
//!
//! The generated protobuf and tonic code of
//! `proto/unrealnet/v1/unrealnet.proto`, server and client stubs, compiled
//! once for the server, the Rust client (`clients/rust`), the demo and the
//! CLI's `query`. Frames, units and cell order are documented in the proto:
//! metres and radians, x forward, y left, z up; layers row-major with row 0
//! the forward-most row and col 0 the left-most column.
#![forbid(unsafe_code)]

pub mod codec;
pub mod points;

/// Generated protobuf and tonic code (package `unrealnet.v1`).
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod pb {
    tonic::include_proto!("unrealnet.v1");

    /// The file descriptor set, for gRPC server reflection.
    pub const FILE_DESCRIPTOR_SET: &[u8] =
        tonic::include_file_descriptor_set!("unrealnet_descriptor");
}

/// Largest gRPC message accepted or sent, by the server and by the clients
/// (a fused map with all layers is ~2 MB, a 130k-point cloud ~1.6 MB); the
/// server's `grpc.max_message_bytes` defaults to it.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

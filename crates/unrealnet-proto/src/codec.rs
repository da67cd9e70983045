//! The protobuf codec of the generated gRPC code (server and client stubs):
//! tonic's prost codec, except that a message that does not parse is
//! answered INVALID_ARGUMENT (the peer sent bad bytes) instead of tonic's
//! INTERNAL.

use prost::Message;
use prost::bytes::Buf;
use std::marker::PhantomData;
use tonic::Status;
use tonic::codec::{Codec, DecodeBuf, Decoder};
use tonic_prost::ProstEncoder;

/// Prost codec with caller-facing decode errors.
#[derive(Debug, Clone, Copy)]
pub struct Codec2<T, U>(PhantomData<(T, U)>);

impl<T, U> Default for Codec2<T, U> {
    fn default() -> Self {
        Self(PhantomData)
    }
}

impl<T, U> Codec for Codec2<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = MessageDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstEncoder::default()
    }

    fn decoder(&mut self) -> Self::Decoder {
        MessageDecoder(PhantomData)
    }
}

/// Decodes `U`, naming the message type in errors.
#[derive(Debug, Clone, Copy)]
pub struct MessageDecoder<U>(PhantomData<U>);

impl<U: Message + Default + 'static> Decoder for MessageDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        decode_message::<U>(buf).map(Some).map_err(|e| {
            let name = std::any::type_name::<U>()
                .rsplit("::")
                .next()
                .unwrap_or("message");
            Status::invalid_argument(format!(
                "malformed protobuf: not a valid unrealnet.v1.{name} ({e})"
            ))
        })
    }
}

/// `U::decode(buf)`, except that a robot's scan (`RobotCloud`, gRPC
/// IngestCloud) held in one contiguous chunk is decoded by
/// [`crate::points::decode_robot_cloud`]: the same message or error, its
/// points converted in one pass.
fn decode_message<U: Message + Default + 'static>(
    buf: &mut DecodeBuf<'_>,
) -> Result<U, prost::DecodeError> {
    let mut out: Option<U> = None;
    let len = buf.remaining();
    // `U` is `RobotCloud` exactly when `out` is an `Option<RobotCloud>`
    if let Some(slot) =
        (&mut out as &mut dyn std::any::Any).downcast_mut::<Option<crate::pb::RobotCloud>>()
        && buf.chunk().len() >= len
    {
        *slot = Some(crate::points::decode_robot_cloud(&buf.chunk()[..len])?);
        buf.advance(len);
    }
    match out {
        Some(msg) => Ok(msg),
        None => U::decode(buf),
    }
}

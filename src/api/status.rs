//! The one mapping of domain errors to gRPC status codes and HTTP responses.
//! Internal details are logged here and never sent.

use crate::error::Error;

/// Short class name of an error, for metrics and JSON bodies.
pub fn class(e: &Error) -> &'static str {
    match e {
        Error::InvalidArgument { .. } | Error::Format { .. } => "invalid_argument",
        Error::NotFound { .. } => "not_found",
        Error::ResourceExhausted { .. } => "resource_exhausted",
        Error::Unavailable { .. } => "unavailable",
        Error::Aborted { .. } => "aborted",
        Error::Io { .. } | Error::Internal { .. } => "internal",
    }
}

/// The message a caller sees.
pub fn public_message(e: &Error) -> String {
    match e {
        Error::Internal { stage, detail } => {
            eprintln!("unrealnet: internal error in {stage}: {detail}");
            e.to_string()
        }
        Error::Io { path, source } => {
            eprintln!("unrealnet: I/O error on {}: {source}", path.display());
            "internal error: a server-side file could not be read or written".into()
        }
        _ => e.to_string(),
    }
}

/// gRPC status for a domain error.
pub fn to_status(e: &Error) -> tonic::Status {
    let msg = public_message(e);
    match e {
        Error::InvalidArgument { .. } | Error::Format { .. } => {
            tonic::Status::invalid_argument(msg)
        }
        Error::NotFound { .. } => tonic::Status::not_found(msg),
        Error::ResourceExhausted { .. } => tonic::Status::resource_exhausted(msg),
        Error::Unavailable { .. } => tonic::Status::unavailable(msg),
        Error::Aborted { .. } => tonic::Status::aborted(msg),
        Error::Io { .. } | Error::Internal { .. } => tonic::Status::internal(msg),
    }
}

/// HTTP status code for a domain error.
pub fn http_code(e: &Error) -> axum::http::StatusCode {
    use axum::http::StatusCode;
    match e {
        Error::InvalidArgument { .. } | Error::Format { .. } => StatusCode::BAD_REQUEST,
        Error::NotFound { .. } => StatusCode::NOT_FOUND,
        Error::ResourceExhausted { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        Error::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
        Error::Aborted { .. } => StatusCode::CONFLICT,
        Error::Io { .. } | Error::Internal { .. } => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

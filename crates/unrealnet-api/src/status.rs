//! The one mapping of domain errors to gRPC status codes and HTTP responses.
//! Internal details are never sent: [`log_internal`] (in `crate::logging`) logs them, once per
//! error, at the one place each error is mapped (gRPC [`to_status`], the
//! HTTP error response, the Zenoh query reply, or the robot worker for scans
//! nobody waits on).

use crate::error::Error;
pub use crate::logging::log_internal;

/// Short class name of an error, for metrics and JSON bodies.
pub fn class(e: &Error) -> &'static str {
    match e {
        Error::InvalidArgument { .. } | Error::Format { .. } => "invalid_argument",
        Error::NotFound { .. } => "not_found",
        Error::ResourceExhausted { .. } => "resource_exhausted",
        Error::RateLimited { .. } => "rate_limited",
        Error::Unavailable { .. } => "unavailable",
        Error::Aborted { .. } => "aborted",
        Error::Unauthenticated { .. } => "unauthenticated",
        Error::PermissionDenied { .. } => "permission_denied",
        Error::DeadlineExceeded { .. } => "deadline_exceeded",
        Error::Io { .. } | Error::Internal { .. } => "internal",
    }
}

/// The message a caller sees (no side effect; internal details left out).
pub fn public_message(e: &Error) -> String {
    match e {
        Error::Io { .. } => {
            "internal error: a server-side file could not be read or written".into()
        }
        _ => e.to_string(),
    }
}

/// gRPC status for a domain error (logs internal details, see
/// [`log_internal`]).
pub fn to_status(e: &Error) -> tonic::Status {
    log_internal(e);
    let msg = public_message(e);
    match e {
        Error::InvalidArgument { .. } | Error::Format { .. } => {
            tonic::Status::invalid_argument(msg)
        }
        Error::NotFound { .. } => tonic::Status::not_found(msg),
        Error::ResourceExhausted { .. } | Error::RateLimited { .. } => {
            tonic::Status::resource_exhausted(msg)
        }
        Error::Unavailable { .. } => tonic::Status::unavailable(msg),
        Error::Aborted { .. } => tonic::Status::aborted(msg),
        Error::Unauthenticated { .. } => tonic::Status::unauthenticated(msg),
        Error::PermissionDenied { .. } => tonic::Status::permission_denied(msg),
        Error::DeadlineExceeded { .. } => tonic::Status::deadline_exceeded(msg),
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
        Error::RateLimited { .. } => StatusCode::TOO_MANY_REQUESTS,
        Error::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
        Error::Aborted { .. } => StatusCode::CONFLICT,
        Error::Unauthenticated { .. } => StatusCode::UNAUTHORIZED,
        Error::PermissionDenied { .. } => StatusCode::FORBIDDEN,
        Error::DeadlineExceeded { .. } => StatusCode::GATEWAY_TIMEOUT,
        Error::Io { .. } | Error::Internal { .. } => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

/// One log line per key expression per 10 s for refused Zenoh messages
/// (each is counted in `/metrics` all the same).
pub(crate) static REFUSALS: std::sync::LazyLock<crate::logging::RateLimited> =
    std::sync::LazyLock::new(|| {
        crate::logging::RateLimited::new(std::time::Duration::from_secs(10))
    });

/// Logs a refused Zenoh message (RobotCloud, RobotPose or ROS 2), rate-limited per key (see [`REFUSALS`]).
pub(crate) fn log_refusal(what: &str, key: &str, e: &Error) {
    crate::logging::log_internal(e);
    if let Some(held_back) = REFUSALS.allow(key) {
        tracing::warn!(
            key = %key,
            held_back,
            "zenoh {what} refused: {}",
            public_message(e)
        );
    }
}

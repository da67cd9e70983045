//! The one domain error type of the crate.
//!
//! Every fallible library function returns [`Error`]. Front-ends map it exactly
//! once: the CLI prints it, the gRPC layer turns it into a `tonic::Status`, the
//! HTTP layer into a JSON error body. Messages name the offending file, field or
//! place and say what was expected; they never carry internal state.

use std::path::PathBuf;

/// Result alias used throughout the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, in terms a caller can act on.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A file's content does not follow its format.
    #[error("{}: at {place}: expected {expected}", path.display())]
    Format {
        /// The file concerned.
        path: PathBuf,
        /// Where in the file (line, byte offset, header key, point index, ...).
        place: String,
        /// What the reader expected to find there.
        expected: String,
    },
    /// A caller-supplied value is out of range or inconsistent.
    #[error("invalid argument `{field}`: {reason}")]
    InvalidArgument {
        /// Name of the argument or field (dotted path for nested fields).
        field: String,
        /// Why it was refused, including the accepted range where there is one.
        reason: String,
    },
    /// A named thing (robot, profile, layer, file) does not exist.
    #[error("not found: {what}")]
    NotFound {
        /// What was looked for.
        what: String,
    },
    /// A request exceeds a configured size or rate limit.
    #[error("resource exhausted: {what}")]
    ResourceExhausted {
        /// Which limit and by how much.
        what: String,
    },
    /// A caller sends faster than a configured rate (gRPC
    /// RESOURCE_EXHAUSTED, HTTP 429).
    #[error("rate limited: {what}")]
    RateLimited {
        /// Which rate and what was refused.
        what: String,
    },
    /// A needed component is not available (e.g. the ONNX Runtime library or
    /// the model); the message says how to fix it.
    #[error("unavailable: {what}")]
    Unavailable {
        /// What is missing and how to provide it.
        what: String,
    },
    /// The work was abandoned (e.g. a queued scan superseded by a newer one).
    #[error("aborted: {what}")]
    Aborted {
        /// What was abandoned and why.
        what: String,
    },
    /// The caller did not prove who it is (no, malformed or unknown
    /// credentials).
    #[error("unauthenticated: {what}")]
    Unauthenticated {
        /// What was missing or wrong (never the presented secret).
        what: String,
    },
    /// The caller is known but its role or scope does not allow the call.
    #[error("permission denied: {what}")]
    PermissionDenied {
        /// Which role or scope was missing for what.
        what: String,
    },
    /// The request's deadline passed before its work finished; the work was
    /// stopped.
    #[error("deadline exceeded: {what}")]
    DeadlineExceeded {
        /// Which stage was stopped and after how long.
        what: String,
    },
    /// A failure inside the service that the caller cannot fix; details are
    /// logged by the service, the message names only the stage.
    #[error("internal error in {stage}")]
    Internal {
        /// The pipeline stage that failed.
        stage: String,
        /// The underlying cause (logged, never sent to callers).
        detail: String,
    },
}

impl Error {
    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidArgument {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(
        path: impl Into<PathBuf>,
        place: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        Error::Format {
            path: path.into(),
            place: place.into(),
            expected: expected.into(),
        }
    }

    /// Shorthand for [`Error::Internal`].
    pub fn internal(stage: impl Into<String>, detail: impl std::fmt::Display) -> Self {
        Error::Internal {
            stage: stage.into(),
            detail: detail.to_string(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

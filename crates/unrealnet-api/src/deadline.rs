//! The deadline of a request: the caller's (`grpc-timeout` on gRPC,
//! `x-request-timeout-ms` or `grpc-timeout` on HTTP) or the server's
//! `server.request_timeout_s`, whichever comes first.

use crate::core::deadline::Deadline;
use crate::error::{Error, Result};
use axum::http::HeaderMap;
use std::time::Duration;

/// Longest caller timeout taken at face value (a larger one is the
/// server's limit anyway).
const MAX_CALLER_TIMEOUT: Duration = Duration::from_secs(86_400);

/// Parses a gRPC timeout header value: up to 8 digits and a unit
/// (`H`, `M`, `S`, `m`, `u`, `n`), e.g. `250m`.
pub fn parse_grpc_timeout(v: &str) -> Option<Duration> {
    let (digits, unit) = v.split_at(v.len().checked_sub(1)?);
    if digits.is_empty() || digits.len() > 8 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n: u64 = digits.parse().ok()?;
    let d = match unit {
        "H" => Duration::from_secs(n.checked_mul(3600)?),
        "M" => Duration::from_secs(n.checked_mul(60)?),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    };
    Some(d.min(MAX_CALLER_TIMEOUT))
}

/// The deadline of a request with `headers`, starting now.
pub fn of_request(headers: &HeaderMap, server_timeout_s: f64) -> Result<Deadline> {
    let server = Deadline::after(Duration::from_secs_f64(server_timeout_s));
    let header = |name: &str| {
        headers.get(name).map(|v| {
            v.to_str()
                .map_err(|_| Error::invalid(name, "is not ASCII"))
                .map(str::trim)
                .map(String::from)
        })
    };
    let caller = if let Some(v) = header("grpc-timeout") {
        let v = v?;
        Some(parse_grpc_timeout(&v).ok_or_else(|| {
            Error::invalid(
                "grpc-timeout",
                format!("`{v}` is not a gRPC timeout (1 to 8 digits and one of H M S m u n)"),
            )
        })?)
    } else if let Some(v) = header("x-request-timeout-ms") {
        let v = v?;
        let ms: f64 = v
            .parse()
            .ok()
            .filter(|m: &f64| m.is_finite() && *m >= 0.0)
            .ok_or_else(|| {
                Error::invalid(
                    "x-request-timeout-ms",
                    format!("`{v}` is not a non-negative number of milliseconds"),
                )
            })?;
        Some(Duration::from_secs_f64(ms / 1e3).min(MAX_CALLER_TIMEOUT))
    } else {
        None
    };
    Ok(caller.map_or(server, |d| server.min(Deadline::after(d))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse() {
        assert_eq!(parse_grpc_timeout("250m"), Some(Duration::from_millis(250)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("5n"), Some(Duration::from_nanos(5)));
        for bad in ["", "m", "12", "123456789S", "1x", "-1S", "1.5S"] {
            assert_eq!(parse_grpc_timeout(bad), None, "{bad}");
        }
    }
}

//! Logging through `tracing`: levels, a span per robot (`robot`) and per
//! request (`grpc`, `http`), `RUST_LOG`-style filtering (default
//! `info,zenoh=warn`), and one JSON object per line for containers
//! (`UNREALNET_LOG_FORMAT=json`). Everything goes to stderr.
//!
//! Bad input is counted in `/metrics`; its log lines go through
//! [`RateLimited`] so that a flood of junk cannot flood the log.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Logs the details of an internal or server-side I/O error (nothing for
/// the caller's own errors, which are counted in the metrics). Called once
/// per error, where it is mapped for its caller (`api::status`) or, for a
/// scan nobody waits on, by the robot's worker.
pub fn log_internal(e: &crate::Error) {
    use crate::Error;
    match e {
        Error::Internal { stage, detail } => {
            tracing::error!(stage = %stage, "internal error: {detail}");
        }
        Error::Io { path, source } => {
            tracing::error!(path = %path.display(), "I/O error: {source}");
        }
        _ => {}
    }
}

/// Filter used when `RUST_LOG` is unset.
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh_transport=warn,ort=warn";

/// Installs the global subscriber (once; later calls do nothing). A
/// `RUST_LOG` that does not parse is reported and the default used.
pub fn init() {
    use tracing_subscriber::EnvFilter;
    let (filter, bad) = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => match EnvFilter::try_new(&v) {
            Ok(f) => (f, None),
            Err(e) => (
                EnvFilter::new(DEFAULT_FILTER),
                Some(format!("RUST_LOG `{v}`: {e}")),
            ),
        },
        _ => (EnvFilter::new(DEFAULT_FILTER), None),
    };
    let json = std::env::var("UNREALNET_LOG_FORMAT").is_ok_and(|v| v.eq_ignore_ascii_case("json"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false);
    let installed = if json {
        builder.json().with_current_span(true).try_init().is_ok()
    } else {
        builder.try_init().is_ok()
    };
    if let (true, Some(bad)) = (installed, bad) {
        tracing::warn!("{bad}; using `{DEFAULT_FILTER}`");
    }
}

/// Most keys [`RateLimited`] tracks; past this it forgets them all (a flood
/// of distinct keys then logs at most this many lines per interval).
const MAX_KEYS: usize = 1024;

/// Lets through one log line per key per interval and says how many were
/// held back in between.
#[derive(Debug)]
pub struct RateLimited {
    interval: Duration,
    last: Mutex<HashMap<String, (Instant, u64)>>,
}

impl RateLimited {
    /// One line per key per `interval`.
    pub fn new(interval: Duration) -> Self {
        Self {
            interval,
            last: Mutex::new(HashMap::new()),
        }
    }

    /// `Some(suppressed)` if a line for `key` may be logged now (with the
    /// count held back since the last one), `None` if it is held back.
    pub fn allow(&self, key: &str) -> Option<u64> {
        let Ok(mut last) = self.last.lock() else {
            return Some(0);
        };
        let now = Instant::now();
        if let Some((at, held)) = last.get_mut(key) {
            if now.duration_since(*at) < self.interval {
                *held += 1;
                return None;
            }
            let n = *held;
            *at = now;
            *held = 0;
            return Some(n);
        }
        if last.len() >= MAX_KEYS {
            last.clear();
        }
        last.insert(key.to_string(), (now, 0));
        Some(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_key_per_interval_with_the_held_back_count() {
        let r = RateLimited::new(Duration::from_millis(200));
        assert_eq!(r.allow("a"), Some(0));
        assert_eq!(r.allow("a"), None);
        assert_eq!(r.allow("a"), None);
        assert_eq!(r.allow("b"), Some(0));
        std::thread::sleep(Duration::from_millis(250));
        assert_eq!(r.allow("a"), Some(2));
    }
}

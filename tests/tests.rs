//! One integration-test binary; a module per area.
#![allow(clippy::unwrap_used)]
mod it;

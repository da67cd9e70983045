//! unrealnet: traversability for legged robots, after UNRealNet.
pub mod core;
pub mod error;
pub mod io;

pub use crate::core::cloud::PointCloud;
pub use crate::error::{Error, Result};

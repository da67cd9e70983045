//! ROS 2 ingestion over Zenoh (rmw_zenoh and zenoh-bridge-ros2dds keys):
//! PointCloud2 and Odometry in CDR, decoded by [`crate::ros`].

use crate::error::Result;
use crate::service::Service;
use std::sync::Arc;

/// Starts the ROS subscribers.
pub async fn start(_service: Arc<Service>, _session: &zenoh::Session) -> Result<Vec<tokio::task::JoinHandle<()>>> {
    Ok(Vec::new())
}

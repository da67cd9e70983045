//! Prometheus metrics of the service (served on HTTP `/metrics`).

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;

/// A pipeline stage.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StageLabel {
    /// preprocess, inference, fusion, traversability, serialize, total.
    pub stage: String,
}

/// A robot.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RobotLabel {
    /// The robot id.
    pub robot: String,
}

/// A request outcome per front-end.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabel {
    /// grpc, http or zenoh.
    pub frontend: String,
    /// ok or the error class (invalid_argument, not_found, ...).
    pub outcome: String,
}

/// All metrics.
pub struct Metrics {
    registry: Registry,
    /// Seconds per pipeline stage.
    pub stage_seconds: Family<StageLabel, Histogram>,
    /// Scans fused, per robot.
    pub scans_fused: Family<RobotLabel, Counter>,
    /// Scans superseded in a robot's queue by a newer one before processing.
    pub scans_dropped: Family<RobotLabel, Counter>,
    /// Scans refused (bad input) or failed, per robot.
    pub scans_rejected: Family<RobotLabel, Counter>,
    /// Scans waiting in a robot's queue (0 or 1: the queue keeps the newest).
    pub queue_depth: Family<RobotLabel, Gauge>,
    /// Requests by front-end and outcome.
    pub requests: Family<RequestLabel, Counter>,
    /// NaN/Inf points removed from ROS PointCloud2 messages (no-return pixels).
    pub ros_nonfinite_removed: Family<RobotLabel, Counter>,
}

impl std::fmt::Debug for Metrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Metrics")
    }
}

impl Default for Metrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("unrealnet");
        // 0.1 ms .. ~6.5 s
        let stage_seconds = Family::<StageLabel, Histogram>::new_with_constructor(|| {
            Histogram::new(prometheus_client::metrics::histogram::exponential_buckets(
                1e-4, 2.0, 17,
            ))
        });
        let scans_fused = Family::<RobotLabel, Counter>::default();
        let scans_dropped = Family::<RobotLabel, Counter>::default();
        let scans_rejected = Family::<RobotLabel, Counter>::default();
        let queue_depth = Family::<RobotLabel, Gauge>::default();
        let requests = Family::<RequestLabel, Counter>::default();
        let ros_nonfinite_removed = Family::<RobotLabel, Counter>::default();
        registry.register(
            "stage_seconds",
            "Wall time of each pipeline stage",
            stage_seconds.clone(),
        );
        registry.register(
            "scans_fused",
            "Scans fused into a robot's map",
            scans_fused.clone(),
        );
        registry.register(
            "scans_dropped",
            "Scans superseded by a newer scan before processing",
            scans_dropped.clone(),
        );
        registry.register(
            "scans_rejected",
            "Scans refused as bad input or failed",
            scans_rejected.clone(),
        );
        registry.register(
            "queue_depth",
            "Scans waiting in a robot's queue",
            queue_depth.clone(),
        );
        registry.register(
            "requests",
            "Requests by front-end and outcome",
            requests.clone(),
        );
        registry.register(
            "ros_nonfinite_points_removed",
            "NaN/Inf points removed from ROS clouds",
            ros_nonfinite_removed.clone(),
        );
        Self {
            registry,
            stage_seconds,
            scans_fused,
            scans_dropped,
            scans_rejected,
            queue_depth,
            requests,
            ros_nonfinite_removed,
        }
    }
}

impl Metrics {
    /// Removes every per-robot series of `robot` (its slot expired).
    pub fn forget_robot(&self, robot: &str) {
        let label = RobotLabel {
            robot: robot.to_string(),
        };
        self.scans_fused.remove(&label);
        self.scans_dropped.remove(&label);
        self.scans_rejected.remove(&label);
        self.queue_depth.remove(&label);
        self.ros_nonfinite_removed.remove(&label);
    }

    /// Records `ms` for `stage`.
    pub fn observe_ms(&self, stage: &str, ms: f64) {
        self.stage_seconds
            .get_or_create(&StageLabel {
                stage: stage.to_string(),
            })
            .observe(ms * 1e-3);
    }

    /// Counts one request outcome.
    pub fn request(&self, frontend: &str, outcome: &str) {
        self.requests
            .get_or_create(&RequestLabel {
                frontend: frontend.into(),
                outcome: outcome.into(),
            })
            .inc();
    }

    /// The text exposition format.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        if prometheus_client::encoding::text::encode(&mut out, &self.registry).is_err() {
            out.clear();
        }
        out
    }
}

/// Label for a robot.
pub fn robot(id: &str) -> RobotLabel {
    RobotLabel {
        robot: id.to_string(),
    }
}

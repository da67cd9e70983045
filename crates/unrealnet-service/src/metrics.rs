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

/// A connection event per front-end.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ConnLabel {
    /// grpc or http.
    pub frontend: String,
    /// Why it was closed or refused: `limit`, `limit_per_ip`, `idle`,
    /// `first_byte_timeout`, `header_timeout`, `tls_handshake`.
    pub reason: String,
}

/// A front-end.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct FrontendLabel {
    /// grpc or http.
    pub frontend: String,
}

/// A kind of published message (`occupancy_grid`, `grid_map`).
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct KindLabel {
    /// The kind.
    pub kind: String,
}

/// Why a checkpoint file was skipped at start.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ReasonLabel {
    /// `truncated`, `checksum`, `corrupt`, `version`, `grid`, `too_large`,
    /// `robot_id`, `max_robots`, `not_served`, `io` (`service::checkpoint::Skip`).
    pub reason: String,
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
    /// ROS clouds refused for a frame with no known transform to the base.
    pub ros_unknown_frame: Family<RobotLabel, Counter>,
    /// Points dropped by a robot's self filter (`self_filter` boxes).
    pub self_filtered_points: Family<RobotLabel, Counter>,
    /// ROS 2 messages published (OccupancyGrid, GridMap), by topic kind.
    pub ros_published: Family<KindLabel, Counter>,
    /// Fused-map checkpoints written (`state.dir`).
    pub checkpoints_written: Counter,
    /// Checkpoint writes that failed (retried at the next interval).
    pub checkpoint_write_failures: Counter,
    /// Robots restored from checkpoints at start.
    pub checkpoints_restored: Counter,
    /// Checkpoint files skipped at start, by reason.
    pub checkpoints_skipped: Family<ReasonLabel, Counter>,
    /// Wall time of the latest checkpoint run, s.
    pub checkpoint_seconds: Gauge<f64, std::sync::atomic::AtomicU64>,
    /// Open connections per front-end.
    pub connections_open: Family<FrontendLabel, Gauge>,
    /// Connections refused at accept or closed by the server, by reason.
    pub connections_closed: Family<ConnLabel, Counter>,
    /// Requests whose deadline passed, by the stage that stopped.
    pub deadline_exceeded: Family<StageLabel, Counter>,
    /// Scans refused by a robot's rate limit (admitted robots only).
    pub rate_limited: Family<RobotLabel, Counter>,
    /// Scans a robot sent that never arrived (gaps in its sequence numbers).
    pub scans_lost_in_transport: Family<RobotLabel, Counter>,
    /// Jumps in a robot's numbering beyond `limits.max_sequence_gap` (a
    /// restarted sender or a forged number; never counted as loss).
    pub sequence_restarts: Family<RobotLabel, Counter>,
    /// Zenoh payloads over `server.max_message_bytes`, dropped unread.
    pub zenoh_oversize: Counter,
    /// New robots refused because their sender already brought
    /// `limits.max_robots_per_source` robots.
    pub robots_refused_per_source: Counter,
    /// World tiles moved to `state.dir` past `fusion.tiles_in_memory`.
    pub tiles_spilled: Counter,
    /// World tiles read back from `state.dir`.
    pub tiles_loaded: Counter,
    /// World tiles dropped past `fusion.tiles_in_memory` (no `state.dir`,
    /// or a write that failed).
    pub tiles_dropped: Counter,
    /// Tile files that could not be read (left in place, logged).
    pub tile_read_failures: Counter,
    /// Tile files removed past `fusion.tile_files_per_robot` (the area
    /// farthest from the robot is forgotten; logged).
    pub tiles_forgotten: Counter,
    /// World tiles all robots hold in memory (`fusion.tiles_in_memory_total`
    /// bounds it).
    pub tiles_in_memory: Gauge,
    /// Fused-map traversability queries answered from the robot's last
    /// answer (the same question of the same map, e.g. a planner asking
    /// for the cost map the Zenoh publisher just computed).
    pub cost_map_cache_hits: Counter,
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
        let ros_unknown_frame = Family::<RobotLabel, Counter>::default();
        let self_filtered_points = Family::<RobotLabel, Counter>::default();
        let ros_published = Family::<KindLabel, Counter>::default();
        let checkpoints_written = Counter::default();
        let checkpoint_write_failures = Counter::default();
        let checkpoints_restored = Counter::default();
        let checkpoints_skipped = Family::<ReasonLabel, Counter>::default();
        let checkpoint_seconds = Gauge::<f64, std::sync::atomic::AtomicU64>::default();
        registry.register(
            "checkpoints_written",
            "Fused-map checkpoints written to state.dir",
            checkpoints_written.clone(),
        );
        registry.register(
            "checkpoint_write_failures",
            "Fused-map checkpoint writes that failed",
            checkpoint_write_failures.clone(),
        );
        registry.register(
            "checkpoints_restored",
            "Robots restored from checkpoints at start",
            checkpoints_restored.clone(),
        );
        registry.register(
            "checkpoints_skipped",
            "Checkpoint files skipped at start (corrupt, truncated, other version or grid, ...)",
            checkpoints_skipped.clone(),
        );
        registry.register(
            "checkpoint_duration_seconds",
            "Wall time of the latest checkpoint run",
            checkpoint_seconds.clone(),
        );
        let connections_open = Family::<FrontendLabel, Gauge>::default();
        let connections_closed = Family::<ConnLabel, Counter>::default();
        let deadline_exceeded = Family::<StageLabel, Counter>::default();
        let rate_limited = Family::<RobotLabel, Counter>::default();
        let scans_lost_in_transport = Family::<RobotLabel, Counter>::default();
        let sequence_restarts = Family::<RobotLabel, Counter>::default();
        let zenoh_oversize = Counter::default();
        let robots_refused_per_source = Counter::default();
        let (tiles_spilled, tiles_loaded, tiles_dropped, tile_read_failures, tiles_forgotten) = (
            Counter::default(),
            Counter::default(),
            Counter::default(),
            Counter::default(),
            Counter::default(),
        );
        for (name, help, c) in [
            (
                "tiles_spilled",
                "World tiles moved to state.dir past fusion.tiles_in_memory",
                &tiles_spilled,
            ),
            (
                "tiles_loaded",
                "World tiles read back from state.dir",
                &tiles_loaded,
            ),
            (
                "tiles_dropped",
                "World tiles dropped past fusion.tiles_in_memory (no state.dir, or a failed write)",
                &tiles_dropped,
            ),
            (
                "tile_read_failures",
                "Tile files that could not be read",
                &tile_read_failures,
            ),
            (
                "tiles_forgotten",
                "Tile files removed past fusion.tile_files_per_robot (the area farthest from the robot)",
                &tiles_forgotten,
            ),
        ] {
            registry.register(name, help, c.clone());
        }
        let cost_map_cache_hits = Counter::default();
        registry.register(
            "cost_map_cache_hits",
            "Fused-map traversability queries answered from the last answer to the same question of the same map",
            cost_map_cache_hits.clone(),
        );
        let tiles_in_memory = Gauge::default();
        registry.register(
            "tiles_in_memory",
            "World tiles all robots hold in memory (bounded by fusion.tiles_in_memory_total)",
            tiles_in_memory.clone(),
        );
        registry.register(
            "robots_refused_per_source",
            "New robots refused because their sender already brought limits.max_robots_per_source robots",
            robots_refused_per_source.clone(),
        );
        registry.register(
            "connections_open",
            "Open connections per front-end",
            connections_open.clone(),
        );
        registry.register(
            "connections_closed",
            "Connections refused or closed by the server, by reason",
            connections_closed.clone(),
        );
        registry.register(
            "deadline_exceeded",
            "Requests stopped at their deadline, by stage",
            deadline_exceeded.clone(),
        );
        registry.register(
            "scans_rate_limited",
            "Scans refused by a robot's rate limit",
            rate_limited.clone(),
        );
        registry.register(
            "scans_lost_in_transport",
            "Scans missing from a robot's sequence numbers",
            scans_lost_in_transport.clone(),
        );
        registry.register(
            "sequence_restarts",
            "Jumps in a robot's numbering (sequence or ROS 2 stamps) beyond limits.max_sequence_gap: a restarted sender or a forged number, not counted as loss",
            sequence_restarts.clone(),
        );
        registry.register(
            "zenoh_oversize_payloads",
            "Zenoh payloads over server.max_message_bytes, dropped",
            zenoh_oversize.clone(),
        );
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
        registry.register(
            "ros_unknown_frame",
            "ROS clouds refused: no transform from the robot's base frame to the cloud's frame",
            ros_unknown_frame.clone(),
        );
        registry.register(
            "self_filtered_points",
            "Points dropped by a robot's self filter before the model",
            self_filtered_points.clone(),
        );
        registry.register(
            "ros_published",
            "ROS 2 messages published over Zenoh, by kind (occupancy_grid, grid_map)",
            ros_published.clone(),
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
            ros_unknown_frame,
            self_filtered_points,
            ros_published,
            checkpoints_written,
            checkpoint_write_failures,
            checkpoints_restored,
            checkpoints_skipped,
            checkpoint_seconds,
            connections_open,
            connections_closed,
            deadline_exceeded,
            rate_limited,
            scans_lost_in_transport,
            sequence_restarts,
            zenoh_oversize,
            robots_refused_per_source,
            tiles_spilled,
            tiles_loaded,
            tiles_dropped,
            tile_read_failures,
            tiles_forgotten,
            tiles_in_memory,
            cost_map_cache_hits,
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
        self.ros_unknown_frame.remove(&label);
        self.self_filtered_points.remove(&label);
        self.rate_limited.remove(&label);
        self.scans_lost_in_transport.remove(&label);
        self.sequence_restarts.remove(&label);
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

    /// Counts a connection refused or closed by the server.
    pub fn connection_closed(&self, frontend: &str, reason: &str) {
        self.connections_closed
            .get_or_create(&ConnLabel {
                frontend: frontend.into(),
                reason: reason.into(),
            })
            .inc();
    }

    /// The open-connection gauge of `frontend`.
    pub fn connections(&self, frontend: &str) -> Gauge {
        self.connections_open
            .get_or_create(&FrontendLabel {
                frontend: frontend.into(),
            })
            .clone()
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

//! The service's configuration: one typed TOML file, environment overrides,
//! command-line overrides, validated before anything binds or loads.
//!
//! Every field has a default that runs on a fresh checkout
//! (`unrealnet serve` with no file). Environment overrides:
//! `UNREALNET_HTTP_ADDR`, `UNREALNET_GRPC_ADDR`, `UNREALNET_MODEL`,
//! `UNREALNET_ZENOH_ENABLED` (true/false), `UNREALNET_ZENOH_MODE`,
//! `UNREALNET_ZENOH_LISTEN` and `UNREALNET_ZENOH_CONNECT` (comma-separated
//! endpoints), `UNREALNET_ZENOH_ROBOTS` (key expression of served robots),
//! `UNREALNET_ZENOH_CONFIG_FILE` (a Zenoh json5 config; empty: none),
//! `UNREALNET_STATE_DIR` (the checkpoint directory; empty: none),
//! `UNREALNET_AUTH_ENABLED`, `UNREALNET_AUTH_TOKENS_FILE`,
//! `UNREALNET_TLS_ENABLED`, `UNREALNET_TLS_CERT_FILE`,
//! `UNREALNET_TLS_KEY_FILE`, `UNREALNET_TLS_CLIENT_CA_FILE` (`[auth]`,
//! `[tls]`; an empty path: none).

/// The environment variables [`Config::apply_env`] reads.
pub const ENV_VARS: &[&str] = &[
    "UNREALNET_HTTP_ADDR",
    "UNREALNET_GRPC_ADDR",
    "UNREALNET_HEALTH_ADDR",
    "UNREALNET_MODEL",
    "UNREALNET_ZENOH_ENABLED",
    "UNREALNET_ZENOH_MODE",
    "UNREALNET_ZENOH_LISTEN",
    "UNREALNET_ZENOH_CONNECT",
    "UNREALNET_ZENOH_ROBOTS",
    "UNREALNET_STATE_DIR",
    "UNREALNET_AUTH_ENABLED",
    "UNREALNET_AUTH_TOKENS_FILE",
    "UNREALNET_TLS_ENABLED",
    "UNREALNET_TLS_CERT_FILE",
    "UNREALNET_TLS_KEY_FILE",
    "UNREALNET_TLS_CLIENT_CA_FILE",
    "UNREALNET_ZENOH_CONFIG_FILE",
];

mod limits;
mod ros2;
mod tls;
pub use limits::{LimitsConfig, MAX_PATH_POSES, MAX_SEQUENCE_GAP};
pub use ros2::{MountConfig, RobotConfig, RobotSetup, Ros2Config, SelfBox, check_frame_id};
pub use tls::TlsConfig;

use crate::core::fusion;
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Listening sockets and message limits.
    pub server: ServerConfig,
    /// The model.
    pub model: ModelConfig,
    /// Input limits.
    pub limits: LimitsConfig,
    /// Per-robot fused maps.
    pub fusion: FusionConfig,
    /// Zenoh ingestion and publication.
    pub zenoh: ZenohConfig,
    /// Where fused maps are checkpointed (off unless `state.dir` is set).
    pub state: StateConfig,
    /// Bearer tokens and roles on gRPC and HTTP ([`crate::auth`]).
    pub auth: crate::auth::AuthConfig,
    /// TLS (and mTLS) on gRPC and HTTP (`unrealnet_api::tls` reads the files).
    pub tls: TlsConfig,
    /// ROS 2 outputs of the fused maps over Zenoh.
    pub ros2: Ros2Config,
    /// Every robot's setup (sensor mount, base frame) unless its own
    /// `[robots.NAME]` section says otherwise.
    pub robot_defaults: RobotConfig,
    /// Per-robot setups by robot id.
    pub robots: std::collections::BTreeMap<String, RobotConfig>,
}

/// Default of `server.max_message_bytes`: the largest gRPC message the
/// clients send or accept (`unrealnet_proto::MAX_MESSAGE_BYTES`, the same
/// value; the front-end's tests hold them equal).
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Sockets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// HTTP/JSON and web view.
    pub http_addr: String,
    /// gRPC.
    pub grpc_addr: String,
    /// A listener of its own for `/healthz`, `/readyz` and `/metrics`
    /// (plain HTTP, no token, no TLS: for probes and scrapers on an internal
    /// network, firewalled apart from the API), with its own connection
    /// limits, so that a neighbour holding the API's per-IP slots cannot
    /// take the probes down. The API's listener keeps answering them too.
    /// `""`: none. Default: "".
    pub health_addr: String,
    /// Largest accepted request (gRPC message or HTTP body), bytes. The
    /// defaults of tonic (4 MiB) and axum (2 MB) are too small for a 130k-point
    /// cloud with extra fields.
    pub max_message_bytes: usize,
    /// Open connections per front-end (gRPC and HTTP each); a connection
    /// past it is closed at once and counted
    /// (`unrealnet_connections_refused_total`).
    pub max_connections: usize,
    /// Open connections per front-end from one peer IP address.
    pub max_connections_per_ip: usize,
    /// Seconds a client has to send a request's headers (HTTP/1) or its
    /// first bytes (any protocol) before the connection is closed.
    pub header_timeout_s: f64,
    /// Seconds a connection may stay without a byte in either direction
    /// before it is closed (HTTP/2 keep-alive pings keep live streams busy).
    pub idle_timeout_s: f64,
    /// Seconds between HTTP/2 keep-alive pings; a peer that does not answer
    /// one within the same time is dropped (abandoned streams end).
    pub keepalive_s: f64,
    /// Longest a request may run, seconds; a caller's shorter deadline
    /// (`grpc-timeout`, HTTP `x-request-timeout-ms`) wins. Work past it
    /// stops with DEADLINE_EXCEEDED / 504.
    pub request_timeout_s: f64,
    /// Concurrent HTTP/2 streams (gRPC calls) per connection.
    pub max_streams_per_connection: u32,
    /// Open cost-map subscriptions (gRPC streams) in all.
    pub max_subscriptions: usize,
    /// Request body bytes in flight, all gRPC calls and HTTP requests
    /// together, at least `max_message_bytes`: a request whose bytes would
    /// pass it is refused (RESOURCE_EXHAUSTED / 413) as they arrive, so
    /// concurrent large requests cannot sum in memory. Default: 268435456
    /// (256 MiB, four messages of the default size).
    pub max_request_bytes_in_flight: usize,
    /// Seconds SIGTERM waits for in-flight requests before the process
    /// exits anyway (streams are ended with a final status at once).
    pub shutdown_grace_s: f64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            http_addr: "127.0.0.1:8080".into(),
            grpc_addr: "127.0.0.1:50051".into(),
            health_addr: String::new(),
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            max_connections: 1024,
            max_connections_per_ip: 256,
            header_timeout_s: 10.0,
            idle_timeout_s: 120.0,
            keepalive_s: 20.0,
            request_timeout_s: 30.0,
            max_streams_per_connection: 64,
            max_subscriptions: 256,
            max_request_bytes_in_flight: 4 * DEFAULT_MAX_MESSAGE_BYTES,
            shutdown_grace_s: 5.0,
        }
    }
}

impl ServerConfig {
    /// Checks the connection and request limits.
    pub fn validate_limits(&self) -> Result<()> {
        let counts = [
            ("server.max_connections", self.max_connections),
            ("server.max_connections_per_ip", self.max_connections_per_ip),
            (
                "server.max_streams_per_connection",
                self.max_streams_per_connection as usize,
            ),
            ("server.max_subscriptions", self.max_subscriptions),
        ];
        for (field, v) in counts {
            if v == 0 {
                return Err(Error::invalid(field, "must be at least 1"));
            }
        }
        let seconds = [
            ("server.header_timeout_s", self.header_timeout_s),
            ("server.idle_timeout_s", self.idle_timeout_s),
            ("server.keepalive_s", self.keepalive_s),
            ("server.request_timeout_s", self.request_timeout_s),
            ("server.shutdown_grace_s", self.shutdown_grace_s),
        ];
        for (field, v) in seconds {
            if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
                return Err(Error::invalid(
                    field,
                    format!("must be a number of seconds in (0, 86400], got {v}"),
                ));
            }
        }
        if self.idle_timeout_s <= self.keepalive_s {
            return Err(Error::invalid(
                "server.idle_timeout_s",
                format!(
                    "must exceed server.keepalive_s ({} s), or live idle streams are cut, got {}",
                    self.keepalive_s, self.idle_timeout_s
                ),
            ));
        }
        // at most what a semaphore counts (2^61 - 1 permits)
        if self.max_request_bytes_in_flight < self.max_message_bytes
            || self.max_request_bytes_in_flight > 1 << 60
        {
            return Err(Error::invalid(
                "server.max_request_bytes_in_flight",
                format!(
                    "must be at least server.max_message_bytes ({}) and at most 2^60, got {}",
                    self.max_message_bytes, self.max_request_bytes_in_flight
                ),
            ));
        }
        Ok(())
    }
}

/// The model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// The ONNX file; a relative path is looked up from the current
    /// directory, then beside the executable and in the source tree.
    pub path: PathBuf,
    /// Cores per inference: ONNX Runtime intra-op threads of a session, and
    /// the threads of a scan's PointNet pool from 16,384 points on.
    pub intra_threads: usize,
    /// ONNX Runtime sessions running scans side by side, 1..=16 (each with
    /// `intra_threads` threads): with several robots, `sessions = 2,
    /// intra_threads = 1` keeps two cores busier than one session of two.
    pub sessions: usize,
    /// Whether idle ONNX Runtime threads spin between runs (lower latency
    /// for one robot, a busy core for everyone else).
    pub spinning: bool,
    /// The model file's SHA-256 (64 hex digits), pinned: a file with any
    /// other content is refused before it is parsed. `None`: not checked
    /// (the hash is still logged and reported by GetModelInfo).
    pub sha256: Option<String>,
    /// Apply the model's `trav_calibration` to every probability the
    /// service answers: `p` computed with the calibration's feature
    /// dependence (model 2.4.1: comonotone, `min_f Φ_f`) and mapped by its
    /// monotone map (2.4.1: fitted on the simulated calibration split, and
    /// only ever lowering `p`). On by default: with it every test set, the
    /// real room included, meets the risk targets (docs/results.md, "Risk").
    /// Off: the paper's product of the features' CDFs, unmapped. A model
    /// without one is refused at start when this is on.
    pub trav_calibration: bool,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            path: PathBuf::from("models/unrealnet-v1.onnx"),
            intra_threads: 2,
            sessions: 1,
            spinning: false,
            sha256: None,
            trav_calibration: true,
        }
    }
}

impl ModelConfig {
    /// How ONNX Runtime is to run the model.
    pub fn ort_settings(&self) -> crate::model::OrtSettings {
        crate::model::OrtSettings {
            intra_threads: self.intra_threads,
            spinning: self.spinning,
            sessions: self.sessions,
        }
    }
}

/// Per-robot fused maps (world-aligned, robot-centred, scrolling).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Cell edge, m (the model's 0.05 m).
    pub cell_size_m: f64,
    /// Cells per side (10 m at the default).
    pub cells_per_side: usize,
    /// A cloud without a pose uses the robot's pose message nearest in time
    /// if within this, ms; otherwise it is refused.
    pub max_pose_age_ms: f64,
    /// Assumed correlation of successive predictions' errors, in [0, 1]:
    /// the fused variance never goes below this times the latest
    /// prediction's (see `core::fusion`, "the variance floor"); 0 is the
    /// paper's filter.
    #[serde(default = "default_error_correlation")]
    pub error_correlation: f32,
    /// Per feature: how fast a cell's variance grows while it is not
    /// updated, unit²/s (the Kalman prediction step; `core::fusion`). A
    /// table by feature name; features left out keep their defaults.
    pub process_noise: BTreeMap<String, f32>,
    /// Innovation gate, in stddevs of the map's estimate: a measured value
    /// further than this from the fused one re-initialises the cell.
    pub innovation_gate: f32,
    /// How long a cell measured with points ignores the network's inferred
    /// values, s.
    pub observed_hold_s: f32,
    /// Visibility clearing: rays passing below a mapped elevation clear it.
    pub clearing: bool,
    /// Least height a ray must pass below the fused elevation to clear, m.
    pub clearing_margin_m: f32,
    /// Stddevs of the fused elevation a ray must pass below it to clear.
    pub clearing_sigmas: f32,
    /// World-frame tiles each robot holds in memory (32 x 32 cells each,
    /// about 81 KiB): what scrolled out of the window, kept for when the
    /// robot returns. Past it the least recently used go to `state.dir`
    /// (`tiles/<robot>/`), or are dropped and counted
    /// (`unrealnet_tiles_dropped_total`) without one. At least the tiles
    /// one window overlaps ((ceil(cells_per_side / 32) + 1)^2, 64 at the
    /// default), at most 65536. The service holds at most this times
    /// `limits.max_robots` tiles, and at most `tiles_in_memory_total`.
    pub tiles_in_memory: usize,
    /// World-frame tiles all robots together hold in memory. Each robot's
    /// share is `min(tiles_in_memory, tiles_in_memory_total / robots
    /// tracked)`, applied at each of its scans; a scan that takes the
    /// total past it makes the robots above their share spill down to it.
    /// At least the tiles one window overlaps times `limits.max_robots`
    /// (so every robot's share holds its window), at most 4194304.
    pub tiles_in_memory_total: usize,
    /// Tile files each robot keeps in `state.dir/tiles/<robot>/` (about
    /// 81 KiB each). Past it the file of the tile farthest from the robot
    /// is removed, counted (`unrealnet_tiles_forgotten_total`) and logged:
    /// that area is forgotten. Checkpoints also write the tiles a robot
    /// holds in memory, so a robot has at most this plus
    /// `tiles_in_memory` files, and the service `limits.max_robots` times
    /// that. 1 to 1048576.
    pub tile_files_per_robot: usize,
}

/// Largest accepted `fusion.tiles_in_memory_total`.
pub const MAX_TILES_IN_MEMORY_TOTAL: usize = 1 << 22;
/// Largest accepted `fusion.tile_files_per_robot`.
pub const MAX_TILE_FILES_PER_ROBOT: usize = 1 << 20;

/// Largest accepted `fusion.tiles_in_memory`.
pub const MAX_TILES_IN_MEMORY: usize = 65_536;

fn default_error_correlation() -> f32 {
    crate::core::fusion::DEFAULT_ERROR_CORRELATION
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            cell_size_m: 0.05,
            cells_per_side: 200,
            max_pose_age_ms: 200.0,
            error_correlation: default_error_correlation(),
            process_noise: BTreeMap::new(),
            innovation_gate: fusion::DEFAULT_INNOVATION_GATE,
            observed_hold_s: fusion::DEFAULT_OBSERVED_HOLD_S,
            clearing: true,
            clearing_margin_m: fusion::DEFAULT_CLEARING_MARGIN_M,
            clearing_sigmas: fusion::DEFAULT_CLEARING_SIGMAS,
            tiles_in_memory: 128,
            tiles_in_memory_total: 4096,
            tile_files_per_robot: 4096,
        }
    }
}

impl FusionConfig {
    /// The filter's settings (checked by [`FusionConfig::validate_params`]
    /// at load; unknown feature names there are refused).
    pub fn params(&self) -> fusion::FusionParams {
        let mut process_noise = fusion::DEFAULT_PROCESS_NOISE;
        for (name, &q) in &self.process_noise {
            if let Ok(f) = crate::core::feature_map::Feature::from_name(name) {
                process_noise[f.index()] = q;
            }
        }
        fusion::FusionParams {
            error_correlation: self.error_correlation,
            process_noise,
            innovation_gate: self.innovation_gate,
            observed_hold_s: self.observed_hold_s,
            clearing: self.clearing,
            clearing_margin_m: self.clearing_margin_m,
            clearing_sigmas: self.clearing_sigmas,
        }
    }

    /// The tiles one window overlaps: the least a robot may hold.
    pub fn window_tiles(&self) -> usize {
        crate::core::fusion::tiles::window_tiles(self.cells_per_side)
    }

    /// Checks the tile bounds against `max_robots` (`limits.max_robots`).
    pub fn validate_tile_bounds(&self, max_robots: usize) -> Result<()> {
        let least = self.window_tiles().saturating_mul(max_robots);
        if !(least..=MAX_TILES_IN_MEMORY_TOTAL).contains(&self.tiles_in_memory_total) {
            return Err(Error::invalid(
                "fusion.tiles_in_memory_total",
                format!(
                    "must be {least} (the {} tiles one window overlaps times limits.max_robots = \
                     {max_robots}) to {MAX_TILES_IN_MEMORY_TOTAL}, got {}",
                    self.window_tiles(),
                    self.tiles_in_memory_total
                ),
            ));
        }
        if !(1..=MAX_TILE_FILES_PER_ROBOT).contains(&self.tile_files_per_robot) {
            return Err(Error::invalid(
                "fusion.tile_files_per_robot",
                format!(
                    "must be 1 to {MAX_TILE_FILES_PER_ROBOT}, got {}",
                    self.tile_files_per_robot
                ),
            ));
        }
        Ok(())
    }

    /// Checks the filter's settings: known feature names in
    /// `process_noise`, every value in range.
    pub fn validate_params(&self) -> Result<()> {
        let least = self.window_tiles();
        if !(least..=MAX_TILES_IN_MEMORY).contains(&self.tiles_in_memory) {
            return Err(Error::invalid(
                "fusion.tiles_in_memory",
                format!(
                    "must be {least} (the tiles one window of {} cells overlaps) to {MAX_TILES_IN_MEMORY}, got {}",
                    self.cells_per_side, self.tiles_in_memory
                ),
            ));
        }
        for name in self.process_noise.keys() {
            crate::core::feature_map::Feature::from_name(name).map_err(|e| {
                Error::invalid(format!("fusion.process_noise.{name}"), e.to_string())
            })?;
        }
        self.params()
            .validate()
            .map_err(|e| Error::invalid("fusion", e.to_string()))
    }

    /// The fused map's grid (centred at the origin until the robot moves).
    pub fn grid(&self) -> Result<GridSpec> {
        GridSpec::from_parts(self.cell_size_m, self.cells_per_side, [0.0, 0.0])
    }
}

/// Checkpoints of the fused maps (`crate::checkpoint`): written
/// to `dir` on an interval and at shutdown, reloaded at start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StateConfig {
    /// The state directory (created if missing); `None`: no checkpoints
    /// (the default; the deploy profiles set it).
    pub dir: Option<PathBuf>,
    /// Seconds between checkpoints of the maps that changed, in [1, 86400].
    pub checkpoint_interval_s: f64,
}

impl Default for StateConfig {
    fn default() -> Self {
        Self {
            dir: None,
            checkpoint_interval_s: 30.0,
        }
    }
}

impl StateConfig {
    /// Checks the state section (part of [`Config::validate`]).
    pub fn validate(&self) -> Result<()> {
        if self.dir.as_ref().is_some_and(|d| d.as_os_str().is_empty()) {
            return Err(Error::invalid(
                "state.dir",
                "must be a directory path; leave it out to turn checkpoints off",
            ));
        }
        let s = self.checkpoint_interval_s;
        if !(s.is_finite() && (1.0..=86_400.0).contains(&s)) {
            return Err(Error::invalid(
                "state.checkpoint_interval_s",
                format!("must be a number of seconds in [1, 86400], got {s}"),
            ));
        }
        Ok(())
    }
}

/// Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// Open a Zenoh session at all.
    pub enabled: bool,
    /// `peer` or `client` (client needs `connect`, e.g. a zenohd router).
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Multicast scouting (off by default: explicit endpoints only).
    pub multicast_scouting: bool,
    /// First key segment of the service's own keys.
    pub key_prefix: String,
    /// Key expression (one segment) of the robots this replica serves, e.g.
    /// `*` or `fleet-a-*`; replicas split a fleet by disjoint expressions.
    pub robots: String,
    /// Ingest ROS 2 PointCloud2 / Odometry (rmw_zenoh and zenoh-bridge-ros2dds keys).
    pub ros: bool,
    /// Robot id for ROS topics without a namespace.
    pub ros_default_robot: String,
    /// Profile of the cost maps published after each update.
    pub publish_profile: String,
    /// Risk tolerance of the published cost maps.
    pub publish_risk_tolerance: f64,
    /// A Zenoh json5 (or yaml) config file loaded as the base of the
    /// session's config, for Zenoh's own security: `transport.link.tls`
    /// (TLS, mTLS), `transport.auth.usrpwd` (user/password), and
    /// `access_control`. `mode`, `listen`, `connect` and
    /// `multicast_scouting` above always replace the file's values (an empty
    /// `listen` listens nowhere); every other key comes from the file. Paths
    /// in it (and this one) are relative to the working directory. See
    /// docs/service.md, "Zenoh security", and deploy/zenoh/.
    pub config_file: Option<PathBuf>,
    /// With `[auth]` on: serve a Zenoh listener that does not authenticate
    /// its peers (no `transport.auth.usrpwd.dictionary_file`, no mutual TLS
    /// on every endpoint in `config_file`), so that anyone who reaches the
    /// port can publish for any robot. Refused at start unless set (then
    /// logged as a warning); meaningless with auth off. Default: false.
    pub allow_anonymous: bool,
}

impl Default for ZenohConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            key_prefix: "unrealnet".into(),
            robots: "*".into(),
            ros: true,
            ros_default_robot: "robot".into(),
            publish_profile: "spot".into(),
            publish_risk_tolerance: 0.1,
            config_file: None,
            allow_anonymous: false,
        }
    }
}

impl ZenohConfig {
    /// `robots` as a Zenoh key-expression segment: a `*` inside a segment
    /// (`fleet-a-*`) is Zenoh's `$*`.
    pub fn robots_key_expr(&self) -> String {
        if self.robots == "*" {
            "*".into()
        } else {
            self.robots.replace("$*", "*").replace('*', "$*")
        }
    }
}

fn parse_addr(field: &str, s: &str) -> Result<SocketAddr> {
    s.parse().map_err(|_| {
        Error::invalid(
            field,
            format!("`{s}` is not a socket address like 127.0.0.1:8080"),
        )
    })
}

fn check_endpoint(field: &str, e: &str) -> Result<()> {
    let ok = e
        .split_once('/')
        .is_some_and(|(proto, addr)| !proto.is_empty() && !addr.is_empty());
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("`{e}` is not a Zenoh endpoint like tcp/127.0.0.1:7447"),
        ))
    }
}

/// A [`Config`] that passed [`Config::validate`]: built only by
/// [`Config::into_valid`], read-only afterwards (it derefs to `Config`). The
/// edge (CLI, tests) validates once; the server and the service take this
/// type and never check again.
#[derive(Debug, Clone)]
pub struct ValidConfig(Config);

impl std::ops::Deref for ValidConfig {
    type Target = Config;
    fn deref(&self) -> &Config {
        &self.0
    }
}

impl Config {
    /// The config of `path` (the defaults without one), with the
    /// `UNREALNET_*` environment applied; not yet validated.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        let mut c = match path {
            Some(p) => Config::from_file(p)?,
            None => Config::default(),
        };
        c.apply_env()?;
        Ok(c)
    }

    /// Reads a TOML file (every field optional).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        toml::from_str(&text).map_err(|e| {
            let place = e
                .span()
                .map_or("the file".to_string(), |s| format!("byte {}", s.start));
            Error::format(
                path,
                place,
                format!("a valid unrealnet config ({})", e.message()),
            )
        })
    }

    /// Applies the `UNREALNET_*` environment overrides.
    pub fn apply_env(&mut self) -> Result<()> {
        self.apply_vars(|k| std::env::var(k).ok())
    }

    /// Applies overrides from `get` (the environment, or a test's map).
    pub fn apply_vars(&mut self, get: impl Fn(&str) -> Option<String>) -> Result<()> {
        let list = |v: String| {
            v.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect()
        };
        if let Some(v) = get("UNREALNET_HTTP_ADDR") {
            self.server.http_addr = v;
        }
        if let Some(v) = get("UNREALNET_GRPC_ADDR") {
            self.server.grpc_addr = v;
        }
        if let Some(v) = get("UNREALNET_HEALTH_ADDR") {
            self.server.health_addr = v;
        }
        if let Some(v) = get("UNREALNET_MODEL") {
            self.model.path = v.into();
        }
        if let Some(v) = get("UNREALNET_ZENOH_ENABLED") {
            self.zenoh.enabled = v.parse().map_err(|_| {
                Error::invalid(
                    "UNREALNET_ZENOH_ENABLED",
                    format!("`{v}` is not true or false"),
                )
            })?;
        }
        if let Some(v) = get("UNREALNET_ZENOH_MODE") {
            self.zenoh.mode = v;
        }
        if let Some(v) = get("UNREALNET_ZENOH_LISTEN") {
            self.zenoh.listen = list(v);
        }
        if let Some(v) = get("UNREALNET_ZENOH_CONNECT") {
            self.zenoh.connect = list(v);
        }
        if let Some(v) = get("UNREALNET_ZENOH_ROBOTS") {
            self.zenoh.robots = v;
        }
        if let Some(v) = get("UNREALNET_STATE_DIR") {
            // empty: checkpoints off
            self.state.dir = (!v.is_empty()).then(|| v.into());
        }
        if let Some(v) = get("UNREALNET_AUTH_ENABLED") {
            self.auth.enabled = v.parse().map_err(|_| {
                Error::invalid(
                    "UNREALNET_AUTH_ENABLED",
                    format!("`{v}` is not true or false"),
                )
            })?;
        }
        if let Some(v) = get(crate::auth::ENV_TOKENS_FILE) {
            self.auth.tokens_file = (!v.trim().is_empty()).then(|| PathBuf::from(v.trim()));
        }
        self.tls.apply_vars(&get)?;
        if let Some(v) = get("UNREALNET_ZENOH_CONFIG_FILE") {
            self.zenoh.config_file = (!v.trim().is_empty()).then(|| PathBuf::from(v.trim()));
        }
        Ok(())
    }

    /// Checks every field; run before anything binds.
    pub fn validate(&self) -> Result<()> {
        self.auth.validate()?;
        parse_addr("server.http_addr", &self.server.http_addr)?;
        if !self.server.health_addr.is_empty() {
            parse_addr("server.health_addr", &self.server.health_addr)?;
        }
        parse_addr("server.grpc_addr", &self.server.grpc_addr)?;
        if self.server.max_message_bytes < 1024 {
            return Err(Error::invalid(
                "server.max_message_bytes",
                "must be at least 1024",
            ));
        }
        self.server.validate_limits()?;
        self.model.ort_settings().validate()?;
        if let Some(pin) = &self.model.sha256
            && !(pin.len() == 64 && pin.bytes().all(|b| b.is_ascii_hexdigit()))
        {
            return Err(Error::invalid(
                "model.sha256",
                format!("needs 64 hex digits (the file's SHA-256), got `{pin}`"),
            ));
        }
        self.limits.validate()?;
        self.state.validate()?;
        self.fusion
            .grid()
            .map_err(|e| Error::invalid("fusion", e.to_string()))?;
        if !(self.fusion.max_pose_age_ms.is_finite() && self.fusion.max_pose_age_ms >= 0.0) {
            return Err(Error::invalid(
                "fusion.max_pose_age_ms",
                "must be a non-negative number",
            ));
        }
        self.fusion.validate_params()?;
        self.fusion.validate_tile_bounds(self.limits.max_robots)?;
        if !(0.0..=1.0).contains(&self.fusion.error_correlation) {
            return Err(Error::invalid(
                "fusion.error_correlation",
                format!("must lie in [0, 1], got {}", self.fusion.error_correlation),
            ));
        }
        let z = &self.zenoh;
        if !matches!(z.mode.as_str(), "peer" | "client") {
            return Err(Error::invalid(
                "zenoh.mode",
                format!("`{}` must be peer or client", z.mode),
            ));
        }
        if z.mode == "client" && z.connect.is_empty() {
            return Err(Error::invalid(
                "zenoh.connect",
                "client mode needs at least one endpoint (a router)",
            ));
        }
        for e in &z.listen {
            check_endpoint("zenoh.listen", e)?;
        }
        for e in &z.connect {
            check_endpoint("zenoh.connect", e)?;
        }
        let seg_ok = |s: &str| !s.is_empty() && !s.contains(['/', '?', '#', '$']) || s == "*";
        if !seg_ok(&z.key_prefix) || z.key_prefix.contains('*') {
            return Err(Error::invalid(
                "zenoh.key_prefix",
                format!(
                    "`{}` must be one key segment without wildcards",
                    z.key_prefix
                ),
            ));
        }
        if !seg_ok(&z.robots) {
            return Err(Error::invalid(
                "zenoh.robots",
                format!(
                    "`{}` must be one key-expression segment such as * or fleet-a-*",
                    z.robots
                ),
            ));
        }
        crate::core::profile::RobotProfile::preset(&z.publish_profile)
            .map_err(|e| Error::invalid("zenoh.publish_profile", e.to_string()))?;
        crate::core::traversability::validate_risk(z.publish_risk_tolerance)
            .map_err(|e| Error::invalid("zenoh.publish_risk_tolerance", e.to_string()))?;
        crate::core::robot_id::check_robot_id(&z.ros_default_robot)
            .map_err(|e| Error::invalid("zenoh.ros_default_robot", e.to_string()))?;
        self.ros2.validate()?;
        ros2::validate_robots(&self.robot_defaults, &self.robots)?;
        if self.ros2.unknown.needs_view() && self.robot_defaults.sensor_view.is_none() {
            // the ROS 2 maps are published for every robot, configured or not
            return Err(Error::invalid(
                "ros2.unknown",
                "`in_view` needs every robot's lidar: set [robot_defaults] sensor_view \
                 (a robot's own section may override it)",
            ));
        }
        if let (true, Some(path)) = (z.enabled, &z.config_file)
            && !path.is_file()
        {
            // whether it parses in Zenoh's own parser is the front-end's check
            return Err(Error::invalid(
                "zenoh.config_file",
                format!("`{}` is not a readable file", path.display()),
            ));
        }
        Ok(())
    }

    /// `robot`'s setup: its `[robots.NAME]` section over `[robot_defaults]`.
    pub fn robot_setup(&self, robot: &str) -> RobotSetup {
        ros2::robot_setup(&self.robot_defaults, &self.robots, robot)
    }

    /// Validates the config into a [`ValidConfig`], the only form the
    /// server and the service take.
    pub fn into_valid(self) -> Result<ValidConfig> {
        self.validate()?;
        Ok(ValidConfig(self))
    }

    /// Refuses the model file `bytes` (read from `path`) when `model.sha256`
    /// pins another content.
    pub fn check_model_pin(&self, path: &Path, bytes: &[u8]) -> Result<()> {
        let Some(pin) = &self.model.sha256 else {
            return Ok(());
        };
        let actual = crate::util::sha256_hex(bytes);
        if !actual.eq_ignore_ascii_case(pin) {
            return Err(Error::invalid(
                "model.sha256",
                format!(
                    "the model file {} has SHA-256 {actual}, the config pins {pin}: refusing a model that is not the one pinned",
                    path.display()
                ),
            ));
        }
        Ok(())
    }

    /// The model file: `model.path` as given if it exists, else looked up
    /// beside the executable and in the source tree.
    pub fn resolve_model_path(&self) -> Result<PathBuf> {
        resolve_data_path(&self.model.path).ok_or_else(|| Error::Unavailable {
            what: format!(
                "model file `{}` not found (looked in the current directory, beside the executable and in the source tree); \
                 set model.path in the config or UNREALNET_MODEL",
                self.model.path.display()
            ),
        })
    }
}

/// Finds a shipped file (model, web assets) by a relative path.
pub fn resolve_data_path(p: &Path) -> Option<PathBuf> {
    if p.is_absolute() || p.exists() {
        return p.exists().then(|| p.to_path_buf());
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).take(4).map(Path::to_path_buf));
    }
    roots.push(crate::util::source_tree().to_path_buf());
    roots.push(PathBuf::from("/usr/share/unrealnet"));
    roots.into_iter().map(|r| r.join(p)).find(|c| c.exists())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tile_bounds_must_hold_every_robots_window() {
        let refused = |f: &dyn Fn(&mut Config)| {
            let mut c = Config::default();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        // 64 robots x the 64 tiles one window overlaps
        let e = refused(&|c| c.fusion.tiles_in_memory_total = 4095);
        assert!(
            e.contains("fusion.tiles_in_memory_total") && e.contains("4096"),
            "{e}"
        );
        let e = refused(&|c| c.limits.max_robots = 65);
        assert!(e.contains("fusion.tiles_in_memory_total"), "{e}");
        let e = refused(&|c| c.fusion.tile_files_per_robot = 0);
        assert!(e.contains("fusion.tile_files_per_robot"), "{e}");
        let mut c = Config::default();
        c.limits.max_robots = 2;
        c.fusion.tiles_in_memory_total = 128;
        c.validate().unwrap();
    }

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        Config::default().validate().unwrap();
        let mut c = Config::default();
        c.server.grpc_addr = "nope".into();
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("server.grpc_addr")
        );
        let mut c = Config::default();
        c.zenoh.mode = "client".into();
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("zenoh.connect")
        );
        let mut c = Config::default();
        let z = ZenohConfig {
            robots: "fleet-a-*".into(),
            ..Default::default()
        };
        assert_eq!(z.robots_key_expr(), "fleet-a-$*");
        let mut c2 = Config::default();
        c2.zenoh.robots = "fleet-a-*".into();
        c2.validate().unwrap();
        c.apply_vars(|k| {
            (k == "UNREALNET_ZENOH_LISTEN").then(|| "tcp/127.0.0.1:7447, tcp/[::1]:7447".into())
        })
        .unwrap();
        assert_eq!(c.zenoh.listen.len(), 2);
        let e = toml::from_str::<Config>("[server]\nhttp_adr = \"x\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("http_adr"), "{e}");
    }

    #[test]
    fn ros2_in_view_needs_a_default_sensor_view() {
        let mut c = Config::default();
        c.ros2.unknown = crate::query::UnknownPolicy::InView;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("ros2.unknown") && e.contains("sensor_view"),
            "{e}"
        );
        c.robot_defaults.sensor_view = Some(crate::core::sensor_view::SensorView {
            lowest_beam_deg: -22.5,
            height_above_ground_m: 0.6,
        });
        c.validate().unwrap();
    }

    #[test]
    fn every_listed_variable_is_read() {
        for var in ENV_VARS {
            let mut c = Config::default();
            let value = match *var {
                "UNREALNET_ZENOH_ENABLED" => "false",
                "UNREALNET_AUTH_ENABLED" | "UNREALNET_TLS_ENABLED" => "true",
                "UNREALNET_ZENOH_MODE" => "client",
                "UNREALNET_ZENOH_ROBOTS" => "fleet-*",
                "UNREALNET_MODEL" => "other.onnx",
                _ => "tcp/127.0.0.9:1",
            };
            c.apply_vars(|k| (k == *var).then(|| value.to_string()))
                .unwrap();
            assert_ne!(c, Config::default(), "{var} changed nothing");
        }
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let text = toml::to_string_pretty(&Config::default()).unwrap();
        let back: Config = toml::from_str(&text).unwrap();
        assert_eq!(back, Config::default());
    }
}

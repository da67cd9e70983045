//! The arguments of `unrealnet loadtest`, bounded and checked before
//! anything starts.

use crate::error::{Error, Result};
use clap::Args;
use unrealnet_core::io::CloudFormat;

/// Most simulated robots.
pub const MAX_ROBOTS: usize = 256;
/// Highest scan rate and planner rate per robot, Hz.
pub const MAX_HZ: f64 = 100.0;
/// Longest run, s.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Most slow or idle connections held.
pub const MAX_CONNECTIONS: usize = 1000;
/// Highest rate of new robot ids, per s.
pub const MAX_FLOOD_PER_S: f64 = 200.0;
/// Highest garbage rate, Hz.
pub const MAX_GARBAGE_HZ: f64 = 100.0;
/// Shortest and longest sample interval, s.
pub const SAMPLE_S: (f64, f64) = (1.0, 600.0);
/// Arguments of `unrealnet loadtest`.
#[derive(Debug, Args)]
pub struct LoadtestArgs {
    /// Simulated robots, 1 to 256; ids `load-0` .. `load-{N-1}`.
    #[arg(long, default_value_t = 4)]
    pub robots: usize,
    /// Scans (each with a pose) per second per robot, Hz; above 0, at most 100.
    #[arg(long, default_value_t = 10.0)]
    pub hz: f64,
    /// How long the robots publish, s; above 0, at most 3600.
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// The cloud every robot publishes, in a level sensor frame (e.g. a
    /// KITTI .bin); `PATH@F` scales it by F, `sim[:SEED]` is a simulated
    /// legged-robot scan (as `unrealnet bench --cloud`).
    #[arg(long)]
    pub cloud: String,
    /// Format of the cloud, when the extension does not tell.
    #[arg(long)]
    pub format: Option<CloudFormat>,
    /// Cost maps the planner asks per second per robot (round-robin), Hz;
    /// above 0, at most 100.
    #[arg(long, default_value_t = 10.0)]
    pub planner_hz: f64,
    /// Zenoh endpoint of a running service (e.g. tcp/10.0.0.5:7447); with
    /// --grpc. Default: start the service in-process.
    #[arg(long, requires = "grpc")]
    pub connect: Option<String>,
    /// gRPC address of that service (host:port or http://host:port); with --connect.
    #[arg(long, requires = "connect")]
    pub grpc: Option<String>,
    /// Publish with Zenoh congestion control Block instead of Drop (the
    /// default, as the demo and the Python publisher): no scan is lost in
    /// transport, a congested link slows the robots instead.
    #[arg(long)]
    pub block: bool,
    /// Print one JSON object instead of the table (and no progress bar).
    #[arg(long)]
    pub json: bool,
    /// Config file of the in-process service (as `unrealnet serve --config`).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// In-process service: ONNX Runtime sessions (config `model.sessions`).
    #[arg(long)]
    pub sessions: Option<usize>,
    /// In-process service: threads per session (config `model.intra_threads`).
    #[arg(long)]
    pub intra_threads: Option<usize>,
    /// Mix in hostile traffic (garbage, a flood of robot ids, slow and idle
    /// connections) and keep a cost-map stream open on `load-0`; see
    /// `cli::hostile_load`.
    #[arg(long)]
    pub hostile: bool,
    /// Keep a `SubscribeCostMaps` stream open on `load-0` (on with --hostile).
    #[arg(long)]
    pub stream: bool,
    /// With --hostile: slow and idle TCP connections held open, 0 to 1000.
    #[arg(long, default_value_t = 50, requires = "hostile")]
    pub slow_connections: usize,
    /// With --hostile: new robot ids per second (one tiny scan each), 0 to 200.
    #[arg(long, default_value_t = 20.0, requires = "hostile")]
    pub flood_per_s: f64,
    /// With --hostile: garbage payloads per second on junk robots' keys, 0 to 100.
    #[arg(long, default_value_t = 5.0, requires = "hostile")]
    pub garbage_hz: f64,
    /// Seconds between two samples (RSS, threads, fds, counters, latency), 1 to 600.
    #[arg(long, default_value_t = 10.0)]
    pub sample_s: f64,
    /// HTTP address (host:port) of the service at --connect: slow
    /// connections and /metrics of --hostile.
    #[arg(long, requires = "connect")]
    pub http: Option<String>,
    /// Process id of the service at --connect, for its RSS, threads and fds.
    #[arg(long, requires = "connect")]
    pub server_pid: Option<u32>,
}

impl LoadtestArgs {
    /// Refuses values outside the documented bounds, naming the flag.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_ROBOTS).contains(&self.robots) {
            return Err(Error::invalid(
                "--robots",
                format!("must be 1 to {MAX_ROBOTS}, got {}", self.robots),
            ));
        }
        for (flag, v, max) in [
            ("--hz", self.hz, MAX_HZ),
            ("--planner-hz", self.planner_hz, MAX_HZ),
            ("--duration", self.duration, MAX_DURATION_S),
        ] {
            if !(v > 0.0 && v <= max) {
                return Err(Error::invalid(
                    flag,
                    format!("must be above 0 and at most {max}, got {v}"),
                ));
            }
        }
        self.validate_hostile()
    }

    /// Refuses out-of-range hostile and sampling flags, naming the flag.
    fn validate_hostile(&self) -> Result<()> {
        let (lo, hi) = SAMPLE_S;
        if !(self.sample_s >= lo && self.sample_s <= hi) {
            return Err(Error::invalid(
                "--sample-s",
                format!("must be {lo} to {hi}, got {}", self.sample_s),
            ));
        }
        if self.slow_connections > MAX_CONNECTIONS {
            return Err(Error::invalid(
                "--slow-connections",
                format!(
                    "must be 0 to {MAX_CONNECTIONS}, got {}",
                    self.slow_connections
                ),
            ));
        }
        for (flag, v, max) in [
            ("--flood-per-s", self.flood_per_s, MAX_FLOOD_PER_S),
            ("--garbage-hz", self.garbage_hz, MAX_GARBAGE_HZ),
        ] {
            if !(v >= 0.0 && v <= max) {
                return Err(Error::invalid(flag, format!("must be 0 to {max}, got {v}")));
            }
        }
        if self.hostile && self.connect.is_some() && self.http.is_none() {
            return Err(Error::invalid(
                "--http",
                "--hostile against a remote service (--connect) needs its HTTP address \
                 (--http host:port) for the slow connections and /metrics",
            ));
        }
        if let Some(pid) = self.server_pid
            && !std::path::Path::new(&format!("/proc/{pid}/status")).exists()
        {
            return Err(Error::invalid(
                "--server-pid",
                format!("no process {pid} (no /proc/{pid}/status)"),
            ));
        }
        Ok(())
    }
}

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
/// Longest bearer token, bytes.
pub const MAX_TOKEN_BYTES: usize = 4096;
/// Largest `--token-file`, bytes (one token and a newline; checked before
/// it is read).
pub const MAX_TOKEN_FILE_BYTES: u64 = 8192;
/// Largest `--tls-ca` and `--zenoh-config` file, bytes (checked before
/// either is read).
pub const MAX_FILE_BYTES: u64 = 1 << 20;
/// Longest `--tls-domain` (a DNS name).
pub const MAX_DOMAIN_LEN: usize = 253;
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
    /// Start robot i's clock i / (robots x hz) s after the first, so the
    /// fleet's scans arrive evenly over each period, as independent robots'
    /// would. Default: all robots publish at the same instants, a burst of
    /// one scan per robot every period (the worst case for the queues).
    #[arg(long)]
    pub spread_phases: bool,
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
    /// Bearer token sent as `authorization: Bearer TOKEN` on every gRPC
    /// call (cost maps, ListRobots, the cost-map stream) and the /metrics
    /// fetch, for a service with `[auth]` on: a planner or admin token
    /// (ListRobots and every robot's cost maps). Visible in `ps`: prefer
    /// --token-file.
    #[arg(long, conflicts_with = "token_file")]
    pub token: Option<String>,
    /// A file holding the bearer token (one line; at most 8 KiB).
    #[arg(long)]
    pub token_file: Option<std::path::PathBuf>,
    /// CA certificate (PEM) of a service with `[tls]` on: gRPC (and the
    /// /metrics fetch, and the hostile slow connections) over TLS, the
    /// server's certificate verified against it.
    #[arg(long)]
    pub tls_ca: Option<std::path::PathBuf>,
    /// The name the server's certificate is checked for (default: the host
    /// of --grpc / --http).
    #[arg(long, requires = "tls_ca")]
    pub tls_domain: Option<String>,
    /// A Zenoh json5 file used as the base config of the robots' Zenoh
    /// sessions (e.g. `transport.auth.usrpwd.user` / `password` for a
    /// listener that asks for a login, or `transport.link.tls`); mode,
    /// connect and listen are still the loadtest's own.
    #[arg(long)]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// With --hostile: the garbage and the flood log in with --zenoh-config
    /// too (an insider with the fleet's Zenoh login) instead of an anonymous
    /// session.
    #[arg(long, requires_all = ["hostile", "zenoh_config"])]
    pub hostile_login: bool,
    /// Every robot publishes ROS 2 (sensor_msgs/PointCloud2 in `base_link`
    /// and nav_msgs/Odometry `odom` -> `base_link`, CDR on rmw_zenoh keys
    /// `0/load-K/points/...` and `0/load-K/odom/...`) instead of
    /// RobotCloud / RobotPose.
    #[arg(long, conflicts_with = "ros2_robots")]
    pub ros2: bool,
    /// The first N robots publish ROS 2 (as --ros2), the others RobotCloud;
    /// 0 to --robots.
    #[arg(long)]
    pub ros2_robots: Option<usize>,
    /// Every robot walks out and back along a straight leg at this speed,
    /// m/s (above 0, at most 5) instead of a 5 m circle at 0.5 m/s: its
    /// window leaves what it mapped, which goes to world tiles, and comes
    /// back over it.
    #[arg(long)]
    pub walk_m_s: Option<f64>,
    /// With --walk-m-s: length of the leg, m (1 to 10000).
    #[arg(long, default_value_t = 250.0, requires = "walk_m_s")]
    pub walk_leg_m: f64,
    /// Each robot's session also subscribes to its own Zenoh cost map
    /// (`unrealnet/robots/{robot}/costmap`), as a robot's local planner
    /// would; without it no one listens there (the service publishes the
    /// maps all the same). The report counts the maps received.
    #[arg(long)]
    pub zenoh_listeners: bool,
}

/// Fastest --walk-m-s, m/s.
pub const MAX_WALK_M_S: f64 = 5.0;
/// Longest --walk-leg-m, m.
pub const MAX_WALK_LEG_M: f64 = 10_000.0;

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
        if let Some(v) = self.walk_m_s
            && !(v > 0.0 && v <= MAX_WALK_M_S)
        {
            return Err(Error::invalid(
                "--walk-m-s",
                format!("must be above 0 and at most {MAX_WALK_M_S}, got {v}"),
            ));
        }
        if !(1.0..=MAX_WALK_LEG_M).contains(&self.walk_leg_m) {
            return Err(Error::invalid(
                "--walk-leg-m",
                format!("must be 1 to {MAX_WALK_LEG_M}, got {}", self.walk_leg_m),
            ));
        }
        self.validate_hostile()?;
        self.validate_security()
    }

    /// The robots' path.
    pub fn path(&self) -> crate::payload::Path {
        match self.walk_m_s {
            Some(speed_m_s) => crate::payload::Path::Walk {
                speed_m_s,
                leg_m: self.walk_leg_m,
            },
            None => crate::payload::Path::Circle,
        }
    }

    /// How many of the robots (the first ones) publish ROS 2.
    pub fn ros2_count(&self) -> usize {
        if self.ros2 {
            self.robots
        } else {
            self.ros2_robots.unwrap_or(0).min(self.robots)
        }
    }

    /// The bearer token of --token or --token-file, checked (`None`: none).
    pub fn bearer_token(&self) -> Result<Option<String>> {
        let (flag, token) = match (&self.token, &self.token_file) {
            (Some(t), _) => ("--token", t.clone()),
            (None, Some(path)) => {
                let text = read_bounded("--token-file", path, MAX_TOKEN_FILE_BYTES)?;
                let text = String::from_utf8(text).map_err(|_| {
                    Error::invalid(
                        "--token-file",
                        format!("`{}` is not UTF-8 text", path.display()),
                    )
                })?;
                let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
                let token = lines.next().unwrap_or_default().to_string();
                if lines.next().is_some() {
                    return Err(Error::invalid(
                        "--token-file",
                        format!("`{}` holds more than one line", path.display()),
                    ));
                }
                ("--token-file", token)
            }
            (None, None) => return Ok(None),
        };
        if token.is_empty() || token.len() > MAX_TOKEN_BYTES {
            return Err(Error::invalid(
                flag,
                format!(
                    "the token must be 1 to {MAX_TOKEN_BYTES} bytes, got {}",
                    token.len()
                ),
            ));
        }
        if !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(Error::invalid(
                flag,
                "the token must be printable ASCII without spaces",
            ));
        }
        Ok(Some(token))
    }

    /// The PEM of --tls-ca (`None`: plain gRPC and HTTP).
    pub fn tls_ca_pem(&self) -> Result<Option<Vec<u8>>> {
        let Some(path) = &self.tls_ca else {
            return Ok(None);
        };
        let pem = read_bounded("--tls-ca", path, MAX_FILE_BYTES)?;
        if !String::from_utf8_lossy(&pem).contains("-----BEGIN CERTIFICATE-----") {
            return Err(Error::invalid(
                "--tls-ca",
                format!("`{}` holds no PEM certificate", path.display()),
            ));
        }
        Ok(Some(pem))
    }

    /// Refuses unreadable or oversized token, CA and Zenoh files, a bad
    /// domain, a plaintext --grpc URL with --tls-ca and a --ros2-robots
    /// over --robots, naming the flag.
    fn validate_security(&self) -> Result<()> {
        self.bearer_token()?;
        self.tls_ca_pem()?;
        if let Some(d) = &self.tls_domain {
            let ok = !d.is_empty()
                && d.len() <= MAX_DOMAIN_LEN
                && d.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"-.:_".contains(&b));
            if !ok {
                return Err(Error::invalid(
                    "--tls-domain",
                    format!(
                        "must be a host name or IP address of 1 to {MAX_DOMAIN_LEN} characters, got `{d}`"
                    ),
                ));
            }
        }
        if let (Some(_), Some(g)) = (&self.tls_ca, &self.grpc)
            && g.starts_with("http://")
        {
            return Err(Error::invalid(
                "--grpc",
                format!(
                    "`{g}` is plaintext but --tls-ca asks for TLS: give host:port or https://host:port"
                ),
            ));
        }
        if let Some(path) = &self.zenoh_config {
            read_bounded("--zenoh-config", path, MAX_FILE_BYTES)?;
            zenoh::Config::from_file(path).map_err(|e| {
                Error::invalid(
                    "--zenoh-config",
                    format!("`{}` is not a valid Zenoh config: {e}", path.display()),
                )
            })?;
        }
        if let Some(n) = self.ros2_robots
            && n > self.robots
        {
            return Err(Error::invalid(
                "--ros2-robots",
                format!("must be 0 to --robots ({}), got {n}", self.robots),
            ));
        }
        Ok(())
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

/// The bytes of `path` when it is a file of at most `max` bytes (its size
/// checked before it is read); errors name `flag`.
fn read_bounded(flag: &str, path: &std::path::Path, max: u64) -> Result<Vec<u8>> {
    let shown = path.display();
    let meta = std::fs::metadata(path)
        .map_err(|e| Error::invalid(flag, format!("cannot read `{shown}`: {e}")))?;
    if !meta.is_file() {
        return Err(Error::invalid(flag, format!("`{shown}` is not a file")));
    }
    if meta.len() > max {
        return Err(Error::invalid(
            flag,
            format!("`{shown}` is {} bytes, over the {max} allowed", meta.len()),
        ));
    }
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(
        &mut std::io::Read::take(
            std::fs::File::open(path)
                .map_err(|e| Error::invalid(flag, format!("cannot read `{shown}`: {e}")))?,
            max + 1,
        ),
        &mut bytes,
    )
    .map_err(|e| Error::invalid(flag, format!("cannot read `{shown}`: {e}")))?;
    if bytes.len() as u64 > max {
        return Err(Error::invalid(
            flag,
            format!("`{shown}` grew over the {max} bytes allowed"),
        ));
    }
    Ok(bytes)
}

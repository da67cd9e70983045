//! What a load run reports: the samples of the fleet and the server, what
//! each hostile attack did, the server's `/metrics` at the end, and how they
//! are printed.

use crate::client::{Security, host_of};
use crate::error::{Error, Result};
use serde::Serialize;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpStream;

/// What was asked.
#[derive(Debug, Clone, Serialize)]
pub struct HostileConfig {
    /// Garbage payloads per s.
    pub garbage_hz: f64,
    /// New robot ids per s.
    pub flood_per_s: f64,
    /// Slow and idle connections held.
    pub slow_connections: usize,
    /// Seconds between trickled bytes.
    pub trickle_s: f64,
    /// HTTP address of the connections and /metrics.
    pub http: Option<String>,
    /// gRPC address of the connections.
    pub grpc: String,
    /// The robot the stream follows (`None`: no stream).
    pub stream_robot: Option<String>,
    /// Hostile traffic on (else only the stream).
    pub hostile: bool,
    /// The garbage and the flood logged in with `--zenoh-config`
    /// (`--hostile-login`; else anonymous Zenoh sessions).
    pub zenoh_login: bool,
    /// The slow connections do the TLS handshake first (`--tls-ca`).
    pub tls: bool,
}

/// One sample: the state at `t_s` and what happened since the previous one.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Sample {
    /// Seconds into the load.
    pub t_s: f64,
    /// Length of the interval, s.
    pub interval_s: f64,
    /// Server resident memory, MiB (`None`: remote without `--server-pid`).
    pub rss_mib: Option<f64>,
    /// Server threads.
    pub threads: Option<u64>,
    /// Server open file descriptors.
    pub fds: Option<u64>,
    /// The fleet's scans fused in the interval (service counters).
    pub fused: Option<u64>,
    /// The same per second.
    pub fused_per_s: Option<f64>,
    /// The fleet's scans dropped (queue of one) in the interval.
    pub dropped: Option<u64>,
    /// The fleet's scans rejected in the interval.
    pub rejected: Option<u64>,
    /// Scans rejected in the interval for every other robot the service
    /// lists (junk and flood ids it admitted).
    pub others_rejected: Option<u64>,
    /// Robots the service lists.
    pub robots_listed: Option<u64>,
    /// Cost maps the planner received in the interval.
    pub costmaps: u64,
    /// Their latency, median, ms.
    pub costmap_p50_ms: Option<f64>,
    /// Their latency, 99th percentile, ms.
    pub costmap_p99_ms: Option<f64>,
    /// The load machine's cores busy in the interval, % of all their time
    /// (`None` without `/proc/stat`; the whole machine, the load generator
    /// included).
    pub host_busy_pct: Option<f64>,
    /// Of the load machine's time in the interval, % the hypervisor gave to
    /// other guests (a stall of the whole VM).
    pub host_steal_pct: Option<f64>,
    /// Stream messages received so far.
    pub stream_messages: Option<u64>,
    /// Hostile connections open now.
    pub hostile_open: Option<u64>,
    /// Hostile connections the server has closed so far.
    pub hostile_closed_by_server: Option<u64>,
}

/// What each attack did, and the server's counters at the end.
#[derive(Debug, Clone, Serialize)]
pub struct HostileReport {
    /// What was asked.
    pub config: HostileConfig,
    /// Garbage payloads sent.
    pub garbage: GarbageReport,
    /// The flood of ids.
    pub flood: FloodReport,
    /// Whether the garbage and flood sessions reached the service at all.
    pub zenoh: Option<ZenohOutcome>,
    /// Per kind of slow or idle connection.
    pub connections: Vec<ConnReport>,
    /// The `SubscribeCostMaps` stream.
    pub stream: Option<StreamReport>,
    /// The server's `/metrics` after the run.
    pub metrics_end: Option<MetricsEnd>,
}

/// Garbage payloads published, by kind.
#[derive(Debug, Clone, Serialize)]
pub struct GarbageReport {
    /// Random bytes (1 to 4096).
    pub random_bytes: u64,
    /// A valid small scan cut at a random byte.
    pub truncated_protobuf: u64,
    /// A valid scan naming `load-0`, on a junk robot's key.
    pub spoofed_robot_id: u64,
    /// Puts Zenoh refused locally.
    pub put_errors: u64,
}

/// The flood of new robot ids.
#[derive(Debug, Clone, Serialize)]
pub struct FloodReport {
    /// New ids published (one scan each).
    pub new_ids: u64,
    /// Puts Zenoh refused locally.
    pub put_errors: u64,
}

/// Whether the hostile Zenoh sessions (garbage, flood) got in.
#[derive(Debug, Clone, Serialize)]
pub struct ZenohOutcome {
    /// They logged in with `--zenoh-config` (else anonymous).
    pub login: bool,
    /// Any of them met a peer (the service) within 5 s of the start.
    pub connected_at_start: bool,
    /// Peers and routers they were connected to at the end, summed over the
    /// sessions (0: the service never let them in, every put went nowhere).
    pub peers_at_end: usize,
}

/// One kind of slow or idle connection.
#[derive(Debug, Clone, Serialize)]
pub struct ConnReport {
    /// `http_slow_header`, `http_idle`, `grpc_slow_preface`, `grpc_idle`.
    pub kind: &'static str,
    /// Held open at a time.
    pub held: usize,
    /// Opened in all (reopened after each close).
    pub opened: u64,
    /// Closed by the server (EOF or reset).
    pub closed_by_server: u64,
    /// Connects that failed or took over 5 s.
    pub connect_failed: u64,
    /// Mean time from connect to the server's close, s.
    pub mean_lifetime_s: Option<f64>,
    /// Bytes the server sent on them (an error response, HTTP/2 frames).
    pub server_bytes: u64,
}

/// The `SubscribeCostMaps` stream.
#[derive(Debug, Clone, Serialize)]
pub struct StreamReport {
    /// Successful subscribes (1 if it stayed open the whole run).
    pub subscribed: u64,
    /// Messages received.
    pub messages: u64,
    /// Times the server ended it.
    pub ended: u64,
    /// Errors (on subscribe, other than NOT_FOUND before the first scan, or
    /// in the stream).
    pub errors: u64,
    /// The latest error.
    pub last_error: Option<String>,
}

/// The server's `/metrics` at the end.
#[derive(Debug, Clone, Serialize)]
pub struct MetricsEnd {
    /// Size of the exposition, bytes.
    pub bytes: usize,
    /// The relevant lines: connection, request, rejection, rate-limit,
    /// deadline and oversize counters verbatim; per-robot series summed per
    /// kind of robot (`robots="load-*"`, `junk-*`, `flood-*`, `other`) with
    /// the number of series.
    pub lines: Vec<String>,
}

/// The relevant lines of the server's `/metrics` at `http` (`host:port`;
/// over TLS and with the token when `security` has them), per-robot series
/// summed per kind of robot (`ids`: the fleet).
pub async fn metrics_end(http: &str, ids: &[String], security: &Security) -> Result<MetricsEnd> {
    let scheme = if security.tls() { "https" } else { "http" };
    let fail = |what: String| Error::Unavailable {
        what: format!("GET {scheme}://{http}/metrics: {what}"),
    };
    let tls = security.tls_connector(host_of(http), b"http/1.1")?;
    let auth = security
        .token
        .as_ref()
        .map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!("GET /metrics HTTP/1.0\r\nHost: {http}\r\n{auth}\r\n");
    let get = async {
        let s = TcpStream::connect(http).await?;
        match tls {
            None => exchange(s, req.as_bytes()).await,
            Some((connector, name)) => {
                exchange(connector.connect(name, s).await?, req.as_bytes()).await
            }
        }
    };
    let raw = tokio::time::timeout(Duration::from_secs(10), get)
        .await
        .map_err(|_| fail("no answer within 10 s".into()))?
        .map_err(|e| fail(e.to_string()))?;
    let text = String::from_utf8_lossy(&raw);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b)
        .ok_or_else(|| fail("no HTTP body".into()))?;
    Ok(MetricsEnd {
        bytes: body.len(),
        lines: summarise_metrics(body, ids),
    })
}

/// Sends `req` on `s` and reads to the end.
async fn exchange<S: AsyncRead + AsyncWrite + Unpin>(
    mut s: S,
    req: &[u8],
) -> std::io::Result<Vec<u8>> {
    s.write_all(req).await?;
    s.flush().await?;
    let mut body = Vec::new();
    match s.read_to_end(&mut body).await {
        Ok(_) => Ok(body),
        // a TLS peer that closes without close_notify: what came is enough
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof && !body.is_empty() => Ok(body),
        Err(e) => Err(e),
    }
}

/// Families kept (by name prefix).
const RELEVANT: [&str; 10] = [
    "unrealnet_connections_",
    "unrealnet_scans_fused",
    "unrealnet_requests_total",
    "unrealnet_scans_rejected",
    "unrealnet_scans_rate_limited",
    "unrealnet_scans_lost_in_transport",
    "unrealnet_scans_dropped",
    "unrealnet_deadline_exceeded",
    "unrealnet_zenoh_oversize",
    "unrealnet_ros_nonfinite",
];

/// A family and a kind of robot.
type Series = (String, &'static str);

/// The [`RELEVANT`] lines of an exposition; a series with a `robot` label is
/// summed into one line per family and kind of robot.
pub fn summarise_metrics(body: &str, ids: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    // (family, kind) -> (series, sum), in first-seen order
    let mut sums: Vec<(Series, (u64, f64))> = Vec::new();
    for line in body.lines() {
        if line.starts_with('#') || !RELEVANT.iter().any(|p| line.starts_with(p)) {
            continue;
        }
        let robot = line
            .split_once("robot=\"")
            .and_then(|(_, r)| r.split_once('"'))
            .map(|(r, _)| r);
        let Some(robot) = robot else {
            out.push(line.to_string());
            continue;
        };
        let family = line
            .split(['{', ' '])
            .next()
            .unwrap_or_default()
            .to_string();
        let kind = if ids.iter().any(|i| i == robot) {
            "load-*"
        } else if robot.starts_with("junk-") {
            "junk-*"
        } else if robot.starts_with("flood-") {
            "flood-*"
        } else {
            "other"
        };
        let v: f64 = line
            .rsplit(' ')
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0);
        match sums.iter_mut().find(|(k, _)| k.0 == family && k.1 == kind) {
            Some((_, (n, s))) => {
                *n += 1;
                *s += v;
            }
            None => sums.push(((family, kind), (1, v))),
        }
    }
    for ((family, kind), (n, s)) in sums {
        out.push(format!("{family}{{robots=\"{kind}\",series=\"{n}\"}} {s}"));
    }
    out
}

fn or_dash<T: std::fmt::Display>(x: Option<T>) -> String {
    x.map_or("-".into(), |v| v.to_string())
}

fn f1(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.1}"))
}

/// The samples as a table.
pub fn print_samples(samples: &[Sample]) {
    println!(
        "{:>6} {:>8} {:>7} {:>5} {:>8} {:>7} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6} {:>6} {:>6} {:>7} {:>6} {:>7}",
        "t s",
        "RSS MiB",
        "threads",
        "fds",
        "fused/s",
        "dropped",
        "rejected",
        "others_r",
        "costmaps",
        "p50 ms",
        "p99 ms",
        "busy %",
        "steal%",
        "robots",
        "stream",
        "h_open",
        "h_closed"
    );
    for s in samples {
        println!(
            "{:>6.0} {:>8} {:>7} {:>5} {:>8} {:>7} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6} {:>6} {:>6} {:>7} {:>6} {:>7}",
            s.t_s,
            f1(s.rss_mib),
            or_dash(s.threads),
            or_dash(s.fds),
            f1(s.fused_per_s),
            or_dash(s.dropped),
            or_dash(s.rejected),
            or_dash(s.others_rejected),
            s.costmaps,
            f1(s.costmap_p50_ms),
            f1(s.costmap_p99_ms),
            f1(s.host_busy_pct),
            f1(s.host_steal_pct),
            or_dash(s.robots_listed),
            or_dash(s.stream_messages),
            or_dash(s.hostile_open),
            or_dash(s.hostile_closed_by_server)
        );
    }
}

/// What each attack did.
pub fn print_hostile(h: &HostileReport) {
    let g = &h.garbage;
    if let Some(z) = &h.zenoh {
        println!(
            "hostile Zenoh sessions ({}): {} at the start, {} peers at the end",
            if z.login { "logged in" } else { "anonymous" },
            if z.connected_at_start {
                "connected"
            } else {
                "refused (no peer within 5 s)"
            },
            z.peers_at_end
        );
    }
    println!(
        "garbage: {} random, {} truncated, {} spoofed as load-0 ({} put errors); flood: {} new ids ({} put errors)",
        g.random_bytes,
        g.truncated_protobuf,
        g.spoofed_robot_id,
        g.put_errors,
        h.flood.new_ids,
        h.flood.put_errors
    );
    for c in &h.connections {
        println!(
            "connections {:<18} held {:>3}, opened {:>5}, closed by the server {:>5} (mean life {} s), connect failed {}, server sent {} B",
            c.kind,
            c.held,
            c.opened,
            c.closed_by_server,
            f1(c.mean_lifetime_s),
            c.connect_failed,
            c.server_bytes
        );
    }
    if let Some(s) = &h.stream {
        println!(
            "stream: {} subscribes, {} messages, {} ended, {} errors{}",
            s.subscribed,
            s.messages,
            s.ended,
            s.errors,
            s.last_error
                .as_ref()
                .map_or(String::new(), |e| format!(" (latest: {e})"))
        );
    }
    if let Some(m) = &h.metrics_end {
        println!("server /metrics at the end ({} bytes):", m.bytes);
        for l in &m.lines {
            println!("  {l}");
        }
    }
}

//! `unrealnet loadtest --hostile`: hostile traffic mixed into the fleet load
//! (issue 18, the soak), and the samples every `--sample-s` s of both.
//!
//! While the simulated robots publish and the planner asks:
//! * **garbage** on `unrealnet/robots/junk-{0..3}/cloud` at `--garbage-hz`:
//!   random bytes, a valid scan truncated at a random byte, and a valid scan
//!   naming `load-0` on a junk key (a spoof);
//! * **a flood of new robot ids** `flood-{n}` at `--flood-per-s` from 1 s
//!   into the load on, each one scan of one point, NaN in every other one;
//! * **slow and idle TCP connections**, `--slow-connections` in all, a
//!   quarter each of: HTTP with half a request header and one more header
//!   byte every [`TRICKLE_S`] s (never finished), HTTP sending nothing, gRPC
//!   with the HTTP/2 preface and then its first SETTINGS frame a byte at a
//!   time (then nothing), gRPC sending nothing; each is reopened when
//!   the server closes it, and the closes are counted. With `--tls-ca` the
//!   two slow kinds complete the TLS handshake first and trickle inside it;
//!   the idle kinds stay plain TCP that never starts the handshake;
//! * **one `SubscribeCostMaps` stream** on `load-0` (Spot, Nav2) for the
//!   whole run (also without `--hostile`, with `--stream`), counting messages.
//!
//! The garbage and the flood publish over sessions of their own:
//! anonymous, or with `--hostile-login` logged in with `--zenoh-config` (an
//! insider). Against a listener that asks for a login the anonymous ones
//! never meet the service (Zenoh refuses them at the handshake and they keep
//! retrying); the report says whether they got in. The stream and the
//! samples use the run's token.
//!
//! Every sample: the server's RSS, threads and open file descriptors
//! (`/proc/self` in-process, `/proc/{--server-pid}` for a remote one, none
//! otherwise), the fleet's fused / dropped / rejected scans in the interval
//! (the service's counters), the cost-map latency of the interval, and the
//! hostile connections open and closed so far. At the end the relevant lines
//! of the server's `/metrics` (per-robot series summed per kind of robot).

use crate::args::LoadtestArgs;
use crate::client::{GrpcClient, Security, host_of};
use crate::error::Result;
use crate::payload::{KEY_PREFIX, path_pose, points_payload, scan_payload};
use crate::report::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::watch;
use unrealnet_proto::pb;
use unrealnet_service::config::ZenohConfig;
use zenoh::qos::CongestionControl;

/// Seconds between two trickled bytes of a slow connection.
pub const TRICKLE_S: f64 = 3.0;
/// Pause before a closed connection is reopened.
const REOPEN: Duration = Duration::from_millis(500);
/// Junk robot ids the garbage goes to.
const JUNK_IDS: u64 = 4;

/// The server's process, as `/proc` shows it.
#[derive(Debug, Clone)]
pub struct ServerProc(PathBuf);

impl ServerProc {
    /// This process (the in-process server).
    pub fn this() -> Self {
        Self("/proc/self".into())
    }

    /// Process `pid`.
    pub fn pid(pid: u32) -> Self {
        Self(format!("/proc/{pid}").into())
    }

    fn status_field(&self, field: &str) -> Option<f64> {
        let status = std::fs::read_to_string(self.0.join("status")).ok()?;
        let line = status.lines().find(|l| l.starts_with(field))?;
        line.split_whitespace().nth(1)?.parse().ok()
    }

    /// Resident memory, MiB.
    pub fn rss_mib(&self) -> Option<f64> {
        self.status_field("VmRSS:").map(|kib| kib / 1024.0)
    }

    /// Threads.
    pub fn threads(&self) -> Option<u64> {
        self.status_field("Threads:").map(|n| n as u64)
    }

    /// Open file descriptors (entries of `fd/`).
    pub fn fds(&self) -> Option<u64> {
        Some(std::fs::read_dir(self.0.join("fd")).ok()?.count() as u64)
    }
}

/// Takes a [`Sample`] every `every_s` s of the load.
pub struct Sampler {
    client: GrpcClient,
    ids: Vec<String>,
    server: Option<ServerProc>,
    every_s: f64,
    next_s: f64,
    last_t: f64,
    last: Option<[u64; 4]>,
    latencies: Arc<Mutex<Vec<f64>>>,
    hostile: Option<Arc<Counters>>,
    cpu: Option<crate::host::CpuTimes>,
    /// The samples so far.
    pub samples: Vec<Sample>,
}

impl Sampler {
    /// A sampler of the fleet `ids`; the service's counters now are the
    /// baseline.
    pub async fn new(
        client: GrpcClient,
        ids: &[String],
        server: Option<ServerProc>,
        every_s: f64,
        hostile: Option<Arc<Counters>>,
    ) -> Self {
        let mut s = Self {
            client,
            ids: ids.to_vec(),
            server,
            every_s,
            next_s: every_s,
            last_t: 0.0,
            last: None,
            latencies: Arc::default(),
            hostile,
            cpu: crate::host::CpuTimes::now(),
            samples: Vec::new(),
        };
        s.last = s.counts().await.map(|(c, _)| c);
        s
    }

    /// Where the planner puts each cost map's latency, ms.
    pub fn latencies(&self) -> Arc<Mutex<Vec<f64>>> {
        self.latencies.clone()
    }

    /// Samples when `t_s` s into the load has reached the next sample time.
    pub async fn tick(&mut self, t_s: f64) {
        if t_s >= self.next_s {
            self.sample(t_s).await;
            while self.next_s <= t_s {
                self.next_s += self.every_s;
            }
        }
    }

    /// The last, partial interval at the end of the load (if over 0.5 s).
    pub async fn finish(&mut self, t_s: f64) {
        if t_s - self.last_t > 0.5 {
            self.sample(t_s).await;
        }
    }

    /// Fused, dropped, rejected of the fleet and rejected of the others,
    /// and the robots listed (`None` when ListRobots failed).
    async fn counts(&mut self) -> Option<([u64; 4], u64)> {
        let robots = self.client.robots().await.ok()?;
        let mut c = [0; 4];
        for r in &robots {
            if self.ids.contains(&r.robot_id) {
                c[0] += r.scans_fused;
                c[1] += r.scans_dropped;
                c[2] += r.scans_rejected;
            } else {
                c[3] += r.scans_rejected;
            }
        }
        Some((c, robots.len() as u64))
    }

    async fn sample(&mut self, t_s: f64) {
        let interval_s = t_s - self.last_t;
        let now = self.counts().await;
        // counters of expired robots vanish: never below 0
        let delta = now
            .zip(self.last)
            .map(|((n, _), l)| [0, 1, 2, 3].map(|k| n[k].saturating_sub(l[k])));
        if let Some((n, _)) = now {
            self.last = Some(n);
        }
        let mut lat = self
            .latencies
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default();
        lat.sort_by(f64::total_cmp);
        let h = self.hostile.as_deref();
        let p = self.server.as_ref();
        let cpu = crate::host::CpuTimes::now();
        let share = cpu.zip(self.cpu).and_then(|(now, then)| now.since(&then));
        self.cpu = cpu;
        self.samples.push(Sample {
            t_s,
            interval_s,
            rss_mib: p.and_then(ServerProc::rss_mib),
            threads: p.and_then(ServerProc::threads),
            fds: p.and_then(ServerProc::fds),
            fused: delta.map(|d| d[0]),
            fused_per_s: delta.map(|d| d[0] as f64 / interval_s.max(1e-9)),
            dropped: delta.map(|d| d[1]),
            rejected: delta.map(|d| d[2]),
            others_rejected: delta.map(|d| d[3]),
            robots_listed: now.map(|(_, n)| n),
            costmaps: lat.len() as u64,
            costmap_p50_ms: percentile(&lat, 0.5),
            costmap_p99_ms: percentile(&lat, 0.99),
            host_busy_pct: share.map(|s| s.busy_pct),
            host_steal_pct: share.map(|s| s.steal_pct),
            stream_messages: h
                .filter(|h| h.stream_on)
                .map(|h| h.stream.messages.load(Ordering::Relaxed)),
            hostile_open: h.map(|h| h.conns.iter().map(|c| get(&c.open)).sum()),
            hostile_closed_by_server: h.map(|h| h.conns.iter().map(|c| get(&c.closed)).sum()),
        });
        self.last_t = t_s;
    }
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted.get(rank - 1).copied()
}

fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

fn inc(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// The four kinds of slow or idle connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ConnKind {
    HttpSlowHeader,
    HttpIdle,
    GrpcSlowPreface,
    GrpcIdle,
}

const KINDS: [ConnKind; 4] = [
    ConnKind::HttpSlowHeader,
    ConnKind::HttpIdle,
    ConnKind::GrpcSlowPreface,
    ConnKind::GrpcIdle,
];

impl ConnKind {
    fn name(self) -> &'static str {
        match self {
            Self::HttpSlowHeader => "http_slow_header",
            Self::HttpIdle => "http_idle",
            Self::GrpcSlowPreface => "grpc_slow_preface",
            Self::GrpcIdle => "grpc_idle",
        }
    }

    fn is_http(self) -> bool {
        matches!(self, Self::HttpSlowHeader | Self::HttpIdle)
    }

    /// Sent at once, then trickled a byte at a time (then, when the trickle
    /// ends, nothing more); `cycle`: the trickle repeats forever.
    fn script(self) -> (&'static [u8], &'static [u8], bool) {
        // the HTTP/2 preface at once (half of it is answered at once as a
        // bad HTTP/1 request), then an empty SETTINGS frame a byte at a time
        const H2: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\0\0\0\x04\0\0\0\0\0";
        match self {
            Self::HttpSlowHeader => (
                b"GET /healthz HTTP/1.1\r\nHost: soak\r\n",
                b"X-Soak: 1\r\n",
                true,
            ),
            Self::GrpcSlowPreface => (&H2[..24], &H2[24..], false),
            Self::HttpIdle | Self::GrpcIdle => (b"", b"", false),
        }
    }
}

/// Counters of one kind of connection.
#[derive(Debug, Default)]
struct ConnCounters {
    opened: AtomicU64,
    open: AtomicU64,
    closed: AtomicU64,
    connect_failed: AtomicU64,
    lifetime_ms: AtomicU64,
    server_bytes: AtomicU64,
}

/// Counters of the stream.
#[derive(Debug, Default)]
struct StreamCounters {
    subscribed: AtomicU64,
    messages: AtomicU64,
    ended: AtomicU64,
    errors: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// What the hostile tasks did so far.
#[derive(Debug, Default)]
pub struct Counters {
    garbage: [AtomicU64; 3],
    garbage_failed: AtomicU64,
    flood: AtomicU64,
    flood_failed: AtomicU64,
    conns: [ConnCounters; 4],
    stream: StreamCounters,
    stream_on: bool,
}

/// Where the hostile traffic goes.
pub struct Targets {
    /// Zenoh endpoint.
    pub zenoh: String,
    /// gRPC URL (`http://host:port`).
    pub grpc: String,
    /// HTTP `host:port`, when known.
    pub http: Option<String>,
    /// Token and TLS of the run.
    pub security: Security,
    /// `--zenoh-config` (used with `--hostile-login`).
    pub zenoh_config: Option<PathBuf>,
}

/// The running hostile tasks.
pub struct Hostile {
    counters: Arc<Counters>,
    stop: watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    sessions: Vec<zenoh::Session>,
    config: HostileConfig,
    zenoh: Option<ZenohOutcome>,
}

impl Hostile {
    /// Starts the stream (with `--stream` or `--hostile`) and, with
    /// `--hostile`, the garbage, the flood and the connections.
    pub async fn start(a: &LoadtestArgs, t: &Targets, stream_robot: &str) -> Result<Self> {
        let stream_on = a.stream || a.hostile;
        let counters = Arc::new(Counters {
            stream_on,
            ..Counters::default()
        });
        let (stop, stopped) = watch::channel(false);
        let grpc_hostport = t
            .grpc
            .split_once("://")
            .map_or(t.grpc.as_str(), |(_, r)| r)
            .trim_end_matches('/')
            .to_string();
        let config = HostileConfig {
            garbage_hz: if a.hostile { a.garbage_hz } else { 0.0 },
            flood_per_s: if a.hostile { a.flood_per_s } else { 0.0 },
            slow_connections: if a.hostile { a.slow_connections } else { 0 },
            trickle_s: TRICKLE_S,
            http: t.http.clone(),
            grpc: grpc_hostport.clone(),
            stream_robot: stream_on.then(|| stream_robot.to_string()),
            hostile: a.hostile,
            zenoh_login: a.hostile_login,
            tls: t.security.tls(),
        };
        let mut tasks = Vec::new();
        let mut sessions = Vec::new();
        if stream_on {
            let client = t.security.connect(&t.grpc).await?;
            tasks.push(tokio::spawn(follow(
                client,
                stream_robot.to_string(),
                counters.clone(),
                stopped.clone(),
            )));
        }
        let mut zenoh = None;
        if a.hostile && (a.garbage_hz > 0.0 || a.flood_per_s > 0.0) {
            let base = if a.hostile_login {
                t.zenoh_config.clone()
            } else {
                None
            };
            let (g, f) = tokio::join!(
                session(&t.zenoh, base.clone(), a.garbage_hz > 0.0),
                session(&t.zenoh, base, a.flood_per_s > 0.0)
            );
            let (g, f) = (g?, f?);
            let connected = [&g, &f].iter().any(|s| s.as_ref().is_some_and(|s| s.1));
            if let Some((s, _)) = g {
                tasks.push(tokio::spawn(garbage(
                    s.clone(),
                    a.garbage_hz,
                    counters.clone(),
                    stopped.clone(),
                )));
                sessions.push(s);
            }
            if let Some((s, _)) = f {
                tasks.push(tokio::spawn(flood(
                    s.clone(),
                    a.flood_per_s,
                    counters.clone(),
                    stopped.clone(),
                )));
                sessions.push(s);
            }
            zenoh = Some(ZenohOutcome {
                login: a.hostile_login,
                connected_at_start: connected,
                peers_at_end: 0,
            });
        }
        if a.hostile {
            for i in 0..a.slow_connections {
                let kind = KINDS[i % KINDS.len()];
                let addr = if kind.is_http() {
                    t.http.clone().unwrap_or_else(|| grpc_hostport.clone())
                } else {
                    grpc_hostport.clone()
                };
                // the slow kinds talk TLS when the service does
                let tls = match kind {
                    ConnKind::HttpSlowHeader => {
                        t.security.tls_connector(host_of(&addr), b"http/1.1")?
                    }
                    ConnKind::GrpcSlowPreface => t.security.tls_connector(host_of(&addr), b"h2")?,
                    ConnKind::HttpIdle | ConnKind::GrpcIdle => None,
                };
                tasks.push(tokio::spawn(hold(
                    addr,
                    kind,
                    tls,
                    counters.clone(),
                    stopped.clone(),
                )));
            }
        }
        Ok(Self {
            counters,
            stop,
            tasks,
            sessions,
            config,
            zenoh,
        })
    }

    /// The live counters (for the samples).
    pub fn counters(&self) -> Arc<Counters> {
        self.counters.clone()
    }

    /// Stops every task (at most 5 s) and reports what each attack did.
    pub async fn stop(self) -> HostileReport {
        let _ = self.stop.send(true);
        for t in self.tasks {
            let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
        }
        let mut zenoh = self.zenoh;
        if let Some(z) = zenoh.as_mut() {
            for s in &self.sessions {
                let info = s.info();
                z.peers_at_end += info.peers_zid().await.count() + info.routers_zid().await.count();
            }
        }
        for s in self.sessions {
            let _ = s.close().await;
        }
        let c = &self.counters;
        let held = |i: usize| {
            (0..self.config.slow_connections)
                .filter(|k| k % KINDS.len() == i)
                .count()
        };
        HostileReport {
            garbage: GarbageReport {
                random_bytes: get(&c.garbage[0]),
                truncated_protobuf: get(&c.garbage[1]),
                spoofed_robot_id: get(&c.garbage[2]),
                put_errors: get(&c.garbage_failed),
            },
            flood: FloodReport {
                new_ids: get(&c.flood),
                put_errors: get(&c.flood_failed),
            },
            zenoh,
            connections: KINDS
                .iter()
                .enumerate()
                .map(|(i, k)| {
                    let x = &c.conns[i];
                    let closed = get(&x.closed);
                    ConnReport {
                        kind: k.name(),
                        held: held(i),
                        opened: get(&x.opened),
                        closed_by_server: closed,
                        connect_failed: get(&x.connect_failed),
                        mean_lifetime_s: (closed > 0)
                            .then(|| get(&x.lifetime_ms) as f64 / 1e3 / closed as f64),
                        server_bytes: get(&x.server_bytes),
                    }
                })
                .collect(),
            stream: self.config.stream_robot.is_some().then(|| StreamReport {
                subscribed: get(&c.stream.subscribed),
                messages: get(&c.stream.messages),
                ended: get(&c.stream.ended),
                errors: get(&c.stream.errors),
                last_error: c.stream.last_error.lock().ok().and_then(|e| e.clone()),
            }),
            config: self.config,
            metrics_end: None,
        }
    }
}

/// A hostile session to `endpoint` (`base`: the login's config, else
/// anonymous) when `wanted`, and whether it met a peer within 5 s. One that
/// did not stays open and keeps publishing into nothing while Zenoh keeps
/// retrying the connection (a listener that asks for a login refuses it).
async fn session(
    endpoint: &str,
    base: Option<PathBuf>,
    wanted: bool,
) -> Result<Option<(zenoh::Session, bool)>> {
    if !wanted {
        return Ok(None);
    }
    let cfg = ZenohConfig {
        connect: vec![endpoint.to_string()],
        config_file: base,
        ..ZenohConfig::default()
    };
    let s = unrealnet_api::zenoh::open(&cfg, None).await?;
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let info = s.info();
        if info.peers_zid().await.next().is_some() || info.routers_zid().await.next().is_some() {
            return Ok(Some((s, true)));
        }
        if Instant::now() > until {
            return Ok(Some((s, false)));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A small xorshift generator (no crate for it); fixed seeds.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

fn stamp_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

async fn put(session: &zenoh::Session, key: String, bytes: Vec<u8>) -> bool {
    session
        .put(key, bytes)
        .congestion_control(CongestionControl::Drop)
        .await
        .is_ok()
}

/// An interval of `hz` that skips missed ticks.
fn ticker(hz: f64) -> tokio::time::Interval {
    let mut t = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
    t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    t
}

/// Garbage on the junk robots' cloud keys: random, truncated, spoofed.
async fn garbage(s: zenoh::Session, hz: f64, c: Arc<Counters>, mut stop: watch::Receiver<bool>) {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let cloud = points_payload(&[[1.0, 0.5, -0.3]; 64]);
    let mut tick = ticker(hz);
    for n in 0u64.. {
        tokio::select! {
            _ = tick.tick() => {}
            _ = stop.changed() => return,
        }
        let id = format!("junk-{}", n % JUNK_IDS);
        let kind = (n % 3) as usize;
        let bytes = match kind {
            0 => (0..1 + rng.below(4096)).map(|_| rng.next() as u8).collect(),
            1 => {
                let full = scan_payload(&cloud, &id, stamp_ns(), path_pose(0, 0.0), n + 1);
                let cut = 1 + rng.below(full.len() as u64 - 1) as usize;
                full[..cut].to_vec()
            }
            _ => scan_payload(&cloud, "load-0", stamp_ns(), path_pose(0, 0.0), n + 1),
        };
        if put(&s, format!("{KEY_PREFIX}/robots/{id}/cloud"), bytes).await {
            inc(&c.garbage[kind]);
        } else {
            inc(&c.garbage_failed);
        }
    }
}

/// A new robot id per tick, one one-point scan each (NaN every other one).
async fn flood(s: zenoh::Session, per_s: f64, c: Arc<Counters>, mut stop: watch::Receiver<bool>) {
    let nan = points_payload(&[[f32::NAN, 0.0, 0.0]]);
    let one = points_payload(&[[1.0, 0.5, -0.3]]);
    // the fleet's first scans go first (its robots are admitted)
    tokio::select! {
        _ = tokio::time::sleep(Duration::from_secs(1)) => {}
        _ = stop.changed() => return,
    }
    let mut tick = ticker(per_s);
    for n in 0u64.. {
        tokio::select! {
            _ = tick.tick() => {}
            _ = stop.changed() => return,
        }
        let id = format!("flood-{n}");
        let points = if n % 2 == 0 { &nan } else { &one };
        let bytes = scan_payload(points, &id, stamp_ns(), path_pose(0, 0.0), 1);
        if put(&s, format!("{KEY_PREFIX}/robots/{id}/cloud"), bytes).await {
            inc(&c.flood);
        } else {
            inc(&c.flood_failed);
        }
    }
}

/// A TLS connector and the server name it verifies.
type Tls = (
    tokio_rustls::TlsConnector,
    rustls::pki_types::ServerName<'static>,
);

/// Holds one slow or idle connection of `kind` to `addr` (inside TLS with
/// `tls`), reopened after each close by the server, until stopped.
async fn hold(
    addr: String,
    kind: ConnKind,
    tls: Option<Tls>,
    c: Arc<Counters>,
    mut stop: watch::Receiver<bool>,
) {
    let x = &c.conns[KINDS.iter().position(|k| *k == kind).unwrap_or(0)];
    loop {
        if *stop.borrow() {
            return;
        }
        let t0 = Instant::now();
        let connect = tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(&addr));
        let mut s = match connect.await {
            Ok(Ok(s)) => s,
            _ => {
                inc(&x.connect_failed);
                tokio::select! {
                    _ = tokio::time::sleep(REOPEN) => continue,
                    _ = stop.changed() => return,
                }
            }
        };
        inc(&x.opened);
        inc(&x.open);
        let closed = match &tls {
            None => trickle(&mut s, kind, x, &mut stop).await,
            Some((connector, name)) => {
                let hs = tokio::time::timeout(
                    Duration::from_secs(5),
                    connector.connect(name.clone(), s),
                );
                match hs.await {
                    Ok(Ok(mut t)) => trickle(&mut t, kind, x, &mut stop).await,
                    // refused or cut by the server during the handshake
                    _ => true,
                }
            }
        };
        x.open.fetch_sub(1, Ordering::Relaxed);
        if !closed {
            return;
        }
        inc(&x.closed);
        x.lifetime_ms
            .fetch_add(t0.elapsed().as_millis() as u64, Ordering::Relaxed);
        tokio::select! {
            _ = tokio::time::sleep(REOPEN) => {}
            _ = stop.changed() => return,
        }
    }
}

/// Plays `kind`'s script on `s`; true when the server closed it, false when
/// stopped.
async fn trickle<S: AsyncRead + AsyncWrite + Unpin>(
    s: &mut S,
    kind: ConnKind,
    x: &ConnCounters,
    stop: &mut watch::Receiver<bool>,
) -> bool {
    let (head, drip, cycle) = kind.script();
    if !head.is_empty() && (s.write_all(head).await.is_err() || s.flush().await.is_err()) {
        return true;
    }
    let mut buf = [0u8; 4096];
    let mut next = tokio::time::Instant::now() + Duration::from_secs_f64(TRICKLE_S);
    for i in 0usize.. {
        loop {
            tokio::select! {
                r = s.read(&mut buf) => match r {
                    Ok(0) | Err(_) => return true,
                    Ok(n) => { x.server_bytes.fetch_add(n as u64, Ordering::Relaxed); }
                },
                _ = tokio::time::sleep_until(next) => break,
                _ = stop.changed() => return false,
            }
        }
        next += Duration::from_secs_f64(TRICKLE_S);
        let byte = if cycle {
            drip.get(i % drip.len().max(1))
        } else {
            drip.get(i)
        };
        if let Some(b) = byte
            && (s.write_all(std::slice::from_ref(b)).await.is_err() || s.flush().await.is_err())
        {
            return true;
        }
    }
    true
}

/// Follows `robot`'s cost maps (Spot, Nav2) for the whole run,
/// resubscribing when the stream ends.
async fn follow(
    mut client: GrpcClient,
    robot: String,
    c: Arc<Counters>,
    mut stop: watch::Receiver<bool>,
) {
    let st = &c.stream;
    let error = |e: &tonic::Status| {
        inc(&st.errors);
        if let Ok(mut last) = st.last_error.lock() {
            *last = Some(format!("{:?}: {}", e.code(), e.message()));
        }
    };
    loop {
        if *stop.borrow() {
            return;
        }
        let req = pb::SubscribeCostMapsRequest {
            robot_id: robot.clone(),
            limits: Some(pb::RobotLimits {
                limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
            }),
            method: pb::TraversabilityMethod::Probabilistic as i32,
            risk_tolerance: 0.1,
            encoding: pb::CostEncoding::Nav2 as i32,
            ros_layout: false,
            ..Default::default()
        };
        let pause = tokio::select! {
            r = client.raw().subscribe_cost_maps(req) => match r {
                Ok(resp) => {
                    inc(&st.subscribed);
                    let mut s = resp.into_inner();
                    loop {
                        tokio::select! {
                            m = s.message() => match m {
                                Ok(Some(_)) => inc(&st.messages),
                                Ok(None) => { inc(&st.ended); break; }
                                Err(e) => { error(&e); break; }
                            },
                            _ = stop.changed() => return,
                        }
                    }
                    Duration::from_millis(200)
                }
                // before the robot's first scan
                Err(e) if e.code() == tonic::Code::NotFound => Duration::from_millis(200),
                Err(e) => { error(&e); Duration::from_secs(1) }
            },
            _ = stop.changed() => return,
        };
        tokio::select! {
            _ = tokio::time::sleep(pause) => {}
            _ = stop.changed() => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_robot_series_are_summed_per_kind() {
        let body = "# HELP x\n\
            unrealnet_scans_rejected_total{robot=\"load-0\"} 2\n\
            unrealnet_scans_rejected_total{robot=\"flood-1\"} 1\n\
            unrealnet_scans_rejected_total{robot=\"flood-2\"} 1\n\
            unrealnet_connections_closed_total{frontend=\"http\",reason=\"idle\"} 7\n\
            unrealnet_scans_fused_total{robot=\"load-0\"} 9\n";
        let lines = summarise_metrics(body, &["load-0".into()]);
        assert_eq!(
            lines,
            [
                "unrealnet_connections_closed_total{frontend=\"http\",reason=\"idle\"} 7",
                "unrealnet_scans_rejected_total{robots=\"load-*\",series=\"1\"} 2",
                "unrealnet_scans_rejected_total{robots=\"flood-*\",series=\"2\"} 2",
                "unrealnet_scans_fused_total{robots=\"load-*\",series=\"1\"} 9",
            ]
        );
    }

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(50.0));
        assert_eq!(percentile(&v, 0.99), Some(99.0));
        assert_eq!(percentile(&[], 0.5), None);
    }

    #[test]
    fn this_process_has_threads_and_fds() {
        let p = ServerProc::this();
        assert!(p.threads().unwrap() >= 1);
        assert!(p.fds().unwrap() >= 3);
        assert!(p.rss_mib().unwrap() > 0.0);
    }
}

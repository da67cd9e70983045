//! `unrealnet loadtest`: a simulated fleet against one service. N robots
//! publish the same real cloud and a pose per scan over Zenoh at F Hz while a
//! planner fetches cost maps over gRPC, round-robin over the robots. The
//! report is per robot what the service did with the scans (its own
//! counters, gRPC `ListRobots`), cost-map latency and the server's memory.
//!
//! By default the service runs in-process (shipped model, default config,
//! 127.0.0.1 on ephemeral ports); `--connect` + `--grpc` aim at a running one.
//!
//! A service with `[auth]` on gets `--token` on every gRPC call, one with
//! `[tls]` on is spoken to over TLS (`--tls-ca`), a Zenoh listener that asks
//! for a login gets it from `--zenoh-config`; with `--ros2` / `--ros2-robots
//! N` (the first N) robots publish ROS 2 PointCloud2 + Odometry on rmw_zenoh
//! keys instead ([`crate::ros2`]). Either way the service's own counters
//! say what happened to each scan.

use crate::args::LoadtestArgs;
use crate::client::{GrpcClient, Security};
use crate::hostile;
use crate::payload::{KEY_PREFIX, points_payload, scan_zbytes};
use crate::report::{self};
use crate::ros2::Ros2Robot;
use unrealnet_proto::pb;

use crate::error::{Error, Result};
use unrealnet_service::config::ZenohConfig;

use indicatif::{ProgressBar, ProgressStyle};
use prost::Message;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use unrealnet_api::server::Running;
use zenoh::qos::CongestionControl;

/// Longest wait for the service to account for the last scans, s.
const DRAIN_S: f64 = 30.0;

/// What the service did with one robot's scans during the run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RobotReport {
    /// The robot id.
    pub robot_id: String,
    /// What it published: `unrealnet` (RobotCloud + RobotPose, numbered
    /// scans) or `ros2` (PointCloud2 + Odometry, no sequence number); in the
    /// totals also `all`.
    pub transport: &'static str,
    /// Scans the robot published.
    pub published: u64,
    /// Scans fused into its map (service counter).
    pub fused: u64,
    /// Scans replaced in its queue of one by a newer scan (service counter).
    pub dropped: u64,
    /// Scans refused or failed (service counter; pose refusals count here too).
    pub rejected: u64,
    /// Scans refused by the robot's rate limit (service counter; not in
    /// `rejected`).
    pub rate_limited: u64,
    /// Scans no counter saw: `published - fused - dropped - rejected`
    /// (dropped in Zenoh transport under congestion control Drop, refused
    /// before the robot was admitted, or rate-limited).
    pub lost: i64,
    /// Scans the service itself counted as lost in transport (gaps in the
    /// RobotCloud sequence numbers, or whole periods missing between ROS 2
    /// stamps).
    pub lost_in_transport: u64,
    /// Scans neither counted nor seen missing by the service: `lost -
    /// rate_limited - lost_in_transport` (0 when every scan is accounted
    /// for; a scan lost after the robot's last counted one is no gap yet).
    pub unaccounted: i64,
    /// Fused scans per second of the run, Hz.
    pub fused_hz: f64,
}

/// Cost-map latency over the successful requests, ms.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Latency {
    /// Median, ms.
    pub p50: Option<f64>,
    /// 99th percentile, ms.
    pub p99: Option<f64>,
    /// Largest, ms.
    pub max: Option<f64>,
}

/// What the planner saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CostMapReport {
    /// Cost maps received.
    pub ok: u64,
    /// NOT_FOUND answers (a robot asked for before its first fused scan).
    pub not_found: u64,
    /// Any other error.
    pub errors: u64,
    /// The latest error's message, if any.
    pub last_error: Option<String>,
    /// Cost maps received per second of the run, Hz.
    pub achieved_hz: f64,
    /// Latency of the cost maps received.
    pub latency_ms: Latency,
    #[serde(skip)]
    samples_ms: Vec<f64>,
}

/// The server's resident memory (this process in-process, `/proc/{pid}` of
/// `--server-pid` for a remote one; `None` for a remote one without it).
#[derive(Debug, Clone, Default, Serialize)]
pub struct RssReport {
    /// After the server started, before the load, MiB.
    pub start_mib: Option<f64>,
    /// After the warm-up (the first [`WARM_UP_S`] s of load, or a third of a
    /// shorter run: buffers, arenas and every robot's map allocated), MiB.
    pub warm_mib: Option<f64>,
    /// After the last scan was accounted for, MiB.
    pub end_mib: Option<f64>,
    /// The largest of start, the samples and end, MiB.
    pub peak_mib: Option<f64>,
    /// `end / start - 1`, %.
    pub growth_pct: Option<f64>,
    /// `end / warm - 1`, %: growth under steady load, the robots' maps of
    /// new ground included.
    pub growth_after_warm_up_pct: Option<f64>,
    /// Seconds for the robots to go once round their paths
    /// ([`crate::payload::Path::circuit_s`]): from then on they map no new
    /// ground, so their world tiles are allocated.
    pub circuit_s: f64,
    /// The first sample at or after `circuit_s`, MiB (`None` when the run
    /// ended first).
    pub after_circuit_mib: Option<f64>,
    /// `end / after_circuit - 1`, %: growth while the robots go over ground
    /// they have mapped (a leak shows here).
    pub growth_after_circuit_pct: Option<f64>,
    /// `[seconds into the load, MiB]` every 10 s.
    pub samples: Vec<[f64; 2]>,
}

/// Seconds of load after which the RSS counts as warmed up.
pub const WARM_UP_S: f64 = 10.0;

/// The whole result of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// `in-process` or `remote`.
    pub target: &'static str,
    /// The Zenoh endpoint the robots published to.
    pub zenoh: String,
    /// The gRPC address the planner asked.
    pub grpc: String,
    /// Robots.
    pub robots: usize,
    /// Scan rate per robot, Hz.
    pub hz: f64,
    /// Publishing time, s.
    pub duration_s: f64,
    /// Planner rate per robot, Hz.
    pub planner_hz: f64,
    /// Zenoh congestion control of the robots' puts: `drop` or `block`.
    pub congestion: &'static str,
    /// `aligned` (every robot publishes at the same instants) or `spread`
    /// (`--spread-phases`).
    pub phases: &'static str,
    /// Points in the published cloud.
    pub cloud_points: usize,
    /// A bearer token was sent on the gRPC calls (`--token`, `--token-file`).
    pub token: bool,
    /// gRPC (and HTTP) over TLS (`--tls-ca`).
    pub tls: bool,
    /// The robots' base Zenoh config (`--zenoh-config`), if any.
    pub zenoh_config: Option<String>,
    /// Robots publishing ROS 2 (the first ones).
    pub ros2_robots: usize,
    /// The out-and-back walk's speed, m/s (`None`: the 5 m circle).
    pub walk_m_s: Option<f64>,
    /// Metres each robot walked.
    pub walked_m: f64,
    /// Per robot, in id order.
    pub per_robot: Vec<RobotReport>,
    /// The sums over the robots (`fused_hz`: the fleet's).
    pub total: RobotReport,
    /// The sums per transport (`unrealnet`, `ros2`; those with robots).
    pub by_transport: Vec<RobotReport>,
    /// The planner's cost maps.
    pub costmap: CostMapReport,
    /// Cost maps the robots' own Zenoh subscribers received
    /// (`--zenoh-listeners`; `None` without).
    pub zenoh_cost_maps_received: Option<u64>,
    /// Server memory.
    pub rss: RssReport,
    /// Seconds between two samples.
    pub sample_s: f64,
    /// Every `sample_s` s (and the last, partial interval).
    pub samples: Vec<report::Sample>,
    /// The hostile traffic and the stream (with --hostile or --stream).
    pub hostile: Option<report::HostileReport>,
}

/// Where the load goes; holds the in-process server when there is one.
struct Target {
    server: Option<Running>,
    zenoh: String,
    grpc: String,
    http: Option<String>,
}

/// The service's fused, dropped, rejected, rate-limited and
/// lost-in-transport counts per robot.
type Counters = HashMap<String, [u64; 5]>;

/// Runs `unrealnet loadtest`.
pub fn run(a: &LoadtestArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Runtime::new()?;
    let report = rt.block_on(loadtest(a))?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

/// Runs the load and returns its report (in-process server stopped after).
pub async fn loadtest(a: &LoadtestArgs) -> Result<Report> {
    a.validate()?;
    let security = Security::from_args(a)?;
    let points = crate::cloud_spec::read_bench_cloud(&a.cloud, a.format)?;
    let target = target(a, &security).await?;
    let server_proc = match (&target.server, a.server_pid) {
        (Some(_), _) => Some(hostile::ServerProc::this()),
        (None, pid) => pid.map(hostile::ServerProc::pid),
    };
    let rss_of =
        |p: &Option<hostile::ServerProc>| p.as_ref().and_then(hostile::ServerProc::rss_mib);
    let rss_start = rss_of(&server_proc);
    let mut client = security.connect(&target.grpc).await?;
    let baseline = counters(&mut client).await?;
    let ids: Vec<String> = (0..a.robots).map(|i| format!("load-{i}")).collect();
    let sessions = robot_sessions(&target.zenoh, a.zenoh_config.as_deref(), ids.len()).await?;
    let listeners = if a.zenoh_listeners {
        Some(crate::payload::listen_to_cost_maps(&sessions, &ids).await?)
    } else {
        None
    };
    let payload = bytes::Bytes::from(points_payload(&points));
    let ros2_points = Arc::new(points.clone());
    let mut rss_samples = Vec::new();
    let targets = hostile::Targets {
        zenoh: target.zenoh.clone(),
        grpc: target.grpc.clone(),
        http: target.http.clone(),
        security: security.clone(),
        zenoh_config: a.zenoh_config.clone(),
    };
    let hostile = if a.hostile || a.stream {
        Some(hostile::Hostile::start(a, &targets, &ids[0]).await?)
    } else {
        None
    };
    let mut sampler = hostile::Sampler::new(
        client.clone(),
        &ids,
        server_proc.clone(),
        a.sample_s,
        hostile.as_ref().map(|h| h.counters()),
    )
    .await;
    let (published, costmap) = drive(
        a,
        &ids,
        &sessions,
        (payload, ros2_points),
        client.clone(),
        (server_proc.clone(), &mut rss_samples),
        &mut sampler,
    )
    .await?;
    let mut hostile = match hostile {
        Some(h) => Some(h.stop().await),
        None => None,
    };
    let done = drain(&mut client, &baseline, &ids, &published).await?;
    let rss_end = rss_of(&server_proc);
    if let (Some(h), Some(http)) = (hostile.as_mut().filter(|h| h.config.hostile), &target.http) {
        h.metrics_end = report::metrics_end(http, &ids, &security).await.ok();
    }
    let zenoh_cost_maps_received = listeners.map(|(received, subscribers)| {
        drop(subscribers);
        received.load(Ordering::Relaxed)
    });
    for s in sessions {
        let _ = s.close().await;
    }
    if let Some(server) = target.server {
        server.shutdown().await;
    }
    let per_robot = robot_reports(&ids, &published, &done, a);
    Ok(Report {
        target: if a.connect.is_some() {
            "remote"
        } else {
            "in-process"
        },
        zenoh: target.zenoh,
        grpc: target.grpc,
        robots: a.robots,
        hz: a.hz,
        duration_s: a.duration,
        planner_hz: a.planner_hz,
        congestion: if a.block { "block" } else { "drop" },
        phases: if a.spread_phases { "spread" } else { "aligned" },
        cloud_points: points.len(),
        token: security.token.is_some(),
        tls: security.tls(),
        zenoh_config: a.zenoh_config.as_ref().map(|p| p.display().to_string()),
        ros2_robots: a.ros2_count(),
        walk_m_s: a.walk_m_s,
        walked_m: a.path().distance_m(a.duration),
        total: total(&per_robot, "all", a.duration),
        by_transport: ["unrealnet", "ros2"]
            .into_iter()
            .filter(|t| per_robot.iter().any(|r| r.transport == *t))
            .map(|t| {
                let of: Vec<RobotReport> = per_robot
                    .iter()
                    .filter(|r| r.transport == t)
                    .cloned()
                    .collect();
                total(&of, t, a.duration)
            })
            .collect(),
        per_robot,
        costmap,
        zenoh_cost_maps_received,
        rss: rss_report(rss_start, rss_samples, rss_end, a.path().circuit_s()),
        sample_s: a.sample_s,
        samples: sampler.samples,
        hostile,
    })
}

/// The running service to load: the one named, or a fresh in-process one.
async fn target(a: &LoadtestArgs, security: &Security) -> Result<Target> {
    if let (Some(zenoh), Some(grpc)) = (&a.connect, &a.grpc) {
        let grpc = security.grpc_url(grpc);
        return Ok(Target {
            server: None,
            zenoh: zenoh.clone(),
            grpc,
            http: a.http.clone(),
        });
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map_err(|e| unavailable(format!("no free port on 127.0.0.1 for Zenoh: {e}")))?
        .port();
    let zenoh = format!("tcp/127.0.0.1:{port}");
    let mut config = unrealnet_service::config::Config::load(a.config.as_deref())?;
    config.server.http_addr = "127.0.0.1:0".into();
    config.server.grpc_addr = "127.0.0.1:0".into();
    config.zenoh.listen = vec![zenoh.clone()];
    if let Some(n) = a.sessions {
        config.model.sessions = n;
    }
    if let Some(n) = a.intra_threads {
        config.model.intra_threads = n;
    }
    // the default (64) would refuse a larger fleet
    config.limits.max_robots = config.limits.max_robots.max(a.robots);
    if config.tls.enabled && !security.tls() {
        return Err(Error::invalid(
            "--tls-ca",
            "the in-process service's config has [tls] on: name its CA (--tls-ca PATH)",
        ));
    }
    let server = unrealnet_api::server::start(unrealnet_api::validate(config)?).await?;
    Ok(Target {
        grpc: security.grpc_url(&server.grpc_addr.to_string()),
        http: Some(server.http_addr.to_string()),
        server: Some(server),
        zenoh,
    })
}

/// Publishes and plans for `--duration` s with a progress bar; returns each
/// robot's published count and the planner's report.
async fn drive(
    a: &LoadtestArgs,
    ids: &[String],
    sessions: &[zenoh::Session],
    (payload, ros2_points): (bytes::Bytes, Arc<Vec<[f32; 3]>>),
    client: GrpcClient,
    (server, rss): (Option<hostile::ServerProc>, &mut Vec<[f64; 2]>),
    sampler: &mut hostile::Sampler,
) -> Result<(Vec<u64>, CostMapReport)> {
    let until = Instant::now() + Duration::from_secs_f64(a.duration);
    let counts: Vec<Arc<AtomicU64>> = ids.iter().map(|_| Arc::default()).collect();
    let congestion = if a.block {
        CongestionControl::Block
    } else {
        CongestionControl::Drop
    };
    let mut robots = Vec::new();
    // robot i's first scan: at once, or i / robots of a period later
    let phase = |i: usize| {
        Duration::from_secs_f64(if a.spread_phases {
            i as f64 / (ids.len() as f64 * a.hz)
        } else {
            0.0
        })
    };
    for (i, (id, s)) in ids.iter().zip(sessions).enumerate() {
        if i < a.ros2_count() {
            let robot = Ros2Robot {
                session: s.clone(),
                id: id.clone(),
                index: i,
                points: ros2_points.clone(),
                published: counts[i].clone(),
                congestion,
                path: a.path(),
            };
            robots.push(tokio::spawn(robot.run(a.hz, phase(i), until)));
            continue;
        }
        let robot = SimRobot {
            session: s.clone(),
            id: id.clone(),
            index: i,
            payload: payload.clone(),
            published: counts[i].clone(),
            congestion,
            path: a.path(),
        };
        robots.push(tokio::spawn(robot.run(a.hz, phase(i), until)));
    }
    let ok = Arc::new(AtomicU64::new(0));
    let planner = tokio::spawn(plan(
        client,
        ids.to_vec(),
        a.planner_hz,
        until,
        ok.clone(),
        sampler.latencies(),
    ));
    let (bar, start) = (progress_bar(a), Instant::now());
    let warm_s = WARM_UP_S.min(a.duration / 3.0);
    let mut next_sample = warm_s;
    while Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let t = start.elapsed().as_secs_f64();
        if t >= next_sample {
            if let Some(mib) = server.as_ref().and_then(hostile::ServerProc::rss_mib) {
                rss.push([t, mib]);
            }
            next_sample = if next_sample < 10.0 {
                10.0
            } else {
                next_sample + 10.0
            };
        }
        sampler.tick(t.min(a.duration)).await;
        let published: u64 = counts.iter().map(|c| c.load(Ordering::Relaxed)).sum();
        let ok = ok.load(Ordering::Relaxed);
        bar.set_position(start.elapsed().as_secs());
        bar.set_message(format!("{published} scans published, {ok} cost maps"));
    }
    bar.finish_and_clear();
    sampler
        .finish(start.elapsed().as_secs_f64().min(a.duration))
        .await;
    for r in robots {
        r.await
            .map_err(|e| Error::internal("loadtest robot", e))??;
    }
    let mut costmap = planner
        .await
        .map_err(|e| Error::internal("loadtest planner", e))?;
    costmap.summarise(a.duration);
    Ok((
        counts.iter().map(|c| c.load(Ordering::Relaxed)).collect(),
        costmap,
    ))
}

fn progress_bar(a: &LoadtestArgs) -> ProgressBar {
    let bar = if a.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(a.duration.ceil() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} s {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// One Zenoh session per robot, each connected to `endpoint` with
/// `base` (`--zenoh-config`) as its base config (waits up to 10 s for each
/// to meet a peer or router).
async fn robot_sessions(
    endpoint: &str,
    base: Option<&std::path::Path>,
    n: usize,
) -> Result<Vec<zenoh::Session>> {
    let opening: Vec<_> = (0..n)
        .map(|_| {
            tokio::spawn(robot_session(
                endpoint.to_string(),
                base.map(std::path::Path::to_path_buf),
            ))
        })
        .collect();
    let mut sessions = Vec::with_capacity(n);
    for s in opening {
        sessions.push(s.await.map_err(|e| Error::internal("zenoh open", e))??);
    }
    // let the service's subscriptions reach the new sessions (as the tests do)
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok(sessions)
}

async fn robot_session(
    endpoint: String,
    base: Option<std::path::PathBuf>,
) -> Result<zenoh::Session> {
    let login = base.is_some();
    let cfg = ZenohConfig {
        connect: vec![endpoint.clone()],
        config_file: base,
        ..ZenohConfig::default()
    };
    let session = unrealnet_api::zenoh::open_scan_publisher(&cfg)
        .await
        .map_err(|e| match e {
            Error::InvalidArgument { reason, .. } => Error::invalid("--zenoh-config", reason),
            e => e,
        })?;
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        let info = session.info();
        if info.peers_zid().await.next().is_some() || info.routers_zid().await.next().is_some() {
            return Ok(session);
        }
        if Instant::now() > until {
            let _ = session.close().await;
            let hint = if login {
                " (check the login of --zenoh-config: transport.auth.usrpwd user and password)"
            } else {
                " (a listener that asks for a login refuses this session: --zenoh-config)"
            };
            return Err(unavailable(format!(
                "no Zenoh peer or router answered at {endpoint} within 10 s{hint}"
            )));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A simulated robot publishing over its own Zenoh session.
struct SimRobot {
    session: zenoh::Session,
    id: String,
    /// Its place in the fleet (phase on its path).
    index: usize,
    /// The encoded points (see [`points_payload`]), shared by every scan.
    payload: bytes::Bytes,
    /// Scans published so far.
    published: Arc<AtomicU64>,
    /// What a put does when the link is congested.
    congestion: CongestionControl,
    /// The path it walks.
    path: crate::payload::Path,
}

impl SimRobot {
    /// A pose and a cloud every `1 / hz` s, the first `phase` after now,
    /// until `until`; stamps increase.
    async fn run(self, hz: f64, phase: Duration, until: Instant) -> Result<()> {
        let (start, epoch_ns) = (Instant::now(), unix_ns());
        let pose_key = format!("{KEY_PREFIX}/robots/{}/pose", self.id);
        let cloud_key = format!("{KEY_PREFIX}/robots/{}/cloud", self.id);
        let mut tick = crate::payload::scan_ticker(hz, phase);
        let mut sequence = 0;
        loop {
            tick.tick().await;
            if Instant::now() >= until {
                return Ok(());
            }
            let t = start.elapsed();
            let stamp_ns = epoch_ns + t.as_nanos() as u64;
            let pose = self.path.pose(self.index, t.as_secs_f64());
            let pose_msg = pb::RobotPose {
                robot_id: self.id.clone(),
                stamp_ns,
                map_from_sensor: Some(pose),
                ..Default::default()
            };
            self.put(&pose_key, pose_msg.encode_to_vec()).await?;
            sequence += 1;
            let scan = scan_zbytes(&self.payload, &self.id, stamp_ns, pose, sequence);
            self.put(&cloud_key, scan).await?;
            self.published.fetch_add(1, Ordering::Relaxed);
        }
    }

    async fn put(&self, key: &str, bytes: impl Into<zenoh::bytes::ZBytes>) -> Result<()> {
        self.session
            .put(key, bytes)
            .congestion_control(self.congestion)
            .await
            .map_err(|e| unavailable(format!("zenoh put on `{key}`: {e}")))
    }
}

/// The planner: Nav2 cost maps (Spot, risk 0.1) of the robots' fused maps,
/// round-robin, `hz` per robot, until `until`; `ok` counts the answers.
async fn plan(
    mut client: GrpcClient,
    robots: Vec<String>,
    hz: f64,
    until: Instant,
    ok: Arc<AtomicU64>,
    window: Arc<std::sync::Mutex<Vec<f64>>>,
) -> CostMapReport {
    let mut r = CostMapReport::default();
    let period = Duration::from_secs_f64(1.0 / (hz * robots.len() as f64));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    for robot in robots.iter().cycle() {
        tick.tick().await;
        if Instant::now() >= until {
            break;
        }
        let t = Instant::now();
        match client.fused_cost_map(robot).await {
            Ok(_) => {
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if let Ok(mut w) = window.lock() {
                    w.push(ms);
                }
                r.samples_ms.push(ms);
                ok.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) if e.code() == tonic::Code::NotFound => r.not_found += 1,
            Err(e) => {
                r.errors += 1;
                r.last_error = Some(format!("{:?}: {}", e.code(), e.message()));
            }
        }
    }
    r
}

impl CostMapReport {
    /// Fills the counts, rate and percentiles from the samples of a run of
    /// `duration_s` s.
    fn summarise(&mut self, duration_s: f64) {
        self.samples_ms.sort_by(f64::total_cmp);
        let v = &self.samples_ms;
        // nearest rank
        let at = |q: f64| {
            let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len().max(1));
            v.get(rank - 1).copied()
        };
        self.ok = v.len() as u64;
        self.achieved_hz = v.len() as f64 / duration_s;
        self.latency_ms = Latency {
            p50: at(0.5),
            p99: at(0.99),
            max: v.last().copied(),
        };
    }
}

/// The service's counters per robot (gRPC `ListRobots`).
async fn counters(client: &mut GrpcClient) -> Result<Counters> {
    let robots = client.robots().await.map_err(|e| {
        let hint = match e.code() {
            tonic::Code::Unauthenticated => " (the service has [auth] on: --token or --token-file)",
            tonic::Code::PermissionDenied => " (ListRobots needs a planner or admin token)",
            _ => "",
        };
        unavailable(format!("ListRobots: {:?}: {}{hint}", e.code(), e.message()))
    })?;
    Ok(robots
        .into_iter()
        .map(|r| {
            (
                r.robot_id,
                [
                    r.scans_fused,
                    r.scans_dropped,
                    r.scans_rejected,
                    r.scans_rate_limited,
                    r.scans_lost_in_transport,
                ],
            )
        })
        .collect())
}

/// Waits until the service has counted every published scan (a scan may
/// still be queued or in the worker when publishing stops), or its counts
/// stop changing for 2 s, or [`DRAIN_S`]; returns the counts of the run
/// (`baseline` subtracted: a remote service may know the ids already).
async fn drain(
    client: &mut GrpcClient,
    baseline: &Counters,
    ids: &[String],
    published: &[u64],
) -> Result<Counters> {
    let start = Instant::now();
    let (mut last, mut changed) = (Counters::new(), Instant::now());
    loop {
        let mut now = counters(client).await?;
        for (id, c) in &mut now {
            let b = baseline.get(id).copied().unwrap_or_default();
            *c = [0, 1, 2, 3, 4].map(|k| c[k].saturating_sub(b[k]));
        }
        let seen = |id: &String| now.get(id).map_or(0, |c| c.iter().sum::<u64>());
        if ids.iter().zip(published).all(|(id, &p)| seen(id) >= p)
            || changed.elapsed() > Duration::from_secs(2)
            || start.elapsed().as_secs_f64() > DRAIN_S
        {
            return Ok(now);
        }
        if now != last {
            (last, changed) = (now, Instant::now());
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn robot_reports(
    ids: &[String],
    published: &[u64],
    done: &Counters,
    a: &LoadtestArgs,
) -> Vec<RobotReport> {
    ids.iter()
        .zip(published)
        .enumerate()
        .map(|(i, (id, &published))| {
            let [fused, dropped, rejected, rate_limited, lost_in_transport] =
                done.get(id).copied().unwrap_or_default();
            let lost = published as i64 - (fused + dropped + rejected) as i64;
            RobotReport {
                robot_id: id.clone(),
                transport: if i < a.ros2_count() {
                    "ros2"
                } else {
                    "unrealnet"
                },
                published,
                fused,
                dropped,
                rejected,
                rate_limited,
                lost,
                lost_in_transport,
                unaccounted: lost - (rate_limited + lost_in_transport) as i64,
                fused_hz: fused as f64 / a.duration,
            }
        })
        .collect()
}

fn total(robots: &[RobotReport], transport: &'static str, duration_s: f64) -> RobotReport {
    let sum = |f: fn(&RobotReport) -> u64| robots.iter().map(f).sum::<u64>();
    let fused = sum(|r| r.fused);
    RobotReport {
        robot_id: if transport == "all" {
            "total"
        } else {
            transport
        }
        .into(),
        transport,
        published: sum(|r| r.published),
        fused,
        dropped: sum(|r| r.dropped),
        rejected: sum(|r| r.rejected),
        rate_limited: sum(|r| r.rate_limited),
        lost: robots.iter().map(|r| r.lost).sum(),
        lost_in_transport: sum(|r| r.lost_in_transport),
        unaccounted: robots.iter().map(|r| r.unaccounted).sum(),
        fused_hz: fused as f64 / duration_s,
    }
}

fn rss_report(
    start_mib: Option<f64>,
    samples: Vec<[f64; 2]>,
    end_mib: Option<f64>,
    circuit_s: f64,
) -> RssReport {
    let growth = |from: Option<f64>| from.zip(end_mib).map(|(s, e)| (e / s - 1.0) * 100.0);
    let warm_mib = samples.first().map(|s| s[1]);
    // the last sample is the end: a circuit that ends with the run has no
    // steady part to measure
    let after_circuit_mib = samples[..samples.len().saturating_sub(1)]
        .iter()
        .find(|s| s[0] >= circuit_s)
        .map(|s| s[1]);
    let peak_mib = start_mib
        .into_iter()
        .chain(samples.iter().map(|s| s[1]))
        .chain(end_mib)
        .reduce(f64::max);
    RssReport {
        start_mib,
        warm_mib,
        end_mib,
        peak_mib,
        growth_pct: growth(start_mib),
        growth_after_warm_up_pct: growth(warm_mib),
        circuit_s,
        after_circuit_mib,
        growth_after_circuit_pct: growth(after_circuit_mib),
        samples,
    }
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn unavailable(what: String) -> Error {
    Error::Unavailable { what }
}

/// `x` to one decimal with its unit, or `n/a`.
fn or_na(x: Option<f64>, unit: &str) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.1} {unit}"))
}

fn print_report(r: &Report) {
    println!(
        "{} robots x {} Hz for {} s ({} ROS 2), {} points per scan, {} server (gRPC {}, Zenoh {}, congestion {}, phases {}; token {}, TLS {})",
        r.robots,
        r.hz,
        r.duration_s,
        r.ros2_robots,
        r.cloud_points,
        r.target,
        r.grpc,
        r.zenoh,
        r.congestion,
        r.phases,
        if r.token { "yes" } else { "no" },
        if r.tls { "yes" } else { "no" }
    );
    if let Some(v) = r.walk_m_s {
        println!(
            "each robot walked {:.0} m out and back at {v} m/s",
            r.walked_m
        );
    }
    println!(
        "{:<10} {:<9} {:>9} {:>7} {:>8} {:>8} {:>6} {:>7} {:>11} {:>9}",
        "robot",
        "transport",
        "published",
        "fused",
        "dropped",
        "rejected",
        "lost",
        "l_trans",
        "unaccounted",
        "fused Hz"
    );
    for x in r.per_robot.iter().chain(&r.by_transport).chain([&r.total]) {
        println!(
            "{:<10} {:<9} {:>9} {:>7} {:>8} {:>8} {:>6} {:>7} {:>11} {:>9.2}",
            x.robot_id,
            x.transport,
            x.published,
            x.fused,
            x.dropped,
            x.rejected,
            x.lost,
            x.lost_in_transport,
            x.unaccounted,
            x.fused_hz
        );
    }
    let c = &r.costmap;
    println!(
        "cost maps: {} ok ({:.1}/s of {:.1}/s asked), {} not found (before a first fused scan), {} errors{}",
        c.ok,
        c.achieved_hz,
        r.planner_hz * r.robots as f64,
        c.not_found,
        c.errors,
        c.last_error
            .as_ref()
            .map_or(String::new(), |e| format!(" (latest: {e})"))
    );
    if let Some(n) = r.zenoh_cost_maps_received {
        println!("zenoh cost maps received by the robots' own subscribers: {n}");
    }
    let l = &c.latency_ms;
    println!(
        "cost-map latency: p50 {}, p99 {}, max {}",
        or_na(l.p50, "ms"),
        or_na(l.p99, "ms"),
        or_na(l.max, "ms")
    );
    println!(
        "server RSS: {} at start, {} after warm-up, {} at end, {} peak; growth {} since warm-up ({} since start)",
        or_na(r.rss.start_mib, "MiB"),
        or_na(r.rss.warm_mib, "MiB"),
        or_na(r.rss.end_mib, "MiB"),
        or_na(r.rss.peak_mib, "MiB"),
        or_na(r.rss.growth_after_warm_up_pct, "%"),
        or_na(r.rss.growth_pct, "%")
    );
    println!(
        "server RSS after the robots' first circuit of their paths ({:.0} s, their ground mapped once): {}, growth {} since",
        r.rss.circuit_s,
        or_na(r.rss.after_circuit_mib, "MiB"),
        or_na(r.rss.growth_after_circuit_pct, "%"),
    );
    println!("every {} s:", r.sample_s);
    report::print_samples(&r.samples);
    if let Some(h) = &r.hostile {
        report::print_hostile(h);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::payload::{path_pose, scan_payload};

    #[test]
    fn a_scan_payload_decodes_as_one_robot_cloud() {
        let points = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let bytes = scan_payload(&points_payload(&points), "load-3", 42, path_pose(3, 1.0), 7);
        let msg = pb::RobotCloud::decode(bytes.as_slice()).unwrap();
        assert_eq!(msg.robot_id, "load-3");
        let cloud = msg.cloud.unwrap();
        assert_eq!(cloud.xyz_m, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(
            (cloud.stamp_ns, cloud.frame_id.as_str()),
            (42, "load_lidar")
        );
        let q = msg.map_from_sensor.unwrap();
        assert!((q.qz * q.qz + q.qw * q.qw - 1.0).abs() < 1e-12);
        // the robots' zero-copy form is the same bytes
        let shared = bytes::Bytes::from(points_payload(&points));
        let z = scan_zbytes(&shared, "load-3", 42, path_pose(3, 1.0), 7);
        assert_eq!(z.to_bytes().as_ref(), bytes.as_slice());
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut c = CostMapReport {
            samples_ms: (1..=100).rev().map(f64::from).collect(),
            ..Default::default()
        };
        c.summarise(10.0);
        assert_eq!((c.ok, c.achieved_hz), (100, 10.0));
        let l = &c.latency_ms;
        assert_eq!((l.p50, l.p99, l.max), (Some(50.0), Some(99.0), Some(100.0)));
        let mut empty = CostMapReport::default();
        empty.summarise(1.0);
        assert_eq!(empty.latency_ms.p50, None);
    }

    #[test]
    fn rss_growth_is_measured_from_the_first_sample_after_the_circuit() {
        let samples = vec![[10.0, 290.0], [40.0, 320.0], [70.0, 358.0], [80.0, 360.0]];
        let r = rss_report(Some(100.0), samples.clone(), Some(361.0), 62.8);
        assert_eq!(
            (r.warm_mib, r.after_circuit_mib),
            (Some(290.0), Some(358.0))
        );
        let pct = r.growth_after_circuit_pct.unwrap();
        assert!((pct - (361.0 / 358.0 - 1.0) * 100.0).abs() < 1e-9, "{pct}");
        // a run that ends with its first circuit has nothing after it: the
        // last sample is the end, not a steady state
        let short = rss_report(Some(100.0), samples[..3].to_vec(), Some(358.0), 62.8);
        assert_eq!(
            (short.after_circuit_mib, short.growth_after_circuit_pct),
            (None, None)
        );
    }
}

//! `unrealnet demo`: the whole system on one machine. The server (shipped
//! model, gRPC, HTTP + web view, an embedded Zenoh peer), a simulated robot
//! walking through a generated environment and publishing clouds and poses
//! over Zenoh at 10 Hz, and a planner asking for cost maps for two robot
//! profiles at two risk tolerances. Prints a status line per second.

use crate::api::convert::pose_to_pb;
use crate::api::pb;
use crate::cli::serve::{ServeArgs, config_from};
use crate::core::sensor_view::SensorView;
use crate::sim::lidar::LidarModel;
use crate::sim::walker::{self, Walker};
use clap::Args;
use prost::Message;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `unrealnet demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of the generated environment.
    #[arg(long, default_value_t = 5)]
    pub env_seed: u64,
    /// Robot id.
    #[arg(long, default_value = "demo-robot")]
    pub robot: String,
    /// Scans per second.
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// HTTP address of the server (web view).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub http_addr: String,
    /// gRPC address of the server.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub grpc_addr: String,
    /// Zenoh endpoint the server listens on (the robot connects to it).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub zenoh_listen: String,
    /// Run only the simulated robot, publishing to this Zenoh endpoint (e.g. a
    /// zenohd router); no server, no planner.
    #[arg(long)]
    pub robot_only: Option<String>,
    /// The simulated robot speaks ROS 2 (rmw_zenoh keys): PointCloud2 in
    /// its `lidar` frame on /{robot}/points, Odometry of its `base_link` on
    /// /{robot}/odom, the lidar's mount on /{robot}/tf_static. The robot id
    /// becomes a ROS namespace (`-` turns into `_`), and the service's ROS 2
    /// outputs appear on /{robot}/traversability/*.
    #[arg(long)]
    pub ros: bool,
}

/// The ROS demo robot's lidar mount: `base_from_lidar` (0.25 m forward,
/// 0.15 m up, level), published on its /tf_static.
fn demo_mount() -> nalgebra::Isometry3<f64> {
    nalgebra::Isometry3::translation(0.25, 0.0, 0.15)
}

/// How the demo robot carries its lidar: the walker's ([`walker::DEFAULT_LIDAR`]'s
/// lowest beam, [`walker::DEFAULT_SENSOR_HEIGHT_M`] above the ground).
fn demo_sensor_view() -> anyhow::Result<SensorView> {
    let (name, columns) = walker::DEFAULT_LIDAR;
    let lidar = LidarModel::by_name(name, columns)?;
    Ok(SensorView {
        lowest_beam_deg: lidar.elevation_min_deg,
        height_above_ground_m: walker::DEFAULT_SENSOR_HEIGHT_M,
    })
}

impl DemoArgs {
    /// The robot id the service sees: a valid ROS namespace with `--ros`.
    pub fn robot_id(&self) -> String {
        if self.ros {
            self.robot.replace('-', "_")
        } else {
            self.robot.clone()
        }
    }
}

async fn robot_session(endpoint: &str) -> anyhow::Result<zenoh::Session> {
    let cfg = crate::config::ZenohConfig {
        connect: vec![endpoint.to_string()],
        ..Default::default()
    };
    Ok(crate::api::zenoh::open_scan_publisher(&cfg).await?)
}

/// The simulated robot: a scan and a pose every `1 / rate_hz` s.
async fn run_robot(
    session: zenoh::Session,
    robot: String,
    seed: u64,
    rate_hz: f64,
    published: Arc<AtomicU64>,
    ros: bool,
) -> anyhow::Result<()> {
    let mut walker = tokio::task::spawn_blocking(move || Walker::new(seed)).await??;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz.max(0.1)));
    // a late step delays the next rather than skipping it: ROS clouds carry no
    // counter, and a skipped period would read as a scan lost in transport
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let (w, pose, points) = tokio::task::spawn_blocking(move || {
            let (pose, points) = walker.step();
            (walker, pose, points)
        })
        .await?;
        walker = w;
        let stamp_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let sequence = published.load(Ordering::Relaxed) + 1;
        if ros {
            put_ros(&session, &robot, stamp_ns, &pose, &points, sequence).await?;
        } else {
            put_unrealnet(&session, &robot, stamp_ns, &pose, &points, sequence).await?;
        }
        published.fetch_add(1, Ordering::Relaxed);
    }
}

fn zput_err(e: Box<dyn std::error::Error + Send + Sync>) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// One scan and pose as unrealnet protobufs on `unrealnet/robots/{robot}/*`.
async fn put_unrealnet(
    session: &zenoh::Session,
    robot: &str,
    stamp_ns: u64,
    pose: &nalgebra::Isometry3<f64>,
    points: &[[f32; 3]],
    sequence: u64,
) -> anyhow::Result<()> {
    let pose_msg = pb::RobotPose {
        robot_id: robot.to_string(),
        stamp_ns,
        map_from_sensor: Some(pose_to_pb(pose)),
        ..Default::default()
    };
    session
        .put(
            format!("unrealnet/robots/{robot}/pose"),
            pose_msg.encode_to_vec(),
        )
        .await
        .map_err(zput_err)?;
    let cloud = pb::RobotCloud {
        robot_id: robot.to_string(),
        cloud: Some(pb::PointCloud {
            xyz_m: points.iter().flatten().copied().collect(),
            stamp_ns,
            frame_id: "sim_lidar".into(),
        }),
        map_from_sensor: Some(pose_to_pb(pose)),
        sequence,
        ..Default::default()
    };
    session
        .put(
            format!("unrealnet/robots/{robot}/cloud"),
            cloud.encode_to_vec(),
        )
        .await
        .map_err(zput_err)?;
    Ok(())
}

/// One scan as a ROS 2 robot sends it over rmw_zenoh: the lidar's mount on
/// /tf_static (every 10th scan, the topic being volatile), the base's
/// odometry, then the cloud in the lidar's frame.
async fn put_ros(
    session: &zenoh::Session,
    robot: &str,
    stamp_ns: u64,
    map_from_lidar: &nalgebra::Isometry3<f64>,
    points: &[[f32; 3]],
    sequence: u64,
) -> anyhow::Result<()> {
    use crate::ros::{encode, rmw, tf::TransformStamped};
    let mount = demo_mount();
    if sequence % 10 == 1 {
        let tf = encode::encode_tf_message(&[TransformStamped {
            stamp_ns,
            parent_frame: "base_link".into(),
            child_frame: "lidar".into(),
            parent_from_child: mount,
        }])?;
        let key = rmw::data_key(0, &format!("{robot}/tf_static"), &rmw::TF_MESSAGE);
        session.put(key, tf).await.map_err(zput_err)?;
    }
    let map_from_base = map_from_lidar * mount.inverse();
    let odom = encode::encode_odometry(stamp_ns, "map", "base_link", &map_from_base)?;
    let key = rmw::data_key(0, &format!("{robot}/odom"), &rmw::ODOMETRY);
    session.put(key, odom).await.map_err(zput_err)?;
    let cloud = encode::encode_point_cloud2(stamp_ns, "lidar", points)?;
    let key = rmw::data_key(0, &format!("{robot}/points"), &rmw::POINT_CLOUD2);
    session.put(key, cloud).await.map_err(zput_err)?;
    Ok(())
}

/// The planner: cost maps for two profiles at two risks, once a second.
async fn run_planner(
    grpc: String,
    robot: String,
    queries: Arc<AtomicU64>,
    failures: Arc<AtomicU64>,
) -> anyhow::Result<()> {
    let mut client = unrealnet_client::Client::connect(format!("http://{grpc}")).await?;
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tick.tick().await;
        for profile in ["spot", "aliengo"] {
            for risk in [0.05, 0.3] {
                let req = pb::TraversabilityRequest {
                    source: Some(pb::traversability_request::Source::FusedRobot(
                        robot.clone(),
                    )),
                    limits: Some(pb::RobotLimits {
                        limits: Some(pb::robot_limits::Limits::Profile(profile.into())),
                    }),
                    risk_tolerance: risk,
                    encoding: pb::CostEncoding::Nav2 as i32,
                    ..Default::default()
                };
                match client.raw().query_traversability(req).await {
                    Ok(_) => {
                        queries.fetch_add(1, Ordering::Relaxed);
                    }
                    // before the robot's first scan is fused it is unknown
                    Err(e) if e.code() == tonic::Code::NotFound => {}
                    Err(_) => {
                        failures.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    }
}

/// Runs `unrealnet demo`.
pub fn run(a: &DemoArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async move {
        let published = Arc::new(AtomicU64::new(0));
        let deadline = a.duration.map(|d| Instant::now() + Duration::from_secs_f64(d));
        if let Some(endpoint) = &a.robot_only {
            let session = robot_session(endpoint).await?;
            eprintln!("unrealnet demo: robot `{}` publishing to {endpoint} at {} Hz{}", a.robot_id(), a.rate_hz, if a.ros { " as ROS 2" } else { "" });
            let robot = tokio::spawn(run_robot(session, a.robot_id(), a.env_seed, a.rate_hz, published.clone(), a.ros));
            wait(deadline).await;
            robot.abort();
            return Ok(());
        }
        let mut config = config_from(&ServeArgs {
            http_addr: Some(a.http_addr.clone()),
            grpc_addr: Some(a.grpc_addr.clone()),
            zenoh_listen: vec![a.zenoh_listen.clone()],
            ..ServeArgs::default()
        })?;
        // the walker's lidar, so that the `in_view` policy (web view, queries)
        // works on the demo robot out of the box
        config.robot_defaults.sensor_view.get_or_insert(demo_sensor_view()?);
        let config = unrealnet_api::validate(config)?;
        let running = crate::server::start(config).await?;
        let scheme = if running.service.config().tls.enabled {
            "https"
        } else {
            "http"
        };
        eprintln!(
            "unrealnet demo: web view {scheme}://{}/  gRPC {}  Zenoh {}  (model {})",
            running.http_addr,
            running.grpc_addr,
            a.zenoh_listen,
            running.service.model().metadata().name
        );
        eprintln!(
            "unrealnet demo: generating the environment and starting robot `{}`{} ...",
            a.robot_id(),
            if a.ros { " (ROS 2: /points, /odom, /tf_static; outputs on /traversability/*)" } else { "" }
        );
        let session = robot_session(&a.zenoh_listen).await?;
        let (queries, failures) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicU64::new(0)));
        let robot_id = a.robot_id();
        let robot = tokio::spawn(run_robot(session, robot_id.clone(), a.env_seed, a.rate_hz, published.clone(), a.ros));
        let planner = tokio::spawn(run_planner(running.grpc_addr.to_string(), robot_id.clone(), queries.clone(), failures.clone()));
        let svc = running.service.clone();
        let start = Instant::now();
        let status = async {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            tick.tick().await;
            loop {
                tick.tick().await;
                let s = svc.robots().ok().and_then(|rs| rs.into_iter().find(|r| r.robot_id == robot_id));
                let (fused, dropped, rejected, latency) =
                    s.as_ref().map_or((0, 0, 0, 0.0), |s| (s.scans_fused, s.scans_dropped, s.scans_rejected, s.last_pipeline_ms));
                println!(
                    "t={:>5.1}s published={} fused={} dropped={} rejected={} pipeline={:.1}ms costmap_queries={} failed={}",
                    start.elapsed().as_secs_f64(),
                    published.load(Ordering::Relaxed),
                    fused,
                    dropped,
                    rejected,
                    latency,
                    queries.load(Ordering::Relaxed),
                    failures.load(Ordering::Relaxed)
                );
            }
        };
        tokio::select! {
            _ = status => {}
            _ = wait(deadline) => {}
            r = robot => { if let Ok(Err(e)) = r { eprintln!("unrealnet demo: robot stopped: {e}"); } }
        }
        planner.abort();
        running.shutdown().await;
        Ok(())
    })
}

async fn wait(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d.into()).await,
        None => crate::cli::serve::shutdown_signal().await,
    }
}

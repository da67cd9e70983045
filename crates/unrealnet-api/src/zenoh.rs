//! The Zenoh front-end: robots publish clouds and poses, the service
//! publishes cost maps and answers planners' queries.
//!
//! Keys (`{p}` = `zenoh.key_prefix`, default `unrealnet`; `{robot}` matches
//! `zenoh.robots`, default `*`):
//!
//! | key | direction | payload |
//! |---|---|---|
//! | `{p}/robots/{robot}/cloud` | robot -> service | `unrealnet.v1.RobotCloud` (protobuf) |
//! | `{p}/robots/{robot}/pose` | robot -> service | `unrealnet.v1.RobotPose` |
//! | `{p}/robots/{robot}/costmap` | service -> all | `unrealnet.v1.TraversabilityResponse`: Nav2 costs of the fused map for `zenoh.publish_profile` after each update |
//! | `{p}/query/costmap` | queryable | query payload `unrealnet.v1.TraversabilityRequest`, reply `TraversabilityResponse`, or an error reply `{"code", "message"}` (JSON) |
//! | `{p}/query/path` | queryable | query payload `unrealnet.v1.CheckPathRequest`, reply `CheckPathResponse`, or an error reply as above |
//! | ROS 2 (rmw_zenoh / zenoh-bridge-ros2dds) | robot -> service | `sensor_msgs/PointCloud2`, `nav_msgs/Odometry`, `geometry_msgs/PoseStamped`, `geometry_msgs/PoseWithCovarianceStamped`, `tf2_msgs/TFMessage` (/tf_static, /tf) in CDR; see [`crate::ros`] and [`crate::zenoh_ros`] |
//! | `{domain}/{robot}/traversability/{occupancy,grid_map}/{dds type}/{RIHS01 hash}`, bare `{robot}/traversability/...` | service -> ROS 2 | `nav_msgs/OccupancyGrid`, `grid_map_msgs/GridMap` after map updates (`[ros2]`); see [`crate::zenoh_ros_out`] |
//!
//! The robot id is the key's `{robot}` segment; a payload naming another
//! robot is refused. Bad payloads are counted against the robot and logged;
//! nothing stops the other robots.

use crate::config::ZenohConfig;
use crate::convert::{self, pose_from_pb, trav_to_pb};
use crate::error::{Error, Result};
use crate::pb;
use crate::service::Service;
use crate::service::auth::Principal;
use crate::service::query::{Encoding, Limits, QueryParams, Source, TravQuery};
use crate::service::robot::Robot;
use crate::service::sender::Sender;
use crate::status::{class, public_message};
use prost::Message;
use std::collections::HashMap;
use std::sync::{Arc, Weak};

/// Builds the Zenoh session config from ours: `zenoh.config_file` (Zenoh's
/// own json5, for its TLS, user/password auth and access control) or Zenoh's
/// defaults as the base, then `mode`, `listen`, `connect` and
/// `multicast_scouting` on top, always (an empty list replaces the file's).
pub fn session_config(cfg: &ZenohConfig) -> Result<zenoh::Config> {
    let mut c = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| {
            Error::invalid(
                "zenoh.config_file",
                format!("`{}` is not a valid Zenoh config: {e}", path.display()),
            )
        })?,
        None => zenoh::Config::default(),
    };
    fn bad(what: &'static str) -> impl Fn(Box<dyn std::error::Error + Send + Sync>) -> Error {
        move |e| Error::invalid(format!("zenoh.{what}"), e.to_string())
    }
    let json_list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", &format!("\"{}\"", cfg.mode))
        .map_err(bad("mode"))?;
    c.insert_json5("listen/endpoints", &json_list(&cfg.listen))
        .map_err(bad("listen"))?;
    c.insert_json5("connect/endpoints", &json_list(&cfg.connect))
        .map_err(bad("connect"))?;
    c.insert_json5(
        "scouting/multicast/enabled",
        if cfg.multicast_scouting {
            "true"
        } else {
            "false"
        },
    )
    .map_err(bad("multicast_scouting"))?;
    Ok(c)
}

/// Transmit-queue batches of a session that publishes scans (a robot):
/// Zenoh's default is 2 of 64 KiB, while one 68k-point cloud is about 27.
pub const SCAN_PUBLISHER_TX_BATCHES: u32 = 16;

/// How long (µs) such a session may wait to queue every fragment of one
/// scan before Zenoh drops it under congestion control Drop: one period at
/// 10 Hz, after which the robot's next scan supersedes it anyway. Zenoh's
/// default, 50 ms, drops a large cloud whenever the robot's CPU is busy
/// for that long (a fleet of 8 on the 2-core machine lost 1.9 % of its
/// scans so; docs/benchmarks.md, issue 30).
pub const SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US: u32 = 100_000;

/// [`session_config`] with the transmit queue of a scan publisher
/// ([`SCAN_PUBLISHER_TX_BATCHES`], [`SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US`])
/// unless `zenoh.config_file` is given: that file then decides (the
/// robots' files in deploy/zenoh/ carry the same values).
pub fn scan_publisher_config(cfg: &ZenohConfig) -> Result<zenoh::Config> {
    let mut c = session_config(cfg)?;
    if cfg.config_file.is_none() {
        for (key, v) in [
            ("size/data", SCAN_PUBLISHER_TX_BATCHES),
            (
                "congestion_control/drop/max_wait_before_drop_fragments",
                SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US,
            ),
        ] {
            c.insert_json5(&format!("transport/link/tx/queue/{key}"), &v.to_string())
                .map_err(|e| Error::internal("zenoh transmit queue", e))?;
        }
    }
    Ok(c)
}

/// Opens the session of a robot that publishes scans
/// ([`scan_publisher_config`]).
pub async fn open_scan_publisher(cfg: &ZenohConfig) -> Result<zenoh::Session> {
    open_session(scan_publisher_config(cfg)?).await
}

/// Opens a session of config `c`, a failure as unavailable.
async fn open_session(c: zenoh::Config) -> Result<zenoh::Session> {
    zenoh::open(c).await.map_err(|e| Error::Unavailable {
        what: format!("cannot open the Zenoh session: {e}"),
    })
}

/// Whether the session listens for peers (peer or router mode with
/// `zenoh.listen` endpoints); in client mode the router it connects to is
/// the door.
fn listens(cfg: &ZenohConfig) -> bool {
    cfg.enabled && cfg.mode != "client" && !cfg.listen.is_empty()
}

/// Why the session (its config `session`) would accept peers that did not
/// authenticate, or `None` when it does not: it listens nowhere
/// ([`listens`]), or `zenoh.config_file` asks every peer for a login
/// (`transport.auth.usrpwd.dictionary_file`) or, with every endpoint
/// `tls/`, for a client certificate (`transport.link.tls.enable_mtls`).
fn anonymous_listener(cfg: &ZenohConfig, session: &zenoh::Config) -> Option<String> {
    if !listens(cfg) {
        return None;
    }
    let set = |key: &str| {
        session
            .get_json(key)
            .is_ok_and(|v| !matches!(v.as_str(), "null" | "false" | "\"\""))
    };
    if set("transport/auth/usrpwd/dictionary_file") {
        return None;
    }
    let all_tls = cfg.listen.iter().all(|e| e.starts_with("tls/"));
    if all_tls && set("transport/link/tls/enable_mtls") {
        return None;
    }
    let source = cfg.config_file.as_ref().map_or_else(
        || "no zenoh.config_file asks for".to_string(),
        |p| format!("zenoh.config_file `{}` asks for", p.display()),
    );
    Some(format!(
        "zenoh.listen {:?} accepts peers that do not authenticate ({source} neither a login, \
         transport.auth.usrpwd.dictionary_file, nor client certificates on every endpoint, tls/ \
         and transport.link.tls.enable_mtls), so anyone who reaches the port can publish for any robot",
        cfg.listen
    ))
}

/// The Zenoh checks [`crate::validate`] adds to the service's own: the
/// robots' key expression (`zenoh.robots`) is one Zenoh accepts, an
/// enabled `zenoh.config_file` parses in Zenoh's own parser with our fields
/// applied on top, and with `[auth]` on (`auth_enabled`) the listener
/// authenticates its peers unless `zenoh.allow_anonymous` says otherwise.
/// Returns why the listener is anonymous when that is allowed (for the
/// start-up warning), else `None`. The session config is built once.
pub fn check_config(cfg: &ZenohConfig, auth_enabled: bool) -> Result<Option<String>> {
    if zenoh::key_expr::OwnedKeyExpr::autocanonize(cfg.robots_key_expr()).is_err() {
        return Err(Error::invalid(
            "zenoh.robots",
            format!(
                "`{}` must be one key-expression segment such as * or fleet-a-*",
                cfg.robots
            ),
        ));
    }
    let checked = auth_enabled && listens(cfg);
    let session = (checked || (cfg.enabled && cfg.config_file.is_some()))
        .then(|| session_config(cfg))
        .transpose()?;
    let anonymous = session
        .as_ref()
        .filter(|_| checked)
        .and_then(|s| anonymous_listener(cfg, s));
    if let Some(why) = &anonymous
        && !cfg.allow_anonymous
    {
        return Err(Error::invalid(
            "zenoh.allow_anonymous",
            format!(
                "[auth] is on but {why}; give the listener a login or client certificates in \
                 zenoh.config_file (docs/service.md, \"Zenoh security\"), listen nowhere \
                 (client mode behind an authenticating router), or set zenoh.allow_anonymous = true"
            ),
        ));
    }
    if let Some(session) = session.as_ref().filter(|_| checked)
        && acl_from_tokens(cfg, true, session)
        && !cfg.connect.is_empty()
    {
        return Err(Error::invalid(
            "zenoh.connect",
            format!(
                "[auth] is on, so the listener's peers get access control from the tokens file \
                 (each peer's login or certificate name is a tokens-file entry), under which the \
                 peers this session connects to ({:?}) match no entry and would be denied \
                 everything; listen only, connect only (client mode behind an authenticating \
                 router), or give zenoh.config_file its own access_control",
                cfg.connect
            ),
        ));
    }
    Ok(anonymous)
}

/// Whether the session (its config `session`) gets access control built
/// from the tokens file ([`crate::zenoh_acl`]): `[auth]` on, a listener that
/// authenticates its peers, and no `access_control` of its own.
fn acl_from_tokens(cfg: &ZenohConfig, auth_enabled: bool, session: &zenoh::Config) -> bool {
    auth_enabled
        && listens(cfg)
        && anonymous_listener(cfg, session).is_none()
        && !crate::zenoh_acl::has_own(session)
}

/// Opens a session. With `[auth]` on (`principals`, the tokens file's
/// entries) and an authenticating listener, its peers are held to their
/// entries' robots ([`crate::zenoh_acl`]).
pub async fn open(cfg: &ZenohConfig, principals: Option<&[Principal]>) -> Result<zenoh::Session> {
    let mut session = session_config(cfg)?;
    if let Some(principals) = principals
        && acl_from_tokens(cfg, true, &session)
    {
        let acl = crate::zenoh_acl::access_control(principals, cfg);
        session
            .insert_json5("access_control", &acl.to_string())
            .map_err(|e| Error::internal("zenoh access control", e))?;
        tracing::info!(
            "zenoh: peers on {:?} are held to the robots of their tokens-file entry ({} entries; \
             a login or certificate name that is no entry is denied)",
            cfg.listen,
            principals.len()
        );
    }
    open_session(session).await
}

/// The robot segment of `{p}/robots/{robot}/...`.
fn robot_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    parts.next()?;
    (parts.next()? == "robots").then_some(())?;
    parts.next()
}

/// A running Zenoh front-end; dropping it stops its tasks.
pub struct ZenohFrontend {
    /// The session (tests use it to learn the bound endpoints).
    pub session: zenoh::Session,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// The ROS 2 node's liveliness token (`ros2.rmw_zenoh`).
    _node_token: Option<zenoh::liveliness::LivelinessToken>,
}

impl Drop for ZenohFrontend {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// Payloads over `server.max_message_bytes`: dropped before they are
/// copied or decoded, counted (`unrealnet_zenoh_oversize_payloads_total`)
/// and logged once per key (up to [`OversizeLog::MAX_KEYS`] keys).
#[derive(Default)]
pub struct OversizeLog {
    logged: std::collections::HashSet<String>,
}

impl OversizeLog {
    /// Keys remembered for the log-once rule.
    pub const MAX_KEYS: usize = 1024;

    /// Whether a payload of `len` bytes on `key` is refused.
    pub fn refuse(&mut self, service: &Service, key: &str, len: usize) -> bool {
        let max = service.config().server.max_message_bytes;
        if len <= max {
            return false;
        }
        service.metrics.zenoh_oversize.inc();
        service.metrics.request("zenoh", "resource_exhausted");
        if self.logged.len() < Self::MAX_KEYS && self.logged.insert(key.to_string()) {
            tracing::warn!(
                key,
                bytes = len,
                max,
                "zenoh payload over server.max_message_bytes dropped (logged once per key)"
            );
        }
        true
    }
}

/// A `T` (`name`: its protobuf name) decoded from a payload published under
/// `robot`; refused when it names another robot (`robot_id_of`).
fn decode_for<T: Message + Default>(
    robot: &str,
    payload: &[u8],
    name: &str,
    robot_id_of: impl Fn(&T) -> &str,
) -> Result<T> {
    decode_with(robot, payload, name, |b| T::decode(b), robot_id_of)
}

/// [`decode_for`] with the decoder `decode` (the same message, faster).
fn decode_with<T>(
    robot: &str,
    payload: &[u8],
    name: &str,
    decode: impl FnOnce(&[u8]) -> std::result::Result<T, prost::DecodeError>,
    robot_id_of: impl Fn(&T) -> &str,
) -> Result<T> {
    let msg = decode(payload).map_err(|e| {
        Error::invalid(
            "payload",
            format!("not an unrealnet.v1.{name} protobuf ({e})"),
        )
    })?;
    let named = robot_id_of(&msg);
    if !named.is_empty() && named != robot {
        return Err(Error::invalid(
            "robot_id",
            format!("payload names `{named}` but was published under robot `{robot}`"),
        ));
    }
    Ok(msg)
}

fn ingest_cloud(service: &Arc<Service>, sender: &Sender, key: &str, payload: &[u8]) -> Result<()> {
    let robot = robot_of_key(key)
        .ok_or_else(|| Error::invalid("key", format!("`{key}` has no robot segment")))?;
    // the points converted in one pass, not value by value
    let decode = unrealnet_proto::points::decode_robot_cloud;
    let msg = decode_with(robot, payload, "RobotCloud", decode, |m| &m.robot_id)
        .inspect_err(|e| service.record_rejection(robot, sender, e))?;
    service
        .submit(robot, sender, msg.sequence, || {
            convert::robot_cloud_from_pb(service, &msg)
        })
        .map(drop)
}

fn ingest_pose(service: &Arc<Service>, sender: &Sender, key: &str, payload: &[u8]) -> Result<()> {
    let robot = robot_of_key(key)
        .ok_or_else(|| Error::invalid("key", format!("`{key}` has no robot segment")))?;
    let pose = (|| {
        let msg = decode_for::<pb::RobotPose>(robot, payload, "RobotPose", |m| &m.robot_id)?;
        let pose = msg
            .map_from_sensor
            .as_ref()
            .ok_or_else(|| Error::invalid("map_from_sensor", "is missing"))?;
        let covariance = convert::pose_covariance_from_pb(
            &msg.map_from_sensor_covariance,
            "map_from_sensor_covariance",
        )?;
        Ok((
            msg.stamp_ns,
            pose_from_pb(pose, "map_from_sensor")?,
            covariance,
        ))
    })()
    .inspect_err(|e| service.record_rejection(robot, sender, e))?;
    let (stamp_ns, map_from_sensor, covariance) = pose;
    service.record_pose_with_covariance(robot, sender, stamp_ns, map_from_sensor, covariance)
}

/// The query the cost-map publisher asks of each new fused map: the
/// configured `zenoh.publish_profile` and `zenoh.publish_risk_tolerance`, in
/// Nav2 costs (validated with the config; built through the query model all
/// the same).
fn publish_query(svc: &Service, robot_id: &str) -> Result<TravQuery> {
    let z = &svc.config().zenoh;
    TravQuery::new(
        Source::Fused(robot_id.to_string()),
        QueryParams {
            limits: Some(Limits::Profile(z.publish_profile.clone())),
            risk_tolerance: Some(z.publish_risk_tolerance),
            encoding: Some(Encoding::Nav2),
            ..QueryParams::default()
        },
    )
}

/// Publishes `robot_id`'s cost map on `{prefix}/robots/{robot}/costmap`
/// after each update of its fused map, until the robot goes away.
async fn publish_costmaps(
    svc: Arc<Service>,
    session: zenoh::Session,
    prefix: String,
    robot_id: String,
) {
    let (Ok(mut updates), Ok(q)) = (svc.subscribe(&robot_id), publish_query(&svc, &robot_id))
    else {
        return;
    };
    let key = format!("{prefix}/robots/{robot_id}/costmap");
    // a map restored from a checkpoint is published at once
    if *updates.borrow() > 0 {
        updates.mark_changed();
    }
    while updates.changed().await.is_ok() {
        let (s2, q2) = (svc.clone(), q.clone());
        match tokio::task::spawn_blocking(move || s2.traversability(&q2)).await {
            Ok(Ok(t)) => {
                if let Err(e) = session.put(&key, trav_to_pb(&t).encode_to_vec()).await {
                    tracing::warn!(robot = %robot_id, "zenoh cost-map put failed: {e}");
                }
            }
            Ok(Err(e)) => {
                tracing::warn!(robot = %robot_id, "cost map for zenoh: {}", public_message(&e))
            }
            Err(e) => tracing::error!(robot = %robot_id, "cost-map task failed: {e}"),
        }
    }
}

/// The per-robot tasks of [`per_robot`], each with the robot it serves.
struct RobotTasks<F> {
    svc: Arc<Service>,
    task: F,
    running: tokio::task::JoinSet<String>,
    /// Ids with a task now, each with the robot it serves (a robot whose
    /// slot expired and that comes back later gets a new task).
    started: HashMap<String, Weak<Robot>>,
    /// The robot id of each running task, to name one that panicked.
    ids: HashMap<tokio::task::Id, String>,
}

impl<F, Fut> RobotTasks<F>
where
    F: Fn(Arc<Service>, String) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    /// No task yet: `task(svc, robot_id)` makes each.
    fn new(svc: Arc<Service>, task: F) -> Self {
        Self {
            svc,
            task,
            running: tokio::task::JoinSet::new(),
            started: HashMap::new(),
            ids: HashMap::new(),
        }
    }

    /// Starts `id`'s task unless it has one (or is gone again already).
    fn start(&mut self, id: String) {
        if self.started.contains_key(&id) {
            return;
        }
        let Ok(robot) = self.svc.robot(&id) else {
            return;
        };
        self.started.insert(id.clone(), Arc::downgrade(&robot));
        let fut = (self.task)(self.svc.clone(), id.clone());
        let returned = id.clone();
        let handle = self.running.spawn(async move {
            fut.await;
            returned
        });
        self.ids.insert(handle.id(), id);
    }

    /// A task ended. When its robot came back (a new slot under the same
    /// id) while the task was still ending, the announcement found the old
    /// task, so the new robot is served now. A task that panicked is
    /// logged; its robot gets a task again when it comes back.
    fn ended(
        &mut self,
        joined: std::result::Result<(tokio::task::Id, String), tokio::task::JoinError>,
    ) {
        match joined {
            Ok((tid, done)) => {
                self.ids.remove(&tid);
                let served = self.started.remove(&done);
                if let (Some(old), Ok(now)) = (served, self.svc.robot(&done))
                    && !std::ptr::eq(old.as_ptr(), Arc::as_ptr(&now))
                {
                    self.start(done);
                }
            }
            Err(e) => {
                if let Some(done) = self.ids.remove(&e.id()) {
                    tracing::error!(robot = %done, "per-robot Zenoh task failed: {e}");
                    self.started.remove(&done);
                }
            }
        }
    }
}

/// Runs `task(service, robot_id)` once for every robot, those admitted now
/// and those announced later, until the front-end stops: new robots are
/// announced by the service; the JoinSet lives in the returned task, so
/// aborting it stops every robot's task too.
fn per_robot<F, Fut>(svc: Arc<Service>, task: F) -> tokio::task::JoinHandle<()>
where
    F: Fn(Arc<Service>, String) -> Fut + Send + Sync + 'static,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    tokio::spawn(async move {
        let (known, mut announced) = svc.watch_robots();
        let mut tasks = RobotTasks::new(svc, task);
        for id in known {
            tasks.start(id);
        }
        loop {
            tokio::select! {
                Some(joined) = tasks.running.join_next_with_id(), if !tasks.running.is_empty() => {
                    tasks.ended(joined);
                }
                announced_id = announced.recv() => match announced_id {
                    Ok(id) => tasks.start(id),
                    // more robots than the channel holds arrived at once:
                    // take the ones not yet served from the service's list
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {
                        tracing::warn!(
                            "zenoh per-robot publisher lagged behind new robots; resynchronising"
                        );
                        let (known, rx) = tasks.svc.watch_robots();
                        announced = rx;
                        for id in known {
                            tasks.start(id);
                        }
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                },
            }
        }
    })
}

/// Starts the subscribers, the cost-map publisher and the queryable.
/// Starts the Zenoh front-end on `session`; everything its subscribers
/// receive is `sender`'s (anonymous or authenticated peers,
/// [`Sender::zenoh`]).
pub async fn start(
    service: Arc<Service>,
    session: zenoh::Session,
    sender: Sender,
) -> Result<ZenohFrontend> {
    let cfg = service.config().zenoh.clone();
    let p = &cfg.key_prefix;
    let zerr = |e: Box<dyn std::error::Error + Send + Sync>| Error::Unavailable {
        what: format!("zenoh: {e}"),
    };
    let mut tasks = Vec::new();

    let clouds = session
        .declare_subscriber(format!("{p}/robots/{}/cloud", cfg.robots_key_expr()))
        .await
        .map_err(zerr)?;
    let (svc, from) = (service.clone(), sender.clone());
    tasks.push(tokio::spawn(async move {
        let mut oversize = OversizeLog::default();
        while let Ok(sample) = clouds.recv_async().await {
            let key = sample.key_expr().as_str().to_string();
            if oversize.refuse(&svc, &key, sample.payload().len()) {
                continue;
            }
            if let Err(e) = ingest_cloud(&svc, &from, &key, &sample.payload().to_bytes()) {
                svc.metrics.request("zenoh", class(&e));
                crate::status::log_refusal("cloud", &key, &e);
            }
        }
    }));

    let poses = session
        .declare_subscriber(format!("{p}/robots/{}/pose", cfg.robots_key_expr()))
        .await
        .map_err(zerr)?;
    let (svc, from) = (service.clone(), sender.clone());
    tasks.push(tokio::spawn(async move {
        let mut oversize = OversizeLog::default();
        while let Ok(sample) = poses.recv_async().await {
            let key = sample.key_expr().as_str().to_string();
            if oversize.refuse(&svc, &key, sample.payload().len()) {
                continue;
            }
            if let Err(e) = ingest_pose(&svc, &from, &key, &sample.payload().to_bytes()) {
                svc.metrics.request("zenoh", class(&e));
                crate::status::log_refusal("pose", &key, &e);
            }
        }
    }));

    if cfg.ros {
        tasks.extend(crate::zenoh_ros::start(service.clone(), &session, &sender).await?);
    }

    // cost maps after each update, for the configured profile: one task per
    // robot, woken by the robot's own update channel (no polling)
    let (session2, prefix) = (session.clone(), p.clone());
    tasks.push(per_robot(service.clone(), move |svc, id| {
        publish_costmaps(svc, session2.clone(), prefix.clone(), id)
    }));
    // the same maps as ROS 2 topics (api::zenoh_ros_out)
    let mut node_token = None;
    if service.config().ros2.publish {
        node_token = crate::zenoh_ros_out::declare_node(&session, &service.config().ros2).await?;
        let session2 = session.clone();
        tasks.push(per_robot(service.clone(), move |svc, id| {
            crate::zenoh_ros_out::publish_robot(svc, session2.clone(), id)
        }));
    }

    let costmaps = session
        .declare_queryable(format!("{p}/query/costmap"))
        .await
        .map_err(zerr)?;
    tasks.push(serve_queries(
        service.clone(),
        costmaps,
        "TraversabilityRequest",
        |req: &pb::TraversabilityRequest| convert::robot_of_source(req).map(str::to_string),
        |svc, req: pb::TraversabilityRequest| {
            let q = convert::query_from_pb(&req, &svc.config().limits)?;
            Ok(trav_to_pb(&svc.traversability(&q)?).encode_to_vec())
        },
    ));
    let paths = session
        .declare_queryable(format!("{p}/query/path"))
        .await
        .map_err(zerr)?;
    tasks.push(serve_queries(
        service.clone(),
        paths,
        "CheckPathRequest",
        |req: &pb::CheckPathRequest| {
            req.query
                .as_ref()
                .and_then(convert::robot_of_source)
                .map(str::to_string)
        },
        |svc, req: pb::CheckPathRequest| {
            let q = crate::convert_path::path_from_pb(&req, &svc.config().limits)?;
            Ok(crate::convert_path::path_to_pb(&svc.check_path(&q)?).encode_to_vec())
        },
    ));

    Ok(ZenohFrontend {
        session,
        tasks,
        _node_token: node_token,
    })
}

/// Answers the queries of `queryable`: each payload decoded as an
/// `unrealnet.v1.{name}` protobuf and answered by `answer` off the async
/// threads; a refusal is an error reply `{"code", "message"}` (JSON).
///
/// A query about a robot outside `zenoh.robots` (`robot` names it) gets no
/// reply at all: every fleet group declares the same queryable, so a
/// planner's `get` reaches them all, and only the owner may answer. The
/// planner then sees the owner's answer (a map, or NOT_FOUND for a robot
/// the owner does not know), or no reply when the owner is down, never
/// another group's NOT_FOUND (which also listed that group's robots).
fn serve_queries<Req, R, F>(
    svc: Arc<Service>,
    queryable: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    name: &'static str,
    robot: R,
    answer: F,
) -> tokio::task::JoinHandle<()>
where
    Req: Message + Default + 'static,
    R: Fn(&Req) -> Option<String> + Send + Sync + Clone + 'static,
    F: Fn(&Service, Req) -> Result<Vec<u8>> + Send + Sync + Clone + 'static,
{
    tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let payload = query
                .payload()
                .map(|b| b.to_bytes().into_owned())
                .unwrap_or_default();
            let (s2, answer, robot) = (svc.clone(), answer.clone(), robot.clone());
            let reply = tokio::task::spawn_blocking(move || -> Result<Option<Vec<u8>>> {
                let req = Req::decode(payload.as_slice()).map_err(|e| {
                    Error::invalid(
                        "payload",
                        format!("not an unrealnet.v1.{name} protobuf ({e})"),
                    )
                })?;
                if robot(&req).is_some_and(|id| !s2.serves_robot(&id)) {
                    return Ok(None);
                }
                answer(&s2, req).map(Some)
            })
            .await
            .unwrap_or_else(|e| Err(Error::internal("zenoh query", e)));
            let key = query.key_expr().clone();
            match reply {
                Ok(None) => {
                    svc.metrics.request("zenoh", "not_served");
                }
                Ok(Some(bytes)) => {
                    svc.metrics.request("zenoh", "ok");
                    let _ = query.reply(key, bytes).await;
                }
                Err(e) => {
                    svc.metrics.request("zenoh", class(&e));
                    crate::logging::log_internal(&e);
                    let body =
                        serde_json::json!({ "code": class(&e), "message": public_message(&e) })
                            .to_string();
                    let _ = query.reply_err(body).await;
                }
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    /// A service with the committed model, no front-ends, `max_robots` 2
    /// and slots that expire after 50 ms idle.
    fn service() -> Arc<Service> {
        let mut c = crate::config::Config::default();
        c.model.path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/unrealnet-v1.onnx");
        c.zenoh.enabled = false;
        c.limits.max_robots = 2;
        c.limits.robot_idle_expiry_s = 0.05;
        c.limits.unfused_robot_expiry_s = 0.05;
        Service::from_config(c.into_valid().unwrap()).unwrap()
    }

    /// A robot's task as the real ones run: until its robot's update
    /// channel closes (its slot expired); `boom`'s task panics.
    type Task = std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send>>;
    fn robot_task(svc: Arc<Service>, id: String) -> Task {
        Box::pin(async move {
            assert_ne!(id, "boom", "a task that fails");
            let Ok(mut updates) = svc.subscribe(&id) else {
                return;
            };
            while updates.changed().await.is_ok() {}
        })
    }

    /// [`robot_task`]s, their starts counted in `starts`.
    fn tasks(
        svc: &Arc<Service>,
        starts: &Arc<AtomicUsize>,
    ) -> RobotTasks<impl Fn(Arc<Service>, String) -> Task + use<>> {
        let starts = starts.clone();
        RobotTasks::new(svc.clone(), move |svc: Arc<Service>, id: String| {
            starts.fetch_add(1, Ordering::SeqCst);
            robot_task(svc, id)
        })
    }

    /// Waits for the next task to end and hands it to `ended`.
    async fn next_end<F, Fut>(t: &mut RobotTasks<F>)
    where
        F: Fn(Arc<Service>, String) -> Fut,
        Fut: std::future::Future<Output = ()> + Send + 'static,
    {
        let joined = tokio::time::timeout(Duration::from_secs(30), t.running.join_next_with_id())
            .await
            .expect("a task ended within 30 s")
            .expect("a task was running");
        t.ended(joined);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_robot_that_comes_back_while_its_old_task_ends_gets_a_new_one() {
        let svc = service();
        let starts = Arc::new(AtomicUsize::new(0));
        let mut t = tasks(&svc, &starts);
        let old = svc.robot_or_create("a").unwrap();
        svc.robot_or_create("b").unwrap();
        t.start("a".into());
        assert_eq!(starts.load(Ordering::SeqCst), 1);
        // both slots idle past their expiry; a third id frees them
        tokio::time::sleep(Duration::from_millis(120)).await;
        svc.robot_or_create("c").unwrap();
        assert!(svc.robot("a").is_err(), "a's slot expired");
        drop(old);
        // "a" comes back before its old task has ended: the announcement
        // finds that task, so nothing starts yet
        let new = svc.robot_or_create("a").unwrap();
        t.start("a".into());
        assert_eq!(starts.load(Ordering::SeqCst), 1);
        // the old task ends (its robot's channel closed): the new robot is
        // served
        next_end(&mut t).await;
        assert_eq!(
            starts.load(Ordering::SeqCst),
            2,
            "a new task for the new `a`"
        );
        let served = t.started.get("a").expect("a has a task");
        assert!(std::ptr::eq(served.as_ptr(), Arc::as_ptr(&new)));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_task_that_panics_is_forgotten_so_its_robot_can_get_another() {
        let svc = service();
        let starts = Arc::new(AtomicUsize::new(0));
        let mut t = tasks(&svc, &starts);
        let _boom = svc.robot_or_create("boom").unwrap();
        t.start("boom".into());
        next_end(&mut t).await;
        assert!(t.started.is_empty() && t.ids.is_empty());
        t.start("boom".into());
        assert_eq!(starts.load(Ordering::SeqCst), 2);
    }

    #[test]
    fn a_scan_publisher_queues_a_whole_scan_unless_its_file_decides() {
        let get = |c: &zenoh::Config, key: &str| {
            c.get_json(&format!("transport/link/tx/queue/{key}"))
                .unwrap()
        };
        let wait = "congestion_control/drop/max_wait_before_drop_fragments";
        let own = scan_publisher_config(&ZenohConfig::default()).unwrap();
        assert_eq!(
            get(&own, "size/data"),
            SCAN_PUBLISHER_TX_BATCHES.to_string()
        );
        assert_eq!(
            get(&own, wait),
            SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US.to_string()
        );
        // the service's own session keeps Zenoh's defaults
        let plain = session_config(&ZenohConfig::default()).unwrap();
        assert_ne!(
            get(&plain, "size/data"),
            SCAN_PUBLISHER_TX_BATCHES.to_string()
        );
        // a robot's file is taken as it is
        let file = std::env::temp_dir().join(format!("unrealnet-tx-{}.json5", std::process::id()));
        std::fs::write(
            &file,
            "{ transport: { link: { tx: { queue: { size: { data: 3 } } } } } }",
        )
        .unwrap();
        let cfg = ZenohConfig {
            config_file: Some(file.clone()),
            ..ZenohConfig::default()
        };
        let from_file = scan_publisher_config(&cfg).unwrap();
        std::fs::remove_file(&file).ok();
        assert_eq!(get(&from_file, "size/data"), "3");
    }
}

//! The [`Service`]: the model, the robots' pipelines, the fused-map queries
//! and the subscriptions. Scans come in through [`crate::ingest`].

use crate::cloud::ValidatedCloud;
use crate::config::ValidConfig;
use crate::core::frames::level_from_sensor;
use crate::core::fusion::FusedMap;
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use crate::metrics::Metrics;
use crate::model::{Model, Prediction};
use crate::query::{self, Source, TravQuery, TravResult};
use crate::robot::{FusedSnapshot, Robot};
use crate::sender::Sender;
use crate::{checkpoint, checks::check_query_radius, metrics};
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Instant;

/// Robots announced at once before the Zenoh publisher falls behind (it then
/// re-reads the list).
const NEW_ROBOTS_CHANNEL: usize = 256;

/// Reads of a robot's map and view an `in_view` query makes before it gives
/// up on a robot that fuses a scan between every two of them.
const VIEW_ATTEMPTS: usize = 3;

/// A robot's status for listings.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RobotStatus {
    /// Id.
    pub robot_id: String,
    /// Scans fused.
    pub scans_fused: u64,
    /// Scans superseded in the queue.
    pub scans_dropped: u64,
    /// Scans refused or failed.
    pub scans_rejected: u64,
    /// Scans waiting.
    pub queued: usize,
    /// Latest fused stamp, ns.
    pub stamp_ns: u64,
    /// Map sequence.
    pub sequence: u64,
    /// Latest sensor pose `[x, y, z, qx, qy, qz, qw]`.
    pub map_from_sensor: [f64; 7],
    /// Latest refusal or failure.
    pub last_error: String,
    /// Pipeline time of the latest scan (predict + fuse), ms.
    pub last_pipeline_ms: f64,
    /// Time since the robot last sent a scan or a pose, s (its slot may be
    /// given to a new robot after `limits.robot_idle_expiry_s`).
    pub idle_s: f64,
    /// Scans refused by the robot's rate limit (`limits.max_scans_per_s`).
    pub scans_rate_limited: u64,
    /// Scans the robot numbered but that never arrived (gaps in
    /// `RobotCloud.sequence`).
    pub scans_lost_in_transport: u64,
}

/// Pose as `[x, y, z, qx, qy, qz, qw]`.
pub fn pose7(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// The service.
#[derive(Debug)]
pub struct Service {
    pub(crate) model: Arc<Model>,
    pub(crate) config: ValidConfig,
    pub(crate) fused_grid: GridSpec,
    pub(crate) robots: RwLock<BTreeMap<String, Arc<Robot>>>,
    /// Announces each robot's id when it is first admitted.
    pub(crate) new_robots: tokio::sync::broadcast::Sender<String>,
    /// Metrics of every front-end and pipeline.
    pub metrics: Arc<Metrics>,
    /// Checkpoints of the fused maps (`state.dir`; `None`: off).
    pub(crate) checkpointer: Option<checkpoint::Checkpointer>,
    /// Set once shutdown begins (open streams end on it).
    pub(crate) stopping: tokio::sync::watch::Sender<bool>,
    /// Open cost-map subscriptions (`server.max_subscriptions`).
    pub(crate) subscriptions: Arc<tokio::sync::Semaphore>,
    /// Request body bytes in flight, one permit per byte
    /// (`server.max_request_bytes_in_flight`), taken by the front-ends as
    /// bodies arrive.
    pub(crate) request_bytes: Arc<tokio::sync::Semaphore>,
    /// The gRPC and HTTP front-ends' tokens (`[auth]`), loaded once here.
    pub(crate) auth: crate::auth::Gate,
    /// The model's traversability calibration when `model.trav_calibration`
    /// is on.
    pub(crate) trav_calibration: Option<crate::core::trav_calibration::TravCalibration>,
}

impl Service {
    /// A service over a loaded model.
    pub fn new(model: Arc<Model>, config: ValidConfig) -> Result<Arc<Self>> {
        let fused_grid = config.fusion.grid()?;
        if config.fusion.clearing {
            // about 20 ms of a core, once: not on the first robot's first scan
            crate::core::visibility::prepare(fused_grid.cells_per_side());
        }
        let max_subscriptions = config.server.max_subscriptions;
        let max_request_bytes = config.server.max_request_bytes_in_flight;
        let auth = crate::auth::Gate::from_config(&config.auth)?;
        let trav_calibration = if config.model.trav_calibration {
            Some(model.metadata().trav_calibration()?.ok_or_else(|| {
                Error::invalid(
                    "model.trav_calibration",
                    "is on but the model's metadata has no trav_calibration",
                )
            })?)
        } else {
            None
        };
        let checkpointer = match &config.state.dir {
            Some(dir) => {
                if tokio::runtime::Handle::try_current().is_err() {
                    return Err(Error::internal(
                        "checkpoint restore",
                        "state.dir is set but the service was built outside a tokio runtime",
                    ));
                }
                Some(checkpoint::Checkpointer::new(dir)?)
            }
            None => None,
        };
        let svc = Arc::new(Service {
            model,
            config,
            fused_grid,
            robots: RwLock::new(BTreeMap::new()),
            new_robots: tokio::sync::broadcast::channel(NEW_ROBOTS_CHANNEL).0,
            metrics: Arc::new(Metrics::default()),
            stopping: tokio::sync::watch::channel(false).0,
            subscriptions: Arc::new(tokio::sync::Semaphore::new(max_subscriptions)),
            request_bytes: Arc::new(tokio::sync::Semaphore::new(max_request_bytes)),
            auth,
            checkpointer,
            trav_calibration,
        });
        checkpoint::restore(&svc)?;
        Ok(svc)
    }

    /// Writes the checkpoint of every robot whose fused map changed since
    /// its last one into `state.dir` (atomically, checksummed; see
    /// [`checkpoint`]); a no-op reporting `enabled: false` when `state.dir`
    /// is unset. Blocking (file I/O): call it from a blocking thread. A
    /// robot whose write fails is logged and counted, and the others are
    /// still written.
    pub fn checkpoint_all(&self) -> Result<checkpoint::CheckpointReport> {
        checkpoint::checkpoint_all(self)
    }

    /// The checkpoint interval, when checkpoints are on.
    pub fn checkpoint_interval(&self) -> Option<std::time::Duration> {
        self.checkpointer
            .as_ref()
            .map(|_| std::time::Duration::from_secs_f64(self.config.state.checkpoint_interval_s))
    }

    /// Loads the configured model and builds the service.
    pub fn from_config(config: ValidConfig) -> Result<Arc<Self>> {
        let path = config.resolve_model_path()?;
        // read once: the pinned hash is checked on the bytes that are parsed
        let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
        config.check_model_pin(&path, &bytes)?;
        let grid = crate::core::grid::GridSpec::default();
        let model = Model::from_bytes(bytes, &path, &grid, &config.model.ort_settings())?;
        Self::new(Arc::new(model), config)
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Whether the probabilistic method's answers go through the model's
    /// traversability calibration (`model.trav_calibration`).
    pub fn trav_calibration_applied(&self) -> bool {
        self.trav_calibration.is_some()
    }

    /// How the probabilistic method combines the features' CDFs in the
    /// service's answers: the calibration's dependence when it is applied,
    /// else the paper's product.
    pub fn trav_dependence(&self) -> crate::core::traversability::Dependence {
        self.trav_calibration
            .as_ref()
            .map_or(Default::default(), |c| c.dependence())
    }

    /// The configuration.
    pub fn config(&self) -> &crate::config::Config {
        &self.config
    }

    /// Whether this process serves robot `id` over Zenoh: always with Zenoh
    /// off, else when `id` matches `zenoh.robots` (a fleet group serves its
    /// own robots only).
    pub fn serves_robot(&self, id: &str) -> bool {
        let z = &self.config.zenoh;
        !z.enabled || crate::auth::glob_match(&z.robots.replace("$*", "*"), id)
    }

    /// The token table the gRPC and HTTP front-ends check calls against.
    pub fn auth(&self) -> &crate::auth::Gate {
        &self.auth
    }

    /// The grid of every robot's fused map (its centre follows the robot).
    pub fn fused_grid(&self) -> &GridSpec {
        &self.fused_grid
    }

    /// Checks a front-end's cloud against the configured limits (errors
    /// name `field`): the one check a cloud gets.
    pub fn validate_cloud(
        &self,
        points: Vec<[f32; 3]>,
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
        field: &str,
    ) -> Result<ValidatedCloud> {
        ValidatedCloud::new(
            points,
            stamp_ns,
            map_from_sensor,
            field,
            &self.config.limits,
        )
    }

    /// [`Service::validate_cloud`] over a flat `x, y, z, ...` buffer.
    pub fn validate_flat_cloud(
        &self,
        xyz: &[f32],
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
        field: &str,
    ) -> Result<ValidatedCloud> {
        ValidatedCloud::from_flat(xyz, stamp_ns, map_from_sensor, field, &self.config.limits)
    }

    /// Predicts the features of one cloud in the sensor frame; only roll and
    /// pitch of its `map_from_sensor` are used (to level it into `G`).
    /// Blocking.
    pub fn predict(&self, cloud: &ValidatedCloud) -> Result<Prediction> {
        self.predict_at(cloud.points(), cloud.map_from_sensor())
    }

    /// [`Service::predict`] that is not started once `deadline` has passed
    /// (e.g. while the request waited for a worker thread).
    pub fn predict_until(
        &self,
        cloud: &ValidatedCloud,
        deadline: &crate::core::deadline::Deadline,
    ) -> Result<Prediction> {
        self.count_deadline("predict", deadline.check("the prediction"))?;
        self.predict(cloud)
    }

    /// Counts a [`Error::DeadlineExceeded`] of `stage` in
    /// `unrealnet_deadline_exceeded_total` and passes the result on.
    pub(crate) fn count_deadline<T>(&self, stage: &str, r: Result<T>) -> Result<T> {
        if let Err(Error::DeadlineExceeded { .. }) = &r {
            self.metrics
                .deadline_exceeded
                .get_or_create(&metrics::StageLabel {
                    stage: stage.into(),
                })
                .inc();
        }
        r
    }

    /// [`Service::predict`] with the pose given apart (the pipeline's pose,
    /// looked up for clouds that came without one).
    pub(crate) fn predict_at(
        &self,
        points_sensor: &[[f32; 3]],
        map_from_sensor: Option<&Isometry3<f64>>,
    ) -> Result<Prediction> {
        let points_g = match map_from_sensor {
            Some(pose) => {
                let level = level_from_sensor(pose).cast::<f32>();
                points_sensor
                    .iter()
                    .map(|p| (level * nalgebra::Point3::from(*p)).coords.into())
                    .collect()
            }
            None => points_sensor.to_vec(),
        };
        let pred = self.model.predict(&points_g)?;
        self.metrics.observe_ms("preprocess", pred.preprocess_ms);
        self.metrics.observe_ms("pointnet", pred.pointnet_ms);
        self.metrics
            .observe_ms("session_wait", pred.session_wait_ms);
        self.metrics.observe_ms("inference", pred.inference_ms);
        Ok(pred)
    }

    /// The robot, if known.
    pub fn robot(&self, id: &str) -> Result<Arc<Robot>> {
        let robots = self
            .robots
            .read()
            .map_err(|_| Error::internal("robots", "lock poisoned"))?;
        robots.get(id).cloned().ok_or_else(|| {
            let known: Vec<&str> = robots.keys().map(String::as_str).collect();
            Error::NotFound {
                what: format!(
                    "robot `{id}` (known robots: {})",
                    if known.is_empty() {
                        "none yet".into()
                    } else {
                        known.join(", ")
                    }
                ),
            }
        })
    }

    /// The robots known now and a receiver of those admitted later
    /// (subscribed before the list is taken, so none falls in between; a
    /// robot may appear in both).
    pub fn watch_robots(&self) -> (Vec<String>, tokio::sync::broadcast::Receiver<String>) {
        let rx = self.new_robots.subscribe();
        let known = self
            .robots
            .read()
            .map(|r| r.keys().cloned().collect())
            .unwrap_or_default();
        (known, rx)
    }

    /// The robot, created (with its worker) on first contact, by the
    /// service itself ([`Sender::Local`]: not capped per sender).
    pub fn robot_or_create(self: &Arc<Self>, id: &str) -> Result<Arc<Robot>> {
        self.robot_or_admit(id, &Sender::Local)
    }

    /// The robot, created (with its worker) on first contact by `source`:
    /// refused past `limits.max_robots` robots, and past
    /// `limits.max_robots_per_source` robots created by one capped source
    /// ([`Sender::capped`]), once idle slots are expired.
    pub fn robot_or_admit(self: &Arc<Self>, id: &str, source: &Sender) -> Result<Arc<Robot>> {
        crate::core::robot_id::check_robot_id(id)?;
        if let Ok(r) = self.robot(id) {
            return Ok(r);
        }
        let mut robots = self
            .robots
            .write()
            .map_err(|_| Error::internal("robots", "lock poisoned"))?;
        if let Some(r) = robots.get(id) {
            return Ok(r.clone());
        }
        let limits = &self.config.limits;
        let per_source = limits.max_robots_per_source.min(limits.max_robots);
        let of_source = |robots: &BTreeMap<String, Arc<Robot>>| {
            robots.values().filter(|r| r.source == *source).count()
        };
        let source_full = |robots: &BTreeMap<String, Arc<Robot>>| {
            source.capped() && of_source(robots) >= per_source
        };
        if robots.len() >= limits.max_robots || source_full(&robots) {
            self.expire_idle(&mut robots);
        }
        if source_full(&robots) {
            self.metrics.robots_refused_per_source.inc();
            return Err(Error::ResourceExhausted {
                what: format!(
                    "{source} already brought {} robots still tracked (limits.max_robots_per_source \
                     = {per_source}), none idle; `{id}` refused",
                    of_source(&robots)
                ),
            });
        }
        if robots.len() >= self.config.limits.max_robots {
            return Err(Error::ResourceExhausted {
                what: format!(
                    "already tracking {} robots (limits.max_robots), none idle for {} s \
                     (limits.robot_idle_expiry_s); `{id}` refused",
                    robots.len(),
                    self.config.limits.robot_idle_expiry_s
                ),
            });
        }
        let mut map = FusedMap::new(self.fused_grid)?;
        map.set_params(self.config.fusion.params())?;
        map.tiles_mut()
            .set_max_tiles(self.config.fusion.tiles_in_memory);
        let robot = Arc::new(Robot::new(id, source.clone(), map, self.intake()));
        robots.insert(id.to_string(), robot.clone());
        drop(robots);
        // no receiver (no Zenoh front-end) is fine
        let _ = self.new_robots.send(id.to_string());
        self.spawn_worker(robot.clone());
        Ok(robot)
    }

    /// Frees the slots of robots idle for `limits.robot_idle_expiry_s` (or
    /// `limits.unfused_robot_expiry_s` when none of their scans was ever
    /// fused) with no scan waiting: their maps, workers and metric series go (a flood of
    /// one-off ids cannot keep a real robot out for longer than that).
    fn expire_idle(&self, robots: &mut BTreeMap<String, Arc<Robot>>) {
        let limits = &self.config.limits;
        let expiry = std::time::Duration::from_secs_f64(limits.robot_idle_expiry_s);
        let unfused = std::time::Duration::from_secs_f64(
            limits
                .unfused_robot_expiry_s
                .min(limits.robot_idle_expiry_s),
        );
        let never_fused = |r: &Robot| r.lock().is_ok_and(|s| s.scans_fused == 0);
        let idle: Vec<String> = robots
            .values()
            .filter(|r| {
                let idle = r.idle_for();
                r.queued() == 0 && (idle >= expiry || (idle >= unfused && never_fused(r)))
            })
            .map(|r| r.id.clone())
            .collect();
        for id in idle {
            if let Some(r) = robots.remove(&id) {
                r.close();
                if let Ok(mut s) = r.lock() {
                    self.unaccount_tiles(&mut s);
                }
                self.metrics.forget_robot(&id);
                if let Some(cp) = &self.checkpointer {
                    cp.forget(&id);
                }
                tracing::info!(robot = %id, "robot slot expired (idle)");
            }
        }
    }

    pub(crate) fn spawn_worker(self: &Arc<Self>, robot: Arc<Robot>) {
        let service = Arc::downgrade(self);
        tokio::spawn(async move {
            loop {
                robot.notify.notified().await;
                if robot.is_closed() {
                    return;
                }
                while let Some(job) = robot.take() {
                    let Some(svc) = service.upgrade() else { return };
                    svc.metrics
                        .queue_depth
                        .get_or_create(&metrics::robot(&robot.id))
                        .set(robot.queued() as i64);
                    let r = robot.clone();
                    let reply_and_job = tokio::task::spawn_blocking(move || {
                        let mut job = job;
                        let reply = job.reply.take();
                        (svc.process(&r, job), reply)
                    })
                    .await;
                    match reply_and_job {
                        // the front-end that waits maps (and logs) the error
                        Ok((outcome, Some(reply))) => {
                            let _ = reply.send(outcome);
                        }
                        Ok((Err(e), None)) => crate::logging::log_internal(&e),
                        Ok((Ok(_), None)) => {}
                        Err(e) => tracing::error!(robot = %robot.id, "scan task failed: {e}"),
                    }
                }
            }
        });
    }

    /// A robot's fused map.
    pub fn fused_map(&self, robot_id: &str) -> Result<FusedSnapshot> {
        self.robot(robot_id)?.snapshot()
    }

    /// The robots admitted now, by id (the list lock is not held after).
    pub fn robot_handles(&self) -> Result<Vec<Arc<Robot>>> {
        Ok(self
            .robots
            .read()
            .map_err(|_| Error::internal("robots", "lock poisoned"))?
            .values()
            .cloned()
            .collect())
    }

    /// All robots, by id.
    pub fn robots(&self) -> Result<Vec<RobotStatus>> {
        let robots = self.robot_handles()?;
        robots
            .iter()
            .map(|r| {
                let (scans_rate_limited, scans_lost_in_transport) = {
                    let i = r.intake();
                    (i.rate_limited, i.gaps.lost)
                };
                let s = r.lock()?;
                Ok(RobotStatus {
                    robot_id: r.id.clone(),
                    scans_fused: s.scans_fused,
                    scans_dropped: s.scans_dropped,
                    scans_rejected: s.scans_rejected,
                    queued: r.queued(),
                    stamp_ns: s.stamp_ns,
                    sequence: s.sequence,
                    map_from_sensor: pose7(&s.map_from_sensor),
                    last_error: s.last_error.clone(),
                    last_pipeline_ms: s.last_pipeline_ms,
                    idle_s: r.idle_for().as_secs_f64(),
                    scans_rate_limited,
                    scans_lost_in_transport,
                })
            })
            .collect()
    }

    /// Refuses a query whose Nav2 inflation would be too much work on the
    /// fused grid (a subscription checks this once, before its stream).
    pub fn check_query_on_fused(&self, q: &TravQuery) -> Result<()> {
        check_query_radius(q, &self.fused_grid, &self.config.limits)
    }

    /// Answers a traversability query (blocking: runs the maths).
    pub fn traversability(&self, q: &TravQuery) -> Result<TravResult> {
        let r = self.traversability_inner(q);
        self.count_deadline("traversability", r)
    }

    /// The map a query reads and its provenance (see [`QueryMap`]), with
    /// the view of the robot's latest scan where the policy needs it.
    pub(crate) fn query_map<'q>(&self, q: &'q TravQuery) -> Result<QueryMap<'q>> {
        if !q.unknown().needs_view() {
            return self.query_map_only(q);
        }
        // an inline map has no robot: TravQuery refuses the pair
        let robot_id = match q.source() {
            Source::Fused(id) | Source::Latest(id) | Source::Region(id, _) => id.clone(),
            Source::Inline(_) => String::new(),
        };
        let (mut m, view) = self.read_with_view(
            &robot_id,
            || self.query_map_only(q),
            |m| {
                let frame = match q.source() {
                    Source::Latest(_) => m.map_from_grid,
                    _ => Isometry3::identity(), // fused and region cells are in the map frame
                };
                (m.map.grid(), frame, m.sequence)
            },
        )?;
        m.in_view = Some(view);
        Ok(m)
    }

    /// A robot's map read with `read` and, per cell of it, whether the
    /// floor lay in view of the scan that made it ([`Self::floor_in_view`]);
    /// `frame` gives the map's grid, the pose of its cell centres in the
    /// map frame and its sequence. A scan fused between the two reads (each
    /// under the robot's lock) moves the robot on, so the map is read again,
    /// at most [`VIEW_ATTEMPTS`] times (at 10 Hz a read of a few ms rarely
    /// meets one).
    pub(crate) fn read_with_view<T>(
        &self,
        robot_id: &str,
        read: impl Fn() -> Result<T>,
        frame: impl Fn(&T) -> (crate::core::grid::GridSpec, Isometry3<f64>, u64),
    ) -> Result<(T, Vec<bool>)> {
        for _ in 0..VIEW_ATTEMPTS {
            let m = read()?;
            let (grid, map_from_grid, sequence) = frame(&m);
            let (view, seen_at) = self.floor_in_view(robot_id, &grid, &map_from_grid)?;
            if seen_at == sequence {
                return Ok((m, view));
            }
        }
        Err(Error::Aborted {
            what: format!(
                "the in_view map of robot `{robot_id}`: a new scan was fused during each of \
                 {VIEW_ATTEMPTS} reads of its map and view; ask again"
            ),
        })
    }

    /// Per cell of `grid` (its centres mapped into the map frame by
    /// `map_from_grid`): whether the floor lies in view of `robot_id`'s
    /// latest scan (`crate::core::sensor_view::floor_in_view`, with the
    /// robot's configured `sensor_view`), and the robot's map sequence that
    /// scan made. Refused for a robot without one, not found before its
    /// first scan (a restored map has none).
    pub(crate) fn floor_in_view(
        &self,
        robot_id: &str,
        grid: &crate::core::grid::GridSpec,
        map_from_grid: &Isometry3<f64>,
    ) -> Result<(Vec<bool>, u64)> {
        let view = self.config.robot_setup(robot_id).sensor_view.ok_or_else(|| {
            Error::invalid(
                "unknown",
                format!(
                    "`in_view` needs robot `{robot_id}`'s lidar: set sensor_view = {{ lowest_beam_deg = .., \
                     height_above_ground_m = .. }} in [robots.{robot_id}] or [robot_defaults]"
                ),
            )
        })?;
        let robot = self.robot(robot_id)?;
        let s = robot.lock()?;
        let latest = s.latest.as_ref().ok_or_else(|| Error::NotFound {
            what: format!("a scan of robot `{robot_id}` since the service started (the in_view policy reads the latest)"),
        })?;
        let view = crate::core::sensor_view::floor_in_view(
            grid,
            map_from_grid,
            &s.map_from_sensor,
            &latest.prediction.map.grid(),
            &latest.map_from_g,
            &view,
        );
        Ok((view, s.sequence))
    }

    fn query_map_only<'q>(&self, q: &'q TravQuery) -> Result<QueryMap<'q>> {
        q.deadline().check("the traversability query")?;
        Ok(match q.source() {
            Source::Inline(map) => QueryMap {
                measured: query::measured_of_inline(map).to_vec(),
                map: std::borrow::Cow::Borrowed(&**map),
                robot_id: String::new(),
                stamp_ns: 0,
                sequence: 0,
                age_ms: 0.0,
                map_from_grid: Isometry3::identity(),
                in_view: None,
            },
            Source::Fused(id) => {
                let s = self.fused_map(id)?;
                let c = s.map.grid().centre_xy_m();
                QueryMap {
                    measured: s.measured_within(q.unknown_horizon_s()),
                    map: std::borrow::Cow::Owned(s.map),
                    robot_id: s.robot_id,
                    stamp_ns: s.stamp_ns,
                    sequence: s.sequence,
                    age_ms: s.age_ms,
                    map_from_grid: Isometry3::translation(c[0], c[1], 0.0),
                    in_view: None,
                }
            }
            Source::Region(id, spec) => {
                let r = self.region(id, spec)?;
                let c = r.map.grid().centre_xy_m();
                QueryMap {
                    // a region reaches past the window into tiles mapped
                    // long ago: a cell is measured when it ever had points
                    // (the unknown horizon does not apply)
                    measured: r.map.observed().to_vec(),
                    map: std::borrow::Cow::Owned(r.map),
                    robot_id: r.robot_id,
                    stamp_ns: r.stamp_ns,
                    sequence: r.sequence,
                    age_ms: 0.0,
                    map_from_grid: Isometry3::translation(c[0], c[1], 0.0),
                    in_view: None,
                }
            }
            Source::Latest(id) => {
                let robot = self.robot(id)?;
                let s = robot.lock()?;
                let latest = s.latest.as_ref().ok_or_else(|| Error::NotFound {
                    what: format!("a prediction of robot `{id}` (no scan fused yet)"),
                })?;
                let age_ms = s
                    .updated_at
                    .map_or(0.0, |t| t.elapsed().as_secs_f64() * 1e3);
                let map = latest.prediction.map.clone();
                let map_from_grid = latest.map_from_g;
                let (stamp_ns, sequence) = (s.stamp_ns, s.sequence);
                drop(s);
                QueryMap {
                    // the scan's own cells with points: the prediction is
                    // one scan, stamped at the map's stamp, so the horizon
                    // holds it
                    measured: map.observed().to_vec(),
                    map: std::borrow::Cow::Owned(map),
                    robot_id: id.clone(),
                    stamp_ns,
                    sequence,
                    age_ms,
                    map_from_grid,
                    in_view: None,
                }
            }
        })
    }

    fn traversability_inner(&self, q: &TravQuery) -> Result<TravResult> {
        let Source::Fused(id) = q.source() else {
            return self.traversability_computed(q);
        };
        // the Zenoh publisher and a planner often ask the same of the same
        // map; a query already past its deadline is refused all the same
        q.deadline().check("the traversability query")?;
        let robot = self.robot(id)?;
        if let Some(hit) = robot.cached_answer(q) {
            self.metrics.cost_map_cache_hits.inc();
            return Ok(hit);
        }
        let r = self.traversability_computed(q)?;
        robot.keep_answer(q, &r);
        Ok(r)
    }

    fn traversability_computed(&self, q: &TravQuery) -> Result<TravResult> {
        let t = Instant::now();
        let m = self.query_map(q)?;
        let map = &*m.map;
        check_query_radius(q, &map.grid(), &self.config.limits)?;
        let e = query::evaluate(
            map,
            &m.measured,
            m.in_view.as_deref(),
            q,
            self.trav_calibration.as_ref(),
        )?;
        let traversability_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("traversability", traversability_ms);
        Ok(TravResult {
            grid: map.grid(),
            cells: e.cells,
            profile: q.profile().clone(),
            method: q.method(),
            risk_tolerance: q.risk_tolerance(),
            ros_layout: q.ros_layout(),
            unknown: q.unknown(),
            unknown_horizon_s: q.unknown_horizon_s(),
            unknown_cells: e.unknown_cells,
            unmeasured_cells: e.unmeasured_cells,
            source: q.source().kind(),
            robot_id: m.robot_id,
            stamp_ns: m.stamp_ns,
            sequence: m.sequence,
            age_ms: m.age_ms,
            map_from_grid: m.map_from_grid,
            traversability_ms,
        })
    }

    /// Marks the service as shutting down: open streams end.
    pub fn begin_shutdown(&self) {
        self.stopping.send_replace(true);
    }

    /// Resolves once shutdown has begun.
    pub fn stopped(&self) -> impl std::future::Future<Output = ()> + Send + 'static {
        let mut rx = self.stopping.subscribe();
        async move {
            let _ = rx.wait_for(|s| *s).await;
        }
    }

    /// The budget of request body bytes in flight
    /// (`server.max_request_bytes_in_flight`), one permit per byte.
    pub fn request_bytes(&self) -> &Arc<tokio::sync::Semaphore> {
        &self.request_bytes
    }

    /// A place for one more cost-map subscription, held while its stream
    /// lives, or RESOURCE_EXHAUSTED past `server.max_subscriptions`.
    pub fn subscription_slot(&self) -> Result<tokio::sync::OwnedSemaphorePermit> {
        self.subscriptions
            .clone()
            .try_acquire_owned()
            .map_err(|_| Error::ResourceExhausted {
                what: format!(
                    "{} cost-map subscriptions are open (server.max_subscriptions); close one or retry later",
                    self.config.server.max_subscriptions
                ),
            })
    }

    /// Update notifications of a robot's fused map (the sequence number).
    pub fn subscribe(&self, robot_id: &str) -> Result<tokio::sync::watch::Receiver<u64>> {
        Ok(self.robot(robot_id)?.updates.subscribe())
    }
}

/// The map a query reads: borrowed for an inline map, a copy of a robot's.
pub(crate) struct QueryMap<'q> {
    /// The features.
    pub map: std::borrow::Cow<'q, crate::core::feature_map::FeatureMap>,
    /// Per cell (grid order): measured, i.e. costed from its values whatever
    /// the unknown-cell policy (query.rs, "Measured and unknown cells").
    pub measured: Vec<bool>,
    /// The robot, for robot sources.
    pub robot_id: String,
    /// Stamp of its latest cloud (0 for inline maps).
    pub stamp_ns: u64,
    /// Its update sequence number (0 for inline maps).
    pub sequence: u64,
    /// Its age, ms (0 for inline maps).
    pub age_ms: f64,
    /// Pose of the grid (fused: map frame; latest: map_from_G).
    pub map_from_grid: Isometry3<f64>,
    /// Per cell (grid order): the floor is in view of the robot's latest
    /// scan; only for the `in_view` policy.
    pub in_view: Option<Vec<bool>>,
}

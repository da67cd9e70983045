//! The service layer shared by every front-end (gRPC, HTTP, Zenoh, CLI).
//!
//! It holds the model, one [`Robot`] pipeline per robot and the metrics.
//! Each robot has its own worker task and a queue of one: a new scan replaces
//! a waiting one (counted as dropped), so a slow robot never delays another
//! and nobody works on stale data. Inference itself is shared: scans of all
//! robots run through the one ONNX session in turn.
//!
//! Blocking work (inference, fusion, traversability) runs on tokio's blocking
//! pool; the front-ends stay responsive.

pub mod checkpoint;
pub mod cloud;
pub mod intake;
pub mod metrics;
pub mod query;
pub mod robot;
pub mod ros_out;
pub mod self_filter;

use crate::config::{LimitsConfig, ValidConfig};
use crate::core::frames::{level_from_sensor, world_from_gravity_aligned};
use crate::core::fusion::{FusedMap, Rays, ScanUpdate};
use crate::core::grid::GridSpec;
use crate::core::pose_covariance::PoseCovariance;
use crate::error::{Error, Result};
use crate::model::{Model, Prediction};
use cloud::ValidatedCloud;
use metrics::Metrics;
use nalgebra::Isometry3;
use query::{Source, TravQuery, TravResult};
use robot::{FusedSnapshot, IngestOutcome, Job, Latest, PoseSample, Robot};
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Instant;

/// Robots announced at once before the Zenoh publisher falls behind (it then
/// re-reads the list).
const NEW_ROBOTS_CHANNEL: usize = 256;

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
    model: Arc<Model>,
    config: ValidConfig,
    fused_grid: GridSpec,
    robots: RwLock<BTreeMap<String, Arc<Robot>>>,
    /// Announces each robot's id when it is first admitted.
    new_robots: tokio::sync::broadcast::Sender<String>,
    /// Metrics of every front-end and pipeline.
    pub metrics: Arc<Metrics>,
    /// Checkpoints of the fused maps (`state.dir`; `None`: off).
    checkpointer: Option<checkpoint::Checkpointer>,
    /// Set once shutdown begins (open streams end on it).
    stopping: tokio::sync::watch::Sender<bool>,
    /// Open cost-map subscriptions (`server.max_subscriptions`).
    subscriptions: Arc<tokio::sync::Semaphore>,
    /// The gRPC and HTTP front-ends' tokens (`[auth]`), loaded once here.
    auth: crate::api::auth::Gate,
}

impl Service {
    /// A service over a loaded model.
    pub fn new(model: Arc<Model>, config: ValidConfig) -> Result<Arc<Self>> {
        let fused_grid = config.fusion.grid()?;
        let max_subscriptions = config.server.max_subscriptions;
        let auth = crate::api::auth::Gate::from_config(&config.auth)?;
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
            auth,
            checkpointer,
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

    /// The configuration.
    pub fn config(&self) -> &crate::config::Config {
        &self.config
    }

    /// The token table the gRPC and HTTP front-ends check calls against.
    pub fn auth(&self) -> &crate::api::auth::Gate {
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
    fn count_deadline<T>(&self, stage: &str, r: Result<T>) -> Result<T> {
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
    fn predict_at(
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

    /// The robot, created (with its worker) on first contact.
    pub fn robot_or_create(self: &Arc<Self>, id: &str) -> Result<Arc<Robot>> {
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
        if robots.len() >= self.config.limits.max_robots {
            self.expire_idle(&mut robots);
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
        let robot = Arc::new(Robot::new(id, map, self.intake()));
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
                self.metrics.forget_robot(&id);
                if let Some(cp) = &self.checkpointer {
                    cp.forget(&id);
                }
                tracing::info!(robot = %id, "robot slot expired (idle)");
            }
        }
    }

    fn spawn_worker(self: &Arc<Self>, robot: Arc<Robot>) {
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

    /// Queues a robot's scan (validated at the boundary). The returned
    /// receiver yields the outcome once fused (or `Aborted` if superseded).
    pub fn ingest(
        self: &Arc<Self>,
        robot_id: &str,
        cloud: ValidatedCloud,
    ) -> Result<tokio::sync::oneshot::Receiver<Result<IngestOutcome>>> {
        let robot = self.robot_or_create(robot_id)?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        let dropped = robot.enqueue(Job {
            cloud,
            reply: Some(tx),
        })?;
        if dropped {
            self.metrics
                .scans_dropped
                .get_or_create(&metrics::robot(robot_id))
                .inc();
        }
        self.metrics
            .queue_depth
            .get_or_create(&metrics::robot(robot_id))
            .set(robot.queued() as i64);
        Ok(rx)
    }

    /// A new robot's intake: `limits.max_scans_per_s`.
    fn intake(&self) -> intake::Intake {
        intake::Intake::new(self.config.limits.max_scans_per_s)
    }

    /// Counts `lost` scans of `robot_id` in `unrealnet_scans_lost_in_transport_total`.
    fn count_lost(&self, robot_id: &str, gap: intake::Gap) {
        if gap.lost > 0 {
            self.metrics
                .scans_lost_in_transport
                .get_or_create(&metrics::robot(robot_id))
                .inc_by(gap.lost);
        }
        if gap.restart {
            self.metrics
                .sequence_restarts
                .get_or_create(&metrics::robot(robot_id))
                .inc();
        }
    }

    /// Admits one scan message of `robot_id` before any work is spent on it:
    /// refused with [`Error::RateLimited`] (and counted) past the robot's
    /// `limits.max_scans_per_s`. `sequence` (the sender's counter, 0 = none)
    /// makes gaps visible as `scans_lost_in_transport`. Robots not yet
    /// admitted pass (admission itself is bounded by `limits.max_robots`).
    pub fn admit_scan(&self, robot_id: &str, sequence: u64) -> Result<()> {
        let Ok(robot) = self.robot(robot_id) else {
            return Ok(());
        };
        let mut intake = robot.intake();
        // a refused scan still arrived: it is no gap
        let max_gap = self.config.limits.max_sequence_gap;
        self.count_lost(robot_id, intake.gaps.note(sequence, max_gap));
        if !intake.bucket.take_at(Instant::now()) {
            intake.rate_limited += 1;
            drop(intake);
            self.metrics
                .rate_limited
                .get_or_create(&metrics::robot(robot_id))
                .inc();
            return Err(Error::RateLimited {
                what: format!(
                    "robot `{robot_id}` sends more than {} scans/s (limits.max_scans_per_s); this scan was refused",
                    self.config.limits.max_scans_per_s
                ),
            });
        }
        drop(intake);
        Ok(())
    }

    /// Notes the stamp of an admitted robot's cloud that carries no sequence
    /// number (ROS 2): gaps of whole periods count as scans lost in
    /// transport ([`intake::StampGaps`]).
    pub fn note_stamp(&self, robot_id: &str, stamp_ns: u64) {
        let Ok(robot) = self.robot(robot_id) else {
            return;
        };
        let gap = {
            let mut intake = robot.intake();
            let gap = intake
                .stamp_gaps
                .note(stamp_ns, self.config.limits.max_sequence_gap);
            // one total per robot, whichever way the gap was seen
            intake.gaps.record(gap);
            gap
        };
        self.count_lost(robot_id, gap);
    }

    /// Records a robot's pose message (no covariance).
    pub fn record_pose(
        self: &Arc<Self>,
        robot_id: &str,
        stamp_ns: u64,
        map_from_sensor: Isometry3<f64>,
    ) -> Result<()> {
        self.record_pose_with_covariance(robot_id, stamp_ns, map_from_sensor, None)
    }

    /// Records a robot's pose message with the pose's covariance, if it
    /// carried one (checked at the boundary; clouds that take this pose take
    /// it too, see [`Robot::pose_at`]).
    pub fn record_pose_with_covariance(
        self: &Arc<Self>,
        robot_id: &str,
        stamp_ns: u64,
        map_from_sensor: Isometry3<f64>,
        covariance: Option<PoseCovariance>,
    ) -> Result<()> {
        check_pose(Some(&map_from_sensor), &self.config.limits)?;
        self.robot_or_create(robot_id)?.record_pose(PoseSample {
            stamp_ns,
            map_from_body: map_from_sensor,
            covariance,
        })
    }

    /// Records a ROS odometry (or pose) message of the robot's base:
    /// `map_from_base` at `stamp_ns`, with its covariance if it carried one
    /// (read by the ROS conventions at the boundary,
    /// [`crate::ros::odometry::pose_covariance`]); `base_frame` (the
    /// odometry's `child_frame_id`; `None` for a PoseStamped or
    /// PoseWithCovarianceStamped) becomes the frame that clouds' transforms
    /// are looked up from.
    pub fn record_base_pose(
        self: &Arc<Self>,
        robot_id: &str,
        stamp_ns: u64,
        map_from_base: Isometry3<f64>,
        covariance: Option<PoseCovariance>,
        base_frame: Option<&str>,
    ) -> Result<()> {
        check_pose(Some(&map_from_base), &self.config.limits)?;
        let robot = self.robot_or_create(robot_id)?;
        if let Some(frame) = base_frame.map(crate::ros::tf::normalize_frame_id)
            && !frame.is_empty()
        {
            crate::config::check_frame_id("Odometry.child_frame_id", frame)?;
            let mut frames = robot.frames();
            if frames.base_frame.as_deref() != Some(frame) {
                frames.base_frame = Some(frame.to_string());
            }
        }
        robot.record_pose(PoseSample {
            stamp_ns,
            map_from_body: map_from_base,
            covariance,
        })
    }

    /// Records the transforms of a robot's `tf2_msgs/msg/TFMessage` (from
    /// its /tf_static or /tf) in its frame tree, all or none: a message with
    /// one refused transform (a cycle, a bad frame id, the frame limit)
    /// leaves the tree as it was, and the error names that transform.
    pub fn record_transforms(
        self: &Arc<Self>,
        robot_id: &str,
        transforms: &[crate::ros::tf::TransformStamped],
    ) -> Result<()> {
        let robot = self.robot_or_create(robot_id)?;
        let mut frames = robot.frames();
        // At most MAX_FRAMES frames: the copy is small.
        let mut next = frames.tree.clone();
        for t in transforms {
            next.insert(t)?;
        }
        frames.tree = next;
        Ok(())
    }

    /// The mount of the sensor whose cloud is in `cloud_frame`, for
    /// `robot_id`: `base_from_sensor`, with B the robot's base frame (its
    /// latest odometry's `child_frame_id`, else the configured `base_frame`):
    ///
    /// 1. identity when the cloud is in B (or names no frame);
    /// 2. the chain B .. cloud frame in the robot's /tf_static and /tf;
    /// 3. the configured `base_from_sensor` when its `sensor_frame` is the
    ///    cloud's frame or unset;
    /// 4. identity when no base frame is known at all (no odometry, none
    ///    configured: the cloud is taken as the robot's pose frame);
    /// 5. otherwise an error naming both frames, counted in
    ///    `unrealnet_ros_unknown_frame_total`.
    pub fn base_from_sensor(&self, robot_id: &str, cloud_frame: &str) -> Result<Isometry3<f64>> {
        let cloud_frame = crate::ros::tf::normalize_frame_id(cloud_frame);
        let setup = self.config.robot_setup(robot_id);
        let robot = self.robot(robot_id).ok();
        let (base, from_tree) = match &robot {
            Some(r) => {
                let frames = r.frames();
                let base = frames.base_frame.clone().or(setup.base_frame.clone());
                let found = base
                    .as_deref()
                    .filter(|b| !cloud_frame.is_empty() && *b != cloud_frame)
                    .and_then(|b| frames.tree.lookup(b, cloud_frame).ok());
                (base, found)
            }
            None => (setup.base_frame.clone(), None),
        };
        let Some(base) = base else {
            return Ok(setup
                .base_from_sensor
                .filter(|_| {
                    setup
                        .sensor_frame
                        .as_deref()
                        .is_none_or(|f| f == cloud_frame)
                })
                .unwrap_or_else(Isometry3::identity));
        };
        if cloud_frame.is_empty() || cloud_frame == base {
            return Ok(Isometry3::identity());
        }
        if let Some(t) = from_tree {
            return Ok(t);
        }
        if let Some(m) = setup.base_from_sensor
            && setup
                .sensor_frame
                .as_deref()
                .is_none_or(|f| f == cloud_frame)
        {
            return Ok(m);
        }
        if robot.is_some() {
            self.metrics
                .ros_unknown_frame
                .get_or_create(&metrics::robot(robot_id))
                .inc();
        }
        let known: Vec<String> = robot
            .map(|r| {
                r.frames()
                    .tree
                    .frames()
                    .into_iter()
                    .map(String::from)
                    .collect()
            })
            .unwrap_or_default();
        Err(Error::invalid(
            "PointCloud2.header.frame_id",
            format!(
                "robot `{robot_id}`: no transform from its base frame `{base}` to the cloud's frame `{cloud_frame}`: \
                 none on its /tf_static or /tf (frames known: {}) and no [robots.{robot_id}] or [robot_defaults] \
                 base_from_sensor{}",
                if known.is_empty() {
                    "none".to_string()
                } else {
                    known.join(", ")
                },
                setup
                    .sensor_frame
                    .map(|f| format!(" for it (the configured mount is for `{f}`)"))
                    .unwrap_or_default()
            ),
        ))
    }

    /// Counts a refused message against a robot (created if new and valid,
    /// so a robot whose every message is refused is listed with its last
    /// error; such slots expire like any idle robot's).
    pub fn record_rejection(self: &Arc<Self>, robot_id: &str, e: &Error) {
        if let Ok(robot) = self.robot_or_create(robot_id) {
            self.reject(&robot, e);
        }
    }

    fn reject(&self, robot: &Robot, e: &Error) {
        self.metrics
            .scans_rejected
            .get_or_create(&metrics::robot(&robot.id))
            .inc();
        if let Ok(mut s) = robot.lock() {
            s.scans_rejected += 1;
            s.last_error = e.to_string();
        }
    }

    /// Runs one scan through predict and fuse (blocking).
    fn process(&self, robot: &Robot, job: Job) -> Result<IngestOutcome> {
        let _span = tracing::info_span!("scan", robot = %robot.id).entered();
        let result = self.process_inner(robot, job);
        match &result {
            Ok(o) => tracing::debug!(sequence = o.sequence, cells = o.cells_updated, "fused"),
            Err(e) => {
                tracing::debug!("scan refused: {e}");
                self.reject(robot, e);
            }
        }
        result
    }

    /// Predict, then fuse. The robot's lock is taken once, for the fusion
    /// and its bookkeeping (and once more before inference only when the
    /// cloud came without a pose and one is looked up in the history).
    ///
    /// Pose uncertainty: the covariance of the pose the cloud came with, or
    /// of the pose messages it was matched to, goes to the fusion with the
    /// position of the pose it is of (`ScanUpdate::sensor_xy_m`). A ROS
    /// odometry covariance is of the base, while the cloud's pose is
    /// `map_from_base * base_from_sensor`; to first order the sensor's pose
    /// has the base's rotation error (about the map's fixed axes) and a
    /// position error of the base's plus the rotation error times the lever
    /// arm, so a cell's height error from the sensor's covariance at its
    /// offset from the sensor equals the base's covariance at its offset
    /// from the base (`δz = δt_z + (δθ × r)_z`, `r` from the base, the
    /// lever arm included). The base covariance is therefore passed as is,
    /// with the base's position.
    fn process_inner(&self, robot: &Robot, job: Job) -> Result<IngestOutcome> {
        let t_all = Instant::now();
        let cloud = &job.cloud;
        let (pose, pose_covariance, covariance_origin) = match cloud.map_from_sensor() {
            Some(p) => (*p, cloud.map_from_sensor_covariance().copied(), *p),
            None => {
                let (map_from_base, covariance) = Robot::pose_at(
                    &*robot.lock()?,
                    &robot.id,
                    cloud.stamp_ns(),
                    self.config.fusion.max_pose_age_ms,
                )?;
                (
                    map_from_base * cloud.base_from_sensor(),
                    covariance,
                    map_from_base,
                )
            }
        };
        let points = self.self_filter(&robot.id, cloud)?;
        let prediction = self.predict_at(&points, Some(&pose))?;
        let (preprocess_ms, inference_ms) = (prediction.preprocess_ms, prediction.inference_ms);
        let map_from_g = world_from_gravity_aligned(&pose);
        let t = Instant::now();
        let (sequence, cells_updated, fusion_ms, total_ms) = {
            let mut s = robot.lock()?;
            let stats = s.fused.fuse(&ScanUpdate {
                prediction: &prediction.map,
                world_from_grid: map_from_g,
                stamp_ns: cloud.stamp_ns(),
                rays: Some(Rays {
                    world_from_sensor: pose,
                    points_sensor_m: &points,
                }),
                pose_covariance,
                sensor_xy_m: Some([
                    covariance_origin.translation.x,
                    covariance_origin.translation.y,
                ]),
            })?;
            s.sequence += 1;
            s.scans_fused += 1;
            s.stamp_ns = cloud.stamp_ns();
            s.map_from_sensor = pose;
            s.updated_at = Some(Instant::now());
            s.latest = Some(Latest {
                prediction,
                map_from_g,
            });
            let fusion_ms = t.elapsed().as_secs_f64() * 1e3;
            let total_ms = t_all.elapsed().as_secs_f64() * 1e3;
            s.last_pipeline_ms = total_ms;
            (s.sequence, stats.cells_updated, fusion_ms, total_ms)
        };
        self.metrics.observe_ms("fusion", fusion_ms);
        self.metrics.observe_ms("total", total_ms);
        self.metrics
            .scans_fused
            .get_or_create(&metrics::robot(&robot.id))
            .inc();
        robot.updates.send_replace(sequence);
        Ok(IngestOutcome {
            sequence,
            cells_updated,
            preprocess_ms,
            inference_ms,
            fusion_ms,
        })
    }

    /// The points of `cloud` outside `robot_id`'s self filter (all of them
    /// when it has none), counted in `unrealnet_self_filtered_points_total`;
    /// refused when none are left. The boxes are in the robot's base frame:
    /// a ROS 2 cloud's resolved mount takes its points there, a protobuf
    /// cloud's the robot's configured `base_from_sensor` (identity if none;
    /// see [`self_filter`]).
    fn self_filter<'a>(
        &self,
        robot_id: &str,
        cloud: &'a ValidatedCloud,
    ) -> Result<std::borrow::Cow<'a, [[f32; 3]]>> {
        let setup = self.config.robot_setup(robot_id);
        if setup.self_filter.is_empty() {
            return Ok(std::borrow::Cow::Borrowed(cloud.points()));
        }
        let base_from_sensor = cloud
            .resolved_base_from_sensor()
            .copied()
            .or(setup.base_from_sensor)
            .unwrap_or_else(Isometry3::identity);
        let own = self
            .config
            .robots
            .get(robot_id)
            .is_some_and(|r| r.self_filter.is_some());
        let field = if own {
            format!("robots.{robot_id}.self_filter")
        } else {
            "robot_defaults.self_filter".to_string()
        };
        let filtered = self_filter::apply(
            cloud.points(),
            &setup.self_filter,
            &base_from_sensor,
            &field,
        )?;
        if filtered.removed > 0 {
            self.metrics
                .self_filtered_points
                .get_or_create(&metrics::robot(robot_id))
                .inc_by(filtered.removed as u64);
        }
        Ok(filtered.points)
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

    fn traversability_inner(&self, q: &TravQuery) -> Result<TravResult> {
        let t = Instant::now();
        q.deadline().check("the traversability query")?;
        let fetched;
        // per cell (grid order): measured, i.e. costed from its values
        // whatever the unknown-cell policy (query.rs, "Measured and unknown
        // cells")
        let measured: std::borrow::Cow<'_, [bool]>;
        let (map, robot_id, stamp_ns, sequence, age_ms, map_from_grid) = match q.source() {
            Source::Inline(map) => {
                measured = query::measured_of_inline(map).into();
                (&**map, String::new(), 0, 0, 0.0, Isometry3::identity())
            }
            Source::Fused(id) => {
                let s = self.fused_map(id)?;
                let c = s.map.grid.centre_xy_m;
                measured = s.measured_within(q.unknown_horizon_s()).into();
                fetched = s.map;
                (
                    &fetched,
                    s.robot_id,
                    s.stamp_ns,
                    s.sequence,
                    s.age_ms,
                    Isometry3::translation(c[0], c[1], 0.0),
                )
            }
            Source::Latest(id) => {
                let robot = self.robot(id)?;
                let s = robot.lock()?;
                let latest = s.latest.as_ref().ok_or_else(|| Error::NotFound {
                    what: format!("a prediction of robot `{id}` (no scan fused yet)"),
                })?;
                let age = s
                    .updated_at
                    .map_or(0.0, |t| t.elapsed().as_secs_f64() * 1e3);
                let stamp_sequence = (s.stamp_ns, s.sequence);
                let map_from_g = latest.map_from_g;
                fetched = latest.prediction.map.clone();
                drop(s);
                // the scan's own cells with points: the prediction is one
                // scan, stamped at the map's stamp, so the horizon holds it
                measured = fetched.observed.as_slice().into();
                (
                    &fetched,
                    id.clone(),
                    stamp_sequence.0,
                    stamp_sequence.1,
                    age,
                    map_from_g,
                )
            }
        };
        check_query_radius(q, &map.grid, &self.config.limits)?;
        let e = query::evaluate(map, &measured, q)?;
        let traversability_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("traversability", traversability_ms);
        Ok(TravResult {
            grid: map.grid,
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
            robot_id,
            stamp_ns,
            sequence,
            age_ms,
            map_from_grid,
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

/// Largest distance of a pose's quaternion norm from 1 that is accepted.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Refuses a pose (`map_from_sensor`) with non-finite values, a rotation that
/// is not a unit quaternion, or a position outside the world box
/// (`limits.world_box_m` on x and y, `limits.world_box_z_m` on z). Every pose
/// that enters the service (clouds, pose messages, predictions) passes here.
pub fn check_pose(p: Option<&Isometry3<f64>>, limits: &LimitsConfig) -> Result<()> {
    let Some(p) = p else { return Ok(()) };
    let field = "map_from_sensor";
    if !p
        .translation
        .vector
        .iter()
        .chain(p.rotation.coords.iter())
        .all(|v| v.is_finite())
    {
        return Err(Error::invalid(field, "has NaN or infinite values"));
    }
    let norm = p.rotation.coords.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::invalid(
            field,
            format!(
                "rotation quaternion has norm {norm:.6}, expected 1 within {QUATERNION_NORM_TOLERANCE}"
            ),
        ));
    }
    let t = p.translation.vector;
    for (axis, v, half, key) in [
        ("x", t.x, limits.world_box_m, "world_box_m"),
        ("y", t.y, limits.world_box_m, "world_box_m"),
        ("z", t.z, limits.world_box_z_m, "world_box_z_m"),
    ] {
        if v.abs() > half {
            return Err(Error::invalid(
                format!("{field}.{axis}_m"),
                format!(
                    "{v:e} m is outside the world box of +-{half} m (limits.{key}); a pose that far out is a bug or an attack, not a robot"
                ),
            ));
        }
    }
    Ok(())
}

/// Refuses an inline map of more cells than `limits.max_inline_map_cells`
/// (run before anything of that size is allocated).
pub fn check_inline_cells(cells: usize, field: &str, limits: &LimitsConfig) -> Result<()> {
    if cells > limits.max_inline_map_cells {
        return Err(Error::ResourceExhausted {
            what: format!(
                "`{field}` declares a grid of {cells} cells, over the limit of {} cells (limits.max_inline_map_cells)",
                limits.max_inline_map_cells
            ),
        });
    }
    Ok(())
}

/// [`check_inscribed_radius`] for a query whose answer is inflated (Nav2
/// and occupancy encodings), on the grid it will be answered on.
fn check_query_radius(q: &TravQuery, grid: &GridSpec, limits: &LimitsConfig) -> Result<()> {
    if q.encoding() == query::Encoding::Probability {
        return Ok(());
    }
    let profile = q.profile();
    check_inscribed_radius(profile.inscribed_radius_m(), profile.name(), grid, limits)
}

/// Refuses an inscribed radius of more than `limits.max_inscribed_radius_cells`
/// cells of `grid` (the inflation's work grows with the radius in cells).
pub fn check_inscribed_radius(
    radius_m: Option<f64>,
    profile: &str,
    grid: &GridSpec,
    limits: &LimitsConfig,
) -> Result<()> {
    let Some(r) = radius_m else { return Ok(()) };
    let cells = r / grid.cell_size_m;
    let max = limits.max_inscribed_radius_cells;
    if cells.is_nan() || cells > max as f64 {
        return Err(Error::invalid(
            "inscribed_radius_m",
            format!(
                "{r} m (profile `{profile}`) is {cells:.0} cells of {} m on the queried map, over the limit of {max} cells (limits.max_inscribed_radius_cells)",
                grid.cell_size_m
            ),
        ));
    }
    Ok(())
}

/// Builds a pose from `[x, y, z]` and a quaternion `[qx, qy, qz, qw]`,
/// refusing non-finite values and quaternions far from unit length.
pub fn pose_from_parts(field: &str, t: [f64; 3], q: [f64; 4]) -> Result<Isometry3<f64>> {
    if !t.iter().chain(q.iter()).all(|v| v.is_finite()) {
        return Err(Error::invalid(field, "has NaN or infinite values"));
    }
    let quat = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
    let norm = quat.norm();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(Error::invalid(
            field,
            format!("rotation quaternion has norm {norm:.6}, expected 1 (qx, qy, qz, qw)"),
        ));
    }
    Ok(Isometry3::from_parts(
        nalgebra::Translation3::new(t[0], t[1], t[2]),
        nalgebra::UnitQuaternion::from_quaternion(quat),
    ))
}

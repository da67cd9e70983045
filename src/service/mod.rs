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

pub mod cloud;
pub mod metrics;
pub mod query;
pub mod robot;

use crate::config::{Config, LimitsConfig};
use crate::core::frames::{level_from_sensor, world_from_gravity_aligned};
use crate::core::fusion::FusedMap;
use crate::core::grid::GridSpec;
use crate::error::{Error, Result};
use crate::model::{Model, Prediction};
use metrics::Metrics;
use nalgebra::Isometry3;
use query::{Source, TravQuery, TravResult};
use robot::{FusedSnapshot, IngestOutcome, Job, Latest, Robot};
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Instant;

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
    config: Config,
    fused_grid: GridSpec,
    robots: RwLock<BTreeMap<String, Arc<Robot>>>,
    /// Metrics of every front-end and pipeline.
    pub metrics: Metrics,
}

impl Service {
    /// A service over a loaded model; `config` must have been validated.
    pub fn new(model: Arc<Model>, config: Config) -> Result<Arc<Self>> {
        config.validate()?;
        let fused_grid = config.fusion.grid()?;
        Ok(Arc::new(Service {
            model,
            config,
            fused_grid,
            robots: RwLock::new(BTreeMap::new()),
            metrics: Metrics::default(),
        }))
    }

    /// Loads the configured model and builds the service.
    pub fn from_config(config: Config) -> Result<Arc<Self>> {
        config.validate()?;
        let path = config.resolve_model_path()?;
        let model = Model::load(
            &path,
            &crate::core::grid::GridSpec::default(),
            config.model.intra_threads,
        )?;
        Self::new(Arc::new(model), config)
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The grid of every robot's fused map (its centre follows the robot).
    pub fn fused_grid(&self) -> &GridSpec {
        &self.fused_grid
    }

    /// Validates a flat cloud from a front-end.
    pub fn points_from_flat(&self, xyz: &[f32], field: &str) -> Result<Vec<[f32; 3]>> {
        cloud::points_from_flat(xyz, field, self.config.limits.max_points)
    }

    /// Validates points from a front-end.
    pub fn check_points(&self, points: &[[f32; 3]], field: &str) -> Result<()> {
        cloud::check_points(points, field, self.config.limits.max_points)
    }

    /// Predicts the features of one cloud in the sensor frame; only roll and
    /// pitch of `map_from_sensor` are used (to level it into `G`). Blocking.
    pub fn predict(
        &self,
        points_sensor: &[[f32; 3]],
        map_from_sensor: Option<&Isometry3<f64>>,
    ) -> Result<Prediction> {
        self.check_points(points_sensor, "cloud")?;
        check_pose(map_from_sensor, &self.config.limits)?;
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
            return Err(Error::ResourceExhausted {
                what: format!(
                    "already tracking {} robots (limits.max_robots); `{id}` refused",
                    robots.len()
                ),
            });
        }
        let mut map = FusedMap::new(self.fused_grid)?;
        map.set_error_correlation(self.config.fusion.error_correlation)?;
        let robot = Arc::new(Robot::new(id, map));
        robots.insert(id.to_string(), robot.clone());
        drop(robots);
        self.spawn_worker(robot.clone());
        Ok(robot)
    }

    fn spawn_worker(self: &Arc<Self>, robot: Arc<Robot>) {
        let service = Arc::downgrade(self);
        tokio::spawn(async move {
            loop {
                robot.notify.notified().await;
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
                    if let Ok((outcome, Some(reply))) = reply_and_job {
                        let _ = reply.send(outcome);
                    }
                }
            }
        });
    }

    /// Queues a robot's scan (validated here, before queueing). The returned
    /// receiver yields the outcome once fused (or `Aborted` if superseded).
    pub fn ingest(
        self: &Arc<Self>,
        robot_id: &str,
        points: Vec<[f32; 3]>,
        stamp_ns: u64,
        map_from_sensor: Option<Isometry3<f64>>,
    ) -> Result<tokio::sync::oneshot::Receiver<Result<IngestOutcome>>> {
        let robot = self.robot_or_create(robot_id)?;
        if let Err(e) = self
            .check_points(&points, "cloud")
            .and_then(|_| check_pose(map_from_sensor.as_ref(), &self.config.limits))
        {
            self.reject(&robot, &e);
            return Err(e);
        }
        let (tx, rx) = tokio::sync::oneshot::channel();
        let dropped = robot.enqueue(Job {
            points,
            stamp_ns,
            map_from_sensor,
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

    /// Records a robot's pose message.
    pub fn record_pose(
        self: &Arc<Self>,
        robot_id: &str,
        stamp_ns: u64,
        map_from_sensor: Isometry3<f64>,
    ) -> Result<()> {
        check_pose(Some(&map_from_sensor), &self.config.limits)?;
        self.robot_or_create(robot_id)?
            .record_pose(stamp_ns, map_from_sensor)
    }

    /// Counts a refused message against a robot (created if new and valid).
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
        let result = self.process_inner(robot, job);
        if let Err(e) = &result {
            if let Error::Internal { stage, detail } = e {
                eprintln!(
                    "unrealnet: robot `{}`: internal error in {stage}: {detail}",
                    robot.id
                );
            }
            self.reject(robot, e);
        }
        result
    }

    fn process_inner(&self, robot: &Robot, job: Job) -> Result<IngestOutcome> {
        let t_all = Instant::now();
        let pose = match job.map_from_sensor {
            Some(p) => p,
            None => Robot::pose_at(
                &*robot.lock()?,
                &robot.id,
                job.stamp_ns,
                self.config.fusion.max_pose_age_ms,
            )?,
        };
        let prediction = self.predict(&job.points, Some(&pose))?;
        let map_from_g = world_from_gravity_aligned(&pose);
        let t = Instant::now();
        let (sequence, cells_updated) = {
            let mut s = robot.lock()?;
            let stats = s.fused.fuse(&prediction.map, &map_from_g)?;
            s.sequence += 1;
            s.scans_fused += 1;
            s.stamp_ns = job.stamp_ns;
            s.map_from_sensor = pose;
            s.updated_at = Some(Instant::now());
            let (pre, inf) = (prediction.preprocess_ms, prediction.inference_ms);
            s.latest = Some(Latest {
                prediction,
                map_from_g,
            });
            (s.sequence, (stats.cells_updated, pre, inf))
        };
        let fusion_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("fusion", fusion_ms);
        let total_ms = t_all.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("total", total_ms);
        if let Ok(mut s) = robot.lock() {
            s.last_pipeline_ms = total_ms;
        }
        self.metrics
            .scans_fused
            .get_or_create(&metrics::robot(&robot.id))
            .inc();
        robot.updates.send_replace(sequence);
        let (cells_updated, preprocess_ms, inference_ms) = cells_updated;
        Ok(IngestOutcome {
            sequence,
            cells_updated,
            preprocess_ms,
            inference_ms,
            fusion_ms,
        })
    }

    /// A robot's fused map.
    pub fn fused_map(&self, robot_id: &str) -> Result<FusedSnapshot> {
        self.robot(robot_id)?.snapshot()
    }

    /// All robots, by id.
    pub fn robots(&self) -> Result<Vec<RobotStatus>> {
        let robots: Vec<Arc<Robot>> = self
            .robots
            .read()
            .map_err(|_| Error::internal("robots", "lock poisoned"))?
            .values()
            .cloned()
            .collect();
        robots
            .iter()
            .map(|r| {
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
                })
            })
            .collect()
    }

    /// Answers a traversability query (blocking: runs the maths).
    pub fn traversability(&self, q: &TravQuery) -> Result<TravResult> {
        let t = Instant::now();
        let profile = q.limits.profile()?;
        if let Source::Inline(map) = &q.source {
            check_inline_cells(
                map.grid.cell_count(),
                "inline_map.grid.cells_per_side",
                &self.config.limits,
            )?;
        }
        let (map, robot_id, stamp_ns, sequence, age_ms, map_from_grid) = match &q.source {
            Source::Inline(map) => {
                map.validate()?;
                map.validate_values()?;
                (
                    (**map).clone(),
                    String::new(),
                    0,
                    0,
                    0.0,
                    Isometry3::identity(),
                )
            }
            Source::Fused(id) => {
                let s = self.fused_map(id)?;
                let c = s.map.grid.centre_xy_m;
                (
                    s.map,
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
                (
                    latest.prediction.map.clone(),
                    id.clone(),
                    s.stamp_ns,
                    s.sequence,
                    age,
                    latest.map_from_g,
                )
            }
        };
        if matches!(
            q.encoding,
            query::Encoding::Nav2 | query::Encoding::Occupancy
        ) {
            check_inscribed_radius(
                profile.inscribed_radius_m,
                &profile.name,
                &map.grid,
                &self.config.limits,
            )?;
        }
        let cells = query::evaluate(
            &map,
            &profile,
            q.method,
            q.risk_tolerance,
            q.encoding,
            q.ros_layout,
        )?;
        let traversability_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("traversability", traversability_ms);
        Ok(TravResult {
            grid: map.grid,
            cells,
            profile,
            method: q.method,
            risk_tolerance: q.risk_tolerance,
            ros_layout: q.ros_layout,
            source: q.source.kind(),
            robot_id,
            stamp_ns,
            sequence,
            age_ms,
            map_from_grid,
            traversability_ms,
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

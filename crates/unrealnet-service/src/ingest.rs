//! The scan door ([`Service::submit`]: admit, check, count a refusal,
//! queue) and the records of poses and transforms every front-end uses; the
//! robot worker's per-scan pipeline (predict, self filter, fuse).

use crate::cloud::ValidatedCloud;
use crate::core::frames::world_from_gravity_aligned;
use crate::core::fusion::{Rays, ScanUpdate};
use crate::core::pose_covariance::PoseCovariance;
use crate::error::{Error, Result};
use crate::robot::{IngestOutcome, Job, Latest, PoseSample, Robot};
use crate::sender::Sender;
use nalgebra::Isometry3;
use std::sync::Arc;
use std::time::Instant;

use crate::service::Service;
use crate::{check_pose, intake, metrics, self_filter};

impl Service {
    /// The one door of a scan, whichever front-end decoded it: admits it
    /// ([`Service::admit_scan`]: the robot's rate limit, and `sequence`, the
    /// sender's counter, 0 = none, for gaps), runs `check` (the front-end's
    /// conversion of its payload into a checked cloud, only once admitted),
    /// counts a refused scan against the robot, and queues the cloud
    /// ([`Service::ingest_from`]; a new robot is `sender`'s, within
    /// `limits.max_robots_per_source`). A scan over the rate limit is counted as
    /// rate-limited, not as a bad scan. The receiver yields the outcome once
    /// fused; a front-end that does not answer drops it.
    pub fn submit(
        self: &Arc<Self>,
        robot_id: &str,
        sender: &Sender,
        sequence: u64,
        check: impl FnOnce() -> Result<ValidatedCloud>,
    ) -> Result<tokio::sync::oneshot::Receiver<Result<IngestOutcome>>> {
        self.admit_scan(robot_id, sequence)?;
        let cloud = check().inspect_err(|e| self.record_rejection(robot_id, sender, e))?;
        self.ingest_from(robot_id, sender, cloud)
    }

    /// Queues a robot's scan (validated at the boundary) from the service
    /// itself ([`Sender::Local`]). The returned receiver yields the outcome
    /// once fused (or `Aborted` if superseded).
    pub fn ingest(
        self: &Arc<Self>,
        robot_id: &str,
        cloud: ValidatedCloud,
    ) -> Result<tokio::sync::oneshot::Receiver<Result<IngestOutcome>>> {
        self.ingest_from(robot_id, &Sender::Local, cloud)
    }

    /// [`Service::ingest`] of a scan `sender` brought (a new robot is
    /// theirs, within `limits.max_robots_per_source`).
    pub fn ingest_from(
        self: &Arc<Self>,
        robot_id: &str,
        sender: &Sender,
        cloud: ValidatedCloud,
    ) -> Result<tokio::sync::oneshot::Receiver<Result<IngestOutcome>>> {
        let robot = self.robot_or_admit(robot_id, sender)?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        let dropped = robot.enqueue(Job {
            cloud,
            reply: Some(tx),
            queued_at: Instant::now(),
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
    pub(crate) fn intake(&self) -> intake::Intake {
        intake::Intake::new(self.config.limits.max_scans_per_s)
    }

    /// Counts `lost` scans of `robot_id` in `unrealnet_scans_lost_in_transport_total`.
    pub(crate) fn count_lost(&self, robot_id: &str, gap: intake::Gap) {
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
        self.record_pose_with_covariance(robot_id, &Sender::Local, stamp_ns, map_from_sensor, None)
    }

    /// Records a robot's pose message with the pose's covariance, if it
    /// carried one (checked at the boundary; clouds that take this pose take
    /// it too, see [`Robot::pose_at`]).
    pub fn record_pose_with_covariance(
        self: &Arc<Self>,
        robot_id: &str,
        sender: &Sender,
        stamp_ns: u64,
        map_from_sensor: Isometry3<f64>,
        covariance: Option<PoseCovariance>,
    ) -> Result<()> {
        check_pose(Some(&map_from_sensor), &self.config.limits)?;
        self.robot_or_admit(robot_id, sender)?
            .record_pose(PoseSample {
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
        sender: &Sender,
        stamp_ns: u64,
        map_from_base: Isometry3<f64>,
        covariance: Option<PoseCovariance>,
        base_frame: Option<&str>,
    ) -> Result<()> {
        check_pose(Some(&map_from_base), &self.config.limits)?;
        let robot = self.robot_or_admit(robot_id, sender)?;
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
        sender: &Sender,
        transforms: &[crate::ros::tf::TransformStamped],
    ) -> Result<()> {
        let robot = self.robot_or_admit(robot_id, sender)?;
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
    pub fn record_rejection(self: &Arc<Self>, robot_id: &str, sender: &Sender, e: &Error) {
        if let Ok(robot) = self.robot_or_admit(robot_id, sender) {
            self.reject(&robot, e);
        }
    }

    pub(crate) fn reject(&self, robot: &Robot, e: &Error) {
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
    pub(crate) fn process(&self, robot: &Robot, job: Job) -> Result<IngestOutcome> {
        let queue_wait_ms = job.queued_at.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("queue_wait", queue_wait_ms);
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
    pub(crate) fn process_inner(&self, robot: &Robot, job: Job) -> Result<IngestOutcome> {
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
        let tile_share = self.tile_share();
        let (sequence, cells_updated, fusion_ms, total_ms) = {
            let mut s = robot.lock()?;
            let at = map_from_g.translation.vector;
            s.fused.tiles_mut().set_max_tiles(tile_share);
            self.load_tiles(&robot.id, &mut s, [at.x, at.y]);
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
            self.spill_tiles(&robot.id, &mut s);
            self.account_tiles(&mut s);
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
        self.balance_tiles(&robot.id);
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
    pub(crate) fn self_filter<'a>(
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
}

//! One robot's pipeline state: its fused map, latest prediction, recent
//! poses, counters, and a queue of one that keeps only the newest scan.

use crate::core::feature_map::FeatureMap;
use crate::core::fusion::FusedMap;
use crate::core::pose_covariance::PoseCovariance;
use crate::error::{Error, Result};
use crate::model::Prediction;
use nalgebra::Isometry3;
use std::collections::VecDeque;
use std::sync::Mutex;
use std::time::Instant;
use tokio::sync::{Notify, oneshot, watch};

/// Poses kept per robot for matching clouds that come without one.
pub const POSE_HISTORY: usize = 64;

/// What one ingested scan did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IngestOutcome {
    /// The map's sequence number after this scan.
    pub sequence: u64,
    /// Map cells that received a value.
    pub cells_updated: usize,
    /// Pillarisation, ms.
    pub preprocess_ms: f64,
    /// Network, ms.
    pub inference_ms: f64,
    /// Kalman update, ms.
    pub fusion_ms: f64,
}

/// A scan waiting for the robot's worker.
#[derive(Debug)]
pub struct Job {
    /// The cloud, validated at the boundary.
    pub cloud: super::cloud::ValidatedCloud,
    /// Where to send the outcome (gRPC IngestCloud waits on it).
    pub reply: Option<oneshot::Sender<Result<IngestOutcome>>>,
    /// When the scan entered the robot's queue (the `queue_wait` stage ends
    /// when its worker takes it).
    pub queued_at: std::time::Instant,
}

/// The robot's latest single-scan prediction.
#[derive(Debug, Clone)]
pub struct Latest {
    /// The prediction in `G`.
    pub prediction: Prediction,
    /// `map_from_G` at the scan.
    pub map_from_g: Isometry3<f64>,
}

/// Mutable state behind the robot's lock.
#[derive(Debug)]
pub struct RobotState {
    /// The fused map.
    pub fused: FusedMap,
    /// The latest prediction.
    pub latest: Option<Latest>,
    /// Recent pose messages, oldest first.
    pub poses: VecDeque<PoseSample>,
    /// Latest sensor pose used.
    pub map_from_sensor: Isometry3<f64>,
    /// Stamp of the latest fused scan.
    pub stamp_ns: u64,
    /// Updates of the fused map so far.
    pub sequence: u64,
    /// When the map last changed (service clock).
    pub updated_at: Option<Instant>,
    /// Scans fused.
    pub scans_fused: u64,
    /// Scans superseded in the queue.
    pub scans_dropped: u64,
    /// Scans refused or failed.
    pub scans_rejected: u64,
    /// The latest refusal or failure, for operators.
    pub last_error: String,
    /// Wall time of the latest scan's pipeline (predict + fuse), ms.
    pub last_pipeline_ms: f64,
    /// Keys of its tile files in `state.dir` (listed at first need).
    pub tiles_on_disk: Option<std::collections::HashSet<crate::core::fusion::tiles::TileKey>>,
    /// Its tiles in memory as last counted into the service-wide total
    /// (`Service::account_tiles`).
    pub tiles_counted: usize,
}

/// One pose message of a robot, kept for clouds that come without a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// The pose's stamp, ns (the robot's clock).
    pub stamp_ns: u64,
    /// The pose, `p_map = map_from_body * p_body`, m: of the sensor
    /// (`RobotPose.map_from_sensor`), or of the robot's base (ROS odometry,
    /// PoseStamped, PoseWithCovarianceStamped), which the cloud's
    /// `base_from_sensor` then follows.
    pub map_from_body: Isometry3<f64>,
    /// Its uncertainty, if the message carried one (of this pose, position
    /// in the map frame, rotation about the map's axes).
    pub covariance: Option<PoseCovariance>,
}

/// A robot known to the service.
#[derive(Debug)]
pub struct Robot {
    /// Its id.
    pub id: String,
    /// Who brought its first message (per-source admission).
    pub source: crate::sender::Sender,
    /// State, reached through [`Robot::lock`] only.
    state: Mutex<RobotState>,
    slot: Mutex<Option<Job>>,
    pub(crate) notify: Notify,
    /// Sends the sequence number after each fused scan.
    pub updates: watch::Sender<u64>,
    /// When the robot last sent a scan or a pose.
    last_seen: Mutex<std::time::Instant>,
    /// Set when the robot's slot expired: its worker stops.
    closed: std::sync::atomic::AtomicBool,
    /// Rate limit and sequence gaps of its scans.
    intake: Mutex<super::intake::Intake>,
    /// Its ROS frames: the transform tree from /tf_static and /tf, and the
    /// base frame its odometry is of.
    frames: Mutex<RobotFrames>,
    /// The last answer to a traversability query of its fused map
    /// ([`Robot::cached_answer`]).
    answer: Mutex<Option<CachedAnswer>>,
}

/// One answer to a fused-map query and when it was computed.
#[derive(Debug)]
struct CachedAnswer {
    query: crate::query::TravQuery,
    result: crate::query::TravResult,
    at: Instant,
}

/// Most frames in one robot's transform tree.
pub const MAX_FRAMES: usize = 256;

/// A robot's ROS frames.
#[derive(Debug)]
pub struct RobotFrames {
    /// Transforms from the robot's /tf_static and /tf (latest per child).
    pub tree: crate::ros::tf::FrameTree,
    /// `child_frame_id` of the latest odometry: the robot's base frame.
    pub base_frame: Option<String>,
}

/// The pose a fraction `s` (0..=1) of the way from `a` to `b`: translation
/// linearly, rotation along the shorter great arc (slerp; `a`'s rotation
/// when the two are opposite).
pub fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let r = a
        .rotation
        .try_slerp(&b.rotation, s, 1e-9)
        .unwrap_or(a.rotation);
    Isometry3::from_parts(t.into(), r)
}

/// A consistent copy of a robot's fused map.
#[derive(Debug, Clone)]
pub struct FusedSnapshot {
    /// The robot.
    pub robot_id: String,
    /// Means and stddevs in the map frame.
    pub map: FeatureMap,
    /// Predictions fused per cell.
    pub counts: Vec<u32>,
    /// Per cell (grid order): stamp of the latest scan with points in the
    /// cell, ns (the robot's clock); 0 never.
    pub last_seen_ns: Vec<u64>,
    /// Per cell: how many scans had points in the cell.
    pub seen_count: Vec<u32>,
    /// The latest sensor pose.
    pub map_from_sensor: Isometry3<f64>,
    /// Stamp of the latest fused scan.
    pub stamp_ns: u64,
    /// Sequence number.
    pub sequence: u64,
    /// Time since the map last changed, ms.
    pub age_ms: f64,
}

impl FusedSnapshot {
    /// Per cell (grid order): had points within `horizon_s` seconds before
    /// the map's latest scan (`stamp_ns`), on the robot's clock.
    pub fn measured_within(&self, horizon_s: f64) -> Vec<bool> {
        let horizon_ns = (horizon_s.max(0.0) * 1e9).min(u64::MAX as f64) as u64;
        // a cell seen at stamp 0 is seen: `seen_count` says whether it ever was
        self.last_seen_ns
            .iter()
            .zip(&self.seen_count)
            .map(|(&t, &n)| n > 0 && self.stamp_ns.saturating_sub(t) <= horizon_ns)
            .collect()
    }

    /// Cells with points within the default unknown horizon
    /// ([`super::query::DEFAULT_UNKNOWN_HORIZON_S`]).
    pub fn measured_cells(&self) -> usize {
        self.measured_within(super::query::DEFAULT_UNKNOWN_HORIZON_S)
            .iter()
            .filter(|m| **m)
            .count()
    }

    /// Per cell (grid order): seconds since the cell last had points
    /// (before the map's latest scan), +inf never.
    pub fn seen_age_s(&self) -> Vec<f32> {
        self.last_seen_ns
            .iter()
            .zip(&self.seen_count)
            .map(|(&t, &n)| {
                if n == 0 {
                    f32::INFINITY
                } else {
                    (self.stamp_ns.saturating_sub(t) as f64 * 1e-9) as f32
                }
            })
            .collect()
    }
}

impl Robot {
    /// A robot with the fused map `fused` whose scans pass `intake`.
    pub fn new(
        id: &str,
        source: crate::sender::Sender,
        fused: FusedMap,
        intake: super::intake::Intake,
    ) -> Self {
        Robot {
            id: id.to_string(),
            source,
            state: Mutex::new(RobotState {
                fused,
                latest: None,
                poses: VecDeque::with_capacity(POSE_HISTORY),
                map_from_sensor: Isometry3::identity(),
                stamp_ns: 0,
                sequence: 0,
                updated_at: None,
                scans_fused: 0,
                scans_dropped: 0,
                scans_rejected: 0,
                last_error: String::new(),
                last_pipeline_ms: 0.0,
                tiles_on_disk: None,
                tiles_counted: 0,
            }),
            slot: Mutex::new(None),
            notify: Notify::new(),
            updates: watch::channel(0).0,
            last_seen: Mutex::new(std::time::Instant::now()),
            closed: std::sync::atomic::AtomicBool::new(false),
            intake: Mutex::new(intake),
            frames: Mutex::new(RobotFrames {
                tree: crate::ros::tf::FrameTree::new(MAX_FRAMES),
                base_frame: None,
            }),
            answer: Mutex::new(None),
        }
    }

    /// The answer to `q` (a query of this robot's fused map) when the last
    /// one computed was to the same question
    /// ([`crate::query::TravQuery::same_fused_question`]) of the map as it
    /// is now: the same update sequence, which every change of the map
    /// (a fused scan, a restore) advances or republishes. Its age is
    /// brought up to now; its `traversability_ms` is the lookup's.
    pub fn cached_answer(&self, q: &crate::query::TravQuery) -> Option<crate::query::TravResult> {
        let t = Instant::now();
        let now = *self.updates.borrow();
        let guard = self.answer.lock().unwrap_or_else(|p| p.into_inner());
        let c = guard.as_ref()?;
        if c.result.sequence != now || !c.query.same_fused_question(q) {
            return None;
        }
        let mut r = c.result.clone();
        r.age_ms += c.at.elapsed().as_secs_f64() * 1e3;
        r.traversability_ms = t.elapsed().as_secs_f64() * 1e3;
        Some(r)
    }

    /// Keeps `result`, the answer to `q` of this robot's fused map, for
    /// [`Robot::cached_answer`] (one answer a robot: the newest).
    pub fn keep_answer(&self, q: &crate::query::TravQuery, result: &crate::query::TravResult) {
        *self.answer.lock().unwrap_or_else(|p| p.into_inner()) = Some(CachedAnswer {
            query: q.clone(),
            result: result.clone(),
            at: Instant::now(),
        });
    }

    /// Forgets the kept answer (its map was replaced, e.g. by a restore).
    pub fn forget_answer(&self) {
        *self.answer.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }

    /// The robot's ROS frames.
    pub fn frames(&self) -> std::sync::MutexGuard<'_, RobotFrames> {
        self.frames.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The robot's intake (rate limit, sequence gaps).
    pub fn intake(&self) -> std::sync::MutexGuard<'_, super::intake::Intake> {
        self.intake.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Notes that the robot sent something now.
    fn touch(&self) {
        if let Ok(mut t) = self.last_seen.lock() {
            *t = std::time::Instant::now();
        }
    }

    /// Time since the robot last sent a scan or a pose.
    pub fn idle_for(&self) -> std::time::Duration {
        self.last_seen
            .lock()
            .map_or(std::time::Duration::ZERO, |t| t.elapsed())
    }

    /// Whether the robot's slot has expired (its worker stops).
    pub fn is_closed(&self) -> bool {
        self.closed.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Marks the slot expired and wakes the worker so that it stops.
    pub(crate) fn close(&self) {
        self.closed
            .store(true, std::sync::atomic::Ordering::Release);
        self.notify.notify_one();
    }

    /// Locks the state.
    pub fn lock(&self) -> Result<std::sync::MutexGuard<'_, RobotState>> {
        self.state
            .lock()
            .map_err(|_| Error::internal("robot state", "lock poisoned"))
    }

    /// Its state if no one holds it now (`None`: busy, or poisoned).
    pub fn try_lock(&self) -> Option<std::sync::MutexGuard<'_, RobotState>> {
        self.state.try_lock().ok()
    }

    /// Puts `job` in the queue; a job already waiting is superseded (its
    /// caller gets `Aborted`) and counted as dropped. Returns whether one was.
    pub fn enqueue(&self, job: Job) -> Result<bool> {
        self.touch();
        let old = self
            .slot
            .lock()
            .map_err(|_| Error::internal("robot queue", "lock poisoned"))?
            .replace(job);
        let dropped = old.is_some();
        if let Some(old) = old {
            self.lock()?.scans_dropped += 1;
            if let Some(reply) = old.reply {
                let _ = reply.send(Err(Error::Aborted {
                    what: format!(
                        "scan of robot `{}` at {} ns superseded by a newer scan before processing",
                        self.id,
                        old.cloud.stamp_ns()
                    ),
                }));
            }
        }
        self.notify.notify_one();
        Ok(dropped)
    }

    /// Takes the waiting job.
    pub fn take(&self) -> Option<Job> {
        self.slot.lock().ok()?.take()
    }

    /// Whether a job is waiting.
    pub fn queued(&self) -> usize {
        self.slot.lock().map_or(0, |s| usize::from(s.is_some()))
    }

    /// Records a pose message (see [`PoseSample`]).
    pub fn record_pose(&self, pose: PoseSample) -> Result<()> {
        self.touch();
        let mut s = self.lock()?;
        if s.poses.len() == POSE_HISTORY {
            s.poses.pop_front();
        }
        s.poses.push_back(pose);
        Ok(())
    }

    /// The pose for a cloud at `stamp_ns`, interpolated between the two
    /// recorded poses around it (translation linearly, rotation by slerp),
    /// or the nearest one when the stamp lies outside them; refused when the
    /// nearest recorded pose is more than `max_age_ms` away. Identity for a
    /// robot that never sent a pose. With it its covariance: the nearest
    /// pose's, or between two poses the larger of their variances
    /// ([`PoseCovariance::conservative_max`]; where only one of the two has
    /// a covariance, that one); `None` where none had one.
    pub fn pose_at(
        state: &RobotState,
        robot: &str,
        stamp_ns: u64,
        max_age_ms: f64,
    ) -> Result<(Isometry3<f64>, Option<PoseCovariance>)> {
        let Some(nearest) = state
            .poses
            .iter()
            .min_by_key(|p| p.stamp_ns.abs_diff(stamp_ns))
        else {
            return Ok((Isometry3::identity(), None));
        };
        let t = nearest.stamp_ns;
        let age_ms = t.abs_diff(stamp_ns) as f64 * 1e-6;
        if age_ms > max_age_ms {
            return Err(Error::invalid(
                "map_from_sensor",
                format!(
                    "robot `{robot}`'s cloud at {stamp_ns} ns has no pose and its nearest pose message is {age_ms:.0} ms away (fusion.max_pose_age_ms = {max_age_ms})"
                ),
            ));
        }
        let before = state
            .poses
            .iter()
            .filter(|p| p.stamp_ns <= stamp_ns)
            .max_by_key(|p| p.stamp_ns);
        let after = state
            .poses
            .iter()
            .filter(|p| p.stamp_ns >= stamp_ns)
            .min_by_key(|p| p.stamp_ns);
        Ok(match (before, after) {
            (Some(a), Some(b)) if b.stamp_ns > a.stamp_ns => {
                let s = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
                let covariance = match (a.covariance, b.covariance) {
                    (Some(ca), Some(cb)) => Some(ca.conservative_max(&cb)),
                    (one, other) => one.or(other),
                };
                (
                    interpolate(&a.map_from_body, &b.map_from_body, s),
                    covariance,
                )
            }
            _ => (nearest.map_from_body, nearest.covariance),
        })
    }

    /// A copy of the fused map.
    pub fn snapshot(&self) -> Result<FusedSnapshot> {
        let s = self.lock()?;
        Ok(FusedSnapshot {
            robot_id: self.id.clone(),
            map: s.fused.snapshot(),
            counts: s.fused.counts(),
            last_seen_ns: s.fused.last_seen_ns(),
            seen_count: s.fused.seen_counts(),
            map_from_sensor: s.map_from_sensor,
            stamp_ns: s.stamp_ns,
            sequence: s.sequence,
            age_ms: s
                .updated_at
                .map_or(0.0, |t| t.elapsed().as_secs_f64() * 1e3),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn interpolation_is_linear_in_position_and_slerps_rotation() {
        let a = Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), UnitQuaternion::identity());
        let b = Isometry3::from_parts(
            Translation3::new(2.0, -1.0, 1.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        );
        let m = interpolate(&a, &b, 0.25);
        assert!((m.translation.vector - nalgebra::Vector3::new(0.5, -0.25, 1.0)).norm() < 1e-12);
        let (_, _, yaw) = m.rotation.euler_angles();
        assert!((yaw - 0.25).abs() < 1e-12, "{yaw}");
        let start = interpolate(&a, &b, 0.0);
        assert!(start.translation == a.translation && start.rotation.angle_to(&a.rotation) < 1e-12);
    }

    #[test]
    fn pose_at_carries_the_covariance_conservatively() {
        let robot = Robot::new(
            "r",
            crate::sender::Sender::Local,
            FusedMap::new(crate::core::grid::GridSpec::new(1.0, 0.5).unwrap()).unwrap(),
            super::super::intake::Intake::new(10.0),
        );
        let at = |x: f64| Isometry3::translation(x, 0.0, 0.0);
        let c1 = PoseCovariance::diagonal([0.01, 0.02, 0.03], [0.001, 0.004, 0.01]).unwrap();
        let c2 = PoseCovariance::diagonal([0.04, 0.01, 0.01], [0.002, 0.001, 0.02]).unwrap();
        for (t, x, c) in [(100, 0.0, Some(c1)), (200, 1.0, Some(c2)), (300, 2.0, None)] {
            robot
                .record_pose(PoseSample {
                    stamp_ns: t,
                    map_from_body: at(x),
                    covariance: c,
                })
                .unwrap();
        }
        let s = robot.lock().unwrap();
        let get = |t| Robot::pose_at(&s, "r", t, 1e3).unwrap();
        // on a sample, and outside the samples: that sample's
        assert_eq!(get(100).1, Some(c1));
        assert_eq!(get(50).1, Some(c1));
        assert_eq!(get(400), (at(2.0), None));
        // between two: the larger variance of each, no correlations
        let (pose, c) = get(150);
        assert!((pose.translation.x - 0.5).abs() < 1e-12);
        let want = PoseCovariance::diagonal([0.04, 0.02, 0.03], [0.002, 0.004, 0.02]).unwrap();
        assert_eq!(c, Some(want));
        // between one with and one without: the one given
        assert_eq!(get(250).1, Some(c2));
    }
}

//! Fused maps that survive restarts: each robot's map is checkpointed to
//! `state.dir` on an interval (`state.checkpoint_interval_s`, only maps that
//! changed since their last write) and at shutdown, and reloaded when the
//! service starts.
//!
//! # The file
//! `<state.dir>/<robot-id>.unrealnet-map` (robot ids are 1 to 64 characters
//! of `A-Z a-z 0-9 _ -`, so always a plain file name), a 56-byte header and
//! a payload:
//!
//! | bytes | field |
//! |---|---|
//! | 0..8 | magic `UNRLCKPT` |
//! | 8..12 | envelope version, u32 LE (1) |
//! | 12..16 | reserved, 0 |
//! | 16..24 | payload length, u64 LE |
//! | 24..56 | SHA-256 of the payload |
//! | 56.. | payload: `core::fused_file` (a safetensors file: means, variances, counts, grid, error correlation, the robot's stamp, sequence and pose) |
//!
//! # Atomicity
//! A checkpoint is written to `.<robot-id>.<pid>.tmp` in the same directory,
//! fsynced, renamed over the old file and the directory fsynced: a crash
//! leaves the old checkpoint or the new one, never a mix. Stale temporary
//! files are removed at start.
//!
//! # Reloading
//! At start every `*.unrealnet-map` file is read, newest first, up to
//! `limits.max_robots`; one that is truncated, fails its checksum, is of
//! another version, holds another grid than `fusion`'s, or names another
//! robot than its file name is logged (warn) and counted in
//! `unrealnet_checkpoints_skipped_total{reason}`, and the service starts
//! without it (the file is left for an operator to inspect; the robot's
//! next checkpoint replaces it).

use super::Service;
use super::robot::Robot;
use crate::core::fused_file::{self, RobotRecord};
use crate::error::{Error, Result};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// File name extension of a checkpoint.
pub const EXTENSION: &str = "unrealnet-map";
/// First bytes of a checkpoint.
pub const MAGIC: &[u8; 8] = b"UNRLCKPT";
/// The envelope version written; the only one read.
pub const ENVELOPE_VERSION: u32 = 1;
/// Header bytes before the payload.
pub const HEADER_LEN: usize = 56;

/// Why a checkpoint file was not loaded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skip {
    /// The metric label: `truncated`, `checksum`, `corrupt`, `version`,
    /// `grid`, `too_large`, `robot_id`, `max_robots`, `not_regular`,
    /// `not_served` (not in `zenoh.robots`), `io`.
    pub reason: &'static str,
    /// For the log.
    pub detail: String,
}

fn skip(reason: &'static str, detail: impl Into<String>) -> Skip {
    Skip {
        reason,
        detail: detail.into(),
    }
}

/// The file's bytes for `payload` (header and payload).
pub fn encode_file(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&ENVELOPE_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(payload));
    out.extend_from_slice(payload);
    out
}

/// The payload of a file's bytes, checked: magic, version, length, checksum.
pub fn decode_file(bytes: &[u8]) -> std::result::Result<&[u8], Skip> {
    if bytes.len() < HEADER_LEN {
        return Err(skip(
            "truncated",
            format!(
                "{} bytes, shorter than the {HEADER_LEN}-byte header",
                bytes.len()
            ),
        ));
    }
    let (header, payload) = bytes.split_at(HEADER_LEN);
    if &header[..8] != MAGIC {
        return Err(skip("corrupt", "not an unrealnet checkpoint (bad magic)"));
    }
    let u32_at =
        |i: usize| u32::from_le_bytes([header[i], header[i + 1], header[i + 2], header[i + 3]]);
    let version = u32_at(8);
    if version != ENVELOPE_VERSION {
        return Err(skip(
            "version",
            format!("checkpoint version {version}, this build reads {ENVELOPE_VERSION}"),
        ));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&header[16..24]);
    let len = u64::from_le_bytes(len);
    if len != payload.len() as u64 {
        let reason = if len > payload.len() as u64 {
            "truncated"
        } else {
            "corrupt"
        };
        return Err(skip(
            reason,
            format!(
                "the header says {len} payload bytes, the file has {}",
                payload.len()
            ),
        ));
    }
    if Sha256::digest(payload).as_slice() != &header[24..56] {
        return Err(skip(
            "checksum",
            "SHA-256 of the payload differs from the header's",
        ));
    }
    Ok(payload)
}

/// The checkpoint file of robot `id` in `dir`.
pub fn path_for(dir: &Path, id: &str) -> PathBuf {
    dir.join(format!("{id}.{EXTENSION}"))
}

/// Writes `bytes` as `path` atomically: a temporary file in the same
/// directory, fsync, rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// What [`Service::checkpoint_all`] did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct CheckpointReport {
    /// Whether checkpoints are on (`state.dir` set); when not, nothing was
    /// looked at.
    pub enabled: bool,
    /// Maps written.
    pub written: usize,
    /// Maps unchanged since their last checkpoint (or never fused).
    pub unchanged: usize,
    /// Maps whose write failed (logged; retried next time).
    pub failed: usize,
    /// Wall time, ms.
    pub duration_ms: f64,
}

/// What the start-up reload did.
#[derive(Debug, Clone, Default)]
pub struct RestoreReport {
    /// Robots restored with their maps.
    pub restored: Vec<String>,
    /// Files not loaded, with why.
    pub skipped: Vec<(PathBuf, Skip)>,
}

/// The service's checkpoint state (present when `state.dir` is set).
#[derive(Debug)]
pub struct Checkpointer {
    dir: PathBuf,
    /// Per robot: the map sequence of its last checkpoint (written or read).
    written: Mutex<HashMap<String, u64>>,
    /// One checkpoint run at a time (the interval task and shutdown).
    run: Mutex<()>,
}

impl Checkpointer {
    /// Checkpoints into `dir`, which is created if missing.
    pub fn new(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::Unavailable {
            what: format!("state.dir {} cannot be created: {e}", dir.display()),
        })?;
        // found now, not at the first checkpoint minutes later
        let probe = dir.join(format!(".write-probe-{}.tmp", std::process::id()));
        std::fs::write(&probe, b"")
            .and_then(|()| std::fs::remove_file(&probe))
            .map_err(|e| Error::Unavailable {
                what: format!(
                    "state.dir {} is not writable ({e}): checkpoints could not be kept; \
                     make it writable or unset state.dir",
                    dir.display()
                ),
            })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            written: Mutex::new(HashMap::new()),
            run: Mutex::new(()),
        })
    }

    /// The state directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn note_written(&self, id: &str, sequence: u64) {
        if let Ok(mut w) = self.written.lock() {
            w.insert(id.to_string(), sequence);
        }
    }

    fn last_written(&self, id: &str) -> Option<u64> {
        self.written.lock().ok()?.get(id).copied()
    }

    /// Removes robot `id`'s checkpoint (its slot expired: its map is gone,
    /// and a restart must not bring it back).
    pub fn forget(&self, id: &str) {
        if let Ok(mut w) = self.written.lock() {
            w.remove(id);
        }
        crate::tile_files::forget(&self.dir, id);
        let path = path_for(&self.dir, id);
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                tracing::warn!(robot = %id, "cannot remove checkpoint {}: {e}", path.display())
            }
        }
    }
}

/// Writes the checkpoint of every robot whose map changed since its last
/// one (blocking: file I/O). See [`Service::checkpoint_all`].
pub(crate) fn checkpoint_all(svc: &Service) -> Result<CheckpointReport> {
    let Some(cp) = &svc.checkpointer else {
        return Ok(CheckpointReport::default());
    };
    let _run = cp
        .run
        .lock()
        .map_err(|_| Error::internal("checkpoint", "lock poisoned"))?;
    let t = Instant::now();
    let mut report = CheckpointReport {
        enabled: true,
        ..Default::default()
    };
    let robots = svc.robot_handles()?;
    for robot in robots {
        // copy under the lock, serialise and write without it
        let (sequence, parts, record) = {
            let mut s = robot.lock()?;
            if s.sequence == 0 || cp.last_written(&robot.id) == Some(s.sequence) {
                report.unchanged += 1;
                continue;
            }
            // the tiles it holds, so that a restart finds them
            if let Err(e) = crate::tile_files::write_held(&cp.dir, &robot.id, &mut s) {
                svc.metrics.checkpoint_write_failures.inc();
                tracing::warn!(robot = %robot.id, "tiles not written: {e}");
            }
            let record = RobotRecord {
                robot_id: robot.id.clone(),
                stamp_ns: s.stamp_ns,
                sequence: s.sequence,
                scans_fused: s.scans_fused,
                map_from_sensor: super::pose7(&s.map_from_sensor),
            };
            (s.sequence, s.fused.to_parts(), record)
        };
        let path = path_for(&cp.dir, &robot.id);
        let written = fused_file::parts_to_bytes(&parts, &record)
            .map_err(|e| e.to_string())
            .and_then(|payload| {
                write_atomic(&path, &encode_file(&payload)).map_err(|e| e.to_string())
            });
        match written {
            Ok(()) => {
                cp.note_written(&robot.id, sequence);
                svc.metrics.checkpoints_written.inc();
                report.written += 1;
            }
            Err(e) => {
                svc.metrics.checkpoint_write_failures.inc();
                report.failed += 1;
                tracing::warn!(robot = %robot.id, "checkpoint {} not written: {e}", path.display());
            }
        }
    }
    report.duration_ms = crate::util::ms_since(t);
    svc.metrics
        .checkpoint_seconds
        .set(report.duration_ms * 1e-3);
    if report.written > 0 || report.failed > 0 {
        tracing::debug!(
            written = report.written,
            failed = report.failed,
            ms = report.duration_ms,
            "checkpoint"
        );
    }
    Ok(report)
}

/// Opens a checkpoint for reading only if it is a regular file: a symbolic
/// link is not followed (`O_NOFOLLOW`: a link to `/dev/zero` or to another
/// user's file is refused), and the open does not block (`O_NONBLOCK`: a
/// FIFO cannot hang the start); FIFOs, devices, sockets and directories are
/// refused after the open, by the opened file's own type. With the file, its
/// size in bytes.
pub(crate) fn open_regular(path: &Path) -> std::result::Result<(std::fs::File, u64), Skip> {
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| {
            if e.raw_os_error() == Some(libc::ELOOP) {
                skip(
                    "not_regular",
                    "is a symbolic link: only regular files are read",
                )
            } else {
                skip("io", e.to_string())
            }
        })?;
    let meta = file.metadata().map_err(|e| skip("io", e.to_string()))?;
    let kind = meta.file_type();
    if !kind.is_file() {
        return Err(skip(
            "not_regular",
            format!("is not a regular file ({kind:?}): only regular files are read"),
        ));
    }
    Ok((file, meta.len()))
}

/// One file's checked content, or why it is skipped.
fn read_one(
    svc: &Service,
    path: &Path,
    id: &str,
) -> std::result::Result<fused_file::FusedCheckpoint, Skip> {
    let grid = svc.fused_grid;
    let n = grid.cells_per_side() as u64;
    // a checkpoint of the configured grid: per cell 15 f32/u32 (means,
    // variances, count) and the evidence (updated_ns and last_seen_ns u64,
    // seen_count u32), plus headers
    let max_len = HEADER_LEN as u64 + (15 * 4 + 8 + 8 + 4) * n * n + (64 << 10);
    let (file, len) = open_regular(path)?;
    if len > max_len {
        return Err(skip(
            "too_large",
            format!(
                "{len} bytes, more than a checkpoint of the configured {n} x {n} fusion grid can be ({max_len}); \
                 it holds another grid or is not a checkpoint"
            ),
        ));
    }
    // read with the bound, whatever the file claims (it may grow meanwhile)
    let mut bytes = Vec::with_capacity(len as usize);
    std::io::Read::read_to_end(&mut std::io::Read::take(file, max_len + 1), &mut bytes)
        .map_err(|e| skip("io", e.to_string()))?;
    if bytes.len() as u64 > max_len {
        return Err(skip(
            "too_large",
            format!("grew past {max_len} bytes while being read"),
        ));
    }
    let payload = decode_file(&bytes)?;
    let cp = fused_file::from_bytes(payload).map_err(|(why, detail)| skip(why.label(), detail))?;
    let g = cp.map.grid();
    if g.cell_size_m() != grid.cell_size_m() || g.cells_per_side() != grid.cells_per_side() {
        return Err(skip(
            "grid",
            format!(
                "the checkpoint's grid ({} cells of {} m) differs from the configured fusion grid \
                 (fusion.cells_per_side = {}, fusion.cell_size_m = {}); its map cannot continue",
                g.cells_per_side(),
                g.cell_size_m(),
                grid.cells_per_side(),
                grid.cell_size_m()
            ),
        ));
    }
    if cp.robot.robot_id != id {
        return Err(skip(
            "robot_id",
            format!("holds robot `{}`, not `{id}`", cp.robot.robot_id),
        ));
    }
    Ok(cp)
}

/// Reloads every checkpoint in the state directory as an admitted robot
/// (newest first, up to `limits.max_robots`); bad files are logged,
/// counted and skipped. Errors only when the directory cannot be read.
pub(crate) fn restore(svc: &Arc<Service>) -> Result<RestoreReport> {
    let mut report = RestoreReport::default();
    let Some(cp) = &svc.checkpointer else {
        return Ok(report);
    };
    let unreadable = |e: std::io::Error| Error::Unavailable {
        what: format!("state.dir {} cannot be read: {e}", cp.dir.display()),
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&cp.dir).map_err(unreadable)? {
        let path = entry.map_err(unreadable)?.path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        if name.starts_with('.') && name.ends_with(".tmp") {
            // a write interrupted by a crash
            let _ = std::fs::remove_file(&path);
            continue;
        }
        let Some(id) = name.strip_suffix(&format!(".{EXTENSION}")) else {
            continue;
        };
        // the entry itself, not what a link points to
        let mtime = std::fs::symlink_metadata(&path)
            .and_then(|m| m.modified())
            .unwrap_or(std::time::SystemTime::UNIX_EPOCH);
        files.push((mtime, id.to_string(), path));
    }
    // newest first, then by name
    files.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
    let max = svc.config.limits.max_robots;
    for (_, id, path) in files {
        let zenoh = &svc.config.zenoh;
        let served = svc.serves_robot(&id);
        let outcome = if crate::core::robot_id::check_robot_id(&id).is_err() {
            Err(skip("robot_id", format!("`{id}` is not a valid robot id")))
        } else if !served {
            // another fleet group's robot (a shared state dir, or a group
            // whose expression changed): not served here, left in place
            Err(skip(
                "not_served",
                format!("robot `{id}` is not in zenoh.robots `{}`", zenoh.robots),
            ))
        } else if report.restored.len() >= max {
            Err(skip(
                "max_robots",
                format!("{max} robots restored already (limits.max_robots)"),
            ))
        } else {
            read_one(svc, &path, &id)
                .and_then(|c| admit(svc, c).map_err(|e| skip("io", e.to_string())))
        };
        match outcome {
            Ok(()) => {
                svc.metrics.checkpoints_restored.inc();
                tracing::info!(robot = %id, "fused map restored from {}", path.display());
                report.restored.push(id);
            }
            Err(s) => {
                svc.metrics
                    .checkpoints_skipped
                    .get_or_create(&super::metrics::ReasonLabel {
                        reason: s.reason.to_string(),
                    })
                    .inc();
                tracing::warn!(
                    reason = s.reason,
                    "checkpoint {} skipped: {}",
                    path.display(),
                    s.detail
                );
                report.skipped.push((path, s));
            }
        }
    }
    Ok(report)
}

/// Admits a restored robot with its map and starts its worker.
fn admit(svc: &Arc<Service>, c: fused_file::FusedCheckpoint) -> Result<()> {
    let fused_file::FusedCheckpoint { mut map, robot } = c;
    let rho = svc.config.fusion.error_correlation;
    if map.error_correlation() != rho {
        tracing::info!(
            robot = %robot.robot_id,
            "checkpoint's error_correlation {} replaced by the configured {rho}",
            map.error_correlation()
        );
    }
    map.set_params(svc.config.fusion.params())?;
    map.tiles_mut()
        .set_max_tiles(svc.config.fusion.tiles_in_memory);
    let [x, y, z, qx, qy, qz, qw] = robot.map_from_sensor;
    let pose = super::pose_from_parts("map_from_sensor", [x, y, z], [qx, qy, qz, qw])?;
    let r = Arc::new(Robot::new(
        &robot.robot_id,
        crate::sender::Sender::Local,
        map,
        svc.intake(),
    ));
    {
        let mut s = r.lock()?;
        s.stamp_ns = robot.stamp_ns;
        s.sequence = robot.sequence;
        s.scans_fused = robot.scans_fused;
        s.map_from_sensor = pose;
        svc.account_tiles(&mut s);
        // its update channel holds the restored sequence: the publishers
        // send the restored map at once (and no answer of an earlier map
        // under the same sequence is kept)
        r.forget_answer();
        r.updates.send_replace(robot.sequence);
        // the last pose, so that a pose-less cloud long after the restart
        // is refused (no pose within fusion.max_pose_age_ms) instead of
        // being fused at the origin of a restored map; a robot whose pose
        // is the identity (clouds without any poses) keeps identity
        if pose != nalgebra::Isometry3::identity() {
            s.poses.push_back(super::robot::PoseSample {
                stamp_ns: robot.stamp_ns,
                map_from_body: pose,
                covariance: None,
            });
        }
    }
    r.updates.send_replace(robot.sequence);
    {
        let mut robots = svc
            .robots
            .write()
            .map_err(|_| Error::internal("robots", "lock poisoned"))?;
        if robots.contains_key(&robot.robot_id) {
            return Err(Error::invalid(
                "robot_id",
                format!("`{}` is already tracked", robot.robot_id),
            ));
        }
        robots.insert(robot.robot_id.clone(), r.clone());
    }
    if let Some(cp) = &svc.checkpointer {
        cp.note_written(&robot.robot_id, robot.sequence);
    }
    let _ = svc.new_robots.send(robot.robot_id.clone());
    svc.spawn_worker(r);
    Ok(())
}

/// Checkpoints every `every` until `stop` resolves (the server's interval
/// task); holds the service weakly.
pub async fn run_interval(
    svc: std::sync::Weak<Service>,
    every: std::time::Duration,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    tick.tick().await;
    tokio::pin!(stop);
    loop {
        tokio::select! {
            () = &mut stop => return Ok(()),
            _ = tick.tick() => {
                let Some(s) = svc.upgrade() else { return Ok(()) };
                match tokio::task::spawn_blocking(move || s.checkpoint_all()).await {
                    Ok(Ok(_)) => {}
                    Ok(Err(e)) => tracing::warn!("checkpoint failed: {e}"),
                    Err(e) => tracing::warn!("checkpoint task failed: {e}"),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_catches_truncation_flips_and_versions() {
        let payload: Vec<u8> = (0..1000u32).map(|i| (i * 7) as u8).collect();
        let file = encode_file(&payload);
        assert_eq!(decode_file(&file).unwrap(), &payload[..]);
        for cut in [0, 10, HEADER_LEN, file.len() - 1] {
            assert_eq!(
                decode_file(&file[..cut]).unwrap_err().reason,
                "truncated",
                "{cut}"
            );
        }
        for at in [0, 20, 30, HEADER_LEN, file.len() - 1] {
            let mut f = file.clone();
            f[at] ^= 0x01;
            assert!(decode_file(&f).is_err(), "flip at {at}");
        }
        let mut f = file.clone();
        f[HEADER_LEN + 500] ^= 0x40;
        assert_eq!(decode_file(&f).unwrap_err().reason, "checksum");
        let mut f = file.clone();
        f[8] = 2;
        assert_eq!(decode_file(&f).unwrap_err().reason, "version");
    }

    #[test]
    fn an_atomic_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_for(dir.path(), "r1");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["r1.unrealnet-map"]);
    }
}

//! The decoders under fuzzing, each as "bytes in, Ok or Err out, sizes
//! bounded by the input". Shared by the stable fuzz tests
//! (`crates/unrealnet-core/tests/fuzz/`) and the cargo-fuzz targets
//! (`fuzz/fuzz_targets/*.rs` include this file by path), so both check the
//! same thing.
//!
//! File readers get the bytes through a scratch file (the readers take
//! paths). The sidecar target's input is `[json length: u16 LE][json][bin]`.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use unrealnet_core::PointCloud;

/// Most points a LAZ file may decode to per byte of compressed point data
/// (the reader's decompression-bomb limit, `io::las::LAZ_MAX_POINTS_PER_BYTE`).
pub const LAZ_POINTS_PER_BYTE: usize = 256;

/// One decoder of untrusted bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    Pcd,
    Ply,
    Las,
    E57,
    Kitti,
    Sidecar,
    PointCloud2,
    Odometry,
    PoseStamped,
    PoseWithCovarianceStamped,
    TfMessage,
}

impl Target {
    pub const ALL: [Target; 11] = [
        Target::Pcd,
        Target::Ply,
        Target::Las,
        Target::E57,
        Target::Kitti,
        Target::Sidecar,
        Target::PointCloud2,
        Target::Odometry,
        Target::PoseStamped,
        Target::PoseWithCovarianceStamped,
        Target::TfMessage,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Target::Pcd => "pcd",
            Target::Ply => "ply",
            Target::Las => "las",
            Target::E57 => "e57",
            Target::Kitti => "kitti",
            Target::Sidecar => "sidecar",
            Target::PointCloud2 => "pointcloud2",
            Target::Odometry => "odometry",
            Target::PoseStamped => "pose_stamped",
            Target::PoseWithCovarianceStamped => "pose_with_covariance_stamped",
            Target::TfMessage => "tf_message",
        }
    }

    fn extension(self) -> &'static str {
        match self {
            Target::Pcd => "pcd",
            Target::Ply => "ply",
            Target::Las => "laz",
            Target::E57 => "e57",
            Target::Kitti | Target::Sidecar => "bin",
            _ => "cdr",
        }
    }
}

/// What one decode gave: `Ok(points)` or `Err(message)` from the decoder.
/// A decode that returns more than the input can hold is reported through
/// the outer `Err` of [`run`] (a bug), as is a scratch-file failure.
pub type Outcome = Result<usize, String>;

/// Packs a sidecar pair into the sidecar target's single input.
pub fn pack_sidecar(json: &[u8], bin: &[u8]) -> Vec<u8> {
    let n = u16::try_from(json.len()).unwrap_or(u16::MAX);
    let mut out = n.to_le_bytes().to_vec();
    out.extend_from_slice(&json[..usize::from(n)]);
    out.extend_from_slice(bin);
    out
}

fn unpack_sidecar(data: &[u8]) -> (&[u8], &[u8]) {
    if data.len() < 2 {
        return (&[], data);
    }
    let n = usize::from(u16::from_le_bytes([data[0], data[1]])).min(data.len() - 2);
    (&data[2..2 + n], &data[2 + n..])
}

/// A scratch directory for one process and one worker.
pub fn scratch_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("unrealnet-fuzz-{}-{tag}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    dir
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    std::fs::write(path, bytes).map_err(|e| format!("scratch file {}: {e}", path.display()))
}

fn cloud_points(c: &PointCloud) -> Result<usize, String> {
    if let Some(i) = &c.intensity()
        && i.len() != c.xyz().len()
    {
        return Err(format!(
            "intensity has {} values for {} points",
            i.len(),
            c.xyz().len()
        ));
    }
    Ok(c.xyz().len())
}

/// Runs `target` on `data`. `Ok(outcome)`: the decoder returned (either
/// way) within bounds; `Err(bug)`: it returned more points than `data` can
/// hold, or the scratch file could not be written. Panics propagate (the
/// caller runs this under `catch_unwind`).
pub fn run(target: Target, data: &[u8], dir: &Path) -> Result<Outcome, String> {
    let file = dir.join(format!("input.{}", target.extension()));
    let (points, limit) = match target {
        Target::Pcd | Target::Ply | Target::Las | Target::E57 | Target::Kitti => {
            write(&file, data)?;
            let res = match target {
                Target::Pcd => unrealnet_core::io::pcd::read(&file),
                Target::Ply => unrealnet_core::io::ply::read(&file),
                Target::Las => unrealnet_core::io::las::read(&file),
                Target::E57 => unrealnet_core::io::e57::read(&file),
                _ => unrealnet_core::io::kitti::read(&file),
            };
            let limit = match target {
                // binary_compressed PCD: LZF expands at most ~100x
                Target::Pcd => data.len().saturating_mul(128),
                // ascii PLY needs 2 bytes a value, binary 1 (uchar x, y, z)
                Target::Ply => data.len(),
                // uncompressed LAS: 20 bytes a record at least; LAZ: the
                // reader's decompression-bomb limit
                Target::Las => data.len().saturating_mul(LAZ_POINTS_PER_BYTE),
                // E57 bit-packs integers down to 0 bits a value when the
                // limits are equal, so only a generous bound is possible
                Target::E57 => data.len().saturating_mul(LAZ_POINTS_PER_BYTE),
                _ => data.len() / 16,
            };
            (res.map(|c| cloud_points(&c)), limit)
        }
        Target::Sidecar => {
            let (json, bin) = unpack_sidecar(data);
            write(&file, bin)?;
            write(&file.with_extension("json"), json)?;
            let res = unrealnet_core::io::bin_sidecar::read(&file);
            (res.map(|c| cloud_points(&c)), bin.len() / 12)
        }
        Target::PointCloud2 => {
            let res = unrealnet_core::ros::pointcloud2::decode(data);
            (res.map(|m| cloud_points(&m.cloud)), data.len())
        }
        // the covariance also goes through its ROS reading and checks
        Target::Odometry => (
            unrealnet_core::ros::odometry::decode_odometry(data).map(|o| {
                let _ = unrealnet_core::ros::odometry::pose_covariance(&o.pose_covariance, "c");
                Ok(1)
            }),
            1,
        ),
        Target::PoseStamped => (
            unrealnet_core::ros::odometry::decode_pose_stamped(data).map(|_| Ok(1)),
            1,
        ),
        // both decoders of the type (typed key, bridge key), and the
        // covariance's ROS reading and checks
        Target::PoseWithCovarianceStamped => {
            use unrealnet_core::ros::odometry as o;
            let _ = o::decode_pose_untyped(data);
            (
                o::decode_pose_with_covariance_stamped(data).map(|p| {
                    let _ = o::pose_covariance(&p.pose_covariance, "c");
                    Ok(1)
                }),
                1,
            )
        }
        // the decoded transforms also go through a robot's frame tree and a
        // lookup between two of their frames (bounded walks, no panic)
        Target::TfMessage => (
            unrealnet_core::ros::tf::decode_tf_message(data).map(|transforms| {
                let mut tree = unrealnet_core::ros::tf::FrameTree::new(256);
                for t in &transforms {
                    let _ = tree.insert(t);
                }
                if let (Some(a), Some(b)) = (transforms.first(), transforms.last()) {
                    let _ = tree.lookup(&a.parent_frame, &b.child_frame);
                }
                Ok(transforms.len())
            }),
            unrealnet_core::ros::tf::MAX_TRANSFORMS_PER_MESSAGE,
        ),
    };
    match points {
        Ok(Ok(n)) if n > limit => Err(format!(
            "{} returned {n} points from {} bytes (bound {limit})",
            target.name(),
            data.len()
        )),
        Ok(Ok(n)) => Ok(Ok(n)),
        Ok(Err(bug)) => Err(bug),
        Err(e) => Ok(Err(e.to_string())),
    }
}

//! `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`) and a per-robot transform
//! tree.
//!
//! A `geometry_msgs/TransformStamped` says where `child_frame_id` is in
//! `header.frame_id`: its `transform` (translation in metres, rotation
//! quaternion x, y, z, w) maps child coordinates to parent coordinates,
//! `p_parent = parent_from_child * p_child`, the same convention as tf2 and
//! as a `geometry_msgs/Pose`.
//!
//! [`decode_tf_message`] refuses more than [`MAX_TRANSFORMS_PER_MESSAGE`]
//! transforms, empty frame ids and ids over [`MAX_FRAME_ID_LEN`] bytes,
//! non-finite values and quaternions whose norm is further than
//! [`QUATERNION_NORM_TOLERANCE`] from 1 (nearer ones are normalised). Frame
//! ids are normalised as tf2 does: one leading `/` is stripped (`/base_link`
//! is `base_link`).
//!
//! [`FrameTree`] keeps the latest transform per child frame and answers
//! `target_from_source` through the frames' common ancestor. Every walk over
//! it is bounded by its number of frames, and it never holds a cycle, so no
//! input makes it loop.

use super::Header;
use super::cdr::CdrReader;
pub use super::odometry::QUATERNION_NORM_TOLERANCE;
use crate::error::{Error, Result};
use nalgebra::Isometry3;
use std::collections::{BTreeMap, HashMap};

/// ROS type name of a TF message, also the `path` of its errors.
pub const TF_MESSAGE_TYPE: &str = "tf2_msgs/msg/TFMessage";
/// Most transforms one `TFMessage` may carry.
pub const MAX_TRANSFORMS_PER_MESSAGE: usize = 1024;
/// Longest accepted frame id, in bytes (after normalisation).
pub const MAX_FRAME_ID_LEN: usize = 256;
/// How many known frames an error lists before "and N more".
const LISTED_FRAMES: usize = 16;

/// One `geometry_msgs/msg/TransformStamped`, frame ids normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped {
    /// `header.stamp` in nanoseconds since the epoch (0 is common on
    /// `/tf_static`).
    pub stamp_ns: u64,
    /// `header.frame_id`: the parent frame.
    pub parent_frame: String,
    /// `child_frame_id`: the frame being placed.
    pub child_frame: String,
    /// `transform`: `p_parent = parent_from_child * p_child`, metres.
    pub parent_from_child: Isometry3<f64>,
}

/// A frame id as tf2 reads it: without one leading `/`.
pub fn normalize_frame_id(id: &str) -> &str {
    id.strip_prefix('/').unwrap_or(id)
}

/// Normalises `id` and checks it is neither empty nor longer than
/// [`MAX_FRAME_ID_LEN`]; the error is the reason.
fn checked_frame_id(id: &str) -> Result<&str, String> {
    let n = normalize_frame_id(id);
    if n.is_empty() {
        return Err(format!("a non-empty frame id, got `{id}`"));
    }
    if n.len() > MAX_FRAME_ID_LEN {
        let head: String = n.chars().take(32).collect();
        return Err(format!(
            "a frame id of at most {MAX_FRAME_ID_LEN} bytes, got {} bytes (`{head}...`)",
            n.len()
        ));
    }
    Ok(n)
}

/// Decodes a Zenoh payload (encapsulation header + CDR) holding a
/// `tf2_msgs/msg/TFMessage` (see the module documentation for what is
/// refused).
pub fn decode_tf_message(payload: &[u8]) -> Result<Vec<TransformStamped>> {
    let mut r = CdrReader::new(payload, TF_MESSAGE_TYPE)?;
    let at = r.position();
    // A TransformStamped takes at least 72 bytes: stamp 8, two string
    // lengths 8, seven float64 56.
    let n = r.seq_len("transforms", 72)?;
    if n > MAX_TRANSFORMS_PER_MESSAGE {
        return Err(Error::format(
            TF_MESSAGE_TYPE,
            format!("transforms length (byte {at})"),
            format!("at most {MAX_TRANSFORMS_PER_MESSAGE} transforms, got {n}"),
        ));
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let header = Header::read(&mut r)?;
        let child = r.string(&format!("transforms[{i}].child_frame_id"))?;
        let parent_from_child = super::odometry::read_isometry(
            &mut r,
            &format!("transforms[{i}].transform"),
            "translation",
            "rotation",
        )?;
        let parent = checked_frame_id(&header.frame_id)
            .map_err(|why| r.value_error(&format!("transforms[{i}].header.frame_id"), why))?;
        let child = checked_frame_id(&child)
            .map_err(|why| r.value_error(&format!("transforms[{i}].child_frame_id"), why))?;
        out.push(TransformStamped {
            stamp_ns: header.stamp_ns,
            parent_frame: parent.to_owned(),
            child_frame: child.to_owned(),
            parent_from_child,
        });
    }
    Ok(out)
}

/// How far back (ns) a transform's stamp may be behind the stored one for
/// it to be a late message (ignored) rather than the robot's clock jumping
/// back (it replaces): 1 s, far more than a transform is delayed on a
/// network, far less than a restarted simulation or a replayed bag jumps.
pub const CLOCK_JUMP_NS: u64 = 1_000_000_000;

/// One edge of a [`FrameTree`]: where a child frame is in its parent.
#[derive(Debug, Clone, PartialEq)]
struct Edge {
    parent: String,
    parent_from_child: Isometry3<f64>,
    stamp_ns: u64,
}

/// A robot's transform tree: for every child frame, its parent and the
/// latest `parent_from_child`. Frames are named as in [`TransformStamped`]
/// (normalised ids); at most `max_frames` frames, no cycles.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTree {
    max_frames: usize,
    /// Child frame to its edge.
    edges: HashMap<String, Edge>,
    /// Every frame that is a child or a parent, with the number of edges
    /// naming it (sorted, for [`FrameTree::frames`]).
    refs: BTreeMap<String, usize>,
}

impl FrameTree {
    /// An empty tree holding at most `max_frames` frames (parents and
    /// children counted once each).
    pub fn new(max_frames: usize) -> Self {
        Self {
            max_frames,
            edges: HashMap::new(),
            refs: BTreeMap::new(),
        }
    }

    /// The frame limit given to [`FrameTree::new`].
    pub fn max_frames(&self) -> usize {
        self.max_frames
    }

    /// Number of frames known (parents and children).
    pub fn len(&self) -> usize {
        self.refs.len()
    }

    /// True when no transform was inserted.
    pub fn is_empty(&self) -> bool {
        self.refs.is_empty()
    }

    /// The known frames, sorted.
    pub fn frames(&self) -> Vec<&str> {
        self.refs.keys().map(String::as_str).collect()
    }

    /// The parent of `frame` (normalised id), `None` for a root or an
    /// unknown frame.
    pub fn parent(&self, frame: &str) -> Option<&str> {
        self.edges
            .get(normalize_frame_id(frame))
            .map(|e| e.parent.as_str())
    }

    /// Stores `t` as the transform of its child frame, replacing the one
    /// stored unless that one has a later stamp by at most
    /// [`CLOCK_JUMP_NS`] (an older message arriving late is ignored, `Ok`).
    /// A stamp older than that is taken as the robot's clock jumping back
    /// (a restarted simulation, a bag played again, a `/tf_static` sent
    /// again with stamp 0) and replaces, as tf2 resets its buffer on a jump
    /// back in time. A child may move to another parent.
    ///
    /// Refused, with an error naming the frames: empty or over-long frame
    /// ids, a non-finite transform, a frame that is its own parent, a
    /// transform that would close a cycle (its parent already descends from
    /// its child), and a transform that would take the tree past
    /// `max_frames` frames ([`Error::ResourceExhausted`]).
    pub fn insert(&mut self, t: &TransformStamped) -> Result<()> {
        let parent = checked_frame_id(&t.parent_frame)
            .map_err(|why| Error::invalid("frame_id", format!("parent frame: {why}")))?;
        let child = checked_frame_id(&t.child_frame)
            .map_err(|why| Error::invalid("child_frame_id", format!("child frame: {why}")))?;
        let iso = &t.parent_from_child;
        let finite = iso.translation.vector.iter().all(|v| v.is_finite())
            && iso.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(Error::invalid(
                "transform",
                format!(
                    "a finite transform from `{child}` to `{parent}`, got translation \
                     ({}, {}, {}), rotation (x {}, y {}, z {}, w {})",
                    iso.translation.x,
                    iso.translation.y,
                    iso.translation.z,
                    iso.rotation.i,
                    iso.rotation.j,
                    iso.rotation.k,
                    iso.rotation.w
                ),
            ));
        }
        if parent == child {
            return Err(Error::invalid(
                "frame_id",
                format!("frame `{child}` cannot be its own parent"),
            ));
        }
        let old = self.edges.get(child);
        if old.is_some_and(|e| e.stamp_ns > t.stamp_ns && e.stamp_ns - t.stamp_ns <= CLOCK_JUMP_NS)
        {
            return Ok(());
        }
        // A cycle: walking up from the new parent reaches the child.
        let mut chain = vec![parent];
        let mut cur = parent;
        for _ in 0..=self.edges.len() {
            let Some(e) = self.edges.get(cur) else { break };
            cur = &e.parent;
            chain.push(cur);
            if cur == child {
                return Err(Error::invalid(
                    "frame_id",
                    format!(
                        "transform `{parent}` -> `{child}` would make a cycle: `{parent}` \
                         already descends from `{child}` ({})",
                        chain
                            .iter()
                            .rev()
                            .map(|f| format!("`{f}`"))
                            .collect::<Vec<_>>()
                            .join(" -> ")
                    ),
                ));
            }
        }
        // Frames after the insertion.
        let old_parent = old.map(|e| e.parent.as_str()).filter(|&p| p != parent);
        let freed = old_parent.is_some_and(|p| self.refs.get(p) == Some(&1));
        let added = usize::from(!self.refs.contains_key(child))
            + usize::from(!self.refs.contains_key(parent));
        let after = self.refs.len() + added - usize::from(freed);
        if after > self.max_frames {
            return Err(Error::ResourceExhausted {
                what: format!(
                    "transform tree: adding `{parent}` -> `{child}` would make {after} frames, \
                     the limit is {}",
                    self.max_frames
                ),
            });
        }
        let edge = Edge {
            parent: parent.to_owned(),
            parent_from_child: *iso,
            stamp_ns: t.stamp_ns,
        };
        match self.edges.insert(child.to_owned(), edge) {
            Some(prev) if prev.parent != parent => {
                self.release(&prev.parent);
                self.hold(parent);
            }
            Some(_) => {}
            None => {
                self.hold(child);
                self.hold(parent);
            }
        }
        Ok(())
    }

    /// Counts one more edge naming `frame`.
    fn hold(&mut self, frame: &str) {
        *self.refs.entry(frame.to_owned()).or_insert(0) += 1;
    }

    /// Counts one edge fewer naming `frame`, forgetting it at zero.
    fn release(&mut self, frame: &str) {
        if let Some(n) = self.refs.get_mut(frame) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.refs.remove(frame);
            }
        }
    }

    /// `frame` and its ancestors, each with `ancestor_from_frame`, nearest
    /// first (`frame` itself with the identity). Bounded by the number of
    /// edges.
    fn ancestors<'s>(&'s self, frame: &'s str) -> Vec<(&'s str, Isometry3<f64>)> {
        let mut out = vec![(frame, Isometry3::identity())];
        let mut cur = frame;
        let mut acc = Isometry3::identity();
        for _ in 0..=self.edges.len() {
            let Some(e) = self.edges.get(cur) else { break };
            acc = e.parent_from_child * acc;
            cur = &e.parent;
            out.push((cur, acc));
        }
        out
    }

    /// `target_from_source`: `p_target = T * p_source`, composed through the
    /// frames' nearest common ancestor. The identity when `target ==
    /// source` (after normalisation), known or not. When no chain joins them
    /// the error ([`Error::InvalidArgument`] on `frame_id`) names both frames,
    /// says which are unknown and lists the known frames.
    pub fn lookup(&self, target: &str, source: &str) -> Result<Isometry3<f64>> {
        let (target, source) = (normalize_frame_id(target), normalize_frame_id(source));
        if target == source {
            return Ok(Isometry3::identity());
        }
        let up_source: HashMap<&str, Isometry3<f64>> = self.ancestors(source).into_iter().collect();
        for (frame, frame_from_target) in self.ancestors(target) {
            if let Some(frame_from_source) = up_source.get(frame) {
                return Ok(frame_from_target.inverse() * frame_from_source);
            }
        }
        let unknown: Vec<String> = [target, source]
            .into_iter()
            .filter(|f| !self.refs.contains_key(*f))
            .map(|f| format!("`{f}`"))
            .collect();
        let unknown = match unknown.len() {
            0 => String::new(),
            1 => format!(" ({} is not a known frame)", unknown[0]),
            _ => format!(" ({} are not known frames)", unknown.join(" and ")),
        };
        Err(Error::invalid(
            "frame_id",
            format!(
                "no transform chain from `{source}` to `{target}`{unknown}; known frames: {}",
                self.known_frames()
            ),
        ))
    }

    /// Up to [`LISTED_FRAMES`] known frames for an error, "none" when empty.
    fn known_frames(&self) -> String {
        if self.refs.is_empty() {
            return "none".to_owned();
        }
        let mut s = self
            .refs
            .keys()
            .take(LISTED_FRAMES)
            .map(|f| format!("`{f}`"))
            .collect::<Vec<_>>()
            .join(", ");
        if self.refs.len() > LISTED_FRAMES {
            s.push_str(&format!(" and {} more", self.refs.len() - LISTED_FRAMES));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::encode::encode_tf_message;
    use nalgebra::{Point3, Vector3};

    fn tf(parent: &str, child: &str, stamp_ns: u64, iso: Isometry3<f64>) -> TransformStamped {
        TransformStamped {
            stamp_ns,
            parent_frame: parent.into(),
            child_frame: child.into(),
            parent_from_child: iso,
        }
    }

    fn shift(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    fn close(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
        (a.to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-12
    }

    #[test]
    fn ros_tf_round_trips_and_normalises_frames() {
        let rot = Isometry3::new(Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.0, 0.3, 1.2));
        let sent = [
            tf("/odom", "base_link", 5, shift(1.0, 2.0, 3.0)),
            tf("base_link", "/lidar", 1_700_000_000_000_000_001, rot),
        ];
        let got = decode_tf_message(&encode_tf_message(&sent).unwrap()).unwrap();
        assert_eq!(got.len(), 2);
        assert_eq!(
            (got[0].parent_frame.as_str(), got[0].child_frame.as_str()),
            ("odom", "base_link")
        );
        assert_eq!(got[1].child_frame, "lidar");
        assert_eq!(got[1].stamp_ns, 1_700_000_000_000_000_001);
        assert!(close(&got[1].parent_from_child, &rot));
        assert!(
            decode_tf_message(&encode_tf_message(&[]).unwrap())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn ros_tf_refuses_bad_frame_ids() {
        let long = "x".repeat(MAX_FRAME_ID_LEN + 1);
        for (parent, child, want) in [
            ("", "a", "transforms[0].header.frame_id"),
            ("/", "a", "non-empty frame id"),
            ("a", "", "transforms[0].child_frame_id"),
            ("a", long.as_str(), "at most 256 bytes, got 257"),
        ] {
            let p = encode_tf_message(&[tf(parent, child, 0, shift(0.0, 0.0, 0.0))]).unwrap();
            let e = decode_tf_message(&p).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        // 256 bytes after stripping the slash is fine.
        let ok = format!("/{}", "y".repeat(MAX_FRAME_ID_LEN));
        let p = encode_tf_message(&[tf(&ok, "a", 0, shift(0.0, 0.0, 0.0))]).unwrap();
        assert!(decode_tf_message(&p).is_ok());
    }

    #[test]
    fn ros_tf_tree_replaces_moves_and_counts() {
        let mut t = FrameTree::new(3);
        assert!(t.is_empty());
        t.insert(&tf("a", "b", 10, shift(1.0, 0.0, 0.0))).unwrap();
        t.insert(&tf("b", "c", 10, shift(0.0, 1.0, 0.0))).unwrap();
        assert_eq!(t.frames(), ["a", "b", "c"]);
        // An older stamp is ignored, a newer one replaces.
        t.insert(&tf("a", "b", 9, shift(5.0, 0.0, 0.0))).unwrap();
        let p = t.lookup("a", "c").unwrap() * Point3::origin();
        assert_eq!(p, Point3::new(1.0, 1.0, 0.0));
        t.insert(&tf("/a", "/b", 11, shift(2.0, 0.0, 0.0))).unwrap();
        let p = t.lookup("/a", "c").unwrap() * Point3::origin();
        assert_eq!(p, Point3::new(2.0, 1.0, 0.0));
        // A clock that jumps back by more than CLOCK_JUMP_NS (a replayed bag)
        // replaces; the stamps then run from there.
        let late = 11 + 2 * CLOCK_JUMP_NS;
        t.insert(&tf("a", "b", late, shift(3.0, 0.0, 0.0))).unwrap();
        t.insert(&tf("a", "b", late - CLOCK_JUMP_NS, shift(4.0, 0.0, 0.0)))
            .unwrap();
        let p = t.lookup("a", "c").unwrap() * Point3::origin();
        assert_eq!(p, Point3::new(3.0, 1.0, 0.0), "1 s late is still late");
        t.insert(&tf("a", "b", 11, shift(2.0, 0.0, 0.0))).unwrap();
        let p = t.lookup("a", "c").unwrap() * Point3::origin();
        assert_eq!(p, Point3::new(2.0, 1.0, 0.0), "a jump back replaces");
        // A fourth frame is refused...
        let e = t
            .insert(&tf("c", "d", 12, shift(0.0, 0.0, 1.0)))
            .unwrap_err();
        assert!(matches!(e, Error::ResourceExhausted { .. }), "{e}");
        assert!(
            e.to_string().contains("`c` -> `d` would make 4 frames"),
            "{e}"
        );
        // ...but moving `c` from `b` to a new root `d` frees nothing (`b`
        // is still `a`'s child), while moving `b` under new `d` frees `a`.
        assert!(t.insert(&tf("d", "c", 12, shift(0.0, 0.0, 1.0))).is_err());
        t.insert(&tf("d", "b", 12, shift(0.0, 0.0, 1.0))).unwrap();
        assert_eq!(t.frames(), ["b", "c", "d"]);
        assert_eq!(t.parent("b"), Some("d"));
        assert_eq!(t.len(), 3);
        // Unknown, self and non-finite.
        assert!(t.lookup("a", "c").is_err());
        let e = t
            .insert(&tf("x", "/x", 0, shift(0.0, 0.0, 0.0)))
            .unwrap_err();
        assert!(
            e.to_string().contains("`x` cannot be its own parent"),
            "{e}"
        );
        let e = t.insert(&tf("d", "b", 20, shift(f64::NAN, 0.0, 0.0)));
        assert!(e.unwrap_err().to_string().contains("finite"));
    }
}

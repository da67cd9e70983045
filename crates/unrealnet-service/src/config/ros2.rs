//! ROS 2 sections of the config: the outputs (`[ros2]`) and each robot's
//! sensor mount (`[robot_defaults]`, `[robots.NAME]`).
//!
//! Frames: x forward, y left, z up, metres; rotations are roll, pitch, yaw
//! in degrees about the parent's x, y, z (applied x first:
//! `R = Rz(yaw) * Ry(pitch) * Rx(roll)`), so a positive pitch tilts the
//! sensor's x axis down towards the ground.

use crate::core::sensor_view::SensorView;
use crate::error::{Error, Result};
use crate::query::{
    DEFAULT_UNKNOWN_HORIZON_S, DEFAULT_UNKNOWN_POLICY, UnknownPolicy, validate_unknown_horizon,
};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Largest ROS 2 domain id (rmw_zenoh and DDS accept 0..=232).
pub const MAX_DOMAIN_ID: u32 = 232;
/// Most `[robots.NAME]` sections.
pub const MAX_ROBOT_SECTIONS: usize = 4096;
/// Longest frame id accepted in the config (as in ROS messages).
pub const MAX_FRAME_ID_LEN: usize = 256;
/// Largest accepted mount offset, metres (a sensor on the robot, not a typo).
pub const MAX_MOUNT_OFFSET_M: f64 = 10.0;
/// Most boxes in one robot's `self_filter`.
pub const MAX_SELF_FILTER_BOXES: usize = 16;
/// Largest coordinate of a `self_filter` box, metres from the base origin.
pub const MAX_SELF_FILTER_COORD_M: f64 = 100.0;

/// `[ros2]`: every robot's fused map published as ROS 2 topics over Zenoh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    /// Publish at all (needs `zenoh.enabled`).
    pub publish: bool,
    /// The ROS 2 domain id of the rmw_zenoh keys and tokens, 0..=232.
    pub domain_id: u32,
    /// rmw_zenoh publications: typed keys, liveliness tokens, attachments.
    pub rmw_zenoh: bool,
    /// Bare keys `{bridge_prefix/}{robot}/{topic}` for zenoh-bridge-ros2dds.
    pub bridge: bool,
    /// Key segments before the bare keys (empty: none), e.g. `fleet`.
    pub bridge_prefix: String,
    /// The ROS node name in the liveliness tokens.
    pub node_name: String,
    /// `nav_msgs/msg/OccupancyGrid` topic, under the robot's namespace.
    pub occupancy_topic: String,
    /// `grid_map_msgs/msg/GridMap` topic, under the robot's namespace.
    pub grid_map_topic: String,
    /// `header.frame_id` of both messages: the frame of the robots' poses.
    pub frame_id: String,
    /// Robot profile (preset) of the occupancy values and the
    /// `traversability` layer.
    pub profile: String,
    /// Risk tolerance of the same, in (0, 1].
    pub risk_tolerance: f64,
    /// What cells without points within `unknown_horizon_s` are in both:
    /// `unknown` (OccupancyGrid -1, `traversability` NaN; the default),
    /// `lethal`, `inferred` or `free` (see `service::query`).
    pub unknown: UnknownPolicy,
    /// How long a cell stays measured after its latest scan with points, s,
    /// in (0, 3600].
    pub unknown_horizon_s: f64,
    /// Most publications per robot per second; updates in between are
    /// folded into the next one (the latest map is sent).
    pub max_rate_hz: f64,
    /// rmw_zenoh durability TRANSIENT_LOCAL (keep last 1), as ROS map
    /// topics are: each publisher keeps its latest map for subscribers that
    /// join later (Nav2's StaticLayer subscribes transient-local by
    /// default). `false`: volatile, nothing kept.
    pub transient_local: bool,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            publish: true,
            domain_id: 0,
            rmw_zenoh: true,
            bridge: true,
            bridge_prefix: String::new(),
            node_name: "unrealnet".into(),
            occupancy_topic: "traversability/occupancy".into(),
            grid_map_topic: "traversability/grid_map".into(),
            frame_id: "map".into(),
            profile: "spot".into(),
            risk_tolerance: 0.1,
            unknown: DEFAULT_UNKNOWN_POLICY,
            unknown_horizon_s: DEFAULT_UNKNOWN_HORIZON_S,
            max_rate_hz: 2.0,
            transient_local: true,
        }
    }
}

/// A ROS name (topic or node): segments of ASCII letters, digits and `_`,
/// not starting with a digit, separated by `/` (`allow_slash`).
fn check_ros_name(field: &str, name: &str, allow_slash: bool) -> Result<()> {
    let bad = |why: &str| Error::invalid(field, format!("`{name}` {why}"));
    if name.is_empty() || name.len() > 256 {
        return Err(bad("must have 1 to 256 characters"));
    }
    for seg in name.split('/') {
        if seg.is_empty() {
            return Err(bad(if allow_slash {
                "has an empty segment (no leading, trailing or double `/`)"
            } else {
                "must not contain `/`"
            }));
        }
        if !allow_slash && name.contains('/') {
            return Err(bad("must not contain `/`"));
        }
        if seg.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(bad("has a segment starting with a digit"));
        }
        if !seg.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
            return Err(bad("may hold only A-Z a-z 0-9 _ (and / between segments)"));
        }
    }
    Ok(())
}

/// A frame id: 1 to 256 printable ASCII characters without spaces.
pub fn check_frame_id(field: &str, frame: &str) -> Result<()> {
    if frame.is_empty()
        || frame.len() > MAX_FRAME_ID_LEN
        || !frame.bytes().all(|b| b.is_ascii_graphic())
    {
        return Err(Error::invalid(
            field,
            format!(
                "`{frame}` must be 1 to {MAX_FRAME_ID_LEN} printable ASCII characters without spaces"
            ),
        ));
    }
    Ok(())
}

impl Ros2Config {
    /// Checks the section (part of `Config::validate`).
    pub fn validate(&self) -> Result<()> {
        if self.domain_id > MAX_DOMAIN_ID {
            return Err(Error::invalid(
                "ros2.domain_id",
                format!("must be 0 to {MAX_DOMAIN_ID}, got {}", self.domain_id),
            ));
        }
        check_ros_name("ros2.node_name", &self.node_name, false)?;
        check_ros_name("ros2.occupancy_topic", &self.occupancy_topic, true)?;
        check_ros_name("ros2.grid_map_topic", &self.grid_map_topic, true)?;
        if self.occupancy_topic == self.grid_map_topic {
            return Err(Error::invalid(
                "ros2.grid_map_topic",
                "must differ from ros2.occupancy_topic",
            ));
        }
        check_frame_id("ros2.frame_id", &self.frame_id)?;
        if !self.bridge_prefix.is_empty()
            && (self.bridge_prefix.split('/').any(str::is_empty)
                || self.bridge_prefix.contains(['*', '$', '?', '#']))
        {
            return Err(Error::invalid(
                "ros2.bridge_prefix",
                format!(
                    "`{}` must be key segments without wildcards, e.g. fleet or fleet/site1",
                    self.bridge_prefix
                ),
            ));
        }
        crate::core::profile::RobotProfile::preset(&self.profile)
            .map_err(|e| Error::invalid("ros2.profile", e.to_string()))?;
        crate::core::traversability::validate_risk(self.risk_tolerance)
            .map_err(|e| Error::invalid("ros2.risk_tolerance", e.to_string()))?;
        validate_unknown_horizon("ros2.unknown_horizon_s", self.unknown_horizon_s)?;
        let r = self.max_rate_hz;
        if !(r.is_finite() && r > 0.0 && r <= 100.0) {
            return Err(Error::invalid(
                "ros2.max_rate_hz",
                format!("must be in (0, 100] publications per second, got {r}"),
            ));
        }
        Ok(())
    }

    /// The bare key of `topic` for `robot`: `{bridge_prefix/}{robot}/{topic}`.
    pub fn bridge_key(&self, robot: &str, topic: &str) -> String {
        if self.bridge_prefix.is_empty() {
            format!("{robot}/{topic}")
        } else {
            format!("{}/{robot}/{topic}", self.bridge_prefix)
        }
    }
}

/// A sensor mount: `base_from_sensor`, the sensor's pose in the robot's
/// base frame (`p_base = base_from_sensor * p_sensor`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountConfig {
    /// Sensor origin in the base frame, metres `[x, y, z]`.
    pub translation_m: [f64; 3],
    /// Roll, pitch, yaw in degrees (see the module docs); or give
    /// `rotation_xyzw`; neither: no rotation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_rpy_deg: Option<[f64; 3]>,
    /// Unit quaternion `[x, y, z, w]` (as in ROS messages).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_xyzw: Option<[f64; 4]>,
}

impl MountConfig {
    /// The checked transform; `field` names the section in errors.
    pub fn isometry(&self, field: &str) -> Result<Isometry3<f64>> {
        let t = self.translation_m;
        if !t
            .iter()
            .all(|v| v.is_finite() && v.abs() <= MAX_MOUNT_OFFSET_M)
        {
            return Err(Error::invalid(
                format!("{field}.translation_m"),
                format!("needs finite values within ±{MAX_MOUNT_OFFSET_M} m, got {t:?}"),
            ));
        }
        let rotation = match (self.rotation_rpy_deg, self.rotation_xyzw) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    field,
                    "give rotation_rpy_deg or rotation_xyzw, not both",
                ));
            }
            (Some(rpy), None) => {
                if !rpy.iter().all(|v| v.is_finite() && v.abs() <= 360.0) {
                    return Err(Error::invalid(
                        format!("{field}.rotation_rpy_deg"),
                        format!("needs finite angles within ±360 degrees, got {rpy:?}"),
                    ));
                }
                let [r, p, y] = rpy.map(f64::to_radians);
                UnitQuaternion::from_euler_angles(r, p, y)
            }
            (None, Some([x, y, z, w])) => {
                let q = Quaternion::new(w, x, y, z);
                let norm = q.norm();
                if !(norm.is_finite() && (norm - 1.0).abs() <= 1e-3) {
                    return Err(Error::invalid(
                        format!("{field}.rotation_xyzw"),
                        format!("must be a unit quaternion [x, y, z, w], its norm is {norm}"),
                    ));
                }
                UnitQuaternion::from_quaternion(q)
            }
            (None, None) => UnitQuaternion::identity(),
        };
        Ok(Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            rotation,
        ))
    }
}

/// One box of a robot's self filter: an axis-aligned box in the robot's
/// **base frame** (x forward, y left, z up; metres), e.g. the volume its own
/// legs or body sweep. Points of a cloud that fall inside it (after the
/// sensor's mount, `base_from_sensor`) are dropped before the model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfBox {
    /// The corner with the smallest coordinates, `[x, y, z]`, m.
    pub min_m: [f64; 3],
    /// The corner with the largest coordinates, `[x, y, z]`, m; above
    /// `min_m` on every axis.
    pub max_m: [f64; 3],
}

impl SelfBox {
    /// Checks the box named `field` (e.g. `robots.spot-1.self_filter[0]`):
    /// finite corners within ±[`MAX_SELF_FILTER_COORD_M`] m, `min_m` below
    /// `max_m` on every axis.
    pub fn validate(&self, field: &str) -> Result<()> {
        for (name, c) in [("min_m", self.min_m), ("max_m", self.max_m)] {
            if !c
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_SELF_FILTER_COORD_M)
            {
                return Err(Error::invalid(
                    format!("{field}.{name}"),
                    format!(
                        "needs finite values within ±{MAX_SELF_FILTER_COORD_M} m of the base origin, got {c:?}"
                    ),
                ));
            }
        }
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            if self.min_m[k] >= self.max_m[k] {
                return Err(Error::invalid(
                    format!("{field}.max_m"),
                    format!(
                        "must exceed min_m on every axis: on {axis} max {} <= min {}",
                        self.max_m[k], self.min_m[k]
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Whether `p` (base frame, m) lies inside the box (bounds included).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|k| self.min_m[k] <= p[k] && p[k] <= self.max_m[k])
    }
}

/// One robot's setup (`[robot_defaults]` or `[robots.NAME]`); every field
/// optional, a robot's own section overriding the defaults field by field.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// The robot's base frame (what its odometry is of). The latest
    /// odometry message's `child_frame_id` wins over this.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_frame: Option<String>,
    /// The frame the configured mount is for; unset: clouds in any frame
    /// without a transform from the robot's own /tf_static.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_frame: Option<String>,
    /// The sensor's mount.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_from_sensor: Option<MountConfig>,
    /// Boxes in the base frame whose points are dropped before the model
    /// (the robot's own body and legs), at most
    /// [`MAX_SELF_FILTER_BOXES`]. Unset: none (the default); a robot's own
    /// list replaces the defaults' list whole (`self_filter = []` turns a
    /// default filter off for that robot).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub self_filter: Option<Vec<SelfBox>>,
    /// How the robot carries its lidar (lowest beam, height above the
    /// ground): where its scans can see the floor, for the `in_view`
    /// unknown-cell policy (`crate::core::sensor_view`). Unset: that policy
    /// is refused for the robot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_view: Option<SensorView>,
}

/// A robot's setup with the defaults applied and the mount checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSetup {
    /// Configured base frame.
    pub base_frame: Option<String>,
    /// Frame of the configured mount (`None`: any).
    pub sensor_frame: Option<String>,
    /// Configured mount.
    pub base_from_sensor: Option<Isometry3<f64>>,
    /// Self-filter boxes, base frame (empty: no filter).
    pub self_filter: Vec<SelfBox>,
    /// How the robot carries its lidar (`None`: not configured).
    pub sensor_view: Option<SensorView>,
}

impl RobotConfig {
    /// Checks the section named `field`.
    pub fn validate(&self, field: &str) -> Result<()> {
        if let Some(f) = &self.base_frame {
            check_frame_id(&format!("{field}.base_frame"), f)?;
        }
        if let Some(f) = &self.sensor_frame {
            check_frame_id(&format!("{field}.sensor_frame"), f)?;
        }
        if let Some(m) = &self.base_from_sensor {
            m.isometry(&format!("{field}.base_from_sensor"))?;
        }
        if let Some(boxes) = &self.self_filter {
            if boxes.len() > MAX_SELF_FILTER_BOXES {
                return Err(Error::invalid(
                    format!("{field}.self_filter"),
                    format!("has {} boxes, at most {MAX_SELF_FILTER_BOXES}", boxes.len()),
                ));
            }
            for (i, b) in boxes.iter().enumerate() {
                b.validate(&format!("{field}.self_filter[{i}]"))?;
            }
        }
        if let Some(v) = &self.sensor_view {
            v.validate(&format!("{field}.sensor_view"))?;
        }
        Ok(())
    }
}

/// Checks `[robot_defaults]` and every `[robots.NAME]`.
pub fn validate_robots(
    defaults: &RobotConfig,
    robots: &BTreeMap<String, RobotConfig>,
) -> Result<()> {
    defaults.validate("robot_defaults")?;
    if robots.len() > MAX_ROBOT_SECTIONS {
        return Err(Error::invalid(
            "robots",
            format!("{} sections, at most {MAX_ROBOT_SECTIONS}", robots.len()),
        ));
    }
    for (name, r) in robots {
        crate::core::robot_id::check_robot_id(name)
            .map_err(|e| Error::invalid(format!("robots.{name}"), e.to_string()))?;
        r.validate(&format!("robots.{name}"))?;
    }
    Ok(())
}

/// `robot`'s setup: its section over the defaults (validated configs only,
/// so the mount is known to be valid).
pub fn robot_setup(
    defaults: &RobotConfig,
    robots: &BTreeMap<String, RobotConfig>,
    robot: &str,
) -> RobotSetup {
    let own = robots.get(robot);
    let pick =
        |f: fn(&RobotConfig) -> Option<&String>| own.and_then(f).or_else(|| f(defaults)).cloned();
    let mount = own
        .and_then(|r| r.base_from_sensor.as_ref())
        .or(defaults.base_from_sensor.as_ref());
    RobotSetup {
        base_frame: pick(|r| r.base_frame.as_ref()),
        sensor_frame: pick(|r| r.sensor_frame.as_ref()),
        base_from_sensor: mount.and_then(|m| m.isometry("base_from_sensor").ok()),
        self_filter: own
            .and_then(|r| r.self_filter.as_ref())
            .or(defaults.self_filter.as_ref())
            .cloned()
            .unwrap_or_default(),
        sensor_view: own.and_then(|r| r.sensor_view).or(defaults.sensor_view),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros2_defaults_validate_and_bad_names_are_refused() {
        Ros2Config::default().validate().unwrap();
        for (topic, why) in [
            ("/map", "empty segment"),
            ("a//b", "empty segment"),
            ("9map", "digit"),
            ("map-1", "A-Z"),
        ] {
            let c = Ros2Config {
                occupancy_topic: topic.into(),
                ..Default::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("ros2.occupancy_topic") && e.contains(why), "{e}");
        }
        let c = Ros2Config {
            domain_id: 233,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("domain_id"));
    }

    #[test]
    fn the_unknown_policy_defaults_to_unknown_and_its_horizon_is_checked() {
        let d = Ros2Config::default();
        assert_eq!(
            (d.unknown, d.unknown_horizon_s),
            (UnknownPolicy::Unknown, 10.0)
        );
        for h in [0.0, -1.0, f64::NAN, f64::INFINITY, 3600.5] {
            let c = Ros2Config {
                unknown_horizon_s: h,
                ..Default::default()
            };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("ros2.unknown_horizon_s"), "{h}: {e}");
        }
        let c: Ros2Config =
            toml::from_str("unknown = \"lethal\"\nunknown_horizon_s = 3600").unwrap();
        assert_eq!(
            (c.unknown, c.unknown_horizon_s),
            (UnknownPolicy::Lethal, 3600.0)
        );
        c.validate().unwrap();
        let e = toml::from_str::<Ros2Config>("unknown = \"maybe\"")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown") && e.contains("inferred") && e.contains("free"),
            "{e}"
        );
    }

    #[test]
    fn a_pitched_mount_tilts_x_down_and_sections_override_defaults() {
        let m = MountConfig {
            translation_m: [0.3, 0.0, 0.2],
            rotation_rpy_deg: Some([0.0, 10.0, 0.0]),
            rotation_xyzw: None,
        };
        let iso = m.isometry("robots.a.base_from_sensor").unwrap();
        let x_in_base = iso.rotation * nalgebra::Vector3::x();
        assert!(x_in_base.z < -0.17 && x_in_base.z > -0.18, "{x_in_base}");
        let defaults = RobotConfig {
            base_frame: Some("base_link".into()),
            ..Default::default()
        };
        let mut robots = BTreeMap::new();
        robots.insert(
            "a".to_string(),
            RobotConfig {
                base_from_sensor: Some(m.clone()),
                ..Default::default()
            },
        );
        validate_robots(&defaults, &robots).unwrap();
        let a = robot_setup(&defaults, &robots, "a");
        assert_eq!(a.base_frame.as_deref(), Some("base_link"));
        assert_eq!(a.base_from_sensor, Some(iso));
        assert_eq!(robot_setup(&defaults, &robots, "b").base_from_sensor, None);
        let both = MountConfig {
            rotation_xyzw: Some([0.0, 0.0, 0.0, 1.0]),
            ..m
        };
        let e = both.isometry("robots.a.base_from_sensor").unwrap_err();
        assert!(e.to_string().contains("not both"), "{e}");
    }

    #[test]
    fn self_filter_boxes_are_checked_and_a_robots_list_replaces_the_defaults() {
        let text = r#"
            [robot_defaults]
            self_filter = [ { min_m = [-0.5, -0.3, -0.7], max_m = [0.5, 0.3, 0.2] } ]
            [robots.spot-1]
            self_filter = []
            [robots.spot-2]
            base_frame = "base_link"
        "#;
        #[derive(Deserialize)]
        struct Robots {
            robot_defaults: RobotConfig,
            robots: BTreeMap<String, RobotConfig>,
        }
        let r: Robots = toml::from_str(text).unwrap();
        validate_robots(&r.robot_defaults, &r.robots).unwrap();
        let body = SelfBox {
            min_m: [-0.5, -0.3, -0.7],
            max_m: [0.5, 0.3, 0.2],
        };
        assert_eq!(
            robot_setup(&r.robot_defaults, &r.robots, "spot-2").self_filter,
            vec![body]
        );
        assert_eq!(
            robot_setup(&r.robot_defaults, &r.robots, "spot-1").self_filter,
            vec![],
            "an empty list of its own turns the default off"
        );
        assert!(
            robot_setup(&RobotConfig::default(), &BTreeMap::new(), "x")
                .self_filter
                .is_empty()
        );
        assert!(body.contains([0.5, 0.0, 0.0]) && !body.contains([0.51, 0.0, 0.0]));

        let check = |boxes: Vec<SelfBox>| {
            let mut robots = BTreeMap::new();
            robots.insert(
                "spot-1".to_string(),
                RobotConfig {
                    self_filter: Some(boxes),
                    ..Default::default()
                },
            );
            validate_robots(&RobotConfig::default(), &robots)
                .unwrap_err()
                .to_string()
        };
        let e = check(vec![
            body,
            SelfBox {
                min_m: [0.0, 0.0, 0.0],
                max_m: [0.0, 1.0, 1.0],
            },
        ]);
        assert!(
            e.contains("robots.spot-1.self_filter[1].max_m") && e.contains("on x"),
            "{e}"
        );
        let e = check(vec![SelfBox {
            min_m: [f64::NAN, 0.0, 0.0],
            max_m: [1.0, 1.0, 1.0],
        }]);
        assert!(e.contains("robots.spot-1.self_filter[0].min_m"), "{e}");
        let e = check(vec![SelfBox {
            min_m: [0.0, 0.0, 0.0],
            max_m: [1.0, 1.0, 101.0],
        }]);
        assert!(
            e.contains("self_filter[0].max_m") && e.contains("100"),
            "{e}"
        );
        let e = check(vec![body; MAX_SELF_FILTER_BOXES + 1]);
        assert!(
            e.contains("robots.spot-1.self_filter") && e.contains("at most 16"),
            "{e}"
        );
        let defaults = RobotConfig {
            self_filter: Some(vec![SelfBox {
                min_m: [1.0, 0.0, 0.0],
                max_m: [0.0, 1.0, 1.0],
            }]),
            ..Default::default()
        };
        let e = validate_robots(&defaults, &BTreeMap::new())
            .unwrap_err()
            .to_string();
        assert!(e.contains("robot_defaults.self_filter[0].max_m"), "{e}");
        let e = toml::from_str::<RobotConfig>("self_filter = [ { min_m = [0, 0, 0] } ]")
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_m"), "{e}");
    }

    #[test]
    fn a_sensor_view_is_checked_by_name_and_a_robots_own_wins() {
        #[derive(Deserialize)]
        struct Robots {
            robot_defaults: RobotConfig,
            robots: BTreeMap<String, RobotConfig>,
        }
        let text = r#"
            [robot_defaults]
            sensor_view = { lowest_beam_deg = -22.5, height_above_ground_m = 0.6 }
            [robots.tall-1]
            sensor_view = { lowest_beam_deg = -15.0, height_above_ground_m = 1.9 }
            [robots.spot-2]
            base_frame = "base_link"
        "#;
        let r: Robots = toml::from_str(text).unwrap();
        validate_robots(&r.robot_defaults, &r.robots).unwrap();
        let view = |robot| robot_setup(&r.robot_defaults, &r.robots, robot).sensor_view;
        assert_eq!(view("tall-1").map(|v| v.height_above_ground_m), Some(1.9));
        assert_eq!(view("spot-2").map(|v| v.lowest_beam_deg), Some(-22.5));
        assert_eq!(view("unlisted").map(|v| v.lowest_beam_deg), Some(-22.5));
        let bad = r#"
            [robot_defaults]
            [robots.tall-1]
            sensor_view = { lowest_beam_deg = -95.0, height_above_ground_m = 1.9 }
        "#;
        let r: Robots = toml::from_str(bad).unwrap();
        let e = validate_robots(&r.robot_defaults, &r.robots)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robots.tall-1.sensor_view.lowest_beam_deg"),
            "{e}"
        );
        let typo =
            "[robot_defaults]\nsensor_view = { lowest_beam = -15.0, height_above_ground_m = 1.0 }";
        assert!(
            toml::from_str::<Robots>(typo).is_err(),
            "unknown fields are refused"
        );
    }
}

//! Robot profiles: what a robot can walk over, as data.
//!
//! The network's features are robot-agnostic; a profile turns them into
//! traversability for one robot. A profile gives, per feature, an optional
//! critical value (the largest value the robot can handle, in the feature's
//! unit) and a weight `α_f` for the deterministic Fankhauser/Chilian cost.
//!
//! Profiles load from TOML:
//! ```toml
//! name = "my-robot"
//! inscribed_radius_m = 0.25      # optional, for Nav2's 253 "inscribed" cost
//! footprint_m = [1.1, 0.5]       # optional: body length (x) and width (y), m,
//!                                # the rectangle a path query checks
//! [critical]                     # feature name -> critical value
//! step = 0.20                    # m
//! slope = 0.44                   # rad
//! rough = 0.05                   # m
//! [weights]                      # optional; default: equal weights
//! step = 0.5
//! slope = 0.3
//! rough = 0.2
//! ```

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The presets' names and embedded TOML: the one list [`PRESETS`] and
/// [`RobotProfile::preset`] read.
const PRESET_TOML: [(&str, &str); 2] = [
    ("spot", include_str!("../profiles/spot.toml")),
    ("aliengo", include_str!("../profiles/aliengo.toml")),
];

/// Names of the preset profiles.
pub const PRESETS: [&str; 2] = [PRESET_TOML[0].0, PRESET_TOML[1].0];

/// The presets, parsed on first use (a parse error is a build's bug, kept
/// as text and reported by every [`RobotProfile::preset`]).
static PRESET_PROFILES: std::sync::LazyLock<std::result::Result<Vec<RobotProfile>, String>> =
    std::sync::LazyLock::new(|| {
        PRESET_TOML
            .iter()
            .map(|(name, text)| {
                RobotProfile::from_toml(
                    text,
                    &format!("crates/unrealnet-core/profiles/{name}.toml"),
                )
                .map_err(|e| e.to_string())
            })
            .collect()
    });

/// A robot's critical feature values and deterministic-cost weights. The
/// fields are private: a profile is built only by the validating
/// constructors ([`RobotProfile::new`], [`RobotProfile::preset`],
/// [`RobotProfile::from_toml`] and the like), so its invariants hold (at
/// least one critical value, each finite and > 0 for non-height features;
/// weights >= 0, zero without a critical value, summing to one).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotProfile {
    name: String,
    critical: [Option<f32>; FEATURE_COUNT],
    weights: [f32; FEATURE_COUNT],
    inscribed_radius_m: Option<f64>,
    footprint_m: Option<[f64; 2]>,
}

/// Largest footprint edge a profile or a path query accepts, m.
pub const MAX_FOOTPRINT_M: f64 = 5.0;

/// The TOML / JSON shape of a profile.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    name: String,
    #[serde(default)]
    inscribed_radius_m: Option<f64>,
    #[serde(default)]
    footprint_m: Option<[f64; 2]>,
    critical: BTreeMap<String, f64>,
    #[serde(default)]
    weights: BTreeMap<String, f64>,
}

impl RobotProfile {
    /// Name the profile is known by.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Per feature (layer order of [`Feature::ALL`]): the critical value in
    /// the feature's unit, or `None` when the feature does not limit the robot.
    pub fn critical(&self) -> &[Option<f32>; FEATURE_COUNT] {
        &self.critical
    }

    /// Per feature: weight `α_f` of the deterministic cost; zero for features
    /// without a critical value; the weights sum to one.
    pub fn weights(&self) -> &[f32; FEATURE_COUNT] {
        &self.weights
    }

    /// Radius of the circle inscribed in the robot's footprint (m): cells this
    /// close to a lethal cell get Nav2's "inscribed" cost. `None`: no inflation.
    pub fn inscribed_radius_m(&self) -> Option<f64> {
        self.inscribed_radius_m
    }

    /// Builds a profile from `(feature name, critical value)` pairs and
    /// optional weights (equal weights when empty), validating both.
    pub fn new(
        name: &str,
        critical: &BTreeMap<String, f64>,
        weights: &BTreeMap<String, f64>,
        inscribed_radius_m: Option<f64>,
    ) -> Result<Self> {
        if critical.is_empty() {
            return Err(Error::invalid(
                "critical",
                format!(
                    "a profile needs at least one critical value; features: {}",
                    Feature::ALL.map(Feature::name).join(", ")
                ),
            ));
        }
        let mut crit = [None; FEATURE_COUNT];
        for (k, &v) in critical {
            let f = Feature::from_name(k).map_err(|_| {
                Error::invalid(
                    format!("critical.{k}"),
                    format!(
                        "unknown feature; known: {}",
                        Feature::ALL.map(Feature::name).join(", ")
                    ),
                )
            })?;
            if !v.is_finite() || (!f.is_height() && v <= 0.0) {
                return Err(Error::invalid(
                    format!("critical.{k}"),
                    format!(
                        "must be {} ({}), got {v}",
                        if f.is_height() { "finite" } else { "> 0" },
                        f.unit()
                    ),
                ));
            }
            crit[f.index()] = Some(v as f32);
        }
        let mut w = [0f32; FEATURE_COUNT];
        if weights.is_empty() {
            for (i, c) in crit.iter().enumerate() {
                if c.is_some() {
                    w[i] = 1.0;
                }
            }
        } else {
            for (k, &v) in weights {
                let f = Feature::from_name(k)
                    .map_err(|_| Error::invalid(format!("weights.{k}"), "unknown feature"))?;
                if !(v.is_finite() && v >= 0.0) {
                    return Err(Error::invalid(
                        format!("weights.{k}"),
                        format!("must be >= 0, got {v}"),
                    ));
                }
                if crit[f.index()].is_none() {
                    return Err(Error::invalid(
                        format!("weights.{k}"),
                        "has a weight but no critical value",
                    ));
                }
                w[f.index()] = v as f32;
            }
        }
        let total: f32 = w.iter().sum();
        if total <= 0.0 || total.is_nan() {
            return Err(Error::invalid("weights", "must not all be zero"));
        }
        for x in &mut w {
            *x /= total;
        }
        if let Some(r) = inscribed_radius_m
            && !(r.is_finite() && (0.0..=5.0).contains(&r))
        {
            return Err(Error::invalid(
                "inscribed_radius_m",
                format!("must be in [0, 5] m, got {r}"),
            ));
        }
        Ok(Self {
            name: name.to_string(),
            critical: crit,
            weights: w,
            inscribed_radius_m,
            footprint_m: None,
        })
    }

    /// The profile with the robot's footprint: a rectangle `length_m` along
    /// its x (forward) by `width_m` along y (left), centred on the body
    /// origin; each edge in (0, [`MAX_FOOTPRINT_M`]] m.
    pub fn with_footprint(mut self, [length_m, width_m]: [f64; 2]) -> Result<Self> {
        for (name, v) in [("length", length_m), ("width", width_m)] {
            if !(v.is_finite() && v > 0.0 && v <= MAX_FOOTPRINT_M) {
                return Err(Error::invalid(
                    "footprint_m",
                    format!("the {name} must be in (0, {MAX_FOOTPRINT_M}] m, got {v}"),
                ));
            }
        }
        self.footprint_m = Some([length_m, width_m]);
        Ok(self)
    }

    /// The footprint rectangle `[length, width]` (m, body x and y), if known.
    pub fn footprint_m(&self) -> Option<[f64; 2]> {
        self.footprint_m
    }

    /// Parses a TOML profile; `source` names the file in errors.
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        let file: ProfileFile = toml::from_str(text).map_err(|e| {
            Error::format(
                source,
                "robot profile",
                format!("a valid profile ({})", e.message()),
            )
        })?;
        let p = Self::new(
            &file.name,
            &file.critical,
            &file.weights,
            file.inscribed_radius_m,
        )?;
        match file.footprint_m {
            Some(f) => p.with_footprint(f),
            None => Ok(p),
        }
    }

    /// A named preset: `spot` or `aliengo`, from the TOML files in
    /// `crates/unrealnet-core/profiles/` (embedded in the binary; the
    /// sources of each value are given there), parsed once per process.
    pub fn preset(name: &str) -> Result<Self> {
        let Some(i) = PRESETS.iter().position(|p| *p == name) else {
            return Err(Error::NotFound {
                what: format!("robot profile `{name}` (presets: {})", PRESETS.join(", ")),
            });
        };
        match &*PRESET_PROFILES {
            Ok(profiles) => Ok(profiles[i].clone()),
            Err(e) => Err(Error::internal("robot profile presets", e)),
        }
    }

    /// Critical values by feature name, for echoing back to callers.
    pub fn critical_by_name(&self) -> BTreeMap<String, f64> {
        Feature::ALL
            .iter()
            .filter_map(|f| self.critical[f.index()].map(|c| (f.name().to_string(), f64::from(c))))
            .collect()
    }
}

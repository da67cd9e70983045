//! The filter's settings and their defaults (the parent module's doc gives
//! the reasoning).

use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, Feature};

/// Default correlation of the errors of successive predictions of one cell
/// (the variance floor of the module doc): 0.5, so fusing many scans of a
/// place shrinks its stddev by at most √2 below a single prediction's.
pub const DEFAULT_ERROR_CORRELATION: f32 = 0.5;

/// Default process noise per feature, unit² per second (module doc, step
/// 1): heights and step 0.0025 m²/s (a stddev of 5 cm after 1 s unseen, 16 cm
/// after 10 s), slopes 0.0025 rad²/s, roughness 0.0004 m²/s. At 10 Hz a cell
/// seen every scan gains 0.016 m of stddev per scan before its update.
pub const DEFAULT_PROCESS_NOISE: [f32; FEATURE_COUNT] =
    [0.0025, 0.0025, 0.0025, 0.0025, 0.0004, 0.0025, 0.0004];

/// Default innovation gate, in stddevs of the map's estimate.
pub const DEFAULT_INNOVATION_GATE: f32 = 3.0;

/// Default time for which a measured cell ignores inferred values, s: 0.15,
/// about one scan at 10 Hz. A cell measured in the previous scan keeps its
/// value against the network's guess; from the second scan without points
/// on, a guess that contradicts it beyond the gate replaces it (floor mapped
/// before, now hidden behind the face of a box that was put there, takes
/// the box the network infers behind the face), and a consistent guess
/// fuses without making the cell surer.
pub const DEFAULT_OBSERVED_HOLD_S: f32 = 0.15;

/// Default least height by which a ray must pass below a cell's fused
/// elevation to clear it, m.
pub const DEFAULT_CLEARING_MARGIN_M: f32 = 0.1;

/// Default number of the elevation's stddevs a ray must pass below it.
pub const DEFAULT_CLEARING_SIGMAS: f32 = 2.0;

/// Cells before a ray's hit that it does not clear.
pub const CLEARING_END_CELLS: usize = 2;

/// Most returns one [`super::ScanUpdate`] may carry for visibility clearing.
pub const MAX_RAYS: usize = 4_000_000;

/// The filter's settings (module doc). [`FusionParams::validate`] bounds
/// every field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionParams {
    /// Correlation `ρ` of successive predictions' errors, in [0, 1].
    pub error_correlation: f32,
    /// Per feature (layer order), variance growth per second unseen,
    /// unit²/s, `>= 0` (0: the world is static for that feature).
    pub process_noise: [f32; FEATURE_COUNT],
    /// Innovation gate `g` in stddevs of the map's estimate, `> 0`; `+inf`
    /// turns re-initialisation off.
    pub innovation_gate: f32,
    /// How long a measured cell ignores inferred values, s, `>= 0`.
    pub observed_hold_s: f32,
    /// Visibility clearing on or off.
    pub clearing: bool,
    /// Least height a ray must pass below the fused elevation to clear, m.
    pub clearing_margin_m: f32,
    /// Stddevs of the fused elevation a ray must pass below it to clear.
    pub clearing_sigmas: f32,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self {
            error_correlation: DEFAULT_ERROR_CORRELATION,
            process_noise: DEFAULT_PROCESS_NOISE,
            innovation_gate: DEFAULT_INNOVATION_GATE,
            observed_hold_s: DEFAULT_OBSERVED_HOLD_S,
            clearing: true,
            clearing_margin_m: DEFAULT_CLEARING_MARGIN_M,
            clearing_sigmas: DEFAULT_CLEARING_SIGMAS,
        }
    }
}

impl FusionParams {
    /// The paper's filter: no process noise, no re-initialisation, no hold,
    /// no clearing, no variance floor (inferred updates still keep theirs).
    pub fn paper() -> Self {
        Self {
            error_correlation: 0.0,
            process_noise: [0.0; FEATURE_COUNT],
            innovation_gate: f32::INFINITY,
            observed_hold_s: 0.0,
            clearing: false,
            ..Self::default()
        }
    }

    /// Checks every field; errors name it (`error_correlation`,
    /// `process_noise.<feature>`, ...).
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.error_correlation) {
            return Err(Error::invalid(
                "error_correlation",
                format!("must lie in [0, 1], got {}", self.error_correlation),
            ));
        }
        for (f, &q) in Feature::ALL.iter().zip(&self.process_noise) {
            if !(q.is_finite() && (0.0..=1e3).contains(&q)) {
                return Err(Error::invalid(
                    format!("process_noise.{}", f.name()),
                    format!(
                        "must be a variance per second in [0, 1000] {}²/s, got {q}",
                        f.unit()
                    ),
                ));
            }
        }
        if self.innovation_gate.is_nan() || self.innovation_gate <= 0.0 {
            return Err(Error::invalid(
                "innovation_gate",
                format!(
                    "must be a positive number of stddevs (inf: off), got {}",
                    self.innovation_gate
                ),
            ));
        }
        let checks = [
            ("observed_hold_s", self.observed_hold_s, 86_400.0),
            ("clearing_margin_m", self.clearing_margin_m, 100.0),
            ("clearing_sigmas", self.clearing_sigmas, 100.0),
        ];
        for (field, v, max) in checks {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(Error::invalid(
                    field,
                    format!("must lie in [0, {max}], got {v}"),
                ));
            }
        }
        Ok(())
    }
}

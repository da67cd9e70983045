//! The procedural environments' parameters and their bounds.

use serde::{Deserialize, Serialize};
use unrealnet_core::error::{Error, Result};

/// Smallest accepted footprint edge (m).
pub const MIN_SIZE_M: f64 = 8.0;
/// Largest accepted footprint edge (m).
pub const MAX_SIZE_M: f64 = 100.0;
/// Largest accepted number of height-field lattice points, `(size_m / spacing_m)²`.
pub const MAX_LATTICE_POINTS: f64 = 6.4e7;
/// Height (m) above its foot up to which a vertical face is sampled at
/// `spacing_m`.
pub const FINE_FACE_HEIGHT_M: f64 = 0.3;
/// Height (m) above its foot up to which a vertical face is sampled at
/// 2 x `spacing_m` (above [`FINE_FACE_HEIGHT_M`]).
pub const MID_FACE_HEIGHT_M: f64 = 1.5;
/// Spacing multiplier of the coarsest surfaces: faces more than
/// [`MID_FACE_HEIGHT_M`] above their foot, ceilings and lintels.
pub const COARSE_SPACING_FACTOR: f64 = 4.0;

/// Parameters of a procedural environment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProceduralParams {
    /// Point spacing on the sampled surfaces (m), as in a registered and
    /// subsampled scanner cloud. Default 0.01 m; accepted 0.002-0.2 m.
    pub spacing_m: f64,
    /// Standard deviation of the Gaussian noise added to every point along z
    /// (height field) or the surface normal (faces, tubes, panels), in m.
    /// Default 0.002 m (a FARO Focus at 10-25 m); accepted 0-0.05 m.
    pub noise_m: f64,
    /// Edge of the square footprint (m). Default 24 m; accepted 8-100 m.
    pub size_m: f64,
}

impl Default for ProceduralParams {
    fn default() -> Self {
        Self {
            spacing_m: 0.01,
            noise_m: 0.002,
            size_m: 24.0,
        }
    }
}

impl ProceduralParams {
    /// Checks ranges and the point budget; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        if !(0.002..=0.2).contains(&self.spacing_m) {
            return Err(Error::invalid(
                "spacing_m",
                format!("must be in [0.002, 0.2] m, got {}", self.spacing_m),
            ));
        }
        if !(0.0..=0.05).contains(&self.noise_m) {
            return Err(Error::invalid(
                "noise_m",
                format!("must be in [0, 0.05] m, got {}", self.noise_m),
            ));
        }
        if !(MIN_SIZE_M..=MAX_SIZE_M).contains(&self.size_m) {
            return Err(Error::invalid(
                "size_m",
                format!(
                    "must be in [{MIN_SIZE_M}, {MAX_SIZE_M}] m, got {}",
                    self.size_m
                ),
            ));
        }
        let lattice = (self.size_m / self.spacing_m).powi(2);
        if lattice > MAX_LATTICE_POINTS {
            return Err(Error::invalid(
                "spacing_m",
                format!(
                    "{} m over a {} m footprint would sample {:.0} M ground points, more than \
                     the {:.0} M accepted; use a coarser spacing or a smaller size_m",
                    self.spacing_m,
                    self.size_m,
                    lattice / 1e6,
                    MAX_LATTICE_POINTS / 1e6
                ),
            ));
        }
        Ok(())
    }
}

//! The paper's noising pipeline (Appendix, Table "noising_params"), applied
//! to a simulated scan in range-image space, in the paper's order, after the
//! sensor's own scan pattern and followed by the sensor's own range noise:
//!
//! 0. **scan pattern** (sensors with [`ScanPattern::NonRepetitive`] only,
//!    e.g. `mid360`): keep the pixels this scan samples
//!    ([`LidarModel::pattern_mask`], one draw of `rng` seeds it). This is
//!    the sensor's geometry, not noise: it runs with `clean` too;
//! 1. **ceiling crop** (p = 0.5): drop returns more than `Δz_max ~ U[0.5, 1.0]`
//!    m above the sensor (z of the gravity-aligned frame);
//! 2. **robot mask** (p = 0.8): drop returns in one of four masks of legged
//!    robots and payloads (see [`RobotMask`]), chosen uniformly;
//! 3. **salt and pepper** (p = 1.0): each range is kept with probability
//!    `p_r = 0.999`, else replaced by `U(0, r_max = 10 m)`;
//! 4. **range noise** (p = 1.0): `r += N(0, σ = m r + c)`, `c = 0`,
//!    `m ~ U[0.001, 0.01]` per scan;
//! 5. **sensor range noise** (p = `sensor_noise_p`, 1.0; not in the paper):
//!    `r += N(0, σ_s)` with `σ_s = sqrt(σ_model² - σ_ref²)` (0 when
//!    negative), `σ_model` the model's datasheet precision
//!    ([`LidarModel::range_noise_m`]) and `σ_ref = sensor_noise_reference_m`
//!    (1.5 cm, the Ouster OS1's). The paper tuned stage 4 to make scans look
//!    like its Ouster's (it cites the Ouster datasheet), so stage 4 already
//!    stands for `σ_ref`; this stage adds only what a noisier sensor has
//!    beyond it (VLP-16 2.6 cm, Mid-360 1.3 cm, Ouster and XT32 nothing: a
//!    more precise sensor cannot be made so by adding noise). Where `σ_s` is
//!    0 the stage draws nothing, so Ouster scans are those of the paper's
//!    pipeline bit for bit. `sensor_noise_reference_m = 0` adds each
//!    sensor's full datasheet noise on top of stage 4.
//!
//! `clean` skips stages 1 to 5. Moving a return along its ray keeps its
//! direction. Ranges that noise pushes below the sensor's minimum are dropped
//! (as a real sensor reports nothing there), and counted.

#[cfg(doc)]
use crate::lidar::ScanPattern;
use crate::lidar::{LidarModel, Scan};
use crate::rng::Rng;
use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};
use unrealnet_core::error::{Error, Result};

/// Parameters of the noising stages; defaults are the paper's table (stages
/// 1-4) and, for the sensor's own noise (stage 5), the Ouster OS1 reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Skip stages 1-5 (the paper's "no-aug" ablation; a sensor's scan
    /// pattern, stage 0, still applies).
    pub clean: bool,
    /// Probability of applying the ceiling crop to a scan.
    pub ceiling_p: f64,
    /// Range of `Δz_max` (m above the sensor).
    pub ceiling_dz_max_m: [f64; 2],
    /// Probability of applying a robot mask to a scan.
    pub robot_mask_p: f64,
    /// Probability of applying salt-and-pepper noise to a scan.
    pub salt_pepper_p: f64,
    /// Probability that a return keeps its range.
    pub salt_pepper_keep_p: f64,
    /// Upper bound of the replacement range (m).
    pub salt_pepper_r_max_m: f64,
    /// Probability of applying range noise to a scan.
    pub range_noise_p: f64,
    /// Constant part `c` of the noise stddev (m).
    pub range_noise_c_m: f64,
    /// Range of the proportional part `m` of the noise stddev (per metre).
    pub range_noise_m: [f64; 2],
    /// Probability of applying the sensor's own range noise (stage 5).
    #[serde(default = "default_sensor_noise_p")]
    pub sensor_noise_p: f64,
    /// The range noise stddev stage 4 already stands for (m): stage 5 adds
    /// `sqrt(σ_model² - this²)`.
    #[serde(default = "default_sensor_noise_reference_m")]
    pub sensor_noise_reference_m: f64,
}

fn default_sensor_noise_p() -> f64 {
    1.0
}

fn default_sensor_noise_reference_m() -> f64 {
    0.015
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            clean: false,
            ceiling_p: 0.5,
            ceiling_dz_max_m: [0.5, 1.0],
            robot_mask_p: 0.8,
            salt_pepper_p: 1.0,
            salt_pepper_keep_p: 0.999,
            salt_pepper_r_max_m: 10.0,
            range_noise_p: 1.0,
            range_noise_c_m: 0.0,
            range_noise_m: [0.001, 0.01],
            sensor_noise_p: default_sensor_noise_p(),
            sensor_noise_reference_m: default_sensor_noise_reference_m(),
        }
    }
}

impl NoiseConfig {
    /// Checks probabilities and ranges; errors name the parameter.
    pub fn validate(&self) -> Result<()> {
        for (name, p) in [
            ("ceiling_p", self.ceiling_p),
            ("robot_mask_p", self.robot_mask_p),
            ("salt_pepper_p", self.salt_pepper_p),
            ("salt_pepper_keep_p", self.salt_pepper_keep_p),
            ("range_noise_p", self.range_noise_p),
            ("sensor_noise_p", self.sensor_noise_p),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Error::invalid(
                    format!("noise.{name}"),
                    format!("is a probability, got {p}"),
                ));
            }
        }
        for (name, [lo, hi]) in [
            ("ceiling_dz_max_m", self.ceiling_dz_max_m),
            ("range_noise_m", self.range_noise_m),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi) {
                return Err(Error::invalid(
                    format!("noise.{name}"),
                    format!("must be [lo, hi] with 0 <= lo <= hi, got [{lo}, {hi}]"),
                ));
            }
        }
        if self.salt_pepper_r_max_m.is_nan()
            || self.salt_pepper_r_max_m <= 0.0
            || self.range_noise_c_m.is_nan()
            || self.range_noise_c_m < 0.0
        {
            return Err(Error::invalid(
                "noise",
                "salt_pepper_r_max_m must be > 0 and range_noise_c_m >= 0",
            ));
        }
        if !(self.sensor_noise_reference_m >= 0.0 && self.sensor_noise_reference_m.is_finite()) {
            return Err(Error::invalid(
                "noise.sensor_noise_reference_m",
                format!(
                    "must be a finite stddev >= 0 m, got {}",
                    self.sensor_noise_reference_m
                ),
            ));
        }
        Ok(())
    }
}

/// The four robot self-occlusion masks, in range-image space. Each is a set
/// of (azimuth, elevation) regions of the sensor frame (azimuth 0 forward,
/// positive left; elevation positive up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotMask {
    /// Lidar on a mast at the rear of a Spot-sized body: the body hides
    /// everything below -12° over the front ±70°, the mast's own mount below
    /// -35° all around.
    SpotRearMast,
    /// Lidar centred on top of a Spot payload rail: the body hides below -25°
    /// front and back (±50° about 0° and 180°), the legs four 20°-wide wedges
    /// below -15° at ±45° and ±135°.
    SpotPayloadTop,
    /// Lidar on top of an AlienGo-sized body (smaller, lower): below -32°
    /// all around, plus a compute box behind (180° ± 40°) up to -5°.
    AlienGoTop,
    /// Lidar inside a roll cage on a payload: the body below -20° all round
    /// and four vertical cage bars 3° wide at ±30° and ±150°, all elevations.
    CagedPayload,
}

impl RobotMask {
    /// All four masks, in the order sampling picks from.
    pub const ALL: [RobotMask; 4] = [
        RobotMask::SpotRearMast,
        RobotMask::SpotPayloadTop,
        RobotMask::AlienGoTop,
        RobotMask::CagedPayload,
    ];

    /// True when the direction (rad) is hidden by the robot.
    pub fn hides(self, azimuth: f64, elevation: f64) -> bool {
        let deg = |v: f64| v.to_radians();
        // smallest angular distance between two azimuths
        let near = |a: f64, centre_deg: f64, half_deg: f64| {
            let d = (a - deg(centre_deg) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            d.abs() <= deg(half_deg)
        };
        match self {
            RobotMask::SpotRearMast => {
                (elevation < deg(-12.0) && near(azimuth, 0.0, 70.0)) || elevation < deg(-35.0)
            }
            RobotMask::SpotPayloadTop => {
                (elevation < deg(-25.0) && (near(azimuth, 0.0, 50.0) || near(azimuth, 180.0, 50.0)))
                    || (elevation < deg(-15.0)
                        && [45.0, -45.0, 135.0, -135.0]
                            .iter()
                            .any(|&c| near(azimuth, c, 10.0)))
            }
            RobotMask::AlienGoTop => {
                elevation < deg(-32.0) || (elevation < deg(-5.0) && near(azimuth, 180.0, 40.0))
            }
            RobotMask::CagedPayload => {
                elevation < deg(-20.0)
                    || [30.0, -30.0, 150.0, -150.0]
                        .iter()
                        .any(|&c| near(azimuth, c, 1.5))
            }
        }
    }

    /// The mask as a `beams x columns` image for `model` (true = hidden).
    pub fn image(self, model: &LidarModel) -> Vec<bool> {
        let mut out = vec![false; model.beams * model.columns];
        for row in 0..model.beams {
            let el = model.beam_elevation_rad(row);
            for col in 0..model.columns {
                out[row * model.columns + col] = self.hides(model.column_azimuth_rad(col), el);
            }
        }
        out
    }
}

/// What the pipeline did to one scan.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NoiseReport {
    /// Returns the scan pattern (stage 0) removed: pixels this scan did not
    /// sample.
    #[serde(default)]
    pub pattern_removed: usize,
    /// Returns before noising (after the scan pattern).
    pub returns_in: usize,
    /// `Δz_max` when the ceiling crop ran.
    pub ceiling_dz_max_m: Option<f64>,
    /// Returns removed by the ceiling crop.
    pub ceiling_removed: usize,
    /// The robot mask applied, if any.
    pub robot_mask: Option<RobotMask>,
    /// Returns removed by it.
    pub mask_removed: usize,
    /// Whether salt-and-pepper noise ran.
    pub salt_pepper: bool,
    /// How many ranges it replaced.
    pub salt_pepper_replaced: usize,
    /// The range-noise slope `m` when range noise ran.
    pub range_noise_m: Option<f64>,
    /// The stddev of the sensor's own range noise when stage 5 ran (m).
    #[serde(default)]
    pub sensor_noise_m: Option<f64>,
    /// Returns dropped because noise moved them below the minimum range.
    pub below_min_range: usize,
    /// Returns after noising.
    pub returns_out: usize,
}

/// Applies the pipeline to `scan` in place. `level_from_sensor` is the
/// sensor's roll/pitch (for the ceiling height); `rng` drives every choice.
pub fn apply(
    cfg: &NoiseConfig,
    model: &LidarModel,
    scan: &mut Scan,
    level_from_sensor: &UnitQuaternion<f64>,
    rng: &mut Rng,
) -> NoiseReport {
    let drop = |scan: &mut Scan, i: usize| {
        scan.range_m[i] = 0.0;
        scan.xyz_sensor[i] = [0.0; 3];
    };
    // 0. the sensor's scan pattern (not noise: also when clean)
    let mut pattern_removed = 0;
    if let Some(mask) = model.pattern_mask(rng) {
        for (i, sampled) in mask.into_iter().enumerate() {
            if !sampled && scan.range_m[i] > 0.0 {
                drop(scan, i);
                pattern_removed += 1;
            }
        }
    }
    let mut rep = NoiseReport {
        pattern_removed,
        returns_in: scan.returns(),
        ..NoiseReport::default()
    };
    if cfg.clean {
        rep.returns_out = rep.returns_in;
        return rep;
    }
    // 1. ceiling crop, on z of the gravity-aligned frame
    if rng.chance(cfg.ceiling_p) {
        let dz = rng.range(cfg.ceiling_dz_max_m[0], cfg.ceiling_dz_max_m[1]);
        rep.ceiling_dz_max_m = Some(dz);
        let row_z = level_from_sensor.to_rotation_matrix();
        let (r20, r21, r22) = (row_z[(2, 0)], row_z[(2, 1)], row_z[(2, 2)]);
        for i in 0..scan.range_m.len() {
            let p = scan.xyz_sensor[i];
            if scan.range_m[i] > 0.0
                && r20 * f64::from(p[0]) + r21 * f64::from(p[1]) + r22 * f64::from(p[2]) > dz
            {
                drop(scan, i);
                rep.ceiling_removed += 1;
            }
        }
    }
    // 2. robot mask
    if rng.chance(cfg.robot_mask_p) {
        let mask = RobotMask::ALL[rng.below(RobotMask::ALL.len() as u64) as usize];
        rep.robot_mask = Some(mask);
        for (i, hidden) in mask.image(model).into_iter().enumerate() {
            if hidden && scan.range_m[i] > 0.0 {
                drop(scan, i);
                rep.mask_removed += 1;
            }
        }
    }
    // 3. salt and pepper, 4. range noise: both move returns along their rays
    let salt = rng.chance(cfg.salt_pepper_p);
    rep.salt_pepper = salt;
    let slope = rng
        .chance(cfg.range_noise_p)
        .then(|| rng.range(cfg.range_noise_m[0], cfg.range_noise_m[1]));
    rep.range_noise_m = slope;
    // 5. the sensor's own noise beyond the reference stage 4 stands for; no
    // draw at all where there is none (Ouster: the paper's pipeline exactly)
    let excess = (model.range_noise_m.powi(2) - cfg.sensor_noise_reference_m.powi(2))
        .max(0.0)
        .sqrt();
    let sensor_sigma = (excess > 0.0 && rng.chance(cfg.sensor_noise_p)).then_some(excess);
    rep.sensor_noise_m = sensor_sigma;
    for i in 0..scan.range_m.len() {
        let r0 = scan.range_m[i];
        if r0 <= 0.0 {
            continue;
        }
        let mut r = f64::from(r0);
        if salt && !rng.chance(cfg.salt_pepper_keep_p) {
            r = rng.range(0.0, cfg.salt_pepper_r_max_m);
            rep.salt_pepper_replaced += 1;
        }
        if let Some(m) = slope {
            r += rng.normal() * (m * r + cfg.range_noise_c_m);
        }
        if let Some(sigma) = sensor_sigma {
            r += rng.normal() * sigma;
        }
        if r < model.min_range_m {
            drop(scan, i);
            rep.below_min_range += 1;
            continue;
        }
        let k = (r / f64::from(r0)) as f32;
        let p = &mut scan.xyz_sensor[i];
        *p = [p[0] * k, p[1] * k, p[2] * k];
        scan.range_m[i] = r as f32;
    }
    rep.returns_out = scan.returns();
    rep
}

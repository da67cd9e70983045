//! Traversability from feature maps, and its conversion into planner costs.
//!
//! * [`probabilistic`]: the paper's eq. (prob_trav2), the probability that every
//!   feature is below the robot's critical value, `Π_f Φ((c_f - μ_f) / σ_f)`,
//!   with the features taken as independent Gaussians.
//!   [`probabilistic_with`] evaluates the same probability (eq. prob_trav)
//!   under another [`Dependence`] between the features: `Comonotone` takes
//!   them as one underlying hazard (the Fréchet upper bound,
//!   `min_f Φ((c_f - μ_f) / σ_f)`). Step, slopes and roughnesses are all
//!   measures of the same surface, so their exceedances come together; on
//!   the calibration set the product is under-confident and the minimum
//!   nearly calibrated (docs/results_notes.md, "Features that fail
//!   together").
//! * [`deterministic`]: the Fankhauser / Chilian weighted sum, eq. (fank_trav),
//!   turned into a traversability in `[0, 1]` as Fankhauser et al. do:
//!   `1 - Σ_f α_f μ_f / c_f`, and 0 when any feature reaches its critical
//!   value. Negative feature values count as 0.
//!
//! Both return one value per cell in grid order, NaN where a feature the
//! profile uses has no value (unknown).
//!
//! A planner's **risk tolerance** `r` in `(0, 1]` is the largest probability
//! of a cell being untraversable that it accepts. [`nav2_costs`] grades the
//! accepted cells 0..=252 by `252 (1 - p) / r`, marks the rest lethal (254),
//! unknown cells 255 and, if the profile has an inscribed radius, non-lethal
//! cells within it of a lethal cell 253. [`occupancy_values`] maps the same to
//! ROS `OccupancyGrid` values: -1 unknown, 0..=99 graded, 100 lethal.

use crate::deadline::Deadline;
use crate::error::{Error, Result};
use crate::feature_map::{FEATURE_COUNT, FeatureMap};
use crate::grid::GridSpec;
use crate::profile::RobotProfile;

/// Standard deviations below this (in the feature's unit) are raised to it so
/// that an exact value at exactly the critical value gives Φ(0) = 0.5 and no
/// division by zero.
pub const MIN_STDDEV: f32 = 1e-6;

/// Nav2: free space.
pub const NAV2_FREE: u8 = 0;
/// Nav2: highest graded (non-lethal) cost.
pub const NAV2_MAX_GRADED: u8 = 252;
/// Nav2: inscribed in the robot's footprint of an obstacle.
pub const NAV2_INSCRIBED: u8 = 253;
/// Nav2: lethal obstacle.
pub const NAV2_LETHAL: u8 = 254;
/// Nav2: no information.
pub const NAV2_UNKNOWN: u8 = 255;

/// Which traversability function to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The paper's product of Gaussian CDFs.
    Probabilistic,
    /// The Fankhauser / Chilian weighted sum on the means.
    Deterministic,
}

/// How the per-feature probabilities `Φ_f = Φ((c_f - μ_f) / σ_f)` combine
/// into the probability that every feature is below its critical value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dependence {
    /// Independent features: `Π_f Φ_f` (the paper's eq. prob_trav2).
    #[default]
    Independent,
    /// Features that exceed together (comonotone): `min_f Φ_f`, the largest
    /// probability any dependence allows.
    Comonotone,
}

impl Dependence {
    /// Its name as written in model metadata (`independent`, `comonotone`).
    pub fn name(self) -> &'static str {
        match self {
            Dependence::Independent => "independent",
            Dependence::Comonotone => "comonotone",
        }
    }

    /// The dependence named `name`, if it is one.
    pub fn from_name(name: &str) -> Option<Self> {
        [Dependence::Independent, Dependence::Comonotone]
            .into_iter()
            .find(|d| d.name() == name)
    }
}

/// Traversability of every cell by `method`.
pub fn traversability(
    map: &FeatureMap,
    profile: &RobotProfile,
    method: Method,
) -> Result<Vec<f32>> {
    match method {
        Method::Probabilistic => probabilistic(map, profile),
        Method::Deterministic => deterministic(map, profile),
    }
}

/// `Π_f Φ((c_f - μ_f) / σ_f)` per cell over the features with a critical
/// value. A map without stddev layers is treated as exact (σ = [`MIN_STDDEV`]).
pub fn probabilistic(map: &FeatureMap, profile: &RobotProfile) -> Result<Vec<f32>> {
    probabilistic_with(map, profile, Dependence::Independent)
}

/// The probability that every feature with a critical value is below it,
/// per cell, with the features combined by `dependence`: the product of
/// [`probabilistic`], or `min_f Φ((c_f - μ_f) / σ_f)`. NaN where a used
/// feature is unknown; 1 where the profile uses no feature.
pub fn probabilistic_with(
    map: &FeatureMap,
    profile: &RobotProfile,
    dependence: Dependence,
) -> Result<Vec<f32>> {
    let n = map.grid.cell_count();
    let mut p = vec![1.0f32; n];
    let exact = vec![MIN_STDDEV; if map.stddev.is_some() { 0 } else { n }];
    for f in 0..FEATURE_COUNT {
        let Some(crit) = profile.critical()[f] else {
            continue;
        };
        let mu = &map.mean[f * n..(f + 1) * n];
        let sigma = match map.stddev.as_deref() {
            Some(s) => &s[f * n..(f + 1) * n],
            None => exact.as_slice(),
        };
        match dependence {
            Dependence::Independent => multiply_cdf(&mut p, mu, sigma, crit),
            Dependence::Comonotone => min_cdf(&mut p, mu, sigma, crit),
        }
    }
    Ok(p)
}

/// `p = min(p, Φ((crit - μ) / σ))` over a layer, NaN propagating, with the
/// same CDF as [`multiply_cdf`] (so one feature gives the same p either way).
fn min_cdf(p: &mut [f32], mu: &[f32], sigma: &[f32], crit: f32) {
    crate::simd::with_fma(MinCdf(p, mu, sigma, crit));
}

/// [`min_cdf`] as a [`crate::simd::FmaKernel`].
struct MinCdf<'a>(&'a mut [f32], &'a [f32], &'a [f32], f32);

impl crate::simd::FmaKernel for MinCdf<'_> {
    type Output = ();
    #[inline(always)]
    fn run<const FMA: bool>(self) {
        let MinCdf(p, mu, sigma, crit) = self;
        for ((p, &m), &s) in p.iter_mut().zip(mu).zip(sigma) {
            let q = norm_cdf_impl::<FMA>((crit - m) / s.max(MIN_STDDEV));
            *p = if p.is_nan() || q.is_nan() {
                f32::NAN
            } else {
                p.min(q)
            };
        }
    }
}

/// Probabilities below this are taken as 0, per feature factor and for the
/// running product, so that the loop never computes with subnormal floats
/// (which costs ~100x on x86).
pub const MIN_PROBABILITY: f32 = 1e-7;

/// `p *= Φ((crit - μ) / σ)` over a layer, on the widest vector unit the CPU
/// has (checked at run time, so one binary runs on any x86-64).
fn multiply_cdf(p: &mut [f32], mu: &[f32], sigma: &[f32], crit: f32) {
    crate::simd::with_fma(MultiplyCdf(p, mu, sigma, crit));
}

/// [`multiply_cdf_portable`] as a [`crate::simd::FmaKernel`].
struct MultiplyCdf<'a>(&'a mut [f32], &'a [f32], &'a [f32], f32);

impl crate::simd::FmaKernel for MultiplyCdf<'_> {
    type Output = ();
    #[inline(always)]
    fn run<const FMA: bool>(self) {
        multiply_cdf_portable::<FMA>(self.0, self.1, self.2, self.3);
    }
}

/// `FMA`: fuse the polynomials' multiply-adds (only where the CPU has FMA;
/// elsewhere `mul_add` would be a slow library call).
#[inline(always)]
fn multiply_cdf_portable<const FMA: bool>(p: &mut [f32], mu: &[f32], sigma: &[f32], crit: f32) {
    for ((p, &m), &s) in p.iter_mut().zip(mu).zip(sigma) {
        let z = (crit - m) / s.max(MIN_STDDEV);
        // NaN propagates: an unknown feature makes the cell unknown.
        let q = *p * norm_cdf_impl::<FMA>(z);
        *p = if q < 1e-30 { 0.0 } else { q };
    }
}

/// `a * b + c`, fused when `FMA`.
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// `1 - Σ_f α_f max(μ_f, 0) / c_f`, or 0 where any `μ_f >= c_f`.
pub fn deterministic(map: &FeatureMap, profile: &RobotProfile) -> Result<Vec<f32>> {
    let n = map.grid.cell_count();
    let mut cost = vec![0.0f32; n];
    let mut blocked = vec![false; n];
    for f in 0..FEATURE_COUNT {
        let Some(crit) = profile.critical()[f] else {
            continue;
        };
        let w = profile.weights()[f];
        let mu = &map.mean[f * n..(f + 1) * n];
        for ((c, b), &m) in cost.iter_mut().zip(blocked.iter_mut()).zip(mu) {
            *b |= m >= crit;
            // a NaN mean propagates into the cost
            *c += w * m.max(0.0) / crit + if m.is_nan() { f32::NAN } else { 0.0 };
        }
    }
    Ok(cost
        .iter()
        .zip(&blocked)
        .map(|(&c, &b)| {
            if c.is_nan() {
                f32::NAN
            } else if b {
                0.0
            } else {
                (1.0 - c).clamp(0.0, 1.0)
            }
        })
        .collect())
}

/// A planner's risk tolerance: the largest accepted probability that a cell
/// is untraversable, in (0, 1]. Checked once, where it enters
/// ([`Risk::new`]); the functions that take one do not check it again.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Risk(f64);

impl Risk {
    /// The tolerance `risk_tolerance`, refused outside (0, 1] (error names
    /// `risk_tolerance`).
    pub fn new(risk_tolerance: f64) -> Result<Self> {
        if risk_tolerance > 0.0 && risk_tolerance <= 1.0 {
            Ok(Risk(risk_tolerance))
        } else {
            Err(Error::invalid(
                "risk_tolerance",
                format!(
                    "is the largest accepted probability of a cell being untraversable and must be in (0, 1], got {risk_tolerance}"
                ),
            ))
        }
    }

    /// The probability, in (0, 1].
    pub fn get(self) -> f64 {
        self.0
    }
}

/// Checks a planner's risk tolerance ([`Risk::new`] without keeping it).
pub fn validate_risk(risk_tolerance: f64) -> Result<()> {
    Risk::new(risk_tolerance).map(drop)
}

/// Nav2 costs (grid order) from traversability probabilities.
pub fn nav2_costs(
    grid: &GridSpec,
    probability: &[f32],
    risk_tolerance: Risk,
    inscribed_radius_m: Option<f64>,
) -> Result<Vec<u8>> {
    nav2_costs_until(
        grid,
        probability,
        risk_tolerance,
        inscribed_radius_m,
        &Deadline::NONE,
    )
}

/// [`nav2_costs`] that stops with [`Error::DeadlineExceeded`] once
/// `deadline` passes (checked every few rows of the inflation).
pub fn nav2_costs_until(
    grid: &GridSpec,
    probability: &[f32],
    risk: Risk,
    inscribed_radius_m: Option<f64>,
    deadline: &Deadline,
) -> Result<Vec<u8>> {
    let risk_tolerance = risk.get();
    let scale = f64::from(NAV2_MAX_GRADED) / risk_tolerance;
    let mut cost: Vec<u8> = probability
        .iter()
        .map(|&p| {
            if p.is_nan() {
                return NAV2_UNKNOWN;
            }
            let risk = 1.0 - f64::from(p.clamp(0.0, 1.0));
            if risk > risk_tolerance {
                NAV2_LETHAL
            } else {
                (risk * scale).round().min(f64::from(NAV2_MAX_GRADED)) as u8
            }
        })
        .collect();
    if let Some(r) = inscribed_radius_m {
        deadline.check("the Nav2 costs")?;
        inflate_inscribed(grid, &mut cost, r, deadline)?;
    }
    Ok(cost)
}

/// Marks graded cells within `radius_m` of a lethal cell as inscribed: a disc
/// dilation done as, per row offset, a window count over row prefix sums of
/// the lethal cells (O(cells x disc rows), whatever the number of obstacles).
/// The inflation step of [`nav2_costs_until`], for callers that mark lethal
/// cells of their own first (the service's unknown-cell policy); `cost` is
/// in grid order, stopped with [`Error::DeadlineExceeded`] once `deadline`
/// passes.
pub fn inflate_inscribed(
    grid: &GridSpec,
    cost: &mut [u8],
    radius_m: f64,
    deadline: &Deadline,
) -> Result<()> {
    let n = grid.cells_per_side;
    if cost.len() != grid.cell_count() {
        return Err(Error::invalid(
            "cost",
            format!(
                "has {} cells, the grid has {}",
                cost.len(),
                grid.cell_count()
            ),
        ));
    }
    let radius_cells = radius_m / grid.cell_size_m;
    // + 1e-9: 0.3 / 0.1 is 2.9999999999999996 in floating point
    let reach = (radius_cells + 1e-9).floor() as isize;
    if reach == 0 {
        return Ok(());
    }
    let half: Vec<usize> = (-reach..=reach)
        .map(|dy| {
            ((radius_cells * radius_cells - (dy * dy) as f64)
                .max(0.0)
                .sqrt()
                + 1e-9)
                .floor() as usize
        })
        .collect();
    let mut prefix = vec![0u32; n * (n + 1)];
    for r in 0..n {
        for c in 0..n {
            prefix[r * (n + 1) + c + 1] =
                prefix[r * (n + 1) + c] + u32::from(cost[r * n + c] == NAV2_LETHAL);
        }
    }
    for r in 0..n {
        if r % 8 == 0 {
            deadline.check("the inscribed-radius inflation")?;
        }
        for c in 0..n {
            if cost[r * n + c] > NAV2_MAX_GRADED {
                continue;
            }
            let near = (-reach..=reach).zip(&half).any(|(dy, &h)| {
                let rr = r as isize + dy;
                if rr < 0 || rr >= n as isize {
                    return false;
                }
                let row = &prefix[rr as usize * (n + 1)..(rr as usize + 1) * (n + 1)];
                row[(c + h + 1).min(n)] > row[c.saturating_sub(h)]
            });
            if near {
                cost[r * n + c] = NAV2_INSCRIBED;
            }
        }
    }
    Ok(())
}

/// ROS `OccupancyGrid` values (grid order) from Nav2 costs: -1 unknown,
/// 100 lethal, 99 inscribed, graded costs scaled to 0..=98.
pub fn occupancy_values(nav2: &[u8]) -> Vec<i8> {
    nav2.iter()
        .map(|&c| match c {
            NAV2_UNKNOWN => -1,
            NAV2_LETHAL => 100,
            NAV2_INSCRIBED => 99,
            g => ((f64::from(g) * 98.0 / f64::from(NAV2_MAX_GRADED)).round()) as i8,
        })
        .collect()
}

/// The standard normal CDF, Φ(z), to 1e-7 absolute, NaN for NaN; values
/// below [`MIN_PROBABILITY`] are returned as 0 (z < -5.2).
///
/// Abramowitz & Stegun 26.2.17 (|error| < 7.5e-8): for `a = |z|`,
/// `Q(a) = φ(a) (b1 t + ... + b5 t^5)` with `t = 1 / (1 + 0.2316419 a)`, and
/// `Φ(z) = 1 - Q` for `z >= 0`, `Q` otherwise. Built from `f32` arithmetic
/// and an own `exp` only, so per-cell loops vectorise.
#[inline(always)]
pub fn norm_cdf(z: f32) -> f32 {
    norm_cdf_impl::<false>(z)
}

#[inline(always)]
fn norm_cdf_impl<const FMA: bool>(z: f32) -> f32 {
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    // Q(5.3) < MIN_PROBABILITY: clamping there keeps exp's argument normal.
    let a = z.abs().min(5.3);
    let t = 1.0 / madd::<FMA>(0.231_641_9, a, 1.0);
    let mut poly = 1.330_274_4;
    for c in [-1.821_256, 1.781_477_9, -0.356_563_78, 0.319_381_53] {
        poly = madd::<FMA>(poly, t, c);
    }
    let poly = poly * t;
    let q = INV_SQRT_2PI * fast_exp::<FMA>(-0.5 * a * a) * poly;
    let q = if q < MIN_PROBABILITY { 0.0 } else { q };
    let cdf = if z >= 0.0 { 1.0 - q } else { q };
    if z.is_nan() { f32::NAN } else { cdf }
}

/// `e^x` for `x` in about [-87, 0]; ~1e-7 relative accuracy, vectorisable.
#[inline(always)]
fn fast_exp<const FMA: bool>(x: f32) -> f32 {
    let x = x.max(-87.0);
    let y = x * std::f32::consts::LOG2_E;
    // round to nearest via the 1.5 * 2^23 trick (no libm call)
    let k = (y + 12_582_912.0) - 12_582_912.0;
    let f = (y - k) * std::f32::consts::LN_2; // |f| <= ln2 / 2
    // Taylor series of e^f to f^6 / 720, Horner form
    let mut p = 1.0 / 720.0;
    for c in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = madd::<FMA>(p, f, c);
    }
    // 2^k from the bits of the rounded sum: its low mantissa bits hold k
    // (integer ops only, so the loop stays vectorised).
    let bits = (y + 12_582_912.0)
        .to_bits()
        .wrapping_sub(0x4B40_0000)
        .wrapping_add(127)
        << 23;
    p * f32::from_bits(bits)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn erf_reference(x: f64) -> f64 {
        // Taylor series, fine for |x| < 3 at f64
        let mut sum = 0.0;
        let mut term = x;
        for n in 0..200 {
            sum += term / (2 * n + 1) as f64;
            term *= -x * x / (n + 1) as f64;
        }
        2.0 / std::f64::consts::PI.sqrt() * sum
    }

    #[test]
    fn vector_paths_match_the_scalar_cdf() {
        let n = 4099; // not a multiple of any vector width
        let mu: Vec<f32> = (0..n).map(|i| (i as f32 * 0.618).fract() - 0.2).collect();
        let sigma: Vec<f32> = (0..n)
            .map(|i| 0.01 + (i as f32 * 0.377).fract() * 0.2)
            .collect();
        let mut p = vec![1.0f32; n];
        multiply_cdf(&mut p, &mu, &sigma, 0.3);
        for i in 0..n {
            let want = norm_cdf((0.3 - mu[i]) / sigma[i]);
            assert!((p[i] - want).abs() < 1e-6, "cell {i}: {} vs {want}", p[i]);
        }
    }

    #[test]
    fn norm_cdf_matches_series() {
        for i in -400..=400 {
            let z = f64::from(i) / 100.0;
            let want = 0.5 * (1.0 + erf_reference(z / 2f64.sqrt()));
            let got = f64::from(norm_cdf(z as f32));
            assert!((got - want).abs() < 3e-7, "z={z}: {got} vs {want}");
        }
        assert_eq!(norm_cdf(f32::INFINITY), 1.0);
        assert!(norm_cdf(f32::NEG_INFINITY) < 1e-30);
        assert!(norm_cdf(f32::NAN).is_nan());
    }
}

use crate::common::Rng;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use unrealnet_core::fusion::{FuseStats, FusedMap, FusionParams, ScanUpdate};

/// One update at stamp 0 (no time passes: no process noise), no rays.
trait FuseAt {
    fn fuse_at(
        &mut self,
        p: &FeatureMap,
        world_from_grid: &Isometry3<f64>,
    ) -> unrealnet_core::Result<FuseStats>;
}

impl FuseAt for FusedMap {
    fn fuse_at(
        &mut self,
        p: &FeatureMap,
        world_from_grid: &Isometry3<f64>,
    ) -> unrealnet_core::Result<FuseStats> {
        self.fuse(&ScanUpdate::new(p, *world_from_grid, 0))
    }
}
use unrealnet_core::grid::GridSpec;

fn prediction(grid: GridSpec, mean: f32, sd: f32) -> FeatureMap {
    let n = grid.cell_count();
    FeatureMap::new(
        grid,
        vec![mean; FEATURE_COUNT * n],
        Some(vec![sd; FEATURE_COUNT * n]),
        vec![true; n],
    )
    .unwrap()
}

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

#[test]
fn variance_never_increases_and_equal_sigma_converges_to_the_mean() {
    let grid = GridSpec::new(1.0, 0.05).unwrap();
    let mut fused = FusedMap::new(grid).unwrap();
    fused.set_params(FusionParams::paper()).unwrap();
    let mut rng = Rng(3);
    let truth = 0.3;
    let mut values = Vec::new();
    let mut last_sd = f32::INFINITY;
    for k in 1..=200 {
        let z = truth + 0.05 * rng.normal() as f32;
        values.push(f64::from(z));
        let sd = 0.1;
        fused
            .fuse_at(&prediction(grid, z, sd), &Isometry3::identity())
            .unwrap();
        let (m, s) = fused.value_at(Feature::Step, [0.0, 0.0]).unwrap();
        assert!(s <= last_sd, "stddev grew: {last_sd} -> {s}");
        last_sd = s;
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert!(
            (f64::from(m) - mean).abs() < 1e-4,
            "k={k}: {m} vs running mean {mean}"
        );
        assert!((f64::from(s) - 0.1 / (k as f64).sqrt()).abs() < 1e-4);
    }
    let (m, _) = fused.value_at(Feature::Step, [0.0, 0.0]).unwrap();
    assert!((m - truth).abs() < 0.01);
}

#[test]
fn correlated_errors_floor_the_fused_variance_at_rho_times_the_prediction() {
    // The same biased prediction 50 times: the plain filter would claim
    // sigma / sqrt(50) = 0.014 around a wrong value; with rho = 0.5 the
    // stddev stops at sqrt(0.5) * 0.1 and the mean is unchanged.
    let grid = GridSpec::new(1.0, 0.05).unwrap();
    let mut fused = FusedMap::new(grid).unwrap();
    assert_eq!(
        fused.error_correlation(),
        unrealnet_core::fusion::DEFAULT_ERROR_CORRELATION
    );
    fused.set_error_correlation(0.5).unwrap();
    for _ in 0..50 {
        fused
            .fuse_at(&prediction(grid, 0.3, 0.1), &Isometry3::identity())
            .unwrap();
    }
    let (m, s) = fused.value_at(Feature::Terrain, [0.0, 0.0]).unwrap();
    assert!((m - 0.3).abs() < 1e-5, "{m}");
    assert!((s - 0.5f32.sqrt() * 0.1).abs() < 1e-5, "{s}");
    // a much surer prediction still lowers it, to its own floor
    fused
        .fuse_at(&prediction(grid, 0.3, 0.01), &Isometry3::identity())
        .unwrap();
    let (_, s2) = fused.value_at(Feature::Terrain, [0.0, 0.0]).unwrap();
    assert!(
        (s2 - 0.5f32.sqrt() * 0.01).abs() < 1e-6 || s2 <= 0.01,
        "{s2}"
    );
    assert!(
        fused.set_error_correlation(1.5).is_err() && fused.set_error_correlation(f32::NAN).is_err()
    );
}

#[test]
fn unequal_sigmas_weight_by_inverse_variance_and_never_raise_variance() {
    let grid = GridSpec::new(1.0, 0.05).unwrap();
    let mut fused = FusedMap::new(grid).unwrap();
    fused
        .set_params(FusionParams {
            error_correlation: unrealnet_core::fusion::DEFAULT_ERROR_CORRELATION,
            ..FusionParams::paper()
        })
        .unwrap();
    let mut rng = Rng(4);
    let mut last = f32::INFINITY;
    for _ in 0..50 {
        let sd = (0.01 + rng.uniform() * 1.0) as f32;
        fused
            .fuse_at(
                &prediction(grid, rng.uniform() as f32, sd),
                &Isometry3::identity(),
            )
            .unwrap();
        let (_, s) = fused.value_at(Feature::Rough, [0.1, 0.1]).unwrap();
        assert!(s <= last + 1e-9);
        last = s;
    }
    let mut two = FusedMap::new(grid).unwrap();
    two.set_params(FusionParams::paper()).unwrap();
    two.fuse_at(&prediction(grid, 0.0, 0.1), &Isometry3::identity())
        .unwrap();
    two.fuse_at(&prediction(grid, 1.0, 0.2), &Isometry3::identity())
        .unwrap();
    let (m, s) = two.value_at(Feature::Slope, [0.0, 0.0]).unwrap();
    // weights 1/0.01 and 1/0.04 -> 0.2 ; var 0.008
    assert!(
        (m - 0.2).abs() < 1e-5 && (s - 0.008f32.sqrt()).abs() < 1e-5,
        "{m} {s}"
    );
}

#[test]
fn scrolling_keeps_a_world_fixed_obstacle_in_its_world_cell() {
    let grid = GridSpec::new(4.0, 0.05).unwrap();
    let mut fused = FusedMap::new(grid).unwrap();
    let obstacle = [1.03, 0.52];
    // first scan: robot at origin facing +x sees the obstacle (step 0.4)
    let mut first = prediction(grid, 0.0, 0.05);
    let (r, c) = grid.cell_of(obstacle[0], obstacle[1]).unwrap();
    first.layer_mut(Feature::Step)[grid.index(r, c)] = 0.4;
    fused.fuse_at(&first, &pose(0.0, 0.0, 0.0, 0.0)).unwrap();
    // robot walks and turns; later scans see nothing (NaN) so nothing changes
    for (x, y, yaw) in [(0.33, -0.21, 0.3), (0.71, -0.46, 1.2), (-0.58, 0.37, -2.0)] {
        let mut blind = prediction(grid, f32::NAN, 0.05);
        let n = blind.mean().len();
        blind.set_stddev(Some(vec![f32::NAN; n])).unwrap();
        fused.fuse_at(&blind, &pose(x, y, 0.0, yaw)).unwrap();
        assert!((fused.grid().centre_xy_m()[0] - x).abs() <= 0.025 + 1e-9);
        let (m, _) = fused
            .value_at(Feature::Step, obstacle)
            .expect("obstacle stays mapped");
        assert!((m - 0.4).abs() < 1e-6, "obstacle moved: {m}");
        let (floor, _) = fused
            .value_at(Feature::Step, [obstacle[0] + 0.1, obstacle[1]])
            .unwrap();
        assert!(floor.abs() < 1e-6);
    }
    // a scan from a rotated pose lands in the right world cell too
    let mut turned = FusedMap::new(grid).unwrap();
    let yaw = std::f64::consts::FRAC_PI_2;
    let mut seen = prediction(grid, 0.0, 0.05);
    // robot at (0.5, 0) facing +y: the obstacle at world (0.52, 1.03) is
    // 1.03 m ahead and 2 cm to the right
    let (r, c) = grid.cell_of(1.03, -0.02).unwrap();
    seen.layer_mut(Feature::Step)[grid.index(r, c)] = 0.4;
    turned.fuse_at(&seen, &pose(0.5, 0.0, 0.0, yaw)).unwrap();
    assert!((turned.value_at(Feature::Step, [0.52, 1.03]).unwrap().0 - 0.4).abs() < 1e-6);
    // walking far away empties the window; back, the obstacle returns from
    // its world tile to its world cell (issue 29; it was forgotten before)
    let counts = fused.counts();
    fused.recentre([30.0, 0.0]).unwrap();
    assert!(fused.counts().iter().all(|&c| c == 0));
    assert!(fused.value_at(Feature::Step, obstacle).is_none());
    fused.recentre([-0.58, 0.37]).unwrap();
    let (m, _) = fused
        .value_at(Feature::Step, obstacle)
        .expect("the obstacle came back");
    assert!((m - 0.4).abs() < 1e-6, "{m}");
    assert_eq!(fused.counts(), counts);
}

#[test]
fn heights_fuse_in_the_world_frame_and_deterministic_maps_are_refused() {
    let grid = GridSpec::new(1.0, 0.05).unwrap();
    let mut fused = FusedMap::new(grid).unwrap();
    // terrain 0.6 m below the sensor, sensor 0.6 m above world z = 0.25
    fused
        .fuse_at(&prediction(grid, -0.6, 0.05), &pose(0.0, 0.0, 0.85, 0.4))
        .unwrap();
    let (t, _) = fused.value_at(Feature::Terrain, [0.1, 0.0]).unwrap();
    assert!((t - 0.25).abs() < 1e-5, "{t}");
    let (s, _) = fused.value_at(Feature::Step, [0.1, 0.0]).unwrap();
    assert!((s + 0.6).abs() < 1e-5, "step is frame-independent: {s}");
    let mut det = prediction(grid, 0.0, 0.1);
    det.set_stddev(None).unwrap();
    let e = fused
        .fuse_at(&det, &Isometry3::identity())
        .unwrap_err()
        .to_string();
    assert!(e.contains("stddev"), "{e}");
}

/// Brute-force reference for one update into an empty map: every map cell
/// takes the prediction cell under its centre (yaw and translation of the
/// pose), heights moved into the world with the full pose; cells off the
/// prediction, or under a NaN prediction, stay unobserved.
fn check_against_brute_force(
    map_grid: GridSpec,
    pred_grid: GridSpec,
    world_from_grid: Isometry3<f64>,
) {
    let pn = pred_grid.cell_count();
    let mut pred = prediction(pred_grid, 0.0, 0.0);
    let mut mean = pred.mean().to_vec();
    let mut sd = pred.stddev().unwrap().to_vec();
    for k in 0..FEATURE_COUNT {
        for i in 0..pn {
            // distinct per cell and feature; every 11th cell unobserved in one layer
            mean[k * pn + i] = if (i + k) % 11 == 0 {
                f32::NAN
            } else {
                (k * 1000 + i) as f32 * 1e-4
            };
            // and every 17th has a finite mean but no usable stddev
            sd[k * pn + i] = match (i + 2 * k) % 17 {
                0 => f32::NAN,
                1 => f32::INFINITY,
                _ => 0.01 + (i % 13) as f32 * 1e-3,
            };
        }
    }
    pred.mean_mut().copy_from_slice(&mean);
    pred.set_stddev(Some(sd)).unwrap();
    let mut fused = FusedMap::new(map_grid).unwrap();
    fused.fuse_at(&pred, &world_from_grid).unwrap();
    let g = *fused.grid();
    let (_, _, yaw) = world_from_grid.rotation.euler_angles();
    let t = world_from_grid.translation.vector;
    let (sin, cos) = yaw.sin_cos();
    let sd = pred.stddev().unwrap();
    let (mut seen, mut off) = (0, 0);
    for r in 0..g.cells_per_side() {
        for c in 0..g.cells_per_side() {
            let [xw, yw] = g.cell_centre(r, c);
            let (dx, dy) = (xw - t.x, yw - t.y);
            let (xg, yg) = (cos * dx + sin * dy, -sin * dx + cos * dy);
            let under = pred_grid.cell_of(xg, yg);
            for f in Feature::ALL {
                let got = fused.value_at(f, [xw, yw]);
                let k = f.index();
                let want = under.and_then(|(pr, pc)| {
                    let i = k * pn + pred_grid.index(pr, pc);
                    let h = pred.mean()[i];
                    (h.is_finite() && sd[i].is_finite()).then(|| {
                        let m = if f.is_height() {
                            let [xc, yc] = pred_grid.cell_centre(pr, pc);
                            (world_from_grid * nalgebra::Point3::new(xc, yc, f64::from(h))).z as f32
                        } else {
                            h
                        };
                        (m, sd[i])
                    })
                });
                match (got, want) {
                    (None, None) => off += 1,
                    (Some((m, s)), Some((wm, ws))) => {
                        assert!(
                            (m - wm).abs() < 1e-4 && (s - ws).abs() < 1e-6,
                            "{f:?} at ({r}, {c}): got ({m}, {s}), want ({wm}, {ws})"
                        );
                        seen += 1;
                    }
                    _ => panic!("{f:?} at ({r}, {c}): got {got:?}, want {want:?}"),
                }
            }
        }
    }
    assert!(
        seen > 0 && off > 0,
        "the case must have cells on and off the prediction: {seen} / {off}"
    );
}

#[test]
fn each_map_cell_takes_the_prediction_cell_under_its_centre() {
    let tilted = Isometry3::from_parts(
        Translation3::new(0.537, -0.261, 0.8),
        UnitQuaternion::from_euler_angles(0.05, -0.08, 0.7),
    );
    // prediction smaller than the map, larger than it, and the same size rotated by more than 90°
    check_against_brute_force(
        GridSpec::new(3.0, 0.05).unwrap(),
        GridSpec::new(2.0, 0.05).unwrap(),
        tilted,
    );
    check_against_brute_force(
        GridSpec::new(2.0, 0.05).unwrap(),
        GridSpec::new(3.0, 0.1).unwrap(),
        tilted,
    );
    check_against_brute_force(
        GridSpec::new(7.0, 0.05).unwrap(),
        GridSpec::new(7.0, 0.05).unwrap(),
        pose(-3.01, 2.22, 0.4, -2.3),
    );
}

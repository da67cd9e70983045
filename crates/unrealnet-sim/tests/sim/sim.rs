//! Simulated lidar, noising pipeline and label crops.

use crate::common::{lattice, median};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::feature_map::Feature;
use unrealnet_sim::dataset::{DatasetParams, Prepared, Split, generate_sample};
use unrealnet_sim::lidar::{LidarModel, SpatialIndex, simulate};
use unrealnet_sim::noise::{self, NoiseConfig, RobotMask};
use unrealnet_sim::rng::Rng;

/// Points on the six faces of an axis-aligned box room `[0, lx] x [0, ly] x [0, lz]`.
fn box_room(lx: f64, ly: f64, lz: f64, spacing: f64) -> PointCloud {
    let mut xyz = Vec::new();
    let steps = |l: f64| (l / spacing).round() as usize;
    for i in 0..=steps(lx) {
        for j in 0..=steps(ly) {
            let (x, y) = (i as f64 * spacing, j as f64 * spacing);
            xyz.push([x as f32, y as f32, 0.0]);
            xyz.push([x as f32, y as f32, lz as f32]);
        }
    }
    for k in 0..=steps(lz) {
        let z = k as f64 * spacing;
        for i in 0..=steps(lx) {
            let x = i as f64 * spacing;
            xyz.push([x as f32, 0.0, z as f32]);
            xyz.push([x as f32, ly as f32, z as f32]);
        }
        for j in 0..=steps(ly) {
            let y = j as f64 * spacing;
            xyz.push([0.0, y as f32, z as f32]);
            xyz.push([lx as f32, y as f32, z as f32]);
        }
    }
    PointCloud::from_xyz(xyz)
}

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// Median range of near-horizontal beams looking along azimuth `az_deg`.
fn range_towards(model: &LidarModel, scan: &unrealnet_sim::lidar::Scan, az_deg: f64) -> f32 {
    let mut v = Vec::new();
    for row in 0..model.beams {
        if model.beam_elevation_rad(row).abs() > 2f64.to_radians() {
            continue;
        }
        for col in 0..model.columns {
            let d = (model.column_azimuth_rad(col) - az_deg.to_radians() + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            if d.abs() < 0.5f64.to_radians() && scan.range_m[row * model.columns + col] > 0.0 {
                v.push(scan.range_m[row * model.columns + col]);
            }
        }
    }
    median(v)
}

#[test]
fn a_scan_from_the_middle_of_a_box_room_sees_the_walls_at_their_ranges() {
    let room = box_room(6.0, 4.0, 3.0, 0.02);
    let index = SpatialIndex::new(&room, 1.0).unwrap();
    let model = LidarModel::os1_64(1024).unwrap();
    for yaw_deg in [0.0f64, 30.0] {
        let scan = simulate(
            &model,
            &index,
            &pose(3.0, 2.0, 0.5, yaw_deg.to_radians()),
            20.0,
            0.02,
        );
        // in the sensor frame: the +x wall is 3 m away only at yaw 0
        if yaw_deg == 0.0 {
            for (az, want) in [(0.0, 3.0), (90.0, 2.0), (180.0, 3.0), (-90.0, 2.0)] {
                let got = f64::from(range_towards(&model, &scan, az));
                assert!((got - want).abs() < 0.02, "azimuth {az}: {got} vs {want}");
            }
        } else {
            // world +x is at sensor azimuth -30°: 3 / cos 30° to the far wall? no:
            // the ray along world +x hits x = 6 after 3 m
            let got = f64::from(range_towards(&model, &scan, -30.0));
            assert!((got - 3.0).abs() < 0.03, "{got}");
        }
        // every pixel has a return (a closed room) except beyond the field of view
        assert!(
            scan.returns() as f64 > 0.98 * (model.beams * model.columns) as f64,
            "{}",
            scan.returns()
        );
    }
}

#[test]
fn nothing_behind_a_surface_is_seen() {
    // a 1 m wide, 2 m tall panel 1.5 m in front of the sensor, room wall at 3 m
    let mut xyz = box_room(6.0, 4.0, 3.0, 0.02).into_xyz();
    for i in 0..=50 {
        for k in 0..=100 {
            xyz.push([4.5, 1.5 + i as f32 * 0.02, k as f32 * 0.02]);
        }
    }
    let cloud = PointCloud::from_xyz(xyz);
    let index = SpatialIndex::new(&cloud, 1.0).unwrap();
    let model = LidarModel::os1_64(1024).unwrap();
    let scan = simulate(&model, &index, &pose(3.0, 2.0, 0.5, 0.0), 20.0, 0.02);
    let got = range_towards(&model, &scan, 0.0);
    assert!(
        (got - 1.5).abs() < 0.02,
        "the panel, not the wall behind: {got}"
    );
    // no return in the panel's shadow comes from the wall (x = 6)
    for (i, p) in scan.xyz_sensor.iter().enumerate() {
        if scan.range_m[i] > 0.0 && p[1].abs() < 0.4 && p[2] > -0.4 && p[2] < 1.4 {
            assert!(p[0] < 1.6, "seen through the panel: {p:?}");
        }
    }
}

#[test]
fn each_noise_stage_hits_its_configured_rate() {
    let room = box_room(6.0, 4.0, 3.0, 0.03);
    let index = SpatialIndex::new(&room, 1.0).unwrap();
    let model = LidarModel::os1_64(512).unwrap();
    let at = pose(3.0, 2.0, 0.5, 0.0);
    let clean = simulate(&model, &index, &at, 20.0, 0.03);
    let cfg = NoiseConfig::default();
    let level = UnitQuaternion::identity();
    let mut rng = Rng::new(9);
    let (mut ceiling, mut masked, mut replaced, mut returns) = (0usize, 0usize, 0usize, 0usize);
    let mut mask_kinds = [0usize; 4];
    let mut z_err = Vec::new();
    let trials = 600;
    for _ in 0..trials {
        let mut scan = clean.clone();
        let rep = noise::apply(&cfg, &model, &mut scan, &level, &mut rng);
        ceiling += usize::from(rep.ceiling_dz_max_m.is_some());
        if let Some(m) = rep.robot_mask {
            masked += 1;
            mask_kinds[m as usize] += 1;
            // nothing remains inside the mask
            let img = m.image(&model);
            assert!(img.iter().zip(&scan.range_m).all(|(h, r)| !*h || *r == 0.0));
        }
        if let Some(dz) = rep.ceiling_dz_max_m {
            assert!((0.5..=1.0).contains(&dz));
            for i in 0..scan.range_m.len() {
                if clean.range_m[i] > 0.0 && f64::from(clean.xyz_sensor[i][2]) > dz {
                    assert_eq!(
                        scan.range_m[i], 0.0,
                        "a return above the ceiling crop survived"
                    );
                }
            }
        }
        replaced += rep.salt_pepper_replaced;
        returns += rep.returns_in - rep.ceiling_removed - rep.mask_removed;
        let m = rep.range_noise_m.expect("range noise has p = 1");
        assert!((0.001..=0.01).contains(&m));
        for i in (0..scan.range_m.len()).step_by(97) {
            if scan.range_m[i] > 0.0 && clean.range_m[i] > 0.0 {
                let r0 = f64::from(clean.range_m[i]);
                let e = (f64::from(scan.range_m[i]) - r0) / (m * r0);
                if e.abs() < 8.0 {
                    z_err.push(e); // normalised noise; salt-and-pepper outliers excluded
                }
            }
        }
    }
    let frac = |k: usize| k as f64 / trials as f64;
    assert!(
        (frac(ceiling) - 0.5).abs() < 0.07,
        "ceiling crop rate {}",
        frac(ceiling)
    );
    assert!(
        (frac(masked) - 0.8).abs() < 0.05,
        "robot mask rate {}",
        frac(masked)
    );
    assert!(
        mask_kinds.iter().all(|&k| k > masked / 8),
        "all four masks are used: {mask_kinds:?}"
    );
    let sp = replaced as f64 / returns as f64;
    assert!((sp - 0.001).abs() < 0.0002, "salt-and-pepper rate {sp}");
    let var = z_err.iter().map(|e| e * e).sum::<f64>() / z_err.len() as f64;
    assert!(
        (var.sqrt() - 1.0).abs() < 0.05,
        "range noise stddev / (m r) = {}",
        var.sqrt()
    );
    // the clean switch does nothing
    let mut scan = clean.clone();
    noise::apply(
        &NoiseConfig { clean: true, ..cfg },
        &model,
        &mut scan,
        &level,
        &mut rng,
    );
    assert_eq!(scan, clean);
}

#[test]
fn robot_masks_are_distinct_and_block_low_beams() {
    let model = LidarModel::os1_64(1024).unwrap();
    let imgs: Vec<Vec<bool>> = RobotMask::ALL.iter().map(|m| m.image(&model)).collect();
    for i in 0..4 {
        let hidden = imgs[i].iter().filter(|&&h| h).count();
        assert!(
            hidden > 1000 && hidden < imgs[i].len() / 2,
            "mask {i} hides {hidden}"
        );
        for j in 0..i {
            assert_ne!(imgs[i], imgs[j]);
        }
        // the top beam looking forward is never hidden
        assert!(!imgs[i][model.columns / 2]);
    }
}

#[test]
fn a_ramp_shows_its_slope_in_the_label_whatever_the_yaw() {
    let angle = 15f64.to_radians();
    let ramp = lattice(6.0, 0.02, |x, _| angle.tan() * x);
    let params = DatasetParams::default();
    let env = Prepared::new(&ramp, &params).unwrap();
    let cells = env.pose_cells(Split::Train, &params);
    assert!(!cells.is_empty());
    let model = LidarModel::os1_64(512).unwrap();
    let mut rng = Rng::new(5);
    let mut yaws = Vec::new();
    let mut total_points = 0;
    for _ in 0..4 {
        let s = generate_sample(
            &env,
            &params,
            &model,
            &NoiseConfig::default(),
            Split::Train,
            &cells,
            &mut rng,
        )
        .unwrap();
        let n = params.grid.cell_count();
        let slope = &s.label_mean[Feature::Slope.index() * n..(Feature::Slope.index() + 1) * n];
        let valid: Vec<f32> = slope
            .iter()
            .zip(&s.label_mask)
            .filter(|(_, m)| **m == 1)
            .map(|(v, _)| *v)
            .collect();
        assert!(valid.len() > 1000);
        let m = f64::from(median(valid)).to_degrees();
        assert!((m - 15.0).abs() < 0.5, "label slope {m} deg");
        // terrain relative to the sensor: the sampled height below it under
        // the robot (0.3..2.0 m; a 5 cm cell on a 15 degree ramp adds 1.4 cm)
        let centre = params.grid.cell_of(0.01, 0.01).unwrap();
        let t = s.label_mean[Feature::Terrain.index() * n + params.grid.index(centre.0, centre.1)];
        assert!(
            (t + s.sensor_height_m).abs() < 0.03,
            "terrain under the sensor {t}, height {}",
            s.sensor_height_m
        );
        assert!(
            (0.3..=2.0).contains(&s.sensor_height_m),
            "{}",
            s.sensor_height_m
        );
        yaws.push(s.world_from_sensor.rotation.euler_angles().2);
        total_points += s.points.len();
    }
    assert!(
        yaws.iter().any(|&y| (y - yaws[0]).abs() > 0.5),
        "yaws vary: {yaws:?}"
    );
    // (one pose, at the edge of this small ramp looking out over it, sees little)
    assert!(total_points > 5000, "{total_points} points");
}

#[test]
fn train_and_test_regions_never_overlap() {
    let floor = lattice(8.0, 0.03, |x, y| 0.02 * (x * 1.3).sin() * (y * 0.7).cos());
    let params = DatasetParams::default();
    let env = Prepared::new(&floor, &params).unwrap();
    let model = LidarModel::os1_64(512).unwrap();
    let mut rng = Rng::new(1);
    for split in [Split::Train, Split::Test] {
        let cells = env.pose_cells(split, &params);
        for _ in 0..3 {
            let s = generate_sample(
                &env,
                &params,
                &model,
                &NoiseConfig::default(),
                split,
                &cells,
                &mut rng,
            )
            .unwrap();
            let g = unrealnet_core::frames::world_from_gravity_aligned(&s.world_from_sensor);
            let world_x = |x: f64, y: f64| (g * nalgebra::Point3::new(x, y, 0.0)).x;
            let ok = |x: f64| match split {
                Split::Train => x < env.split_x_m - env.buffer_m,
                Split::Test => x >= env.split_x_m,
                Split::All => true,
            };
            assert!(ok(s.world_from_sensor.translation.x));
            for p in &s.points {
                assert!(
                    ok(world_x(f64::from(p[0]), f64::from(p[1]))),
                    "{split:?} input point across the split"
                );
            }
            let grid = params.grid;
            for r in 0..grid.cells_per_side() {
                for c in 0..grid.cells_per_side() {
                    if s.label_mask[grid.index(r, c)] == 1 {
                        let [x, y] = grid.cell_centre(r, c);
                        assert!(ok(world_x(x, y)), "{split:?} label cell across the split");
                    }
                }
            }
        }
    }
}

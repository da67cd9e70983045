//! Sensor models of the training-data simulator: beam layouts, fields of
//! view, the Mid-360's non-repetitive pattern, each sensor's range noise and
//! multi-sensor datasets.

use crate::it::common::lattice;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::process::Command;
use unrealnet::PointCloud;
use unrealnet::sim::lidar::{LidarModel, SENSOR_NAMES, Scan, ScanPattern, SpatialIndex, simulate};
use unrealnet::sim::noise::{self, NoiseConfig};
use unrealnet::sim::rng::Rng;

/// FNV-1a over a scan's ranges and points, bit for bit.
fn fnv(scan: &Scan) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |b: u32| {
        for x in b.to_le_bytes() {
            h = (h ^ u64::from(x)).wrapping_mul(0x100_0000_01b3);
        }
    };
    for (r, p) in scan.range_m.iter().zip(&scan.xyz_sensor) {
        eat(r.to_bits());
        for v in p {
            eat(v.to_bits());
        }
    }
    h
}

/// Points on the faces of the box `[0, l] x [0, l] x [0, lz]`.
fn room(l: f64, lz: f64, spacing: f64) -> PointCloud {
    let n = (l / spacing).round() as usize;
    let nz = (lz / spacing).round() as usize;
    let mut xyz = Vec::new();
    for i in 0..=n {
        let a = (i as f64 * spacing) as f32;
        for j in 0..=n {
            let b = (j as f64 * spacing) as f32;
            xyz.push([a, b, 0.0]);
            xyz.push([a, b, lz as f32]);
        }
        for k in 0..=nz {
            let z = (k as f64 * spacing) as f32;
            xyz.extend([[a, 0.0, z], [a, l as f32, z], [0.0, a, z], [l as f32, a, z]]);
        }
    }
    PointCloud::from_xyz(xyz)
}

fn level_pose(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
}

/// Elevations (deg) of a scan's returns, in the sensor frame.
fn elevations_deg(scan: &Scan) -> Vec<f64> {
    scan.range_m
        .iter()
        .zip(&scan.xyz_sensor)
        .filter(|(r, _)| **r > 0.0)
        .map(|(_, p)| {
            f64::from(p[2])
                .atan2(f64::from(p[0]).hypot(f64::from(p[1])))
                .to_degrees()
        })
        .collect()
}

/// The scan as the sensor delivers it: its pattern applied, no noise.
fn delivered(model: &LidarModel, mut scan: Scan, rng: &mut Rng) -> Scan {
    let cfg = NoiseConfig {
        clean: true,
        ..NoiseConfig::default()
    };
    noise::apply(&cfg, model, &mut scan, &UnitQuaternion::identity(), rng);
    scan
}

#[test]
fn ouster_scans_and_noise_are_bit_identical_to_the_single_model_simulator() {
    // hashes taken with the simulator before other sensors existed: the
    // Ouster models' scans and the paper's noising of them must not change
    let mut xyz = lattice(10.0, 0.03, |x, y| 0.05 * (x * 0.9).sin() * (y * 0.6).cos()).into_xyz();
    for k in 0..100 {
        for i in 0..300 {
            xyz.push([4.0, -5.0 + i as f32 * 0.03, k as f32 * 0.03]);
        }
    }
    let floor = PointCloud::from_xyz(xyz);
    let index = SpatialIndex::new(&floor, 1.0).unwrap();
    let at = Isometry3::from_parts(
        Translation3::new(0.3, -0.2, 0.6),
        UnitQuaternion::from_euler_angles(0.04, -0.03, 0.7),
    );
    let level = unrealnet::core::frames::level_from_sensor(&at);
    for (name, cols, returns, clean, noised) in [
        (
            "os1-64",
            1024,
            39147,
            0x0593_0408_8a44_dcac_u64,
            0xe74c_a24e_aa94_1104_u64,
        ),
        (
            "os1-128",
            2048,
            155_566,
            0x98a8_9329_271e_4510,
            0xa440_e27c_3fe5_4450,
        ),
        (
            "os1-64",
            512,
            19581,
            0x627c_1370_a257_0c94,
            0x87cd_6502_0529_8ba3,
        ),
    ] {
        let model = LidarModel::by_name(name, cols).unwrap();
        let scan = simulate(&model, &index, &at, 12.0, 0.03);
        assert_eq!(
            (scan.returns(), fnv(&scan)),
            (returns, clean),
            "{name} {cols}: the scan changed"
        );
        let mut n = scan.clone();
        let rep = noise::apply(
            &NoiseConfig::default(),
            &model,
            &mut n,
            &level,
            &mut Rng::new(3),
        );
        assert_eq!(fnv(&n), noised, "{name} {cols}: the noising changed");
        assert_eq!((rep.sensor_noise_m, rep.pattern_removed), (None, 0));
    }
}

#[test]
fn every_name_builds_and_column_rules_are_enforced() {
    for name in SENSOR_NAMES {
        let m = LidarModel::by_name(name, 0).unwrap();
        assert_eq!(m.name, name);
        assert!(m.range_noise_m > 0.0 && m.min_range_m < m.max_range_m);
    }
    let err = LidarModel::by_name("hdl64", 0).unwrap_err().to_string();
    for name in SENSOR_NAMES {
        assert!(err.contains(name), "{err}");
    }
    assert_eq!(LidarModel::by_name("os0-128", 0).unwrap().columns, 1024);
    assert_eq!(LidarModel::by_name("os0-128", 2048).unwrap().columns, 2048);
    assert_eq!(LidarModel::by_name("vlp16", 0).unwrap().columns, 1800);
    assert_eq!(LidarModel::by_name("vlp16", 900).unwrap().columns, 900);
    assert_eq!(LidarModel::by_name("xt32", 0).unwrap().columns, 2000);
    assert_eq!(LidarModel::by_name("mid360", 0).unwrap().columns, 1440);
    for (name, cols, needle) in [
        ("vlp16", 1024, "1800 or 900 or 3600"),
        ("xt32", 2048, "2000"),
        ("mid360", 2048, "1440"),
        ("os0-128", 1800, "512, 1024 or 2048"),
    ] {
        let e = LidarModel::by_name(name, cols).unwrap_err().to_string();
        assert!(e.contains(needle) && e.contains(name), "{name} {cols}: {e}");
    }
    // the Ouster models keep accepting their modes as before
    assert_eq!(
        LidarModel::os1_64(512).unwrap(),
        LidarModel::by_name("os1-64", 512).unwrap()
    );
    assert!(LidarModel::os1_128(1800).is_err());
}

#[test]
fn each_sensor_sees_exactly_its_field_of_view_in_a_large_room() {
    // 14 m x 14 m x 10 m room, sensor in the middle 4 m up: every direction
    // hits a surface within 10 m
    let cloud = room(14.0, 10.0, 0.04);
    let index = SpatialIndex::new(&cloud, 1.0).unwrap();
    let at = level_pose(7.0, 7.0, 4.0);
    for (name, top, bottom) in [
        ("os0-128", 45.0, -45.0),
        ("vlp16", 15.0, -15.0),
        ("xt32", 15.0, -16.0),
        ("mid360", 52.0, -7.0),
        ("os1-64", 22.5, -22.5),
    ] {
        let model = LidarModel::by_name(name, 0).unwrap();
        assert_eq!(
            (model.elevation_max_deg, model.elevation_min_deg),
            (top, bottom)
        );
        let spacing = model.beam_spacing_rad().to_degrees();
        let scan = delivered(
            &model,
            simulate(&model, &index, &at, 20.0, 0.04),
            &mut Rng::new(4),
        );
        let el = elevations_deg(&scan);
        let (hi, lo) = el
            .iter()
            .fold((f64::MIN, f64::MAX), |(h, l), &e| (h.max(e), l.min(e)));
        // returns lie within half a beam spacing of the outer beams, and reach them
        assert!(
            hi <= top + 0.5 * spacing + 0.05 && hi >= top - 0.5 * spacing,
            "{name}: highest return {hi}° vs {top}°"
        );
        assert!(
            lo >= bottom - 0.5 * spacing - 0.05 && lo <= bottom + 0.5 * spacing,
            "{name}: lowest return {lo}° vs {bottom}°"
        );
        // every row of a spinning sensor has returns all round
        if name != "mid360" {
            assert!(
                scan.returns() as f64 > 0.98 * (model.beams * model.columns) as f64,
                "{name}: {} returns",
                scan.returns()
            );
            for row in 0..model.beams {
                let seen = (0..model.columns)
                    .filter(|c| scan.range_m[row * model.columns + c] > 0.0)
                    .count();
                assert!(
                    seen as f64 > 0.95 * model.columns as f64,
                    "{name} row {row}: {seen}"
                );
            }
            // and each row's returns are at that beam's elevation
            for row in [0, model.beams / 2, model.beams - 1] {
                let want = model.beam_elevation_rad(row).to_degrees();
                for c in (0..model.columns).step_by(37) {
                    let i = row * model.columns + c;
                    if scan.range_m[i] > 0.0 {
                        let p = scan.xyz_sensor[i];
                        let e = f64::from(p[2])
                            .atan2(f64::from(p[0]).hypot(f64::from(p[1])))
                            .to_degrees();
                        assert!(
                            (e - want).abs() <= 0.5 * spacing + 0.05,
                            "{name} row {row}: {e}° vs {want}°"
                        );
                    }
                }
            }
        } else {
            // the Mid-360 delivers about its 20,000 points a frame, nothing below -7°
            let n = scan.returns();
            assert!((19_000..=21_000).contains(&n), "mid360: {n} returns");
            assert!(lo >= -7.3, "mid360 return at {lo}°");
        }
    }
}

#[test]
fn returns_on_an_open_floor_match_each_sensors_beam_geometry() {
    // a flat floor 20 m x 20 m, sensor 0.6 m up in the middle: a pixel hits
    // the floor iff its beam points down and meets z = 0 inside the square
    let half = 10.0;
    let h = 0.6;
    let floor = lattice(half, 0.03, |_, _| 0.0);
    let index = SpatialIndex::new(&floor, 1.0).unwrap();
    let at = level_pose(0.0, 0.0, h);
    let mut counts = std::collections::HashMap::new();
    for name in ["os1-128", "os0-128", "vlp16", "xt32", "mid360"] {
        let model = LidarModel::by_name(name, 0).unwrap();
        let clean = simulate(&model, &index, &at, 20.0, 0.03);
        // expected hits per pixel from the beam and column angles
        let mut want = 0.0;
        let mut weight = vec![1.0; model.beams * model.columns];
        if let ScanPattern::NonRepetitive {
            points_per_scan,
            centre_density,
        } = model.pattern
        {
            // the pattern's documented density: linear from the edge rows
            // (1) to the middle row (`centre_density`), `points_per_scan` in all
            let mid = 0.5 * (model.beams - 1) as f64;
            let w: Vec<f64> = (0..model.beams)
                .map(|r| 1.0 + (centre_density - 1.0) * (1.0 - (r as f64 - mid).abs() / mid))
                .collect();
            let scale = points_per_scan as f64 / (model.columns as f64 * w.iter().sum::<f64>());
            for (i, x) in weight.iter_mut().enumerate() {
                *x = w[i / model.columns] * scale;
            }
        }
        for row in 0..model.beams {
            let el = model.beam_elevation_rad(row);
            if el >= 0.0 {
                continue;
            }
            let d = h / (-el).tan();
            for col in 0..model.columns {
                let az = model.column_azimuth_rad(col);
                let (x, y) = (d * az.cos(), d * az.sin());
                // a margin keeps pixels straddling the floor's edge out of both counts
                let inside =
                    x.abs() < half - 0.1 && y.abs() < half - 0.1 && d.hypot(h) >= model.min_range_m;
                let near_edge = x.abs() < half + 0.1 && y.abs() < half + 0.1;
                if inside || near_edge {
                    want += weight[row * model.columns + col] * if inside { 1.0 } else { 0.5 };
                }
            }
        }
        let scan = delivered(&model, clean, &mut Rng::new(5));
        let got = scan.returns() as f64;
        assert!(
            (got - want).abs() < 0.04 * want + 4.0 * want.sqrt(),
            "{name}: {got} returns on the floor, beam geometry says {want:.0}"
        );
        // the rings lie where the beams meet the floor (exact rays; the
        // Ouster OS1 models keep the nearest point of each pixel's band)
        if model.exact_rays {
            for row in 0..model.beams {
                let el = model.beam_elevation_rad(row);
                let want = if el < 0.0 {
                    h / (-el).tan()
                } else {
                    f64::INFINITY
                };
                if want > half - 0.5 || want < 0.5 {
                    continue;
                }
                let d: Vec<f32> = (0..model.columns)
                    .map(|c| row * model.columns + c)
                    .filter(|&i| scan.range_m[i] > 0.0)
                    .map(|i| f32::hypot(scan.xyz_sensor[i][0], scan.xyz_sensor[i][1]))
                    .collect();
                // a point is seen within one point spacing (3 cm, 4.2 cm on
                // the lattice's diagonal) of its ray, the nearest such: up to
                // that / sin(-el) short on a floor
                let got = f64::from(crate::it::common::median(d));
                let short = 0.042 / (-el).sin();
                assert!(
                    got <= 1.01 * want && got >= 0.99 * want - short,
                    "{name} row {row} ({:.2}°): ring at {got:.3} m, beam meets the floor at {want:.3} m",
                    el.to_degrees()
                );
            }
        }
        counts.insert(name, got);
    }
    // a VLP-16 gets a fraction of an OS1-128's floor returns; the Mid-360,
    // which looks at most 7° down, fewer still at this height
    assert!(counts["vlp16"] < 0.25 * counts["os1-128"], "{counts:?}");
    assert!(
        counts["xt32"] < 0.5 * counts["os1-128"] && counts["xt32"] > counts["vlp16"],
        "{counts:?}"
    );
    assert!(counts["os0-128"] > counts["os1-128"], "{counts:?}");
    assert!(counts["mid360"] < counts["vlp16"], "{counts:?}");
}

#[test]
fn the_mid360_pattern_is_non_repetitive_across_rngs_and_repeats_for_the_same_rng() {
    let model = LidarModel::by_name("mid360", 0).unwrap();
    let a = model.pattern_mask(&mut Rng::new(1)).unwrap();
    let b = model.pattern_mask(&mut Rng::new(1)).unwrap();
    let mut rng = Rng::new(2);
    let c = model.pattern_mask(&mut rng).unwrap();
    let d = model.pattern_mask(&mut rng).unwrap();
    assert_eq!(a, b, "the same rng gives the same pattern");
    for (x, y) in [(&a, &c), (&c, &d)] {
        let shared = x.iter().zip(y).filter(|(p, q)| **p && **q).count();
        let n = x.iter().filter(|&&p| p).count();
        // independent patterns share about p of their pixels, not all
        assert!(shared < n / 3, "{shared} of {n} pixels shared");
    }
    // about 20,000 pixels per scan, denser in the middle rows than at the edges
    for m in [&a, &c, &d] {
        let n = m.iter().filter(|&&p| p).count();
        assert!((19_400..=20_600).contains(&n), "{n} sampled pixels");
    }
    let row_count = |rows: std::ops::Range<usize>| -> usize {
        rows.map(|r| {
            a[r * model.columns..(r + 1) * model.columns]
                .iter()
                .filter(|&&p| p)
                .count()
        })
        .sum()
    };
    let (edge, middle) = (row_count(0..10) + row_count(109..119), row_count(49..69));
    let ratio = middle as f64 / edge as f64;
    assert!((1.7..2.2).contains(&ratio), "centre / edge density {ratio}");
    // the spinning sensors have no pattern and draw nothing
    let mut r = Rng::new(3);
    assert!(
        LidarModel::by_name("xt32", 0)
            .unwrap()
            .pattern_mask(&mut r)
            .is_none()
    );
    assert_eq!(r.next_u64(), Rng::new(3).next_u64());
    // through the pipeline: a sample's pattern follows its rng
    let floor = lattice(8.0, 0.03, |x, _| 0.3 * x);
    let index = SpatialIndex::new(&floor, 1.0).unwrap();
    let clean = simulate(&model, &index, &level_pose(0.0, 0.0, 0.5), 12.0, 0.03);
    let pixels = |s: &Scan| -> Vec<bool> { s.range_m.iter().map(|&r| r > 0.0).collect() };
    let (s1, s1b, s2) = (
        delivered(&model, clean.clone(), &mut Rng::new(8)),
        delivered(&model, clean.clone(), &mut Rng::new(8)),
        delivered(&model, clean.clone(), &mut Rng::new(9)),
    );
    assert_eq!(s1, s1b);
    assert_ne!(pixels(&s1), pixels(&s2));
    assert!(
        s1.returns() > 1000 && s1.returns() < clean.returns() / 3,
        "{} of {}",
        s1.returns(),
        clean.returns()
    );
}

#[test]
fn each_sensor_adds_its_range_noise_beyond_the_ouster_reference() {
    let cloud = room(8.0, 4.0, 0.03);
    let index = SpatialIndex::new(&cloud, 1.0).unwrap();
    let at = level_pose(4.0, 4.0, 1.5);
    let only_sensor = NoiseConfig {
        ceiling_p: 0.0,
        robot_mask_p: 0.0,
        salt_pepper_p: 0.0,
        range_noise_p: 0.0,
        ..NoiseConfig::default()
    };
    let stddev = |model: &LidarModel, cfg: &NoiseConfig| -> (f64, Option<f64>) {
        let clean = simulate(model, &index, &at, 10.0, 0.03);
        let mut scan = clean.clone();
        let rep = noise::apply(
            cfg,
            model,
            &mut scan,
            &UnitQuaternion::identity(),
            &mut Rng::new(6),
        );
        let d: Vec<f64> = clean
            .range_m
            .iter()
            .zip(&scan.range_m)
            .filter(|(a, b)| **a > 0.0 && **b > 0.0)
            .map(|(a, b)| f64::from(*b) - f64::from(*a))
            .collect();
        (
            (d.iter().map(|e| e * e).sum::<f64>() / d.len() as f64).sqrt(),
            rep.sensor_noise_m,
        )
    };
    let reference = only_sensor.sensor_noise_reference_m;
    for (name, sigma) in [
        ("vlp16", 0.03),
        ("mid360", 0.02),
        ("xt32", 0.01),
        ("os0-128", 0.015),
        ("os1-64", 0.015),
    ] {
        let model = LidarModel::by_name(name, 0).unwrap();
        assert_eq!(model.range_noise_m, sigma, "{name}");
        let excess = (sigma * sigma - reference * reference).max(0.0).sqrt();
        let (got, rep) = stddev(&model, &only_sensor);
        if excess == 0.0 {
            assert_eq!(
                (got, rep),
                (0.0, None),
                "{name} is no noisier than the reference"
            );
        } else {
            assert_eq!(rep, Some(excess));
            assert!(
                (got / excess - 1.0).abs() < 0.05,
                "{name}: {got} vs {excess}"
            );
        }
        // with no reference, the full datasheet noise
        let (full, _) = stddev(
            &model,
            &NoiseConfig {
                sensor_noise_reference_m: 0.0,
                ..only_sensor.clone()
            },
        );
        assert!(
            (full / sigma - 1.0).abs() < 0.05,
            "{name}: {full} vs {sigma}"
        );
        // clean and p = 0 skip it
        assert_eq!(
            stddev(
                &model,
                &NoiseConfig {
                    clean: true,
                    sensor_noise_reference_m: 0.0,
                    ..only_sensor.clone()
                }
            )
            .0,
            0.0
        );
        assert_eq!(
            stddev(
                &model,
                &NoiseConfig {
                    sensor_noise_p: 0.0,
                    sensor_noise_reference_m: 0.0,
                    ..only_sensor.clone()
                }
            )
            .0,
            0.0
        );
    }
    // old configurations without the new keys still read, as the defaults
    let mut json = serde_json::to_value(NoiseConfig::default()).unwrap();
    json.as_object_mut()
        .unwrap()
        .retain(|k, _| !k.starts_with("sensor_noise"));
    assert_eq!(
        serde_json::from_value::<NoiseConfig>(json).unwrap(),
        NoiseConfig::default()
    );
    assert!(
        NoiseConfig {
            sensor_noise_p: 1.5,
            ..NoiseConfig::default()
        }
        .validate()
        .is_err()
    );
    assert!(
        NoiseConfig {
            sensor_noise_reference_m: -0.1,
            ..NoiseConfig::default()
        }
        .validate()
        .is_err()
    );
}

#[test]
fn a_beam_table_projects_each_point_to_its_nearest_beam() {
    let cloud = room(14.0, 10.0, 0.04);
    let index = SpatialIndex::new(&cloud, 1.0).unwrap();
    let at = level_pose(7.0, 7.0, 4.0);
    // a table of the uniform XT32's own angles scans as the uniform model
    let uniform = LidarModel::by_name("xt32", 0).unwrap();
    let angles: Vec<f64> = (0..uniform.beams)
        .map(|r| uniform.beam_elevation_rad(r).to_degrees())
        .collect();
    let table =
        LidarModel::with_beam_table("xt32-table", angles, 2000, [0.05, 120.0], 0.01).unwrap();
    let (a, b) = (
        simulate(&uniform, &index, &at, 20.0, 0.04),
        simulate(&table, &index, &at, 20.0, 0.04),
    );
    // (points right at the ray's reach may fall either side: f32 there, f64 here)
    let agree = |tol: f32| {
        a.range_m
            .iter()
            .zip(&b.range_m)
            .filter(|(x, y)| (**x - **y).abs() <= tol)
            .count() as f64
            / a.range_m.len() as f64
    };
    assert!(
        agree(1e-4) > 0.99 && agree(0.1) > 0.999,
        "{} / {} of the pixels agree",
        agree(1e-4),
        agree(0.1)
    );
    // a non-uniform table (dense near the horizon, VLP-32C-like)
    let el = vec![
        15.0, 10.0, 7.0, 4.0, 2.0, 1.0, 0.33, -0.33, -1.0, -2.0, -3.0, -5.0, -8.0, -12.0, -18.0,
        -25.0,
    ];
    let model =
        LidarModel::with_beam_table("dense-horizon", el.clone(), 900, [0.5, 100.0], 0.03).unwrap();
    assert_eq!(model.beams, 16);
    let scan = simulate(&model, &index, &at, 20.0, 0.04);
    for row in 0..model.beams {
        let up = if row == 0 {
            el[0] - el[1]
        } else {
            el[row - 1] - el[row]
        };
        let down = if row + 1 == el.len() {
            el[row - 1] - el[row]
        } else {
            el[row] - el[row + 1]
        };
        let mut seen = 0;
        for c in 0..model.columns {
            let i = row * model.columns + c;
            if scan.range_m[i] > 0.0 {
                seen += 1;
                let p = scan.xyz_sensor[i];
                let e = f64::from(p[2])
                    .atan2(f64::from(p[0]).hypot(f64::from(p[1])))
                    .to_degrees();
                assert!(
                    e <= el[row] + 0.5 * up + 0.05 && e >= el[row] - 0.5 * down - 0.05,
                    "row {row} ({}°): return at {e}°",
                    el[row]
                );
            }
        }
        assert!(seen > model.columns * 9 / 10, "row {row}: {seen} returns");
    }
    assert!(LidarModel::with_beam_table("bad", vec![1.0, 2.0], 512, [0.3, 10.0], 0.0).is_err());
    assert!(LidarModel::with_beam_table("bad", vec![1.0], 512, [0.3, 10.0], 0.0).is_err());
}

fn datagen(out: &std::path::Path, threads: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args([
            "datagen",
            "--env",
            "procedural:1",
            "--env-size-m",
            "12",
            "--env-spacing-m",
            "0.02",
            "--samples",
            "6",
            "--shard-size",
            "6",
            "--seed",
            "2",
            "--sensor",
            "os0-128:512,vlp16",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("run unrealnet")
}

#[test]
fn a_two_sensor_dataset_records_each_samples_sensor_whatever_the_threads() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, threads) in [(&a, "1"), (&b, "2")] {
        let o = datagen(out, threads);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let shard = "shard-00000.safetensors";
    let bytes = std::fs::read(a.join(shard)).unwrap();
    assert!(
        bytes == std::fs::read(b.join(shard)).unwrap(),
        "the shard differs between 1 and 2 threads"
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    let names: Vec<&str> = manifest["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["os0-128", "vlp16"]);
    assert_eq!(
        manifest["sensor"]["name"], "os0-128",
        "`sensor` stays the first model"
    );
    assert_eq!(manifest["sensors"][0]["columns"], 512);
    assert_eq!(manifest["sensors"][1]["columns"], 1800);
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor("sensor_id").unwrap();
    assert_eq!(
        (t.dtype(), t.shape()),
        (safetensors::Dtype::I32, &[6usize][..])
    );
    let ids: Vec<i32> = t
        .data()
        .chunks(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert!(
        ids.contains(&0) && ids.contains(&1),
        "both sensors are used: {ids:?}"
    );
    let counts = [
        ids.iter().filter(|&&i| i == 0).count(),
        ids.iter().filter(|&&i| i == 1).count(),
    ];
    assert_eq!(manifest["sensor_counts"], serde_json::json!(counts));
    // the VLP-16's samples have far fewer points than the OS0-128's
    let off: Vec<i64> = st
        .tensor("point_offsets")
        .unwrap()
        .data()
        .chunks(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mean = |id: i32| -> f64 {
        let v: Vec<f64> = (0..6)
            .filter(|&k| ids[k] == id)
            .map(|k| (off[k + 1] - off[k]) as f64)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean(1) < 0.5 * mean(0),
        "points per sample: os0-128 {} vs vlp16 {}",
        mean(0),
        mean(1)
    );
    // an unknown sensor in the list is refused by name
    let o = Command::new(env!("CARGO_BIN_EXE_unrealnet"))
        .args([
            "datagen",
            "--env",
            "procedural:1",
            "--samples",
            "1",
            "--sensor",
            "os1-64,hdl32",
            "--out",
            dir.path().join("c").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("hdl32") && err.contains("mid360"),
        "{err}"
    );
}

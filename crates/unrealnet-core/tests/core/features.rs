use crate::common::{Rng, lattice, median, real_data};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::feature_map::Feature;
use unrealnet_core::features::{MappingParams, compute_features, compute_features_threaded};
use unrealnet_core::grid::GridSpec;

fn features(cloud: &PointCloud, grid: &GridSpec) -> unrealnet_core::feature_map::FeatureMap {
    let params = MappingParams {
        max_height_above_sensor_m: 100.0,
        ..MappingParams::default()
    };
    compute_features(cloud, &Isometry3::identity(), grid, &params)
        .expect("features")
        .0
}

/// The baseline with default parameters in the cloud's own frame.
fn default_features(
    cloud: &PointCloud,
    grid: &GridSpec,
) -> (
    unrealnet_core::feature_map::FeatureMap,
    unrealnet_core::features::MappingStats,
) {
    compute_features(
        cloud,
        &Isometry3::identity(),
        grid,
        &MappingParams::default(),
    )
    .unwrap()
}

#[test]
fn tilted_plane_gives_its_slope_whatever_the_direction() {
    let grid = GridSpec::new(3.0, 0.05).unwrap();
    for (tilt_deg, dir_deg) in [(10.0f64, 0.0f64), (20.0, 37.0), (30.0, 115.0)] {
        let (t, d) = (tilt_deg.to_radians().tan(), dir_deg.to_radians());
        let cloud = lattice(1.6, 0.01, |x, y| t * (x * d.cos() + y * d.sin()) - 0.3);
        let map = features(&cloud, &grid);
        for f in [Feature::Slope, Feature::LocalSlope] {
            let layer = map.layer(f);
            let m = median(layer.iter().copied()).to_degrees();
            assert!(
                (f64::from(m) - tilt_deg).abs() < 0.5,
                "{f:?} median {m} vs {tilt_deg}"
            );
            let worst = layer
                .iter()
                .filter(|v| v.is_finite())
                .map(|v| (f64::from(v.to_degrees()) - tilt_deg).abs())
                .fold(0.0, f64::max);
            assert!(
                worst < 2.0,
                "{f:?} worst error {worst} deg at tilt {tilt_deg}"
            );
        }
        // a plane is smooth: roughness far below a centimetre
        assert!(median(map.layer(Feature::Rough).iter().copied()) < 0.005);
    }
}

#[test]
fn box_gives_its_height_as_step_at_its_edges() {
    let height = 0.25;
    let (x0, x1, y0, y1) = (0.52, 1.33, -0.41, 0.47);
    let inside = |x: f64, y: f64| x >= x0 && x <= x1 && y >= y0 && y <= y1;
    let mut xyz = lattice(1.5, 0.01, |x, y| if inside(x, y) { height } else { 0.0 }).into_xyz();
    // the box's vertical sides, as a scanner sees them
    let mut z = 0.0;
    while z < height {
        let mut s = 0.0;
        while s <= 1.0 {
            for (x, y) in [
                (x0 + s * (x1 - x0), y0),
                (x0 + s * (x1 - x0), y1),
                (x0, y0 + s * (y1 - y0)),
                (x1, y0 + s * (y1 - y0)),
            ] {
                xyz.push([x as f32, y as f32, z as f32]);
            }
            s += 0.01;
        }
        z += 0.01;
    }
    let cloud = PointCloud::from_xyz(xyz);
    let grid = GridSpec::new(3.0, 0.05).unwrap();
    let map = features(&cloud, &grid);
    let step = map.layer(Feature::Step);
    let elevation = map.layer(Feature::Elevation);
    let max_step = step
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max);
    assert!(
        (f64::from(max_step) - height).abs() < 0.011,
        "max step {max_step}"
    );
    for r in 0..grid.cells_per_side() {
        for c in 0..grid.cells_per_side() {
            let [x, y] = grid.cell_centre(r, c);
            let i = grid.index(r, c);
            let far = x < x0 - 0.1 || x > x1 + 0.1 || y < y0 - 0.1 || y > y1 + 0.1;
            let deep = x > x0 + 0.1 && x < x1 - 0.1 && y > y0 + 0.1 && y < y1 - 0.1;
            if far {
                assert!(
                    step[i].abs() < 1e-6 && elevation[i].abs() < 1e-6,
                    "floor cell ({x},{y})"
                );
            }
            if deep {
                assert!(
                    (f64::from(elevation[i]) - height).abs() < 1e-6,
                    "box top ({x},{y})"
                );
            }
        }
    }
    // edge cells straddling the side see floor and top in one cell
    let edge = grid.cell_of(x0, 0.0).unwrap();
    assert!((f64::from(step[grid.index(edge.0, edge.1)]) - height).abs() < 0.011);
}

#[test]
fn height_noise_of_known_spread_gives_that_roughness() {
    let sigma = 0.02;
    let grid = GridSpec::new(5.0, 0.05).unwrap();
    let mut rng = Rng(7);
    // one point per cell, at its centre, on a gently tilted plane plus noise
    let mut xyz = Vec::new();
    for r in 0..grid.cells_per_side() {
        for c in 0..grid.cells_per_side() {
            let [x, y] = grid.cell_centre(r, c);
            let z = 0.1 * x - 0.05 * y + sigma * rng.normal();
            xyz.push([x as f32, y as f32, z as f32]);
        }
    }
    let map = features(&PointCloud::from_xyz(xyz), &grid);
    let rough = median(map.layer(Feature::Rough).iter().copied());
    assert!(
        (f64::from(rough) / sigma - 1.0).abs() < 0.05,
        "rough {rough} vs {sigma}"
    );
    // the foothold disc holds 13 cells: the plane fit takes 3 degrees of freedom
    let local = median(map.layer(Feature::LocalRough).iter().copied());
    let expected = sigma * (10.0f64 / 12.0).sqrt();
    assert!(
        (f64::from(local) / expected - 1.0).abs() < 0.12,
        "local rough {local} vs {expected}"
    );
    // more noise, more roughness
    assert!(rough > 0.9 * sigma as f32);
}

#[test]
fn points_above_the_height_cap_and_outside_the_grid_are_counted_not_hidden() {
    let mut xyz = lattice(1.0, 0.05, |_, _| -0.5).into_xyz();
    xyz.push([0.0, 0.0, 2.0]); // ceiling, 2 m above the sensor
    xyz.push([50.0, 0.0, -0.5]); // far away
    let cloud = PointCloud::from_xyz(xyz);
    let grid = GridSpec::new(3.0, 0.05).unwrap();
    let (map, stats) = default_features(&cloud, &grid);
    assert_eq!(stats.points_in, cloud.len());
    assert_eq!(stats.points_above_height_cap, 1);
    assert_eq!(stats.points_outside_grid, 1);
    assert_eq!(stats.points_used + 2, cloud.len());
    let centre = grid.cell_of(0.0, 0.0).unwrap();
    let elev = map.layer(Feature::Elevation)[grid.index(centre.0, centre.1)];
    assert!(
        (elev + 0.5).abs() < 1e-6,
        "ceiling point leaked into elevation: {elev}"
    );
}

#[test]
fn a_pose_moves_heights_into_the_map_frame() {
    let cloud = lattice(1.0, 0.02, |_, _| -0.6);
    let pose = Isometry3::from_parts(
        Translation3::new(5.0, 2.0, 0.6),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7),
    );
    let grid = GridSpec::new(2.0, 0.05)
        .unwrap()
        .centred_at([5.0, 2.0])
        .unwrap();
    let (map, _) = compute_features(&cloud, &pose, &grid, &MappingParams::default()).unwrap();
    let t = median(map.layer(Feature::Terrain).iter().copied());
    assert!(t.abs() < 1e-5, "ground should be at map z = 0, got {t}");
}

#[test]
fn nan_points_are_refused_with_their_index() {
    let mut cloud = lattice(1.0, 0.1, |_, _| 0.0);
    cloud.xyz_mut()[17][1] = f32::NAN;
    let e = compute_features(
        &cloud,
        &Isometry3::identity(),
        &GridSpec::default(),
        &MappingParams::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("points[17]") && e.contains("finite"), "{e}");
}

#[test]
fn real_ouster_frame_finds_the_street_at_one_height_with_low_slope() {
    let cloud = unrealnet_core::io::read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None)
        .expect("real frame");
    assert!(cloud.len() > 100_000);
    // the sensor is vehicle-mounted ~1.9 m up: the ground appears beyond 3.5 m
    let grid = GridSpec::new(20.0, 0.1).unwrap();
    let (map, stats) = default_features(&cloud, &grid);
    assert!(stats.points_used > 20_000, "{stats:?}");
    let terrain = map.layer(Feature::Terrain);
    let step = map.layer(Feature::Step);
    let slope = map.layer(Feature::Slope);
    // ground cells: flat (tiny step) cells in the ring 4..9 m
    let mut ground_heights = Vec::new();
    let mut ground_slopes = Vec::new();
    for r in 0..grid.cells_per_side() {
        for c in 0..grid.cells_per_side() {
            let [x, y] = grid.cell_centre(r, c);
            let d = (x * x + y * y).sqrt();
            let i = grid.index(r, c);
            if (4.0..9.0).contains(&d) && step[i] < 0.05 {
                ground_heights.push(terrain[i]);
                ground_slopes.push(slope[i]);
            }
        }
    }
    assert!(
        ground_heights.len() > 1000,
        "too few ground cells: {}",
        ground_heights.len()
    );
    let h = median(ground_heights.iter().copied());
    assert!((-2.1..=-1.7).contains(&h), "ground height {h}");
    // one height: most ground cells within 15 cm of the median
    let near = ground_heights
        .iter()
        .filter(|&&z| (z - h).abs() < 0.15)
        .count();
    assert!(
        near as f64 > 0.8 * ground_heights.len() as f64,
        "{near} of {}",
        ground_heights.len()
    );
    let s = median(ground_slopes.iter().copied());
    assert!(s.to_degrees() < 5.0, "ground slope {} deg", s.to_degrees());
}

/// Slope and roughness of one cell by brute force: every elevation cell whose
/// centre lies within `radius_m`, its covariance and nalgebra's eigen-solver.
fn brute_force_fit(
    map: &unrealnet_core::feature_map::FeatureMap,
    r: usize,
    c: usize,
    radius_m: f64,
) -> Option<(f64, f64)> {
    let g = &map.grid();
    let elevation = map.layer(Feature::Elevation);
    let centre = g.cell_centre(r, c);
    let mut pts = Vec::new();
    for rr in 0..g.cells_per_side() {
        for cc in 0..g.cells_per_side() {
            let [x, y] = g.cell_centre(rr, cc);
            let e = elevation[g.index(rr, cc)];
            if e.is_finite() && (x - centre[0]).hypot(y - centre[1]) <= radius_m + 1e-9 {
                pts.push(nalgebra::Vector3::new(x, y, f64::from(e)));
            }
        }
    }
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<nalgebra::Vector3<f64>>() / n;
    // centres on one line in xy: no plane (the vertical one through them)
    let xy = pts
        .iter()
        .map(|p| (p - mean).xy() * (p - mean).xy().transpose())
        .sum::<nalgebra::Matrix2<f64>>()
        / n;
    if xy.determinant() <= 1e-6 * g.cell_size_m().powi(4) {
        return None;
    }
    let cov = pts
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<nalgebra::Matrix3<f64>>()
        / n;
    let eig = nalgebra::SymmetricEigen::new(cov);
    let k = eig.eigenvalues.imin();
    let nz = eig.eigenvectors.column(k)[2].abs().min(1.0);
    Some((
        nz.acos(),
        (eig.eigenvalues[k].max(0.0) * n / (n - 1.0)).sqrt(),
    ))
}

#[test]
fn a_floor_seen_as_one_scan_line_has_no_slope_and_two_lines_have_theirs() {
    // a sparse scan's floor far from the scanner: rows of points 0.3 m apart,
    // each a line of cells 5 cm wide on a 0.05 m grid, flat to 2 mm
    let grid = GridSpec::new(4.0, 0.05).unwrap();
    let mut rng = Rng(11);
    let line = |x0: f32, rng: &mut Rng| -> Vec<[f32; 3]> {
        (0..300)
            .map(|j| {
                [
                    x0,
                    -1.5 + 0.01 * j as f32,
                    -0.5 + 0.002 * rng.normal() as f32,
                ]
            })
            .collect()
    };
    let mut xyz = line(0.51, &mut rng);
    xyz.extend(line(0.81, &mut rng));
    let map = features(&PointCloud::from_xyz(xyz.clone()), &grid);
    let at = |map: &unrealnet_core::feature_map::FeatureMap, f: Feature, x: f64| {
        let (r, c) = grid.cell_of(x, 0.0).unwrap();
        map.layer(f)[grid.index(r, c)]
    };
    // the foothold disc (0.1 m) of a line's cell holds that line only
    for x in [0.51, 0.81] {
        assert!(map.observed()[grid.cell_of(x, 0.0).map(|(r, c)| grid.index(r, c)).unwrap()]);
        let s = at(&map, Feature::LocalSlope, x);
        assert!(
            s.is_nan(),
            "local slope {s} rad on a single line at x = {x}"
        );
        assert!(at(&map, Feature::LocalRough, x).is_nan());
        // the footprint disc (0.3 m) reaches the other line: a plane, flat
        let s = at(&map, Feature::Slope, x);
        assert!(s < 0.05, "slope {s} rad over two flat lines at x = {x}");
    }
    // two adjacent lines (0.05 m apart) give the foothold disc its plane
    xyz.extend(line(0.56, &mut rng));
    let map = features(&PointCloud::from_xyz(xyz), &grid);
    let s = at(&map, Feature::LocalSlope, 0.51);
    assert!(s < 0.2, "local slope {s} rad over two adjacent flat lines");
}

#[test]
fn threaded_and_vectorised_fits_equal_a_brute_force_fit_on_the_real_frame() {
    let cloud = unrealnet_core::io::read_cloud(&real_data("ouster_os1_128_seq/frame0.bin"), None)
        .expect("real frame");
    let grid = GridSpec::new(20.0, 0.1).unwrap();
    let params = MappingParams::default();
    let (one, stats1) = compute_features(&cloud, &Isometry3::identity(), &grid, &params).unwrap();
    for threads in [2, 3, 7] {
        let (many, stats) =
            compute_features_threaded(&cloud, &Isometry3::identity(), &grid, &params, threads)
                .unwrap();
        assert_eq!(stats, stats1, "{threads} threads");
        assert_eq!(many.observed(), one.observed(), "{threads} threads");
        let same = one
            .mean()
            .iter()
            .zip(many.mean())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{threads} threads changed a value");
    }
    // every 7th observed cell, the grid's edge rows and columns included
    let n = grid.cells_per_side();
    let mut checked = 0;
    for r in 0..n {
        for c in 0..n {
            let i = grid.index(r, c);
            let edge = r < 4 || c < 4 || r + 4 >= n || c + 4 >= n;
            if !one.observed()[i] || !(edge || i.is_multiple_of(7)) {
                continue;
            }
            for (radius, slope, rough) in [
                (
                    params.foothold_radius_m,
                    Feature::LocalSlope,
                    Feature::LocalRough,
                ),
                (params.footprint_radius_m, Feature::Slope, Feature::Rough),
            ] {
                let (s, k) = (one.layer(slope)[i], one.layer(rough)[i]);
                match brute_force_fit(&one, r, c, radius) {
                    Some((want_s, want_k)) if s.is_finite() => {
                        assert!(
                            (f64::from(s) - want_s).abs() < 2e-3,
                            "slope at ({r}, {c}) r={radius}: {s} vs {want_s}"
                        );
                        assert!(
                            (f64::from(k) - want_k).abs() < 1e-4,
                            "rough at ({r}, {c}) r={radius}: {k} vs {want_k}"
                        );
                        checked += 1;
                    }
                    // collinear discs: no plane, NaN
                    Some((_, want_k)) => assert!(want_k < 1e-3 || s.is_nan(), "({r}, {c}): {s}"),
                    None => assert!(
                        s.is_nan(),
                        "({r}, {c}) r={radius}: fitted {s} with fewer than 3 cells"
                    ),
                }
            }
        }
    }
    assert!(checked > 3000, "only {checked} fits checked");
}

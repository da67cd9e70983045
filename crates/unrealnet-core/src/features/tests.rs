//! Unit tests of the mapping baseline's private steps.

use super::*;

/// A 3 m floor at z = 0 (4 points per 0.1 m cell) except the cell at
/// (1.05, 1.05), which holds a surface 2.5 m up instead, and a ceiling
/// at `ceiling` over all of it.
fn floor_and_ceiling(ceiling: Option<f32>) -> PointCloud {
    let mut xyz = Vec::new();
    for i in 0..60 {
        for j in 0..60 {
            let (x, y) = (-1.475 + 0.05 * i as f32, -1.475 + 0.05 * j as f32);
            let raised = (1.0..1.1).contains(&x) && (1.0..1.1).contains(&y);
            xyz.push([x, y, if raised { 2.5 } else { 0.0 }]);
            if let Some(z) = ceiling {
                xyz.push([x, y, z]);
            }
        }
    }
    PointCloud::from_xyz(xyz)
}

#[test]
fn overhead_limits_come_from_the_floors_and_the_overhangs_over_them() {
    let grid = GridSpec::new(3.0, 0.1).unwrap();
    let id = Isometry3::identity();
    // ceiling 2.6 m: the floor plus the cap; 4 m: 1 m below the ceiling
    for (ceiling, want) in [
        (Some(2.6f32), 1.6f32),
        (Some(4.0), 3.0),
        (None, f32::INFINITY),
    ] {
        let cloud = floor_and_ceiling(ceiling);
        let (mut bins, _) = bin_heights(&cloud, &id, &grid, f64::INFINITY, 1);
        let limits = overhead_limits(&mut bins, 0.01, 1.6, &grid, 1);
        assert!(
            limits.iter().all(|&l| l == want),
            "{ceiling:?}: want {want}"
        );
        let params = MappingParams {
            cap_above_terrain_m: Some(1.6),
            ..MappingParams::default()
        };
        let (map, _) = compute_features(&cloud, &id, &grid, &params).unwrap();
        let i = grid
            .cell_of(1.05, 1.05)
            .map(|(r, c)| grid.index(r, c))
            .unwrap();
        // the surface 2.5 m up is overhead under the low ceiling only
        let seen = map.observed[i];
        assert_eq!(seen, ceiling != Some(2.6), "{ceiling:?}");
        if seen {
            assert_eq!(map.layer(crate::feature_map::Feature::Terrain)[i], 2.5);
        }
    }
}

#[test]
fn acos_unit_matches_libm() {
    for i in 0..=10_000 {
        let x = f64::from(i) / 10_000.0;
        assert!((super::acos_unit(x) - x.acos()).abs() < 3e-8, "x = {x}");
    }
}

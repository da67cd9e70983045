use crate::common::Rng;
use std::collections::BTreeMap;
use unrealnet_core::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use unrealnet_core::grid::GridSpec;
use unrealnet_core::profile::RobotProfile;
use unrealnet_core::traversability::{
    Dependence, NAV2_INSCRIBED, NAV2_LETHAL, NAV2_UNKNOWN, Risk, deterministic, nav2_costs,
    occupancy_values, probabilistic, probabilistic_with,
};

fn random_map(rng: &mut Rng, grid: GridSpec) -> FeatureMap {
    let n = grid.cell_count();
    let mean = (0..FEATURE_COUNT * n)
        .map(|_| (rng.uniform() * 0.6) as f32)
        .collect();
    let stddev = (0..FEATURE_COUNT * n)
        .map(|_| (0.01 + rng.uniform() * 0.2) as f32)
        .collect();
    FeatureMap::new(grid, mean, Some(stddev), vec![true; n]).unwrap()
}

fn profile(pairs: &[(&str, f64)]) -> RobotProfile {
    let crit: BTreeMap<String, f64> = pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    RobotProfile::new("test", &crit, &BTreeMap::new(), None).unwrap()
}

#[test]
fn cdf_product_is_monotone_in_each_threshold() {
    let mut rng = Rng(1);
    let map = random_map(&mut rng, GridSpec::new(1.0, 0.05).unwrap());
    let base = [
        ("step", 0.2),
        ("slope", 0.3),
        ("rough", 0.25),
        ("local_slope", 0.35),
    ];
    let p0 = probabilistic(&map, &profile(&base)).unwrap();
    for i in 0..base.len() {
        let mut raised = base;
        raised[i].1 += 0.1;
        let p1 = probabilistic(&map, &profile(&raised)).unwrap();
        let mut strictly = 0;
        for (a, b) in p0.iter().zip(&p1) {
            assert!(b >= a, "raising {} lowered p: {a} -> {b}", base[i].0);
            strictly += usize::from(b > a);
        }
        assert!(
            strictly > p0.len() / 2,
            "raising {} changed too few cells",
            base[i].0
        );
    }
}

#[test]
fn cdf_product_moves_towards_one_half_as_sigma_grows() {
    // one feature: below the threshold more doubt lowers p, above it raises p
    let grid = GridSpec::new(0.1, 0.05).unwrap(); // 2 x 2 cells
    let mut map = FeatureMap::empty(grid);
    map.observed_mut().fill(true);
    let n = grid.cell_count();
    map.layer_mut(Feature::Step)
        .copy_from_slice(&[0.10, 0.10, 0.30, 0.30]);
    let prof = profile(&[("step", 0.2)]);
    let mut last: Option<Vec<f32>> = None;
    for sigma in [0.01f32, 0.05, 0.1, 0.2, 0.5] {
        let mut s = vec![0.1f32; FEATURE_COUNT * n];
        s[Feature::Step.index() * n..(Feature::Step.index() + 1) * n].fill(sigma);
        map.set_stddev(Some(s)).unwrap();
        let p = probabilistic(&map, &prof).unwrap();
        if let Some(prev) = &last {
            assert!(
                p[0] < prev[0] && p[2] > prev[2],
                "sigma {sigma}: {p:?} after {prev:?}"
            );
        }
        assert!(p[0] > 0.5 && p[2] < 0.5);
        last = Some(p);
    }
}

#[test]
fn product_of_features_is_below_each_factor_and_unknown_stays_unknown() {
    let mut rng = Rng(2);
    let mut map = random_map(&mut rng, GridSpec::new(1.0, 0.05).unwrap());
    let both = probabilistic(&map, &profile(&[("step", 0.3), ("slope", 0.3)])).unwrap();
    let step = probabilistic(&map, &profile(&[("step", 0.3)])).unwrap();
    let slope = probabilistic(&map, &profile(&[("slope", 0.3)])).unwrap();
    for i in 0..both.len() {
        assert!((both[i] - step[i] * slope[i]).abs() < 1e-6);
    }
    map.layer_mut(Feature::Slope)[5] = f32::NAN;
    let p = probabilistic(&map, &profile(&[("step", 0.3), ("slope", 0.3)])).unwrap();
    assert!(p[5].is_nan());
    // a feature the profile does not use does not matter
    assert!(!probabilistic(&map, &profile(&[("step", 0.3)])).unwrap()[5].is_nan());
}

#[test]
fn comonotone_features_give_the_worst_factor_above_the_product() {
    let mut rng = Rng(3);
    let mut map = random_map(&mut rng, GridSpec::new(1.0, 0.05).unwrap());
    let two = profile(&[("step", 0.3), ("slope", 0.3)]);
    let min = probabilistic_with(&map, &two, Dependence::Comonotone).unwrap();
    let prod = probabilistic_with(&map, &two, Dependence::Independent).unwrap();
    assert_eq!(prod, probabilistic(&map, &two).unwrap());
    let step = probabilistic(&map, &profile(&[("step", 0.3)])).unwrap();
    let slope = probabilistic(&map, &profile(&[("slope", 0.3)])).unwrap();
    let mut above = 0;
    for i in 0..min.len() {
        assert_eq!(min[i], step[i].min(slope[i]), "cell {i}");
        assert!(min[i] >= prod[i]);
        above += usize::from(min[i] > prod[i] + 1e-3);
    }
    assert!(
        above > min.len() / 2,
        "the minimum equals the product on most cells"
    );
    // one feature alone: both dependences are its CDF
    let one = profile(&[("step", 0.3)]);
    assert_eq!(
        probabilistic_with(&map, &one, Dependence::Comonotone).unwrap(),
        step
    );
    // an unknown used feature makes the cell unknown, wherever it comes in the order
    map.layer_mut(Feature::Step)[5] = f32::NAN;
    map.layer_mut(Feature::Slope)[6] = f32::NAN;
    let p = probabilistic_with(&map, &two, Dependence::Comonotone).unwrap();
    assert!(p[5].is_nan() && p[6].is_nan() && !p[7].is_nan());
    assert_eq!(
        Dependence::from_name("comonotone"),
        Some(Dependence::Comonotone)
    );
    assert_eq!(
        Dependence::from_name("independent"),
        Some(Dependence::Independent)
    );
    assert_eq!(Dependence::from_name("gaussian"), None);
}

#[test]
fn deterministic_sum_follows_fankhauser() {
    let grid = GridSpec::new(0.1, 0.05).unwrap();
    let mut map = FeatureMap::empty(grid);
    map.observed_mut().fill(true);
    map.layer_mut(Feature::Step)
        .copy_from_slice(&[0.0, 0.1, 0.1, 0.25]);
    map.layer_mut(Feature::Slope)
        .copy_from_slice(&[0.0, 0.0, 0.2, 0.0]);
    let crit: BTreeMap<String, f64> =
        [("step".to_string(), 0.2), ("slope".to_string(), 0.4)].into();
    let weights: BTreeMap<String, f64> =
        [("step".to_string(), 3.0), ("slope".to_string(), 1.0)].into();
    let prof = RobotProfile::new("w", &crit, &weights, None).unwrap();
    let t = deterministic(&map, &prof).unwrap();
    assert!((t[0] - 1.0).abs() < 1e-6);
    assert!((t[1] - (1.0 - 0.75 * 0.5)).abs() < 1e-6, "{}", t[1]);
    assert!(
        (t[2] - (1.0 - 0.75 * 0.5 - 0.25 * 0.5)).abs() < 1e-6,
        "{}",
        t[2]
    );
    assert_eq!(
        t[3], 0.0,
        "a feature over its critical value blocks the cell"
    );
}

#[test]
fn risk_tolerance_turns_probability_into_nav2_and_occupancy_values() {
    let grid = GridSpec::new(0.5, 0.05).unwrap(); // 10 x 10
    let mut p = vec![1.0f32; 100];
    p[0] = f32::NAN;
    p[1] = 0.95; // risk 0.05
    p[2] = 0.85; // risk 0.15
    p[55] = 0.0; // lethal, in the middle
    let c = nav2_costs(&grid, &p, risk(0.1), None).unwrap();
    assert_eq!(c[0], NAV2_UNKNOWN);
    assert_eq!(c[1], 126); // 252 * 0.05 / 0.1
    assert_eq!(c[2], NAV2_LETHAL);
    assert_eq!(c[3], 0);
    // a looser planner accepts cell 2
    assert!(nav2_costs(&grid, &p, risk(0.2), None).unwrap()[2] < NAV2_LETHAL);
    // inscribed inflation around the lethal cell
    let c = nav2_costs(&grid, &p, risk(0.1), Some(0.1)).unwrap();
    assert_eq!(c[55], NAV2_LETHAL);
    assert_eq!(c[56], NAV2_INSCRIBED);
    assert_eq!(c[57], NAV2_INSCRIBED); // 2 cells = 0.1 m
    assert_eq!(c[58], 0);
    let occ = occupancy_values(&c);
    assert_eq!(
        (occ[0], occ[55], occ[56], occ[3], occ[9]),
        (-1, 100, 99, 99, 0)
    );
    for r in [0.0, -0.1, 1.5, f64::NAN] {
        // refused where it enters: a Risk cannot hold it
        let e = Risk::new(r).unwrap_err().to_string();
        assert!(e.contains("risk_tolerance"), "{e}");
    }
}

#[test]
fn profiles_parse_from_toml_and_bad_ones_name_the_field() {
    let p = RobotProfile::from_toml(
        "name = \"mine\"\ninscribed_radius_m = 0.2\n[critical]\nstep = 0.2\nslope = 0.4\n",
        "mine.toml",
    )
    .unwrap();
    assert_eq!(p.critical()[Feature::Step.index()], Some(0.2));
    assert_eq!(p.critical()[Feature::Rough.index()], None);
    assert!((p.weights().iter().sum::<f32>() - 1.0).abs() < 1e-6);
    for (text, needle) in [
        ("name = \"x\"\n[critical]\nstepp = 0.2\n", "critical.stepp"),
        ("name = \"x\"\n[critical]\nslope = -0.2\n", "critical.slope"),
        ("name = \"x\"\n[critical]\n", "critical"),
        ("name = \"x\"\ncritical = 3\n", "mine.toml"),
    ] {
        let e = RobotProfile::from_toml(text, "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{text:?}: {e}");
    }
    assert!(RobotProfile::preset("spot").is_ok());
    assert!(RobotProfile::preset("aliengo").is_ok());
    assert!(
        RobotProfile::preset("anymal")
            .unwrap_err()
            .to_string()
            .contains("presets")
    );
    // the two presets differ: AlienGo is the more cautious robot
    let (s, a) = (
        RobotProfile::preset("spot").unwrap(),
        RobotProfile::preset("aliengo").unwrap(),
    );
    assert!(a.critical()[Feature::Step.index()] < s.critical()[Feature::Step.index()]);
}

/// A risk tolerance known to be valid.
fn risk(r: f64) -> Risk {
    Risk::new(r).unwrap()
}

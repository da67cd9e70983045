//! Procedural construction-site environments (`unrealnet_sim::env`).
//!
//! The environments are generated at 12 m and 2 cm spacing to stay fast in
//! the debug profile; the six kinds (seeds 0..5) are generated once and
//! shared by the tests. To run the checks over other layouts, set
//! `UNREALNET_SIM_ENV_BASE_SEED` to a multiple of 6 (seeds base..base+5).

use crate::common::median;
use nalgebra::Isometry3;
use std::collections::BTreeSet;
use std::sync::OnceLock;
use unrealnet_core::cloud::PointCloud;
use unrealnet_core::feature_map::{Feature, FeatureMap};
use unrealnet_core::features::{MappingParams, compute_features};
use unrealnet_core::grid::GridSpec;
use unrealnet_sim::env::{
    Environment, Landmark, LandmarkKind, PROCEDURAL_KINDS, ProceduralParams, procedural,
};

const SIZE_M: f64 = 12.0;
const SPACING_M: f64 = 0.02;

fn small() -> ProceduralParams {
    ProceduralParams {
        spacing_m: SPACING_M,
        size_m: SIZE_M,
        ..ProceduralParams::default()
    }
}

/// Seeds base..base+5: one environment of each kind.
fn six() -> &'static [Environment] {
    static ENVS: OnceLock<Vec<Environment>> = OnceLock::new();
    ENVS.get_or_init(|| {
        let base: u64 =
            std::env::var("UNREALNET_SIM_ENV_BASE_SEED").map_or(0, |s| s.parse().unwrap());
        assert_eq!(base % 6, 0, "the base seed must be a multiple of 6");
        (base..base + 6)
            .map(|seed| procedural(seed, &small()).unwrap())
            .collect()
    })
}

/// The mapping baseline over `grid`, ignoring points more than `cap_z` m
/// above z = 0 (ceilings).
fn features(cloud: &PointCloud, grid: &GridSpec, cap_z: f64) -> FeatureMap {
    let params = MappingParams {
        max_height_above_sensor_m: cap_z,
        ..MappingParams::default()
    };
    compute_features(cloud, &Isometry3::identity(), grid, &params)
        .unwrap()
        .0
}

/// Value of feature `f` in a cell of `cell` m centred on `(x, y)`, from the
/// points below `cap_z` (which may be negative, in a pit).
fn feature_at(env: &Environment, f: Feature, xy: [f64; 2], cell: f64, cap_z: f64) -> f32 {
    // the baseline caps heights above the sensor at z = 0: lift the points
    const LIFT: f32 = 10.0;
    let near = points_near(&env.cloud, xy, cell);
    let lifted = PointCloud::from_xyz(near.iter().map(|p| [p[0], p[1], p[2] + LIFT]).collect());
    let grid = GridSpec::new(cell, cell).unwrap().centred_at(xy).unwrap();
    let value = features(&lifted, &grid, cap_z + f64::from(LIFT)).layer(f)[0];
    if f.is_height() { value - LIFT } else { value }
}

/// Points whose x, y lie within `r` of `xy`.
fn points_near(cloud: &PointCloud, xy: [f64; 2], r: f64) -> Vec<[f32; 3]> {
    cloud
        .xyz()
        .iter()
        .filter(|p| (f64::from(p[0]) - xy[0]).hypot(f64::from(p[1]) - xy[1]) <= r)
        .copied()
        .collect()
}

fn named<'a>(env: &'a Environment, name: &'a str) -> Vec<&'a Landmark> {
    env.landmarks_named(name).collect()
}

/// True when a box, pallet, clutter, pipe or heap lies on `(x, y)`, above `z`.
fn covered(env: &Environment, xy: [f64; 2], z: f64, margin: f64) -> bool {
    env.landmarks.iter().any(|o| {
        matches!(
            o.kind,
            LandmarkKind::Box
                | LandmarkKind::Pallet
                | LandmarkKind::Clutter
                | LandmarkKind::Pipe { .. }
                | LandmarkKind::Heap
        ) && o.z_max > z + 1e-6
            && o.contains_xy(xy[0], xy[1], -margin)
    })
}

#[test]
fn same_seed_same_cloud_bit_for_bit_and_other_seeds_differ() {
    let a = procedural(3, &small()).unwrap();
    let b = procedural(3, &small()).unwrap();
    assert_eq!(a.cloud.len(), b.cloud.len());
    assert!(
        a.cloud
            .xyz()
            .iter()
            .zip(b.cloud.xyz())
            .all(|(p, q)| p.map(f32::to_bits) == q.map(f32::to_bits)),
        "same seed, different points"
    );
    assert_eq!(a.landmarks, b.landmarks);
    // seed 9 is the same kind as seed 3, with another layout
    let c = procedural(9, &small()).unwrap();
    assert_eq!(a.kind, c.kind);
    assert_ne!(a.cloud.xyz(), c.cloud.xyz());
    assert_ne!(a.landmarks, c.landmarks);
}

#[test]
fn six_seeds_give_the_six_kinds() {
    let kinds: Vec<&str> = six().iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, PROCEDURAL_KINDS);
    for (k, env) in six().iter().enumerate() {
        assert_eq!(env.seed % 6, k as u64);
        assert_eq!(env.name, format!("procedural:{} ({})", env.seed, env.kind));
    }
}

#[test]
fn points_lie_within_bounds_and_the_footprint() {
    for env in six() {
        env.cloud.check_finite().unwrap();
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in env.cloud.xyz() {
            for k in 0..3 {
                lo[k] = lo[k].min(f64::from(p[k]));
                hi[k] = hi[k].max(f64::from(p[k]));
            }
        }
        assert_eq!((lo, hi), (env.bounds_min, env.bounds_max), "{}", env.name);
        assert!(
            lo[0] >= 0.0 && lo[1] >= 0.0 && hi[0] <= SIZE_M && hi[1] <= SIZE_M,
            "{}: {lo:?} {hi:?}",
            env.name
        );
        assert!(
            lo[2] > -4.0 && hi[2] < 5.0,
            "{}: z {} .. {}",
            env.name,
            lo[2],
            hi[2]
        );
        for l in &env.landmarks {
            let [x, y] = l.centre_xy;
            assert!(
                (0.0..=SIZE_M).contains(&x) && (0.0..=SIZE_M).contains(&y),
                "{}: {l:?}",
                env.name
            );
            assert!(l.z_min <= l.z_max, "{}: {l:?}", env.name);
        }
    }
}

#[test]
fn clear_floor_has_the_spacing_and_the_noise() {
    for env in six() {
        let floors = named(env, "clear_floor");
        assert!(!floors.is_empty(), "{}: no clear floor", env.name);
        let f = floors[0];
        let z = f.z_max;
        // a 0.4 m square at its centre
        let patch: Vec<[f64; 3]> = env
            .cloud
            .xyz()
            .iter()
            .map(|p| p.map(f64::from))
            .filter(|p| {
                (p[0] - f.centre_xy[0]).abs() <= 0.2 && (p[1] - f.centre_xy[1]).abs() <= 0.2
            })
            .filter(|p| p[2] < z + 2.0) // not the ceiling
            .collect();
        assert!(patch.len() > 200, "{}: {} points", env.name, patch.len());
        assert!(
            patch.iter().all(|p| (p[2] - z).abs() < 0.02),
            "{}: not flat",
            env.name
        );
        let nn: Vec<f32> = patch
            .iter()
            .map(|p| {
                patch
                    .iter()
                    .filter(|q| *q != p)
                    .map(|q| (p[0] - q[0]).hypot(p[1] - q[1]))
                    .fold(f64::INFINITY, f64::min) as f32
            })
            .collect();
        let m = f64::from(median(nn));
        assert!(
            (0.5 * SPACING_M..=1.5 * SPACING_M).contains(&m),
            "{}: median NN {m}",
            env.name
        );
        let n = patch.len() as f64;
        let mean = patch.iter().map(|p| p[2]).sum::<f64>() / n;
        let sd = (patch.iter().map(|p| (p[2] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let noise = env.params.noise_m;
        assert!(
            (0.5 * noise..=1.5 * noise).contains(&sd),
            "{}: z spread {sd} vs {noise}",
            env.name
        );
    }
}

#[test]
fn ramps_have_their_slope() {
    let mut seen = BTreeSet::new();
    for env in six() {
        for ramp in named(env, "ramp") {
            let LandmarkKind::Ramp { angle_rad } = ramp.kind else {
                unreachable!()
            };
            let deg = angle_rad.to_degrees();
            assert!((4.9..=22.0).contains(&deg), "{}: ramp of {deg}°", env.name);
            // the largest axis-aligned square of whole 5 cm cells well inside it
            let (s, c) = ramp.heading_rad.sin_cos();
            let fit = 0.6 * 2.0 * ramp.half_extent_xy[0].min(ramp.half_extent_xy[1])
                / (s.abs() + c.abs());
            let extent = (fit / 0.05).floor() * 0.05;
            let grid = GridSpec::new(extent, 0.05)
                .unwrap()
                .centred_at(ramp.centre_xy)
                .unwrap();
            let map = features(&env.cloud, &grid, ramp.z_max + 0.5);
            let slope = f64::from(median(map.layer(Feature::Slope).iter().copied())).to_degrees();
            assert!(
                (slope - deg).abs() < 1.0,
                "{}: slope {slope}° on a {deg}° ramp",
                env.name
            );
            seen.insert(env.kind.clone());
        }
    }
    for kind in ["split_level", "hall", "excavation"] {
        assert!(seen.contains(kind), "no ramp in {kind}");
    }
}

#[test]
fn stairs_have_their_steps() {
    let mut seen = BTreeSet::new();
    for env in six() {
        for st in named(env, "stairs") {
            let LandmarkKind::Stairs {
                riser_m,
                tread_m,
                steps,
            } = st.kind
            else {
                unreachable!()
            };
            assert!(
                (0.15 - 1e-9..=0.2 + 1e-9).contains(&riser_m),
                "{}: riser {riser_m}",
                env.name
            );
            assert!(
                (0.25..=0.3).contains(&tread_m),
                "{}: tread {tread_m}",
                env.name
            );
            assert!((2.0 * st.half_extent_xy[0] - f64::from(steps) * tread_m).abs() < 1e-9);
            for k in 0..steps {
                let u = -st.half_extent_xy[0] + (f64::from(k) + 0.5) * tread_m;
                let near = points_near(&env.cloud, st.to_world(u, 0.0), 0.04);
                let z = f64::from(median(near.iter().map(|p| p[2])));
                let want = st.z_min + f64::from(k + 1) * riser_m;
                assert!(
                    (z - want).abs() < 0.01,
                    "{}: step {k} at {z}, want {want}",
                    env.name
                );
            }
            seen.insert(env.kind.clone());
        }
    }
    for kind in ["split_level", "excavation", "mixed"] {
        assert!(seen.contains(kind), "no stairs in {kind}");
    }
}

#[test]
fn boxes_have_their_height() {
    let mut checked = 0;
    for env in six() {
        for b in named(env, "box") {
            if b.z_max > 2.3 || covered(env, b.centre_xy, b.z_max, 0.05) {
                continue;
            }
            let top = feature_at(env, Feature::Elevation, b.centre_xy, 0.05, b.z_max + 0.3);
            assert!(
                (f64::from(top) - b.z_max).abs() < 0.012,
                "{}: box top {top} vs {}",
                env.name,
                b.z_max
            );
            checked += 1;
        }
    }
    assert!(checked >= 6, "only {checked} boxes checked");
}

#[test]
fn cables_are_thin_steps_on_the_floor() {
    let mut checked = 0;
    for env in six() {
        let cables = named(env, "cable");
        assert!(!cables.is_empty(), "{}: no cable", env.name);
        for c in cables {
            let LandmarkKind::Cable { diameter_m, path } = &c.kind else {
                unreachable!()
            };
            assert!(
                (0.01..=0.03).contains(diameter_m),
                "{}: diameter {diameter_m}",
                env.name
            );
            assert!(path.len() >= 20);
            // a vertex clear of other cables and clutter, from the middle out
            let clean = |v: &[f64; 3]| {
                !covered(env, [v[0], v[1]], v[2] - 1.0, 0.06)
                    && named(env, "cable")
                        .iter()
                        .filter(|o| !std::ptr::eq(**o, c))
                        .all(|o| {
                            let LandmarkKind::Cable { path: other, .. } = &o.kind else {
                                unreachable!()
                            };
                            other.iter().all(|q| (q[0] - v[0]).hypot(q[1] - v[1]) > 0.1)
                        })
            };
            let mid = path.len() / 2;
            let Some(v) = (0..mid)
                .flat_map(|k| [path[mid + k], path[mid - k]])
                .find(clean)
            else {
                continue;
            };
            let step = f64::from(feature_at(
                env,
                Feature::Step,
                [v[0], v[1]],
                0.05,
                v[2] + 0.5,
            ));
            let d = *diameter_m;
            // noise adds ~4σ; rough ground has up to ~2 cm of its own relief
            let ground = if named(env, "rough_ground").is_empty() {
                0.0
            } else {
                0.02
            };
            assert!(
                (0.6 * d..=d + 0.012 + ground).contains(&step),
                "{}: step {step} over a {d} m cable",
                env.name
            );
            checked += 1;
        }
    }
    assert!(checked >= 6);
}

#[test]
fn holes_go_down_to_their_bottom() {
    let mut seen = BTreeSet::new();
    for env in six() {
        for h in named(env, "hole") {
            assert!(h.z_max - h.z_min >= 0.1, "{}: shallow hole {h:?}", env.name);
            if covered(env, h.centre_xy, h.z_min, 0.1) {
                continue;
            }
            let terrain = feature_at(env, Feature::Terrain, h.centre_xy, 0.1, h.z_max + 0.5);
            assert!(
                (f64::from(terrain) - h.z_min).abs() < 0.03,
                "{}: bottom {terrain} vs {}",
                env.name,
                h.z_min
            );
            seen.insert(env.kind.clone());
        }
    }
    for kind in ["split_level", "yard", "hall", "excavation"] {
        assert!(seen.contains(kind), "no hole in {kind}");
    }
}

#[test]
fn a_third_of_every_footprint_is_walkable_floor() {
    for env in six() {
        let grid = GridSpec::new(SIZE_M, 0.1)
            .unwrap()
            .centred_at([SIZE_M / 2.0; 2])
            .unwrap();
        // drop ceilings: keep what a robot 0.6 m tall could meet on a 1 m high floor
        let map = features(&env.cloud, &grid, 2.2);
        let (step, slope) = (map.layer(Feature::Step), map.layer(Feature::Slope));
        let walkable = (0..grid.cell_count())
            .filter(|&i| map.observed()[i] && step[i] < 0.05 && slope[i] < 0.4)
            .count();
        let fraction = walkable as f64 / grid.cell_count() as f64;
        assert!(fraction >= 0.3, "{}: {fraction:.2} walkable", env.name);
    }
}

#[test]
fn each_kind_holds_its_signature_content_and_together_all() {
    let signature: [&[&str]; 6] = [
        &[
            "wall",
            "doorway",
            "ceiling",
            "clear_floor",
            "cable",
            "clutter",
            "box",
        ],
        &[
            "level", "ramp", "stairs", "pillar", "hole", "wall", "ceiling", "cable",
        ],
        &[
            "rough_ground",
            "heap",
            "pallet",
            "hole",
            "clear_floor",
            "pipe",
            "cable",
            "clutter",
        ],
        &[
            "level", "ramp", "pillar", "hole", "pallet", "box", "wall", "doorway", "ceiling",
            "cable",
        ],
        &[
            "rough_ground",
            "hole",
            "ramp",
            "stairs",
            "heap",
            "pipe",
            "cable",
            "clear_floor",
        ],
        &[
            "level",
            "stairs",
            "wall",
            "doorway",
            "ceiling",
            "rough_ground",
            "heap",
            "pillar",
            "cable",
        ],
    ];
    let mut all = BTreeSet::new();
    for (env, want) in six().iter().zip(signature) {
        let names: BTreeSet<&str> = env.landmarks.iter().map(|l| l.kind.name()).collect();
        for w in want {
            assert!(names.contains(w), "{} has no {w}: {names:?}", env.name);
        }
        all.extend(names);
    }
    let every = [
        "clear_floor",
        "level",
        "ramp",
        "stairs",
        "wall",
        "doorway",
        "ceiling",
        "pillar",
        "heap",
        "box",
        "pallet",
        "cable",
        "pipe",
        "clutter",
        "hole",
        "rough_ground",
    ];
    for name in every {
        assert!(all.contains(name), "no kind holds a {name}");
    }
}

#[test]
fn the_smallest_footprint_still_holds_every_kind() {
    let params = ProceduralParams {
        size_m: 8.0,
        spacing_m: 0.05,
        ..ProceduralParams::default()
    };
    for seed in 0..60 {
        let env = procedural(seed, &params).unwrap();
        assert!(
            env.bounds_min[0] >= 0.0 && env.bounds_max[0] <= 8.0,
            "{}",
            env.name
        );
        assert!(
            env.bounds_min[1] >= 0.0 && env.bounds_max[1] <= 8.0,
            "{}",
            env.name
        );
        for l in &env.landmarks {
            let [x, y] = l.centre_xy;
            assert!(
                (0.0..=8.0).contains(&x) && (0.0..=8.0).contains(&y),
                "{}: {l:?}",
                env.name
            );
        }
        assert!(
            env.landmarks_named("clear_floor").next().is_some(),
            "{}: no clear floor",
            env.name
        );
        assert!(
            env.landmarks_named("cable").next().is_some(),
            "{}: no cable",
            env.name
        );
        let want = match env.kind.as_str() {
            "split_level" | "hall" | "excavation" => Some("ramp"),
            "mixed" => Some("stairs"),
            _ => None,
        };
        if let Some(w) = want {
            assert!(
                env.landmarks_named(w).next().is_some(),
                "{}: no {w}",
                env.name
            );
        }
        for ramp in env.landmarks_named("ramp") {
            let LandmarkKind::Ramp { angle_rad } = ramp.kind else {
                unreachable!()
            };
            assert!(
                (4.9..=22.0).contains(&angle_rad.to_degrees()),
                "{}: {}°",
                env.name,
                angle_rad.to_degrees()
            );
        }
    }
}

#[test]
fn parameters_out_of_range_are_refused_by_name() {
    let cases = [
        (
            ProceduralParams {
                spacing_m: 0.0,
                ..small()
            },
            "spacing_m",
        ),
        (
            ProceduralParams {
                spacing_m: f64::NAN,
                ..small()
            },
            "spacing_m",
        ),
        (
            ProceduralParams {
                noise_m: -0.001,
                ..small()
            },
            "noise_m",
        ),
        (
            ProceduralParams {
                size_m: 5.0,
                ..small()
            },
            "size_m",
        ),
        (
            ProceduralParams {
                size_m: 100.0,
                spacing_m: 0.005,
                ..small()
            },
            "spacing_m",
        ),
    ];
    for (params, field) in cases {
        let err = procedural(0, &params).unwrap_err().to_string();
        assert!(err.contains(field), "{err}");
    }
    ProceduralParams::default().validate().unwrap();
}

/// Points and generation time per kind at the defaults; run with
/// `cargo test --release --test tests sim_env::defaults -- --ignored --nocapture`.
#[test]
#[ignore = "timing report, release build"]
fn defaults_points_and_time_per_kind() {
    for seed in 0..12u64 {
        let t = std::time::Instant::now();
        let env = procedural(seed, &ProceduralParams::default()).unwrap();
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{:<28} {:>6.2} M points {:>6.2} s  z {:.2} .. {:.2}  {} landmarks",
            env.name,
            env.cloud.len() as f64 / 1e6,
            dt,
            env.bounds_min[2],
            env.bounds_max[2],
            env.landmarks.len()
        );
    }
}

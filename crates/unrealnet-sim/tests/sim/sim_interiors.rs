//! Interior environments (`unrealnet_sim::env`, [`INTERIOR_KINDS`]):
//! furnished rooms with real overhangs (tables, shelves, wall-mounted
//! things, services overhead), doorways with frames and open doors, stairs.
//!
//! The interiors are generated at 12 m and 2 cm spacing to stay fast in the
//! debug profile: seeds 100000..100009, three of each kind, generated once
//! and shared. To run the checks over other layouts, set
//! `UNREALNET_SIM_INTERIORS_BASE_SEED` to a seed in 100000..199991 that is
//! a multiple of 3 (seeds base..base+8).
//!
//! `old_seeds_keep_their_environments` pins the construction-site seeds
//! that existing datasets and test sets were made from: hashes of their
//! clouds and landmarks, recorded before the interiors were added.

use std::collections::BTreeSet;
use std::sync::OnceLock;
use unrealnet_core::feature_map::Feature;
use unrealnet_sim::dataset::{DatasetParams, Prepared};
use unrealnet_sim::env::{
    CROWDED_SEEDS, CROWDING_RANGE, Environment, INTERIOR_KINDS, INTERIOR_SEEDS, Landmark,
    LandmarkKind, MountedItem, PROCEDURAL_KINDS, ProceduralParams, crowding, procedural,
    procedural_kind,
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

/// An interior with its ground truth (the dataset's: 5 cm cells, the height
/// cap 1.6 m above each cell's terrain) and free space.
struct Case {
    env: Environment,
    prep: Prepared,
}

impl Case {
    /// Ground-truth terrain and elevation of the cell holding `xy`.
    fn truth_at(&self, xy: [f64; 2]) -> Option<(f32, f32)> {
        let g = &self.prep.truth.grid();
        let (r, c) = g.cell_of(xy[0], xy[1])?;
        let i = g.index(r, c);
        self.prep.truth.observed()[i].then(|| {
            (
                self.prep.truth.layer(Feature::Terrain)[i],
                self.prep.truth.layer(Feature::Elevation)[i],
            )
        })
    }

    fn free_at(&self, xy: [f64; 2]) -> bool {
        let g = &self.prep.truth.grid();
        g.cell_of(xy[0], xy[1])
            .is_some_and(|(r, c)| self.prep.free[g.index(r, c)])
    }
}

/// Seeds base..base+8: three of each interior kind.
fn cases() -> &'static [Case] {
    static CASES: OnceLock<Vec<Case>> = OnceLock::new();
    CASES.get_or_init(|| {
        let base: u64 = std::env::var("UNREALNET_SIM_INTERIORS_BASE_SEED")
            .map_or(INTERIOR_SEEDS.start, |s| s.parse().unwrap());
        let range = [INTERIOR_SEEDS, CROWDED_SEEDS]
            .into_iter()
            .find(|r| r.contains(&base) && r.contains(&(base + 8)))
            .expect("the base seed must be an interior or crowded interior seed");
        assert_eq!(
            (base - range.start) % 3,
            0,
            "the base seed must start at an office"
        );
        (base..base + 9)
            .map(|seed| {
                let env = procedural(seed, &small()).unwrap();
                let prep = Prepared::new(&env.cloud, &DatasetParams::default()).unwrap();
                Case { env, prep }
            })
            .collect()
    })
}

fn named<'a>(env: &'a Environment, name: &'a str) -> Vec<&'a Landmark> {
    env.landmarks_named(name).collect()
}

/// Points whose x, y lie within `r` of `xy`.
fn points_near(env: &Environment, xy: [f64; 2], r: f64) -> Vec<[f64; 3]> {
    env.cloud
        .xyz()
        .iter()
        .map(|p| p.map(f64::from))
        .filter(|p| (p[0] - xy[0]).hypot(p[1] - xy[1]) <= r)
        .collect()
}

/// True when something other than `me` stands or lies on `xy` below `z`
/// (services overhead, ceilings, clear floors and flat rugs do not count).
fn covered(env: &Environment, me: &Landmark, xy: [f64; 2], z: f64) -> bool {
    env.landmarks.iter().any(|o| {
        !std::ptr::eq(o, me)
            && !matches!(
                o.kind,
                LandmarkKind::Ceiling
                    | LandmarkKind::ClearFloor
                    | LandmarkKind::Beam
                    | LandmarkKind::Duct
                    | LandmarkKind::OverheadPipe { .. }
                    | LandmarkKind::Cable { .. }
            )
            && (o.kind != LandmarkKind::Clutter || o.z_max - o.z_min >= 0.02)
            && o.z_min < z
            && o.contains_xy(xy[0], xy[1], -0.05)
    })
}

/// FNV-1a over the points' bits, the landmarks' debug text and the name.
fn env_hash(env: &Environment) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for p in env.cloud.xyz() {
        for c in p {
            eat(&c.to_bits().to_le_bytes());
        }
    }
    eat(format!("{:?}", env.landmarks).as_bytes());
    eat(env.name.as_bytes());
    h
}

const SMALL_HASHES: [(u64, u64); 60] = [
    (0, 0x1d31a79e1fa245a4),
    (1, 0x6ac33232cfa134eb),
    (2, 0x4b1f55485c7eeaac),
    (3, 0x9dea7e0d96ce5d66),
    (4, 0xd5c08f850b537138),
    (5, 0x29bb2f6ce088106a),
    (6, 0xabc8afa65e8622cc),
    (7, 0x01f20d7bf42e0abb),
    (8, 0x35ec037a3fb64fec),
    (9, 0xbb16b7047a35ef2e),
    (10, 0x70513de8c7a8ec42),
    (11, 0x1ec7f04b289b4c0f),
    (12, 0x936c0a9870bb4382),
    (13, 0x251fab1d4c5a3da5),
    (14, 0x93eb8a453242046c),
    (15, 0x49cc6342d7f16edb),
    (16, 0x6977dd26212bda69),
    (17, 0xda395779489f1c0f),
    (18, 0x83d3e3d991f70525),
    (19, 0x287a1e2023733913),
    (20, 0xfb91cb2d9ce3bdcc),
    (21, 0x8415816e33cf2dca),
    (22, 0x1288ed9a51367029),
    (23, 0xa1334a12767776d5),
    (24, 0xfe7de18679453a7f),
    (25, 0x5a05bdec8b28a12c),
    (26, 0x01af8a96a5251aa0),
    (27, 0x41e9e81ce9c60ac4),
    (28, 0x2b2f1092286c048a),
    (29, 0x329a4e7c3a5401ad),
    (30, 0xec2f210b85da95fe),
    (31, 0xc19b5a85e91edf11),
    (32, 0x1b964d3dc2c17c6f),
    (33, 0x0bf90693a9e442a2),
    (34, 0x9cd2116b7fb52a14),
    (35, 0x4f270cd8b18f6aae),
    (36, 0xe7d1c30ec5bec174),
    (37, 0x28f442edb59a2a6c),
    (38, 0x7e66d246258ce913),
    (39, 0xcbd8af4d40a91adc),
    (40, 0x28d4381b02bc0bf2),
    (41, 0xe32f5ffc52c2cb1c),
    (1000, 0x4aa5df913a5c877a),
    (1001, 0x3478321050898100),
    (1002, 0x0f3f413968413b5f),
    (1003, 0xaeb704fd333ee15e),
    (1004, 0xb5b598212687f83f),
    (1005, 0xbb380fad51acb2da),
    (1006, 0x358845f33dede623),
    (1007, 0xb3855318dba9bd77),
    (1008, 0x840e1a6b365b74d1),
    (1009, 0x21e470e1354241b1),
    (1010, 0x03c2ef4a52f14a8b),
    (1011, 0xcba5717cd7beec0b),
    (1012, 0xf52ad7dfc0a76fe9),
    (1013, 0x16b14bee399aa4fa),
    (1014, 0xdf2d0bd1794707ed),
    (1015, 0xea39257a4c29008d),
    (1016, 0xf2df6be0f9cca3cb),
    (1017, 0x5be0377e0c670cfd),
];
const MID_HASHES: [(u64, u64); 7] = [
    (0, 0xc55a667a7ec69a52),
    (1, 0x83ec67a7ccd2fd06),
    (2, 0xaa7d6b51906bcef3),
    (3, 0xea0bb6254a661f21),
    (4, 0x303981a55c278a58),
    (5, 0xb79ff46a3dea3ba6),
    (17, 0x80b3f09ef94afc97),
];
const DEFAULT_HASHES: [(u64, u64); 2] = [(0, 0x08f24332ce80c901), (17, 0x20b60b3a9dc74778)];
/// Interior seeds of the training, calibration and test sets at 12 m and
/// 5 cm, recorded before the crowded interiors were added.
const INTERIOR_HASHES: [(u64, u64); 9] = [
    (100_000, 0x0ee30aeeaf2bb1cf),
    (100_001, 0x626548e17c4a0f5d),
    (100_002, 0x1dc4fe56c0d61893),
    (100_003, 0xbfdab5c28006642e),
    (100_012, 0xc3ae8d5b9012b6b1),
    (100_019, 0x493a8793ec33f7b7),
    (100_020, 0x854e7a16be7e2f9d),
    (100_021, 0xd74814a4527fe983),
    (100_022, 0xf2ee9a3588bb13b6),
];

#[test]
fn old_seeds_keep_their_environments() {
    // the training, test and held-out environments (seeds 0-41), and more,
    // at 12 m and 5 cm; the test-set ones and the held-out one at 24 m and
    // 2 cm; two at the defaults
    let cases = [
        (12.0, 0.05, &SMALL_HASHES[..]),
        (24.0, 0.02, &MID_HASHES[..]),
        (24.0, 0.01, &DEFAULT_HASHES[..]),
        (12.0, 0.05, &INTERIOR_HASHES[..]),
    ];
    let mut changed = Vec::new();
    for (size_m, spacing_m, hashes) in cases {
        let params = ProceduralParams {
            size_m,
            spacing_m,
            ..ProceduralParams::default()
        };
        for &(seed, want) in hashes {
            let env = procedural(seed, &params).unwrap();
            let got = env_hash(&env);
            if got != want {
                changed.push(format!(
                    "{} at {size_m} m / {spacing_m} m: {got:#018x}",
                    env.name
                ));
            }
        }
    }
    assert!(changed.is_empty(), "old seeds changed: {changed:#?}");
}

#[test]
fn interior_seeds_give_the_interior_kinds_and_others_keep_theirs() {
    for seed in [0u64, 5, 17, 41, 1017, 10_005, 99_999, 200_000, 1 << 40] {
        assert_eq!(
            procedural_kind(seed),
            PROCEDURAL_KINDS[(seed % 6) as usize],
            "seed {seed}"
        );
    }
    for k in 0..9u64 {
        let seed = INTERIOR_SEEDS.start + k;
        assert_eq!(procedural_kind(seed), INTERIOR_KINDS[(k % 3) as usize]);
    }
    assert_eq!(
        procedural_kind(INTERIOR_SEEDS.end - 1),
        INTERIOR_KINDS[(99_999 % 3) as usize]
    );
    for k in 0..6u64 {
        let seed = CROWDED_SEEDS.start + k;
        assert_eq!(procedural_kind(seed), INTERIOR_KINDS[(k % 3) as usize]);
        let c = crowding(seed);
        assert!(
            (CROWDING_RANGE.0..CROWDING_RANGE.1).contains(&c),
            "seed {seed}: crowding {c}"
        );
        assert_eq!(crowding(INTERIOR_SEEDS.start + k), 1.0);
    }
    assert_eq!(crowding(17), 1.0);
    for case in cases() {
        let env = &case.env;
        assert_eq!(env.kind, procedural_kind(env.seed));
        assert!(INTERIOR_KINDS.contains(&env.kind.as_str()));
        if env.crowding > 1.0 {
            let want = format!(
                "procedural:{} ({}, crowded x{:.2})",
                env.seed, env.kind, env.crowding
            );
            assert_eq!(env.name, want);
        } else {
            assert_eq!(env.name, format!("procedural:{} ({})", env.seed, env.kind));
        }
    }
}

/// Chairs per square metre of the footprint and the share of free cells
/// (the dataset's poses stand there) over six interiors from `base`.
fn chairs_and_free(base: u64) -> (f64, f64) {
    let (mut chairs, mut area, mut free, mut cells) = (0usize, 0.0, 0usize, 0usize);
    for seed in base..base + 6 {
        let env = procedural(seed, &small()).unwrap();
        let prep = Prepared::new(&env.cloud, &DatasetParams::default()).unwrap();
        chairs += named(&env, "chair").len();
        area += SIZE_M * SIZE_M;
        free += prep.free.iter().filter(|&&f| f).count();
        cells += prep.free.len();
    }
    (chairs as f64 / area, free as f64 / cells as f64)
}

#[test]
fn crowded_interiors_hold_more_chairs_on_less_free_floor() {
    let (chairs, free) = chairs_and_free(INTERIOR_SEEDS.start);
    let (crowded_chairs, crowded_free) = chairs_and_free(CROWDED_SEEDS.start);
    assert!(
        crowded_chairs > 1.4 * chairs,
        "chairs per m2: crowded {crowded_chairs:.3}, ordinary {chairs:.3}"
    );
    assert!(
        crowded_free < 0.9 * free,
        "free share: crowded {crowded_free:.3}, ordinary {free:.3}"
    );
    assert!(
        crowded_free > 0.02,
        "a crowded interior still has free floor: {crowded_free:.3}"
    );
}

#[test]
fn same_interior_seed_same_cloud_bit_for_bit_and_other_seeds_differ() {
    let params = ProceduralParams {
        size_m: 10.0,
        spacing_m: 0.04,
        ..ProceduralParams::default()
    };
    for seed in [100_000u64, 100_001, 100_002] {
        let a = procedural(seed, &params).unwrap();
        let b = procedural(seed, &params).unwrap();
        assert_eq!(env_hash(&a), env_hash(&b), "{}", a.name);
        assert_eq!(a.landmarks, b.landmarks);
        let c = procedural(seed + 3, &params).unwrap();
        assert_eq!(a.kind, c.kind);
        assert_ne!(a.landmarks, c.landmarks, "{} and {}", a.name, c.name);
    }
}

#[test]
fn points_lie_within_bounds_the_footprint_and_under_the_ceiling() {
    for case in cases() {
        let env = &case.env;
        env.cloud.check_finite().unwrap();
        assert!(
            env.bounds_min[0] >= 0.0
                && env.bounds_min[1] >= 0.0
                && env.bounds_max[0] <= SIZE_M
                && env.bounds_max[1] <= SIZE_M,
            "{}: {:?} {:?}",
            env.name,
            env.bounds_min,
            env.bounds_max
        );
        let ceiling = named(env, "ceiling")[0].z_max;
        assert!(
            (2.4..=3.0).contains(&ceiling),
            "{}: ceiling at {ceiling}",
            env.name
        );
        // stairs and their stairwell reach the floor above, 0.18-0.25 m higher
        assert!(
            env.bounds_min[2] > -0.03 && env.bounds_max[2] < ceiling + 0.3,
            "{}",
            env.name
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
fn each_interior_kind_holds_its_signature_content() {
    let signature: [(&str, &[&str], &[MountedItem]); 3] = [
        (
            "office",
            &[
                "wall",
                "doorway",
                "door_frame",
                "door_leaf",
                "ceiling",
                "clear_floor",
                "table",
                "chair",
                "shelf",
                "box",
                "clutter",
                "cable",
                "beam",
            ],
            &[MountedItem::Radiator, MountedItem::Board, MountedItem::Box],
        ),
        (
            "apartment",
            &[
                "wall",
                "doorway",
                "door_frame",
                "door_leaf",
                "ceiling",
                "clear_floor",
                "table",
                "chair",
                "shelf",
                "bed",
                "box",
                "clutter",
                "cable",
                "stairs",
                "railing",
                "overhead_pipe",
            ],
            &[
                MountedItem::Radiator,
                MountedItem::Cabinet,
                MountedItem::Basin,
                MountedItem::Shelf,
            ],
        ),
        (
            "plant_room",
            &[
                "wall",
                "doorway",
                "door_frame",
                "ceiling",
                "clear_floor",
                "level",
                "stairs",
                "railing",
                "tank",
                "overhead_pipe",
                "beam",
                "duct",
                "pillar",
                "table",
                "shelf",
                "box",
                "clutter",
                "cable",
            ],
            &[MountedItem::Box],
        ),
    ];
    for (kind, names, items) in signature {
        let envs: Vec<&Environment> = cases()
            .iter()
            .map(|c| &c.env)
            .filter(|e| e.kind == kind)
            .collect();
        assert_eq!(envs.len(), 3);
        for env in &envs {
            // every one of them: the structure, furniture, free floor
            for must in [
                "wall",
                "doorway",
                "door_frame",
                "ceiling",
                "clear_floor",
                "table",
            ] {
                assert!(
                    env.landmarks_named(must).next().is_some(),
                    "{} has no {must}",
                    env.name
                );
            }
        }
        // together: all they claim
        let have: BTreeSet<&str> = envs
            .iter()
            .flat_map(|e| e.landmarks.iter().map(|l| l.kind.name()))
            .collect();
        for n in names {
            assert!(have.contains(n), "no {kind} holds a {n}: {have:?}");
        }
        let mounted: BTreeSet<&str> = envs
            .iter()
            .flat_map(|e| e.landmarks.iter())
            .filter_map(|l| match &l.kind {
                LandmarkKind::WallMounted { item } => Some(item.name()),
                _ => None,
            })
            .collect();
        for item in items {
            assert!(
                mounted.contains(item.name()),
                "no {kind} has a {} on a wall: {mounted:?}",
                item.name()
            );
        }
    }
}

#[test]
fn tables_have_the_floor_under_their_top_in_the_ground_truth() {
    let mut checked = 0;
    for case in cases() {
        let env = &case.env;
        for t in named(env, "table") {
            let LandmarkKind::Table { top_thickness_m } = t.kind else {
                unreachable!()
            };
            assert!(
                (0.02..=0.06).contains(&top_thickness_m),
                "{}: {t:?}",
                env.name
            );
            assert!(
                (0.35..=0.95).contains(&(t.z_max - t.z_min)),
                "{}: {t:?}",
                env.name
            );
            if covered(env, t, t.centre_xy, t.z_max + 0.5) {
                continue;
            }
            // the dense points: the floor, the underside, the top, and nothing between
            let near = points_near(env, t.centre_xy, 0.05);
            let under = t.z_max - top_thickness_m;
            let count = |lo: f64, hi: f64| near.iter().filter(|p| (lo..hi).contains(&p[2])).count();
            assert!(
                count(t.z_min - 0.01, t.z_min + 0.01) >= 5,
                "{}: no floor under {t:?}",
                env.name
            );
            assert!(
                count(under - 0.01, under + 0.01) >= 1,
                "{}: no underside of {t:?}",
                env.name
            );
            assert!(
                count(t.z_max - 0.01, t.z_max + 0.01) >= 5,
                "{}: no top on {t:?}",
                env.name
            );
            assert_eq!(
                count(t.z_min + 0.02, under - 0.02),
                0,
                "{}: something under {t:?}",
                env.name
            );
            // the ground truth has both: the floor as terrain, the top as elevation
            let (terrain, elevation) = case.truth_at(t.centre_xy).unwrap();
            assert!(
                (f64::from(terrain) - t.z_min).abs() < 0.015,
                "{}: terrain {terrain} under {t:?}",
                env.name
            );
            assert!(
                (f64::from(elevation) - t.z_max).abs() < 0.015,
                "{}: elevation {elevation} of {t:?}",
                env.name
            );
            checked += 1;
        }
    }
    assert!(checked >= 12, "only {checked} tables checked");
}

#[test]
fn shelves_leave_the_floor_free_under_their_lowest_board() {
    let mut checked = 0;
    for case in cases() {
        let env = &case.env;
        for s in named(env, "shelf") {
            let LandmarkKind::Shelf {
                board_tops_m,
                board_thickness_m,
            } = &s.kind
            else {
                unreachable!()
            };
            assert!(!board_tops_m.is_empty());
            assert!(
                board_tops_m.windows(2).all(|w| w[0] < w[1]),
                "{}: {s:?}",
                env.name
            );
            assert!((s.z_max - s.z_min) <= 2.0 + 1e-9, "{}: {s:?}", env.name);
            let lowest = board_tops_m[0];
            let under = lowest - board_thickness_m;
            if under - s.z_min < 0.08 {
                continue; // a bookcase on its plinth
            }
            let near = points_near(env, s.centre_xy, 0.05);
            let count = |lo: f64, hi: f64| near.iter().filter(|p| (lo..hi).contains(&p[2])).count();
            assert!(
                count(s.z_min - 0.01, s.z_min + 0.01) >= 5,
                "{}: no floor under {s:?}",
                env.name
            );
            assert!(
                count(lowest - 0.01, lowest + 0.01) >= 3,
                "{}: no board in {s:?}",
                env.name
            );
            assert_eq!(
                count(s.z_min + 0.02, under - 0.02),
                0,
                "{}: something under {s:?}",
                env.name
            );
            let (terrain, _) = case.truth_at(s.centre_xy).unwrap();
            assert!(
                (f64::from(terrain) - s.z_min).abs() < 0.015,
                "{}: terrain {terrain} under {s:?}",
                env.name
            );
            checked += 1;
        }
    }
    assert!(checked >= 4, "only {checked} shelves checked");
}

#[test]
fn services_overhead_hang_1_to_2_5_m_above_the_floor_and_are_seen_from_below() {
    let (mut low, mut high) = (0, 0);
    for case in cases() {
        let env = &case.env;
        let floor = named(env, "clear_floor")[0].z_min;
        for o in env.landmarks.iter().filter(|l| {
            matches!(
                l.kind,
                LandmarkKind::OverheadPipe { .. } | LandmarkKind::Beam | LandmarkKind::Duct
            )
        }) {
            let h = o.z_min - floor;
            assert!(
                (1.0..=2.5).contains(&h),
                "{}: {} {h} m above the floor: {o:?}",
                env.name,
                o.kind.name()
            );
            if let LandmarkKind::OverheadPipe { diameter_m } = o.kind {
                assert!((o.z_max - o.z_min - diameter_m).abs() < 1e-9);
            }
            // its underside is sampled (coarsely, so high up), with the room
            // below it
            let near = points_near(env, o.centre_xy, 0.15);
            assert!(
                near.iter().any(|p| (p[2] - o.z_min).abs() < 0.02),
                "{}: no underside of {o:?}",
                env.name
            );
            assert!(
                near.iter().any(|p| p[2] < o.z_min - 0.3),
                "{}: nothing below {o:?}",
                env.name
            );
            if h < 2.0 {
                // low pipes run along walls over free floor; the truth sees
                // both the floor and the pipe
                low += 1;
                let (terrain, elevation) = case.truth_at(o.centre_xy).unwrap();
                assert!(
                    (f64::from(terrain) - floor).abs() < 0.015,
                    "{}: terrain {terrain} under {o:?}",
                    env.name
                );
                if o.z_max - floor < 1.55 {
                    assert!(
                        f64::from(elevation) > o.z_min - 0.02
                            && f64::from(elevation) < o.z_max + 0.02,
                        "{}: elevation {elevation} under {o:?}",
                        env.name
                    );
                }
            } else {
                high += 1;
            }
        }
    }
    assert!(low >= 3 && high >= 10, "{low} low and {high} high services");
}

#[test]
fn doorways_are_open_under_a_lintel_with_frames_and_open_doors_beside_them() {
    let mut leaves = 0;
    for case in cases() {
        let env = &case.env;
        let doorways = named(env, "doorway");
        assert_eq!(
            doorways.len(),
            named(env, "door_frame").len(),
            "{}",
            env.name
        );
        for d in &doorways {
            let height = d.z_max - d.z_min;
            assert!((1.95..=2.15).contains(&height), "{}: {d:?}", env.name);
            let near = points_near(env, d.centre_xy, 0.2);
            // the floor, nothing in the opening but cables, the lintel above
            assert!(
                near.iter().any(|p| (p[2] - d.z_min).abs() < 0.01),
                "{}: no floor in {d:?}",
                env.name
            );
            let inside = near
                .iter()
                .filter(|p| {
                    d.contains_xy(p[0], p[1], 0.0) && p[2] > d.z_min + 0.05 && p[2] < d.z_max - 0.05
                })
                .count();
            assert_eq!(
                inside, 0,
                "{}: {inside} points in the opening {d:?}",
                env.name
            );
            assert!(
                near.iter().any(|p| (p[2] - d.z_max).abs() < 0.01),
                "{}: no lintel over {d:?}",
                env.name
            );
        }
        for leaf in named(env, "door_leaf") {
            // beside a doorway, its faces sampled up to its top
            let d = doorways
                .iter()
                .min_by(|a, b| {
                    let da = (a.centre_xy[0] - leaf.centre_xy[0])
                        .hypot(a.centre_xy[1] - leaf.centre_xy[1]);
                    let db = (b.centre_xy[0] - leaf.centre_xy[0])
                        .hypot(b.centre_xy[1] - leaf.centre_xy[1]);
                    da.total_cmp(&db)
                })
                .unwrap();
            // hinged at a jamb: its centre within about a door's width
            let dist =
                (d.centre_xy[0] - leaf.centre_xy[0]).hypot(d.centre_xy[1] - leaf.centre_xy[1]);
            assert!(
                dist < 2.0 * d.half_extent_xy[0] + 0.3,
                "{}: {leaf:?} {dist} m from {d:?}",
                env.name
            );
            assert!(
                (2.0 * leaf.half_extent_xy[0] - 2.0 * d.half_extent_xy[0]).abs() < 0.15,
                "{}: {leaf:?} does not fit {d:?}",
                env.name
            );
            assert!(
                (1.9..=2.15).contains(&(leaf.z_max - leaf.z_min)),
                "{}: {leaf:?}",
                env.name
            );
            let on = points_near(env, leaf.centre_xy, 0.3)
                .into_iter()
                .filter(|p| leaf.contains_xy(p[0], p[1], -0.01))
                .collect::<Vec<_>>();
            assert!(
                on.iter()
                    .any(|p| p[2] > leaf.z_max - 0.3 && p[2] <= leaf.z_max + 0.01),
                "{}: {leaf:?}",
                env.name
            );
            assert!(
                on.iter().any(|p| p[2] < leaf.z_min + 0.3),
                "{}: {leaf:?}",
                env.name
            );
            leaves += 1;
        }
    }
    assert!(leaves >= 6, "only {leaves} open doors");
}

#[test]
fn wall_mounted_things_hang_over_free_floor() {
    let mut checked = 0;
    for case in cases() {
        let env = &case.env;
        let floor = named(env, "clear_floor")[0].z_min;
        for w in named(env, "wall_mounted") {
            let LandmarkKind::WallMounted { item } = w.kind else {
                unreachable!()
            };
            assert!(
                w.z_min >= floor + 0.1 && w.z_max <= floor + 2.0 + 1e-9,
                "{}: {w:?}",
                env.name
            );
            if matches!(item, MountedItem::Cabinet | MountedItem::Board) {
                continue; // over a worktop or a basin; boards are a few cm deep
            }
            let near: Vec<[f64; 3]> = points_near(env, w.centre_xy, 0.3)
                .into_iter()
                .filter(|p| w.contains_xy(p[0], p[1], 0.005))
                .collect();
            assert!(
                near.iter().any(|p| p[2] < floor + 0.01),
                "{}: no floor under {w:?}",
                env.name
            );
            assert!(
                near.iter().any(|p| (p[2] - w.z_max).abs() < 0.01),
                "{}: no top on {w:?}",
                env.name
            );
            assert!(
                near.iter().any(|p| (p[2] - w.z_min).abs() < 0.01),
                "{}: no underside of {w:?}",
                env.name
            );
            let gap = near
                .iter()
                .filter(|p| {
                    w.contains_xy(p[0], p[1], 0.015) && p[2] > floor + 0.02 && p[2] < w.z_min - 0.02
                })
                .count();
            assert_eq!(gap, 0, "{}: {gap} points under {w:?}", env.name);
            checked += 1;
        }
    }
    assert!(checked >= 15, "only {checked} checked");
}

#[test]
fn interior_stairs_have_their_steps() {
    let mut seen = BTreeSet::new();
    for case in cases() {
        let env = &case.env;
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
            for k in 0..steps {
                let u = -st.half_extent_xy[0] + (f64::from(k) + 0.5) * tread_m;
                // below services overhead (the flight of a platform passes under them)
                let mut z: Vec<f64> = points_near(env, st.to_world(u, 0.0), 0.04)
                    .iter()
                    .map(|p| p[2])
                    .filter(|&z| z < st.z_min + f64::from(k + 1) * riser_m + 0.5)
                    .collect();
                z.sort_by(f64::total_cmp);
                let median = z[z.len() / 2];
                let want = st.z_min + f64::from(k + 1) * riser_m;
                assert!(
                    (median - want).abs() < 0.01,
                    "{}: step {k} at {median}, want {want}",
                    env.name
                );
            }
            seen.insert(env.kind.clone());
        }
    }
    for kind in ["apartment", "plant_room"] {
        assert!(seen.contains(kind), "no stairs in an {kind}");
    }
}

#[test]
fn interiors_leave_free_floor_for_poses() {
    for case in cases() {
        let env = &case.env;
        let poses = case.prep.free.iter().filter(|&&f| f).count();
        let cells = case.prep.truth.grid().cell_count();
        // a crowded interior's rooms are fuller, still with room for poses
        let least = if env.crowding > 1.0 { 0.03 } else { 0.05 };
        assert!(
            poses as f64 >= least * cells as f64,
            "{}: {poses} free of {cells} cells",
            env.name
        );
        // each patch kept clear, if large enough for the robot's footprint
        // disc (0.3 m) and clearance (0.3 m), is free in the ground truth
        let mut large = 0;
        for f in named(env, "clear_floor")
            .into_iter()
            .filter(|f| f.half_extent_xy[0] >= 0.6)
        {
            assert!(case.free_at(f.centre_xy), "{}: {f:?} is not free", env.name);
            large += 1;
        }
        assert!(large >= 1, "{}: no large clear floor", env.name);
    }
}

#[test]
fn the_smallest_footprint_still_holds_every_interior() {
    let params = ProceduralParams {
        size_m: 8.0,
        spacing_m: 0.05,
        ..ProceduralParams::default()
    };
    for seed in INTERIOR_SEEDS.start..INTERIOR_SEEDS.start + 30 {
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
        for must in ["clear_floor", "doorway", "ceiling", "cable"] {
            assert!(
                env.landmarks_named(must).next().is_some(),
                "{}: no {must}",
                env.name
            );
        }
        let want: &[&str] = match env.kind.as_str() {
            "office" => &["table", "chair", "wall_mounted"],
            "apartment" => &["box", "wall_mounted"],
            _ => &["overhead_pipe", "beam", "wall_mounted"],
        };
        for w in want {
            assert!(
                env.landmarks_named(w).next().is_some(),
                "{}: no {w}",
                env.name
            );
        }
    }
}

/// Points and generation time per interior kind at the defaults; run with
/// `cargo test --release --test tests sim_interiors::defaults -- --ignored --nocapture`.
#[test]
#[ignore = "timing report, release build"]
fn defaults_points_and_time_per_interior_kind() {
    for seed in INTERIOR_SEEDS.start..INTERIOR_SEEDS.start + 6 {
        let t = std::time::Instant::now();
        let env = procedural(seed, &ProceduralParams::default()).unwrap();
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{:<30} {:>6.2} M points {:>6.2} s  z {:.2} .. {:.2}  {} landmarks",
            env.name,
            env.cloud.len() as f64 / 1e6,
            dt,
            env.bounds_min[2],
            env.bounds_max[2],
            env.landmarks.len()
        );
    }
}

//! One-viewpoint survey scans (`unrealnet_sim::single_view`): what the
//! scanner records of a room with a box on its floor.

use crate::ground_truth::{panel, room_walls, solid_box};
use unrealnet_core::cloud::PointCloud;
use unrealnet_sim::dataset::DatasetParams;
use unrealnet_sim::single_view::{SURVEY_HEIGHT_M, survey_scan};

const S: f64 = 0.02;
const BOX: ([f64; 2], [f64; 2], f64) = ([0.7, 1.3], [0.2, 0.8], 0.8);

/// A 6 m x 6 m floor at z = 0 with 2.5 m walls and a solid 0.6 m x 0.6 m x
/// 0.8 m box on it, sampled every 2 cm.
fn room() -> PointCloud {
    let mut xyz = Vec::new();
    panel(&mut xyz, [-3.0, 3.0], [-3.0, 3.0], 0.0, S);
    room_walls(&mut xyz, 3.0, 2.5, S);
    let (bx, by, bh) = BOX;
    solid_box(&mut xyz, bx, by, bh, S);
    PointCloud::from_xyz(xyz)
}

/// Points on the box's vertical face at `x = face_x` (away from its edges).
fn on_x_face(cloud: &PointCloud, face_x: f64) -> usize {
    let (_, by, bh) = BOX;
    cloud
        .xyz()
        .iter()
        .filter(|p| (f64::from(p[0]) - face_x).abs() < 0.01)
        .filter(|p| f64::from(p[1]) > by[0] + 0.05 && f64::from(p[1]) < by[1] - 0.05)
        .filter(|p| f64::from(p[2]) > 0.05 && f64::from(p[2]) < bh - 0.05)
        .count()
}

#[test]
fn a_survey_scan_keeps_what_one_viewpoint_sees_and_drops_the_rest() {
    let env = room();
    let params = DatasetParams::default();
    // a scanner on either side of the box, along x
    let mut sides = [false; 2];
    for seed in 0..40 {
        let scan = survey_scan(&env, &params, seed).unwrap();
        let [sx, sy, sz] = scan.scanner_m;
        assert!((SURVEY_HEIGHT_M[0]..=SURVEY_HEIGHT_M[1]).contains(&scan.height_m));
        assert!(
            (sz - scan.height_m).abs() < 0.02,
            "scanner {sz} m up over a floor at 0"
        );
        assert!(sx.abs() < 3.0 && sy.abs() < 3.0);
        assert_eq!(scan.points_before, env.len());
        assert!(
            scan.cloud.len() < env.len(),
            "{} of {} points",
            scan.cloud.len(),
            env.len()
        );
        // the box's face towards the scanner is seen, the face away from it is not
        let (bx, by, _) = BOX;
        if sy <= by[0] || sy >= by[1] {
            continue; // the scanner sees both x faces at a slant or neither
        }
        let (near, far) = if sx < bx[0] {
            (bx[0], bx[1])
        } else if sx > bx[1] {
            (bx[1], bx[0])
        } else {
            continue;
        };
        sides[usize::from(sx > bx[1])] = true;
        assert!(
            on_x_face(&scan.cloud, near) > 100,
            "seed {seed}: near face unseen"
        );
        assert_eq!(
            on_x_face(&scan.cloud, far),
            0,
            "seed {seed}: the far face was seen"
        );
        assert!(on_x_face(&env, far) > 100);
    }
    assert!(
        sides.iter().any(|&s| s),
        "no seed put the scanner beside the box"
    );
    // deterministic in the seed, and the seed moves the scanner
    let a = survey_scan(&env, &params, 3).unwrap();
    assert_eq!(
        a.cloud.xyz(),
        survey_scan(&env, &params, 3).unwrap().cloud.xyz()
    );
    assert_ne!(
        a.scanner_m,
        survey_scan(&env, &params, 4).unwrap().scanner_m
    );
}

//! One-viewpoint survey scans (`unrealnet_sim::single_view`): what the
//! scanner records of a room with a box on its floor.

use unrealnet_core::cloud::PointCloud;
use unrealnet_sim::dataset::DatasetParams;
use unrealnet_sim::single_view::{SURVEY_HEIGHT_M, survey_scan};

const S: f64 = 0.02;
const BOX: ([f64; 2], [f64; 2], f64) = ([0.7, 1.3], [0.2, 0.8], 0.8);

/// A 6 m x 6 m floor at z = 0 with 2.5 m walls and a solid 0.6 m x 0.6 m x
/// 0.8 m box on it, sampled every 2 cm.
fn room() -> PointCloud {
    let mut xyz = Vec::new();
    let n = (6.0 / S).round() as usize;
    let grid = |i: usize| -3.0 + i as f64 * S;
    for i in 0..=n {
        for j in 0..=n {
            xyz.push([grid(i) as f32, grid(j) as f32, 0.0]);
        }
    }
    let (bx, by, bh) = BOX;
    let mut wall = |a: [f64; 2], b: [f64; 2], top: f64| {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let (nu, nz) = ((len / S).round() as usize, (top / S).round() as usize);
        for i in 0..=nu {
            let t = i as f64 / nu as f64;
            for k in 0..=nz {
                let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
                xyz.push([x as f32, y as f32, (k as f64 * S) as f32]);
            }
        }
    };
    let c = [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]];
    for k in 0..4 {
        wall(c[k], c[(k + 1) % 4], 2.5);
    }
    let b = [
        [bx[0], by[0]],
        [bx[1], by[0]],
        [bx[1], by[1]],
        [bx[0], by[1]],
    ];
    for k in 0..4 {
        wall(b[k], b[(k + 1) % 4], bh);
    }
    let (nx, ny) = (
        ((bx[1] - bx[0]) / S).round() as usize,
        ((by[1] - by[0]) / S).round() as usize,
    );
    for i in 0..=nx {
        for j in 0..=ny {
            xyz.push([
                (bx[0] + i as f64 * S) as f32,
                (by[0] + j as f64 * S) as f32,
                bh as f32,
            ]);
        }
    }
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

//! Unit tests of the fusion (the module's private state is checked here).

use super::*;

/// Sets map cell `(r, c)` of every layer to `value` (count 1).
fn set(map: &mut FusedMap, r: usize, c: usize, value: f32) {
    let (cells, j) = (map.grid.cell_count(), map.storage_index(r, c));
    for k in 0..FEATURE_COUNT {
        map.mean[k * cells + j] = value + k as f32;
        map.var[k * cells + j] = 1.0;
    }
    map.count[j] = 1;
}

#[test]
fn scrolling_the_ring_matches_moving_every_cell() {
    let n = 7;
    let mut map = FusedMap::new(GridSpec::new(0.35, 0.05).unwrap()).unwrap();
    // `want`: the map in row-major order, moved cell by cell by definition
    let mut want = vec![f32::NAN; n * n];
    let mut next = 0.0;
    let moves = [
        (1, 0),
        (0, -1),
        (3, 2),
        (-2, 5),
        (6, -6),
        (-1, -1),
        (0, 0),
        (7, 0),
        (2, -9),
        (-3, 1),
    ];
    for (step, (kx, ky)) in moves.into_iter().enumerate() {
        // fill every unobserved cell with a new value
        for (i, w) in want.iter_mut().enumerate() {
            if w.is_nan() {
                next += 10.0;
                *w = next;
                set(&mut map, i / n, i % n, next);
            }
        }
        let [x, y] = map.grid.centre_xy_m;
        let got = map
            .recentre([x + kx as f64 * 0.05, y + ky as f64 * 0.05])
            .unwrap();
        assert_eq!(got, (kx, ky));
        let old = want.clone();
        for r in 0..n as i64 {
            for c in 0..n as i64 {
                let (ro, co) = (r - kx, c - ky);
                let inside = (0..n as i64).contains(&ro) && (0..n as i64).contains(&co);
                want[(r * n as i64 + c) as usize] = if inside {
                    old[(ro * n as i64 + co) as usize]
                } else {
                    f32::NAN
                };
            }
        }
        let snap = map.snapshot();
        let counts = map.counts();
        for k in 0..FEATURE_COUNT {
            for i in 0..n * n {
                let (m, w) = (snap.mean[k * n * n + i], want[i] + k as f32);
                assert!(
                    m == w || (m.is_nan() && w.is_nan()),
                    "move {step} ({kx}, {ky}), layer {k}, cell {i}: {m} vs {w}"
                );
                assert_eq!(counts[i], u32::from(w.is_finite()), "move {step}, cell {i}");
                let r = (i / n, i % n);
                let [cx, cy] = map.grid.cell_centre(r.0, r.1);
                let at = map.value_at(Feature::ALL[k], [cx, cy]).map(|(m, _)| m);
                assert_eq!(
                    at,
                    w.is_finite().then_some(w),
                    "value_at, move {step}, cell {i}"
                );
            }
        }
    }
}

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

/// The world key of map cell `(r, c)`: twice its centre in cells (whole
/// numbers for odd and even windows alike).
fn world_key(map: &FusedMap, r: usize, c: usize) -> (i64, i64) {
    let [x, y] = map.grid.cell_centre(r, c);
    let s = map.grid.cell_size_m;
    ((2.0 * x / s).round() as i64, (2.0 * y / s).round() as i64)
}

/// Scrolling moves every cell with the world: a cell that leaves the window
/// is kept in its tile and comes back, bit for bit, when the window returns
/// (issue 29); a world cell never mapped enters unobserved.
#[test]
#[allow(clippy::needless_range_loop)]
fn scrolling_the_ring_matches_moving_every_cell() {
    for n in [7usize, 8] {
        let mut map = FusedMap::new(GridSpec::new(0.05 * n as f64, 0.05).unwrap()).unwrap();
        // `world`: every value ever set, by world cell
        let mut world = std::collections::HashMap::new();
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
            (40, 3),
            (-47, -3),
            (-5, 9),
            (0, -9),
        ];
        for (step, (kx, ky)) in moves.into_iter().enumerate() {
            // fill every unobserved cell with a new value
            let counts = map.counts();
            for i in 0..n * n {
                if counts[i] == 0 {
                    next += 10.0;
                    set(&mut map, i / n, i % n, next);
                    world.insert(world_key(&map, i / n, i % n), next);
                }
            }
            let [x, y] = map.grid.centre_xy_m;
            let got = map
                .recentre([x + kx as f64 * 0.05, y + ky as f64 * 0.05])
                .unwrap();
            assert_eq!(got, (kx, ky));
            let snap = map.snapshot();
            let counts = map.counts();
            for i in 0..n * n {
                let w = world
                    .get(&world_key(&map, i / n, i % n))
                    .copied()
                    .unwrap_or(f32::NAN);
                for k in 0..FEATURE_COUNT {
                    let (m, w) = (snap.mean[k * n * n + i], w + k as f32);
                    assert!(
                        m == w || (m.is_nan() && w.is_nan()),
                        "n {n}, move {step} ({kx}, {ky}), layer {k}, cell {i}: {m} vs {w}"
                    );
                    let [cx, cy] = map.grid.cell_centre(i / n, i % n);
                    let at = map.value_at(Feature::ALL[k], [cx, cy]).map(|(m, _)| m);
                    assert_eq!(
                        at,
                        w.is_finite().then_some(w),
                        "value_at, move {step}, cell {i}"
                    );
                }
                assert_eq!(counts[i], u32::from(w.is_finite()), "move {step}, cell {i}");
            }
        }
        // every cell is in one place: the window or a tile
        let in_tiles: usize = map
            .tiles()
            .keys()
            .map(|k| map.tiles().get(k).unwrap().live_cells())
            .sum();
        let in_window = map.counts().iter().filter(|&&c| c > 0).count();
        assert_eq!(in_tiles + in_window, world.len());
    }
}

/// Past its bound the store spills the least recently used tiles; given
/// back before the window returns, they restore the cells.
#[test]
fn spilled_tiles_come_back_when_inserted_before_the_window_returns() {
    let n = 40;
    let mut map = FusedMap::new(GridSpec::new(0.05 * n as f64, 0.05).unwrap()).unwrap();
    let bound = map.min_tiles();
    map.tiles_mut().set_max_tiles(bound);
    let fill = |map: &mut FusedMap| {
        let counts = map.counts();
        for r in 0..n {
            for c in 0..n {
                if counts[r * n + c] == 0 {
                    set(map, r, c, (r * n + c) as f32);
                }
            }
        }
    };
    fill(&mut map);
    let before = map.snapshot();
    let mut spilled = Vec::new();
    // walk 30 m along +x in 1 m steps, mapping as it goes, keeping what spills
    for k in 1..=30 {
        map.recentre([k as f64, 0.0]).unwrap();
        fill(&mut map);
        spilled.extend(map.tiles_mut().take_spilled());
    }
    assert!(map.tiles().len() <= bound);
    assert!(!spilled.is_empty());
    // back home: the tiles the window needs, given back first
    let keys = map.tiles_for_window([0.0, 0.0]);
    for (key, tile) in spilled.drain(..) {
        if keys.contains(&key) {
            map.insert_tile(key, tile).unwrap();
        }
    }
    assert!(
        map.tiles_mut()
            .take_spilled()
            .iter()
            .all(|(k, _)| !keys.contains(k))
    );
    map.recentre([0.0, 0.0]).unwrap();
    let after = map.snapshot();
    for (a, b) in before.mean.iter().zip(&after.mean) {
        assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
    }
}

#[test]
fn a_tile_round_trips_through_its_bytes_and_bad_bytes_are_named() {
    use super::tiles::{decode_tile, encode_tile};
    let n = 40;
    let mut map = FusedMap::new(GridSpec::new(0.05 * n as f64, 0.05).unwrap()).unwrap();
    for r in 0..n {
        for c in 0..n {
            set(&mut map, r, c, (r * n + c) as f32);
        }
    }
    map.recentre([10.0, 0.0]).unwrap();
    let key = *map.tiles().keys().next().unwrap();
    let tile = map.tiles().get(&key).unwrap().clone();
    let bytes = encode_tile(key, 0.05, &tile);
    // (NaN != NaN: compared as bytes)
    let back = decode_tile(&bytes, key, 0.05).unwrap();
    assert!(
        encode_tile(key, 0.05, &back) == bytes,
        "the tile changed on its way through bytes"
    );
    assert_eq!(back.live_cells(), tile.live_cells());
    assert!(
        decode_tile(&bytes, (key.0 + 1, key.1), 0.05)
            .unwrap_err()
            .to_string()
            .contains("expected")
    );
    assert!(decode_tile(&bytes, key, 0.1).is_err());
    assert!(decode_tile(&bytes[1..], key, 0.05).is_err());
    let mut bad = bytes.clone();
    // a variance of -1 in the first cell
    let at = 40 + 4 * FEATURE_COUNT * 32 * 32;
    bad[at..at + 4].copy_from_slice(&(-1.0f32).to_le_bytes());
    assert!(
        decode_tile(&bad, key, 0.05)
            .unwrap_err()
            .to_string()
            .contains("variance")
    );
}

/// A region query reads what scrolled out (tiles) as well as the window:
/// after a 30 m walk the home area comes back exactly at the map's cell
/// size, and at twice it the heights are block means, the others block
/// maxima (issue 29).
#[test]
fn a_region_query_reads_the_tiles_at_the_cell_size_and_coarser() {
    use super::region::{RegionBounds, RegionSpec};
    let n = 40;
    let mut map = FusedMap::new(GridSpec::new(0.05 * n as f64, 0.05).unwrap()).unwrap();
    for r in 0..n {
        for c in 0..n {
            set(&mut map, r, c, (r * n + c) as f32);
        }
    }
    let home = map.snapshot();
    let bounds = RegionBounds {
        max_cells: 1 << 20,
        max_world_cells: 1 << 22,
    };
    for k in 1..=30 {
        map.recentre([k as f64, 0.0]).unwrap();
    }
    // home: 2 m x 2 m around the origin, every cell now in tiles
    let spec = RegionSpec {
        x_min_m: -0.999,
        y_min_m: -0.999,
        x_max_m: 0.999,
        y_max_m: 0.999,
        cell_m: None,
    };
    let r = map.region(&spec, &bounds, &|_, _| None).unwrap();
    assert_eq!(r.grid().cells_per_side(), n);
    assert_eq!(r.grid().centre_xy_m(), home.grid().centre_xy_m());
    for (a, b) in r.mean().iter().zip(home.mean()) {
        assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
    }
    // at 0.1 m: 20 x 20 blocks of 2 x 2 cells
    let coarse = map
        .region(
            &RegionSpec {
                cell_m: Some(0.1),
                ..spec
            },
            &bounds,
            &|_, _| None,
        )
        .unwrap();
    assert_eq!(coarse.grid().cells_per_side(), n / 2);
    let cells = (n / 2) * (n / 2);
    for br in 0..n / 2 {
        for bc in 0..n / 2 {
            let home_cells: Vec<usize> = [(0, 0), (0, 1), (1, 0), (1, 1)]
                .iter()
                .map(|(dr, dc)| (2 * br + dr) * n + 2 * bc + dc)
                .collect();
            for f in Feature::ALL {
                let k = f.index();
                let vals: Vec<f32> = home_cells
                    .iter()
                    .map(|&i| home.mean()[k * n * n + i])
                    .collect();
                let want = if matches!(f, Feature::Terrain | Feature::Elevation) {
                    vals.iter().sum::<f32>() / 4.0
                } else {
                    vals.iter().copied().fold(f32::MIN, f32::max)
                };
                let got = coarse.mean()[k * cells + br * (n / 2) + bc];
                assert!(
                    (got - want).abs() < 1e-3,
                    "{f:?} block ({br}, {bc}): {got} vs {want}"
                );
            }
        }
    }
    // bad boxes and cell sizes, named; a box past the bounds refused
    let e = |s: RegionSpec| {
        map.region(&s, &bounds, &|_, _| None)
            .unwrap_err()
            .to_string()
    };
    assert!(
        e(RegionSpec {
            cell_m: Some(0.07),
            ..spec
        })
        .contains("cell_m")
    );
    assert!(
        e(RegionSpec {
            x_max_m: -2.0,
            ..spec
        })
        .contains("region")
    );
    let tight = RegionBounds {
        max_cells: 100,
        max_world_cells: 1 << 22,
    };
    assert!(
        map.region(&spec, &tight, &|_, _| None)
            .unwrap_err()
            .to_string()
            .contains("limits.max_region_cells")
    );
}

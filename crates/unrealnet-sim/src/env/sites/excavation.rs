//! The `excavation` kind: uneven ground around a deep pit.

use crate::env::LandmarkKind;
use crate::env::field::{Area, Form, Layer};
use crate::env::geometry::{Aabb, Rect2};
use crate::env::layout::{Contents, Layout};
use crate::env::levels::{Way, steps_for};
use std::f64::consts::PI;

/// An excavation: uneven ground around a deep pit with sheet-pile walls,
/// reached by an earth ramp (west side, canonical frame) and stairs (east
/// side); spoil heaps, trenches, large pipes, clutter and cables around it;
/// a clear flat patch, pipes and clutter on its bottom.
pub(in crate::env) fn excavation(l: &mut Layout) {
    let s = l.size;
    let amplitude = l.rng.range(0.1, 0.3);
    let grit = l.rng.range(0.004, 0.01);
    l.set_terrain(amplitude, 0.0, grit);
    // at least 4 x 3.5 m: room for a ramp, stairs and a clear patch
    let px = (s * l.rng.range(0.45, 0.6)).max(4.0);
    let py = (s * l.rng.range(0.35, 0.5)).max(3.5);
    let (x0, y0) = (
        l.rng.range(1.0, s - 1.0 - px),
        l.rng.range(1.0, s - 1.0 - py),
    );
    let pit = Rect2::axis_aligned(Aabb::new(x0, y0, x0 + px, y0 + py));
    let rim = rim_heights(l, &pit);
    let rim_low = rim.iter().copied().fold(f64::INFINITY, f64::min);
    let rim_high = rim.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let angle = l.rng.range(10.0f64, 20.0).to_radians();
    // the ramp runs along the south or north wall of the pit
    let ramp_w = l.rng.range(2.5, 3.5).min(0.5 * py);
    let ramp_y = if l.rng.chance(0.5) {
        y0 + ramp_w / 2.0
    } else {
        y0 + py - ramp_w / 2.0
    };
    let ramp_top = l.height_at([x0, ramp_y]);
    let depth = l
        .rng
        .range(1.2, 2.5)
        .min(0.5 * px * angle.tan() - (ramp_top - rim_low))
        .min(0.3 * px)
        .max(0.45);
    let bottom = rim_low - depth;
    l.add_shape(Area::Rect(pit), Form::Flat(bottom), Layer::Ground, true);
    l.mark(LandmarkKind::Hole, &pit, bottom, rim_high);
    let ramp_len = ((ramp_top - bottom) / angle.tan()).min(0.6 * px);
    let ramp = Way::Ramp {
        len: ramp_len,
        z_low: bottom,
        z_high: ramp_top,
    };
    l.way_to_edge([x0, ramp_y], PI, ramp_w, ramp);
    // stairs down the east wall, clear of the ramp
    let stairs_w = l.rng.range(1.0, 1.4);
    let x1 = x0 + px;
    let tread = l.rng.range(0.25, 0.3);
    let run = f64::from(steps_for(rim_high - bottom).0) * tread;
    let wall = Aabb::new(x1 - run, y0 + 0.3, x1, y0 + py - 0.3);
    if let Some(r) = l.find_spot(wall, [run / 2.0, stairs_w / 2.0], Some(0.0), 0.0) {
        // exact rise to the rim where the stairs arrive
        let (steps, riser) = steps_for(l.height_at([x1 + 0.05, r.centre[1]]) - bottom);
        let stairs = Way::Stairs {
            z_low: bottom,
            flight: (steps, riser, tread),
        };
        l.way_to_edge([x1, r.centre[1]], 0.0, stairs_w, stairs);
    }
    l.reserve_edges(&pit, 0.3);
    let inside = pit.aabb().expand(-0.35);
    let contents = Contents {
        clear_floors: 1,
        pipes: l.some(0, 2),
        clutter: l.clutter_count(inside, 0.1),
        ..Contents::default()
    };
    l.furnish(inside, contents);
    let all = l.footprint().expand(-0.2);
    for _ in 0..l.some(1, 2) {
        l.trench(all, (0.4, 0.9), (2.0, 0.5 * s), (0.4, 1.2));
    }
    let contents = Contents {
        heaps: l.some(2, 4),
        pallets: l.some(0, 1),
        clutter: l.clutter_count(all, 0.06),
        ..Contents::default()
    };
    l.furnish(all, contents);
    l.pipe_bundle(all, (0.2, 0.4));
    for _ in 0..l.some(1, 2) {
        l.pipe(all, (0.15, 0.4), (1.0, 4.0));
    }
    let n = l.some(1, 2);
    l.cables(inside, n);
    let n = l.some(1, 2);
    l.cables(all, n);
}

/// Ground heights around the rim of `r`, every 0.5 m.
fn rim_heights(l: &Layout, r: &Rect2) -> Vec<f64> {
    let a = r.aabb();
    let [w, d] = a.size();
    let (nx, ny) = ((w / 0.5).ceil() as usize, (d / 0.5).ceil() as usize);
    let mut out = Vec::new();
    for k in 0..=nx {
        let x = a.min[0] + w * k as f64 / nx as f64;
        out.push(l.height_at([x, a.min[1]]));
        out.push(l.height_at([x, a.max[1]]));
    }
    for k in 0..=ny {
        let y = a.min[1] + d * k as f64 / ny as f64;
        out.push(l.height_at([a.min[0], y]));
        out.push(l.height_at([a.max[0], y]));
    }
    out
}

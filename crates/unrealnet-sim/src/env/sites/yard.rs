//! The `yard` kind: an outdoor storage yard on uneven ground.

use crate::env::layout::{Contents, Layout};

/// An outdoor storage yard: uneven ground with concrete slabs, a site
/// container, gravel and sand heaps, pallet stacks, boxes, pipe bundles, a
/// trench, bricks and debris, cables.
pub(in crate::env) fn yard(l: &mut Layout) {
    let s = l.size;
    let amplitude = l.rng.range(0.05, 0.3);
    let grit = l.rng.range(0.002, 0.006);
    l.set_terrain(amplitude, 0.0, grit);
    let all = l.footprint().expand(-0.2);
    l.slab(all, (2.5, (0.35 * s).min(6.0)));
    if l.rng.chance(0.5) {
        l.slab(all, (2.0, (0.3 * s).min(4.0)));
    }
    let length = if s >= 14.0 { 6.06 } else { 2.99 };
    if let Some(r) = l.find_spot(all, [length / 2.0, 1.22], Some(0.0), 0.5) {
        let floor = l.min_height_under(&r);
        l.add_box(r, floor, 2.59);
        l.reserve(r.aabb().expand(0.05), true);
    }
    l.trench(all, (0.4, 0.8), (0.3 * s, 0.6 * s), (0.5, 1.2));
    let contents = Contents {
        heaps: l.some(2, 4),
        pallets: l.some(2, 4),
        box_stacks: l.some(1, 2),
        pipes: l.some(1, 3),
        clutter: l.clutter_count(all, 0.12),
        ..Contents::default()
    };
    l.furnish(all, contents);
    for _ in 0..l.some(1, 2) {
        l.pipe_bundle(all, (0.1, 0.3));
    }
    let n = l.some(2, 4);
    l.cables(all, n);
}

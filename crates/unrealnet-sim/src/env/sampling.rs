//! Surface sampling: the height field on a jittered lattice with its
//! vertical faces found by bisection, and the tubes and panels off it, at
//! the density bands of the module docs ([`FACE_BANDS`] by height
//! above the foot of a face); noise along z or the surface normal.

use super::field::Field;
use super::geometry::{Aabb, axpy3, cross3, lerp, norm3, sub3};
use super::{COARSE_SPACING_FACTOR, FINE_FACE_HEIGHT_M, MID_FACE_HEIGHT_M};
use crate::rng::Rng;
use std::f64::consts::TAU;

/// Lattice points per tile side: tiles bound the shapes each point tests
/// and are the unit of parallel work.
const TILE: usize = 64;
/// Jitter of a lattice point, as a fraction of the spacing either way.
const JITTER: f64 = 0.3;
/// Bisection steps locating a vertical face between two lattice points.
const BISECTIONS: usize = 12;
/// Bands of a vertical face by height above its foot: top of the band (m)
/// and spacing multiplier.
pub(super) const FACE_BANDS: [(f64, f64); 3] = [
    (FINE_FACE_HEIGHT_M, 1.0),
    (MID_FACE_HEIGHT_M, 2.0),
    (f64::INFINITY, COARSE_SPACING_FACTOR),
];

/// The jittered sampling lattice over `[0, size]²`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Lattice {
    /// Points per side.
    pub(super) n: usize,
    /// Distance between points (m).
    pub(super) step: f64,
}

/// One height-field sample.
#[derive(Debug, Clone, Copy)]
struct Sample {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
    pub(super) visible: bool,
}

/// The random stream of lattice point `(i, j)`, sub-stream `k` (0: position,
/// 1: top noise, 2 and 3: faces towards +x and +y).
fn lattice_rng(base: &Rng, i: usize, j: usize, k: u64) -> Rng {
    base.fork(((i as u64) << 34) | ((j as u64) << 4) | k)
}

/// Samples the height field: its visible tops and its vertical faces.
///
/// Work is split by tiles over threads; every point's randomness comes from
/// its own lattice stream and tiles are concatenated in order, so the result
/// does not depend on the number of threads.
pub(super) fn sample_height_field(
    field: &Field,
    lattice: Lattice,
    noise: f64,
    rng: &Rng,
    threads: usize,
) -> Vec<[f32; 3]> {
    let tiles_per_side = lattice.n.div_ceil(TILE);
    let tiles: Vec<(usize, usize)> = (0..tiles_per_side)
        .flat_map(|ti| (0..tiles_per_side).map(move |tj| (ti, tj)))
        .collect();
    let threads = threads.clamp(1, tiles.len());
    let chunk = tiles.len().div_ceil(threads);
    let parts: Vec<Vec<[f32; 3]>> = std::thread::scope(|scope| {
        let handles: Vec<_> = tiles
            .chunks(chunk)
            .map(|part| {
                scope.spawn(move || {
                    let mut out = Vec::new();
                    let mut buf = Vec::new();
                    for &tile in part {
                        sample_tile(field, lattice, noise, rng, tile, &mut buf, &mut out);
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    parts.concat()
}

fn sample_tile(
    field: &Field,
    lat: Lattice,
    noise: f64,
    rng: &Rng,
    (ti, tj): (usize, usize),
    buf: &mut Vec<Sample>,
    out: &mut Vec<[f32; 3]>,
) {
    let (i0, j0) = (ti * TILE, tj * TILE);
    let (i1, j1) = ((i0 + TILE).min(lat.n), (j0 + TILE).min(lat.n));
    // one more row and column: the neighbours faces are looked for towards
    let (ie, je) = ((i1 + 1).min(lat.n), (j1 + 1).min(lat.n));
    let h = lat.step;
    let region = Aabb::new(i0 as f64 * h, j0 as f64 * h, ie as f64 * h, je as f64 * h).expand(h);
    let idx = field.shapes_in(&region);
    let w = je - j0;
    buf.clear();
    for i in i0..ie {
        for j in j0..je {
            let mut r = lattice_rng(rng, i, j, 0);
            let x = (i as f64 + 0.5 + JITTER * (2.0 * r.uniform() - 1.0)) * h;
            let y = (j as f64 + 0.5 + JITTER * (2.0 * r.uniform() - 1.0)) * h;
            let (z, visible) = field.height(&idx, x, y);
            buf.push(Sample { x, y, z, visible });
        }
    }
    let cliff = 1.5 * h;
    for i in i0..i1 {
        for j in j0..j1 {
            let a = buf[(i - i0) * w + (j - j0)];
            if a.visible {
                let z = a.z + noise * lattice_rng(rng, i, j, 1).normal();
                out.push([a.x as f32, a.y as f32, z as f32]);
            }
            for (k, (di, dj)) in [(2, (1, 0)), (3, (0, 1))] {
                let (ib, jb) = (i + di, j + dj);
                if ib >= ie || jb >= je {
                    continue;
                }
                let b = buf[(ib - i0) * w + (jb - j0)];
                if (a.z - b.z).abs() > cliff {
                    let mut r = lattice_rng(rng, i, j, k);
                    sample_face(field, &idx, a, b, cliff, h, noise, &mut r, out);
                }
            }
        }
    }
}

/// Samples the vertical face between samples `a` and `b`, if there is one:
/// its position is found by bisection, its extent from the heights either
/// side of it.
#[allow(clippy::too_many_arguments)]
fn sample_face(
    field: &Field,
    idx: &[u32],
    a: Sample,
    b: Sample,
    cliff: f64,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let (mut lo, mut hi, mut z_a, mut z_b) = (0.0, 1.0, a.z, b.z);
    for _ in 0..BISECTIONS {
        let t = 0.5 * (lo + hi);
        let (z, _) = field.height(idx, lerp(a.x, b.x, t), lerp(a.y, b.y, t));
        if (z - a.z).abs() <= (z - b.z).abs() {
            (lo, z_a) = (t, z);
        } else {
            (hi, z_b) = (t, z);
        }
    }
    let (foot, top) = (z_a.min(z_b), z_a.max(z_b));
    if top - foot <= cliff {
        return; // a steep slope, not a step
    }
    let t = 0.5 * (lo + hi);
    let (x, y) = (lerp(a.x, b.x, t), lerp(a.y, b.y, t));
    let len = (b.x - a.x).hypot(b.y - a.y).max(1e-12);
    let normal = [(b.x - a.x) / len, (b.y - a.y) / len];
    sample_column([x, y], normal, foot, top, spacing, noise, rng, out);
}

/// Points on the vertical segment `foot..top` at `xy`, thinning out with
/// height by [`FACE_BANDS`]; noise along the horizontal `normal`.
#[allow(clippy::too_many_arguments)]
fn sample_column(
    xy: [f64; 2],
    normal: [f64; 2],
    foot: f64,
    top: f64,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let height = top - foot;
    let mut band_lo = 0.0;
    for (band_top, factor) in FACE_BANDS {
        let band_hi = band_top.min(height);
        if band_hi <= band_lo {
            break;
        }
        // a factor f thins both ways: every f-th column, f x spacing apart
        if factor == 1.0 || rng.chance(1.0 / factor) {
            let step = factor * spacing;
            let count = ((band_hi - band_lo) / step).ceil() as usize;
            for k in 0..count {
                let dz = band_lo + (k as f64 + rng.uniform()) * step;
                if dz < band_hi {
                    let e = noise * rng.normal();
                    out.push([
                        (xy[0] + e * normal[0]) as f32,
                        (xy[1] + e * normal[1]) as f32,
                        (foot + dz) as f32,
                    ]);
                }
            }
        }
        band_lo = band_hi;
    }
}

/// A tube (cable, pipe) along a polyline centreline.
#[derive(Debug, Clone)]
pub(super) struct Tube {
    pub(super) path: Vec<[f64; 3]>,
    pub(super) radius: f64,
    /// Sampled all round (overhead pipes, rails); otherwise the bottom,
    /// where it rests on the floor, is left out.
    pub(super) full: bool,
    /// Spacing multiplier along and around it (1 for what lies on the
    /// floor; by [`band_factor`] for what hangs higher).
    pub(super) coarseness: f64,
}

/// Spacing multiplier of a surface `h` m above its floor, by the bands of
/// the vertical faces ([`FACE_BANDS`]).
pub(super) fn band_factor(h: f64) -> f64 {
    FACE_BANDS
        .iter()
        .find(|(top, _)| h < *top)
        .map_or(COARSE_SPACING_FACTOR, |&(_, f)| f)
}

/// A flat parallelogram `origin + s e1 + t e2`, `s, t` in [0, 1], sampled at
/// `coarseness` x spacing.
#[derive(Debug, Clone, Copy)]
pub(super) struct Panel {
    pub(super) origin: [f64; 3],
    pub(super) e1: [f64; 3],
    pub(super) e2: [f64; 3],
    pub(super) coarseness: f64,
}

/// Samples a panel on a jittered lattice; noise along its normal.
pub(super) fn sample_panel(
    p: &Panel,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let step = spacing * p.coarseness;
    let n1 = (norm3(p.e1) / step).ceil().max(1.0) as usize;
    let n2 = (norm3(p.e2) / step).ceil().max(1.0) as usize;
    let c = cross3(p.e1, p.e2);
    let normal = [c[0] / norm3(c), c[1] / norm3(c), c[2] / norm3(c)];
    for a in 0..n1 {
        for b in 0..n2 {
            let s = (a as f64 + 0.5 + JITTER * (2.0 * rng.uniform() - 1.0)) / n1 as f64;
            let t = (b as f64 + 0.5 + JITTER * (2.0 * rng.uniform() - 1.0)) / n2 as f64;
            let q = axpy3(axpy3(p.origin, s, p.e1), t, p.e2);
            let q = axpy3(q, noise * rng.normal(), normal);
            out.push([q[0] as f32, q[1] as f32, q[2] as f32]);
        }
    }
}

/// Samples a tube: rings `spacing` apart along the centreline, points about
/// `spacing` apart (at least 8) around each ring, leaving out the bottom
/// where it rests on the floor unless [`Tube::full`]; noise along the radius.
pub(super) fn sample_tube(
    tube: &Tube,
    spacing: f64,
    noise: f64,
    rng: &mut Rng,
    out: &mut Vec<[f32; 3]>,
) {
    let spacing = spacing * tube.coarseness;
    let r = tube.radius;
    let around = ((TAU * r / spacing).ceil() as usize).max(8);
    let mut s = spacing * rng.uniform(); // arc length of the next ring along the segment
    for seg in tube.path.windows(2) {
        let d = sub3(seg[1], seg[0]);
        let len = norm3(d);
        if len < 1e-9 {
            continue;
        }
        let t = [d[0] / len, d[1] / len, d[2] / len];
        let (side, up) = if t[0].hypot(t[1]) >= 1e-6 {
            let h = t[0].hypot(t[1]).max(1e-9);
            let side = [-t[1] / h, t[0] / h, 0.0];
            (side, cross3(t, side))
        } else {
            // a vertical segment: any horizontal frame
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        };
        while s < len {
            let c = axpy3(seg[0], s, t);
            let phase = rng.uniform();
            for k in 0..around {
                let (sn, cs) = ((k as f64 + phase) / around as f64 * TAU).sin_cos();
                if sn < -0.6 && !tube.full {
                    continue;
                }
                let radial = [
                    side[0] * cs + up[0] * sn,
                    side[1] * cs + up[1] * sn,
                    up[2] * sn,
                ];
                let q = axpy3(c, r + noise * rng.normal(), radial);
                out.push([q[0] as f32, q[1] as f32, q[2] as f32]);
            }
            s += spacing;
        }
        s -= len;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::MIN_SIZE_M;
    use crate::env::layout::Layout;
    use crate::env::sites::split_level;

    #[test]
    fn height_field_does_not_depend_on_the_thread_count() {
        let mut layout = Layout::new(MIN_SIZE_M, Rng::new(5));
        split_level(&mut layout);
        let field = Field {
            ground: &layout.ground,
            shapes: &layout.shapes,
        };
        let lattice = Lattice {
            n: 200,
            step: MIN_SIZE_M / 200.0,
        };
        let rng = Rng::new(9);
        let one = sample_height_field(&field, lattice, 0.002, &rng, 1);
        let three = sample_height_field(&field, lattice, 0.002, &rng, 3);
        assert!(one.len() > 40_000);
        assert_eq!(one, three);
    }
}

//! The PointNet's affine map written as a part that varies within a cell
//! and a part per cell, for the pooled pillarisation
//! ([`crate::pillar::PillarSpec::pillarize_pooled_on`]).
//!
//! Of a point's eight inputs ([`crate::pillar`]'s table) only five vary
//! within its cell, and those are affine in the point's offsets from its
//! cell: with `(xc, yc)` the cell's centre, `zf` the z of the cell's first
//! point (input order), `m` and `l` the cell's mean and lowest z and `n` its
//! points, and `u = x - xc`, `v = y - yc`, `t = z - zf`:
//!
//! ```text
//! y = (x / s) @ W + b = u A + v B + t C + K(cell)
//! A = W0 + W3,  B = W1 + W4,  C = W2 + W5 + W6            (W_k = weight_k / s_k)
//! K = b + xc W0 + yc W1 + zf W2 + (zf - m) W5 + (zf - l) W6 + ln(1 + n) W7
//! ```
//!
//! Every point of a cell shares `K`, and rounding is monotonic, so the
//! cell's max over its points of `fl(K + L(p))` is `fl(K + max L(p))`: the
//! pool needs, per point, only `L = u A + v B + t C` (twelve vector
//! multiply-adds where the whole map takes 32 and a division) maxed into
//! the cell, and per cell one `K`. `u`, `v` and `t` are centimetres, so `L`
//! has no large terms that cancel; the grid differs from the per-point map
//! by rounding only (a test bounds it at 2e-6 of the channel's scale on the
//! real frames).

use super::{POINTNET_CHANNELS, PointNet};
use crate::pillar::PILLAR_FEATURES;

/// One row of 32 channel weights.
pub(crate) type Row = [f32; POINTNET_CHANNELS];

/// [`PointNet`]'s map as the module's `A`, `B`, `C` and the rows of `K`.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct CellSplit {
    /// `A`, `B`, `C`: the weights of `u`, `v`, `t`.
    pub point: [Row; 3],
    /// `W0`, `W1`, `W2`, `W5`, `W6`, `W7`: the weights of `xc`, `yc`, `zf`,
    /// `zf - m`, `zf - l`, `ln(1 + n)` in `K`.
    pub cell: [Row; 6],
    /// `b`.
    pub bias: Row,
}

impl CellSplit {
    /// The split of `net` (sums of the scaled weights taken in f64 and
    /// rounded once).
    pub fn of(net: &PointNet) -> Self {
        let scaled =
            |k: usize, c: usize| f64::from(net.weight[k][c]) / f64::from(net.input_scale[k]);
        let row = |ks: &[usize]| -> Row {
            std::array::from_fn(|c| ks.iter().map(|&k| scaled(k, c)).sum::<f64>() as f32)
        };
        const _: () = assert!(PILLAR_FEATURES == 8);
        CellSplit {
            point: [row(&[0, 3]), row(&[1, 4]), row(&[2, 5, 6])],
            cell: [
                row(&[0]),
                row(&[1]),
                row(&[2]),
                row(&[5]),
                row(&[6]),
                row(&[7]),
            ],
            bias: net.bias,
        }
    }

    /// `K` of a cell from its six values (the order of [`CellSplit::cell`]).
    #[inline(always)]
    pub fn cell_term<const FUSED: bool>(&self, values: [f32; 6]) -> Row {
        let mut k = self.bias;
        for (&v, w) in values.iter().zip(&self.cell) {
            for (a, &wc) in k.iter_mut().zip(w) {
                *a = madd::<FUSED>(v, wc, *a);
            }
        }
        k
    }

    /// `L = u A + v B + t C` of a point.
    #[inline(always)]
    pub fn point_term<const FUSED: bool>(&self, u: f32, v: f32, t: f32) -> Row {
        let [a, b, c] = &self.point;
        let mut l = [0.0f32; POINTNET_CHANNELS];
        for ch in 0..POINTNET_CHANNELS {
            l[ch] = madd::<FUSED>(t, c[ch], madd::<FUSED>(v, b[ch], u * a[ch]));
        }
        l
    }
}

/// `acc + x * w`, one rounding with `FUSED` (a function, not a closure: a
/// closure would not be compiled with the kernel's target features, see
/// [`crate::simd`]).
#[inline(always)]
fn madd<const FUSED: bool>(x: f32, w: f32, acc: f32) -> f32 {
    if FUSED {
        x.mul_add(w, acc)
    } else {
        acc + x * w
    }
}

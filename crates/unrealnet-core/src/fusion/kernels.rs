//! The fusion's inner loops, each a [`crate::simd::Kernel`] compiled for
//! the CPU's vector unit: where each return's ray ends ([`RayEnds`]), the
//! polar lookup of the visibility clearing ([`Lookup`]), the per-layer
//! Kalman update with its gate, hold and floor ([`update_layer`]).

/// Where each return's ray ends in the map window (the visibility
/// clearing's first pass, as a [`crate::simd::Kernel`] so that it is
/// compiled for the CPU's vector unit): the return itself, or where its ray
/// leaves the window, at the ray's height there; `out[i]` is the storage
/// index of that cell (`u32::MAX`: none, e.g. a non-finite return) and the
/// height, m. Branch-free: returns inside and outside the window are mixed
/// at random in a scan.
pub(super) struct RayEnds<'a> {
    /// Returns, sensor frame, m.
    pub(super) points: &'a [[f32; 3]],
    /// Sensor frame -> fractional map row, fractional map column, world z
    /// (affine rows).
    pub(super) to_cell: [[f32; 4]; 3],
    /// The sensor: fractional row, column, world z.
    pub(super) sensor: [f32; 3],
    /// A hair inside the window's near and far edges, cells.
    pub(super) edges: [f32; 2],
    /// Cells per side.
    pub(super) n: u32,
    /// The ring buffer's storage origin (row, column).
    pub(super) origin: [u32; 2],
    pub(super) out: &'a mut [(u32, f32)],
}

impl crate::simd::Kernel for RayEnds<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        let RayEnds {
            points,
            to_cell: [ar, ac, az],
            sensor: [fr0, fc0, oz],
            edges: [lo, hi],
            n,
            origin: [o_r, o_c],
            out,
        } = self;
        let nf = n as f32;
        let dot = |a: &[f32; 4], p: &[f32; 3]| a[0] * p[0] + a[1] * p[1] + a[2] * p[2] + a[3];
        // t along the ray where it crosses the window's edge on one axis
        // (+inf when it runs parallel to it); selects, no branch
        let bound = |d: f32, start: f32| {
            let to_edge = if d > 0.0 { hi - start } else { start - lo };
            let t = to_edge / d.abs();
            if d == 0.0 { f32::INFINITY } else { t }
        };
        let fmin = |a: f32, b: f32| if a < b { a } else { b };
        let wrap = |i: u32| if i >= n { i - n } else { i };
        for (p, o) in points.iter().zip(out.iter_mut()) {
            let (fr, fc, z) = (dot(&ar, p), dot(&ac, p), dot(&az, p));
            let (dr, dc) = (fr - fr0, fc - fc0);
            let t = fmin(fmin(bound(dr, fr0), bound(dc, fc0)), 1.0);
            let t = if t > 0.0 { t } else { 0.0 };
            let (fr, fc, z) = (fr0 + t * dr, fc0 + t * dc, oz + t * (z - oz));
            // NaN fails every comparison: a non-finite return is dropped
            let ok = (fr >= 0.0) & (fc >= 0.0) & (fr < nf) & (fc < nf) & (z.abs() < f32::MAX);
            let (r, c) = (fr as u32, fc as u32);
            let j = wrap(r.min(n - 1) + o_r) * n + wrap(c.min(n - 1) + o_c);
            *o = (if ok { j } else { u32::MAX }, z);
        }
    }
}

/// Where each map cell finds its prediction cell.
pub(super) struct Lookup {
    /// Map cells per side.
    pub(super) n: usize,
    /// Centre of map cell (0, 0) relative to the pose's position (world axes).
    pub(super) map_top_left: [f64; 2],
    /// Map cell edge (m).
    pub(super) map_cell_m: f64,
    /// Cosine and sine of the pose's yaw.
    pub(super) cos_sin: [f64; 2],
    /// Front-left corner of the prediction grid (grid frame).
    pub(super) pred_top_left: [f64; 2],
    /// Prediction cell edge (m) and cells per side.
    pub(super) pred_cell_m: f64,
    pub(super) pred_n: usize,
    /// `t_z, r20, r21` of the pose, for the world height of a grid point.
    pub(super) height: [f64; 3],
}

/// [`Lookup::fill_portable`] as a [`crate::simd::Kernel`].
pub(super) struct Fill<'a>(
    &'a Lookup,
    &'a mut [u32],
    &'a mut [(usize, usize)],
    &'a mut [f32],
);

impl crate::simd::Kernel for Fill<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        Lookup::fill_portable(self.0, self.1, self.2, self.3);
    }
}

impl Lookup {
    /// Fills `spans` and, inside them, `source` and `z_offset` (see
    /// [`Scratch`]).
    pub(super) fn fill(
        &self,
        source: &mut [u32],
        spans: &mut [(usize, usize)],
        z_offset: &mut [f32],
    ) {
        crate::simd::with_avx512f(Fill(self, source, spans, z_offset));
    }

    #[inline(always)]
    pub(super) fn fill_portable(
        this: &Self,
        source: &mut [u32],
        spans: &mut [(usize, usize)],
        z_offset: &mut [f32],
    ) {
        let n = this.n;
        let [cos, sin] = this.cos_sin;
        let inv = 1.0 / this.pred_cell_m;
        let pn = this.pred_n as f64;
        let off = (this.pred_n * this.pred_n) as f64;
        let [tz, r20, r21] = this.height;
        let [tl_x, tl_y] = this.map_top_left;
        // one map cell along a row, in prediction cells
        let step = this.map_cell_m * inv;
        for (r, span) in spans.iter_mut().enumerate() {
            let dx = tl_x - r as f64 * this.map_cell_m;
            // Along the row, the prediction row and column coordinates are
            // affine in c: keep only the columns where both may be in range.
            let fr0 = (this.pred_top_left[0] - (cos * dx + sin * tl_y)) * inv;
            let fc0 = (this.pred_top_left[1] - (-sin * dx + cos * tl_y)) * inv;
            let (a0, a1) = columns_where(fr0, sin * step, pn, n);
            let (b0, b1) = columns_where(fc0, cos * step, pn, n);
            let (c0, c1) = (a0.max(b0), a1.min(b1));
            *span = if c0 < c1 { (c0, c1) } else { (0, 0) };
            let cells = r * n + span.0..r * n + span.1;
            let zo = &mut z_offset[cells.clone()];
            for (i, s) in source[cells].iter_mut().enumerate() {
                let dy = tl_y - (span.0 + i) as f64 * this.map_cell_m;
                let (xg, yg) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                let fr = (this.pred_top_left[0] - xg) * inv;
                let fc = (this.pred_top_left[1] - yg) * inv;
                let ok = fr >= 0.0 && fc >= 0.0 && fr < pn && fc < pn;
                let (pr, pc) = (fr.floor(), fc.floor());
                let j = if ok { pr * pn + pc } else { off };
                *s = whole_to_u32(j);
                let xc = this.pred_top_left[0] - (pr + 0.5) * this.pred_cell_m;
                let yc = this.pred_top_left[1] - (pc + 0.5) * this.pred_cell_m;
                zo[i] = (tz + r20 * xc + r21 * yc) as f32;
            }
        }
    }
}

/// `j` as a `u32`, for a whole number `j` in `[0, 2^32)` (here the cell
/// count or `pr * pn + pc` with `0 <= pr, pc < pn`, at most 8192²). Adding
/// 2^52 puts `j`'s bits at the bottom of the mantissa, exactly; unlike the
/// saturating `as` conversion this vectorises, and unlike
/// `to_int_unchecked` it needs no `unsafe`.
#[inline(always)]
pub(super) fn whole_to_u32(j: f64) -> u32 {
    (j + 4_503_599_627_370_496.0).to_bits() as u32
}

/// The columns `c` of `[0, n)` where `0 <= v0 + dv * c < hi` may hold, as
/// `(start, end)`: a superset, widened well beyond floating-point rounding
/// (the exact test is made per cell).
pub(super) fn columns_where(v0: f64, dv: f64, hi: f64, n: usize) -> (usize, usize) {
    // in units of prediction cells; rounding in the per-cell test is ~1e-12
    const MARGIN: f64 = 1e-6;
    if dv.abs() < 1e-12 {
        // at most 8192 * 1e-12 cells of change along the row
        let all = v0 >= -MARGIN && v0 < hi + MARGIN;
        return if all { (0, n) } else { (0, 0) };
    }
    let (a, b) = ((-MARGIN - v0) / dv, (hi + MARGIN - v0) / dv);
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    let nf = n as f64;
    let start = lo.floor().clamp(0.0, nf) as usize;
    let end = (hi.ceil() + 1.0).clamp(0.0, nf) as usize;
    (start, end)
}

/// One prediction layer.
pub(super) struct Layer<'a> {
    /// Prediction means of the layer (prediction grid order).
    pub(super) mean: &'a [f32],
    /// Prediction stddevs of the layer.
    pub(super) stddev: &'a [f32],
    /// For heights: the pose's r22, so that `z_world = z_offset + r22 * h`.
    pub(super) height: Option<f32>,
}

/// The update rule of one layer (module doc).
#[derive(Debug, Clone, Copy)]
pub(super) struct Rule {
    /// The variance floor's error correlation.
    pub(super) rho: f32,
    /// Process noise, unit²/s.
    pub(super) q: f32,
    /// Innovation gate², in variances of the map's estimate.
    pub(super) gate2: f32,
}

/// One layer of the map's state.
pub(super) struct State<'a> {
    /// Map cells per side.
    pub(super) n: usize,
    /// How this layer fuses.
    pub(super) rule: Rule,
    /// The ring buffers' origin (see [`FusedMap`]).
    pub(super) origin: [usize; 2],
    pub(super) mean: &'a mut [f32],
    pub(super) var: &'a mut [f32],
    /// Per cell (storage order): seconds since its last update.
    pub(super) grow_s: &'a [f32],
    /// Per cell (storage order): held by a recent measurement.
    pub(super) held: &'a [u8],
    /// Per map cell: did any feature fuse (shared by the layers).
    pub(super) updated: &'a mut [bool],
    /// Buffer for one map row's gathered `(mean, stddev)` pairs.
    pub(super) row: &'a mut [[f32; 2]],
}

/// Where the map's cells find the prediction (pass 1 of an update, see
/// [`Scratch`]).
pub(super) struct Placement<'a> {
    pub(super) source: &'a [u32],
    pub(super) spans: &'a [(usize, usize)],
    pub(super) z_offset: &'a [f32],
    pub(super) measured: &'a [u8],
    pub(super) height_var: &'a [f32],
}

/// Per map row: gathers `layer` under the cells of the row's span and runs
/// the update there. Returns the cells re-initialised.
pub(super) fn update_layer(state: State, layer: &Layer, placement: &Placement) -> usize {
    crate::simd::with_avx512f(UpdateLayer(state, layer, placement))
}

/// [`update_layer_portable`] as a [`crate::simd::Kernel`].
pub(super) struct UpdateLayer<'a, 's>(State<'s>, &'a Layer<'a>, &'a Placement<'a>);

impl crate::simd::Kernel for UpdateLayer<'_, '_> {
    type Output = usize;
    #[inline(always)]
    fn run(self) -> usize {
        update_layer_portable(self.0, self.1, self.2)
    }
}

#[inline(always)]
pub(super) fn update_layer_portable(state: State, layer: &Layer, placement: &Placement) -> usize {
    let State {
        n,
        rule,
        origin: [o_r, o_c],
        mean,
        var,
        grow_s,
        held,
        updated,
        row,
    } = state;
    let Placement {
        source,
        spans,
        z_offset,
        measured,
        height_var,
    } = *placement;
    let mut reinitialised = 0;
    for (r, &(c0, c1)) in spans.iter().enumerate() {
        if c0 >= c1 {
            continue;
        }
        if let Some(&(p0, p1)) = spans.get(r + PREFETCH_ROWS) {
            let ahead = (r + PREFETCH_ROWS) * n;
            prefetch(layer.mean, layer.stddev, &source[ahead + p0..ahead + p1]);
        }
        let zv = &mut row[..c1 - c0];
        let cells = r * n + c0..r * n + c1;
        let height = layer.height.map(|r22| (&z_offset[cells.clone()], r22));
        gather_row(layer.mean, layer.stddev, &source[cells], height, zv);
        // map columns [c0, c1) lie at storage columns c + o_c, which wrap to
        // 0 at c = n - o_c: at most two contiguous pieces
        let start = (r + o_r) % n * n;
        let wrap = n - o_c;
        for (lo, hi) in [(c0, c1.min(wrap)), (c0.max(wrap), c1)] {
            if lo >= hi {
                continue;
            }
            let cells = start + (lo + o_c) % n..start + (lo + o_c) % n + (hi - lo);
            let in_map = r * n + lo..r * n + hi;
            reinitialised += kalman_row(
                Row {
                    mean: &mut mean[cells.clone()],
                    var: &mut var[cells.clone()],
                    grow_s: &grow_s[cells.clone()],
                    held: &held[cells.clone()],
                    updated: &mut updated[cells],
                },
                &zv[lo - c0..hi - c0],
                &measured[in_map.clone()],
                layer.height.map(|_| &height_var[in_map]),
                rule,
            );
        }
    }
    reinitialised
}

/// `i mod n` for `i < 2 n` (a map index plus the ring's origin), without a
/// division.
#[inline(always)]
pub(super) fn wrap_index(i: usize, n: usize) -> usize {
    if i >= n { i - n } else { i }
}

/// How many map rows ahead [`prefetch`] asks for the prediction cells.
pub(super) const PREFETCH_ROWS: usize = 3;

/// Asks the CPU to fetch the cache lines of `mean` and `stddev` that a
/// later [`gather_row`] over `idx` reads: the gathers walk the prediction
/// along rotated lines, which the hardware prefetchers do not follow.
/// Every 4th index is enough (a line holds 16 cells).
#[inline(always)]
pub(super) fn prefetch(mean: &[f32], stddev: &[f32], idx: &[u32]) {
    for &j in idx.iter().step_by(4) {
        crate::simd::prefetch(mean, j as usize);
        crate::simd::prefetch(stddev, j as usize);
    }
}

/// `zv[i] = (mean[idx[i]], stddev[idx[i]])`, NaN where `idx[i]` is out of
/// range (off the prediction), heights moved into the world as
/// `z_offset[i] + r22 * h`. Scalar loads, kept outside the AVX-512 function
/// so that no vector gathers are emitted: those are several times slower on
/// CPUs with the Gather Data Sampling (Downfall) microcode fix. (The row
/// spans skip most off-prediction cells; the branch here is rarely taken.)
#[inline(never)]
pub(super) fn gather_row(
    mean: &[f32],
    stddev: &[f32],
    idx: &[u32],
    height: Option<(&[f32], f32)>,
    zv: &mut [[f32; 2]],
) {
    let len = mean.len().min(stddev.len());
    let (mean, stddev) = (&mean[..len], &stddev[..len]);
    let at = |j: u32| {
        let j = j as usize;
        if j < len {
            [mean[j], stddev[j]]
        } else {
            [f32::NAN; 2]
        }
    };
    match height {
        None => {
            for (zv, &j) in zv.iter_mut().zip(idx) {
                *zv = at(j);
            }
        }
        Some((z_offset, r22)) => {
            for ((zv, &j), &zo) in zv.iter_mut().zip(idx).zip(z_offset) {
                let [h, s] = at(j);
                *zv = [zo + r22 * h, s];
            }
        }
    }
}

/// One row segment of a layer's state (storage order).
pub(super) struct Row<'a> {
    pub(super) mean: &'a mut [f32],
    pub(super) var: &'a mut [f32],
    pub(super) grow_s: &'a [f32],
    pub(super) held: &'a [u8],
    pub(super) updated: &'a mut [bool],
}

/// The update of one row segment (module doc), branch-free so that it
/// vectorises: cells with a finite prediction `(z, σ)` are fused, the
/// others keep their state. `measured[i]`: points in the cell this scan;
/// `height_var`: the pose's extra height variance (height layers only).
/// Returns the cells re-initialised.
#[inline(always)]
pub(super) fn kalman_row(
    row: Row,
    zv: &[[f32; 2]],
    measured: &[u8],
    height_var: Option<&[f32]>,
    rule: Rule,
) -> usize {
    let n = row.mean.len();
    // one loop per case, so that neither carries a branch or a bounds check
    // per cell (they vectorise)
    match height_var {
        Some(extra) if extra.len() >= n => {
            kalman_cells::<true>(row, zv, measured, &extra[..n], rule)
        }
        _ => kalman_cells::<false>(row, zv, measured, &[], rule),
    }
}

/// The loop of [`kalman_row`] over slices of one length; `EXTRA`: add
/// `extra[i]` (the pose's height variance) to each measurement variance.
#[inline(always)]
pub(super) fn kalman_cells<const EXTRA: bool>(
    row: Row,
    zv: &[[f32; 2]],
    measured: &[u8],
    extra: &[f32],
    rule: Rule,
) -> usize {
    let Row {
        mean,
        var,
        grow_s,
        held,
        updated,
    } = row;
    let n = mean.len();
    let (var, grow_s, held, updated) = (&mut var[..n], &grow_s[..n], &held[..n], &mut updated[..n]);
    let (zv, measured) = (&zv[..n], &measured[..n]);
    let extra = if EXTRA { &extra[..n] } else { extra };
    let Rule { rho, q, gate2 } = rule;
    let mut reinit = 0usize;
    for i in 0..n {
        let [z, s] = zv[i];
        let add = if EXTRA { extra[i] } else { 0.0 };
        let v = (s * s + add).max(1e-12);
        let (m_hat, v_old) = (mean[i], var[i]);
        // 1. prediction step (an unobserved +inf stays +inf)
        let v_hat = v_old + q * grow_s[i];
        let valid = z.is_finite() & v.is_finite() & s.is_finite();
        let seen = v_hat.is_finite();
        let obs = measured[i] != 0;
        // 3. a recent measurement is not overridden by an inferred value
        let skip = !obs & (held[i] != 0) & seen;
        let d = z - m_hat;
        let jump = seen & (d * d > gate2 * v_hat);
        let gain = v_hat / (v_hat + v);
        let floor = if obs { rho * v } else { v };
        let fused_var = (gain * v).max(floor).min(v).min(v_hat);
        let take = !seen | jump;
        let new_mean = if take { z } else { m_hat + gain * d };
        let new_var = if take { v } else { fused_var };
        let apply = valid & !skip;
        mean[i] = if apply { new_mean } else { m_hat };
        var[i] = if apply { new_var } else { v_hat };
        updated[i] |= apply;
        reinit += usize::from(apply & jump);
    }
    reinit
}

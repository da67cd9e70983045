//! The ground reshaped: raised and lowered levels, the ramps and stairs
//! onto them (one placement for every kind: [`Layout::way_to_edge`]),
//! pits and trenches (m, world frame, z up; headings in radians
//! counter-clockwise from +x).

use super::LandmarkKind;
use super::field::{Area, Form, Layer};
use super::geometry::{Aabb, Rect2, axis_dir};
use super::layout::Layout;
use crate::rng::Rng;
use std::f64::consts::FRAC_PI_2;

/// A ramp or a flight of stairs onto a raised or lowered floor, placed by
/// [`Layout::way_to_edge`].
#[derive(Debug, Clone, Copy)]
pub(super) enum Way {
    /// A plane ramp `len` long (m, horizontally) from `z_low` up to `z_high`
    /// (m).
    Ramp { len: f64, z_low: f64, z_high: f64 },
    /// A flight `(steps, riser, tread)` (m; see [`Layout::flight`]) rising
    /// from `z_low` (m).
    Stairs { z_low: f64, flight: (u32, f64, f64) },
}

impl Layout {
    /// A raised or lowered floor over `r` at height `z`. Its edges are to be
    /// kept clear with [`Layout::reserve_edges`] once its ramps and stairs
    /// are placed.
    pub(super) fn level(&mut self, r: Rect2, z: f64) {
        self.add_shape(Area::Rect(r), Form::Flat(z), Layer::Ground, true);
        self.mark(LandmarkKind::Level, &r, z, z);
    }

    /// A ramp over `r` rising along its u axis from `z_low` to `z_high`.
    pub(super) fn ramp(&mut self, r: Rect2, z_low: f64, z_high: f64) {
        self.add_shape(
            Area::Rect(r),
            Form::Ramp { z_low, z_high },
            Layer::Ground,
            true,
        );
        let angle_rad = ((z_high - z_low) / (2.0 * r.half[0])).atan();
        self.mark(LandmarkKind::Ramp { angle_rad }, &r, z_low, z_high);
        self.reserve(r.aabb().expand(0.2), true);
    }

    /// A flight of `steps` risers from `z_low`, rising along the u axis of a
    /// rectangle centred at `centre` (its length is `steps * tread`).
    pub(super) fn stairs(
        &mut self,
        centre: [f64; 2],
        heading: f64,
        width: f64,
        z_low: f64,
        (steps, riser, tread): (u32, f64, f64),
    ) {
        let r = Rect2::new(
            centre,
            [0.5 * f64::from(steps) * tread, 0.5 * width],
            heading,
        );
        self.add_shape(
            Area::Rect(r),
            Form::Stairs {
                z_low,
                riser,
                tread,
                steps,
            },
            Layer::Ground,
            true,
        );
        let kind = LandmarkKind::Stairs {
            riser_m: riser,
            tread_m: tread,
            steps,
        };
        self.mark(kind, &r, z_low, z_low + f64::from(steps) * riser);
        self.reserve(r.aabb().expand(0.2), true);
    }

    /// A flight `(steps, riser, tread)` for an exact `rise` (m): risers by
    /// [`steps_for`], a tread of 0.25-0.3 m.
    pub(super) fn flight(&mut self, rise: f64) -> (u32, f64, f64) {
        let (steps, riser) = steps_for(rise);
        let tread = self.rng.range(0.25, 0.3);
        (steps, riser, tread)
    }

    /// The ramp or stairs `way`, `width` wide, rising along `heading` (an
    /// axis direction: 0, ±π/2 or π) with its top end at `top_edge`, the
    /// foot of the upper floor's edge: a ramp by [`Layout::ramp`], stairs by
    /// [`Layout::stairs`]. The one placement of a way onto a level for every
    /// kind; it draws nothing from the layout's random stream.
    pub(super) fn way_to_edge(&mut self, top_edge: [f64; 2], heading: f64, width: f64, way: Way) {
        let len = match way {
            Way::Ramp { len, .. } => len,
            Way::Stairs {
                flight: (steps, _, tread),
                ..
            } => f64::from(steps) * tread,
        };
        let d = axis_dir(heading);
        let centre = [
            top_edge[0] - d[0] * len / 2.0,
            top_edge[1] - d[1] * len / 2.0,
        ];
        match way {
            Way::Ramp { len, z_low, z_high } => {
                let r = Rect2::new(centre, [len / 2.0, width / 2.0], heading);
                self.ramp(r, z_low, z_high);
            }
            Way::Stairs { z_low, flight } => self.stairs(centre, heading, width, z_low, flight),
        }
    }

    /// A pit with a flat bottom `depth` below the floor at its centre.
    pub(super) fn pit(&mut self, r: Rect2, depth: f64) {
        let rim = self.height_at(r.centre);
        self.add_shape(Area::Rect(r), Form::Flat(rim - depth), Layer::Ground, true);
        self.mark(LandmarkKind::Hole, &r, rim - depth, rim);
        self.reserve(r.aabb().expand(0.1), true);
    }

    /// A pit of random size (`a` by `b`, m, each drawn from its range) and
    /// depth somewhere in `region`.
    pub(super) fn random_pit(
        &mut self,
        region: Aabb,
        a: (f64, f64),
        b: (f64, f64),
        depth: (f64, f64),
    ) {
        let half = [
            0.5 * self.rng.range(a.0, a.1),
            0.5 * self.rng.range(b.0, b.1),
        ];
        let heading = if self.rng.chance(0.5) { 0.0 } else { FRAC_PI_2 };
        let depth = self.rng.range(depth.0, depth.1);
        if let Some((r, _)) = self.find_spot_shrinking(region, half, Some(heading), 0.3, 0.5) {
            self.pit(r, depth);
        }
    }

    /// A trench following the terrain, of random heading, in `region`.
    pub(super) fn trench(
        &mut self,
        region: Aabb,
        width: (f64, f64),
        length: (f64, f64),
        depth: (f64, f64),
    ) {
        let half = [
            0.5 * self.rng.range(length.0, length.1),
            0.5 * self.rng.range(width.0, width.1),
        ];
        let depth = self.rng.range(depth.0, depth.1);
        let Some(r) = self.find_spot(region, half, None, 0.3) else {
            return;
        };
        let rim = self.height_at(r.centre);
        self.add_shape(Area::Rect(r), Form::Lowered(depth), Layer::Ground, true);
        self.mark(LandmarkKind::Hole, &r, rim - depth, rim);
        self.reserve(r.aabb().expand(0.1), true);
    }
}

/// Risers for an exact `rise` (m): the fewest steps of at most 0.2 m; for a
/// rise of at least 0.3 m the riser is then 0.15-0.2 m (except 0.4-0.45 m).
pub(super) fn steps_for(rise: f64) -> (u32, f64) {
    let steps = (rise / 0.2).ceil().max(1.0);
    (steps as u32, rise / steps)
}

/// Length of a ramp climbing `rise` (m) at an angle drawn from
/// `angle_range_deg` (degrees), capped at `max_len` (m), which steepens it.
pub(super) fn ramp_length(
    rng: &mut Rng,
    rise: f64,
    angle_range_deg: (f64, f64),
    max_len: f64,
) -> f64 {
    let angle = rng.range(angle_range_deg.0, angle_range_deg.1).to_radians();
    (rise / angle.tan()).min(max_len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_for_gives_risers_of_15_to_20_cm() {
        for k in 0..100 {
            let rise = 0.45 + 0.03 * f64::from(k);
            let (n, r) = steps_for(rise);
            assert!((0.15..=0.2 + 1e-12).contains(&r), "rise {rise}: {n} x {r}");
            assert!((f64::from(n) * r - rise).abs() < 1e-9);
        }
    }
}

//! Where a lidar can see the floor: the *blind disc* under its lowest beam.
//!
//! A lidar's lowest beam leaves the sensor at `lowest_beam_deg` below its
//! own horizontal and meets a level floor `h / tan(-lowest_beam)` away, `h`
//! the sensor's height above the floor: for a sensor 1.5 m up, 3.6 m for an
//! OS1 (-22.5°), 5.6 m for a VLP-16 (-15°) and 12 m for a Mid-360 (-7°).
//! Inside that disc no return can come from the floor, nor from anything on
//! it lower than the beam there (a chair seat 0.5 m up is out of sight of a
//! VLP-16 1.9 m up until 5.2 m away), so what a prediction holds there is
//! the network's prior, not evidence. On the real room of docs/results.md
//! ("Cells below the sensor's field of view") the cells in view meet the
//! risk targets and those below the beam do not.
//!
//! [`floor_in_view`] marks, per cell of a grid, whether the floor under the
//! cell's centre lies in view of one scan: on that scan's grid (the
//! network's window) and at or above its lowest beam, the sensor's attitude
//! (roll and pitch) included. The floor is taken as the level plane
//! `height_above_ground_m` under the sensor. Pure: no I/O.

use crate::error::{Error, Result};
use crate::grid::GridSpec;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Highest accepted `height_above_ground_m`, m.
pub const MAX_SENSOR_HEIGHT_M: f64 = 10.0;

/// How a robot carries its lidar, for [`floor_in_view`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorView {
    /// Elevation of the lidar's lowest beam in its own frame, degrees
    /// (negative: below the sensor's horizontal; -22.5 for an Ouster OS1,
    /// -15 for a VLP-16, -7 for a Livox Mid-360), in (-90, 90).
    pub lowest_beam_deg: f64,
    /// The sensor's height above the ground the robot stands on, m, in
    /// (0, [`MAX_SENSOR_HEIGHT_M`]].
    pub height_above_ground_m: f64,
}

impl SensorView {
    /// Checks the view named `field` (e.g. `robots.spot-1.sensor_view`).
    pub fn validate(&self, field: &str) -> Result<()> {
        let b = self.lowest_beam_deg;
        if !(b.is_finite() && b > -90.0 && b < 90.0) {
            return Err(Error::invalid(
                format!("{field}.lowest_beam_deg"),
                format!("must be an elevation in degrees in (-90, 90), got {b}"),
            ));
        }
        let h = self.height_above_ground_m;
        if !(h.is_finite() && h > 0.0 && h <= MAX_SENSOR_HEIGHT_M) {
            return Err(Error::invalid(
                format!("{field}.height_above_ground_m"),
                format!("must be a height in m in (0, {MAX_SENSOR_HEIGHT_M}], got {h}"),
            ));
        }
        Ok(())
    }

    /// Radius of the blind disc of a level sensor, m (infinite when the
    /// lowest beam does not point down).
    pub fn blind_radius_m(&self) -> f64 {
        let down = (-self.lowest_beam_deg).to_radians();
        if down <= 0.0 {
            f64::INFINITY
        } else {
            self.height_above_ground_m / down.tan()
        }
    }
}

/// Per cell of `grid` (grid order; cell centres mapped into the map frame by
/// `map_from_grid`): whether the floor there lies in view of the scan taken
/// with the sensor at `map_from_sensor`, whose prediction covered
/// `scan_grid` at `map_from_scan_grid`. A cell is in view when its centre
/// lies on the scan's grid and the direction from the sensor to the floor
/// under it (the level plane `view.height_above_ground_m` under the
/// sensor), in the sensor's own frame, is at or above the lowest beam.
pub fn floor_in_view(
    grid: &GridSpec,
    map_from_grid: &Isometry3<f64>,
    map_from_sensor: &Isometry3<f64>,
    scan_grid: &GridSpec,
    map_from_scan_grid: &Isometry3<f64>,
    view: &SensorView,
) -> Vec<bool> {
    let n = grid.cells_per_side();
    let sensor = map_from_sensor.translation.vector;
    let floor_z = sensor.z - view.height_above_ground_m;
    let sensor_from_map = map_from_sensor.rotation.inverse();
    let scan_from_map = map_from_scan_grid.inverse();
    // elevation >= lowest <=> z >= tan(lowest) * horizontal distance
    // (lowest in (-90, 90) deg, so the tangent is finite), without an atan2
    let rise = view.lowest_beam_deg.to_radians().tan();
    // Both the point on the scan's grid and the direction to the floor are
    // affine in (row, col): their value at cell (0, 0) and their steps.
    let centre = |r: usize, c: usize| {
        let [x, y] = grid.cell_centre(r, c);
        map_from_grid * Point3::new(x, y, 0.0)
    };
    let p00 = centre(0, 0);
    let (step_r, step_c) = (centre(1, 0) - p00, centre(0, 1) - p00);
    let level = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
    let q00 = scan_from_map * p00;
    let (qr, qc) = (
        scan_from_map.rotation * step_r,
        scan_from_map.rotation * step_c,
    );
    let d00 = sensor_from_map * (Vector3::new(p00.x, p00.y, floor_z) - sensor);
    let (dr, dc) = (
        sensor_from_map * level(step_r),
        sensor_from_map * level(step_c),
    );
    let mut out = Vec::with_capacity(grid.cell_count());
    for r in 0..n {
        let (q_row, d_row) = (q00 + qr * r as f64, d00 + dr * r as f64);
        for c in 0..n {
            let q = q_row + qc * c as f64;
            let on_scan = scan_grid.cell_of(q.x, q.y).is_some();
            let d = d_row + dc * c as f64;
            out.push(on_scan && d.z >= rise * d.x.hypot(d.y));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn grid() -> GridSpec {
        GridSpec::new(7.0, 0.05).unwrap()
    }

    fn at(z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, z),
            UnitQuaternion::from_euler_angles(roll, pitch, yaw),
        )
    }

    /// The flag of the cell holding grid point (x, y).
    fn flag(g: &GridSpec, v: &[bool], x: f64, y: f64) -> bool {
        let (r, c) = g.cell_of(x, y).unwrap();
        v[g.index(r, c)]
    }

    #[test]
    fn a_level_sensor_sees_the_floor_from_its_blind_radius_out() {
        let g = grid();
        let view = SensorView {
            lowest_beam_deg: -45.0,
            height_above_ground_m: 1.0,
        };
        assert!((view.blind_radius_m() - 1.0).abs() < 1e-12);
        let id = Isometry3::identity();
        let v = floor_in_view(&g, &id, &at(1.0, 0.0, 0.0, 0.0), &g, &id, &view);
        for r in 0..g.cells_per_side() {
            for c in 0..g.cells_per_side() {
                let [x, y] = g.cell_centre(r, c);
                let d = x.hypot(y);
                if (d - 1.0).abs() > 1e-9 {
                    assert_eq!(v[g.index(r, c)], d > 1.0, "cell at {d} m");
                }
            }
        }
        // a Mid-360 2 m up sees no floor on a 7 m grid
        let mast = SensorView {
            lowest_beam_deg: -7.0,
            height_above_ground_m: 2.0,
        };
        assert!(mast.blind_radius_m() > 16.0);
        let v = floor_in_view(&g, &id, &at(2.0, 0.0, 0.0, 0.0), &g, &id, &mast);
        assert!(v.iter().all(|&s| !s));
    }

    #[test]
    fn pitch_moves_the_disc_and_yaw_turns_it_with_the_sensor() {
        let g = grid();
        let view = SensorView {
            lowest_beam_deg: -45.0,
            height_above_ground_m: 1.0,
        };
        let id = Isometry3::identity();
        // 10 deg nose down: ahead the beam meets the floor at 1 / tan 55 =
        // 0.70 m, behind at 1 / tan 35 = 1.43 m
        let down = at(1.0, 0.0, 10f64.to_radians(), 0.0);
        let v = floor_in_view(&g, &id, &down, &g, &id, &view);
        assert!(!flag(&g, &v, 0.65, 0.0) && flag(&g, &v, 0.75, 0.0));
        assert!(!flag(&g, &v, -1.4, 0.0) && flag(&g, &v, -1.47, 0.0));
        // the same sensor turned to face +y: its short side is now +y
        let turned = at(1.0, 0.0, 10f64.to_radians(), 90f64.to_radians());
        let v = floor_in_view(&g, &id, &turned, &g, &id, &view);
        assert!(flag(&g, &v, 0.0, 0.75) && !flag(&g, &v, 0.0, -1.4));
        assert!(!flag(&g, &v, 0.75, 0.0) && !flag(&g, &v, -0.75, 0.0));
    }

    #[test]
    fn only_cells_on_the_scans_grid_are_in_view() {
        // a 10 m map grid around a 3 m scan grid 2 m ahead of the map's centre
        let map_grid = GridSpec::new(10.0, 0.1).unwrap();
        let scan_grid = GridSpec::new(3.0, 0.1).unwrap();
        let sensor =
            Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), UnitQuaternion::identity());
        let map_from_scan = Isometry3::translation(2.0, 0.0, 0.0);
        let view = SensorView {
            lowest_beam_deg: -45.0,
            height_above_ground_m: 0.5,
        };
        let v = floor_in_view(
            &map_grid,
            &Isometry3::identity(),
            &sensor,
            &scan_grid,
            &map_from_scan,
            &view,
        );
        assert!(flag(&map_grid, &v, 3.2, 0.0)); // 1.2 m ahead of the sensor
        assert!(!flag(&map_grid, &v, 2.1, 0.0)); // in the blind disc
        assert!(!flag(&map_grid, &v, 3.6, 0.0)); // off the scan's grid
        assert!(!flag(&map_grid, &v, -2.0, 0.0));
        let on = v.iter().filter(|&&s| s).count();
        // the 3 m square less the disc of 0.5 m radius, in 0.1 m cells
        let want = (900.0 - std::f64::consts::PI * 25.0) as usize;
        assert!(
            on.abs_diff(want) < 12,
            "{on} cells in view, about {want} expected"
        );
    }

    #[test]
    fn the_stepped_cells_match_a_per_cell_reference_under_any_pose() {
        // a latest-scan grid in G (yaw only) seen on a fused grid with its own
        // centre; the sensor rolled, pitched and turned
        let fused = GridSpec::new(10.0, 0.05)
            .unwrap()
            .centred_at([1.25, -0.5])
            .unwrap();
        let scan = GridSpec::new(7.0, 0.05).unwrap();
        let view = SensorView {
            lowest_beam_deg: -22.5,
            height_above_ground_m: 0.7,
        };
        for (k, (roll, pitch, yaw)) in [(0.03, 0.08, 0.6), (-0.05, -0.1, 2.5), (0.0, 0.2, -1.2)]
            .into_iter()
            .enumerate()
        {
            let t = Translation3::new(1.0 + k as f64, -0.3, 0.7 + 0.1 * k as f64);
            let sensor =
                Isometry3::from_parts(t, UnitQuaternion::from_euler_angles(roll, pitch, yaw));
            let g = Isometry3::from_parts(t, UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
            let v = floor_in_view(&fused, &Isometry3::identity(), &sensor, &scan, &g, &view);
            let lowest = view.lowest_beam_deg.to_radians();
            let mut checked = 0;
            for r in 0..fused.cells_per_side() {
                for c in 0..fused.cells_per_side() {
                    let [x, y] = fused.cell_centre(r, c);
                    let q = g.inverse() * Point3::new(x, y, 0.0);
                    let floor = Point3::new(x, y, t.z - view.height_above_ground_m);
                    let d = sensor.inverse() * floor;
                    let elevation = d.z.atan2(d.x.hypot(d.y));
                    let half = 0.5 * scan.extent_m();
                    let margin = (half - q.x.abs()).min(half - q.y.abs());
                    if (elevation - lowest).abs() < 1e-9 || margin.abs() < 1e-9 {
                        continue;
                    }
                    let want = margin > 0.0 && elevation >= lowest;
                    assert_eq!(v[fused.index(r, c)], want, "pose {k}, cell ({r}, {c})");
                    checked += 1;
                }
            }
            assert!(checked > 39_000 && v.iter().any(|&s| s) && v.iter().any(|&s| !s));
        }
    }

    #[test]
    fn views_outside_their_ranges_are_refused_by_name() {
        let ok = SensorView {
            lowest_beam_deg: -15.0,
            height_above_ground_m: 0.6,
        };
        assert!(ok.validate("robots.r.sensor_view").is_ok());
        for (beam, h, field) in [
            (-90.0, 0.6, "lowest_beam_deg"),
            (f64::NAN, 0.6, "lowest_beam_deg"),
            (90.0, 0.6, "lowest_beam_deg"),
            (-15.0, 0.0, "height_above_ground_m"),
            (-15.0, 10.5, "height_above_ground_m"),
            (-15.0, f64::INFINITY, "height_above_ground_m"),
        ] {
            let e = SensorView {
                lowest_beam_deg: beam,
                height_above_ground_m: h,
            }
            .validate("robots.r.sensor_view")
            .unwrap_err()
            .to_string();
            assert!(e.contains(&format!("robots.r.sensor_view.{field}")), "{e}");
        }
    }
}

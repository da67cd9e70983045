//! Square metric grids and their cell conventions.
//!
//! # Conventions
//! A grid lies in the x-y plane of its frame (x forward, y left, z up, metres).
//! It is centred on `centre_xy_m` and axis-aligned with the frame. Cells are
//! stored row-major, `index = row * cells_per_side + col`, with the same layout
//! as ETH's `grid_map` and as a bird's-eye image seen from above with x pointing
//! up the page:
//!
//! * row 0 is the **forward-most** row (largest x); rows advance towards -x;
//! * col 0 is the **left-most** column (largest y); columns advance towards -y;
//! * cell (0, 0) is therefore the front-left corner cell.
//!
//! ROS `OccupancyGrid` and Nav2 costmaps store the same cells in another order
//! (origin at the minimum-x, minimum-y corner, x along a row):
//! [`GridSpec::to_ros_layout`] converts.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Default cell edge: the paper's 5 cm.
pub const DEFAULT_CELL_SIZE_M: f64 = 0.05;
/// Default grid edge: the paper's 7 m (140 cells of 5 cm).
pub const DEFAULT_EXTENT_M: f64 = 7.0;
/// Largest accepted number of cells per side (8192² cells ≈ 67 M).
pub const MAX_CELLS_PER_SIDE: usize = 8192;

/// A square grid of square cells. Valid by construction ([`GridSpec::new`],
/// [`GridSpec::from_parts`], deserialisation): a positive finite cell size,
/// 1 to [`MAX_CELLS_PER_SIDE`] cells per side, a finite centre; the fields
/// are read through their accessors outside the core.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GridSpecFields")]
pub struct GridSpec {
    /// Edge length of one cell, metres.
    pub(crate) cell_size_m: f64,
    /// Number of cells along each side (rows = cols).
    pub(crate) cells_per_side: usize,
    /// Centre of the grid in its frame, metres `[x, y]`.
    pub(crate) centre_xy_m: [f64; 2],
}

/// A [`GridSpec`] as it is written down, before its checks.
#[derive(Deserialize)]
struct GridSpecFields {
    cell_size_m: f64,
    cells_per_side: usize,
    centre_xy_m: [f64; 2],
}

impl TryFrom<GridSpecFields> for GridSpec {
    type Error = Error;
    fn try_from(f: GridSpecFields) -> Result<Self> {
        GridSpec::from_parts(f.cell_size_m, f.cells_per_side, f.centre_xy_m)
    }
}

impl Default for GridSpec {
    fn default() -> Self {
        // 7.0 / 0.05 is exactly 140: unwrap-free construction of the default.
        Self {
            cell_size_m: DEFAULT_CELL_SIZE_M,
            cells_per_side: 140,
            centre_xy_m: [0.0, 0.0],
        }
    }
}

impl GridSpec {
    /// A grid of `extent_m` x `extent_m` centred at the origin.
    ///
    /// The extent must be a whole number of cells (to 1e-6 relative), so that
    /// what the caller asked for is what they get.
    pub fn new(extent_m: f64, cell_size_m: f64) -> Result<Self> {
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(Error::invalid(
                "cell_size_m",
                format!("must be a positive number of metres, got {cell_size_m}"),
            ));
        }
        if !(extent_m.is_finite() && extent_m > 0.0) {
            return Err(Error::invalid(
                "extent_m",
                format!("must be a positive number of metres, got {extent_m}"),
            ));
        }
        let cells = extent_m / cell_size_m;
        let rounded = cells.round();
        if (cells - rounded).abs() > 1e-6 * cells.max(1.0) {
            return Err(Error::invalid(
                "extent_m",
                format!("{extent_m} m is not a whole number of {cell_size_m} m cells ({cells:.3})"),
            ));
        }
        let spec = Self {
            cell_size_m,
            cells_per_side: rounded as usize,
            centre_xy_m: [0.0, 0.0],
        };
        spec.validate()?;
        Ok(spec)
    }

    /// A grid of `cells_per_side` cells of `cell_size_m` centred at
    /// `centre_xy_m`, checked (errors name `grid.<field>`): the constructor
    /// of grids that arrive from outside (messages, files).
    pub fn from_parts(
        cell_size_m: f64,
        cells_per_side: usize,
        centre_xy_m: [f64; 2],
    ) -> Result<Self> {
        let spec = Self {
            cell_size_m,
            cells_per_side,
            centre_xy_m,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// The same grid moved to another centre; a non-finite centre is refused.
    pub fn centred_at(mut self, centre_xy_m: [f64; 2]) -> Result<Self> {
        self.centre_xy_m = centre_xy_m;
        self.validate()?;
        Ok(self)
    }

    /// Edge length of one cell, metres.
    #[inline]
    pub fn cell_size_m(&self) -> f64 {
        self.cell_size_m
    }

    /// Number of cells along each side (rows = cols).
    #[inline]
    pub fn cells_per_side(&self) -> usize {
        self.cells_per_side
    }

    /// Centre of the grid in its frame, metres `[x, y]`.
    #[inline]
    pub fn centre_xy_m(&self) -> [f64; 2] {
        self.centre_xy_m
    }

    /// The invariants every constructor checks.
    fn validate(&self) -> Result<()> {
        if !(self.cell_size_m.is_finite() && self.cell_size_m > 0.0) {
            return Err(Error::invalid(
                "grid.cell_size_m",
                format!("must be positive, got {}", self.cell_size_m),
            ));
        }
        if self.cells_per_side == 0 || self.cells_per_side > MAX_CELLS_PER_SIDE {
            return Err(Error::invalid(
                "grid.cells_per_side",
                format!(
                    "must be in 1..={MAX_CELLS_PER_SIDE}, got {}",
                    self.cells_per_side
                ),
            ));
        }
        if !(self.centre_xy_m[0].is_finite() && self.centre_xy_m[1].is_finite()) {
            return Err(Error::invalid("grid.centre_xy_m", "must be finite"));
        }
        Ok(())
    }

    /// Edge length of the whole grid, metres.
    pub fn extent_m(&self) -> f64 {
        self.cell_size_m * self.cells_per_side as f64
    }

    /// Total number of cells.
    pub fn cell_count(&self) -> usize {
        self.cells_per_side * self.cells_per_side
    }

    /// Row-major linear index of `(row, col)`.
    #[inline]
    pub fn index(&self, row: usize, col: usize) -> usize {
        row * self.cells_per_side + col
    }

    /// The cell holding point `(x, y)` (metres, grid frame), or `None` outside.
    /// A point on a boundary between cells belongs to the cell towards -x / -y.
    #[inline]
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let half = 0.5 * self.extent_m();
        let r = (self.centre_xy_m[0] + half - x_m) / self.cell_size_m;
        let c = (self.centre_xy_m[1] + half - y_m) / self.cell_size_m;
        let n = self.cells_per_side as f64;
        if r >= 0.0 && r < n && c >= 0.0 && c < n {
            // r, c lie in [0, n) with n <= MAX_CELLS_PER_SIDE < 2^32, so
            // through u32 the cell is the same; that conversion takes a
            // few instructions where a saturating one to usize takes a
            // dozen, and a dense cloud's pillarisation does it per point
            const _: () = assert!(MAX_CELLS_PER_SIDE <= u32::MAX as usize);
            Some((r as u32 as usize, c as u32 as usize))
        } else {
            None
        }
    }

    /// Centre of cell `(row, col)` in the grid frame, metres `[x, y]`.
    #[inline]
    pub fn cell_centre(&self, row: usize, col: usize) -> [f64; 2] {
        let half = 0.5 * self.extent_m();
        [
            self.centre_xy_m[0] + half - (row as f64 + 0.5) * self.cell_size_m,
            self.centre_xy_m[1] + half - (col as f64 + 0.5) * self.cell_size_m,
        ]
    }

    /// Reorders a layer from this crate's layout into ROS `OccupancyGrid` /
    /// Nav2 costmap layout: `data[iy * width + ix]` where `ix` counts cells
    /// along +x and `iy` along +y from the minimum corner (which is the
    /// message's `info.origin`).
    pub fn to_ros_layout<T: Copy>(&self, layer: &[T]) -> Vec<T> {
        let n = self.cells_per_side;
        assert_eq!(layer.len(), n * n, "layer size must match the grid");
        let mut out = Vec::with_capacity(n * n);
        for iy in 0..n {
            let col = n - 1 - iy;
            for ix in 0..n {
                let row = n - 1 - ix;
                out.push(layer[row * n + col]);
            }
        }
        out
    }

    /// Minimum corner `[x, y]` of the grid: the `info.origin` of a ROS
    /// `OccupancyGrid` holding [`GridSpec::to_ros_layout`] data.
    pub fn ros_origin_xy_m(&self) -> [f64; 2] {
        let half = 0.5 * self.extent_m();
        [self.centre_xy_m[0] - half, self.centre_xy_m[1] - half]
    }
}

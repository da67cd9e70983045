//! The seven traversability features and maps of them.

use crate::error::{Error, Result};
use crate::grid::GridSpec;
use serde::{Deserialize, Serialize};

/// Number of features the paper predicts per cell.
pub const FEATURE_COUNT: usize = 7;

/// One traversability feature (the paper's Experiments section).
///
/// Heights are metres along z of the map frame, slopes are radians from the
/// vertical, roughness is metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// 1st percentile of point heights in the cell (m): the lowest surface.
    Terrain,
    /// 99th percentile of point heights in the cell after dropping points far
    /// above the sensor (m): the top of whatever stands on the terrain.
    Elevation,
    /// `elevation - terrain` (m): how tall the thing in the cell is.
    Step,
    /// Slope of the plane fitted over a foothold-sized disc (rad).
    LocalSlope,
    /// Spread of elevations about that plane (m).
    LocalRough,
    /// Slope of the plane fitted over a robot-footprint-sized disc (rad).
    Slope,
    /// Spread of elevations about that plane (m).
    Rough,
}

impl Feature {
    /// All features, in the layer order used by maps, tensors and the network.
    pub const ALL: [Feature; FEATURE_COUNT] = [
        Feature::Terrain,
        Feature::Elevation,
        Feature::Step,
        Feature::LocalSlope,
        Feature::LocalRough,
        Feature::Slope,
        Feature::Rough,
    ];

    /// The layer index of this feature.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The snake_case name used in files, JSON and APIs.
    pub fn name(self) -> &'static str {
        match self {
            Feature::Terrain => "terrain",
            Feature::Elevation => "elevation",
            Feature::Step => "step",
            Feature::LocalSlope => "local_slope",
            Feature::LocalRough => "local_rough",
            Feature::Slope => "slope",
            Feature::Rough => "rough",
        }
    }

    /// Unit of the feature's values.
    pub fn unit(self) -> &'static str {
        match self {
            Feature::LocalSlope | Feature::Slope => "rad",
            _ => "m",
        }
    }

    /// True for the two absolute heights, whose value depends on the frame.
    pub fn is_height(self) -> bool {
        matches!(self, Feature::Terrain | Feature::Elevation)
    }

    /// Looks a feature up by its name.
    pub fn from_name(name: &str) -> Result<Feature> {
        Feature::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| {
                Error::invalid(
                    "feature",
                    format!(
                        "unknown feature `{name}`; known: {}",
                        Feature::ALL.map(Feature::name).join(", ")
                    ),
                )
            })
    }
}

/// Per-cell values of all seven features over one grid.
///
/// Layers are stored feature-major (`[feature][row][col]`, the network's
/// `C x H x W`), each layer in the grid's row-major order. A NaN mean means the
/// feature has no value in that cell, as in ETH's `grid_map`.
///
/// Valid by construction ([`FeatureMap::new`], [`FeatureMap::empty`]): the
/// layers' sizes agree with the grid; the fields are read through their
/// accessors outside the core, and the mutable ones hand out slices, which
/// cannot change a size.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureMap {
    /// The grid the layers are laid on.
    pub(crate) grid: GridSpec,
    /// Feature means, `FEATURE_COUNT * grid.cell_count()` values.
    pub(crate) mean: Vec<f32>,
    /// Feature standard deviations in the same layout, for probabilistic maps
    /// (network predictions, fused maps); `None` for deterministic maps such
    /// as the mapping baseline, whose values are taken as exact.
    pub(crate) stddev: Option<Vec<f32>>,
    /// Per cell: did the input hold at least one point in it.
    pub(crate) observed: Vec<bool>,
}

impl FeatureMap {
    /// A map of the given layers, refused (naming `mean`, `stddev` or
    /// `observed`) when their sizes disagree with `grid`.
    pub fn new(
        grid: GridSpec,
        mean: Vec<f32>,
        stddev: Option<Vec<f32>>,
        observed: Vec<bool>,
    ) -> Result<Self> {
        let map = Self {
            grid,
            mean,
            stddev,
            observed,
        };
        map.validate()?;
        Ok(map)
    }

    /// The grid the layers are laid on.
    pub fn grid(&self) -> GridSpec {
        self.grid
    }

    /// Feature means, feature-major, `FEATURE_COUNT * grid.cell_count()`.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Feature means, mutable (the size stays).
    pub fn mean_mut(&mut self) -> &mut [f32] {
        &mut self.mean
    }

    /// Feature stddevs in the means' layout, when the map is probabilistic.
    pub fn stddev(&self) -> Option<&[f32]> {
        self.stddev.as_deref()
    }

    /// Feature stddevs, mutable (the size stays).
    pub fn stddev_mut(&mut self) -> Option<&mut [f32]> {
        self.stddev.as_deref_mut()
    }

    /// Per cell: did the input hold a point in it.
    pub fn observed(&self) -> &[bool] {
        &self.observed
    }

    /// Per cell observed flags, mutable (the size stays).
    pub fn observed_mut(&mut self) -> &mut [bool] {
        &mut self.observed
    }

    /// Gives the map stddevs (or takes them away with `None`), refused when
    /// their size is not the means'.
    pub fn set_stddev(&mut self, stddev: Option<Vec<f32>>) -> Result<()> {
        if let Some(s) = &stddev
            && s.len() != self.mean.len()
        {
            return Err(Error::invalid(
                "stddev",
                format!("has {} values, expected {}", s.len(), self.mean.len()),
            ));
        }
        self.stddev = stddev;
        Ok(())
    }

    /// The grid, means, stddevs and observed flags.
    pub fn into_parts(self) -> (GridSpec, Vec<f32>, Option<Vec<f32>>, Vec<bool>) {
        (self.grid, self.mean, self.stddev, self.observed)
    }

    /// A map with every value missing.
    pub fn empty(grid: GridSpec) -> Self {
        let cells = grid.cell_count();
        Self {
            grid,
            mean: vec![f32::NAN; FEATURE_COUNT * cells],
            stddev: None,
            observed: vec![false; cells],
        }
    }

    /// The mean layer of one feature.
    pub fn layer(&self, f: Feature) -> &[f32] {
        let n = self.grid.cell_count();
        &self.mean[f.index() * n..(f.index() + 1) * n]
    }

    /// The mean layer of one feature, mutable.
    pub fn layer_mut(&mut self, f: Feature) -> &mut [f32] {
        let n = self.grid.cell_count();
        &mut self.mean[f.index() * n..(f.index() + 1) * n]
    }

    /// The stddev layer of one feature, when the map has one.
    pub fn stddev_layer(&self, f: Feature) -> Option<&[f32]> {
        let n = self.grid.cell_count();
        self.stddev
            .as_deref()
            .map(|s| &s[f.index() * n..(f.index() + 1) * n])
    }

    /// Number of observed cells.
    pub fn observed_cells(&self) -> usize {
        self.observed.iter().filter(|&&o| o).count()
    }

    /// The sizes' invariant every constructor checks (cheap: no pass over
    /// the values; see [`FeatureMap::validate_values`] for input from outside).
    pub(crate) fn validate(&self) -> Result<()> {
        let cells = self.grid.cell_count();
        if self.mean.len() != FEATURE_COUNT * cells {
            return Err(Error::invalid(
                "mean",
                format!(
                    "has {} values, expected {FEATURE_COUNT} x {cells}",
                    self.mean.len()
                ),
            ));
        }
        if let Some(s) = &self.stddev
            && s.len() != self.mean.len()
        {
            return Err(Error::invalid(
                "stddev",
                format!("has {} values, expected {}", s.len(), self.mean.len()),
            ));
        }
        if self.observed.len() != cells {
            return Err(Error::invalid(
                "observed",
                format!("has {} cells, expected {cells}", self.observed.len()),
            ));
        }
        Ok(())
    }

    /// The values: no infinite mean and no negative or infinite stddev. For
    /// maps that arrive from outside (files, requests); maps the core
    /// computes hold by construction.
    pub fn validate_values(&self) -> Result<()> {
        let cells = self.grid.cell_count();
        let place = |i: usize| format!("[{}][{}]", Feature::ALL[i / cells].name(), i % cells);
        if let Some(i) = self.mean.iter().position(|v| v.is_infinite()) {
            return Err(Error::invalid(
                format!("mean{}", place(i)),
                format!("must be finite or NaN (no value), got {}", self.mean[i]),
            ));
        }
        if let Some(s) = &self.stddev
            && let Some(i) = s.iter().position(|v| *v < 0.0 || v.is_infinite())
        {
            return Err(Error::invalid(
                format!("stddev{}", place(i)),
                format!("must be >= 0 and finite, or NaN (no value), got {}", s[i]),
            ));
        }
        Ok(())
    }
}

/// Minimum, median and maximum of a layer over the cells where it has a value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LayerSummary {
    /// Smallest finite value.
    pub min: f64,
    /// Median of the finite values (lower median for an even count).
    pub median: f64,
    /// Largest finite value.
    pub max: f64,
    /// How many cells had a finite value.
    pub cells: usize,
}

impl LayerSummary {
    /// Summarises the finite values of `layer` where `mask` is true; `None`
    /// when there are none.
    pub fn of(layer: &[f32], mask: &[bool]) -> Option<LayerSummary> {
        let mut v: Vec<f32> = layer
            .iter()
            .zip(mask)
            .filter(|(x, m)| **m && x.is_finite())
            .map(|(x, _)| *x)
            .collect();
        if v.is_empty() {
            return None;
        }
        v.sort_unstable_by(f32::total_cmp);
        Some(LayerSummary {
            min: f64::from(v[0]),
            median: f64::from(v[(v.len() - 1) / 2]),
            max: f64::from(v[v.len() - 1]),
            cells: v.len(),
        })
    }
}

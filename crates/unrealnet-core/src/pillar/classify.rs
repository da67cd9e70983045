//! The first step of the pooled pillarisation (the second, which needs the
//! PointNet and the grid, is `crate::pointnet`'s `pooled.rs`): the points
//! kept, left in the work for the pool.

use super::passes::{Classified, classify_all};
use super::{PillarSpec, PillarWork};

/// Where a cloud's points went ([`PillarSpec::classify_on`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PointCounts {
    /// Input points kept (finite, on the grid, in the height range).
    pub kept: usize,
    /// Input points outside the grid.
    pub outside_grid: usize,
    /// Input points on the grid but outside `[z_min_m, z_max_m]`.
    pub outside_height_range: usize,
    /// Non-finite input points.
    pub non_finite: usize,
}

impl PillarSpec {
    /// The pooled pillarisation's first step, which needs no grid: keeps
    /// the points of `points_g` (in `G`) that are finite, on the grid and
    /// in the height range, in `work`, on up to `threads` threads from
    /// [`crate::parts::PARALLEL_MIN_POINTS`] points on (the step after
    /// splits over as many).
    pub fn classify_on(
        &self,
        points_g: &[[f32; 3]],
        work: &mut PillarWork,
        threads: usize,
    ) -> PointCounts {
        self.prepare(work);
        let threads = threads.clamp(1, self.grid.cells_per_side());
        let classified = classify_all(self, points_g, work, threads);
        work.classified = Some((classified, threads));
        PointCounts::of(work, &classified)
    }
}

impl PointCounts {
    /// The counts of what `classified` left in `work`.
    pub(crate) fn of(work: &PillarWork, classified: &Classified) -> Self {
        let c = classified.counts;
        PointCounts {
            kept: work.kept[..classified.parts].iter().map(Vec::len).sum(),
            outside_grid: c.outside_grid,
            outside_height_range: c.outside_height_range,
            non_finite: c.non_finite,
        }
    }
}

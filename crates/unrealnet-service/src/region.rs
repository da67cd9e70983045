//! Region queries: a world box of a robot's map, beyond its 10 m window,
//! from the window, the tiles it holds and the tiles it spilled to
//! `state.dir` (read for the query, not kept). The aggregation and its
//! rules are [`crate::core::fusion::region`]'s; the bounds are
//! `limits.max_region_cells` and `limits.max_region_world_cells`.

use crate::core::feature_map::FeatureMap;
use crate::core::fusion::region::{RegionBounds, RegionSpec};
use crate::core::fusion::tiles::{Tile, TileKey, tile_key_of};
use crate::error::Result;
use crate::service::Service;
use std::cell::RefCell;
use std::collections::HashMap;
use std::time::Instant;

/// Tiles read from `state.dir` for one query, held at once (about 81 KiB each).
const REGION_TILE_CACHE: usize = 256;

/// A region of a robot's map.
#[derive(Debug, Clone)]
pub struct Region {
    /// The robot.
    pub robot_id: String,
    /// The features over the box (world frame).
    pub map: FeatureMap,
    /// Stamp of the robot's latest fused scan, ns.
    pub stamp_ns: u64,
    /// Its map's update sequence.
    pub sequence: u64,
    /// Time spent, ms.
    pub region_ms: f64,
}

impl Service {
    /// The features of robot `id` over `spec` (blocking: runs the maths and
    /// reads spilled tiles).
    pub fn region(&self, id: &str, spec: &RegionSpec) -> Result<Region> {
        let t = Instant::now();
        let robot = self.robot(id)?;
        let limits = &self.config.limits;
        let bounds = RegionBounds {
            max_cells: limits.max_region_cells,
            max_world_cells: limits.max_region_world_cells,
        };
        let mut s = robot.lock()?;
        let dir = self
            .checkpointer
            .as_ref()
            .map(|cp| crate::tile_files::robot_dir(cp.dir(), id));
        let on_disk = match &dir {
            Some(d) => s
                .tiles_on_disk
                .get_or_insert_with(|| crate::tile_files::list(d))
                .clone(),
            None => Default::default(),
        };
        let cell = s.fused.grid().cell_size_m();
        let cache: RefCell<HashMap<TileKey, Option<Tile>>> = RefCell::new(HashMap::new());
        let more = |ix: i64, iy: i64| {
            let key = tile_key_of(ix, iy);
            if !on_disk.contains(&key) {
                return None;
            }
            let dir = dir.as_ref()?;
            let mut c = cache.borrow_mut();
            if !c.contains_key(&key) {
                if c.len() >= REGION_TILE_CACHE {
                    c.clear();
                }
                let tile = crate::tile_files::read(dir, key, cell)
                    .inspect_err(|e| {
                        self.metrics.tile_read_failures.inc();
                        tracing::warn!(robot = %id, "tile {key:?} not read: {e}");
                    })
                    .ok();
                c.insert(key, tile);
            }
            c.get(&key)?.as_ref()?.cell_state(ix, iy)
        };
        let map = s.fused.region(spec, &bounds, &more)?;
        let (stamp_ns, sequence) = (s.stamp_ns, s.sequence);
        drop(s);
        let region_ms = t.elapsed().as_secs_f64() * 1e3;
        self.metrics.observe_ms("region", region_ms);
        Ok(Region {
            robot_id: id.to_string(),
            map,
            stamp_ns,
            sequence,
            region_ms,
        })
    }
}

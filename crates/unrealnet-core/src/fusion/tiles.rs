//! World-frame tiles: what scrolls out of a [`FusedMap`]'s window is kept,
//! and comes back when the window returns.
//!
//! The world is cut into square tiles of [`TILE_CELLS`] x [`TILE_CELLS`]
//! cells of the map's cell size, keyed by `(tx, ty)`: world cell `(ix, iy)`
//! (the cell whose centre is at `((ix + 1/2) s, (iy + 1/2) s)` for an even
//! window, `(ix s, iy s)` for an odd one; the window's cells are always
//! whole world cells) lies in tile `(ix div T, iy div T)`. A cell lives in
//! exactly one place: in the window while the window covers it, else in its
//! tile. When the window scrolls, the cells that leave are moved into their
//! tiles (mean, variance as of its update, count, update stamp and the
//! evidence layers: everything the filter needs), and the cells that enter
//! are taken from their tiles; their variances then grow by the process
//! noise for the time away (the filter's own rule), so a returning robot
//! starts from what was mapped, trusting it less the older it is.
//!
//! At most `max_tiles` tiles are held; past it the least recently touched
//! tile is moved to [`TileStore::take_spilled`] for the caller (the service
//! writes it to `state.dir`, or drops and counts it) and given back with
//! [`FusedMap::insert_tile`] before the window needs it again
//! ([`FusedMap::tiles_for_window`]). Pure: no I/O here.
use super::FusedMap;
use crate::error::{Error, Result};
use crate::feature_map::FEATURE_COUNT;
use std::collections::HashMap;

/// Cells along a tile's side.
pub const TILE_CELLS: usize = 32;
/// Cells of a tile.
const TILE_AREA: usize = TILE_CELLS * TILE_CELLS;

/// A tile's key: its index along world x and y.
pub type TileKey = (i64, i64);

/// One tile's cells (row-major `[ix mod T][iy mod T]`), feature-major for
/// the means and variances.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// Means, `[7][T][T]`; NaN unobserved.
    pub mean: Vec<f32>,
    /// Variances as of `updated_ns`, same layout; +inf unobserved.
    pub var: Vec<f32>,
    /// Predictions fused per cell.
    pub count: Vec<u32>,
    /// Stamp of each cell's latest update, ns.
    pub updated_ns: Vec<u64>,
    /// Stamp of the latest scan with points in each cell, ns; 0 never.
    pub last_seen_ns: Vec<u64>,
    /// Scans with points in each cell.
    pub seen_count: Vec<u32>,
    /// Whether the cell holds anything (else it is in the window, or was
    /// never mapped).
    pub present: Vec<bool>,
}

impl Tile {
    fn empty() -> Self {
        Tile {
            mean: vec![f32::NAN; FEATURE_COUNT * TILE_AREA],
            var: vec![f32::INFINITY; FEATURE_COUNT * TILE_AREA],
            count: vec![0; TILE_AREA],
            updated_ns: vec![0; TILE_AREA],
            last_seen_ns: vec![0; TILE_AREA],
            seen_count: vec![0; TILE_AREA],
            present: vec![false; TILE_AREA],
        }
    }

    /// Checks the layer lengths and values (a tile read back from a file).
    pub fn validate(&self) -> Result<()> {
        let ok = self.mean.len() == FEATURE_COUNT * TILE_AREA
            && self.var.len() == FEATURE_COUNT * TILE_AREA
            && [
                self.count.len(),
                self.updated_ns.len(),
                self.last_seen_ns.len(),
                self.seen_count.len(),
                self.present.len(),
            ]
            .iter()
            .all(|&l| l == TILE_AREA);
        if !ok {
            return Err(Error::invalid(
                "tile",
                "layer lengths do not match the tile size",
            ));
        }
        for (i, (m, v)) in self.mean.iter().zip(&self.var).enumerate() {
            let finite = v.is_finite() && *v >= 0.0 && m.is_finite();
            let unobserved = *v == f32::INFINITY;
            if !(finite || unobserved) {
                return Err(Error::invalid(
                    "tile",
                    format!("cell {i}: variance {v} with mean {m}"),
                ));
            }
        }
        Ok(())
    }

    /// Cells holding something.
    pub fn live_cells(&self) -> usize {
        self.present.iter().filter(|p| **p).count()
    }

    /// Bytes a tile takes in memory.
    pub const BYTES: usize = TILE_AREA * (2 * FEATURE_COUNT * 4 + 4 + 8 + 8 + 4 + 1);
}

/// The tiles a map holds, at most `max_tiles`.
#[derive(Debug, Clone)]
pub struct TileStore {
    tiles: HashMap<TileKey, (Tile, u64)>,
    max_tiles: usize,
    clock: u64,
    spilled: Vec<(TileKey, Tile)>,
    /// Keys whose tile changed (written into, taken from, given back, or
    /// emptied and dropped) since [`TileStore::take_changed`].
    changed: std::collections::HashSet<TileKey>,
}

impl Default for TileStore {
    fn default() -> Self {
        TileStore {
            tiles: HashMap::new(),
            max_tiles: 256,
            clock: 0,
            spilled: Vec::new(),
            changed: Default::default(),
        }
    }
}

impl TileStore {
    /// Sets the bound (at least 1).
    pub fn set_max_tiles(&mut self, max_tiles: usize) {
        self.max_tiles = max_tiles.max(1);
        self.evict();
    }

    /// The keys whose tile changed since the last call (a key no longer
    /// held was emptied into the window, not spilled: spilled tiles are
    /// the caller's through [`TileStore::take_spilled`]).
    pub fn take_changed(&mut self) -> Vec<TileKey> {
        self.changed.drain().collect()
    }

    /// Marks `keys` changed again (their write failed).
    pub fn keep_changed(&mut self, keys: &[TileKey]) {
        self.changed.extend(keys.iter().copied());
    }

    /// Tiles held.
    pub fn len(&self) -> usize {
        self.tiles.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.tiles.is_empty()
    }

    /// The keys held.
    pub fn keys(&self) -> impl Iterator<Item = &TileKey> {
        self.tiles.keys()
    }

    /// A held tile.
    pub fn get(&self, key: &TileKey) -> Option<&Tile> {
        self.tiles.get(key).map(|(t, _)| t)
    }

    /// The tiles pushed out by the bound since the last call, for the
    /// caller to keep (or drop).
    pub fn take_spilled(&mut self) -> Vec<(TileKey, Tile)> {
        std::mem::take(&mut self.spilled)
    }

    fn touch(&mut self, key: &TileKey) {
        self.clock += 1;
        if let Some(e) = self.tiles.get_mut(key) {
            e.1 = self.clock;
        }
    }

    pub(super) fn evict(&mut self) {
        while self.tiles.len() > self.max_tiles {
            let Some(oldest) = self
                .tiles
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k)
            else {
                return;
            };
            if let Some((t, _)) = self.tiles.remove(&oldest) {
                self.changed.remove(&oldest);
                self.spilled.push((oldest, t));
            }
        }
    }

    fn entry(&mut self, key: TileKey) -> &mut Tile {
        self.clock += 1;
        self.changed.insert(key);
        let clock = self.clock;
        &mut self
            .tiles
            .entry(key)
            .or_insert_with(|| (Tile::empty(), clock))
            .0
    }

    /// Puts a tile back (read from where a spill went); a held tile of that
    /// key keeps its present cells, the others come from `tile`.
    pub fn insert(&mut self, key: TileKey, tile: Tile) {
        self.changed.insert(key);
        match self.tiles.get_mut(&key) {
            Some((held, _)) => {
                for i in 0..TILE_AREA {
                    if tile.present[i] && !held.present[i] {
                        copy_cell(&tile, i, held, i);
                    }
                }
            }
            None => {
                self.clock += 1;
                self.tiles.insert(key, (tile, self.clock));
            }
        }
        self.touch(&key);
        self.evict();
    }
}

fn copy_cell(from: &Tile, i: usize, to: &mut Tile, j: usize) {
    for k in 0..FEATURE_COUNT {
        to.mean[k * TILE_AREA + j] = from.mean[k * TILE_AREA + i];
        to.var[k * TILE_AREA + j] = from.var[k * TILE_AREA + i];
    }
    to.count[j] = from.count[i];
    to.updated_ns[j] = from.updated_ns[i];
    to.last_seen_ns[j] = from.last_seen_ns[i];
    to.seen_count[j] = from.seen_count[i];
    to.present[j] = from.present[i];
}

/// The tiles a window of `cells_per_side` cells can overlap
/// (`(ceil(n / T) + 1)^2`), all needed at once when it returns: the fewest a
/// map's store must be able to hold.
pub fn window_tiles(cells_per_side: usize) -> usize {
    let side = cells_per_side.div_ceil(TILE_CELLS) + 1;
    side * side
}

/// The key of the tile holding world cell `(ix, iy)`.
pub fn tile_key_of(ix: i64, iy: i64) -> TileKey {
    tile_of(ix, iy).0
}

impl Tile {
    /// World cell `(ix, iy)`'s state if this tile (the tile of that cell)
    /// holds it.
    pub fn cell_state(&self, ix: i64, iy: i64) -> Option<CellState> {
        let (_, i) = tile_of(ix, iy);
        self.present[i].then(|| CellState {
            mean: std::array::from_fn(|k| self.mean[k * TILE_AREA + i]),
            var: std::array::from_fn(|k| self.var[k * TILE_AREA + i]),
            updated_ns: self.updated_ns[i],
            seen: self.seen_count[i] > 0,
            in_window: false,
        })
    }
}

/// `a div 2` rounded towards -inf.
fn half_floor(a: i64) -> i64 {
    a.div_euclid(2)
}

/// The tile of world cell `(ix, iy)` and the cell's index in it.
fn tile_of(ix: i64, iy: i64) -> (TileKey, usize) {
    let t = TILE_CELLS as i64;
    let key = (ix.div_euclid(t), iy.div_euclid(t));
    let i = ix.rem_euclid(t) as usize * TILE_CELLS + iy.rem_euclid(t) as usize;
    (key, i)
}

impl FusedMap {
    /// The window's centre in whole cells.
    pub(super) fn centre_cells(&self) -> [i64; 2] {
        self.whole_cells(self.grid.centre_xy_m)
    }

    /// A world point (m) in whole cells, rounded to the nearest.
    pub(super) fn whole_cells(&self, xy_m: [f64; 2]) -> [i64; 2] {
        let s = self.grid.cell_size_m;
        [(xy_m[0] / s).round() as i64, (xy_m[1] / s).round() as i64]
    }

    /// World cell of window cell `(r, c)` when the window's centre is at
    /// `centre` (whole cells).
    fn world_cell(&self, centre: [i64; 2], r: usize, c: usize) -> (i64, i64) {
        let n = self.grid.cells_per_side as i64;
        (
            centre[0] + half_floor(n - 1 - 2 * r as i64),
            centre[1] + half_floor(n - 1 - 2 * c as i64),
        )
    }

    /// Moves window cell `(r, c)` (storage index `j`) into its tile, if it
    /// holds anything (a cell never mapped leaves nothing behind).
    pub(super) fn stow_cell(&mut self, centre: [i64; 2], r: usize, c: usize) {
        let j = self.storage_index(r, c);
        if self.count[j] == 0 && self.last_seen_ns[j] == 0 && self.seen_count[j] == 0 {
            return;
        }
        let cells = self.grid.cell_count();
        let (ix, iy) = self.world_cell(centre, r, c);
        let (key, i) = tile_of(ix, iy);
        let mean: [f32; FEATURE_COUNT] = std::array::from_fn(|k| self.mean[k * cells + j]);
        // the variance grown to the map's stamp (the moment it left), and
        // that stamp as its update: the same growth later on, and a region
        // query reads the cell as it was when the robot last had it
        let var: [f32; FEATURE_COUNT] = std::array::from_fn(|k| self.var_now(k, j));
        let (count, updated, seen, seen_n) = (
            self.count[j],
            self.updated_ns[j].max(self.stamp_ns),
            self.last_seen_ns[j],
            self.seen_count[j],
        );
        let t = self.tiles.entry(key);
        for k in 0..FEATURE_COUNT {
            t.mean[k * TILE_AREA + i] = mean[k];
            t.var[k * TILE_AREA + i] = var[k];
        }
        t.count[i] = count;
        t.updated_ns[i] = updated;
        t.last_seen_ns[i] = seen;
        t.seen_count[i] = seen_n;
        t.present[i] = true;
    }

    /// Takes window cell `(r, c)` (storage index `j`, already cleared) from
    /// its tile, if the tile holds it; an emptied tile is dropped.
    pub(super) fn unstow_cell(&mut self, centre: [i64; 2], r: usize, c: usize) {
        let (ix, iy) = self.world_cell(centre, r, c);
        let (key, i) = tile_of(ix, iy);
        let j = self.storage_index(r, c);
        let cells = self.grid.cell_count();
        let Some((t, _)) = self.tiles.tiles.get_mut(&key) else {
            return;
        };
        if !t.present[i] {
            return;
        }
        self.tiles.changed.insert(key);
        for k in 0..FEATURE_COUNT {
            self.mean[k * cells + j] = t.mean[k * TILE_AREA + i];
            self.var[k * cells + j] = t.var[k * TILE_AREA + i];
            t.mean[k * TILE_AREA + i] = f32::NAN;
            t.var[k * TILE_AREA + i] = f32::INFINITY;
        }
        self.count[j] = t.count[i];
        self.updated_ns[j] = t.updated_ns[i];
        self.last_seen_ns[j] = t.last_seen_ns[i];
        self.seen_count[j] = t.seen_count[i];
        t.present[i] = false;
        if !t.present.iter().any(|p| *p) {
            self.tiles.tiles.remove(&key);
        }
    }

    /// The fewest tiles a store must be able to hold for this window
    /// ([`window_tiles`]).
    pub fn min_tiles(&self) -> usize {
        window_tiles(self.grid.cells_per_side)
    }

    /// The map's tiles.
    pub fn tiles(&self) -> &TileStore {
        &self.tiles
    }

    /// The map's tiles, to take what the bound spilled
    /// ([`TileStore::take_spilled`]) or set the bound.
    pub fn tiles_mut(&mut self) -> &mut TileStore {
        &mut self.tiles
    }

    /// Gives back a tile read from where a spill went (before the window
    /// covers it again: see [`FusedMap::tiles_for_window`]).
    pub fn insert_tile(&mut self, key: TileKey, tile: Tile) -> Result<()> {
        tile.validate()?;
        self.tiles.insert(key, tile);
        Ok(())
    }

    /// The keys of the tiles a window centred on `robot_xy_m` (world, m)
    /// overlaps, and marks the held ones as just used (so that the bound
    /// spills others first).
    pub fn tiles_for_window(&mut self, robot_xy_m: [f64; 2]) -> Vec<TileKey> {
        let centre = self.whole_cells(robot_xy_m);
        let n = self.grid.cells_per_side;
        let (x_hi, y_hi) = self.world_cell(centre, 0, 0);
        let (x_lo, y_lo) = self.world_cell(centre, n - 1, n - 1);
        let t = TILE_CELLS as i64;
        let mut keys = Vec::new();
        for tx in x_lo.div_euclid(t)..=x_hi.div_euclid(t) {
            for ty in y_lo.div_euclid(t)..=y_hi.div_euclid(t) {
                self.tiles.touch(&(tx, ty));
                keys.push((tx, ty));
            }
        }
        keys
    }

    /// The fused mean and variance (as of its update) of world cell
    /// `(ix, iy)` for every feature, the cell's update stamp and whether it
    /// ever had points, from the window or a held tile; `None` where
    /// nothing is held.
    pub fn world_cell_state(&self, ix: i64, iy: i64) -> Option<CellState> {
        let centre = self.centre_cells();
        let n = self.grid.cells_per_side as i64;
        // world_cell inverted: ix = cx + floor((n - 1) / 2) - r
        let r = centre[0] + half_floor(n - 1) - ix;
        let c = centre[1] + half_floor(n - 1) - iy;
        if (0..n).contains(&r) && (0..n).contains(&c) {
            let j = self.storage_index(r as usize, c as usize);
            let cells = self.grid.cell_count();
            return Some(CellState {
                mean: std::array::from_fn(|k| self.mean[k * cells + j]),
                var: std::array::from_fn(|k| self.var[k * cells + j]),
                updated_ns: self.updated_ns[j],
                seen: self.seen_count[j] > 0,
                in_window: true,
            })
            .filter(|s| s.var.iter().any(|v| v.is_finite()) || s.seen);
        }
        self.tiles.get(&tile_key_of(ix, iy))?.cell_state(ix, iy)
    }
}

/// One world cell's filter state ([`FusedMap::world_cell_state`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellState {
    /// Means per feature; NaN unobserved.
    pub mean: [f32; FEATURE_COUNT],
    /// Variances as of `updated_ns`; +inf unobserved.
    pub var: [f32; FEATURE_COUNT],
    /// Stamp of its latest update, ns.
    pub updated_ns: u64,
    /// Whether a scan ever had points in it.
    pub seen: bool,
    /// Whether it is in the window (else in a tile: its variance is as it
    /// was when it left the window).
    pub in_window: bool,
}

/// The first bytes of a tile's bytes ([`encode_tile`]).
const TILE_MAGIC: &[u8; 8] = b"UNRTILE1";
/// Length of [`encode_tile`]'s bytes.
pub const TILE_BYTES: usize = 8 + 8 + 8 + 8 + 8 + Tile::BYTES;

/// A tile as bytes (little-endian): the magic, the cell size (f64, m),
/// [`TILE_CELLS`] (u64), the key (two i64), then the layers in the order of
/// [`Tile`]'s fields (`present` one byte a cell). Pure: the service adds
/// the checksummed envelope and writes the file.
pub fn encode_tile(key: TileKey, cell_size_m: f64, t: &Tile) -> Vec<u8> {
    let mut b = Vec::with_capacity(TILE_BYTES);
    b.extend_from_slice(TILE_MAGIC);
    b.extend_from_slice(&cell_size_m.to_le_bytes());
    b.extend_from_slice(&(TILE_CELLS as u64).to_le_bytes());
    b.extend_from_slice(&key.0.to_le_bytes());
    b.extend_from_slice(&key.1.to_le_bytes());
    t.mean
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    t.var
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    t.count
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    t.updated_ns
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    t.last_seen_ns
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    t.seen_count
        .iter()
        .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
    b.extend(t.present.iter().map(|&p| u8::from(p)));
    b
}

/// [`encode_tile`]'s bytes back: the tile of `key` at `cell_size_m`, checked
/// ([`Tile::validate`]); anything else is an error naming what differs.
pub fn decode_tile(bytes: &[u8], key: TileKey, cell_size_m: f64) -> Result<Tile> {
    let bad = |what: String| Error::invalid("tile file", what);
    if bytes.len() != TILE_BYTES || &bytes[..8] != TILE_MAGIC {
        return Err(bad(format!(
            "{} bytes, not a tile of {TILE_BYTES} bytes starting {:?}",
            bytes.len(),
            std::str::from_utf8(TILE_MAGIC).unwrap_or("")
        )));
    }
    let mut at = 8;
    let mut take = |n: usize| {
        let s = &bytes[at..at + n];
        at += n;
        s
    };
    let f64_of = |s: &[u8]| f64::from_le_bytes(s.try_into().unwrap_or([0; 8]));
    let i64_of = |s: &[u8]| i64::from_le_bytes(s.try_into().unwrap_or([0; 8]));
    let size = f64_of(take(8));
    let cells = i64_of(take(8));
    let k = (i64_of(take(8)), i64_of(take(8)));
    if size != cell_size_m || cells != TILE_CELLS as i64 || k != key {
        return Err(bad(format!(
            "tile {k:?} of {cells} cells of {size} m, expected {key:?} of {TILE_CELLS} cells of {cell_size_m} m"
        )));
    }
    let f32s = |s: &[u8]| -> Vec<f32> {
        s.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let u32s = |s: &[u8]| -> Vec<u32> {
        s.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let u64s = |s: &[u8]| -> Vec<u64> {
        s.chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect()
    };
    let t = Tile {
        mean: f32s(take(4 * FEATURE_COUNT * TILE_AREA)),
        var: f32s(take(4 * FEATURE_COUNT * TILE_AREA)),
        count: u32s(take(4 * TILE_AREA)),
        updated_ns: u64s(take(8 * TILE_AREA)),
        last_seen_ns: u64s(take(8 * TILE_AREA)),
        seen_count: u32s(take(4 * TILE_AREA)),
        present: take(TILE_AREA).iter().map(|&p| p != 0).collect(),
    };
    t.validate()?;
    Ok(t)
}

//! A robot's world-frame tiles in `state.dir` (`tiles/<robot>/<tx>_<ty>.unrealnet-tile`):
//! the tiles its fused map spilled past `fusion.tiles_in_memory`, and at
//! each checkpoint the tiles it holds, so that a restart (or a robot coming
//! back) starts from what was mapped there. Each file is one tile's bytes
//! ([`crate::core::fusion::tiles::encode_tile`]) in the checkpoints'
//! checksummed envelope, written atomically; read only if a regular file
//! (no links followed, no FIFOs), with the tile's exact size as the bound.
//! A tile read back into memory has its file removed: a cell lives in one
//! place (the window, a tile in memory, or a file).

use crate::checkpoint::{decode_file, encode_file, open_regular, write_atomic};
use crate::core::fusion::tiles::{TILE_BYTES, Tile, TileKey, decode_tile, encode_tile};
use crate::error::{Error, Result};
use crate::robot::RobotState;
use crate::service::Service;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The extension of a tile file.
pub const EXTENSION: &str = "unrealnet-tile";

/// The tiles folder of robot `id` in `state_dir`.
pub fn robot_dir(state_dir: &Path, id: &str) -> PathBuf {
    state_dir.join("tiles").join(id)
}

fn path_for(dir: &Path, key: TileKey) -> PathBuf {
    dir.join(format!("{}_{}.{EXTENSION}", key.0, key.1))
}

/// The keys of the tile files in `dir` (none if it does not exist; names
/// that are not tiles are ignored).
pub fn list(dir: &Path) -> HashSet<TileKey> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return HashSet::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let stem = name.strip_suffix(&format!(".{EXTENSION}"))?;
            let (a, b) = stem.split_once('_')?;
            Some((a.parse().ok()?, b.parse().ok()?))
        })
        .collect()
}

/// Writes tile `key` into `dir` (created if missing), atomically.
pub fn write(dir: &Path, key: TileKey, cell_size_m: f64, tile: &Tile) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let path = path_for(dir, key);
    write_atomic(&path, &encode_file(&encode_tile(key, cell_size_m, tile)))
        .map_err(|e| Error::io(&path, e))
}

/// Reads tile `key` from `dir`. A file that is not a valid tile of `key`
/// at `cell_size_m` is an error naming it.
pub fn read(dir: &Path, key: TileKey, cell_size_m: f64) -> Result<Tile> {
    let path = path_for(dir, key);
    let bad = |why: String| Error::format(path.display().to_string(), "tile file", why);
    let (file, len) = open_regular(&path).map_err(|s| bad(s.detail))?;
    let max = (TILE_BYTES + (64 << 10)) as u64;
    if len > max {
        return Err(bad(format!("{len} bytes, more than a tile can be ({max})")));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    std::io::Read::read_to_end(&mut std::io::Read::take(file, max + 1), &mut bytes)
        .map_err(|e| Error::io(&path, e))?;
    let payload = decode_file(&bytes).map_err(|s| bad(s.detail))?;
    decode_tile(payload, key, cell_size_m).map_err(|e| bad(e.to_string()))
}

/// [`read`], then removes the file (the tile now lives in memory); a bad
/// file is left where it is.
pub fn take(dir: &Path, key: TileKey, cell_size_m: f64) -> Result<Tile> {
    let tile = read(dir, key, cell_size_m)?;
    let _ = std::fs::remove_file(path_for(dir, key));
    Ok(tile)
}

/// Removes robot `id`'s tiles folder (its slot expired).
pub fn forget(state_dir: &Path, id: &str) {
    let dir = robot_dir(state_dir, id);
    match std::fs::remove_dir_all(&dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!(robot = %id, "cannot remove tiles {}: {e}", dir.display()),
    }
}

impl Service {
    /// Before robot `id`'s window moves to `robot_xy_m` (world, m): its
    /// tiles the window will overlap that are in `state.dir` are read back
    /// into memory (a bad file is logged, counted and left in place).
    pub(crate) fn load_tiles(&self, id: &str, s: &mut RobotState, robot_xy_m: [f64; 2]) {
        let keys = s.fused.tiles_for_window(robot_xy_m);
        let Some(cp) = &self.checkpointer else {
            return;
        };
        let dir = robot_dir(cp.dir(), id);
        let on_disk = s.tiles_on_disk.get_or_insert_with(|| list(&dir));
        if on_disk.is_empty() {
            return;
        }
        let cell = s.fused.grid().cell_size_m();
        for key in keys {
            if !on_disk.remove(&key) {
                continue;
            }
            match take(&dir, key, cell).and_then(|t| s.fused.insert_tile(key, t)) {
                Ok(()) => {
                    self.metrics.tiles_loaded.inc();
                }
                Err(e) => {
                    self.metrics.tile_read_failures.inc();
                    tracing::warn!(robot = %id, "tile {key:?} not restored: {e}");
                }
            }
        }
    }

    /// The tiles one robot may hold in memory now:
    /// `min(fusion.tiles_in_memory, fusion.tiles_in_memory_total / robots
    /// tracked)`, never under the tiles one window overlaps (validation
    /// makes the total hold that for `limits.max_robots` robots). Takes the
    /// robots' lock: call it holding no robot's.
    pub(crate) fn tile_share(&self) -> usize {
        let f = &self.config.fusion;
        let robots = self.robots.read().map(|r| r.len()).unwrap_or(1).max(1);
        f.tiles_in_memory
            .min(f.tiles_in_memory_total / robots)
            .max(f.window_tiles())
    }

    /// Counts the change in robot `s`'s tiles in memory into the
    /// service-wide total (`unrealnet_tiles_in_memory`).
    pub(crate) fn account_tiles(&self, s: &mut RobotState) {
        let now = s.fused.tiles().len();
        let gauge = &self.metrics.tiles_in_memory;
        if now >= s.tiles_counted {
            gauge.inc_by((now - s.tiles_counted) as i64);
        } else {
            gauge.dec_by((s.tiles_counted - now) as i64);
        }
        s.tiles_counted = now;
    }

    /// Robot `s` goes (its slot expired): its tiles leave the total.
    pub(crate) fn unaccount_tiles(&self, s: &mut RobotState) {
        self.metrics.tiles_in_memory.dec_by(s.tiles_counted as i64);
        s.tiles_counted = 0;
    }

    /// After robot `id`'s scan, when all robots together hold more than
    /// `fusion.tiles_in_memory_total` tiles: every other robot above its
    /// share spills down to it (to `state.dir`, as at its own scans). A
    /// robot busy with a scan of its own is skipped: that scan applies the
    /// share. Takes the robots' lock: call it holding no robot's.
    pub(crate) fn balance_tiles(&self, id: &str) {
        let total = self.config.fusion.tiles_in_memory_total;
        if self.metrics.tiles_in_memory.get() <= total as i64 {
            return;
        }
        let share = self.tile_share();
        let others: Vec<_> = match self.robots.read() {
            Ok(r) => r.values().filter(|r| r.id != id).cloned().collect(),
            Err(_) => return,
        };
        for robot in others {
            if self.metrics.tiles_in_memory.get() <= total as i64 {
                return;
            }
            let Some(mut s) = robot.try_lock() else {
                continue;
            };
            if s.fused.tiles().len() > share {
                s.fused.tiles_mut().set_max_tiles(share);
                self.spill_tiles(&robot.id, &mut s);
                self.account_tiles(&mut s);
            }
        }
    }

    /// After a fuse: the tiles robot `id`'s map spilled go to `state.dir`,
    /// or are dropped and counted without one. Past
    /// `fusion.tile_files_per_robot` files, those farthest from the robot
    /// are removed, counted and logged.
    pub(crate) fn spill_tiles(&self, id: &str, s: &mut RobotState) {
        let spilled = s.fused.tiles_mut().take_spilled();
        if spilled.is_empty() {
            return;
        }
        let Some(cp) = &self.checkpointer else {
            self.metrics.tiles_dropped.inc_by(spilled.len() as u64);
            return;
        };
        let dir = robot_dir(cp.dir(), id);
        let cell = s.fused.grid().cell_size_m();
        for (key, tile) in spilled {
            match write(&dir, key, cell, &tile) {
                Ok(()) => {
                    self.metrics.tiles_spilled.inc();
                    s.tiles_on_disk
                        .get_or_insert_with(|| list(&dir))
                        .insert(key);
                }
                Err(e) => {
                    self.metrics.tiles_dropped.inc();
                    tracing::warn!(robot = %id, "tile {key:?} dropped: {e}");
                }
            }
        }
        self.forget_far_tiles(id, &dir, s);
    }

    /// Removes robot `id`'s tile files past `fusion.tile_files_per_robot`,
    /// farthest from its latest pose first.
    fn forget_far_tiles(&self, id: &str, dir: &Path, s: &mut RobotState) {
        let max = self.config.fusion.tile_files_per_robot;
        let tile_m = s.fused.grid().cell_size_m() * crate::core::fusion::tiles::TILE_CELLS as f64;
        let at = s.map_from_sensor.translation.vector;
        let Some(on_disk) = s.tiles_on_disk.as_mut() else {
            return;
        };
        if on_disk.len() <= max {
            return;
        }
        let far = farthest(on_disk, on_disk.len() - max, [at.x / tile_m, at.y / tile_m]);
        for key in &far {
            on_disk.remove(key);
            match std::fs::remove_file(path_for(dir, *key)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    tracing::warn!(robot = %id, "cannot remove tile file {key:?}: {e}");
                }
                _ => {}
            }
        }
        self.metrics.tiles_forgotten.inc_by(far.len() as u64);
        tracing::warn!(
            robot = %id,
            "{} tile files forgotten past fusion.tile_files_per_robot = {max} (the farthest from the robot)",
            far.len()
        );
    }
}

/// The `n` keys of `keys` whose tile centres lie farthest from `at_tiles`
/// (a position in tile units).
fn farthest(keys: &HashSet<TileKey>, n: usize, at_tiles: [f64; 2]) -> Vec<TileKey> {
    let d2 = |k: &TileKey| {
        let dx = k.0 as f64 + 0.5 - at_tiles[0];
        let dy = k.1 as f64 + 0.5 - at_tiles[1];
        dx * dx + dy * dy
    };
    let mut all: Vec<TileKey> = keys.iter().copied().collect();
    if n == 0 {
        return Vec::new();
    }
    if n < all.len() {
        // the n farthest first, in O(len) (ties broken by key)
        all.select_nth_unstable_by(n - 1, |a, b| d2(b).total_cmp(&d2(a)).then(a.cmp(b)));
        all.truncate(n);
    }
    all
}

/// The tiles robot `id`'s map changed since the last checkpoint, written
/// into `state_dir` (so that a restart finds them); the file of a tile that
/// was emptied into the window is removed (its cells live in the window's
/// checkpoint now). Returns how many files were written. A key whose write
/// failed is kept for the next checkpoint.
pub(crate) fn write_held(state_dir: &Path, id: &str, s: &mut RobotState) -> Result<usize> {
    let keys = s.fused.tiles_mut().take_changed();
    let dir = robot_dir(state_dir, id);
    let cell = s.fused.grid().cell_size_m();
    let mut written = 0;
    for (n, key) in keys.iter().enumerate() {
        let done = match s.fused.tiles().get(key) {
            Some(t) => write(&dir, *key, cell, t).map(|()| written += 1),
            None => match std::fs::remove_file(path_for(&dir, *key)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(&dir, e)),
                _ => Ok(()),
            },
        };
        if let Err(e) = done {
            s.fused.tiles_mut().keep_changed(&keys[n..]);
            return Err(e);
        }
    }
    Ok(written)
}

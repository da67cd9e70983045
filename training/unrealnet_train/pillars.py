"""The network's input: PointPillars-style per-point features on the grid.

Bit-for-bit (up to float rounding) the Rust `crates/unrealnet-core/src/pillar.rs`; the parity
test `tests/test_pillars.py` runs both on a real Ouster frame.

Frame and grid
--------------
Points are in the gravity-aligned sensor frame G (origin at the sensor, x
heading, y left, z up, metres). The grid is the paper's: 140 x 140 cells of
0.05 m centred at the sensor, stored row-major (`index = row * 140 + col`),
row 0 = largest x, col 0 = largest y (a bird's-eye image with x up the page).

With ``half = 0.5 * (cell_size_m * cells_per_side)`` (float64) and x, y the
float32 coordinates cast to float64::

    r = (half - x) / cell_size_m      c = (half - y) / cell_size_m
    inside  <=>  0 <= r < 140 and 0 <= c < 140;   row, col = floor(r), floor(c)
    cell centre: xc = half - (row + 0.5) * cell_size_m, yc likewise with col

A point is kept when x, y, z are finite, it is inside the grid and
``z_min_m <= z <= z_max_m``. Kept points stay in input order. Per cell, over
the kept points and in float64: n (count), zmean (mean z), zmin (lowest z).
Each kept point gets eight values, computed in float64 and stored as float32:

    0 x, 1 y, 2 z, 3 x - xc, 4 y - yc, 5 z - zmean, 6 z - zmin, 7 ln(1 + n)
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np

#: Values per point.
PILLAR_FEATURES = 8
#: Names of the eight values, as in the Rust `PILLAR_FEATURE_NAMES`.
PILLAR_FEATURE_NAMES = (
    "x",
    "y",
    "z",
    "dx_cell",
    "dy_cell",
    "dz_cell_mean",
    "dz_cell_min",
    "ln1p_cell_count",
)
#: Version of the computation; the model's metadata carries it.
PILLAR_VERSION = 1


@dataclass(frozen=True)
class PillarSpec:
    """How points (frame G, metres) become the network's input."""

    cells_per_side: int = 140
    cell_size_m: float = 0.05
    z_min_m: float = -4.0
    z_max_m: float = 4.0
    version: int = PILLAR_VERSION

    @property
    def cell_count(self) -> int:
        return self.cells_per_side * self.cells_per_side

    @property
    def half_extent_m(self) -> float:
        """Half the grid's edge, float64 exactly as the Rust side computes it."""
        return 0.5 * (self.cell_size_m * self.cells_per_side)

    def to_json(self) -> dict:
        """The spec as a JSON-ready dict (grid centred at the sensor, frame G)."""
        d = dataclasses.asdict(self)
        d["centre_xy_m"] = [0.0, 0.0]
        return d

    def to_json_str(self) -> str:
        return json.dumps(self.to_json(), sort_keys=True)


def cell_of(x: np.ndarray, y: np.ndarray, spec: PillarSpec = PillarSpec()):
    """Row, column and inside flag of points (x, y in G, metres; any float dtype).

    Rows and columns are only meaningful where `inside` is true.
    """
    half = spec.half_extent_m
    r = (half - np.asarray(x, dtype=np.float64)) / spec.cell_size_m
    c = (half - np.asarray(y, dtype=np.float64)) / spec.cell_size_m
    n = float(spec.cells_per_side)
    with np.errstate(invalid="ignore"):
        inside = (r >= 0.0) & (r < n) & (c >= 0.0) & (c < n)
    row = np.floor(np.where(inside, r, 0.0)).astype(np.int64)
    col = np.floor(np.where(inside, c, 0.0)).astype(np.int64)
    return row, col, inside


def keep_mask(points_xyz: np.ndarray, spec: PillarSpec = PillarSpec()) -> np.ndarray:
    """Boolean [n]: which points `pillarize` keeps (finite, in the grid, in z range)."""
    p = np.asarray(points_xyz)
    finite = np.isfinite(p[:, :3]).all(axis=1)
    _, _, inside = cell_of(p[:, 0], p[:, 1], spec)
    z = p[:, 2].astype(np.float64)
    with np.errstate(invalid="ignore"):
        in_z = (z >= spec.z_min_m) & (z <= spec.z_max_m)
    return finite & inside & in_z


def pillarize(points_xyz: np.ndarray, spec: PillarSpec = PillarSpec()):
    """Per-point pillar features of a cloud in G.

    Args:
        points_xyz: float32 [n, 3] (extra columns, e.g. intensity, are ignored),
            metres in the gravity-aligned sensor frame G.
        spec: the grid and height range.

    Returns:
        features: float32 [N, 8], the values listed in the module doc, for the
            N kept points in input order.
        cell_index: int64 [N], `row * cells_per_side + col` of each kept point.
    """
    p = np.asarray(points_xyz)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points must be [n, 3], got shape {p.shape}")
    p = p[:, :3].astype(np.float32, copy=False)
    keep = keep_mask(p, spec)
    kept = p[keep]
    x = kept[:, 0].astype(np.float64)
    y = kept[:, 1].astype(np.float64)
    z = kept[:, 2].astype(np.float64)
    row, col, _ = cell_of(x, y, spec)
    cell = row * spec.cells_per_side + col
    ncell = spec.cell_count

    count = np.bincount(cell, minlength=ncell).astype(np.float64)
    sum_z = np.bincount(cell, weights=z, minlength=ncell)
    min_z = np.full(ncell, np.inf)
    np.minimum.at(min_z, cell, z)

    half = spec.half_extent_m
    xc = half - (row + 0.5) * spec.cell_size_m
    yc = half - (col + 0.5) * spec.cell_size_m
    n = count[cell]
    zmean = sum_z[cell] / n

    feats = np.empty((kept.shape[0], PILLAR_FEATURES), dtype=np.float32)
    feats[:, 0:3] = kept
    feats[:, 3] = x - xc
    feats[:, 4] = y - yc
    feats[:, 5] = z - zmean
    feats[:, 6] = z - min_z[cell]
    feats[:, 7] = np.log1p(n)
    return feats, cell.astype(np.int64)


def occupancy(cell_index: np.ndarray, spec: PillarSpec = PillarSpec()) -> np.ndarray:
    """uint8 [cells_per_side, cells_per_side]: 1 where a kept point lies."""
    occ = np.zeros(spec.cell_count, dtype=np.uint8)
    occ[np.asarray(cell_index, dtype=np.int64)] = 1
    return occ.reshape(spec.cells_per_side, spec.cells_per_side)

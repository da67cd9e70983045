"""Reading the shards `unrealnet datagen` writes, and batching them for training.

Shard layout (`crates/unrealnet-sim/src/shard.rs`, `docs/dataset.md`): `DIR/shard-NNNNN.safetensors`
plus `DIR/manifest.json`, tensors

=================  =====  ==================  ==========================================
name               dtype  shape               content
=================  =====  ==================  ==========================================
points             F32    [P, 3]              all samples' input points, frame G, metres
point_offsets      I64    [K + 1]             sample k is points[off[k]:off[k+1]]
label_mean         F32    [K, 7, 140, 140]    label means (NaN = no value)
label_mask         U8     [K, 140, 140]       1 where the label has values
input_observed     U8     [K, 140, 140]       1 where the input has a point
pose               F64    [K, 7]              world_from_sensor tx ty tz qx qy qz qw
env_id             I32    [K]                 index of the environment
=================  =====  ==================  ==========================================

Frame G: gravity-aligned sensor frame (origin at the sensor, x heading, y left,
z up, metres); label heights are relative to the sensor. Grids are row-major,
row 0 = largest x, col 0 = largest y (see `pillars`).

Everything is held in RAM: points as float32 (cropped to the grid plus one cell,
which does not change what `pillarize` keeps), labels as float16 by default
(about 1 mm resolution at 1-2 m heights; NaN is kept), masks as uint8. About
1.3 MB per sample with ~85 k points.

Augmentation (`SampleSet(augment=True)`): one of the eight symmetries of the
square, drawn uniformly per item with torch's RNG: an optional mirror
``y -> -y`` (columns reversed) followed by k rotations of +90 deg about z
(``(x, y) -> (-y, x)``, which is ``np.rot90(grid, k)`` on [row, col] arrays
because row 0 is +x and col 0 is +y). All seven features are invariant under
these maps (heights, step, slopes and roughness over circular neighbourhoods
do not depend on the heading or handedness), so the transformed labels are
exact. The grid is symmetric about the sensor, so cells map onto cells; only a
point lying exactly on a cell boundary can change cell.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch
from safetensors import safe_open
from safetensors.numpy import load_file

from . import FEATURE_COUNT
from .pillars import PillarSpec, pillarize

SHARD_GLOB = "shard-*.safetensors"


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(p))]


def find_shards(dirs: Iterable[str | Path]) -> list[Path]:
    """All shard files in or below `dirs` (a dataset folder or a parent of
    several, e.g. `train/` holding `env0/ ... env11/`), naturally sorted."""
    out: list[Path] = []
    for d in dirs:
        d = Path(d)
        if d.is_file():
            out.append(d)
            continue
        if not d.is_dir():
            raise FileNotFoundError(f"no such data folder: {d}")
        found = sorted(d.rglob(SHARD_GLOB), key=_natural_key)
        if not found:
            raise FileNotFoundError(f"no {SHARD_GLOB} in or below {d}")
        out.extend(found)
    seen, uniq = set(), []
    for p in out:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            uniq.append(p)
    return uniq


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class ShardDataset:
    """All samples of some shards, in RAM.

    Per-sample accessors return numpy arrays: `points(i)` float32 [n, 3] (G, m),
    `label_mean(i)` float32 [7, 140, 140] (m / rad, NaN = no value),
    `label_mask(i)` bool [140, 140], `input_observed(i)` bool [140, 140].
    `pose` float64 [K, 7], `env_id` int32 [K], `extra[name]` [K, ...] for
    tensors asked for with `load_shards(extra=...)` (kept in their dtype).
    """

    points_all: np.ndarray  # float32 [P, 3]
    offsets: np.ndarray  # int64 [K + 1]
    labels: np.ndarray  # float16/32 [K, 7, N, N]
    masks: np.ndarray  # uint8 [K, N, N]
    observed: np.ndarray  # uint8 [K, N, N]
    pose: np.ndarray  # float64 [K, 7]
    env_id: np.ndarray  # int32 [K]
    shard_of: np.ndarray  # int32 [K], index into `shards`
    shards: list[Path]
    manifest_sha256: dict[str, str]  # data folder -> sha256 of its manifest.json
    manifests: dict[str, dict]  # data folder -> parsed manifest.json
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def points(self, i: int) -> np.ndarray:
        return self.points_all[self.offsets[i] : self.offsets[i + 1]]

    def label_mean(self, i: int) -> np.ndarray:
        return self.labels[i].astype(np.float32)

    def label_mask(self, i: int) -> np.ndarray:
        return self.masks[i].astype(bool)

    def input_observed(self, i: int) -> np.ndarray:
        return self.observed[i].astype(bool)

    def data_dirs(self) -> list[str]:
        return sorted(self.manifest_sha256, key=_natural_key)

    def nbytes(self) -> int:
        arrays = [self.points_all, self.offsets, self.labels, self.masks, self.observed, self.pose]
        return int(sum(a.nbytes for a in arrays) + sum(a.nbytes for a in self.extra.values()))


def load_shards(
    dirs: Sequence[str | Path] | str | Path,
    *,
    label_dtype=np.float16,
    extra: Sequence[str] = (),
    crop: bool = True,
    spec: PillarSpec = PillarSpec(),
    max_samples: int | None = None,
    progress: bool = False,
) -> ShardDataset:
    """Loads every shard in or below `dirs` into a `ShardDataset`.

    Args:
        dirs: data folders (or parents of them, or shard files).
        label_dtype: storage dtype of `label_mean` (float16 halves the RAM).
        extra: further per-sample tensors to keep, e.g. ``("baseline_mean",)``;
            a shard lacking one raises KeyError.
        crop: drop points farther than one cell outside the grid (what
            `pillarize` keeps is unchanged, also after the augmentation).
        max_samples: stop after this many samples (tests, quick runs).
    """
    if isinstance(dirs, (str, Path)):
        dirs = [dirs]
    shards = find_shards(dirs)
    # first pass: headers only, to preallocate
    counts, npoints = [], []
    for s in shards:
        with safe_open(str(s), framework="np") as f:
            counts.append(int(f.get_slice("point_offsets").get_shape()[0]) - 1)
            npoints.append(int(f.get_slice("points").get_shape()[0]))
            shape = f.get_slice("label_mean").get_shape()
            if list(shape[1:]) != [FEATURE_COUNT, spec.cells_per_side, spec.cells_per_side]:
                raise ValueError(f"{s}: label_mean has shape {shape}, expected [K, 7, {spec.cells_per_side}, {spec.cells_per_side}]")
    total = sum(counts) if max_samples is None else min(sum(counts), max_samples)
    side = spec.cells_per_side
    pts = np.empty((sum(npoints), 3), dtype=np.float32)
    offsets = np.zeros(total + 1, dtype=np.int64)
    labels = np.empty((total, FEATURE_COUNT, side, side), dtype=label_dtype)
    masks = np.empty((total, side, side), dtype=np.uint8)
    observed = np.empty((total, side, side), dtype=np.uint8)
    pose = np.empty((total, 7), dtype=np.float64)
    env_id = np.empty(total, dtype=np.int32)
    shard_of = np.empty(total, dtype=np.int32)
    extras: dict[str, list] = {name: [] for name in extra}
    lim = spec.half_extent_m + spec.cell_size_m

    it = list(enumerate(shards))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="loading shards", unit="shard")
    k = 0
    p_used = 0
    for si, s in it:
        if k >= total:
            break
        d = load_file(str(s))
        off = d["point_offsets"]
        take = min(len(off) - 1, total - k)
        for j in range(take):
            p = d["points"][off[j] : off[j + 1]]
            if crop:
                with np.errstate(invalid="ignore"):
                    p = p[(np.abs(p[:, 0]) <= lim) & (np.abs(p[:, 1]) <= lim)]
            pts[p_used : p_used + len(p)] = p
            p_used += len(p)
            offsets[k + j + 1] = p_used
        labels[k : k + take] = d["label_mean"][:take]
        masks[k : k + take] = d["label_mask"][:take]
        observed[k : k + take] = d["input_observed"][:take]
        pose[k : k + take] = d["pose"][:take]
        env_id[k : k + take] = d["env_id"][:take]
        shard_of[k : k + take] = si
        for name in extra:
            extras[name].append(d[name][:take])
        k += take
        del d
    shards = shards[: int(shard_of.max()) + 1] if total else []  # the ones read (a prefix, with max_samples)
    if p_used < 0.9 * len(pts):
        pts = pts[:p_used].copy()
    else:
        pts = pts[:p_used]

    manifest_sha, manifests = {}, {}
    for folder in sorted({str(s.parent) for s in shards}, key=_natural_key):
        m = Path(folder) / "manifest.json"
        if m.is_file():
            manifest_sha[folder] = sha256_file(m)
            manifests[folder] = json.loads(m.read_text())
        else:
            manifest_sha[folder] = ""
            manifests[folder] = {}
    return ShardDataset(
        points_all=pts,
        offsets=offsets,
        labels=labels,
        masks=masks,
        observed=observed,
        pose=pose,
        env_id=env_id,
        shard_of=shard_of,
        shards=shards,
        manifest_sha256=manifest_sha,
        manifests=manifests,
        extra={n: np.concatenate(v) for n, v in extras.items()},
    )


# ---------------------------------------------------------------------------
# the eight symmetries of the square


def transform_points(points: np.ndarray, k: int, mirror: bool) -> np.ndarray:
    """Mirror ``y -> -y`` (if `mirror`), then rotate by k * 90 deg about +z.

    Exact in float32 (only negations and swaps). Returns a new array.
    """
    p = np.array(points, dtype=np.float32, copy=True)
    if mirror:
        p[:, 1] = -p[:, 1]
    for _ in range(k % 4):
        x = p[:, 0].copy()
        p[:, 0] = -p[:, 1]
        p[:, 1] = x
    return p


def transform_grid(a: np.ndarray, k: int, mirror: bool) -> np.ndarray:
    """The same symmetry on a [..., row, col] grid (row 0 = +x, col 0 = +y).

    ``y -> -y`` reverses the columns; ``(x, y) -> (-y, x)`` is ``np.rot90``
    (a cell at (r, c) goes to (139 - c, r)).
    """
    if mirror:
        a = a[..., ::-1]
    a = np.rot90(a, k % 4, axes=(-2, -1))
    return np.ascontiguousarray(a)


class SampleSet(torch.utils.data.Dataset):
    """A torch Dataset over some samples of a `ShardDataset`.

    Item: dict with `points` float32 tensor [n, 3] (G, m), `label_mean`
    float32 [7, 140, 140] (NaN = no value), `label_mask` bool [140, 140],
    `index` (sample index in the ShardDataset).
    """

    def __init__(self, data: ShardDataset, indices: Sequence[int] | None = None, augment: bool = False):
        self.data = data
        self.indices = np.arange(len(data)) if indices is None else np.asarray(indices, dtype=np.int64)
        self.augment = augment

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, j: int) -> dict:
        i = int(self.indices[j])
        pts = self.data.points(i)
        lab = self.data.labels[i]
        msk = self.data.masks[i]
        if self.augment:
            code = int(torch.randint(0, 8, ()).item())
            k, mirror = code % 4, code >= 4
            pts = transform_points(pts, k, mirror)
            lab = transform_grid(lab, k, mirror)
            msk = transform_grid(msk, k, mirror)
        return {
            "points": torch.from_numpy(np.ascontiguousarray(pts, dtype=np.float32)),
            "label_mean": torch.from_numpy(lab.astype(np.float32)),
            "label_mask": torch.from_numpy(msk.astype(bool)),
            "index": i,
        }


def collate(samples: list[dict], spec: PillarSpec = PillarSpec()) -> dict:
    """Pillarises each sample and concatenates the batch.

    Returns a dict: `features` float32 [M, 8], `cell_index` int64 [M] with
    sample b's cells offset by ``b * 19600`` (so they index a [B * 19600] flat
    grid), `batch_size`, `label_mean` float32 [B, 7, 140, 140], `label_mask`
    bool [B, 140, 140], `index` int64 [B].
    """
    feats, cells = [], []
    for b, s in enumerate(samples):
        pts = s["points"]
        pts = pts.numpy() if isinstance(pts, torch.Tensor) else np.asarray(pts)
        f, c = pillarize(pts, spec)
        feats.append(f)
        cells.append(c + b * spec.cell_count)
    return {
        "features": torch.from_numpy(np.concatenate(feats) if feats else np.zeros((0, 8), np.float32)),
        "cell_index": torch.from_numpy(np.concatenate(cells) if cells else np.zeros(0, np.int64)),
        "batch_size": len(samples),
        "label_mean": torch.stack([torch.as_tensor(s["label_mean"]) for s in samples]),
        "label_mask": torch.stack([torch.as_tensor(s["label_mask"]) for s in samples]),
        "index": torch.tensor([int(s["index"]) for s in samples], dtype=torch.int64),
    }


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random train / validation split of n samples (at least one validation
    sample when val_fraction > 0 and n > 1)."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    nval = int(round(n * val_fraction))
    if val_fraction > 0 and n > 1:
        nval = max(1, min(nval, n - 1))
    return np.sort(perm[nval:]), np.sort(perm[:nval])

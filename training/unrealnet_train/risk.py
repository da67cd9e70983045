"""Can a planner trust "traversable at risk r"? Pooled scores of the
traversability of :class:`metrics.TravAccumulator` (its cells: the same
random critical values, ground truth and valid cells; not in the paper).

A planner asking for the cells traversable at risk ``r`` takes those with
``p >= 1 - r``. Over all valid cells of a test set, pooled (not per
sample), for ``prob`` (eq. prob_trav2, after the model's
``trav_calibration`` where :mod:`evaluate` applies one) and ``det``
(Fankhauser/Chilian) against the ground truth ``gt`` (0/1):

* **Brier score** ``mean (p - gt)^2`` and **log loss**
  ``-mean(gt log p + (1 - gt) log(1 - p))`` with ``p`` clipped to
  ``[1e-6, 1 - 1e-6]`` (:data:`P_CLIP`);
* per ``r`` in :data:`RISK_LEVELS`: ``declared``, the share of valid cells
  with ``p >= 1 - r``, and ``false_safe``, the share of the declared cells
  whose ``gt`` is 0 (None when none is declared). A calibrated ``p`` has
  ``false_safe <= r`` (about ``r`` where most declared cells sit near
  ``1 - r``; less where they sit near 1);
* a **reliability diagram**: :data:`RELIABILITY_BINS` equal-width bins of
  ``p`` (``[k/10, (k+1)/10)``, the last one closed), per bin the mean ``p``,
  the observed traversable share and the cell count; a calibrated ``p``
  lies on the diagonal. :func:`reliability_png` draws it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

RISK_LEVELS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3)
"""The risks ``r`` scored: cells declared traversable where ``p >= 1 - r``."""
RISK_TARGETS: tuple[float, ...] = (0.05, 0.1, 0.2)
"""The risks of the issue's target ``false_safe <= FALSE_SAFE_SLACK * r``."""
FALSE_SAFE_SLACK = 1.25
P_CLIP = 1e-6
"""Log loss clips ``p`` to ``[P_CLIP, 1 - P_CLIP]``."""
RELIABILITY_BINS = 10
METHODS = ("prob", "det")


def risk_key(r: float) -> str:
    """The JSON key of a risk level: ``0.05 -> "0.05"``, ``0.1 -> "0.1"``."""
    return f"{r:g}"


class _Scores:
    """Sums of one method's scores over cells."""

    def __init__(self, levels: tuple[float, ...], bins: int) -> None:
        self.levels, self.bins = levels, bins
        self.n = 0
        self.pos = 0
        self.sq = 0.0
        self.ll = 0.0
        self.declared = np.zeros(len(levels), dtype=np.int64)
        self.unsafe = np.zeros(len(levels), dtype=np.int64)
        self.bin_n = np.zeros(bins, dtype=np.int64)
        self.bin_p = np.zeros(bins)
        self.bin_gt = np.zeros(bins)
        self.mae: list[float] = []

    def add(self, p: np.ndarray, gt: np.ndarray) -> None:
        if p.size == 0:
            return
        self.n += int(p.size)
        self.pos += int(gt.sum())
        self.sq += float(np.sum((p - gt) ** 2))
        pc = np.clip(p, P_CLIP, 1.0 - P_CLIP)
        self.ll += float(-np.sum(gt * np.log(pc) + (1.0 - gt) * np.log1p(-pc)))
        for i, r in enumerate(self.levels):
            d = p >= 1.0 - r
            self.declared[i] += int(d.sum())
            self.unsafe[i] += int((d & (gt == 0)).sum())
        b = np.minimum((np.clip(p, 0.0, 1.0) * self.bins).astype(np.int64), self.bins - 1)
        self.bin_n += np.bincount(b, minlength=self.bins)
        self.bin_p += np.bincount(b, weights=p, minlength=self.bins)
        self.bin_gt += np.bincount(b, weights=gt, minlength=self.bins)
        self.mae.append(float(np.mean(np.abs(p - gt))))

    def risk(self) -> dict:
        out = {}
        for i, r in enumerate(self.levels):
            d, u = int(self.declared[i]), int(self.unsafe[i])
            out[risk_key(r)] = {
                "declared": d / self.n if self.n else None,
                "false_safe": u / d if d else None,
                "declared_cells": d,
                "false_safe_cells": u,
            }
        return out

    def reliability(self) -> dict:
        n = self.bin_n
        return {
            "mean_p": [float(s / c) if c else None for s, c in zip(self.bin_p, n)],
            "observed": [float(s / c) if c else None for s, c in zip(self.bin_gt, n)],
            "count": [int(c) for c in n],
        }


class RiskAccumulator:
    """Pooled Brier, log loss, declared / false-safe shares and reliability
    bins of ``prob`` and ``det`` over the cells it is fed.

    ``transform`` (e.g. a ``trav_calibration`` map) is applied to ``prob``
    before scoring; ``det`` is scored as it comes. ``dependence`` tells a
    :class:`metrics.TravAccumulator` which ``prob`` to feed it (that of the
    map, :func:`metrics.prob_traversability`).
    """

    def __init__(self, levels: tuple[float, ...] = RISK_LEVELS, bins: int = RELIABILITY_BINS,
                 transform=None, dependence: str = "independent") -> None:
        self.levels, self.bins, self.transform = tuple(levels), bins, transform
        self.dependence = dependence
        self.scores = {m: _Scores(self.levels, bins) for m in METHODS}

    def add(self, prob: np.ndarray, det: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> None:
        """Adds the ``valid`` cells of one sample (arrays of one shape)."""
        valid = np.asarray(valid, dtype=bool)
        g = np.asarray(gt, dtype=np.float64)[valid]
        if not np.isin(g, (0.0, 1.0)).all():
            raise ValueError("gt must be 0 or 1 on valid cells")
        if self.transform is not None:
            prob = self.transform(prob)
        for name, pred in (("prob", prob), ("det", det)):
            p = np.asarray(pred, dtype=np.float64)[valid]
            if not np.isfinite(p).all():
                raise ValueError(f"{name} traversability is not finite on valid cells")
            if p.size and (p.min() < 0.0 or p.max() > 1.0):
                raise ValueError(f"{name} traversability outside [0, 1]")
            self.scores[name].add(p, g)

    def result(self) -> dict:
        """``{"cells", "traversable_share", "brier": {prob, det}, "log_loss":
        {prob, det}, "mae": {prob, det} (mean over samples of the per-sample
        MAE, as TravAccumulator's), "risk": {prob|det: {r: {"declared",
        "false_safe", "declared_cells", "false_safe_cells"}}}, "reliability":
        {"bins", "edges", "prob"|"det": {"mean_p", "observed", "count"}}}``."""
        s = self.scores
        n = s["prob"].n

        def per(f):
            return {m: (f(s[m]) if s[m].n else None) for m in METHODS}

        return {
            "cells": n,
            "traversable_share": s["prob"].pos / n if n else None,
            "brier": per(lambda x: x.sq / x.n),
            "log_loss": per(lambda x: x.ll / x.n),
            "mae": per(lambda x: float(np.mean(x.mae))),
            "risk": {m: s[m].risk() for m in METHODS},
            "reliability": {
                "bins": self.bins,
                "edges": [k / self.bins for k in range(self.bins + 1)],
                **{m: s[m].reliability() for m in METHODS},
            },
        }


FLOOR_BAND_M = 0.15
"""A return counts as the floor's when it lies at most this far above the
floor under the sensor (``z <= FLOOR_BAND_M - sensor height`` in ``G``)."""
FLOOR_RETURNS_MIN = 50
"""A scan *saw the floor* with at least this many floor returns."""


def saw_floor(points: np.ndarray, sensor_height_m: float | None) -> bool | None:
    """Whether a scan (``points`` [n, 3] in ``G``, m) holds at least
    :data:`FLOOR_RETURNS_MIN` returns within :data:`FLOOR_BAND_M` of the
    floor ``sensor_height_m`` below the sensor (None where the height is
    unknown). An evaluation diagnostic: the service does not know the floor.
    """
    if sensor_height_m is None or not np.isfinite(sensor_height_m):
        return None
    z = np.asarray(points)[:, 2] if len(points) else np.zeros(0)
    return bool(int(np.count_nonzero(z <= FLOOR_BAND_M - sensor_height_m)) >= FLOOR_RETURNS_MIN)


def _rotation(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion ``[qx, qy, qz, qw]`` (an
    all-zero one is the identity)."""
    x, y, z, w = (float(v) for v in q)
    if x == y == z == w == 0.0:
        return np.eye(3)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def floor_below_view(
    pose: np.ndarray | None, sensor_height_m: float | None, elevation_min_deg: float | None,
    cells_per_side: int, cell_size_m: float,
) -> np.ndarray | None:
    """The *blind disc* of a scan: per cell (``[N, N]``, the grid of
    :mod:`pillars`: centred at the sensor in ``G``, row 0 at the largest x,
    column 0 at the largest y), whether the floor there lies below the
    sensor's lowest beam, so that no return can come from it, nor from
    anything on it lower than the beam at that distance.

    The floor is taken as the plane ``sensor_height_m`` (m) below the sensor;
    a cell centre's direction on it is turned into the sensor's own frame
    with the roll and pitch of ``pose`` (``world_from_sensor``, ``[tx, ty,
    tz, qx, qy, qz, qw]``; ``G`` has its yaw) and is blind where its
    elevation is under ``elevation_min_deg``. None where the pose, the height
    or the sensor's field of view is unknown. An evaluation diagnostic, like
    :func:`saw_floor`.
    """
    if (pose is None or sensor_height_m is None or elevation_min_deg is None
            or not np.isfinite(sensor_height_m) or not np.isfinite(elevation_min_deg)):
        return None
    pose = np.asarray(pose, dtype=np.float64)
    r_ws = _rotation(pose[3:7])
    yaw = math.atan2(r_ws[1, 0], r_ws[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    # G from sensor: the attitude without its yaw (frames.rs level_from_sensor)
    g_from_s = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ r_ws
    half = 0.5 * cells_per_side * cell_size_m
    k = half - (np.arange(cells_per_side) + 0.5) * cell_size_m
    xg, yg = np.meshgrid(k, k, indexing="ij")  # x by row, y by column
    d = np.stack([xg, yg, np.full_like(xg, -float(sensor_height_m))], axis=-1) @ g_from_s
    elevation = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    return elevation < math.radians(float(elevation_min_deg))


class SplitRisk:
    """The calibrated Prob.'s and Det.'s pooled scores on groups of cells:
    one :class:`RiskAccumulator` per group, fed as a
    :class:`metrics.TravAccumulator` sink. Before each sample,
    :meth:`set` gives every group its mask of that sample's cells (a
    boolean ``[H, W]`` or one bool for the whole scan); a cell may be in
    several groups or none. ``samples`` counts, per group, the samples that
    gave it at least one valid cell.
    """

    def __init__(self, groups: tuple[str, ...], transform=None, dependence: str = "independent") -> None:
        self.groups = tuple(groups)
        self.dependence = dependence
        self.acc = {g: RiskAccumulator(transform=transform) for g in self.groups}
        self.samples = dict.fromkeys(self.groups, 0)
        self.masks: dict | None = None

    def set(self, masks: dict) -> None:
        """The next sample's group masks (every group named)."""
        if set(masks) != set(self.groups):
            raise ValueError(f"masks for {sorted(masks)}, groups are {list(self.groups)}")
        self.masks = masks

    def add(self, prob: np.ndarray, det: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> None:
        if self.masks is None:
            raise ValueError("SplitRisk.add before set")
        valid = np.asarray(valid, dtype=bool)
        for g, m in self.masks.items():
            cells = valid & np.broadcast_to(np.asarray(m, dtype=bool), valid.shape)
            if cells.any():
                self.acc[g].add(prob, det, gt, cells)
                self.samples[g] += 1
        self.masks = None

    def result(self) -> dict:
        """Per group ``{"samples", "cells", "traversable_share", "brier":
        {prob, det}, "risk": {r: {"declared", "false_safe", ...}} (prob),
        "risk_det": {...}}``."""
        out = {}
        for g, a in self.acc.items():
            r = a.result()
            out[g] = {"samples": self.samples[g], "cells": r["cells"],
                      "traversable_share": r["traversable_share"], "brier": r["brier"],
                      "risk": r["risk"]["prob"], "risk_det": r["risk"]["det"]}
        return out


def targets(res: dict) -> dict:
    """The issue's targets on one evaluate results.json body: ``{"brier":
    bool | None (Brier prob < det), "false_safe": {r: bool | None}
    (false_safe <= 1.25 r; None where nothing is declared)}``."""
    b = res.get("trav_brier") or {}
    out: dict = {"brier": None, "false_safe": {}}
    if b.get("prob") is not None and b.get("det") is not None:
        out["brier"] = bool(b["prob"] < b["det"])
    risk = res.get("risk") or {}
    for r in RISK_TARGETS:
        fs = (risk.get(risk_key(r)) or {}).get("false_safe")
        out["false_safe"][risk_key(r)] = None if fs is None else bool(fs <= FALSE_SAFE_SLACK * r + 1e-12)
    return out


# --------------------------------------------------------------------------
# the picture

MIN_DRAWN_CELLS = 30
"""Bins with fewer cells are left out of the drawn curves (not of the JSON)."""
_COLOURS = {"prob": (180, 90, 20), "prob_raw": (230, 190, 140), "det": (20, 120, 230)}  # BGR


def _colour(name: str) -> tuple[int, int, int]:
    """A curve's colour: by its first word (``prob``, ``det``), light for a raw one."""
    if "raw" in name:
        return _COLOURS["prob_raw"]
    return _COLOURS.get(name.split()[0] if name else "", (80, 80, 80))


def reliability_png(path: str | Path, curves: dict[str, dict], title: str = "") -> Path:
    """Draws a reliability diagram to ``path`` (PNG, OpenCV): per curve
    (name -> a ``{"mean_p", "observed", "count"}`` of
    :meth:`RiskAccumulator.result`'s ``reliability``) the observed
    traversable share against the mean ``p`` of each non-empty bin, with the
    diagonal (bins with fewer than :data:`MIN_DRAWN_CELLS` cells are not
    drawn); below, the share of cells per bin as bars."""
    import cv2

    w, h = 520, 560
    img = np.full((h, w, 3), 255, np.uint8)
    x0, x1, y0, y1 = 60, w - 20, 40, 400  # the diagram
    hy0, hy1 = 430, h - 40  # the histogram
    font = cv2.FONT_HERSHEY_SIMPLEX

    def px(p: float) -> int:
        return int(round(x0 + p * (x1 - x0)))

    def py(q: float) -> int:
        return int(round(y1 - q * (y1 - y0)))

    grey = (200, 200, 200)
    for t in np.linspace(0, 1, 6):
        cv2.line(img, (px(t), y0), (px(t), y1), (235, 235, 235), 1)
        cv2.line(img, (x0, py(t)), (x1, py(t)), (235, 235, 235), 1)
        cv2.putText(img, f"{t:.1f}", (px(t) - 10, h - 22), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{t:.1f}", (x0 - 32, py(t) + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    cv2.line(img, (px(0), py(0)), (px(1), py(1)), grey, 1, cv2.LINE_AA)
    cv2.rectangle(img, (x0, hy0), (x1, hy1), (0, 0, 0), 1)
    names = list(curves)
    bins = len(next(iter(curves.values()))["count"]) if curves else RELIABILITY_BINS
    slot = (x1 - x0) / bins
    bar = max(2, int(slot / (len(names) + 1)))
    for j, name in enumerate(names):
        c = curves[name]
        col = _colour(name)
        total = sum(c["count"]) or 1
        for k, n in enumerate(c["count"]):
            if n:
                left = int(x0 + k * slot + (slot - bar * len(names)) / 2 + j * bar)
                top = int(round(hy1 - (n / total) * (hy1 - hy0)))
                cv2.rectangle(img, (left, top), (left + bar - 1, hy1), col, -1)
        pts = [(px(m), py(o)) for m, o, n in zip(c["mean_p"], c["observed"], c["count"])
               if m is not None and o is not None and n >= MIN_DRAWN_CELLS]
        for a, b in zip(pts, pts[1:]):
            cv2.line(img, a, b, col, 2, cv2.LINE_AA)
        for p_ in pts:
            cv2.circle(img, p_, 4, col, -1, cv2.LINE_AA)
        cv2.putText(img, name, (x0 + 10, y0 + 20 + 18 * j), font, 0.5, col, 1, cv2.LINE_AA)
    cv2.putText(img, title, (x0, 25), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "observed traversable share", (x1 - 200, y1 - 10), font, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
    cv2.putText(img, "share of cells per bin (same bins)", (x0 + 10, hy0 + 15), font, 0.4, (90, 90, 90), 1,
                cv2.LINE_AA)
    cv2.putText(img, "predicted p", (w // 2 - 40, h - 6), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {path}")
    return path

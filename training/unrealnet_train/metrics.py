"""Evaluation metrics of the paper's "Network Performance" section.

All maps are ``[7, H, W]`` arrays in the feature order of :data:`FEATURES`
and in physical units: terrain, elevation, step, local_rough and rough in
metres, local_slope and slope in radians. Labels use NaN for "no value".

**Cell sets** (per sample and per feature, :func:`cell_sets`):

* ``observed``: the label is valid (``label_mask`` and a finite label for
  that feature) and the input has a point in the cell (``input_observed``);
* ``inpaint``: the label is valid and the input has no point there;
* ``both``: the label is valid.

**RMSE** (:class:`RmseAccumulator`): per feature over all cells of the whole
test set in a set (squared errors summed over samples, then one square
root), and the reported number of a set is the *unweighted mean over the
seven features of the per-feature RMSEs*. The per-feature RMSEs are kept.
Because the features have different units (m and rad) the mean is a plain
average of numbers, as in the paper's table.

**Traversability MAE** (:class:`TravAccumulator`), the paper's protocol
(table prob_trav): per sample a random set of critical values
(:data:`THRESHOLD_RANGES`, uniform; terrain and elevation unused) is drawn
from a seeded generator; the ground truth is 1 where no ground-truth feature
exceeds its critical value and 0 otherwise, on cells where every used label
feature is valid. Prob. is eq. prob_trav2, ``prod_f Phi((c_f - mu_f) /
sigma_f)``; Det. is the Fankhauser/Chilian function exactly as the Rust crate
implements it (``src/core/traversability.rs::deterministic``) on the predicted
means with equal weights. Per sample the MAE over the evaluated cells; the
result is the mean and standard deviation over samples.

**Calibration** (:class:`CalibrationAccumulator`): per feature and pooled
over all features, the fraction of valid cells with ``|y - mu| <= sigma`` and
``<= 2 sigma`` (ideal 0.683 and 0.954 for a Gaussian) and the mean of
``z^2 = ((y - mu) / sigma)^2`` (ideal 1), on each cell set.

**Height bands** (:class:`HeightBandAccumulator`, not in the paper): where
the height error comes from. Each cell with a terrain label is put in a band
by its label terrain relative to the robot's floor (the median label terrain
of the 1 m x 1 m window at the grid centre, under the sensor): ``below``
(more than 0.5 m down: pits, lower levels), ``floor`` (within 0.5 m) or
``above`` (more than 0.5 m up: tops of boxes, walls, platforms). Per method,
cell set and band: the cell count and the terrain and elevation RMSE (m),
and the band's share of the method's terrain squared error.
"""

from __future__ import annotations

import math

import numpy as np

FEATURES: tuple[str, ...] = (
    "terrain",
    "elevation",
    "step",
    "local_slope",
    "local_rough",
    "slope",
    "rough",
)
"""Feature (layer) order of labels, baseline maps and network outputs."""

UNITS: dict[str, str] = {
    "terrain": "m",
    "elevation": "m",
    "step": "m",
    "local_slope": "rad",
    "local_rough": "m",
    "slope": "rad",
    "rough": "m",
}

SETS: tuple[str, ...] = ("observed", "inpaint", "both")
"""Cell sets, in the column order of the paper's table."""

THRESHOLD_RANGES: dict[str, tuple[float, float]] = {
    "step": (0.10, 0.40),  # m
    "local_slope": (0.30, 0.90),  # rad
    "local_rough": (0.02, 0.08),  # m
    "slope": (0.20, 0.60),  # rad
    "rough": (0.03, 0.12),  # m
}
"""Ranges of the uniformly drawn critical values (feature unit) per sample."""

MIN_STDDEV = 1e-6
"""Smallest predicted sigma used (feature unit), as the Rust crate's."""

GAUSSIAN_WITHIN_1SIGMA = math.erf(1.0 / math.sqrt(2.0))  # 0.6827
GAUSSIAN_WITHIN_2SIGMA = math.erf(2.0 / math.sqrt(2.0))  # 0.9545


def _nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


# --------------------------------------------------------------------------
# cell sets


def cell_sets(
    label_mean: np.ndarray, label_mask: np.ndarray, input_observed: np.ndarray
) -> dict[str, np.ndarray]:
    """Boolean ``[7, H, W]`` masks of the cell sets of one sample.

    ``label_mean`` is ``[7, H, W]`` (NaN = no value), ``label_mask`` and
    ``input_observed`` are ``[H, W]`` (nonzero = yes).
    """
    valid = np.isfinite(label_mean) & (np.asarray(label_mask) != 0)[None]
    seen = (np.asarray(input_observed) != 0)[None]
    return {"observed": valid & seen, "inpaint": valid & ~seen, "both": valid}


# --------------------------------------------------------------------------
# RMSE


class RmseAccumulator:
    """Sums squared errors per cell set and feature over a test set."""

    def __init__(self) -> None:
        self.sse = {s: np.zeros(len(FEATURES)) for s in SETS}
        self.count = {s: np.zeros(len(FEATURES), dtype=np.int64) for s in SETS}

    def add(
        self, pred: np.ndarray, label_mean: np.ndarray, sets: dict[str, np.ndarray]
    ) -> None:
        """Adds one sample: ``pred`` and ``label_mean`` ``[7, H, W]``.

        ``pred`` must be finite on every evaluated cell (fill holes first).
        """
        err2 = (pred.astype(np.float64) - label_mean.astype(np.float64)) ** 2
        for s in SETS:
            m = sets[s]
            e = np.where(m, err2, 0.0)
            if not np.isfinite(e).all():
                raise ValueError(
                    f"prediction is not finite on {s} cells; fill holes before scoring"
                )
            self.sse[s] += e.sum(axis=(1, 2))
            self.count[s] += m.sum(axis=(1, 2))

    def add_sums(self, s: str, sse: np.ndarray, count: np.ndarray) -> None:
        """Adds precomputed per-feature squared-error sums and cell counts."""
        self.sse[s] += sse
        self.count[s] += count

    def per_feature(self, s: str) -> np.ndarray:
        """RMSE per feature of set ``s`` (NaN where the set has no cells)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.sse[s] / self.count[s])

    def rmse(self, s: str) -> float:
        """Mean over the features (with cells) of the per-feature RMSEs."""
        r = self.per_feature(s)
        r = r[np.isfinite(r)]
        return float(r.mean()) if r.size else float("nan")

    def result(self) -> dict:
        """``{set: rmse, "per_feature": {set: {feature: rmse}}, "cells": ...}``."""
        out: dict = {s: _nan_to_none(self.rmse(s)) for s in SETS}
        out["per_feature"] = {
            s: {f: _nan_to_none(v) for f, v in zip(FEATURES, self.per_feature(s))}
            for s in SETS
        }
        out["cells"] = {
            s: {f: int(c) for f, c in zip(FEATURES, self.count[s])} for s in SETS
        }
        return out


# --------------------------------------------------------------------------
# traversability


def norm_cdf(z: np.ndarray) -> np.ndarray:
    """Standard normal CDF (Zelen & Severo / A&S 26.2.17, |error| < 1e-7).

    The same approximation as the Rust crate's ``norm_cdf``; NaN propagates.
    """
    z = np.asarray(z, dtype=np.float64)
    a = np.minimum(np.abs(z), 37.0)
    t = 1.0 / (1.0 + 0.2316419 * a)
    poly = t * (
        0.319381530
        + t * (-0.356563782 + t * (1.781477937 + t * (-1.821255978 + t * 1.330274429)))
    )
    q = 0.3989422804014327 * np.exp(-0.5 * a * a) * poly
    return np.where(z >= 0.0, 1.0 - q, np.where(np.isnan(z), np.nan, q))


def draw_thresholds(rng: np.random.Generator) -> np.ndarray:
    """One random set of critical values, ``[7]`` (NaN = feature unused).

    Drawn uniformly from :data:`THRESHOLD_RANGES` in that dict's order.
    """
    crit = np.full(len(FEATURES), np.nan)
    for name, (lo, hi) in THRESHOLD_RANGES.items():
        crit[FEATURES.index(name)] = rng.uniform(lo, hi)
    return crit


def equal_weights(crit: np.ndarray) -> np.ndarray:
    """Deterministic-cost weights: equal over the used features, summing to 1."""
    used = np.isfinite(crit)
    return np.where(used, 1.0 / used.sum(), 0.0)


def gt_traversability(
    label_mean: np.ndarray, label_mask: np.ndarray, crit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth traversability ``[H, W]`` (1 or 0) and its valid cells.

    A cell is traversable when no used label feature exceeds its critical
    value; it is evaluated when every used label feature is valid.
    """
    used = np.flatnonzero(np.isfinite(crit))
    y = label_mean[used]
    c = crit[used][:, None, None]
    valid = np.isfinite(y).all(axis=0) & (np.asarray(label_mask) != 0)
    with np.errstate(invalid="ignore"):
        trav = (~(y > c).any(axis=0)).astype(np.float64)
    return trav, valid


def prob_traversability(
    mean: np.ndarray, stddev: np.ndarray, crit: np.ndarray
) -> np.ndarray:
    """Eq. prob_trav2: ``prod_f Phi((c_f - mu_f) / sigma_f)``, ``[H, W]``.

    Sigmas below :data:`MIN_STDDEV` are raised to it (as in Rust).
    """
    p = np.ones(mean.shape[1:], dtype=np.float64)
    for f in np.flatnonzero(np.isfinite(crit)):
        sigma = np.maximum(stddev[f].astype(np.float64), MIN_STDDEV)
        p = p * norm_cdf((crit[f] - mean[f].astype(np.float64)) / sigma)
    return p


def det_traversability(
    mean: np.ndarray, crit: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """Fankhauser/Chilian traversability ``[H, W]`` as the Rust crate has it.

    ``1 - sum_f w_f max(mu_f, 0) / c_f`` clamped to ``[0, 1]``, and 0 where
    any used ``mu_f >= c_f``; NaN where a used mean is NaN.
    """
    cost = np.zeros(mean.shape[1:], dtype=np.float64)
    blocked = np.zeros(mean.shape[1:], dtype=bool)
    for f in np.flatnonzero(np.isfinite(crit)):
        m = mean[f].astype(np.float64)
        with np.errstate(invalid="ignore"):
            blocked |= m >= crit[f]
        cost += weights[f] * np.maximum(m, 0.0) / crit[f]  # NaN propagates
    return np.where(np.isnan(cost), np.nan, np.where(blocked, 0.0, np.clip(1.0 - cost, 0.0, 1.0)))


class TravAccumulator:
    """Per-sample traversability MAE of Prob. and Det. (mean, std over samples).

    Thresholds come from ``np.random.default_rng(seed)``, one draw per added
    sample in the order the samples are added.
    """

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.mae: dict[str, list[float]] = {"prob": [], "det": []}
        self.skipped = 0

    def add(
        self,
        mean: np.ndarray,
        stddev: np.ndarray,
        label_mean: np.ndarray,
        label_mask: np.ndarray,
    ) -> None:
        """Adds one sample (always draws its thresholds, even if skipped)."""
        crit = draw_thresholds(self.rng)
        gt, valid = gt_traversability(label_mean, label_mask, crit)
        if not valid.any():
            self.skipped += 1
            return
        prob = prob_traversability(mean, stddev, crit)
        det = det_traversability(mean, crit, equal_weights(crit))
        for name, pred in (("prob", prob), ("det", det)):
            err = np.abs(pred[valid] - gt[valid])
            if not np.isfinite(err).all():
                raise ValueError(f"{name} traversability is not finite on valid cells")
            self.mae[name].append(float(err.mean()))

    def result(self) -> dict:
        """``{"mean": {prob, det}, "std": {prob, det}, "samples", "skipped"}``."""
        mean = {k: _nan_to_none(float(np.mean(v))) if v else None for k, v in self.mae.items()}
        std = {k: _nan_to_none(float(np.std(v))) if v else None for k, v in self.mae.items()}
        return {
            "mean": mean,
            "std": std,
            "samples": len(self.mae["prob"]),
            "skipped": self.skipped,
        }


# --------------------------------------------------------------------------
# calibration


class CalibrationAccumulator:
    """Coverage of the 1- and 2-sigma intervals and mean z^2, per set and feature."""

    def __init__(self) -> None:
        shape = len(FEATURES)
        self.n = {s: np.zeros(shape, dtype=np.int64) for s in SETS}
        self.in1 = {s: np.zeros(shape, dtype=np.int64) for s in SETS}
        self.in2 = {s: np.zeros(shape, dtype=np.int64) for s in SETS}
        self.z2 = {s: np.zeros(shape) for s in SETS}

    def add(
        self,
        mean: np.ndarray,
        stddev: np.ndarray,
        label_mean: np.ndarray,
        sets: dict[str, np.ndarray],
    ) -> None:
        """Adds one sample; all arrays ``[7, H, W]``, sigma floored at MIN_STDDEV."""
        sigma = np.maximum(stddev.astype(np.float64), MIN_STDDEV)
        with np.errstate(invalid="ignore"):
            z = np.abs(label_mean.astype(np.float64) - mean) / sigma
        for s in SETS:
            m = sets[s]
            zm = np.where(m, z, 0.0)
            if not np.isfinite(zm).all():
                raise ValueError(f"predicted mean/stddev not finite on {s} cells")
            self.n[s] += m.sum(axis=(1, 2))
            self.in1[s] += (m & (z <= 1.0)).sum(axis=(1, 2))
            self.in2[s] += (m & (z <= 2.0)).sum(axis=(1, 2))
            self.z2[s] += (zm**2).sum(axis=(1, 2))

    @staticmethod
    def _stats(n: int, in1: int, in2: int, z2: float) -> dict:
        if n == 0:
            return {"within_1sigma": None, "within_2sigma": None, "mean_z2": None, "cells": 0}
        return {
            "within_1sigma": in1 / n,
            "within_2sigma": in2 / n,
            "mean_z2": _nan_to_none(z2 / n),
            "cells": int(n),
        }

    def result(self) -> dict:
        """Per set: pooled stats over all features plus ``per_feature``; ``ideal``."""
        out: dict = {}
        for s in SETS:
            d = self._stats(
                int(self.n[s].sum()), int(self.in1[s].sum()), int(self.in2[s].sum()),
                float(self.z2[s].sum()),
            )
            d["per_feature"] = {
                f: self._stats(int(self.n[s][i]), int(self.in1[s][i]), int(self.in2[s][i]),
                               float(self.z2[s][i]))
                for i, f in enumerate(FEATURES)
            }
            out[s] = d
        out["ideal"] = {
            "within_1sigma": GAUSSIAN_WITHIN_1SIGMA,
            "within_2sigma": GAUSSIAN_WITHIN_2SIGMA,
            "mean_z2": 1.0,
        }
        return out


# --------------------------------------------------------------------------
# height bands

HEIGHT_BANDS: tuple[tuple[str, float, float], ...] = (
    ("below", -math.inf, -0.5),
    ("floor", -0.5, 0.5),
    ("above", 0.5, math.inf),
)
"""Bands of label terrain relative to the robot's floor (m): [lo, hi)."""

FLOOR_WINDOW_CELLS = 20
"""Side of the window at the grid centre whose median label terrain is the
robot's floor (20 cells of 5 cm: 1 m)."""


def floor_height(label_mean: np.ndarray, label_mask: np.ndarray) -> float | None:
    """Median label terrain (m, frame G) of the central window, or None where
    no cell of the window has a terrain label."""
    _, h, w = label_mean.shape
    r0, c0 = (h - FLOOR_WINDOW_CELLS) // 2, (w - FLOOR_WINDOW_CELLS) // 2
    win = label_mean[0, r0 : r0 + FLOOR_WINDOW_CELLS, c0 : c0 + FLOOR_WINDOW_CELLS]
    ok = np.isfinite(win) & (np.asarray(label_mask)[r0 : r0 + FLOOR_WINDOW_CELLS, c0 : c0 + FLOOR_WINDOW_CELLS] != 0)
    return float(np.median(win[ok])) if ok.any() else None


class HeightBandAccumulator:
    """Terrain and elevation squared errors per method, cell set and height band."""

    HEIGHTS = (FEATURES.index("terrain"), FEATURES.index("elevation"))

    def __init__(self) -> None:
        nb = len(HEIGHT_BANDS)
        self.sse: dict[str, dict[str, np.ndarray]] = {}
        self.count: dict[str, dict[str, np.ndarray]] = {}
        self.shape = (nb, len(self.HEIGHTS))
        self.samples = 0
        self.skipped = 0

    def bands(self, label_mean: np.ndarray, label_mask: np.ndarray) -> np.ndarray | None:
        """``[H, W]`` band index per cell (-1: no terrain label), None when the
        sample has no floor (no label under the sensor); counts samples."""
        floor = floor_height(label_mean, label_mask)
        if floor is None:
            self.skipped += 1
            return None
        self.samples += 1
        rel = label_mean[0].astype(np.float64) - floor
        out = np.full(rel.shape, -1, dtype=np.int8)
        for i, (_, lo, hi) in enumerate(HEIGHT_BANDS):
            out[(rel >= lo) & (rel < hi)] = i
        return out

    def add(self, method: str, pred: np.ndarray, label_mean: np.ndarray, band: np.ndarray,
            sets: dict[str, np.ndarray]) -> None:
        """Adds one sample of ``method``: ``pred``, ``label_mean`` ``[7, H, W]``,
        ``band`` from :meth:`bands` of the same sample."""
        sse = self.sse.setdefault(method, {s: np.zeros(self.shape) for s in SETS})
        cnt = self.count.setdefault(method, {s: np.zeros(self.shape, dtype=np.int64) for s in SETS})
        nb = len(HEIGHT_BANDS)
        for j, f in enumerate(self.HEIGHTS):
            err2 = (pred[f].astype(np.float64) - label_mean[f].astype(np.float64)) ** 2
            for s in SETS:
                k = sets[s][f] & (band >= 0)
                e = err2[k]
                if not np.isfinite(e).all():
                    raise ValueError(f"{method} prediction is not finite on {s} cells")
                sse[s][:, j] += np.bincount(band[k], weights=e, minlength=nb)
                cnt[s][:, j] += np.bincount(band[k], minlength=nb)

    def result(self) -> dict:
        """``{"bands", "floor_window_m", "samples", "skipped_samples", "methods":
        {method: {set: {band: {"cells", "terrain", "elevation", "terrain_sse_share"}}}}}``."""
        methods: dict = {}
        for method, sse in self.sse.items():
            cnt = self.count[method]
            methods[method] = {}
            for s in SETS:
                total = sse[s][:, 0].sum()
                d = {}
                for i, (name, _, _) in enumerate(HEIGHT_BANDS):
                    n = cnt[s][i]
                    d[name] = {
                        "cells": int(n[0]),
                        "terrain": _nan_to_none(math.sqrt(sse[s][i, 0] / n[0])) if n[0] else None,
                        "elevation": _nan_to_none(math.sqrt(sse[s][i, 1] / n[1])) if n[1] else None,
                        "terrain_sse_share": float(sse[s][i, 0] / total) if total > 0 else None,
                    }
                methods[method][s] = d
        return {
            "bands": {name: [None if math.isinf(lo) else lo, None if math.isinf(hi) else hi]
                      for name, lo, hi in HEIGHT_BANDS},
            "floor_window_m": FLOOR_WINDOW_CELLS * 0.05,
            "samples": self.samples,
            "skipped_samples": self.skipped,
            "methods": methods,
        }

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
implements it (``crates/unrealnet-core/src/traversability.rs::deterministic``) on the predicted
means with equal weights. Per sample the MAE over the evaluated cells; the
result is the mean and standard deviation over samples. The same cells,
pooled, give the risk scores of :mod:`unrealnet_train.risk` (Brier, log
loss, false-safe share at risk r, reliability).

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

**Invalid values** (:func:`invalid_masks`, :class:`InvalidAccumulator`):
counts and shares, over every grid cell of every sample, of predicted
values no map can hold: step < 0, elevation < terrain (under
``elevation``), local_slope / slope outside [0, pi/2], local_rough / rough
< 0, a non-finite mean, a stddev <= 0 or non-finite.

**Lattice artefact** (:func:`lattice_artifact`, :class:`LatticeAccumulator`):
on the label's flat-floor cells (:func:`flat_floor_mask`), the predicted
terrain minus a least-squares plane: its 1-99 percentile span (the headline,
target < 2 cm), peak-to-peak, RMS, and the share of its 2-D spectral power at
periods of 2, 4 and 8 cells; median and max over samples.

**Sensor breakdown** (:func:`sensor_height_band`, :class:`GroupRmseAccumulator`):
RMSE per band of the sensor's height above the terrain and per sensor model.

**Fused coverage** (:func:`kalman_update`, :class:`FusedCalibrationAccumulator`):
calibration of the net's predictions of nearby samples fused with the Rust
service's per-cell Kalman update.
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

DEPENDENCES: tuple[str, ...] = ("independent", "comonotone")
"""How :func:`prob_traversability` may combine the features' CDFs (the first,
the paper's product, is the default)."""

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
    mean: np.ndarray, stddev: np.ndarray, crit: np.ndarray, dependence: str = "independent"
) -> np.ndarray:
    """Eq. prob_trav, the probability that every used feature is below its
    critical value, ``[H, W]``: for ``dependence="independent"`` eq.
    prob_trav2, ``prod_f Phi((c_f - mu_f) / sigma_f)``; for
    ``"comonotone"`` (features that exceed together, the Frechet upper
    bound) ``min_f`` of the same factors, as Rust's
    ``traversability::probabilistic_with``.

    Sigmas below :data:`MIN_STDDEV` are raised to it (as in Rust).
    """
    if dependence not in DEPENDENCES:
        raise ValueError(f"dependence must be one of {DEPENDENCES}, got {dependence!r}")
    p = np.ones(mean.shape[1:], dtype=np.float64)
    for f in np.flatnonzero(np.isfinite(crit)):
        sigma = np.maximum(stddev[f].astype(np.float64), MIN_STDDEV)
        phi = norm_cdf((crit[f] - mean[f].astype(np.float64)) / sigma)
        p = p * phi if dependence == "independent" else np.minimum(p, phi)  # NaN propagates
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
    sample in the order the samples are added. Each of ``sinks`` (e.g.
    :class:`unrealnet_train.risk.RiskAccumulator`) gets ``sink.add(prob,
    det, gt, valid)`` of every sample with valid cells, after the MAE, its
    ``prob`` computed with the sink's ``dependence`` attribute (default
    ``"independent"``; the MAE is of that, the paper's eq. prob_trav2).
    """

    def __init__(self, seed: int, sinks=()) -> None:
        self.rng = np.random.default_rng(seed)
        self.mae: dict[str, list[float]] = {"prob": [], "det": []}
        self.skipped = 0
        self.sinks = list(sinks)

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
        probs = {"independent": prob}
        for sink in self.sinks:
            dep = getattr(sink, "dependence", "independent")
            if dep not in probs:
                probs[dep] = prob_traversability(mean, stddev, crit, dep)
            sink.add(probs[dep], det, gt, valid)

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


# --------------------------------------------------------------------------
# invalid values

SLOPE_MAX_RAD = math.pi / 2
"""Largest valid slope (rad); slopes live in ``[0, pi/2]``."""

ANGLE_TOL_RAD = 1e-6
"""Slack above :data:`SLOPE_MAX_RAD`: ``float32(pi/2)`` is 4e-8 above pi/2,
so a net clamping at pi/2 in float32 is not counted."""

INVALID_RULES: dict[str, str] = {
    "terrain": "none (only non-finite values)",
    "elevation": "elevation < terrain",
    "step": "step < 0",
    "local_slope": "outside [0, pi/2]",
    "local_rough": "local_rough < 0",
    "slope": "outside [0, pi/2]",
    "rough": "rough < 0",
}
"""The range rule of each feature, as :func:`invalid_masks` checks it."""

INVALID_CHECKS: tuple[str, ...] = ("range", "nonfinite_mean", "bad_stddev", "any")


def invalid_masks(mean: np.ndarray, stddev: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Cells of a prediction that no valid map can hold, ``{check: [7, H, W] bool}``.

    * ``range``: the feature's rule in :data:`INVALID_RULES` is broken
      (elevation below terrain is counted under ``elevation``; a NaN compares
      false, it is counted by ``nonfinite_mean`` instead);
    * ``nonfinite_mean``: the mean is NaN or infinite;
    * ``bad_stddev``: the stddev is ``<= 0`` or non-finite (all False without
      ``stddev``);
    * ``any``: any of the three.

    Comparisons are strict (a step of exactly 0 is valid) except the slope's
    upper bound, which has :data:`ANGLE_TOL_RAD` of slack.
    """
    m = np.asarray(mean, dtype=np.float64)
    i = FEATURES.index
    rng = np.zeros(m.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        rng[i("elevation")] = m[i("elevation")] < m[i("terrain")]
        rng[i("step")] = m[i("step")] < 0.0
        for f in ("local_slope", "slope"):
            rng[i(f)] = (m[i(f)] < 0.0) | (m[i(f)] > SLOPE_MAX_RAD + ANGLE_TOL_RAD)
        for f in ("local_rough", "rough"):
            rng[i(f)] = m[i(f)] < 0.0
    nonfinite = ~np.isfinite(m)
    if stddev is None:
        bad = np.zeros(m.shape, dtype=bool)
    else:
        s = np.asarray(stddev, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            bad = ~(np.isfinite(s) & (s > 0.0))
    return {"range": rng, "nonfinite_mean": nonfinite, "bad_stddev": bad,
            "any": rng | nonfinite | bad}


class InvalidAccumulator:
    """Counts of invalid predicted values (:func:`invalid_masks`) over every
    grid cell of every sample (labelled or not), per feature and check."""

    def __init__(self) -> None:
        self.counts = {c: np.zeros(len(FEATURES), dtype=np.int64) for c in INVALID_CHECKS}
        self.any_cell = 0
        self.cells = 0
        self.samples = 0

    def add(self, mean: np.ndarray, stddev: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Adds one sample; returns its masks."""
        masks = invalid_masks(mean, stddev)
        for c in INVALID_CHECKS:
            self.counts[c] += masks[c].sum(axis=(1, 2))
        self.any_cell += int(masks["any"].any(axis=0).sum())
        self.cells += int(np.prod(mean.shape[1:]))
        self.samples += 1
        return masks

    def result(self) -> dict:
        """``{"samples", "cells" (per feature), "rules", "per_feature": {feature:
        {check: {"count", "share"}}}, "any_cell": {"count", "share"}}``; shares
        of all grid cells, ``any_cell`` counts cells with any feature invalid."""

        def cs(n: int) -> dict:
            return {"count": int(n), "share": (n / self.cells) if self.cells else None}

        return {
            "samples": self.samples,
            "cells": self.cells,
            "rules": dict(INVALID_RULES),
            "per_feature": {
                f: {c: cs(int(self.counts[c][k])) for c in INVALID_CHECKS}
                for k, f in enumerate(FEATURES)
            },
            "any_cell": cs(self.any_cell),
        }


# --------------------------------------------------------------------------
# lattice (checkerboard) artefact on flat floors

FLAT_MAX_SLOPE_RAD = 0.05
FLAT_MAX_STEP_M = 0.02
FLAT_MAX_ROUGH_M = 0.01
LATTICE_PERIODS: tuple[int, ...] = (2, 4, 8)
"""Periods (cells) whose spectral power :func:`lattice_artifact` measures."""
LATTICE_MIN_CELLS = 64
"""Fewest flat cells for a sample to be measured."""
LATTICE_MIN_SIDE = 16
"""Smallest side (cells) of the flat region's bounding box for a spectrum."""
LATTICE_TARGET_M = 0.02
"""Issue 14's target: flat-floor terrain peak-to-peak under 2 cm."""
LATTICE_MIN_RMS_M = 1e-6
"""Residuals with a smaller RMS (m) have no spectrum worth the name: shares 0."""
LATTICE_STATS: tuple[str, ...] = ("span_p1_p99", "ptp", "rms", "spectral_share", "band_rms_m") + tuple(
    f"share_period_{p}" for p in LATTICE_PERIODS
)


def flat_floor_mask(
    label_mean: np.ndarray,
    label_mask: np.ndarray,
    max_slope_rad: float = FLAT_MAX_SLOPE_RAD,
    max_step_m: float = FLAT_MAX_STEP_M,
    max_rough_m: float = FLAT_MAX_ROUGH_M,
) -> np.ndarray:
    """``[H, W]`` cells whose label is a flat floor: labelled, with a finite
    terrain, slope and local_slope below ``max_slope_rad``, step below
    ``max_step_m`` and rough and local_rough below ``max_rough_m``."""
    y = np.asarray(label_mean, dtype=np.float64)
    i = FEATURES.index
    with np.errstate(invalid="ignore"):
        ok = (np.asarray(label_mask) != 0) & np.isfinite(y[i("terrain")])
        ok &= (np.abs(y[i("slope")]) < max_slope_rad) & (np.abs(y[i("local_slope")]) < max_slope_rad)
        ok &= np.abs(y[i("step")]) < max_step_m
        ok &= (np.abs(y[i("rough")]) < max_rough_m) & (np.abs(y[i("local_rough")]) < max_rough_m)
    return ok


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of ``mask`` (``[H, W]`` bool)."""
    import cv2

    m = np.ascontiguousarray(np.asarray(mask, dtype=np.uint8))
    if not m.any():
        return m.astype(bool)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=4)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return lab == best


def detrend_plane(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``values`` (``[H, W]``) minus the least-squares plane ``a + b r + c col``
    fitted over ``mask``; NaN outside ``mask``."""
    r, c = np.nonzero(mask)
    v = np.asarray(values, dtype=np.float64)[r, c]
    a = np.column_stack([np.ones_like(v), r, c]).astype(np.float64)
    coef, *_ = np.linalg.lstsq(a, v, rcond=None)
    out = np.full(np.shape(values), np.nan)
    out[r, c] = v - a @ coef
    return out


def lattice_bands(shape: tuple[int, int], periods=LATTICE_PERIODS, bins: int = 1) -> dict:
    """FFT-bin masks (``np.fft.fft2`` layout) within ``bins`` bins of the
    frequency ``1/p`` (cycles/cell) along rows or along columns, per period
    ``p``, and their union (key ``"all"``); the DC bin is in none."""
    fr = np.abs(np.fft.fftfreq(shape[0]))[:, None]
    fc = np.abs(np.fft.fftfreq(shape[1]))[None, :]
    eps = 1e-9
    out = {}
    for p in periods:
        f0 = 1.0 / p
        band = (np.abs(fr - f0) <= bins / shape[0] + eps) | (np.abs(fc - f0) <= bins / shape[1] + eps)
        band[0, 0] = False
        out[p] = band
    out["all"] = np.logical_or.reduce([out[p] for p in periods])
    return out


def lattice_artifact(
    terrain: np.ndarray,
    mask: np.ndarray,
    min_cells: int = LATTICE_MIN_CELLS,
    connected: bool = True,
    periods=LATTICE_PERIODS,
) -> dict | None:
    """Lattice / checkerboard artefact of one predicted terrain map over the
    cells ``mask`` (``[H, W]`` bool; e.g. :func:`flat_floor_mask`, or on a
    real frame any mask of cells known to be a flat floor).

    With ``connected`` only the largest 4-connected region of ``mask`` is
    used (a floor and a flat box top are two regions at two heights). A
    least-squares plane is fitted to ``terrain`` over those cells and
    removed; of the residual (m):

    * ``span_p1_p99``: 99th minus 1st percentile. **The headline**: the
      issue's "peak-to-peak under 2 cm" (:data:`LATTICE_TARGET_M`) is judged
      on it, as a single outlier cell cannot move it;
    * ``ptp``: max minus min (one spike shows here);
    * ``rms``: root mean square.

    Spectrum: the residual is zero-filled outside the region and cut to the
    region's bounding box (no window); ``spectral_share`` is the share of the
    2-D power (``|fft2|^2``, DC excluded) in the bins within one bin of 1/2,
    1/4 or 1/8 cycles/cell along rows or columns (:func:`lattice_bands`),
    ``share_period_P`` the same for one period. Zero-filling keeps the
    geometry simple; the fill scales the total and the band power alike, so
    shares need no normalisation by the kept fraction (the mask's edge leaks
    a little power into neighbouring bins, which the ±1 bin absorbs for
    blob-like regions). ``chance_share`` is the bands' share of the non-DC
    bins: what white noise would give. The spectrum is None when the box has
    a side under :data:`LATTICE_MIN_SIDE` cells; the shares are 0 when the
    residual's RMS is under :data:`LATTICE_MIN_RMS_M` (a plane up to rounding).

    Returns None when fewer than ``min_cells`` cells remain or a terrain
    value there is not finite (invalid values are counted elsewhere).
    """
    m = np.asarray(mask, dtype=bool)
    if connected:
        m = largest_component(m)
    t = np.asarray(terrain, dtype=np.float64)
    if m.sum() < max(min_cells, 3) or not np.isfinite(t[m]).all():
        return None
    res = detrend_plane(t, m)
    v = res[m]
    p1, p99 = np.percentile(v, [1.0, 99.0])
    out: dict = {
        "cells": int(m.sum()),
        "ptp": float(v.max() - v.min()),
        "span_p1_p99": float(p99 - p1),
        "rms": float(np.sqrt(np.mean(v**2))),
        "spectral_share": None,
        "band_rms_m": None,
        "chance_share": None,
    }
    for p in periods:
        out[f"share_period_{p}"] = None
    rows, cols = np.nonzero(m)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    if min(r1 - r0, c1 - c0) >= LATTICE_MIN_SIDE:
        x = np.where(m, res, 0.0)[r0:r1, c0:c1]
        power = np.abs(np.fft.fft2(x)) ** 2
        power[0, 0] = 0.0
        total = power.sum()
        bands = lattice_bands(x.shape, periods)
        out["chance_share"] = float(bands["all"].sum() / (x.size - 1))
        if total > 0 and out["rms"] >= LATTICE_MIN_RMS_M:
            out["spectral_share"] = float(power[bands["all"]].sum() / total)
            # the RMS amplitude (m) of the residual's part at those periods
            # alone: what a lattice adds, apart from smooth shape errors
            out["band_rms_m"] = out["rms"] * math.sqrt(out["spectral_share"])
            for p in periods:
                out[f"share_period_{p}"] = float(power[bands[p]].sum() / total)
        else:  # a plane up to rounding: no power worth the name
            out["spectral_share"] = 0.0
            out["band_rms_m"] = 0.0
            for p in periods:
                out[f"share_period_{p}"] = 0.0
    return out


def _median_max(values: list) -> dict:
    v = [x for x in values if x is not None]
    if not v:
        return {"median": None, "max": None}
    return {"median": float(np.median(v)), "max": float(np.max(v))}


class LatticeAccumulator:
    """Per-sample :func:`lattice_artifact` of the predicted terrain on the
    label's flat-floor cells, summarised as median and max over samples.

    With ``label_terrain`` the label's own residual is measured on the same
    cells (``label``): a floor that is not flat in the ground truth shows
    there, not as a lattice.
    """

    def __init__(self) -> None:
        self.per: list[dict] = []
        self.label: list[dict] = []
        self.skipped = 0

    def add(self, terrain: np.ndarray, mask: np.ndarray,
            label_terrain: np.ndarray | None = None) -> dict | None:
        m = largest_component(mask)
        r = lattice_artifact(terrain, m, connected=False)
        if r is None:
            self.skipped += 1
            return None
        self.per.append(r)
        if label_terrain is not None:
            lr = lattice_artifact(label_terrain, m, connected=False)
            if lr is not None:
                self.label.append(lr)
        return r

    def result(self) -> dict:
        """``{"samples", "skipped_samples", "headline", "target_m",
        "under_target" (share of samples with span_p1_p99 < target),
        "thresholds", "periods", "stats": {stat: {"median", "max"}},
        "chance_share", "cells": {"median", "max"}, "label": {"span_p1_p99",
        "ptp", "rms"}}``."""
        spans = [r["span_p1_p99"] for r in self.per]
        return {
            "samples": len(self.per),
            "skipped_samples": self.skipped,
            "headline": "span_p1_p99",
            "target_m": LATTICE_TARGET_M,
            "under_target": (float(np.mean([s < LATTICE_TARGET_M for s in spans]))
                             if spans else None),
            "thresholds": {"max_slope_rad": FLAT_MAX_SLOPE_RAD, "max_step_m": FLAT_MAX_STEP_M,
                           "max_rough_m": FLAT_MAX_ROUGH_M, "min_cells": LATTICE_MIN_CELLS,
                           "min_side_cells": LATTICE_MIN_SIDE},
            "periods": list(LATTICE_PERIODS),
            "stats": {k: _median_max([r[k] for r in self.per]) for k in LATTICE_STATS},
            "chance_share": _median_max([r["chance_share"] for r in self.per])["median"],
            "cells": _median_max([r["cells"] for r in self.per]),
            "label": {k: _median_max([r[k] for r in self.label])
                      for k in ("span_p1_p99", "ptp", "rms")},
        }


# --------------------------------------------------------------------------
# breakdown by sensor height and sensor

SENSOR_HEIGHT_BANDS: tuple[tuple[str, float, float], ...] = (
    ("0.3-0.6", 0.3, 0.6),
    ("0.6-1.0", 0.6, 1.0),
    ("1.0-1.5", 1.0, 1.5),
    ("1.5-2.0", 1.5, 2.0),
)
"""Bands of the sensor's height above the terrain (m): ``[lo, hi)``, the last
one closed (datagen draws heights in [0.3, 2.0])."""

SENSOR_HEIGHT_OTHER = ("<0.3", ">2.0", "unknown")
"""The groups of heights outside the bands and of samples without a height."""


def sensor_height_band(height_m: float | None) -> str:
    """The band name of a sensor height (m), ``"<0.3"`` / ``">2.0"`` outside
    them, ``"unknown"`` for None or NaN."""
    if height_m is None or not math.isfinite(height_m):
        return "unknown"
    for name, lo, hi in SENSOR_HEIGHT_BANDS:
        last = name == SENSOR_HEIGHT_BANDS[-1][0]
        if lo <= height_m < hi or (last and height_m == hi):
            return name
    return SENSOR_HEIGHT_OTHER[0] if height_m < SENSOR_HEIGHT_BANDS[0][1] else SENSOR_HEIGHT_OTHER[1]


def label_sensor_height(label_mean: np.ndarray, label_mask: np.ndarray) -> float | None:
    """The sensor's height above the label terrain under it (m): minus the
    median label terrain of the grid's centre cell (the 2 x 2 cells around
    the centre of an even grid), over those that are labelled; None if none
    is. Labels' heights are relative to the sensor, so no pose is needed."""
    _, h, w = label_mean.shape
    rs = slice((h - 1) // 2, h // 2 + 1)
    cs = slice((w - 1) // 2, w // 2 + 1)
    t = np.asarray(label_mean[0, rs, cs], dtype=np.float64)
    ok = np.isfinite(t) & (np.asarray(label_mask)[rs, cs] != 0)
    return float(-np.median(t[ok])) if ok.any() else None


class GroupRmseAccumulator:
    """RMSE (as :class:`RmseAccumulator`) per group of samples and method."""

    def __init__(self, order: tuple[str, ...] = ()) -> None:
        self.order = order
        self.acc: dict[str, dict[str, RmseAccumulator]] = {}
        self.samples: dict[str, int] = {}

    def add(self, group: str, preds: dict[str, np.ndarray], label_mean: np.ndarray,
            sets: dict[str, np.ndarray]) -> None:
        """Adds one sample of ``group``: ``preds`` maps method -> ``[7, H, W]``."""
        g = self.acc.setdefault(group, {})
        self.samples[group] = self.samples.get(group, 0) + 1
        for method, pred in preds.items():
            g.setdefault(method, RmseAccumulator()).add(pred, label_mean, sets)

    def result(self) -> dict:
        """``{group: {"samples", "methods": {method: RmseAccumulator.result()}}}``,
        groups in ``order`` first, then sorted."""
        keys = [k for k in self.order if k in self.acc] + sorted(k for k in self.acc if k not in self.order)
        return {
            k: {"samples": self.samples[k], "methods": {m: a.result() for m, a in self.acc[k].items()}}
            for k in keys
        }

"""The model's monotone calibration of the traversability probability
(metadata ``trav_calibration``): parsed, applied and fitted. Numpy and
:data:`metrics.DEPENDENCES` only: :mod:`trav_calibrate` fits a map and writes it into a model,
:mod:`evaluate` applies it.

**Format** (in the ONNX model's ``unrealnet`` metadata JSON, beside
``sigma_scale``)::

    "trav_calibration": {"x": [x0, ..., xK-1], "y": [y0, ..., yK-1],
                         "method": "isotonic", "fitted_on": "<data>", "cells": N,
                         "dependence": "comonotone", "lowers_only": true}

* ``x``, ``y``: lists of 2 to 32 finite numbers of equal length (the knots);
  ``x`` strictly increasing with ``x[0] == 0`` and ``x[-1] == 1`` exactly;
  ``y`` non-decreasing, each in ``[0, 1]``;
* ``method``: ``"isotonic"`` (the only one known);
* ``fitted_on``: a non-empty string describing the calibration data;
* ``cells``: an integer >= 1, the number of cells the map was fitted on;
* ``dependence`` (optional, default ``"independent"``): how the features'
  probabilities combine into the ``p`` the map was fitted on and is applied
  to, one of :data:`DEPENDENCES` (see
  :func:`unrealnet_train.metrics.prob_traversability`);
* ``lowers_only`` (optional, default false): the fit was asked never to
  raise a probability, and then ``y[i] <= x[i]`` holds at every knot (so
  ``q <= p`` everywhere, the segments being linear);
* other keys are ignored; JSON null (or no key) means no calibration.

**Applied** (:func:`apply`) to the probability ``p`` (``prod_f Phi((c_f -
mu_f) / sigma_f)`` for ``independent``, ``min_f`` of the same for
``comonotone``) that the service computes with the ``sigma_scale``-scaled sigma
(the map was fitted on that ``p``, so it must be refitted when the scales
change), as the service has it: a float32. ``p`` is rounded to float32
(Python computes it in float64), widened to float64 and clamped to
``[0, 1]``; then, in float64 with the knots as parsed from JSON (float64),
with ``i`` the segment ``x[i] <= p <= x[i+1]`` (the first such ``i``),
``q = y[i] + (y[i+1] - y[i]) * (p - x[i]) / (x[i+1] - x[i])``; a NaN ``p``
stays NaN. This is ``numpy.interp(clip(float64(float32(p)), 0, 1), x, y)``;
``q`` is monotone in ``p`` and lies in ``[y[0], y[-1]]``. (Near 1 the
float32 grid is 6e-8 wide, and most cells sit there: the fit rounds ``p``
the same way, so it sees the values the service will map.)

**Fitted** (:func:`fit`) by isotonic regression of the ground truth (0/1)
on ``p`` rounded to float32 (:func:`pav`, pool-adjacent-violators, squared
error), whose blocks of constant value become knots at the blocks' mean
``p`` (plus ``(0, y_first)`` and ``(1, y_last)``); :func:`reduce_knots`
then drops, one at a time, the interior knot whose removal adds the least
cell-weighted squared error against the blocks' values until at most
``max_knots`` (32) remain. Kept knots are a subset of a non-decreasing set,
so the map stays monotone.
"""

from __future__ import annotations

import math

import numpy as np

from .metrics import DEPENDENCES

METADATA_KEY = "trav_calibration"
"""Key of the map in the model's ``unrealnet`` metadata."""
METHOD = "isotonic"
MAX_KNOTS = 32
MIN_KNOTS = 2
MAX_BLOCKS = 4096
"""More PAV blocks than this are first pooled into this many groups of
(about) equal cell count before the knot reduction (a block-wise O(B^2) step)."""


# --------------------------------------------------------------------------
# parse / apply


def _number(v, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{field} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{field} = {v} is not finite")
    return v


def parse(value) -> dict | None:
    """The validated map from a model's metadata (None stays None):
    ``{"x": [...], "y": [...], "method", "fitted_on", "cells"}`` with the
    numbers as floats. Raises ValueError naming the offending field."""
    k = METADATA_KEY
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"{k} must be an object {{x, y, method, fitted_on, cells}}, got {type(value).__name__}")
    for field in ("x", "y", "method", "fitted_on", "cells"):
        if field not in value:
            raise ValueError(f"{k}.{field} is missing")
    if value["method"] != METHOD:
        raise ValueError(f"{k}.method must be {METHOD!r}, got {value['method']!r}")
    if not isinstance(value["fitted_on"], str) or not value["fitted_on"].strip():
        raise ValueError(f"{k}.fitted_on must be a non-empty string, got {value['fitted_on']!r}")
    cells = value["cells"]
    if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
        raise ValueError(f"{k}.cells must be an integer >= 1, got {cells!r}")
    xs, ys = value["x"], value["y"]
    for field, v in (("x", xs), ("y", ys)):
        if not isinstance(v, list):
            raise ValueError(f"{k}.{field} must be a list of numbers, got {type(v).__name__}")
        if not MIN_KNOTS <= len(v) <= MAX_KNOTS:
            raise ValueError(f"{k}.{field} has {len(v)} knots; {MIN_KNOTS} to {MAX_KNOTS} allowed")
    if len(xs) != len(ys):
        raise ValueError(f"{k}.x has {len(xs)} knots but {k}.y has {len(ys)}")
    x = [_number(v, f"{k}.x[{i}]") for i, v in enumerate(xs)]
    y = [_number(v, f"{k}.y[{i}]") for i, v in enumerate(ys)]
    if x[0] != 0.0:
        raise ValueError(f"{k}.x[0] must be 0, got {x[0]}")
    if x[-1] != 1.0:
        raise ValueError(f"{k}.x[{len(x) - 1}] must be 1, got {x[-1]}")
    for i in range(1, len(x)):
        if not x[i] > x[i - 1]:
            raise ValueError(f"{k}.x must be strictly increasing: x[{i}] = {x[i]} <= x[{i - 1}] = {x[i - 1]}")
    for i, v in enumerate(y):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{k}.y[{i}] = {v} is outside [0, 1]")
        if i and v < y[i - 1]:
            raise ValueError(f"{k}.y must be non-decreasing: y[{i}] = {v} < y[{i - 1}] = {y[i - 1]}")
    dependence = value.get("dependence", DEPENDENCES[0])
    if dependence not in DEPENDENCES:
        raise ValueError(f"{k}.dependence must be one of {DEPENDENCES}, got {dependence!r}")
    lowers_only = value.get("lowers_only", False)
    if not isinstance(lowers_only, bool):
        raise ValueError(f"{k}.lowers_only must be true or false, got {lowers_only!r}")
    if lowers_only:
        for i, (xv, yv) in enumerate(zip(x, y)):
            if yv > xv:
                raise ValueError(f"{k} says lowers_only but y[{i}] = {yv} > x[{i}] = {xv}")
    return {"x": x, "y": y, "method": METHOD, "fitted_on": value["fitted_on"], "cells": int(cells),
            "dependence": dependence, "lowers_only": lowers_only}


def as_service_p(p: np.ndarray) -> np.ndarray:
    """``p`` rounded to float32 (the service's precision), as float64."""
    return np.asarray(p, dtype=np.float32).astype(np.float64)


def apply(p: np.ndarray, cal: dict | None) -> np.ndarray:
    """The calibrated probability of ``p`` (any shape, float64 out): linear
    interpolation between the knots of ``cal`` (a :func:`parse` result) of
    ``p`` (rounded to float32) clamped to [0, 1]; NaN stays NaN. ``cal``
    None: ``p`` itself."""
    if cal is None:
        return p
    p = as_service_p(p)
    q = np.interp(np.clip(p, 0.0, 1.0), np.asarray(cal["x"]), np.asarray(cal["y"]))
    return np.where(np.isnan(p), np.nan, q)


# --------------------------------------------------------------------------
# fit


def pav(y: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pool-adjacent-violators: the non-decreasing sequence minimising
    ``sum w_i (f_i - y_i)^2`` for ``y`` in the given order (weights > 0).

    Returns ``(values, weights, counts)`` of the blocks of equal fitted value,
    values strictly increasing (adjacent equal blocks are pooled);
    ``np.repeat(values, counts)`` is the fit per element.
    """
    y = np.asarray(y, dtype=np.float64).ravel()
    w = np.ones_like(y) if w is None else np.asarray(w, dtype=np.float64).ravel()
    if y.shape != w.shape:
        raise ValueError(f"y {y.shape} and w {w.shape} differ")
    if not (np.isfinite(y).all() and np.isfinite(w).all() and (w > 0).all()):
        raise ValueError("pav wants finite y and finite positive weights")
    vals: list[float] = []
    wts: list[float] = []
    cnt: list[int] = []
    for yi, wi in zip(y.tolist(), w.tolist()):
        sw, c = wi, 1
        sy = yi * wi
        while vals and vals[-1] >= sy / sw:
            pw = wts.pop()
            sy += vals.pop() * pw
            sw += pw
            c += cnt.pop()
        vals.append(sy / sw)
        wts.append(sw)
        cnt.append(c)
    return np.array(vals), np.array(wts), np.array(cnt, dtype=np.int64)


def isotonic_blocks(p: np.ndarray, gt: np.ndarray, w: np.ndarray | None = None) -> dict:
    """Isotonic regression of ``gt`` on ``p`` (1-D, equal length): cells with
    equal ``p`` are pooled first (ties share one value), then :func:`pav`.
    ``w``: optional per-cell weights (finite, > 0; None: 1 each).
    Returns the blocks: ``{"value", "weight" (cells, or summed ``w``), "mean_p", "lo", "hi"}``
    arrays, ``mean_p`` strictly increasing."""
    p = np.asarray(p, dtype=np.float64).ravel()
    gt = np.asarray(gt, dtype=np.float64).ravel()
    if p.shape != gt.shape or p.size == 0:
        raise ValueError(f"p {p.shape} and gt {gt.shape} must be equal and non-empty")
    if not (np.isfinite(p).all() and np.isfinite(gt).all()):
        raise ValueError("p and gt must be finite")
    ux, inv, n = np.unique(p, return_inverse=True, return_counts=True)
    if w is None:
        sy = np.bincount(inv, weights=gt, minlength=ux.size)
    else:
        w = np.asarray(w, dtype=np.float64).ravel()
        if w.shape != p.shape or not (np.isfinite(w).all() and (w > 0).all()):
            raise ValueError("w must be finite, > 0 and as long as p")
        sy = np.bincount(inv, weights=gt * w, minlength=ux.size)
        n = np.bincount(inv, weights=w, minlength=ux.size)
    vals, wts, cnt = pav(sy / n, n.astype(np.float64))
    ends = np.cumsum(cnt)
    starts = ends - cnt
    lo, hi = ux[starts], ux[ends - 1]
    # clipped to the block's range: rounding cannot make two blocks' means meet
    mean_p = np.clip(np.add.reduceat(ux * n, starts) / wts, lo, hi)
    return {"value": vals, "weight": wts, "mean_p": mean_p, "lo": lo, "hi": hi}


def _pool_blocks(b: dict, groups: int) -> dict:
    """Adjacent blocks pooled into at most ``groups`` groups of about equal weight."""
    cw = np.cumsum(b["weight"])
    g = np.minimum((groups * (cw - 0.5 * b["weight"]) / cw[-1]).astype(np.int64), groups - 1)
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    ends = np.r_[starts[1:], g.size]
    w = np.add.reduceat(b["weight"], starts)
    lo, hi = b["lo"][starts], b["hi"][ends - 1]
    return {
        "value": np.add.reduceat(b["value"] * b["weight"], starts) / w,
        "weight": w,
        "mean_p": np.clip(np.add.reduceat(b["mean_p"] * b["weight"], starts) / w, lo, hi),
        "lo": lo,
        "hi": hi,
    }


def _segment_sse(x: np.ndarray, y: np.ndarray, w: np.ndarray, a: int, c: int) -> float:
    """Weighted squared error of the points strictly between knots ``a`` and
    ``c`` (indices into x / y) against the line through those two knots."""
    if c - a < 2:
        return 0.0
    xs, ys, ws = x[a + 1 : c], y[a + 1 : c], w[a + 1 : c]
    t = (xs - x[a]) / (x[c] - x[a])
    return float(np.sum(ws * (y[a] + t * (y[c] - y[a]) - ys) ** 2))


def reduce_knots(x: np.ndarray, y: np.ndarray, w: np.ndarray, max_knots: int = MAX_KNOTS) -> tuple[list, list]:
    """Of the candidate knots ``(x, y)`` (x strictly increasing, y
    non-decreasing, ``w`` the weight of each as a data point; the first and
    last are always kept), removes one interior knot at a time, the one
    whose removal adds the least weighted squared error of all candidates
    against the polyline, until at most ``max_knots`` remain."""
    x, y, w = (np.asarray(a, dtype=np.float64) for a in (x, y, w))
    n = x.size
    if max_knots < MIN_KNOTS:
        raise ValueError(f"max_knots must be >= {MIN_KNOTS}")
    prev = np.arange(-1, n - 1)
    nxt = np.arange(1, n + 1)
    alive = np.ones(n, dtype=bool)
    seg = np.zeros(n)  # seg[k]: error of the segment from kept knot k to its next kept knot
    cost = np.full(n, np.inf)

    def removal_cost(k: int) -> float:
        a, c = prev[k], nxt[k]
        return _segment_sse(x, y, w, a, c) - seg[a] - seg[k]

    for k in range(1, n - 1):
        cost[k] = removal_cost(k)
    kept = n
    while kept > max_knots:
        k = int(np.argmin(cost))
        a, c = prev[k], nxt[k]
        seg[a] = _segment_sse(x, y, w, a, c)
        alive[k], cost[k] = False, np.inf
        nxt[a], prev[c] = c, a
        kept -= 1
        for j in (a, c):
            if 0 < j < n - 1:
                cost[j] = removal_cost(j)
    return x[alive].tolist(), y[alive].tolist()


def fit(p: np.ndarray, gt: np.ndarray, fitted_on: str, max_knots: int = MAX_KNOTS,
        w: np.ndarray | None = None, dependence: str = DEPENDENCES[0],
        lowers_only: bool = False) -> tuple[dict, dict]:
    """The calibration map of ``gt`` (0/1) on ``p`` (1-D, same length;
    ``w``: optional per-cell weights, e.g. to give two data sources set
    shares of the fit; ``dependence``: what ``p`` was computed with, recorded;
    ``lowers_only``: each block's value is cut to its mean ``p`` before the
    knots are reduced, so the map never raises a probability, and it only
    corrects where ``p`` is over-confident):
    returns ``(cal, info)``, ``cal`` in the metadata format (valid for
    :func:`parse`), ``info = {"blocks", "pooled_blocks"}`` (PAV blocks
    before and after pooling to :data:`MAX_BLOCKS`)."""
    if not MIN_KNOTS <= max_knots <= MAX_KNOTS:
        raise ValueError(f"max_knots must be in [{MIN_KNOTS}, {MAX_KNOTS}]")
    if dependence not in DEPENDENCES:
        raise ValueError(f"dependence must be one of {DEPENDENCES}, got {dependence!r}")
    p = np.clip(as_service_p(p).ravel(), 0.0, 1.0)
    b = isotonic_blocks(p, gt, w)
    info = {"blocks": int(b["value"].size)}
    if b["value"].size > MAX_BLOCKS:
        b = _pool_blocks(b, MAX_BLOCKS)
    info["pooled_blocks"] = int(b["value"].size)
    xs, ys, ws = list(b["mean_p"]), list(b["value"]), list(b["weight"])
    if xs[0] > 0.0:
        xs, ys, ws = [0.0] + xs, [ys[0]] + ys, [0.0] + ws
    else:
        xs[0] = 0.0
    if xs[-1] < 1.0:
        xs, ys, ws = xs + [1.0], ys + [ys[-1]], ws + [0.0]
    else:
        xs[-1] = 1.0
    if lowers_only:
        ys = [min(xv, yv) for xv, yv in zip(xs, ys)]
    if len(xs) < MIN_KNOTS:  # one block with every p equal to 0 (or to 1)
        xs, ys = [0.0, 1.0], [ys[0], ys[0]]
    else:
        xs, ys = reduce_knots(np.array(xs), np.array(ys), np.array(ws), max_knots)
    ys = np.clip(np.maximum.accumulate(np.array(ys)), 0.0, 1.0).tolist()  # guards rounding only
    cal = {"x": [float(v) for v in xs], "y": [float(v) for v in ys], "method": METHOD,
           "fitted_on": fitted_on, "cells": int(p.size), "dependence": dependence,
           "lowers_only": bool(lowers_only)}
    return parse(cal), info

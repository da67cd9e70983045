"""Calibration of the predicted sigma: one multiplicative scale per feature.

    python -m unrealnet_train.calibrate --model M.onnx --data DIR [DIR ...] --out calib.json \\
        [--samples N] [--cells-per-sample C] [--seed S] [--threads T] [--no-progress]

Runs the model (:class:`unrealnet_train.evaluate.OnnxModel`, its raw
stddev: a ``sigma_scale`` already in the model's metadata is ignored and
recorded as ``previous_sigma_scale``) on the shards of a validation split
and writes ``calib.json``::

    {"sigma_scale": {feature: s}, "rule": "...", "bounds": {...},
     "per_feature": {feature: {"scale", "nll_scale", "choice", "coverage_ok",
                               "mean_z2_ok", "cells",
                               "before": {set: stats}, "after": {set: stats}}},
     "samples", "data", "model", "previous_sigma_scale", "cells_per_sample", "seed"}

with ``stats = {"within_1sigma", "within_2sigma", "mean_z2", "cells"}`` on the
cell sets ``observed``, ``inpaint`` and ``both`` of
:func:`unrealnet_train.metrics.cell_sets`. The export step stores the scales
in the model's metadata as ``"sigma_scale": {feature: s}``;
:mod:`unrealnet_train.evaluate` applies them (:func:`apply_sigma_scale`).

**The rule** (:func:`fit_scale`), per feature, on the standardised residuals
``r = (y - mu) / sigma`` of every labelled cell (``z = r / s``):

1. the Gaussian NLL in ``s``, ``mean(z^2) / 2 + log s`` (+ terms without
   ``s``), is unimodal with its minimum at ``s_nll = sqrt(mean r^2)``; with
   heavy-tailed errors that minimum is set by the outliers and leaves most
   cells' intervals far too wide;
2. so ``s`` is the NLL minimiser subject to the share of ``|z| <= 1`` lying
   in ``[0.62, 0.74]`` and ``mean z^2 <= 1.5``. Coverage is the empirical
   CDF of ``|r|`` at ``s``, so its window is an interval ``[lo, hi]`` of
   ``s`` (quantiles 0.62 and 0.74 of ``|r|``), and by unimodality the
   constrained minimum, which a 1-D search would find, is ``s_nll`` clipped
   to it. ``mean z^2 = mean r^2 / s^2`` is 1 at ``s_nll`` and falls with
   ``s``: it can only exceed 1.5 when ``s_nll > hi`` (heavy tails). Then no
   ``s`` meets both bounds, and the z^2 bound wins: ``s = sqrt(mean r^2 /
   1.5)``, the least ``s`` with ``mean z^2 <= 1.5``, whose coverage lies
   above the window (``coverage_ok`` false, choice ``mean_z2_bound``). Too
   wide intervals on most cells cost a planner some caution; too narrow
   ones on the outliers (a missed step edge at 10 sigma) cost a fall, so an
   overconfident map is the worse miss;
3. where ties in ``|r|`` (e.g. many exact zeros) make the coverage jump over
   the whole window, ``s`` is the value whose coverage is nearest to 68.27 %
   (``coverage_ok`` false).

Ends of the window and the fallback's candidates lie half-way between
neighbouring distinct ``|r|``, so that no cell sits exactly on ``|z| = 1``.

A feature without cells keeps ``s = 1``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from .metrics import FEATURES, GAUSSIAN_WITHIN_1SIGMA, MIN_STDDEV, SETS, cell_sets
from .sigma_scale import METADATA_KEY, apply_sigma_scale, parse_sigma_scale, scale_vector

__all__ = ["METADATA_KEY", "apply_sigma_scale", "parse_sigma_scale", "scale_vector"]

COVERAGE_BOUNDS = (0.62, 0.74)
"""Allowed share of cells with ``|z| <= 1`` after scaling."""
MEAN_Z2_MAX = 1.5
"""Largest mean z^2 wanted after scaling (met where the coverage allows)."""

RULE = (
    "per feature: s minimising the Gaussian NLL of z = (y - mu) / (s sigma) subject to "
    f"share(|z| <= 1) in [{COVERAGE_BOUNDS[0]}, {COVERAGE_BOUNDS[1]}] and, if possible, "
    f"mean z^2 <= {MEAN_Z2_MAX} (sqrt(mean r^2) clipped to the feasible interval); where ties "
    "make the coverage window infeasible, the s with coverage nearest to 68.27 %"
)


# --------------------------------------------------------------------------
# the fit


def standardized_residuals(
    mean: np.ndarray, std: np.ndarray, label_mean: np.ndarray, label_mask: np.ndarray
) -> list[np.ndarray]:
    """Per feature, ``(y - mu) / max(sigma, MIN_STDDEV)`` over the labelled
    cells (finite ones only): a list of 7 1-D float64 arrays.

    Arrays are ``[7, H, W]`` (``label_mask`` ``[H, W]``) or stacked
    ``[K, 7, H, W]`` (``[K, H, W]``).
    """
    mean, std, y = (np.asarray(a, dtype=np.float64) for a in (mean, std, label_mean))
    mask = np.asarray(label_mask) != 0
    if mean.ndim == 3:
        mean, std, y, mask = mean[None], std[None], y[None], mask[None]
    valid = np.isfinite(y) & mask[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (y - mean) / np.maximum(std, MIN_STDDEV)
    out = []
    for f in range(len(FEATURES)):
        v = r[:, f][valid[:, f]]
        out.append(v[np.isfinite(v)])
    return out


def coverage_stats(r: np.ndarray, scale: float = 1.0) -> dict:
    """``{"within_1sigma", "within_2sigma", "mean_z2", "cells"}`` of
    ``z = r / scale`` (None where ``r`` is empty)."""
    r = np.asarray(r, dtype=np.float64)
    if r.size == 0:
        return {"within_1sigma": None, "within_2sigma": None, "mean_z2": None, "cells": 0}
    a = np.abs(r)
    return {
        "within_1sigma": float(np.mean(a <= scale)),
        "within_2sigma": float(np.mean(a <= 2.0 * scale)),
        "mean_z2": float(np.mean((r / scale) ** 2)),
        "cells": int(r.size),
    }


def fit_scale(r: np.ndarray) -> tuple[float, dict]:
    """The scale of one feature from its standardised residuals (the module
    docstring's rule); returns ``(s, info)`` with ``info = {"nll_scale",
    "choice", "coverage_ok", "mean_z2_ok", "cells"}``, ``choice`` one of
    ``nll`` (unconstrained optimum), ``coverage_low`` / ``coverage_high``
    (clipped to a coverage bound), ``mean_z2_bound`` (heavy tails: the least
    ``s`` with mean z^2 <= 1.5, coverage above the window), ``nearest_coverage`` (ties), ``none``
    (no cells, or every residual 0)."""
    a = np.sort(np.abs(np.asarray(r, dtype=np.float64)))
    a = a[np.isfinite(a)]
    n = a.size
    info = {"nll_scale": None, "choice": "none", "coverage_ok": None, "mean_z2_ok": None, "cells": int(n)}
    if n == 0:
        return 1.0, info
    m2 = float(np.mean(a * a))
    if m2 == 0.0:
        info.update(coverage_ok=True, mean_z2_ok=True)
        return 1.0, info
    s_nll = math.sqrt(m2)
    info["nll_scale"] = s_nll

    def cov(s: float) -> float:
        return float(np.searchsorted(a, s, side="right")) / n

    lo_c, hi_c = COVERAGE_BOUNDS
    i_lo = max(0, math.ceil(lo_c * n) - 1)  # coverage(a[i_lo]) >= lo_c
    i_hi = math.floor(hi_c * n)  # coverage(s) <= hi_c for every s < a[i_hi]
    if i_hi < n and a[i_lo] < a[i_hi]:
        # the window's ends are put half-way between neighbouring distinct
        # |r| (coverage is the same over the gap), so that no cell sits on
        # |z| = 1 and float32 rounding of s * sigma cannot move the coverage
        j = int(np.searchsorted(a, a[i_lo], side="right"))  # first |r| above a[i_lo]
        k = int(np.searchsorted(a, a[i_hi], side="left")) - 1  # last |r| below a[i_hi]
        s_lo = 0.5 * (float(a[i_lo]) + float(a[j]))
        s_hi = 0.5 * (float(a[k]) + float(a[i_hi]))
        # mean z^2 = m2 / s^2 falls with s and is 1 at s_nll, so the z^2 bound
        # can only fail when s_nll lies above the window; then s_hi, the top
        # of the window, is also the s of the window with the least mean z^2
        s = min(max(s_nll, s_lo), s_hi)
        choice = "nll" if s == s_nll else ("coverage_high" if s == s_hi else "coverage_low")
        if m2 / (s * s) > MEAN_Z2_MAX:
            s = math.sqrt(m2 / MEAN_Z2_MAX) * (1.0 + 1e-9)
            choice = "mean_z2_bound"
    else:
        # ties: every s gives a coverage outside the window; of the s half-way
        # between distinct |r| (and beyond both ends), the one whose coverage
        # is nearest to 68.27 % (then the one nearest to s_nll)
        c = np.unique(a[a > 0])
        cand = np.concatenate([[0.5 * c[0]], 0.5 * (c[:-1] + c[1:]), [2.0 * c[-1]]])
        covs = np.searchsorted(a, cand, side="right") / n
        gap = np.abs(covs - GAUSSIAN_WITHIN_1SIGMA)
        best = np.flatnonzero(gap == gap.min())
        s = float(cand[best[np.argmin(np.abs(np.log(cand[best] / s_nll)))]])
        choice = "nearest_coverage"
    c1 = cov(s)
    info.update(
        choice=choice,
        coverage_ok=bool(lo_c <= c1 <= hi_c),
        mean_z2_ok=bool(m2 / (s * s) <= MEAN_Z2_MAX),
    )
    return float(s), info


def fit_sigma_scale_details(
    mean: np.ndarray, std: np.ndarray, label_mean: np.ndarray, label_mask: np.ndarray
) -> tuple[dict[str, float], dict[str, dict]]:
    """:func:`fit_sigma_scale` plus each feature's ``info`` from :func:`fit_scale`."""
    scales, infos = {}, {}
    for f, r in zip(FEATURES, standardized_residuals(mean, std, label_mean, label_mask)):
        scales[f], infos[f] = fit_scale(r)
    return scales, infos


def fit_sigma_scale(
    mean: np.ndarray, std: np.ndarray, label_mean: np.ndarray, label_mask: np.ndarray
) -> dict[str, float]:
    """Per-feature multiplicative stddev scales ``{feature: s}`` fitted on
    predictions ``mean`` / ``std`` and labels (``[7, H, W]`` or
    ``[K, 7, H, W]``, NaN label = no value; ``label_mask`` ``[H, W]`` or
    ``[K, H, W]``) by the module docstring's rule."""
    return fit_sigma_scale_details(mean, std, label_mean, label_mask)[0]


# --------------------------------------------------------------------------
# running a model


def collect_residuals(
    model, shards: list[Path], limit: int | None = None, cells_per_sample: int | None = 4096,
    seed: int = 0, progress: bool = True,
) -> tuple[list[np.ndarray], list[np.ndarray], int]:
    """Runs ``model`` (an :class:`~unrealnet_train.evaluate.OnnxModel`) on the
    samples of ``shards``; returns per feature the standardised residuals of
    the raw stddev and whether each cell was observed (at most
    ``cells_per_sample`` random labelled cells per sample and feature,
    seeded), and the sample count."""
    from tqdm import tqdm

    from .evaluate import count_samples, iter_samples

    rng = np.random.default_rng(seed)
    rs: list[list[np.ndarray]] = [[] for _ in FEATURES]
    obs: list[list[np.ndarray]] = [[] for _ in FEATURES]
    total = count_samples(shards) if limit is None else min(limit, count_samples(shards))
    n = 0
    for s in tqdm(iter_samples(shards, limit), total=total, desc="calibrate", unit="sample",
                  disable=not progress):
        mean, std = model.predict(s["points"])
        label = s["label_mean"]
        if mean.shape != label.shape:
            raise ValueError(f"model output {mean.shape} != label {label.shape}")
        sets = cell_sets(label, s["label_mask"], s["input_observed"])
        with np.errstate(invalid="ignore", divide="ignore"):
            r = (label.astype(np.float64) - mean) / np.maximum(std.astype(np.float64), MIN_STDDEV)
        for f in range(len(FEATURES)):
            idx = np.flatnonzero(sets["both"][f] & np.isfinite(r[f]))
            if cells_per_sample is not None and idx.size > cells_per_sample:
                idx = np.sort(rng.choice(idx, cells_per_sample, replace=False))
            rs[f].append(r[f].ravel()[idx])
            obs[f].append(sets["observed"][f].ravel()[idx])
        n += 1
    if n == 0:
        raise ValueError("no samples to calibrate on")
    return [np.concatenate(x) for x in rs], [np.concatenate(x) for x in obs], n


def calibration_report(residuals: list[np.ndarray], observed: list[np.ndarray]) -> dict:
    """Scales and before / after stats per feature from collected residuals
    (``sigma_scale``, ``rule``, ``bounds``, ``per_feature`` of calib.json)."""
    scales, per = {}, {}
    for f, r, o in zip(FEATURES, residuals, observed):
        s, info = fit_scale(r)
        scales[f] = s
        parts = {"observed": r[o], "inpaint": r[~o], "both": r}
        per[f] = {
            "scale": s,
            **info,
            "before": {k: coverage_stats(parts[k]) for k in SETS},
            "after": {k: coverage_stats(parts[k], s) for k in SETS},
        }
    return {
        "sigma_scale": scales,
        "rule": RULE,
        "bounds": {"within_1sigma": list(COVERAGE_BOUNDS), "mean_z2_max": MEAN_Z2_MAX},
        "per_feature": per,
    }


def main(argv: list[str] | None = None) -> int:
    from .data import find_shards
    from .evaluate import OnnxModel

    ap = argparse.ArgumentParser(
        prog="python -m unrealnet_train.calibrate",
        description="Per-feature sigma scales of an exported UNRealNet, fitted on validation shards",
    )
    ap.add_argument("--model", required=True, help="ONNX model")
    ap.add_argument("--data", required=True, nargs="+", help="shard folder(s) of the validation split")
    ap.add_argument("--out", required=True, help="calib.json to write")
    ap.add_argument("--samples", type=int, help="use only the first N samples")
    ap.add_argument("--cells-per-sample", type=int, default=4096,
                    help="random labelled cells per sample and feature (0: all; default 4096)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the cell subsampling")
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)

    model = OnnxModel(a.model, a.threads)
    shards = find_shards([Path(d) for d in a.data])
    if not shards:
        raise ValueError(f"no shards in {a.data}")
    cps = a.cells_per_sample or None
    rs, obs, n = collect_residuals(model, shards, a.samples, cps, a.seed, not a.no_progress)
    out = calibration_report(rs, obs)
    out.update(
        samples=n,
        data=[str(d) for d in a.data],
        model=model.info(),
        previous_sigma_scale=model.sigma_scale,
        cells_per_sample=cps,
        seed=a.seed,
    )
    path = Path(a.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    print(f"wrote {path} ({n} samples)")
    print(f"{'feature':<12} {'scale':>7} {'1σ before':>10} {'1σ after':>9} {'z² before':>10} "
          f"{'z² after':>9}  choice")
    for f in FEATURES:
        p = out["per_feature"][f]
        b, c = p["before"]["both"], p["after"]["both"]

        def g(x, d=3):
            return "n/a" if x is None else f"{x:.{d}f}"

        print(f"{f:<12} {p['scale']:>7.3f} {g(b['within_1sigma']):>10} {g(c['within_1sigma']):>9} "
              f"{g(b['mean_z2'], 2):>10} {g(c['mean_z2'], 2):>9}  {p['choice']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

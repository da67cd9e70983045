"""The paper's non-learned methods, applied to a baseline map.

A *baseline map* is ``[7, H, W]`` float32 in physical units (metres /
radians, feature order of :data:`unrealnet_train.metrics.FEATURES`): the
mapping method that makes the labels, run on the sample's noisy input points
(``baseline_mean`` in the shards), NaN where it has no value (a *hole*).

Methods (paper, "Does UNRealNet Outperform Standard Baselines?"):

* ``baseline``: holes filled with 0 (:func:`fill_zero`);
* ``oracle``: holes filled per feature with the RMSE-minimising constant,
  computed from the ground truth over the evaluated hole cells (hole and
  label valid) of the whole test set, i.e. the mean of the ground truth over
  those cells (:class:`OracleAccumulator`, :func:`fill_constant`);
* ``telea`` / ``ns``: holes inpainted per feature with OpenCV's
  ``cv2.inpaint`` (``cv2.INPAINT_TELEA``, Telea 2004 / ``cv2.INPAINT_NS``,
  Bertalmio et al. 2001) on the float32 layer (holes 0, mask = holes as
  uint8), inpainting radius :data:`INPAINT_RADIUS` cells (0.15 m at 5 cm
  cells). Cells the inpainting cannot give a finite value (a layer without
  any known cell) stay 0 and are counted (:func:`inpaint`).

**OpenCV's Telea on float images.** OpenCV computes a Telea cell as
``Ia/s + (Jx + Jy) / (sqrt(Jx^2 + Jy^2) + 1e-20)``: the second term (meant
as a sub-grey-level correction for 8-bit images) has a magnitude of up to
sqrt(2) *image units* whatever the image's scale, so on a layer in metres
or radians every inpainted cell is off by up to 1.4 m / rad. On a [0, 1]
ramp it makes Telea worse than filling with 0. ``telea`` therefore runs
``cv2.inpaint`` on the layer multiplied by :data:`TELEA_SCALE` (i.e. in mm
and mrad, where the term is at most 1.4e-3 m / rad) and divides the result
back; ``telea_unscaled`` (scale 1) is kept as a separate method because it
is most likely what the paper's Telea numbers (RMSE ~2, far above the
0-filled baseline's ~0.4) show. NS has no such term and runs at scale 1.

Observed (non-hole) cells keep the baseline's value in every method.
"""

from __future__ import annotations

import cv2
import numpy as np

from .metrics import FEATURES, SETS

INPAINT_RADIUS = 3
"""``inpaintRadius`` of ``cv2.inpaint`` in cells."""

TELEA_SCALE = 1000.0
"""Working scale of ``telea``: layers in mm / mrad inside ``cv2.inpaint``."""

INPAINT_METHODS: dict[str, tuple[int, float]] = {
    "telea": (cv2.INPAINT_TELEA, TELEA_SCALE),
    "telea_unscaled": (cv2.INPAINT_TELEA, 1.0),
    "ns": (cv2.INPAINT_NS, 1.0),
}
"""Inpainting method name -> (OpenCV flag, working scale)."""


def holes(baseline_map: np.ndarray) -> np.ndarray:
    """Boolean ``[7, H, W]``: cells where the baseline map has no value."""
    return ~np.isfinite(baseline_map)


def fill_zero(baseline_map: np.ndarray) -> np.ndarray:
    """The ``baseline`` method: holes filled with 0."""
    return np.where(holes(baseline_map), np.float32(0.0), baseline_map).astype(np.float32)


def fill_constant(baseline_map: np.ndarray, constants: np.ndarray) -> np.ndarray:
    """Holes of feature ``f`` filled with ``constants[f]`` (``[7]``)."""
    c = np.asarray(constants, dtype=np.float32).reshape(-1, 1, 1)
    return np.where(holes(baseline_map), c, baseline_map).astype(np.float32)


def inpaint(baseline_map: np.ndarray, method: str) -> tuple[np.ndarray, int]:
    """Inpainting of the holes layer by layer; ``method`` is a key of
    :data:`INPAINT_METHODS` (``telea``, ``telea_unscaled``, ``ns``).

    Returns the filled map and the number of hole cells left at 0 because the
    inpainting could not reach them (layers with no known cell, non-finite
    output).
    """
    flag, scale = INPAINT_METHODS[method]
    out = fill_zero(baseline_map)
    hole = holes(baseline_map)
    unreached = 0
    for f in range(out.shape[0]):
        if not hole[f].any():
            continue
        if hole[f].all():
            unreached += int(hole[f].sum())
            continue
        mask = hole[f].astype(np.uint8)
        src = np.ascontiguousarray(out[f] * np.float32(scale))
        layer = cv2.inpaint(src, mask, INPAINT_RADIUS, flag) / np.float32(scale)
        bad = hole[f] & ~np.isfinite(layer)
        unreached += int(bad.sum())
        out[f] = np.where(hole[f], np.where(bad, 0.0, layer), out[f])
    return out, unreached


class OracleAccumulator:
    """The oracle's RMSE terms in one pass over the test set.

    The oracle's fill constant depends on the whole test set, so instead of
    two passes the accumulator keeps, per cell set and feature, the squared
    errors of the baseline's own (non-hole) cells and, over the evaluated
    hole cells, their count, sum and sum of squares of the ground truth. The
    squared error of filling those with ``c`` is then
    ``sum y^2 - 2 c sum y + n c^2`` (exact, float64).
    """

    def __init__(self) -> None:
        k = len(FEATURES)
        self.kept_sse = {s: np.zeros(k) for s in SETS}
        self.kept_n = {s: np.zeros(k, dtype=np.int64) for s in SETS}
        self.hole_n = {s: np.zeros(k, dtype=np.int64) for s in SETS}
        self.hole_sum = {s: np.zeros(k) for s in SETS}
        self.hole_sum2 = {s: np.zeros(k) for s in SETS}

    def add(
        self, baseline_map: np.ndarray, label_mean: np.ndarray, sets: dict[str, np.ndarray]
    ) -> None:
        """Adds one sample (``[7, H, W]`` arrays, ``sets`` from ``cell_sets``)."""
        hole = holes(baseline_map)
        y = label_mean.astype(np.float64)
        err2 = (baseline_map.astype(np.float64) - y) ** 2
        for s in SETS:
            kept = sets[s] & ~hole
            filled = sets[s] & hole
            self.kept_sse[s] += np.where(kept, err2, 0.0).sum(axis=(1, 2))
            self.kept_n[s] += kept.sum(axis=(1, 2))
            yh = np.where(filled, y, 0.0)
            self.hole_n[s] += filled.sum(axis=(1, 2))
            self.hole_sum[s] += yh.sum(axis=(1, 2))
            self.hole_sum2[s] += (yh**2).sum(axis=(1, 2))

    def constants(self) -> np.ndarray:
        """Per feature, the mean ground truth over all evaluated hole cells
        (the ``both`` set), 0 for a feature without such cells."""
        n = self.hole_n["both"]
        return np.where(n > 0, self.hole_sum["both"] / np.maximum(n, 1), 0.0)

    def sums(self, s: str) -> tuple[np.ndarray, np.ndarray]:
        """Per-feature squared-error sum and cell count of set ``s`` when the
        holes are filled with :meth:`constants`."""
        c = self.constants()
        hole_sse = self.hole_sum2[s] - 2.0 * c * self.hole_sum[s] + self.hole_n[s] * c**2
        return self.kept_sse[s] + np.maximum(hole_sse, 0.0), self.kept_n[s] + self.hole_n[s]

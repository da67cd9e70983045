"""The model's per-feature stddev scales (metadata ``sigma_scale``): parsed
and applied. A leaf module: :mod:`calibrate` fits the scales,
:mod:`evaluate` and the parity tests apply them."""

from __future__ import annotations

import math

import numpy as np

from .metrics import FEATURES

METADATA_KEY = "sigma_scale"
"""Key of the scales in the model's ``unrealnet`` metadata."""


def parse_sigma_scale(value) -> dict[str, float] | None:
    """Validated scales from a model's metadata (None stays None): a dict of
    known feature names to finite positive numbers."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"{METADATA_KEY} must be a {{feature: scale}} object, got {value!r}")
    out = {}
    for f, s in value.items():
        if f not in FEATURES:
            raise ValueError(f"{METADATA_KEY}: unknown feature {f!r} (known: {', '.join(FEATURES)})")
        s = float(s)
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"{METADATA_KEY}[{f!r}] = {s} is not a finite positive number")
        out[f] = s
    return out


def scale_vector(scales: dict[str, float] | None) -> np.ndarray:
    """``[7]`` scales in feature order (1 for features not in ``scales``)."""
    s = np.array([1.0 if not scales else float(scales.get(f, 1.0)) for f in FEATURES])
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError(f"sigma scales must be finite and positive: {scales}")
    return s


def apply_sigma_scale(std: np.ndarray, scales: dict[str, float] | None) -> np.ndarray:
    """``std`` (``[..., 7, H, W]``) times each feature's scale (features not
    in ``scales`` unchanged; None: ``std`` itself), in ``std``'s dtype."""
    if not scales:
        return std
    s = scale_vector(scales).reshape(len(FEATURES), 1, 1)
    return (np.asarray(std) * s).astype(np.asarray(std).dtype, copy=False)

"""Fusion over a sequence, as the Rust service does it
(``crates/unrealnet-core/src/fusion.rs``): the per-cell Kalman update, maps
laid on a reference grid, and the calibration of fused predictions
(:class:`FusedCalibrationAccumulator`, used by :mod:`evaluate` and
:mod:`real_frames`)."""

from __future__ import annotations

import math

import numpy as np

from .metrics import CalibrationAccumulator, RmseAccumulator, cell_sets

FUSION_VAR_FLOOR = 1e-12
"""The measurement variance floor of ``crates/unrealnet-core/src/fusion.rs::kalman_row``."""


#: The service's default `fusion.error_correlation` (crates/unrealnet-core/src/fusion.rs).
FUSION_ERROR_CORRELATION = 0.5

#: The service's default process noise per feature, unit^2/s (``DEFAULT_PROCESS_NOISE``).
FUSION_PROCESS_NOISE = (0.0025, 0.0025, 0.0025, 0.0025, 0.0004, 0.0025, 0.0004)

#: The service's default innovation gate, stddevs of the map's estimate.
FUSION_INNOVATION_GATE = 3.0

#: The service's default hold of measured cells against inferred values, s.
FUSION_OBSERVED_HOLD_S = 0.15

#: The scan period assumed between samples fused here, s (10 Hz).
FUSION_PERIOD_S = 0.1


def kalman_update(
    mean_hat: np.ndarray, var_hat: np.ndarray, z: np.ndarray, sigma: np.ndarray,
    rho: float = FUSION_ERROR_CORRELATION, measured: np.ndarray | None = None,
    held: np.ndarray | None = None, q: float | np.ndarray = 0.0, grow_s: float = 0.0,
    gate: float = FUSION_INNOVATION_GATE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One per-cell 1-D update, as ``crates/unrealnet-core/src/fusion.rs::kalman_row``
    (float32): the map's variance first grows by ``q * grow_s`` (process
    noise); the measurement variance is ``v = max(sigma^2, 1e-12)``; a cell
    with a non-finite ``z`` or ``sigma`` keeps its state; an unobserved cell
    (infinite ``var_hat``) takes ``(z, v)``. ``measured`` (default: all)
    marks cells with points this scan; an inferred cell (not measured) that
    is ``held`` (measured within the hold) keeps its state. Otherwise, where
    ``(z - mean)^2 > gate^2 var`` the cell is re-initialised to ``(z, v)``;
    else ``gain = var / (var + v)``, ``mean += gain (z - mean)``,
    ``var = min(max(gain v, floor), v, var)`` with ``floor = rho v`` for
    measured cells (``fusion.error_correlation``, default 0.5; 0 is the
    paper's filter) and ``v`` for inferred ones. ``gate = inf``, ``q = 0``,
    ``rho = 0`` and everything measured is the paper's filter.

    Returns ``(mean, var, fused)``, ``fused`` the cells that took the
    measurement. The unobserved state is ``(NaN, +inf)``.
    """
    m0 = np.asarray(mean_hat, dtype=np.float32)
    z = np.asarray(z, dtype=np.float32)
    s = np.asarray(sigma, dtype=np.float32)
    obs = np.ones(z.shape, bool) if measured is None else np.broadcast_to(np.asarray(measured, bool), z.shape)
    hold = np.zeros(z.shape, bool) if held is None else np.broadcast_to(np.asarray(held, bool), z.shape)
    with np.errstate(invalid="ignore", over="ignore"):
        v0 = (np.asarray(var_hat, dtype=np.float32)
              + np.asarray(q, dtype=np.float32) * np.float32(grow_s)).astype(np.float32)
        v = np.maximum(s * s, np.float32(FUSION_VAR_FLOOR))
        valid = np.isfinite(z) & np.isfinite(v) & np.isfinite(s)
        seen = np.isfinite(v0)
        skip = ~obs & hold & seen
        d = z - m0
        jump = seen & (d * d > np.float32(gate) ** 2 * v0)
        gain = v0 / (v0 + v)
        floor = np.where(obs, np.float32(rho) * v, v)
        fused_var = np.minimum(np.minimum(np.maximum(gain * v, floor), v), v0)
        take = ~seen | jump
        new_mean = np.where(take, z, m0 + gain * d)
        new_var = np.where(take, v, fused_var)
        apply = valid & ~skip
    return (np.where(apply, new_mean, m0).astype(np.float32),
            np.where(apply, new_var, v0).astype(np.float32), apply)


def yaw_of(pose: np.ndarray) -> float:
    """Yaw (rad) of a pose ``[tx, ty, tz, qx, qy, qz, qw]`` (nalgebra's
    ``euler_angles`` yaw, ``atan2(R10, R00)``); an all-zero quaternion is
    the identity."""
    _, _, _, x, y, z, w = (float(v) for v in pose)
    if x == y == z == w == 0.0:
        return 0.0
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def resample_to_reference(
    layers: np.ndarray, pose: np.ndarray, ref_pose: np.ndarray, cell_size_m: float,
    heights: tuple[int, ...] = (0, 1),
) -> np.ndarray:
    """``layers`` (``[C, N, N]``, on the gravity-aligned grid ``G`` of the
    sample at ``pose``) looked up under the cell centres of the grid of the
    sample at ``ref_pose``: nearest cell (the one containing the point), NaN
    off the grid, as ``fusion.rs``'s lookup. The layers in ``heights`` (m,
    relative to the sensor) are moved by ``tz - tz_ref``: ``G`` is levelled
    (``world_from_gravity_aligned`` has only yaw), so ``z_world = tz + h``.
    Integer layers come back as float (NaN off the grid)."""
    c_, n, n2 = layers.shape
    assert n == n2
    half = 0.5 * n * cell_size_m
    k = (np.arange(n) + 0.5) * cell_size_m
    xr = (half - k)[:, None] * np.ones((1, n))
    yr = np.ones((n, 1)) * (half - k)[None, :]
    a, b = yaw_of(ref_pose), yaw_of(pose)
    wx = ref_pose[0] + math.cos(a) * xr - math.sin(a) * yr - pose[0]
    wy = ref_pose[1] + math.sin(a) * xr + math.cos(a) * yr - pose[1]
    xg = math.cos(b) * wx + math.sin(b) * wy
    yg = -math.sin(b) * wx + math.cos(b) * wy
    fr = (half - xg) / cell_size_m
    fc = (half - yg) / cell_size_m
    ok = (fr >= 0) & (fc >= 0) & (fr < n) & (fc < n)
    ri = np.clip(np.floor(fr).astype(np.int64), 0, n - 1)
    ci = np.clip(np.floor(fc).astype(np.int64), 0, n - 1)
    out = layers[:, ri, ci].astype(np.float64 if layers.dtype.kind != "f" else layers.dtype)
    out[:, ~ok] = np.nan
    dz = float(pose[2]) - float(ref_pose[2])
    for h in heights:
        out[h] = out[h] + dz
    return out


def fuse_on_reference(
    means: list[np.ndarray], stddevs: list[np.ndarray], poses: list[np.ndarray],
    ref_pose: np.ndarray, cell_size_m: float, observed: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fuses predictions ``[7, N, N]`` of samples at ``poses`` (in order, one
    scan period :data:`FUSION_PERIOD_S` apart) with the service's update
    (:func:`kalman_update` with its default process noise, innovation gate,
    hold and variance floors), each looked up on the grid of ``ref_pose``
    (:func:`resample_to_reference`); ``observed`` (``[N, N]`` per sample,
    default all) marks the cells with points (measured). Returns the fused
    mean and stddev (``[7, N, N]`` float32, NaN where nothing fused),
    heights relative to the reference sensor; stddevs as of the last sample.
    A prediction at ``ref_pose`` itself is used as is."""
    shape = means[0].shape
    mean = np.full(shape, np.nan, dtype=np.float32)
    var = np.full(shape, np.inf, dtype=np.float32)
    last_seen = np.full(shape[1:], -np.inf)
    q = np.asarray(FUSION_PROCESS_NOISE, np.float32).reshape(-1, 1, 1)[: shape[0]]
    for i, (mu, sd, pose) in enumerate(zip(means, stddevs, poses)):
        obs = np.ones(shape[1:], bool) if observed is None else np.asarray(observed[i]) != 0
        if not np.array_equal(np.asarray(pose), np.asarray(ref_pose)):
            both = resample_to_reference(np.concatenate([mu, sd]), pose, ref_pose, cell_size_m)
            mu, sd = both[: shape[0]], both[shape[0]:]
            o = resample_to_reference(obs[None].astype(np.float32), pose, ref_pose, cell_size_m,
                                      heights=())[0]
            obs = o > 0.5
        t = i * FUSION_PERIOD_S
        held = (t - last_seen) <= FUSION_OBSERVED_HOLD_S + 1e-9
        mean, var, _ = kalman_update(mean, var, mu, sd, measured=obs[None], held=held[None],
                                     q=q, grow_s=FUSION_PERIOD_S if i else 0.0)
        last_seen = np.where(obs, t, last_seen)
    with np.errstate(invalid="ignore"):
        std = np.where(np.isfinite(var), np.sqrt(var), np.nan).astype(np.float32)
    return mean, std


class FusedCalibrationAccumulator:
    """Calibration and RMSE of the net's predictions fused over nearby samples.

    Datagen shards hold independent random poses, not sequences, so a
    "sequence" is made from poses: each added sample (the *reference*) is
    fused with up to ``k - 1`` earlier samples of the same environment
    (``key``; among the last ``buffer`` of it) whose pose lies within
    ``radius_m`` (x/y) of its own, the nearest ones, oldest first, then the
    reference last. Consecutive samples of a real sequence are found the
    same way. Samples with no such neighbour are not scored here.

    The fusion is :func:`fuse_on_reference`: the Rust service's Kalman
    update (:func:`kalman_update`), laid on the reference's grid instead of a
    world-aligned one (each map cell is still one world location; heights
    in world z, shifted to the reference sensor). The fused map is scored
    against the reference's labels: ``fused`` with the cell sets of the
    labelled cells where the fused map has a value, ``observed`` meaning an
    input point in the cell in any of the fused scans; ``single`` is the
    reference's own prediction on its own cell sets, for comparison.
    Correlated errors of overlapping predictions make fused maps
    overconfident: ``fused`` mean z^2 well above ``single``'s shows that.
    """

    def __init__(self, k: int = 3, radius_m: float = 2.0, buffer: int = 32,
                 cell_size_m: float = 0.05) -> None:
        from collections import deque

        self.k, self.radius_m, self.cell_size_m = k, radius_m, cell_size_m
        self.buffer = buffer
        self._deque = deque
        self.buffers: dict = {}
        self.fused = CalibrationAccumulator()
        self.single = CalibrationAccumulator()
        self.rmse_fused = RmseAccumulator()
        self.rmse_single = RmseAccumulator()
        self.group_sizes: dict[int, int] = {}
        self.seen = 0

    def add(self, key, mean: np.ndarray, stddev: np.ndarray, pose: np.ndarray,
            label_mean: np.ndarray, label_mask: np.ndarray, input_observed: np.ndarray) -> int:
        """Adds one sample; returns how many predictions were fused for it
        (0: no neighbour)."""
        self.seen += 1
        pose = np.asarray(pose, dtype=np.float64)
        buf = self.buffers.setdefault(key, self._deque(maxlen=self.buffer))
        near = []
        for j, e in enumerate(buf):
            d = math.hypot(e["pose"][0] - pose[0], e["pose"][1] - pose[1])
            if d <= self.radius_m:
                near.append((d, j))
        chosen = sorted(j for _, j in sorted(near)[: self.k - 1])
        size = 0
        if chosen:
            es = [buf[j] for j in chosen]
            fm, fs = fuse_on_reference(
                [e["mean"] for e in es] + [mean], [e["std"] for e in es] + [stddev],
                [e["pose"] for e in es] + [pose], pose, self.cell_size_m,
                observed=[e["observed"] for e in es] + [np.asarray(input_observed) != 0],
            )
            seen = np.asarray(input_observed) != 0
            for e in es:
                o = resample_to_reference(e["observed"][None].astype(np.float32), e["pose"], pose,
                                          self.cell_size_m, heights=())[0]
                seen |= o > 0.5
            sets = cell_sets(label_mean, label_mask, seen)
            ok = np.isfinite(fm) & np.isfinite(fs)
            sets = {s: m & ok for s, m in sets.items()}
            self.fused.add(np.nan_to_num(fm), np.nan_to_num(fs, nan=1.0), label_mean, sets)
            self.rmse_fused.add(np.where(ok, fm, 0.0), label_mean, sets)
            own = cell_sets(label_mean, label_mask, input_observed)
            self.single.add(mean, stddev, label_mean, own)
            self.rmse_single.add(mean, label_mean, own)
            size = len(es) + 1
            self.group_sizes[size] = self.group_sizes.get(size, 0) + 1
        buf.append({"mean": np.asarray(mean, dtype=np.float32).copy(),
                    "std": np.asarray(stddev, dtype=np.float32).copy(),
                    "observed": np.asarray(input_observed) != 0, "pose": pose})
        return size

    def result(self) -> dict:
        """``{"k", "radius_m", "buffer", "samples" (scored), "samples_seen",
        "group_sizes", "fused", "single"`` (CalibrationAccumulator results),
        ``"rmse": {"fused", "single"}`` (RmseAccumulator results)``}``."""
        return {
            "k": self.k,
            "radius_m": self.radius_m,
            "buffer": self.buffer,
            "samples": int(sum(self.group_sizes.values())),
            "samples_seen": self.seen,
            "group_sizes": {str(k): v for k, v in sorted(self.group_sizes.items())},
            "fused": self.fused.result(),
            "single": self.single.result(),
            "rmse": {"fused": self.rmse_fused.result(), "single": self.rmse_single.result()},
        }

"""The model on real lidar frames, against the street's measured height.

    python -m unrealnet_train.real_frames --model M.onnx \\
        --frames ../shared/data/real/ouster_os1_128_seq/frame{0,1,2}.bin \\
        [--poses ../shared/data/real/ouster_os1_128_seq/poses_kitti.txt] --out DIR

The shared Ouster OS1-128 sequence is vehicle-mounted, about 1.9 m above a
flat street: within the model's 7 m grid the sensor sees almost nothing
(the ground starts at about 3.5-4.6 m), so the net must place the street
from the few points at the grid's corners and what it learned about sensor
heights. The reference is the street itself, measured from the frame's own
ground points: a plane fitted (iteratively, residuals under 5 cm kept) to
the lowest returns between ``--ring-m`` (default 3.5-12 m) horizontal range.
Per frame (``DIR/real_frames.json``; printed):

* ``terrain_abs_err_m``: median (and p90) of |predicted terrain - plane at
  the cell centre| over all grid cells, over the *blind disc* (cells nearer
  to the sensor than its nearest ground return) and over observed cells;
* ``terrain_sigma_m``: median predicted terrain stddev (calibrated by the
  model's ``sigma_scale``) and the share of cells whose error is within one
  stddev;
* ``invalid``: invalid values per feature (:func:`metrics.invalid_masks`);
  0 by construction for heads version 2;
* ``lattice``: :func:`metrics.lattice_artifact` of the predicted terrain
  over the whole grid (the street is flat);
* with ``--poses`` (KITTI 3 x 4 rows, frame 0 = origin): the same terrain
  error and coverage of the frames fused on frame 0's grid with the service's
  filter (:func:`fused_metrics.fuse_on_reference`, variance floor included).

Targets (issue 14): median error <= 0.1 m overall and in the blind disc,
invalid values 0, lattice span under 2 cm.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import fused_metrics, metrics
from .evaluate import OnnxModel
from .pillars import pillarize

TERRAIN = 0


def read_frame(path: str | Path) -> np.ndarray:
    """xyz float32 [n, 3] of a shared-data ``.bin`` (fields from its JSON sidecar)."""
    path = Path(path)
    side = json.loads(path.with_suffix(".json").read_text())
    fields = side.get("fields") or ["x", "y", "z"]
    raw = np.fromfile(path, "<f4").reshape(-1, len(fields))
    return np.ascontiguousarray(raw[:, :3])


def ground_plane(xyz: np.ndarray, ring_m=(3.5, 12.0), iterations: int = 5) -> tuple[np.ndarray, dict]:
    """Plane ``z = a x + b y + c`` through the street's returns in the ring,
    and how many returns it rests on."""
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    ring = xyz[(r >= ring_m[0]) & (r <= ring_m[1])]
    if len(ring) < 50:
        raise ValueError(f"only {len(ring)} returns between {ring_m[0]} and {ring_m[1]} m: no street to measure")
    z0 = np.percentile(ring[:, 2], 5)
    pts = ring[ring[:, 2] < z0 + 0.3]
    coef = np.array([0.0, 0.0, float(np.median(pts[:, 2]))])
    for _ in range(iterations):
        a = np.c_[pts[:, 0], pts[:, 1], np.ones(len(pts))]
        res = pts[:, 2] - a @ coef
        keep = np.abs(res) < 0.05
        if keep.sum() < 20:
            break
        coef = np.linalg.lstsq(a[keep], pts[keep, 2], rcond=None)[0]
    res = pts[:, 2] - np.c_[pts[:, 0], pts[:, 1], np.ones(len(pts))] @ coef
    inl = np.abs(res) < 0.05
    return coef, {"ground_returns": int(inl.sum()), "residual_rms_m": float(np.sqrt(np.mean(res[inl] ** 2))),
                  "nearest_ground_m": float(np.hypot(pts[inl, 0], pts[inl, 1]).min())}


def cell_centres(n: int, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """x, y of each cell centre ``[n, n]`` (row 0 = largest x, col 0 = largest y)."""
    c = (n / 2 - 0.5 - np.arange(n)) * cell_m
    return np.meshgrid(c, c, indexing="ij")


def observed_cells(xyz: np.ndarray, spec) -> np.ndarray:
    """[n, n] bool: cells holding a point the model takes (the pillar input's cells)."""
    _, cells = pillarize(xyz, spec)
    obs = np.zeros(spec.cells_per_side * spec.cells_per_side, bool)
    obs[cells] = True
    return obs.reshape(spec.cells_per_side, spec.cells_per_side)


def terrain_figures(terrain: np.ndarray, sigma: np.ndarray, ref: np.ndarray, masks: dict) -> dict:
    err = np.abs(terrain - ref)
    out = {}
    for name, m in masks.items():
        m = m & np.isfinite(err)
        if not m.any():
            out[name] = None
            continue
        e, s = err[m], sigma[m]
        out[name] = {"cells": int(m.sum()), "median_abs_err_m": float(np.median(e)),
                     "p90_abs_err_m": float(np.percentile(e, 90)), "median_sigma_m": float(np.median(s)),
                     "within_1_sigma": float(np.mean(e <= s)), "mean_z2": float(np.mean((e / s) ** 2)),
                     "median_bias_m": float(np.median((terrain - ref)[m]))}
    return out


def kitti_poses(path: str | Path) -> list[np.ndarray]:
    """[tx, ty, tz, qx, qy, qz, qw] per line of a KITTI pose file."""
    out = []
    for line in Path(path).read_text().split("\n"):
        if not line.strip():
            continue
        m = np.array([float(v) for v in line.split()]).reshape(3, 4)
        r, t = m[:, :3], m[:, 3]
        qw = np.sqrt(max(1e-12, 1 + np.trace(r))) / 2
        q = np.array([(r[2, 1] - r[1, 2]) / (4 * qw), (r[0, 2] - r[2, 0]) / (4 * qw), (r[1, 0] - r[0, 1]) / (4 * qw), qw])
        out.append(np.r_[t, q])
    return out


def run(model: OnnxModel, frames: list[str], poses_path: str | None = None, ring_m=(3.5, 12.0)) -> dict:
    spec = model.spec
    n, cell = spec.cells_per_side, spec.cell_size_m
    xs, ys = cell_centres(n, cell)
    rr = np.hypot(xs, ys)
    results, means, sigmas = {"frames": {}}, [], []
    refs = []
    for path in frames:
        xyz = read_frame(path)
        coef, ground = ground_plane(xyz, ring_m)
        ref = coef[0] * xs + coef[1] * ys + coef[2]
        mean, std, _raw = model.predict_calibrated(xyz)
        obs = observed_cells(xyz, spec)
        blind = rr < ground["nearest_ground_m"]
        masks = {"all": np.ones((n, n), bool), "blind_disc": blind, "observed": obs}
        inv = metrics.invalid_masks(mean, std)
        lat = metrics.lattice_artifact(mean[TERRAIN] - ref, np.ones((n, n), bool))
        results["frames"][Path(path).name] = {
            "points": int(len(xyz)), "points_on_grid_cells": int(obs.sum()), "ground": ground,
            "street_height_at_sensor_m": float(coef[2]),
            "terrain": terrain_figures(mean[TERRAIN], std[TERRAIN], ref, masks),
            "invalid": {f: int(inv["any"][k].sum()) for k, f in enumerate(metrics.FEATURES)},
            "lattice": lat,
        }
        means.append(mean)
        sigmas.append(std)
        refs.append(ref)
    if poses_path:
        poses = kitti_poses(poses_path)[: len(frames)]
        fm, fs = fused_metrics.fuse_on_reference(means, sigmas, poses, poses[0], cell)
        all_cells = np.ones((n, n), bool)
        blind0 = rr < results["frames"][Path(frames[0]).name]["ground"]["nearest_ground_m"]
        results["fused"] = {"frames": len(frames),
                            "terrain": terrain_figures(fm[TERRAIN], fs[TERRAIN], refs[0],
                                                       {"all": all_cells, "blind_disc": blind0})}
    results["model"] = model.info()
    return results


def summary_lines(res: dict) -> list[str]:
    lines = []
    for name, fr in res["frames"].items():
        t = fr["terrain"]
        lat = fr["lattice"] or {}
        lines.append(
            f"{name}: street {fr['street_height_at_sensor_m']:+.2f} m, {fr['points_on_grid_cells']} observed cells; "
            f"|terrain err| median {t['all']['median_abs_err_m']:.3f} m (blind disc "
            f"{(t['blind_disc'] or {}).get('median_abs_err_m', float('nan')):.3f} m), sigma "
            f"{t['all']['median_sigma_m']:.3f} m, within 1 sigma {t['all']['within_1_sigma']:.0%}; "
            f"invalid {sum(fr['invalid'].values())}; lattice span {lat.get('span_p1_p99', float('nan')) * 100:.1f} cm")
    if "fused" in res:
        t = res["fused"]["terrain"]["all"]
        lines.append(f"fused {res['fused']['frames']} frames: |terrain err| median {t['median_abs_err_m']:.3f} m, "
                     f"sigma {t['median_sigma_m']:.3f} m, within 1 sigma {t['within_1_sigma']:.0%}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m unrealnet_train.real_frames", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--frames", nargs="+", required=True)
    ap.add_argument("--poses", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    res = run(OnnxModel(a.model, threads=a.threads), a.frames, a.poses)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "real_frames.json").write_text(json.dumps(res, indent=2) + "\n")
    for line in summary_lines(res):
        print(line, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation of a trained UNRealNet against the paper's baselines.

    python -m unrealnet_train.evaluate --model net.onnx [--no-aug-model noaug.onnx] \\
        (--env PATH|procedural:SEED | --data DIR) [--samples N] [--seed S] \\
        [--split all|test] --out DIR [--reliability-png PATH]

``--env`` first generates ``N`` samples with ``unrealnet datagen --env ENV
--samples N --seed S --split SPLIT --baseline --out DIR/samples`` (binary:
``$UNREALNET_BIN``, else the repository's ``target/release/unrealnet``, else
``target/debug/unrealnet``); ``--data`` evaluates existing shards, which must
hold ``baseline_mean`` (datagen ``--baseline``).

Writes ``DIR/results.json``::

    {"methods": {"net"|"no_aug"|"oracle"|"telea"|"telea_unscaled"|"ns"|"baseline":
                   {"observed": x, "inpaint": y, "both": z,
                    "per_feature": {set: {feature: rmse}}, "cells": {...}}},
     "trav_mae": {"prob": a, "det": b}, "trav_mae_std": {"prob": .., "det": ..},
     "trav_samples": n, "calibration": {...}, "samples": N, "env": ..,
     "trav_cells": c, "trav_traversable_share": s, "trav_calibration": {x, y, ...} | null,
     "trav_brier": {"prob", "det"}, "trav_log_loss": {"prob", "det"},
     "risk": {r: {"declared", "false_safe", ...}}, "risk_det": {...},
     "reliability": {"bins", "edges", "prob", "det"}, "trav_brier_raw": {...},
     "trav_log_loss_raw": {...}, "risk_raw": {...}, "reliability_raw": {...},
     "risk_by_evidence": {"what", "cells": {"observed"|"inferred": {...}},
                          "scans": {"floor_seen"|"no_floor"|"floor_unknown": {...}},
                          "view": {"floor_in_view"|"floor_below_view"|"view_unknown"|
                                   "inferred_in_view"|"inferred_below_view"|"in_view_policy": {...}}},
     "model": {"path", "sha256", "name", "version", "metadata"},
     "sigma_scale": {feature: s} | null, "calibration_raw": {...},
     "fused": {...}, "fused_raw": {...}, "invalid_values": {...}, "lattice": {...},
     "sensor_breakdown": {"height_bands": {"bands", "height_source", "groups"},
                          "sensors": {"groups"}}, "height_bands": {...}, ...}

* ``calibration`` / ``calibration_raw``: coverage (within 1 and 2 sigma) and
  mean z^2 per cell set (observed, inpaint = unobserved, both = all labelled)
  and feature (:class:`metrics.CalibrationAccumulator`), of the stddev scaled
  by the model metadata's ``sigma_scale`` (:mod:`unrealnet_train.sigma_scale`, fitted by :mod:`unrealnet_train.calibrate`;
  ``sigma_scale`` null and the two equal without one) and of the raw stddev;
* ``fused`` (``fused_raw`` only with scales): the same for the net's
  predictions of up to 3 nearby samples of one environment (poses within
  2 m) fused with the Rust service's Kalman update, beside the single
  predictions of the same reference samples
  (:class:`fused_metrics.FusedCalibrationAccumulator`);
* ``trav_brier``, ``trav_log_loss``, ``risk`` (prob), ``risk_det`` and
  ``reliability``: the traversability of ``trav_mae``'s cells pooled
  (:mod:`unrealnet_train.risk`), with ``prob`` mapped by the model
  metadata's ``trav_calibration`` (:mod:`unrealnet_train.trav_calibration`,
  fitted by :mod:`unrealnet_train.trav_calibrate`); the ``*_raw`` keys (and
  ``trav_mae``) are of the unmapped ``prob``, equal to the others without a
  map (``trav_calibration`` null). ``trav_mae_calibrated`` (only with a
  map) is ``trav_mae`` of the mapped ``prob``. The reliability diagram is
  drawn to ``DIR/reliability.png`` (or ``--reliability-png``);
* ``risk_by_evidence``: the same scores (mapped ``prob`` and ``det``) on
  subsets of those cells (:class:`risk.SplitRisk`): ``cells`` splits them by
  whether the input had points in the cell, ``scans`` by whether the scan
  saw the floor under the sensor (:func:`risk.saw_floor`; a diagnostic of
  the data, the service does not know the floor), ``view`` by whether the
  floor of the cell lay in the sensor's field of view or below its lowest
  beam (:func:`risk.floor_below_view`, the blind disc; the beam from the
  manifest's sensor entry, the height as the floor split's), and the
  inferred cells of each (``inferred_in_view``: gaps between rings and
  shadows; ``inferred_below_view``), and ``in_view_policy``: the cells the
  service's ``in_view`` unknown-cell policy costs (observed, or floor in
  view; it leaves the others unknown);
* ``invalid_values``: counts of impossible predicted values over all grid
  cells (:class:`metrics.InvalidAccumulator`);
* ``lattice``: the flat-floor terrain artefact (:class:`metrics.LatticeAccumulator`);
* ``sensor_breakdown``: RMSE of net, no_aug and baseline per band of the
  sensor's height above the terrain (shards' ``sensor_height_m``, else minus
  the label terrain under the sensor, else ``unknown``; ``height_source``
  counts which) and per sensor name (shards' ``sensor_id`` into the
  manifest's ``sensors``, or an older manifest's single ``sensor``):
  ``groups = {group: {"samples", "methods": {method: {observed, inpaint,
  both, per_feature, cells}}}}``.

RMSEs are in the features' units (m / rad) and averaged over the seven
features as described in :mod:`unrealnet_train.metrics`; the methods without
a model are described in :mod:`unrealnet_train.baselines`. ``no_aug`` is only
present with ``--no-aug-model``. Traversability MAE and calibration are of
``net``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file
from tqdm import tqdm

from . import baselines, fused_metrics, metrics, risk, sigma_scale, trav_calibration
from .data import find_shards, sha256_file
from .pillars import PillarSpec, pillarize

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The Rust crate's root (``training/`` lives in it)."""

BASELINE_TENSOR = "baseline_mean"
INPAINT_NAMES = ("telea", "telea_unscaled", "ns")
NON_LEARNED = ("oracle", "telea", "telea_unscaled", "ns", "baseline")


# --------------------------------------------------------------------------
# data generation


def find_binary() -> Path:
    """The ``unrealnet`` binary: ``$UNREALNET_BIN``, release, then debug build."""
    env = os.environ.get("UNREALNET_BIN")
    if env:
        p = Path(env)
        if not p.is_file():
            raise FileNotFoundError(f"UNREALNET_BIN={env} is not a file")
        return p
    for kind in ("release", "debug"):
        p = REPO_ROOT / "target" / kind / "unrealnet"
        if p.is_file():
            return p
    raise FileNotFoundError(
        f"no unrealnet binary: set UNREALNET_BIN or build it (cargo build --release) "
        f"so that {REPO_ROOT / 'target/release/unrealnet'} exists"
    )


def binary_has_baseline(binary: Path) -> bool:
    """Whether ``unrealnet datagen`` of this binary knows ``--baseline``."""
    help_text = subprocess.run(
        [str(binary), "datagen", "--help"], capture_output=True, text=True, check=False
    ).stdout
    return "--baseline" in help_text


def generate(
    env: str,
    samples: int,
    seed: int,
    split: str,
    out: Path,
    env_size_m: float | None = None,
    threads: int = 2,
    progress: bool = True,
    env_max_z_m: float | None = None,
) -> Path:
    """Runs ``unrealnet datagen ... --baseline`` into ``out``; returns ``out``.

    Shards already in ``out`` (an earlier run's) are deleted first; datagen's
    output goes to ``out/../datagen.log``. The progress bar counts samples
    as shards appear on disk.
    """
    binary = find_binary()
    if not binary_has_baseline(binary):
        raise RuntimeError(
            f"{binary} has no `datagen --baseline`; rebuild the crate with the baseline flag"
        )
    cmd = [
        str(binary), "datagen", "--env", env, "--samples", str(samples), "--seed", str(seed),
        "--split", split, "--baseline", "--threads", str(threads), "--out", str(out),
    ]
    if env_size_m is not None:
        cmd += ["--env-size-m", str(env_size_m)]
    if env_max_z_m is not None:
        cmd += ["--env-max-z-m", str(env_max_z_m)]
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("shard-*.safetensors"):  # a previous run's, not to be mixed in
        old.unlink()
    log_path = out.parent / "datagen.log"
    with open(log_path, "w") as log, tqdm(
        total=samples, desc="datagen", unit="sample", disable=not progress
    ) as bar:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        shard_size = 32
        while proc.poll() is None:
            time.sleep(0.5)
            done = min(samples, len(list(out.glob("shard-*.safetensors"))) * shard_size)
            bar.update(max(0, done - bar.n))
        bar.update(samples - bar.n)
    if proc.returncode != 0:
        raise RuntimeError(
            f"datagen failed (exit {proc.returncode}): {' '.join(cmd)}\n{log_path.read_text()[-2000:]}"
        )
    return out


# --------------------------------------------------------------------------
# data


def check_shards(data_dir: Path) -> list[Path]:
    """The shards of ``data_dir``; raises if any lacks ``baseline_mean``."""
    shards = find_shards([data_dir])
    for s in shards:
        with safe_open(str(s), framework="np") as f:
            if BASELINE_TENSOR not in f.keys():
                raise ValueError(
                    f"{s} has no `{BASELINE_TENSOR}`: generate the data with "
                    f"`unrealnet datagen ... --baseline` (or use --env)"
                )
    return shards


def iter_samples(shards: list[Path], limit: int | None = None):
    """Yields per-sample dicts, shard by shard (nothing else held in RAM).

    Keys: ``points`` float32 [n, 3] (G, m), ``label_mean`` and
    ``baseline_mean`` float32 [7, H, W] (NaN = no value; ``baseline_mean``
    None where the shard has none), ``label_mask`` and ``input_observed``
    [H, W] uint8, ``pose`` float64 [7] (None without), ``env_id`` int,
    ``sensor_height_m`` float and ``sensor_id`` int (None in older shards),
    ``shard`` (its path).
    """
    k = 0
    for s in shards:
        d = load_file(str(s))
        off = d["point_offsets"]
        for j in range(len(off) - 1):
            if limit is not None and k >= limit:
                return

            def opt(name, cast):
                return cast(d[name][j]) if name in d else None

            yield {
                "points": d["points"][off[j] : off[j + 1]],
                "label_mean": d["label_mean"][j],
                "label_mask": d["label_mask"][j],
                "input_observed": d["input_observed"][j],
                "baseline_mean": d[BASELINE_TENSOR][j] if BASELINE_TENSOR in d else None,
                "pose": d["pose"][j].astype(np.float64) if "pose" in d else None,
                "env_id": opt("env_id", int),
                "sensor_height_m": opt("sensor_height_m", float),
                "sensor_id": opt("sensor_id", int),
                "shard": s,
            }
            k += 1


def manifest_sensors(folder: Path) -> list:
    """The sensor entries of ``folder/manifest.json``, by ``sensor_id``: its
    ``sensors`` list, else the single ``sensor`` of older manifests (a dict
    of the model, or only its name); [] without."""
    try:
        m = json.loads((Path(folder) / "manifest.json").read_text())
    except (OSError, json.JSONDecodeError):
        return []
    if isinstance(m.get("sensors"), list):
        return list(m["sensors"])
    if m.get("sensor") is not None:
        return [m["sensor"]]
    return []


def entry_name(entry) -> str:
    """The name of a :func:`manifest_sensors` entry."""
    return str(entry.get("name", "unknown")) if isinstance(entry, dict) else str(entry)


def sensor_entry(entries: list, sensor_id: int | None) -> dict | None:
    """A sample's sensor model from :func:`manifest_sensors` (by
    ``sensor_id``, or the only one without), None where unknown or only
    named."""
    if sensor_id is None:
        e = entries[0] if len(entries) == 1 else None
    else:
        e = entries[sensor_id] if 0 <= sensor_id < len(entries) else None
    return e if isinstance(e, dict) else None


def sensor_name(names: list[str], sensor_id: int | None) -> str:
    """The sensor of a sample: ``names[sensor_id]``; without ``sensor_id`` the
    manifest's only sensor; else ``"unknown"`` (``"sensor N"`` for an id the
    manifest does not list)."""
    if sensor_id is None:
        return names[0] if len(names) == 1 else "unknown"
    if 0 <= sensor_id < len(names):
        return names[sensor_id]
    return f"sensor {sensor_id}"


def count_samples(shards: list[Path]) -> int:
    n = 0
    for s in shards:
        with safe_open(str(s), framework="np") as f:
            n += int(f.get_slice("point_offsets").get_shape()[0]) - 1
    return n


def crop_note(max_z_m: float | None) -> str:
    """How an environment cropped with ``datagen --env-max-z-m`` is named."""
    return "" if max_z_m is None else f" (points above z = {max_z_m} m cropped)"


def describe_env(data_dir: Path) -> str:
    """Environment name(s) from the manifests below ``data_dir``."""
    names = []
    for m in sorted(data_dir.rglob("manifest.json")):
        try:
            e = json.loads(m.read_text()).get("environment", {})
        except (OSError, json.JSONDecodeError):
            continue
        names.append(str(e.get("name") or e.get("source") or m.parent.name) + crop_note(e.get("max_z_m")))
    return ", ".join(dict.fromkeys(names)) or str(data_dir)


# --------------------------------------------------------------------------
# model


class OnnxModel:
    """An exported UNRealNet: ``pillarize`` + onnxruntime (``threads`` intra-op).

    ``predict(points)`` returns mean and stddev, float32 [7, H, W], in the
    features' physical units.
    """

    def __init__(self, path: str | Path, threads: int = 2) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no model file {self.path}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            str(self.path), sess_options=opts, providers=["CPUExecutionProvider"]
        )
        props = self.session.get_modelmeta().custom_metadata_map
        self.metadata = json.loads(props["unrealnet"]) if "unrealnet" in props else {}
        self._check_features()
        self.sigma_scale = sigma_scale.parse_sigma_scale(self.metadata.get(sigma_scale.METADATA_KEY))
        """The metadata's per-feature stddev scales (None without); ``predict``
        returns the raw stddev, :meth:`predict_calibrated` the scaled one."""
        self.trav_calibration = trav_calibration.parse(self.metadata.get(trav_calibration.METADATA_KEY))
        """The metadata's map of the traversability probability (None without)."""
        self.spec = self._pillar_spec()

    def _pillar_spec(self) -> PillarSpec:
        """The pillar spec the model was exported with (``pillar`` in its
        metadata), else the default one."""
        p = self.metadata.get("pillar") or self.metadata.get("pillars")
        if not p:
            return PillarSpec()
        keys = ("cells_per_side", "cell_size_m", "z_min_m", "z_max_m", "version")
        return PillarSpec(**{k: p[k] for k in keys if k in p})

    def _check_features(self) -> None:
        names = self.metadata.get("features")
        if not names:
            return
        names = [n["name"] if isinstance(n, dict) else n for n in names]
        if list(names) != list(metrics.FEATURES):
            raise ValueError(f"{self.path}: model features {names} != {list(metrics.FEATURES)}")

    def predict(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        feats, cell = pillarize(points, self.spec)
        mean, std = self.session.run(
            ["mean", "stddev"], {"points": feats, "cell_index": cell}
        )
        return mean[0], std[0]

    def predict_calibrated(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mean, stddev scaled by :attr:`sigma_scale` (the raw one without
        scales) and the raw stddev."""
        mean, std = self.predict(points)
        return mean, sigma_scale.apply_sigma_scale(std, self.sigma_scale), std

    def info(self) -> dict:
        return {
            "path": str(self.path),
            "sha256": sha256_file(self.path),
            "name": self.metadata.get("name"),
            "version": self.metadata.get("model_version", self.metadata.get("version")),
            "metadata": self.metadata,
        }


# --------------------------------------------------------------------------
# evaluation


def sample_sensor_height(s: dict) -> float | None:
    """The sample's sensor height above the floor (m): the shard's
    ``sensor_height_m`` where it has one, else read off the labels."""
    h = s["sensor_height_m"]
    if h is not None and np.isfinite(h):
        return float(h)
    return metrics.label_sensor_height(s["label_mean"], s["label_mask"])


def evaluate(
    shards: list[Path],
    net: OnnxModel | None,
    no_aug: OnnxModel | None = None,
    seed: int = 0,
    limit: int | None = None,
    progress: bool = True,
    threads: int = 2,
) -> dict:
    """Scores every method on the samples of ``shards``; returns results.json's body.

    ``net=None`` scores only the non-learned methods. The inpainting (OpenCV,
    which releases the GIL) runs on ``threads`` worker threads beside the
    model. The net's stddev is scaled by its metadata's ``sigma_scale``
    where it has one (traversability, ``calibration``, ``fused``);
    ``calibration_raw`` and ``fused_raw`` are of the unscaled stddev.
    """
    rmse = {m: metrics.RmseAccumulator() for m in NON_LEARNED if m != "oracle"}
    models = {"net": net, "no_aug": no_aug}
    for name, model in models.items():
        if model is not None:
            rmse[name] = metrics.RmseAccumulator()
    oracle = baselines.OracleAccumulator()
    trav_cal = net.trav_calibration if net is not None else None
    risk_raw = risk.RiskAccumulator()
    cal_map = (lambda p: trav_calibration.apply(p, trav_cal)) if trav_cal is not None else None
    dep = trav_cal["dependence"] if trav_cal is not None else "independent"
    risk_cal = risk.RiskAccumulator(transform=cal_map, dependence=dep) if cal_map is not None else None
    by_cells = risk.SplitRisk(("observed", "inferred"), transform=cal_map, dependence=dep)
    by_floor = risk.SplitRisk(("floor_seen", "no_floor", "floor_unknown"), transform=cal_map, dependence=dep)
    by_view = risk.SplitRisk(("floor_in_view", "floor_below_view", "view_unknown", "inferred_in_view",
                              "inferred_below_view", "in_view_policy"), transform=cal_map, dependence=dep)
    trav = metrics.TravAccumulator(
        seed, sinks=[a for a in (risk_raw, risk_cal, by_cells, by_floor, by_view) if a is not None])
    calib = metrics.CalibrationAccumulator()
    calib_raw = metrics.CalibrationAccumulator()
    height = metrics.HeightBandAccumulator()
    invalid = metrics.InvalidAccumulator()
    lattice = metrics.LatticeAccumulator()
    band_order = tuple(b[0] for b in metrics.SENSOR_HEIGHT_BANDS) + metrics.SENSOR_HEIGHT_OTHER
    by_height = metrics.GroupRmseAccumulator(band_order)
    by_sensor = metrics.GroupRmseAccumulator()
    height_source = {"tensor": 0, "label": 0, "unknown": 0}
    scaled = net is not None and bool(net.sigma_scale)
    cell_m = net.spec.cell_size_m if net is not None else PillarSpec().cell_size_m
    fused = fused_metrics.FusedCalibrationAccumulator(cell_size_m=cell_m)
    fused_raw = fused_metrics.FusedCalibrationAccumulator(cell_size_m=cell_m) if scaled else None
    sensors: dict[Path, list] = {}

    def folder_sensors(sample: dict) -> list:
        folder = Path(sample["shard"]).parent
        if folder not in sensors:
            sensors[folder] = manifest_sensors(folder)
        return sensors[folder]

    unreached = {m: 0 for m in INPAINT_NAMES}
    hole_cells = 0
    total = count_samples(shards) if limit is None else min(limit, count_samples(shards))
    n = 0
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        for s in tqdm(iter_samples(shards, limit), total=total, desc="evaluate", unit="sample",
                      disable=not progress):
            label = s["label_mean"]
            base = s["baseline_mean"]
            if base is None:
                raise ValueError(f"{s['shard']} has no `{BASELINE_TENSOR}`")
            if base.shape != label.shape:
                raise ValueError(f"baseline_mean {base.shape} != label_mean {label.shape}")
            sets = metrics.cell_sets(label, s["label_mask"], s["input_observed"])
            hole_cells += int((baselines.holes(base) & sets["both"]).sum())
            jobs = {m: pool.submit(baselines.inpaint, base, m) for m in INPAINT_NAMES}
            base0 = baselines.fill_zero(base)
            rmse["baseline"].add(base0, label, sets)
            oracle.add(base, label, sets)
            band = height.bands(label, s["label_mask"])
            if band is not None:
                height.add("baseline", base0, label, band, sets)
            group_preds = {"baseline": base0}
            h = sample_sensor_height(s)
            for name, model in models.items():
                if model is None:
                    continue
                mean, std, std_raw = model.predict_calibrated(s["points"])
                if mean.shape != label.shape:
                    raise ValueError(f"{name} model output {mean.shape} != label {label.shape}")
                if name == "net":
                    # counted before anything that refuses non-finite values
                    invalid.add(mean, std_raw)
                rmse[name].add(mean, label, sets)
                group_preds[name] = mean
                if band is not None:
                    height.add(name, mean, label, band, sets)
                if name == "net":
                    seen = s["input_observed"] != 0
                    by_cells.set({"observed": seen, "inferred": ~seen})
                    floor = risk.saw_floor(s["points"], h)
                    by_floor.set({"floor_seen": floor is True, "no_floor": floor is False,
                                  "floor_unknown": floor is None})
                    entry = sensor_entry(folder_sensors(s), s["sensor_id"])
                    blind = risk.floor_below_view(
                        s["pose"], h, entry.get("elevation_min_deg") if entry else None,
                        label.shape[-1], cell_m)
                    if blind is None:
                        by_view.set({"floor_in_view": False, "floor_below_view": False, "view_unknown": True,
                                     "inferred_in_view": False, "inferred_below_view": False,
                                     "in_view_policy": False})
                    else:
                        by_view.set({"floor_in_view": ~blind, "floor_below_view": blind, "view_unknown": False,
                                     "inferred_in_view": ~blind & ~seen, "inferred_below_view": blind & ~seen,
                                     "in_view_policy": seen | ~blind})
                    trav.add(mean, std, label, s["label_mask"])
                    calib.add(mean, std, label, sets)
                    calib_raw.add(mean, std_raw, label, sets)
                    lattice.add(mean[0], metrics.flat_floor_mask(label, s["label_mask"]), label[0])
                    if s["pose"] is not None:
                        key = (str(Path(s["shard"]).parent), s["env_id"])
                        args = (s["pose"], label, s["label_mask"], s["input_observed"])
                        fused.add(key, mean, std, *args)
                        if fused_raw is not None:
                            fused_raw.add(key, mean, std_raw, *args)
            tensor_h = s["sensor_height_m"]
            if tensor_h is not None and np.isfinite(tensor_h):
                height_source["tensor"] += 1
            else:
                height_source["label" if h is not None else "unknown"] += 1
            by_height.add(metrics.sensor_height_band(h), group_preds, label, sets)
            names = [entry_name(e) for e in folder_sensors(s)]
            by_sensor.add(sensor_name(names, s["sensor_id"]), group_preds, label, sets)
            for m, job in jobs.items():
                filled, miss = job.result()
                unreached[m] += miss
                rmse[m].add(filled, label, sets)
            n += 1
    if n == 0:
        raise ValueError("no samples to evaluate")

    oracle_rmse = metrics.RmseAccumulator()
    for st in metrics.SETS:
        oracle_rmse.add_sums(st, *oracle.sums(st))
    methods = {}
    for name in ("net", "no_aug", "oracle", "telea", "telea_unscaled", "ns", "baseline"):
        acc = oracle_rmse if name == "oracle" else rmse.get(name)
        if acc is not None:
            methods[name] = acc.result()
    methods["oracle"]["fill"] = {
        f: float(c) for f, c in zip(metrics.FEATURES, oracle.constants())
    }
    out: dict = {
        "methods": methods,
        "samples": n,
        "rmse": "per cell set: mean over the 7 features of the per-feature RMSE over all "
        "cells of the test set (features' units: m, rad)",
        "holes": {
            "evaluated_hole_cells": hole_cells,
            "inpaint_radius_cells": baselines.INPAINT_RADIUS,
            "telea_scale": baselines.TELEA_SCALE,
            "unreached_cells": unreached,
        },
        "height_bands": height.result(),
        "sensor_breakdown": {
            "height_bands": {
                "bands": {name: [lo, hi] for name, lo, hi in metrics.SENSOR_HEIGHT_BANDS},
                "height_source": height_source,
                "groups": by_height.result(),
            },
            "sensors": {"groups": by_sensor.result()},
        },
    }
    if net is not None:
        t = trav.result()
        out["trav_mae"] = t["mean"]
        out["trav_mae_std"] = t["std"]
        out["trav_samples"] = t["samples"]
        rr = risk_raw.result()
        rc = risk_cal.result() if risk_cal is not None else rr
        out["trav_cells"] = rr["cells"]
        out["trav_traversable_share"] = rr["traversable_share"]
        out["trav_calibration"] = trav_cal
        out["trav_brier"] = rc["brier"]
        out["trav_log_loss"] = rc["log_loss"]
        out["risk"] = rc["risk"]["prob"]
        out["risk_det"] = rc["risk"]["det"]
        out["reliability"] = rc["reliability"]
        out["trav_brier_raw"] = rr["brier"]
        out["trav_log_loss_raw"] = rr["log_loss"]
        out["risk_raw"] = rr["risk"]["prob"]
        out["reliability_raw"] = rr["reliability"]
        if risk_cal is not None:
            out["trav_mae_calibrated"] = {"prob": rc["mae"]["prob"]}
        out["risk_by_evidence"] = {
            "what": "the calibrated Prob. (raw without a trav_calibration) and Det. on the same cells, split "
                    "by whether the input had points in the cell (observed / inferred) and by whether the scan "
                    f"held >= {risk.FLOOR_RETURNS_MIN} returns within {risk.FLOOR_BAND_M} m of the floor "
                    "under the sensor (floor_seen / no_floor; floor_unknown without a sensor height), and by "
                    "whether the cell's floor lay in the sensor's field of view or below its lowest beam "
                    "(floor_in_view / floor_below_view, the blind disc; view_unknown without a pose, height "
                    "or beam), the inferred cells of each (inferred_in_view / inferred_below_view), and the "
                    "cells the service's in_view policy costs (in_view_policy: observed, or floor in view)",
            "cells": by_cells.result(),
            "scans": by_floor.result(),
            "view": by_view.result(),
        }
        out["trav_thresholds"] = {
            "seed": seed,
            "ranges": {k: list(v) for k, v in metrics.THRESHOLD_RANGES.items()},
            "weights": "equal (1/5 each) for Det.",
        }
        out["sigma_scale"] = net.sigma_scale
        out["calibration"] = calib.result()
        out["calibration_raw"] = calib_raw.result()
        out["fused"] = fused.result()
        if fused_raw is not None:
            out["fused_raw"] = fused_raw.result()
        out["invalid_values"] = invalid.result()
        out["lattice"] = lattice.result()
    return out


def summary_lines(res: dict) -> list[str]:
    """The printed summary of a results.json body."""
    lines = []

    def g(x, d=3):
        return "n/a" if x is None else f"{x:.{d}f}"

    both = {m: v["both"] for m, v in res["methods"].items()}
    lines.append("RMSE (both): " + ", ".join(f"{m} {v:.4f}" for m, v in both.items() if v is not None))
    if "trav_mae" in res:
        lines.append(f"trav MAE: prob {res['trav_mae']['prob']}, det {res['trav_mae']['det']}")
    for suffix, what in (("_raw", "raw prob"), ("", "calibrated prob")):
        if "trav_brier" + suffix not in res or (not suffix and not res.get("trav_calibration")):
            continue
        b, rk = res["trav_brier" + suffix], res["risk" + suffix]
        fs = ", ".join(f"r={k}: {g(v['false_safe'])} ({100 * (v['declared'] or 0):.1f} % declared)"
                       for k, v in rk.items())
        lines.append(f"trav Brier ({what}): prob {g(b['prob'], 4)}, det {g(b['det'], 4)}; false safe {fs}")

    inv = res.get("invalid_values")
    if inv:
        bad = [f"{f} {d['any']['count']} ({100 * (d['any']['share'] or 0):.2f} %)"
               for f, d in inv["per_feature"].items() if d["any"]["count"]]
        lines.append(f"invalid values: {inv['any_cell']['count']} of {inv['cells']} cells"
                     + (": " + ", ".join(bad) if bad else ""))
    lat = res.get("lattice")
    if lat and lat.get("samples"):
        st = lat["stats"]
        lines.append(
            f"flat-floor terrain ({lat['samples']} samples): span p1-p99 median {g(st['span_p1_p99']['median'], 4)} "
            f"max {g(st['span_p1_p99']['max'], 4)} m, ptp median {g(st['ptp']['median'], 4)} m, "
            f"period 2/4/8 power share median {g(st['spectral_share']['median'])} "
            f"(white noise {g(lat.get('chance_share'))}), target < {lat['target_m']} m")
    sb = res.get("sensor_breakdown")
    if sb:
        for kind, d in (("sensor height", sb["height_bands"]), ("sensor", sb["sensors"])):
            parts = []
            for grp, v in d["groups"].items():
                ms = v["methods"]
                parts.append(f"{grp} (n={v['samples']}): net {g(ms.get('net', {}).get('both'), 4)} / "
                             f"baseline {g(ms.get('baseline', {}).get('both'), 4)}")
            lines.append(f"RMSE (both) by {kind}: " + "; ".join(parts))
    for key, name in (("calibration_raw", "raw σ"), ("calibration", "calibrated σ")):
        c = res.get(key)
        if not c or (key == "calibration" and not res.get("sigma_scale")):
            continue
        pf = c["both"]["per_feature"]
        lines.append(f"within 1σ / mean z² ({name}, all labelled cells): " + ", ".join(
            f"{f} {g(pf[f]['within_1sigma'], 2)}/{g(pf[f]['mean_z2'], 2)}" for f in metrics.FEATURES))
    fu = res.get("fused")
    if fu and fu.get("samples"):
        fb, sb1 = fu["fused"]["both"], fu["single"]["both"]
        lines.append(
            f"fused over <= {fu['k']} samples within {fu['radius_m']} m ({fu['samples']} maps): within 1σ "
            f"{g(fb['within_1sigma'])} (single {g(sb1['within_1sigma'])}), mean z² {g(fb['mean_z2'], 2)} "
            f"(single {g(sb1['mean_z2'], 2)})")
    return lines


def reliability_png(res: dict, path: Path, title: str = "") -> Path:
    """Draws ``res``'s reliability diagram: prob (calibrated where the model
    has a ``trav_calibration``, then also ``prob_raw``) and det."""
    rel = res["reliability"]
    if res.get("trav_calibration"):
        curves = {"prob (calibrated)": rel["prob"], "prob raw": res["reliability_raw"]["prob"]}
    else:
        curves = {"prob": rel["prob"]}
    curves["det"] = rel["det"]
    return risk.reliability_png(path, curves, title)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m unrealnet_train.evaluate",
        description="RMSE of UNRealNet and the paper's baselines, traversability MAE, calibration",
    )
    ap.add_argument("--model", help="ONNX model (net); without it only the baselines are scored")
    ap.add_argument("--no-aug-model", help="ONNX model trained without augmentation")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--env", help="scan file or procedural:SEED to generate test samples from")
    src.add_argument("--data", help="existing shards (with baseline_mean)")
    ap.add_argument("--samples", type=int, help="samples to generate (--env, default 100) "
                    "or the first N to evaluate (--data, default all)")
    ap.add_argument("--seed", type=int, default=0, help="datagen seed and threshold seed")
    ap.add_argument("--split", choices=["all", "test"], default="all",
                    help="datagen region: all (held-out environment) or test (its last 30%%)")
    ap.add_argument("--env-size-m", type=float, help="procedural environment edge (m)")
    ap.add_argument("--env-max-z-m", type=float,
                    help="drop the scan's points above this z first (single-viewpoint scans: the ceiling)")
    ap.add_argument("--out", required=True, help="output folder (results.json)")
    ap.add_argument("--reliability-png", help="reliability diagram to draw (default OUT/reliability.png)")
    ap.add_argument("--threads", type=int, default=2,
                    help="threads for datagen, onnxruntime and the inpainting (default 2)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = not a.no_progress
    net = OnnxModel(a.model, a.threads) if a.model else None
    no_aug = OnnxModel(a.no_aug_model, a.threads) if a.no_aug_model else None
    if a.env:
        n = a.samples or 100
        data_dir = generate(a.env, n, a.seed, a.split, out / "samples", a.env_size_m,
                            threads=a.threads, progress=progress, env_max_z_m=a.env_max_z_m)
        env_name, limit = a.env + crop_note(a.env_max_z_m), None
    else:
        data_dir = Path(a.data)
        env_name, limit = describe_env(data_dir), a.samples
    shards = check_shards(data_dir)
    res = evaluate(shards, net, no_aug, seed=a.seed, limit=limit, progress=progress,
                   threads=a.threads)
    res["env"] = env_name
    res["data"] = str(data_dir)
    res["split"] = a.split if a.env else None
    res["seed"] = a.seed
    if net is not None:
        res["model"] = net.info()
    if no_aug is not None:
        res["no_aug_model"] = no_aug.info()
    path = out / "results.json"
    path.write_text(json.dumps(res, indent=2, allow_nan=False) + "\n")
    print(f"wrote {path}")
    if "reliability" in res:
        png = reliability_png(res, Path(a.reliability_png) if a.reliability_png else out / "reliability.png",
                              title=f"{env_name}"[:60])
        print(f"wrote {png}")
    for line in summary_lines(res):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())

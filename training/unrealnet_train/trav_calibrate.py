"""Fits the monotone calibration of the traversability probability
(metadata ``trav_calibration``, :mod:`unrealnet_train.trav_calibration`)
on a calibration split, and can write it into the model.

    python -m unrealnet_train.trav_calibrate --model M.onnx --data DIR [DIR ...] --out calib.json \\
        [--samples N] [--cells-per-sample C] [--seed S] [--knots K] [--fitted-on TEXT] \\
        [--dependence independent|comonotone] [--lowers-only] \
        [--write-metadata] [--threads T] [--no-progress]
    python -m unrealnet_train.trav_calibrate --model M.onnx --from calib.json --write-metadata
    python -m unrealnet_train.trav_calibrate --model M.onnx --out calib.json \
        --source DIR [share=F] [pose_x_lt=V|median] [pose_x_ge=V|median] [cell_x_lt=V] [cell_x_gt=V] \
        [--source DIR ...]

``--source`` (repeatable, instead of ``--data``) fits on a filtered part of
a folder and/or gives folders set shares of the fit's weight: ``pose_x_*``
keep the samples whose sensor pose x is below / at or above a value
(``median``: the median pose x of that folder's samples), ``cell_x_*`` keep
the cells whose centre's world x is below / above a value (a spatial split
of one scene: neighbouring samples overlap, so splitting samples alone leaves
both halves covering much the same floor); ``share``: the fraction of the
total weight that this source's kept cells carry (given for every source or
for none, summing to 1; without, every cell weighs 1). The critical values
are drawn for every sample of a folder, kept or not, so a cell gets the
same ones as in ``evaluate`` of the whole folder.

Runs the model on the shards of the calibration split (not a test set;
``data/calib2`` of ``training/scripts/calibset_v2.sh``, where the
``sigma_scale`` was fitted) with its ``sigma_scale`` applied, and scores
``prob`` / ``det`` of :class:`metrics.TravAccumulator` (critical values
drawn per sample from ``np.random.default_rng(seed)``, as ``evaluate``
does). A ``trav_calibration`` already in the model is ignored (the fit is
of the unmapped ``prob``) and recorded as ``previous``. Writes
``calib.json``::

    {"trav_calibration": {x, y, method, fitted_on, cells}, "fit": {"blocks", "pooled_blocks"},
     "before": {...}, "after": {...}, "samples", "data", "model", "seed",
     "cells_per_sample", "previous"}

``before`` / ``after``: :meth:`risk.RiskAccumulator.result` of the fitted
cells without and with the map (in-sample). ``--dependence`` (default
``independent``, the paper's product) is how the features' probabilities
combine into the ``p`` that is fitted (and recorded in the map, so that the
service and ``evaluate`` compute the same ``p``); ``--lowers-only`` fits a
map that never raises a probability (:func:`trav_calibration.fit`). ``--write-metadata`` puts the
map into the model's ``unrealnet`` metadata in place (every other key and
the graph kept; the initializers are checked to be byte-identical after
saving).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from . import metrics, risk, trav_calibration

REPO_ROOT = Path(__file__).resolve().parents[2]


class PlacedCellCollector:
    """A :class:`metrics.TravAccumulator` sink keeping every valid cell's
    ``prob``, ``det``, ``gt``, sample index, the sample's pose x and the
    cell centre's world x (NaN without a pose); set :attr:`current` to
    ``(index, pose, cell_size_m)`` before each sample. ``prob`` is computed
    with ``dependence`` (the accumulator reads the attribute)."""

    KEYS = ("prob", "det", "gt", "sample", "pose_x", "cell_x")

    def __init__(self, dependence: str = "independent") -> None:
        self.dependence = dependence
        self.current: tuple[int, np.ndarray | None, float] = (0, None, 0.05)
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in self.KEYS}

    def add(self, prob, det, gt, valid) -> None:
        from .fused_metrics import yaw_of

        valid = np.asarray(valid, dtype=bool)
        idx = np.flatnonzero(valid.ravel())
        i, pose, cs = self.current
        n = valid.shape[-1]
        half = 0.5 * n * cs
        r, c = np.divmod(idx, n)
        xg, yg = half - (r + 0.5) * cs, half - (c + 0.5) * cs  # the grid's x / y (fused_metrics' convention)
        if pose is None:
            px, wx = np.nan, np.full(idx.size, np.nan)
        else:
            a = yaw_of(pose)
            px, wx = float(pose[0]), float(pose[0]) + np.cos(a) * xg - np.sin(a) * yg
        for k, v in (("prob", prob), ("det", det), ("gt", gt)):
            self.parts[k].append(np.asarray(v, dtype=np.float64).ravel()[idx])
        self.parts["sample"].append(np.full(idx.size, i, dtype=np.int64))
        self.parts["pose_x"].append(np.full(idx.size, px))
        self.parts["cell_x"].append(np.asarray(wx, dtype=np.float64))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.parts.items()}


SOURCE_KEYS = ("share", "pose_x_lt", "pose_x_ge", "cell_x_lt", "cell_x_gt")


def parse_source(tokens: list[str]) -> dict:
    """``["DIR", "key=value", ...]`` of ``--source`` as ``{"dir", key: value}``
    (``share`` a float in (0, 1]; ``pose_x_*`` a float or ``"median"``;
    ``cell_x_*`` a float). Raises ValueError naming a bad token."""
    if not tokens:
        raise ValueError("--source wants a folder")
    out: dict = {"dir": tokens[0]}
    for t in tokens[1:]:
        k, eq, v = t.partition("=")
        if not eq or k not in SOURCE_KEYS:
            raise ValueError(f"--source option {t!r}: want key=value with key in {', '.join(SOURCE_KEYS)}")
        if k in out:
            raise ValueError(f"--source option {k} given twice")
        if k.startswith("pose_x") and v == "median":
            out[k] = "median"
            continue
        try:
            x = float(v)
        except ValueError:
            raise ValueError(f"--source option {t!r}: {v!r} is not a number") from None
        if not np.isfinite(x) or (k == "share" and not 0.0 < x <= 1.0):
            raise ValueError(f"--source option {t!r} is out of range")
        out[k] = x
    return out


def source_mask(cells: dict, src: dict) -> tuple[np.ndarray, dict]:
    """The cells of :class:`PlacedCellCollector` ``cells`` that ``src``
    (:func:`parse_source`) keeps, and the thresholds used (medians
    resolved; over the samples, not the cells)."""
    keep = np.ones(cells["gt"].shape, dtype=bool)
    used = {}
    if any(k in src for k in ("pose_x_lt", "pose_x_ge")):
        _, first = np.unique(cells["sample"], return_index=True)
        sample_x = cells["pose_x"][first]
        if not np.isfinite(sample_x).all():
            raise ValueError(f"{src['dir']}: pose_x_* needs every sample to have a pose")
    for k in ("pose_x_lt", "pose_x_ge", "cell_x_lt", "cell_x_gt"):
        if k not in src:
            continue
        v = float(np.median(sample_x)) if src[k] == "median" else src[k]
        used[k] = v
        x = cells["pose_x" if k.startswith("pose") else "cell_x"]
        keep &= (x < v) if k.endswith("_lt") else (x >= v) if k.endswith("_ge") else (x > v)
    return keep, used


def collect_placed(model, shards: list[Path], seed: int = 0, progress: bool = True,
                   dependence: str = "independent") -> tuple[dict, int]:
    """Every valid cell of the model on ``shards`` with its place
    (:class:`PlacedCellCollector`), ``prob`` computed with ``dependence``;
    returns ``(arrays, samples)``."""
    from tqdm import tqdm

    from .evaluate import count_samples, iter_samples

    col = PlacedCellCollector(dependence)
    trav = metrics.TravAccumulator(seed, sinks=[col])
    n = 0
    for s in tqdm(iter_samples(shards), total=count_samples(shards), desc="trav_calibrate", unit="sample",
                  disable=not progress):
        mean, std, _ = model.predict_calibrated(s["points"])
        if mean.shape != s["label_mean"].shape:
            raise ValueError(f"model output {mean.shape} != label {s['label_mean'].shape}")
        col.current = (n, s["pose"], model.spec.cell_size_m)
        trav.add(mean, std, s["label_mean"], s["label_mask"])
        n += 1
    if n == 0:
        raise ValueError("no samples to calibrate on")
    return col.arrays(), n


def source_weights(counts: list[int], shares: list[float | None]) -> np.ndarray | None:
    """Per-cell weights giving each source its share of the total (mean
    weight 1), or None where no source has a share."""
    if all(s is None for s in shares):
        return None
    if any(s is None for s in shares):
        raise ValueError("give share= to every --source or to none")
    if abs(sum(shares) - 1.0) > 1e-9:
        raise ValueError(f"the sources' shares sum to {sum(shares)}, not 1")
    if any(c == 0 for c in counts):
        raise ValueError("a --source with a share keeps no cells")
    total = sum(counts)
    return np.concatenate([np.full(c, s * total / c) for c, s in zip(counts, shares)])


class CellCollector:
    """A :class:`metrics.TravAccumulator` sink keeping the valid cells'
    ``prob``, ``det`` and ``gt`` (at most ``cells_per_sample`` random ones
    per sample, from ``np.random.default_rng(seed)``; None: all), ``prob``
    computed with ``dependence``."""

    def __init__(self, cells_per_sample: int | None = None, seed: int = 0,
                 dependence: str = "independent") -> None:
        self.dependence = dependence
        self.cps = cells_per_sample
        self.rng = np.random.default_rng(seed)
        self.parts: dict[str, list[np.ndarray]] = {"prob": [], "det": [], "gt": []}

    def add(self, prob, det, gt, valid) -> None:
        idx = np.flatnonzero(np.asarray(valid, dtype=bool).ravel())
        if self.cps is not None and idx.size > self.cps:
            idx = np.sort(self.rng.choice(idx, self.cps, replace=False))
        for k, v in (("prob", prob), ("det", det), ("gt", gt)):
            self.parts[k].append(np.asarray(v, dtype=np.float64).ravel()[idx])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.parts.items()}


def collect(model, shards: list[Path], seed: int = 0, limit: int | None = None,
            cells_per_sample: int | None = None, progress: bool = True,
            dependence: str = "independent") -> tuple[dict, int]:
    """The valid cells of the model (an :class:`evaluate.OnnxModel`, its
    sigma-scaled stddev) on ``shards``, ``prob`` computed with
    ``dependence``; returns ``(arrays, samples)``."""
    from tqdm import tqdm

    from .evaluate import count_samples, iter_samples

    col = CellCollector(cells_per_sample, seed + 1, dependence)
    trav = metrics.TravAccumulator(seed, sinks=[col])
    total = count_samples(shards) if limit is None else min(limit, count_samples(shards))
    n = 0
    for s in tqdm(iter_samples(shards, limit), total=total, desc="trav_calibrate", unit="sample",
                  disable=not progress):
        mean, std, _ = model.predict_calibrated(s["points"])
        if mean.shape != s["label_mean"].shape:
            raise ValueError(f"model output {mean.shape} != label {s['label_mean'].shape}")
        trav.add(mean, std, s["label_mean"], s["label_mask"])
        n += 1
    if n == 0:
        raise ValueError("no samples to calibrate on")
    return col.arrays(), n


def scores(cells: dict, cal: dict | None = None) -> dict:
    """:meth:`risk.RiskAccumulator.result` of collected cells (``prob``
    mapped by ``cal``); its ``mae`` is of the pooled cells."""
    acc = risk.RiskAccumulator(transform=(lambda p: trav_calibration.apply(p, cal)) if cal else None)
    acc.add(cells["prob"], cells["det"], cells["gt"], np.ones(cells["gt"].shape, dtype=bool))
    return acc.result()


def _initializer_digests(proto) -> dict[str, str]:
    return {i.name: hashlib.sha256(i.SerializeToString()).hexdigest() for i in proto.graph.initializer}


def write_metadata(path: str | Path, cal: dict, model_version: str | None = None) -> dict:
    """Puts ``cal`` (validated again) into the ``unrealnet`` metadata of the
    model at ``path`` as ``trav_calibration`` (and ``model_version`` when
    given: the metadata changed, the weights did not), in place; other keys,
    the graph and the weights are kept. Returns ``{"initializers", "sha256"}``;
    raises if an initializer changed or onnxruntime cannot load the file."""
    import onnx
    import onnxruntime as ort

    from .data import sha256_file
    from .export import METADATA_KEY

    cal = trav_calibration.parse(cal)
    path = Path(path)
    proto = onnx.load(str(path))
    entries = {e.key: e for e in proto.metadata_props}
    if METADATA_KEY not in entries:
        raise ValueError(f"{path} has no `{METADATA_KEY}` metadata (not exported by this package)")
    before = _initializer_digests(proto)
    graph_before = hashlib.sha256(proto.graph.SerializeToString()).hexdigest()
    meta = json.loads(entries[METADATA_KEY].value)
    meta[trav_calibration.METADATA_KEY] = cal
    if model_version is not None:
        meta["model_version"] = model_version
    entries[METADATA_KEY].value = json.dumps(meta, sort_keys=True)
    tmp = path.with_name(path.name + ".tmp")
    onnx.save_model(proto, str(tmp), save_as_external_data=False)
    saved = onnx.load(str(tmp))
    after = _initializer_digests(saved)
    if after != before or hashlib.sha256(saved.graph.SerializeToString()).hexdigest() != graph_before:
        tmp.unlink()
        raise RuntimeError(f"saving {path} changed its graph or initializers; the model was left as it was")
    sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
    got = json.loads(sess.get_modelmeta().custom_metadata_map[METADATA_KEY])
    if trav_calibration.parse(got.get(trav_calibration.METADATA_KEY)) != cal:
        tmp.unlink()
        raise RuntimeError(f"{tmp}: the written trav_calibration does not read back")
    tmp.replace(path)
    return {"initializers": len(before), "sha256": sha256_file(path)}


def describe(data: list[str], samples: int, seed: int, cps: int | None) -> str:
    """The default ``fitted_on`` text."""
    def rel(d: str) -> str:
        p = Path(d).resolve()
        try:
            return str(p.relative_to(REPO_ROOT))
        except ValueError:
            return str(d)

    return (f"{', '.join(rel(d) for d in data)}: {samples} samples, "
            f"{'all' if cps is None else f'up to {cps}'} valid cells each; p = prod Phi((c - mu) / "
            f"(sigma_scale * sigma)) with critical values drawn per sample uniformly from "
            f"unrealnet_train.metrics.THRESHOLD_RANGES (seed {seed})")


def _line(name: str, r: dict) -> str:
    b, rk = r["brier"], r["risk"]["prob"]

    def g(x):
        return "n/a" if x is None else f"{x:.3f}"

    return (f"{name}: Brier prob {b['prob']:.4f} det {b['det']:.4f}, log loss prob {r['log_loss']['prob']:.3f}; "
            + ", ".join(f"false safe r={k} {g(v['false_safe'])} ({100 * (v['declared'] or 0):.1f} % declared)"
                        for k, v in rk.items()))


def main(argv: list[str] | None = None) -> int:
    from .data import find_shards
    from .evaluate import OnnxModel

    ap = argparse.ArgumentParser(
        prog="python -m unrealnet_train.trav_calibrate",
        description="Isotonic calibration of the traversability probability, fitted on a calibration split",
    )
    ap.add_argument("--model", required=True, help="ONNX model (its sigma_scale is applied)")
    ap.add_argument("--data", nargs="+", help="shard folder(s) of the calibration split (not a test set)")
    ap.add_argument("--source", nargs="+", action="append", metavar="DIR [key=value]",
                    help="instead of --data (repeatable): a folder with options " + ", ".join(SOURCE_KEYS)
                    + " (see the module doc)")
    ap.add_argument("--out", help="calib.json to write")
    ap.add_argument("--from", dest="from_json", help="a calib.json already fitted: write its map (--write-metadata)")
    ap.add_argument("--samples", type=int, help="use only the first N samples")
    ap.add_argument("--cells-per-sample", type=int, default=0,
                    help="random valid cells per sample (0: all, the default)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the critical values (and the cell subsampling)")
    ap.add_argument("--knots", type=int, default=trav_calibration.MAX_KNOTS,
                    help=f"most knots of the map ({trav_calibration.MIN_KNOTS}-{trav_calibration.MAX_KNOTS})")
    ap.add_argument("--fitted-on", help="the map's fitted_on text (default: data, samples, protocol)")
    ap.add_argument("--dependence", choices=trav_calibration.DEPENDENCES, default=trav_calibration.DEPENDENCES[0],
                    help="how the features' probabilities combine into the fitted p: independent (the paper's "
                    "product, the default) or comonotone (their minimum)")
    ap.add_argument("--lowers-only", action="store_true",
                    help="fit a map that never raises a probability (it only corrects over-confidence)")
    ap.add_argument("--write-metadata", action="store_true",
                    help="write the map into --model's metadata in place (weights untouched)")
    ap.add_argument("--model-version", help="with --write-metadata: also set the metadata's model_version")
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)

    if a.from_json:
        if not a.write_metadata:
            ap.error("--from only makes sense with --write-metadata")
        cal = trav_calibration.parse(json.loads(Path(a.from_json).read_text())[trav_calibration.METADATA_KEY])
        w = write_metadata(a.model, cal, a.model_version)
        print(f"wrote {trav_calibration.METADATA_KEY} ({len(cal['x'])} knots) into {a.model}: "
              f"{w['initializers']} initializers unchanged, sha256 {w['sha256']}")
        return 0
    if not (a.data or a.source) or not a.out:
        ap.error("--data (or --source) and --out are required (or --from calib.json --write-metadata)")
    if a.data and a.source:
        ap.error("give --data or --source, not both")

    model = OnnxModel(a.model, a.threads)
    if a.source:
        return _main_sources(a, model)
    shards = find_shards([Path(d) for d in a.data])
    cps = a.cells_per_sample or None
    cells, n = collect(model, shards, a.seed, a.samples, cps, not a.no_progress, a.dependence)
    fitted_on = a.fitted_on or describe(a.data, n, a.seed, cps)
    cal, info = trav_calibration.fit(cells["prob"], cells["gt"], fitted_on, a.knots,
                                     dependence=a.dependence, lowers_only=a.lowers_only)
    out = {
        trav_calibration.METADATA_KEY: cal,
        "fit": info,
        "before": scores(cells),
        "after": scores(cells, cal),
        "samples": n,
        "data": [str(d) for d in a.data],
        "model": model.info(),
        "seed": a.seed,
        "cells_per_sample": cps,
        "previous": model.trav_calibration,
    }
    path = Path(a.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    print(f"wrote {path} ({n} samples, {cal['cells']} cells, {info['blocks']} PAV blocks, {len(cal['x'])} knots)")
    print(_line("before", out["before"]))
    print(_line("after (in-sample)", out["after"]))
    if a.write_metadata:
        w = write_metadata(a.model, cal, a.model_version)
        print(f"wrote {trav_calibration.METADATA_KEY} into {a.model}: {w['initializers']} initializers "
              f"unchanged, sha256 {w['sha256']}")
    return 0


def _main_sources(a, model) -> int:
    """``main`` with ``--source``: cells of every source kept by its
    filters, weighted by the shares, fitted as one set."""
    from .data import find_shards

    try:
        srcs = [parse_source(t) for t in a.source]
    except ValueError as e:
        raise SystemExit(f"trav_calibrate: {e}") from None
    keys = ("prob", "det", "gt")
    parts, records, samples = [], [], 0
    for src in srcs:
        cells, n = collect_placed(model, find_shards([Path(src["dir"])]), a.seed, not a.no_progress, a.dependence)
        keep, used = source_mask(cells, src)
        kept = {k: cells[k][keep] for k in keys}
        parts.append(kept)
        samples += n
        cx = cells["cell_x"][keep]
        records.append({"dir": src["dir"], "samples": n, "samples_kept": int(np.unique(cells["sample"][keep]).size),
                        "cells": int(keep.sum()), "share": src.get("share"), "filters": used,
                        "cell_x_range": [float(np.nanmin(cx)), float(np.nanmax(cx))] if cx.size and np.isfinite(cx).any()
                        else None})
    w = source_weights([r["cells"] for r in records], [r["share"] for r in records])
    cells = {k: np.concatenate([p[k] for p in parts]) for k in keys}
    if cells["gt"].size == 0:
        raise SystemExit("trav_calibrate: the sources keep no cells")
    fitted_on = a.fitted_on or ("; ".join(
        f"{r['dir']}: {r['cells']} valid cells of {r['samples_kept']}/{r['samples']} samples"
        + "".join(f", {k} {v:.3f}" for k, v in r["filters"].items())
        + (f", {100 * r['share']:g} % of the weight" if r["share"] is not None else "") for r in records)
        + f"; critical values as evaluate (seed {a.seed})")
    cal, info = trav_calibration.fit(cells["prob"], cells["gt"], fitted_on, a.knots, w=w,
                                     dependence=a.dependence, lowers_only=a.lowers_only)
    out = {
        trav_calibration.METADATA_KEY: cal,
        "fit": info,
        "before": scores(cells),
        "after": scores(cells, cal),
        "samples": samples,
        "sources": records,
        "model": model.info(),
        "seed": a.seed,
        "previous": model.trav_calibration,
    }
    path = Path(a.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    print(f"wrote {path} ({cal['cells']} cells of {len(records)} sources, {info['blocks']} PAV blocks, "
          f"{len(cal['x'])} knots)")
    print(_line("before", out["before"]))
    print(_line("after (in-sample, unweighted)", out["after"]))
    if a.write_metadata:
        w_ = write_metadata(a.model, cal, a.model_version)
        print(f"wrote {trav_calibration.METADATA_KEY} into {a.model}: {w_['initializers']} initializers "
              f"unchanged, sha256 {w_['sha256']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

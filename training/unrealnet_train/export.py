"""Exporting a trained UNRealNet to a single-file ONNX model for the service.

    python -m unrealnet_train.export --checkpoint RUN_DIR/checkpoint.pt \\
        --out models/unrealnet-v1.onnx [--model-version 1.0.0] [--name unrealnet-v1]

The graph (opset 18, weights embedded in the one file, batch 1):

* inputs `points` float32 [N, 8] (the pillar values of `pillars.pillarize`,
  N dynamic) and `cell_index` int64 [N] (`row * 140 + col`);
* outputs `mean` and `stddev`, float32 [1, 7, 140, 140], in m / rad, frame G
  (gravity-aligned sensor frame, heights relative to the sensor), features in
  the order terrain, elevation, step, local_slope, local_rough, slope, rough.

`metadata_props["unrealnet"]` holds the JSON self-description the Rust
`src/model/metadata.rs` reads (format, names, features and units, grid, pillar
spec, inputs, outputs, dataset manifest hashes, training summary) and `split`:
where the graph may be cut so that the service runs the PointNet and the
cell max-pool itself (the tensor that holds the pooled grid and the names of
the PointNet's initializers, see :func:`pointnet_split`). The file keeps the
whole graph: the service cuts it at load time, and the whole graph stays the
reference the cut is checked against.

    python -m unrealnet_train.export --annotate-split models/unrealnet-v1.onnx

adds (or renews) `split` in an already exported model without touching its
graph or weights.

After writing, the file is checked: loaded with onnx (checker) and with
onnxruntime, whose outputs must match torch's eval outputs within `--atol`
(1e-4) on a real-ish input (the first sample of the checkpoint's data when it
is still there, else a synthetic floor, wall and box scene), and on a second
input of another size (the point axis is dynamic).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import FEATURES
from .model import HEADS_VERSION, UPSAMPLING, ModelConfig, UNRealNet
from .pillars import PILLAR_FEATURE_NAMES, PillarSpec, pillarize

METADATA_KEY = "unrealnet"
METADATA_FORMAT_VERSION = 1
OPSET = 18
FRAME = ("G: gravity-aligned sensor frame (origin at the sensor, x heading, y left, z up, metres); "
         "row-major cells, row 0 = largest x, col 0 = largest y; heights relative to the sensor")


class ExportModel(nn.Module):
    """Batch-1 wrapper: (points [N, 8], cell_index [N]) -> (mean, stddev) [1, 7, 140, 140]."""

    def __init__(self, model: UNRealNet):
        super().__init__()
        self.model = model

    def forward(self, points: torch.Tensor, cell_index: torch.Tensor):
        return self.model(points, cell_index, 1)


def _export_graph(wrapper: nn.Module, f_t: torch.Tensor, c_t: torch.Tensor, out: Path, say) -> str:
    """Writes the graph to `out` (one file); returns which exporter did it.

    The torch.export-based exporter (`dynamo=True`) is tried first: it gives a
    clean static graph (Gemm, Conv, ScatterElements(max), ...) with no
    shape-merge warnings in onnxruntime. The TorchScript exporter
    (`dynamo=False`) is the fallback; its scatter_reduce lowering adds `If`
    nodes and a folded 2.5 MB zero tensor, and onnxruntime warns about its
    shape annotations, but the outputs are the same.
    """
    kw = dict(opset_version=OPSET, input_names=["points", "cell_index"], output_names=["mean", "stddev"])
    try:
        n = torch.export.Dim("N", min=1)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*axis name: N will not be used.*")
            torch.onnx.export(wrapper, (f_t, c_t), str(out), dynamo=True, external_data=False,
                              dynamic_shapes=({0: n}, {0: n}), verbose=False, **kw)
        return "dynamo"
    except Exception as e:  # noqa: BLE001 - any exporter failure falls back
        say(f"torch.export-based ONNX export failed ({type(e).__name__}: {e}); using the TorchScript exporter")
    with torch.no_grad():
        torch.onnx.export(wrapper, (f_t, c_t), str(out), dynamo=False,
                          dynamic_axes={"points": {0: "N"}, "cell_index": {0: "N"}}, do_constant_folding=True, **kw)
    return "torchscript"


SPLIT_VERSION = 1


def pointnet_split(graph) -> dict:
    """The `split` metadata of an exported graph: the PointNet (Div by the
    input scales, then one Gemm) feeding the ScatterElements(max) into zeros
    that is the cell-wise max pool. Raises ValueError when the graph does not
    have that shape (e.g. a two-layer PointNet)."""
    from onnx import helper, numpy_helper

    producer = {o: n for n in graph.node for o in n.output}
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    pools = [n for n in graph.node if n.op_type == "ScatterElements"]
    if len(pools) != 1:
        raise ValueError(f"expected one ScatterElements (the cell max-pool), found {len(pools)}")
    pool = pools[0]
    attrs = {a.name: helper.get_attribute_value(a) for a in pool.attribute}
    gemm = producer.get(pool.input[2])
    div = producer.get(gemm.input[0]) if gemm is not None else None
    if attrs.get("reduction") != b"max" or gemm is None or gemm.op_type != "Gemm" or div is None \
            or div.op_type != "Div" or div.input[0] != "points":
        raise ValueError("the pool is not ScatterElements(max) of Gemm(Div(points, scale), W, b)")
    g = {a.name: helper.get_attribute_value(a) for a in gemm.attribute}
    if g.get("transA", 0) or g.get("transB", 0) or g.get("alpha", 1.0) != 1.0 or g.get("beta", 1.0) != 1.0:
        raise ValueError(f"the PointNet Gemm has attributes {g}; expected plain A @ B + C")
    scale, weight, bias = div.input[1], gemm.input[1], gemm.input[2]
    for name in (scale, weight, bias):
        if name not in inits:
            raise ValueError(f"the PointNet's `{name}` is not an initializer")
    cin, channels = inits[weight].shape
    return {
        "version": SPLIT_VERSION,
        "grid": {
            "tensor": pool.output[0],
            "shape": [None, int(channels)],
            "layout": "cells x channels, cell = row * cells_per_side + col; max(0, max of the cell's points' "
                      "PointNet outputs) per channel, empty cells 0",
        },
        "pointnet": {
            "input_scale": scale, "weight": weight, "bias": bias,
            "inputs": int(cin), "channels": int(channels),
            "formula": "y = (x / input_scale) @ weight + bias, weight [inputs, channels]",
        },
    }


def annotate_split(path: str | Path) -> dict:
    """Adds (or renews) `split` in the metadata of the model at `path`; the
    graph and weights are left as they are. Returns the split."""
    import onnx

    proto = onnx.load(str(path))
    entries = {e.key: e for e in proto.metadata_props}
    if METADATA_KEY not in entries:
        raise ValueError(f"{path} has no `{METADATA_KEY}` metadata (not exported by this package)")
    meta = json.loads(entries[METADATA_KEY].value)
    split = pointnet_split(proto.graph)
    split["grid"]["shape"][0] = meta["grid"]["cells_per_side"] ** 2
    meta["split"] = split
    entries[METADATA_KEY].value = json.dumps(meta, sort_keys=True)
    onnx.save_model(proto, str(path), save_as_external_data=False)
    return split


def load_checkpoint(path: str | Path) -> tuple[UNRealNet, dict]:
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = UNRealNet(ModelConfig.from_dict(ck["model_config"]))
    model.load_state_dict(ck["model"])
    model.eval()
    return model, ck


def synthetic_cloud(seed: int = 0, n: int = 60000) -> np.ndarray:
    """A real-ish cloud in G (float32 [n, 3], m): floor 0.6 m below the
    sensor with 1 cm noise, a wall at x = 2.5 m, a 0.3 m box, far clutter."""
    rng = np.random.default_rng(seed)
    k = n // 4
    floor = np.c_[rng.uniform(-4, 4, 2 * k), rng.uniform(-4, 4, 2 * k), -0.6 + rng.normal(0, 0.01, 2 * k)]
    wall = np.c_[2.5 + rng.normal(0, 0.005, k // 2), rng.uniform(-3, 3, k // 2), rng.uniform(-0.6, 1.5, k // 2)]
    box = np.c_[rng.uniform(-1.5, -1.0, k // 2), rng.uniform(0.5, 1.0, k // 2), np.full(k // 2, -0.3)]
    far = rng.uniform(-20, 20, (n - 3 * k, 3))
    return np.concatenate([floor, wall, box, far]).astype(np.float32)


def example_cloud(ck: dict) -> tuple[np.ndarray, str]:
    for d in ck.get("data_dirs", []):
        try:
            from .data import load_shards

            ds = load_shards([d], max_samples=1)
            if len(ds):
                return ds.points(0), f"the first sample of {d}"
        except (FileNotFoundError, OSError, KeyError, ValueError):
            continue
    return synthetic_cloud(), "a synthetic floor / wall / box cloud"


def trained_on(ck: dict) -> dict:
    """Sensor heights and sensors of the training data, from the manifests of
    the checkpoint's data folders (those still on disk)."""
    heights, sensors, folders = [], set(), 0
    # the manifest keys are the folders as given to train, relative to where
    # it ran (usually the repository root)
    repo = Path(__file__).resolve().parents[2]
    for folder in (ck.get("dataset_manifest_sha256") or {}):
        m = next((c / "manifest.json" for c in (Path(folder), repo / folder) if (c / "manifest.json").is_file()), None)
        if m is None:
            continue
        folders += 1
        man = json.loads(m.read_text())
        h = (man.get("dataset") or {}).get("sensor_height_m")
        if h:
            heights.append(h)
        for sensor in man.get("sensors") or [man.get("sensor")]:
            if isinstance(sensor, dict) and sensor.get("name"):
                sensors.add(sensor["name"])
    out = {"manifests_read": folders, "sensors": sorted(sensors)}
    if heights:
        out["sensor_height_m"] = [min(h[0] for h in heights), max(h[1] for h in heights)]
    return out


def build_metadata(ck: dict, name: str, model_version: str, spec: PillarSpec, summary: dict | None,
                   sigma_scale: dict | None = None) -> dict:
    """The model's metadata JSON. `sigma_scale` (feature -> factor, from
    `unrealnet_train.calibrate`) is the post-hoc stddev calibration that the
    service and `evaluate` apply to the graph's stddev output."""
    n = spec.cells_per_side
    training = summary if summary is not None else ck.get("summary", {})
    training = {k: v for k, v in training.items() if k != "history"} if isinstance(training, dict) else {}
    return {
        "format": "unrealnet-model",
        "format_version": METADATA_FORMAT_VERSION,
        "model_version": model_version,
        "name": name,
        "architecture": "UNRealNet (PointNet + cell-wise max pool + UNet, factorised Gaussian heads)",
        "features": [{"name": f, "unit": u} for f, u in FEATURES],
        "grid": {"cell_size_m": spec.cell_size_m, "cells_per_side": n, "centre_xy_m": [0.0, 0.0], "frame": FRAME},
        "pillar": {**spec.to_json(), "value_names": list(PILLAR_FEATURE_NAMES)},
        "inputs": {
            "points": {"shape": ["N", len(PILLAR_FEATURE_NAMES)], "dtype": "float32",
                       "content": "pillar values per kept point (pillar.value_names)"},
            "cell_index": {"shape": ["N"], "dtype": "int64", "content": f"row * {n} + col of each point"},
        },
        "outputs": {
            "mean": {"shape": [1, len(FEATURES), n, n], "dtype": "float32", "content": "Gaussian mean per feature, m / rad"},
            "stddev": {"shape": [1, len(FEATURES), n, n], "dtype": "float32", "content": "Gaussian stddev per feature, m / rad"},
        },
        "heads": {"version": HEADS_VERSION, "valid_by_construction": [
            "step >= 0", "elevation = terrain + step", "local_slope, slope in [0, pi/2]",
            "local_rough, rough >= 0", "stddev > 0"]},
        "upsampling": UPSAMPLING,
        # the architecture's knobs (ModelConfig): what `warmstart.model_from_onnx` builds
        "model_config": ck.get("model_config"),
        "trained_on": trained_on(ck),
        "sigma_scale": {f: float(sigma_scale[f]) for f, _ in FEATURES} if sigma_scale else None,
        "dataset_manifest_sha256": ck.get("dataset_manifest_sha256", {}),
        "training": training,
    }


def export(checkpoint: str | Path, out: str | Path, name: str = "unrealnet-v1", model_version: str = "1.0.0",
           atol: float = 1e-4, summary_path: str | Path | None = None, verbose: bool = True,
           sigma_scale: dict | None = None) -> dict:
    """Exports, embeds the metadata, verifies with onnxruntime; returns a report."""
    import onnx
    import onnxruntime as ort

    say = (lambda *a: print(*a, file=sys.stderr)) if verbose else (lambda *a: None)
    model, ck = load_checkpoint(checkpoint)
    spec = PillarSpec(**{k: ck["pillar_spec"][k] for k in ("cells_per_side", "cell_size_m", "z_min_m", "z_max_m", "version")}) \
        if "pillar_spec" in ck else PillarSpec()
    if summary_path is None:
        cand = Path(checkpoint).with_name("summary.json")
        summary_path = cand if cand.is_file() else None
    summary = json.loads(Path(summary_path).read_text()) if summary_path else None

    cloud, what = example_cloud(ck)
    feats, cells = pillarize(cloud, spec)
    f_t, c_t = torch.from_numpy(feats), torch.from_numpy(cells)
    wrapper = ExportModel(model).eval()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    exporter = _export_graph(wrapper, f_t, c_t, out, say)
    proto = onnx.load(str(out))
    meta = build_metadata(ck, name, model_version, spec, summary, sigma_scale)
    meta["split"] = pointnet_split(proto.graph)
    meta["split"]["grid"]["shape"][0] = spec.cell_count
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(meta, sort_keys=True)
    proto.producer_name = "unrealnet_train.export"
    proto.model_version = int(model_version.split(".")[0]) if model_version.split(".")[0].isdigit() else 0
    onnx.save_model(proto, str(out), save_as_external_data=False)
    opsets = {o.domain or "ai.onnx": o.version for o in proto.opset_import}
    if opsets.get("ai.onnx") != OPSET:
        raise RuntimeError(f"exported opset {opsets}, expected {OPSET}")
    onnx.checker.check_model(str(out))
    data_files = [p.name for p in out.parent.glob(out.name + ".data")]
    if data_files:
        raise RuntimeError(f"export wrote external data {data_files}; expected one file")

    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    report = {"out": str(out), "bytes": out.stat().st_size, "exporter": exporter, "opset": OPSET,
              "input": what, "checks": []}
    cloud2 = synthetic_cloud(seed=1, n=20000)
    for label, (f, c) in [(what, (feats, cells)), ("a second cloud of another size", pillarize(cloud2, spec))]:
        with torch.no_grad():
            tm, ts = wrapper(torch.from_numpy(f), torch.from_numpy(c))
        om, os_ = sess.run(["mean", "stddev"], {"points": f, "cell_index": c})
        dm = float(np.abs(om - tm.numpy()).max())
        ds = float(np.abs(os_ - ts.numpy()).max())
        ok = dm <= atol and ds <= atol and om.shape == (1, len(FEATURES), spec.cells_per_side, spec.cells_per_side)
        report["checks"].append({"input": label, "points": int(len(f)), "max_abs_diff_mean": dm,
                                 "max_abs_diff_stddev": ds, "ok": bool(ok)})
        say(f"onnxruntime vs torch on {label} ({len(f)} points): max |diff| mean {dm:.2e}, stddev {ds:.2e} "
            f"(atol {atol:g}) -> {'ok' if ok else 'MISMATCH'}")
        if not ok:
            raise RuntimeError(f"onnxruntime output differs from torch on {label}: mean {dm}, stddev {ds}")
    say(f"wrote {out} ({report['bytes'] / 1e6:.2f} MB, opset {OPSET}, {exporter} exporter, metadata key '{METADATA_KEY}')")
    return report


def read_metadata(path: str | Path) -> dict:
    """The `unrealnet` metadata JSON of an exported model (via onnxruntime)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return json.loads(sess.get_modelmeta().custom_metadata_map[METADATA_KEY])


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="python -m unrealnet_train.export", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint")
    p.add_argument("--out")
    p.add_argument("--annotate-split", metavar="MODEL", default=None,
                   help="add the `split` metadata to an exported MODEL in place (no checkpoint needed)")
    p.add_argument("--model-version", default="1.0.0")
    p.add_argument("--name", default="unrealnet-v1")
    p.add_argument("--summary", default=None, help="summary.json (default: next to the checkpoint)")
    p.add_argument("--atol", type=float, default=1e-4)
    p.add_argument("--sigma-scale", default=None,
                   help="calibration JSON of `python -m unrealnet_train.calibrate` (its `sigma_scale` object)")
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    if a.annotate_split:
        split = annotate_split(a.annotate_split)
        print(json.dumps(split, indent=2))
        return split
    if not (a.checkpoint and a.out):
        p.error("--checkpoint and --out are required (or --annotate-split MODEL)")
    torch.set_num_threads(a.threads)
    scales = None
    if a.sigma_scale:
        cal = json.loads(Path(a.sigma_scale).read_text())
        scales = cal.get("sigma_scale", cal)
        missing = [f for f, _ in FEATURES if f not in scales]
        if missing:
            raise SystemExit(f"--sigma-scale {a.sigma_scale}: no scale for {missing}")
    report = export(a.checkpoint, a.out, a.name, a.model_version, a.atol, a.summary, sigma_scale=scales)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()

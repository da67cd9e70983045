"""evaluate.py and report.py end to end, with a tiny ONNX model.

The tiny model scatters the points' mean z into every feature layer and
predicts sigma = 0.1: the right interface (inputs ``points`` [N, 8] and
``cell_index`` [N], outputs ``mean`` / ``stddev`` [1, 7, 140, 140]), no
training.
"""

import hashlib
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

from unrealnet_train import evaluate as E
from unrealnet_train import report as R
from unrealnet_train.metrics import FEATURES, SETS
from unrealnet_train.pillars import PillarSpec, occupancy, pillarize

SIDE = 140


class _Tiny(torch.nn.Module):
    def __init__(self, offset: float = 0.0):
        super().__init__()
        self.offset = offset

    def forward(self, points, cell_index):
        z = points[:, 2]
        s = torch.zeros(SIDE * SIDE, dtype=points.dtype).scatter_add(0, cell_index, z)
        c = torch.zeros(SIDE * SIDE, dtype=points.dtype).scatter_add(0, cell_index, torch.ones_like(z))
        m = (s / c.clamp(min=1.0)).reshape(1, 1, SIDE, SIDE).expand(1, 7, SIDE, SIDE)
        return m + self.offset, m * 0.0 + 0.1


def _export(path, offset):
    torch.onnx.export(
        _Tiny(offset),
        (torch.zeros(5, 8), torch.zeros(5, dtype=torch.int64)),
        str(path),
        input_names=["points", "cell_index"],
        output_names=["mean", "stddev"],
        dynamic_axes={"points": {0: "n"}, "cell_index": {0: "n"}},
        opset_version=17,
        dynamo=False,
    )


def make_tiny_onnx(path, offset=0.0, name="tiny", **metadata):
    import onnx

    with warnings.catch_warnings():  # the legacy exporter's deprecation notices
        warnings.simplefilter("ignore")
        _export(path, offset)
    model = onnx.load(str(path))
    prop = model.metadata_props.add()
    prop.key = "unrealnet"
    prop.value = json.dumps(
        {"name": name, "model_version": "0.0.1", "features": [{"name": f, "unit": "m"} for f in FEATURES],
         "pillar": PillarSpec().to_json(), **metadata}
    )
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    return make_tiny_onnx(d / "net.onnx"), make_tiny_onnx(d / "noaug.onnx", 0.05, "noaug")


def write_synthetic_shards(folder, k=3, seed=0, baseline=True, extra=None, manifest=None, flat=False):
    """A shard of ``k`` synthetic samples: a tilted floor with a box, and a
    baseline map that is the label plus noise on observed cells. ``extra``
    tensors are added to (or replace those of) the shard, ``manifest`` keys
    to its manifest.json. ``flat``: step, slopes and roughs 0 (a flat floor)."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    pts, offs = [], [0]
    labels, masks, obs, bases = [], [], [], []
    r, c = np.mgrid[0:SIDE, 0:SIDE]
    for i in range(k):
        n = 4000
        xy = rng.uniform(-3.4, 3.4, (n, 2)) * rng.uniform(0.2, 1.0, (n, 1))
        z = -0.6 + 0.02 * xy[:, 0] + rng.normal(0, 0.01, n)
        p = np.column_stack([xy, z]).astype(np.float32)
        pts.append(p)
        offs.append(offs[-1] + n)
        _, cell = pillarize(p)
        o = occupancy(cell)
        ground = (-0.6 + 0.02 * (3.5 - (r + 0.5) * 0.05)).astype(np.float32)
        lab = np.stack([ground, ground + 0.01 * i] + [np.full_like(ground, 0.0 if flat else 0.02 * f)
                                                      for f in range(5)])
        mask = np.ones((SIDE, SIDE), np.uint8)
        mask[:, :10] = 0
        lab[:, mask == 0] = np.nan
        base = lab + rng.normal(0, 0.01, lab.shape).astype(np.float32)
        base[:, o == 0] = np.nan
        base[2, :5] = np.nan  # a hole on observed cells too
        labels.append(lab)
        masks.append(mask)
        obs.append(o)
        bases.append(base)
    tensors = {
        "points": np.concatenate(pts),
        "point_offsets": np.array(offs, np.int64),
        "label_mean": np.stack(labels).astype(np.float32),
        "label_mask": np.stack(masks),
        "input_observed": np.stack(obs),
        "pose": np.zeros((k, 7)),
        "env_id": np.zeros(k, np.int32),
    }
    if baseline:
        tensors["baseline_mean"] = np.stack(bases).astype(np.float32)
    tensors.update(extra or {})
    save_file(tensors, str(folder / "shard-00000.safetensors"))
    (folder / "manifest.json").write_text(
        json.dumps({"samples": k, "environment": {"name": "synthetic ramp"}, **(manifest or {})})
    )
    return folder


def check_schema(res, samples, with_no_aug):
    want = {"net", "oracle", "telea", "ns", "baseline"} | ({"no_aug"} if with_no_aug else set())
    assert want <= set(res["methods"])
    assert ("no_aug" in res["methods"]) == with_no_aug
    for name, m in res["methods"].items():
        for s in SETS:
            assert isinstance(m[s], float), (name, s)
            assert set(m["per_feature"][s]) == set(FEATURES)
    assert isinstance(res["trav_mae"]["prob"], float)
    assert isinstance(res["trav_mae"]["det"], float)
    assert 0.0 <= res["trav_mae"]["prob"] <= 1.0 and 0.0 <= res["trav_mae"]["det"] <= 1.0
    assert set(res["trav_mae_std"]) == {"prob", "det"}
    for s in SETS:
        cal = res["calibration"][s]
        assert {"within_1sigma", "within_2sigma", "mean_z2", "per_feature"} <= set(cal)
    assert res["samples"] == samples
    assert res["model"]["name"] == "tiny" and len(res["model"]["sha256"]) == 64
    assert res["model"]["version"] == "0.0.1"
    # the oracle's fill is the RMSE-minimising constant: never worse than 0 on "both"
    for f in FEATURES:
        o = res["methods"]["oracle"]["per_feature"]["both"][f]
        b = res["methods"]["baseline"]["per_feature"]["both"][f]
        assert o <= b + 1e-9


def test_evaluate_synthetic_shards_and_report(tmp_path, models):
    net, noaug = models
    data = write_synthetic_shards(tmp_path / "data", k=3)
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--no-aug-model", str(noaug), "--data", str(data),
                   "--seed", "4", "--out", str(out), "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    check_schema(res, 3, with_no_aug=True)
    assert res["env"] == "synthetic ramp"
    assert res["model"]["sha256"] == hashlib.sha256(net.read_bytes()).hexdigest()
    assert res["holes"]["unreached_cells"] == {"telea": 0, "telea_unscaled": 0, "ns": 0}
    hb = res["height_bands"]
    assert set(hb["methods"]) == {"net", "no_aug", "baseline"} and hb["samples"] + hb["skipped_samples"] == 3
    for m in hb["methods"].values():  # the bands partition the cells with a terrain label
        assert sum(b["cells"] for b in m["both"].values()) == res["methods"]["net"]["cells"]["both"]["terrain"]

    # same seed, same numbers
    out2 = tmp_path / "eval2"
    E.main(["--model", str(net), "--data", str(data), "--seed", "4", "--out", str(out2),
            "--no-progress"])
    res2 = json.loads((out2 / "results.json").read_text())
    assert res2["trav_mae"] == res["trav_mae"]
    assert res2["methods"]["net"] == res["methods"]["net"]
    assert "no_aug" not in res2["methods"]

    notes = tmp_path / "notes.md"
    notes.write_text("Trained for 1 minute.\n")
    md = tmp_path / "results.md"
    assert R.main(["--results", f"synth={out / 'results.json'}", "--results",
                   f"synth2={out2 / 'results.json'}", "--out", str(md), "--notes", str(notes)]) == 0
    text = md.read_text()
    assert "| synth | net (ours) |" in text and "| no aug |" in text
    assert "0.2326" in text and "0.3000" in text
    assert "**" in text and "Verdict" in text and "within 1σ" in text
    assert "Trained for 1 minute." in text
    assert "## Where the height error is" in text and "| synth | below (< -0.5 m) |" in text
    # the tiny model is no good: the verdict must say so
    assert "**MISSED**" in text and "Targets missed" in text

    # the figures of issue 14
    inv = res["invalid_values"]
    assert inv["cells"] == 3 * SIDE * SIDE and inv["samples"] == 3
    # the tiny model puts the points' mean z (about -0.6) in every layer:
    # negative steps, slopes and roughs wherever there are points, none elsewhere
    assert inv["per_feature"]["step"]["range"]["count"] > 0
    assert inv["per_feature"]["elevation"]["range"]["count"] == 0  # elevation == terrain
    assert inv["per_feature"]["terrain"]["bad_stddev"]["count"] == 0
    lat = res["lattice"]
    assert lat["samples"] + lat["skipped_samples"] == 3 and lat["headline"] == "span_p1_p99"
    sb = res["sensor_breakdown"]
    # old shards: no sensor_height_m, so from the label (0.6 m under the sensor at the centre)
    assert sb["height_bands"]["height_source"] == {"tensor": 0, "label": 3, "unknown": 0}
    assert len(sb["height_bands"]["groups"]) == 1  # all three 0.6 m above the floor
    assert set(sb["sensors"]["groups"]) == {"unknown"}  # no sensor in this manifest
    g = next(iter(sb["height_bands"]["groups"].values()))
    assert g["samples"] == 3 and g["methods"]["net"] == res["methods"]["net"]
    assert res["sigma_scale"] is None and res["calibration_raw"] == res["calibration"]
    # the three samples share a pose: the 2nd is fused with the 1st, the 3rd with both
    assert res["fused"]["group_sizes"] == {"2": 1, "3": 1} and "fused_raw" not in res
    for s in SETS:
        assert {"within_1sigma", "mean_z2"} <= set(res["calibration"][s]["per_feature"]["slope"])
    assert "## Invalid values in the net's prediction" in text and "## Lattice artefact on flat floors" in text
    assert "## Error by sensor height and sensor" in text and "### Fused maps" in text
    assert "### Per cell set and feature" in text and "unobserved (inpaint)" in text


def test_sensor_height_and_sensor_tensors_and_sigma_scale(tmp_path):
    heights = np.array([0.45, 1.7, np.nan], np.float32)  # the third: from its label
    poses = np.zeros((3, 7))
    poses[:, 6] = 1.0
    poses[:, 0] = [0.0, 1.0, 10.0]  # the 2nd within 2 m of the 1st, the 3rd far
    data = write_synthetic_shards(
        tmp_path / "data", k=3,
        extra={"sensor_height_m": heights, "sensor_id": np.array([0, 1, 1], np.int32), "pose": poses},
        manifest={"sensors": [{"name": "os1-64"}, {"name": "os1-128"}]}, flat=True,
    )
    net = make_tiny_onnx(tmp_path / "net.onnx", sigma_scale={"terrain": 2.0, "step": 0.5})
    m = E.OnnxModel(net, threads=1)
    assert m.sigma_scale == {"terrain": 2.0, "step": 0.5}
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--data", str(data), "--out", str(out), "--threads", "1",
                   "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    hb = res["sensor_breakdown"]["height_bands"]
    assert hb["height_source"] == {"tensor": 2, "label": 1, "unknown": 0}
    from safetensors.numpy import load_file

    from unrealnet_train import metrics as M

    d = load_file(str(data / "shard-00000.safetensors"))
    third = M.sensor_height_band(M.label_sensor_height(d["label_mean"][2], d["label_mask"][2]))
    assert third in ("0.3-0.6", "0.6-1.0")  # the synthetic floor lies 0.6 m below the sensor
    want = {"0.3-0.6": 1, "1.5-2.0": 1}
    want[third] = want.get(third, 0) + 1
    assert {k: v["samples"] for k, v in hb["groups"].items()} == want
    assert list(hb["groups"]) == sorted(want, key=["0.3-0.6", "0.6-1.0", "1.5-2.0"].index)
    sensors = res["sensor_breakdown"]["sensors"]["groups"]
    assert sensors["os1-64"]["samples"] == 1 and sensors["os1-128"]["samples"] == 2
    assert set(sensors["os1-64"]["methods"]) == {"net", "baseline"}
    # the scales reach calibration: z^2 of terrain / 4, of step x 4, the rest unchanged
    cal, raw = res["calibration"]["both"]["per_feature"], res["calibration_raw"]["both"]["per_feature"]
    assert res["sigma_scale"] == {"terrain": 2.0, "step": 0.5}
    assert cal["terrain"]["mean_z2"] == pytest.approx(raw["terrain"]["mean_z2"] / 4, rel=1e-5)
    assert cal["step"]["mean_z2"] == pytest.approx(raw["step"]["mean_z2"] * 4, rel=1e-5)
    assert cal["slope"] == raw["slope"]
    assert res["fused"]["group_sizes"] == {"2": 1} and res["fused_raw"]["group_sizes"] == {"2": 1}
    # a flat floor: the tiny model's terrain (0 in cells without points) is no floor at all
    lat = res["lattice"]
    assert lat["samples"] == 3 and lat["stats"]["span_p1_p99"]["median"] > 0.1
    assert lat["label"]["span_p1_p99"]["max"] < 1e-6  # the label floor is a plane
    md = tmp_path / "r.md"
    assert R.main(["--results", f"s={out / 'results.json'}", "--out", str(md)]) == 0
    text = md.read_text()
    assert "| s | height: 0.3-0.6 m |" in text and "sensor: os1-128 | 2 |" in text
    assert "| calibrated |" in text and "`sigma_scale`" in text
    assert "**MISSED**: flat-floor terrain span under 2 cm" in text


def test_report_renders_old_results_without_the_new_keys():
    old = {
        "samples": 2, "env": "e",
        "methods": {
            "net": {"observed": 0.1, "inpaint": 0.1, "both": 0.1},
            "baseline": {"observed": 0.3, "inpaint": 0.4, "both": 0.35},
        },
        "trav_mae": {"prob": 0.2, "det": 0.3},
        "calibration": {s: {"within_1sigma": 0.6, "within_2sigma": 0.9, "mean_z2": 1.2, "cells": 5,
                            "per_feature": {f: {"within_1sigma": 0.6, "within_2sigma": 0.9, "mean_z2": 1.2}
                                            for f in FEATURES}} for s in SETS},
    }
    text = R.render([("e", old)])
    assert "## Verdict" in text and "## Lattice" not in text and "## Invalid values" not in text
    assert "### Per cell set and feature" in text  # from the old calibration's per-feature entries
    lines, missed = R.verdict("e", old)
    assert not any("flat-floor" in line for line in lines)


def test_verdict_checks_the_lattice_target():
    r = {"methods": {"net": {"both": 0.1}},
         "lattice": {"samples": 4, "target_m": 0.02,
                     "stats": {"span_p1_p99": {"median": 0.025, "max": 0.04}}}}
    lines, missed = R.verdict("e", r)
    assert missed == ["e: flat-floor terrain span under 2 cm"]
    r["lattice"]["stats"]["span_p1_p99"]["median"] = 0.01
    assert R.verdict("e", r)[1] == []


def test_verdict_all_met():
    good = {
        "methods": {
            "net": {"observed": 0.1, "inpaint": 0.1, "both": 0.1},
            "oracle": {"observed": 0.3, "inpaint": 0.3, "both": 0.3},
            "baseline": {"observed": 0.3, "inpaint": 0.4, "both": 0.35},
        },
        "trav_mae": {"prob": 0.2, "det": 0.3},
    }
    lines, missed = R.verdict("e", good)
    assert missed == [] and all(line.startswith("- MET") for line in lines)
    bad = json.loads(json.dumps(good))
    bad["methods"]["net"]["both"] = 0.25  # beats all, but not <= 0.6 x 0.35
    bad["trav_mae"]["prob"] = 0.31
    _, missed = R.verdict("e", bad)
    assert missed == ["e: net both <= 0.6 x baseline both", "e: Prob. MAE below Det."]


def test_data_without_baseline_is_a_clear_error(tmp_path, models):
    data = write_synthetic_shards(tmp_path / "data", k=1, baseline=False)
    with pytest.raises(ValueError, match="baseline_mean.*--baseline"):
        E.main(["--model", str(models[0]), "--data", str(data), "--out", str(tmp_path / "o"),
                "--no-progress"])


def test_missing_binary_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("UNREALNET_BIN", str(tmp_path / "nope"))
    with pytest.raises(FileNotFoundError, match="UNREALNET_BIN"):
        E.find_binary()


def _binary_or_skip():
    try:
        binary = E.find_binary()
    except FileNotFoundError as e:
        pytest.skip(f"no unrealnet binary: {e}")
    if not E.binary_has_baseline(binary):
        pytest.skip(f"{binary} has no `datagen --baseline` yet (rebuild the crate)")
    return binary


def test_end_to_end_with_datagen(tmp_path, models):
    _binary_or_skip()
    net, _ = models
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--env", "procedural:3", "--samples", "3", "--seed", "1",
                   "--env-size-m", "10", "--split", "all", "--threads", "1", "--out", str(out),
                   "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    check_schema(res, 3, with_no_aug=False)
    assert res["env"] == "procedural:3"
    assert (out / "samples" / "manifest.json").is_file()
    # the baseline map is the labels' method on the input: observed cells nearly agree
    assert res["methods"]["baseline"]["observed"] < res["methods"]["baseline"]["inpaint"]


def test_real_room_without_a_crop_flag_puts_every_pose_on_the_floor(tmp_path, models):
    """The real single-viewpoint room scan, without `--env-max-z-m`: the
    ground truth's cap follows the local floor, so ceiling cells with no floor
    scanned below them are not "terrain" 3 m up and get no poses; every
    sensor stands 0.3-2.0 m above the floor and below the ceiling."""
    _binary_or_skip()
    from conftest import find_shared

    room = find_shared("data", "real", "pcl_room_scan1.bin")
    assert room is not None, "the real room scan is missing (../shared/data/real)"
    net, _ = models
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--env", str(room), "--samples", "6",
                   "--seed", "2001", "--threads", "1", "--out", str(out), "--no-progress"]) == 0
    manifest = json.loads((out / "samples" / "manifest.json").read_text())
    assert manifest["environment"].get("max_z_m") is None
    from safetensors.numpy import load_file

    shards = [load_file(f) for f in sorted((out / "samples").glob("shard-*.safetensors"))]
    poses = np.concatenate([s["pose"] for s in shards])
    heights = np.concatenate([s["sensor_height_m"] for s in shards])
    floor_z, ceiling_z = -1.28, 1.7  # the sidecar's measured floor; the ceiling about 3 m above it
    assert len(poses) == 6
    ground = poses[:, 2] - heights
    assert np.all(np.abs(ground - floor_z) < 0.12), ground
    assert np.all((heights >= 0.3) & (heights <= 2.0)) and np.all(poses[:, 2] < ceiling_z - 0.15), poses[:, 2]


def test_cli_help_runs():
    r = subprocess.run([sys.executable, "-m", "unrealnet_train.evaluate", "--help"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "--no-aug-model" in r.stdout


def test_tiny_model_means_z_per_cell(models):
    model = E.OnnxModel(models[0])
    pts = np.array([[0.01, 0.01, -0.5], [0.02, 0.02, -0.3], [1.0, 1.0, 0.2]], np.float32)
    mean, std = model.predict(pts)
    assert mean.shape == std.shape == (7, SIDE, SIDE)
    _, cell = pillarize(pts)
    flat = mean.reshape(7, -1)
    assert flat[3, cell[0]] == pytest.approx(-0.4) and flat[0, cell[2]] == pytest.approx(0.2)
    assert np.allclose(std, 0.1)

"""The Rust serving path (`unrealnet predict`: Rust pillarisation + ort) gives
Python onnxruntime's numbers on the same real cloud and the shipped model."""

from __future__ import annotations

import subprocess

import json

import numpy as np
import onnxruntime as ort
import pytest
from safetensors.numpy import load_file

from conftest import REPO_ROOT, find_shared
from unrealnet_train.pillars import pillarize

MODEL = REPO_ROOT / "models" / "unrealnet-v1.onnx"


def test_rust_prediction_equals_python_onnxruntime(unrealnet_bin, tmp_path):
    frame = find_shared("data", "real", "ouster_os1_128_seq", "frame0.bin")
    assert frame is not None, "the real Ouster frame is missing (../shared/data/real)"
    assert MODEL.is_file(), f"{MODEL} is missing"
    raw = np.fromfile(frame, dtype="<f4").reshape(-1, 4)
    # the frame scaled by 1/4 (exact in float32) puts ~68k real points on the 7 m grid
    cloud = raw.copy()
    cloud[:, :3] *= 0.25
    path = tmp_path / "quarter.bin"
    cloud.astype("<f4").tofile(path)
    out = tmp_path / "pred"
    r = subprocess.run([str(unrealnet_bin), "predict", "--cloud", str(path), "--format", "kitti",
                        "--model", str(MODEL), "--threads", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=REPO_ROOT)
    assert r.returncode == 0, r.stderr
    rust = load_file(str(out / "prediction.safetensors"))

    feats, cells = pillarize(cloud[:, :3].astype(np.float32))
    assert len(cells) > 10_000
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(MODEL), opts, providers=["CPUExecutionProvider"])
    mean, std = sess.run(["mean", "stddev"], {"points": feats, "cell_index": cells})
    assert rust["mean"].shape == mean[0].shape == (7, 140, 140)
    np.testing.assert_allclose(rust["mean"], mean[0], rtol=1e-4, atol=1e-4)
    # the service applies the model's stddev calibration (metadata sigma_scale)
    from unrealnet_train import calibrate

    meta = json.loads(sess.get_modelmeta().custom_metadata_map["unrealnet"])
    scales = calibrate.parse_sigma_scale(meta.get("sigma_scale"))
    assert scales is not None, "the shipped model has no sigma_scale"
    np.testing.assert_allclose(rust["stddev"], calibrate.apply_sigma_scale(std[0], scales), rtol=1e-4, atol=1e-4)
    observed = np.zeros(140 * 140, bool)
    observed[cells] = True
    np.testing.assert_array_equal(rust["observed"].reshape(-1).astype(bool), observed)

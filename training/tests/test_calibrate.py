"""Sigma calibration: the fit on synthetic errors, and the CLI on a tiny model."""

import json

import numpy as np
import onnx
import pytest

from unrealnet_train import calibrate as C
from unrealnet_train import evaluate as E
from unrealnet_train.metrics import FEATURES, GAUSSIAN_WITHIN_1SIGMA

n = 60


def _maps(rng, true_factor, k=4, heavy=False):
    """Predictions with stated sigma U[0.05, 0.2]; the labels' errors are
    ``true_factor`` times that (optionally 10 % of them 20x larger)."""
    mean = rng.normal(0, 1, (k, 7, n, n)).astype(np.float32)
    std = rng.uniform(0.05, 0.2, mean.shape).astype(np.float32)
    err = true_factor * std * rng.normal(size=mean.shape)
    if heavy:
        err = np.where(rng.uniform(size=mean.shape) < 0.1, 20 * err, err)
    return mean, std, (mean + err).astype(np.float32), np.ones((k, n, n), np.uint8)


def test_sigma_two_times_too_small_is_recovered():
    rng = np.random.default_rng(0)
    mean, std, label, mask = _maps(rng, 2.0)
    scales, infos = C.fit_sigma_scale_details(mean, std, label, mask)
    assert set(scales) == set(FEATURES)
    for f in FEATURES:
        assert scales[f] == pytest.approx(2.0, rel=0.03), f
        assert infos[f]["choice"] == "nll" and infos[f]["coverage_ok"] and infos[f]["mean_z2_ok"]
    r = C.standardized_residuals(mean, C.apply_sigma_scale(std, scales), label, mask)
    for v in r:
        st = C.coverage_stats(v)
        assert st["within_1sigma"] == pytest.approx(GAUSSIAN_WITHIN_1SIGMA, abs=0.01)
        assert st["mean_z2"] == pytest.approx(1.0, abs=0.03)
    # before: far too confident
    st = C.coverage_stats(C.standardized_residuals(mean, std, label, mask)[0])
    assert st["within_1sigma"] < 0.45 and st["mean_z2"] > 3.5


def test_sigma_two_times_too_large_and_single_sample_shapes():
    rng = np.random.default_rng(1)
    mean, std, label, mask = _maps(rng, 0.5, k=1)
    scales = C.fit_sigma_scale(mean[0], std[0], label[0], mask[0])  # [7, H, W]
    assert all(s == pytest.approx(0.5, rel=0.03) for s in scales.values())


def test_heavy_tails_keep_mean_z2_within_its_bound():
    rng = np.random.default_rng(2)
    mean, std, label, mask = _maps(rng, 1.0, heavy=True)
    scales, infos = C.fit_sigma_scale_details(mean, std, label, mask)
    r = C.standardized_residuals(mean, std, label, mask)
    for f, v in zip(FEATURES, r):
        info = infos[f]
        # the NLL optimum sqrt(mean r^2) ~ 6.4 covers ~92 %; the top of the
        # coverage window would give mean z^2 far above 1.5 (10 % outliers),
        # so s is the least one with mean z^2 = 1.5, above the window
        assert info["nll_scale"] > 5.0 and info["choice"] == "mean_z2_bound"
        cov = C.coverage_stats(v, scales[f])
        assert cov["mean_z2"] == pytest.approx(1.5, rel=1e-3)
        assert cov["within_1sigma"] > C.COVERAGE_BOUNDS[1]
        assert info["mean_z2_ok"] and not info["coverage_ok"]
        assert scales[f] == pytest.approx(info["nll_scale"] / np.sqrt(1.5), rel=1e-6)


def test_masked_and_nan_labels_are_ignored_and_ties_fall_back():
    rng = np.random.default_rng(3)
    mean, std, label, mask = _maps(rng, 2.0, k=2)
    mask[:, :10] = 0
    label[:, :, :10] += 100.0  # huge errors, but not labelled
    label[:, 3, 20:30] = np.nan
    assert C.fit_sigma_scale(mean, std, label, mask)["terrain"] == pytest.approx(2.0, rel=0.03)
    # 80 % exact predictions: no s gives a coverage in the window
    r = np.zeros(1000)
    r[800:] = rng.normal(0, 1, 200)
    s, info = C.fit_scale(r)
    assert info["choice"] == "nearest_coverage" and not info["coverage_ok"] and s > 0
    assert C.fit_scale(np.zeros(10)) == (1.0, {"nll_scale": None, "choice": "none", "coverage_ok": True,
                                               "mean_z2_ok": True, "cells": 10})
    assert C.fit_scale(np.array([]))[0] == 1.0


def test_apply_and_parse_sigma_scale():
    std = np.ones((2, 7, 3, 3), np.float32)
    out = C.apply_sigma_scale(std, {"step": 2.0, "rough": 0.5})
    assert out.dtype == np.float32 and out.shape == std.shape
    assert (out[:, 2] == 2.0).all() and (out[:, 6] == 0.5).all() and (out[:, 0] == 1.0).all()
    assert C.apply_sigma_scale(std, None) is std
    assert C.parse_sigma_scale(None) is None
    assert C.parse_sigma_scale({"terrain": 1}) == {"terrain": 1.0}
    for bad in ({"terrian": 1.0}, {"step": 0.0}, {"step": float("nan")}, [1.0]):
        with pytest.raises(ValueError, match="sigma_scale"):
            C.parse_sigma_scale(bad)


def test_cli_fits_scales_that_evaluate_then_applies(tmp_path):
    from test_evaluate import make_tiny_onnx, write_synthetic_shards

    net = make_tiny_onnx(tmp_path / "net.onnx")
    data = write_synthetic_shards(tmp_path / "data", k=2)
    out = tmp_path / "calib.json"
    assert C.main(["--model", str(net), "--data", str(data), "--out", str(out), "--threads", "1",
                   "--cells-per-sample", "0", "--no-progress"]) == 0
    cal = json.loads(out.read_text())
    assert set(cal["sigma_scale"]) == set(FEATURES) and cal["samples"] == 2
    assert cal["previous_sigma_scale"] is None and cal["model"]["name"] == "tiny"
    for f in FEATURES:
        p = cal["per_feature"][f]
        assert p["scale"] == cal["sigma_scale"][f] > 0
        assert {"observed", "inpaint", "both"} <= set(p["before"]) and p["after"]["both"]["cells"] > 0
        within = C.COVERAGE_BOUNDS[0] <= p["after"]["both"]["within_1sigma"] <= C.COVERAGE_BOUNDS[1]
        assert within == p["coverage_ok"]
    # terrain errors are continuous: in the window; the tiny model's constant
    # layers give two-valued errors (ties): the coverage nearest to 68 %
    assert cal["per_feature"]["terrain"]["coverage_ok"]
    assert cal["per_feature"]["step"]["choice"] == "nearest_coverage"

    # the lead's export stores the scales in the metadata; evaluate applies them
    model = onnx.load(str(net))
    prop = next(p for p in model.metadata_props if p.key == "unrealnet")
    meta = json.loads(prop.value)
    meta["sigma_scale"] = cal["sigma_scale"]
    prop.value = json.dumps(meta)
    scaled = tmp_path / "scaled.onnx"
    onnx.save(model, str(scaled))
    m = E.OnnxModel(scaled, threads=1)
    assert m.sigma_scale == cal["sigma_scale"]
    # calibrating a model that already has scales fits on its raw sigma again
    out2 = tmp_path / "calib2.json"
    C.main(["--model", str(scaled), "--data", str(data), "--out", str(out2), "--threads", "1",
            "--cells-per-sample", "0", "--no-progress"])
    cal2 = json.loads(out2.read_text())
    assert cal2["previous_sigma_scale"] == cal["sigma_scale"]
    assert cal2["sigma_scale"] == pytest.approx(cal["sigma_scale"])
    res = E.evaluate(E.check_shards(data), m, progress=False, threads=1)
    assert res["sigma_scale"] == cal["sigma_scale"]
    for f in FEATURES:
        got = res["calibration"]["both"]["per_feature"][f]["within_1sigma"]
        assert got == pytest.approx(cal["per_feature"][f]["after"]["both"]["within_1sigma"], abs=1e-3)
        raw = res["calibration_raw"]["both"]["per_feature"][f]["within_1sigma"]
        assert raw == pytest.approx(cal["per_feature"][f]["before"]["both"]["within_1sigma"], abs=1e-3)
    assert "fused_raw" in res and res["fused"]["samples"] == 1


def test_cli_help_runs():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "unrealnet_train.calibrate", "--help"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "--cells-per-sample" in r.stdout

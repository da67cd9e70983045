"""trav_calibration.py (parse / apply / PAV fit) and the trav_calibrate CLI."""

from __future__ import annotations

import copy
import itertools
import json

import numpy as np
import pytest

from unrealnet_train import trav_calibrate as TC
from unrealnet_train import trav_calibration as T

GOOD = {"x": [0.0, 0.3, 0.9, 1.0], "y": [0.05, 0.2, 0.6, 0.97], "method": "isotonic",
        "fitted_on": "data/calib2", "cells": 1234}


def test_parse_accepts_the_format_and_ignores_extra_keys():
    c = T.parse({**GOOD, "note": "kept out"})
    assert c == {**GOOD, "dependence": "independent", "lowers_only": False} and "note" not in c
    assert T.parse(None) is None
    assert T.parse({**GOOD, "x": [0, 1], "y": [0, 1]})["x"] == [0.0, 1.0]  # ints are numbers


@pytest.mark.parametrize("change, field", [
    ({"x": [0.0, 0.5, 0.5, 1.0]}, "trav_calibration.x must be strictly increasing"),
    ({"x": [0.1, 0.3, 0.9, 1.0]}, r"trav_calibration.x\[0\] must be 0"),
    ({"x": [0.0, 0.3, 0.9, 0.99]}, r"trav_calibration.x\[3\] must be 1"),
    ({"y": [0.05, 0.2, 0.1, 0.97]}, "trav_calibration.y must be non-decreasing"),
    ({"y": [0.05, 0.2, 0.6, 1.2]}, r"trav_calibration.y\[3\] = 1.2 is outside"),
    ({"y": [0.05, 0.2, 0.6]}, "trav_calibration.x has 4 knots but trav_calibration.y has 3"),
    ({"x": [0.0], "y": [0.5]}, "trav_calibration.x has 1 knots"),
    ({"x": list(np.linspace(0, 1, 33)), "y": [0.5] * 33}, "trav_calibration.x has 33 knots"),
    ({"x": [0.0, "a", 0.9, 1.0]}, r"trav_calibration.x\[1\] must be a number"),
    ({"y": [0.05, float("nan"), 0.6, 0.97]}, r"trav_calibration.y\[1\] = nan is not finite"),
    ({"y": [0.05, True, 0.6, 0.97]}, r"trav_calibration.y\[1\] must be a number"),
    ({"x": "0 1"}, "trav_calibration.x must be a list"),
    ({"method": "platt"}, "trav_calibration.method must be 'isotonic'"),
    ({"fitted_on": ""}, "trav_calibration.fitted_on must be a non-empty string"),
    ({"cells": 0}, "trav_calibration.cells must be an integer >= 1"),
    ({"cells": 2.5}, "trav_calibration.cells must be an integer >= 1"),
    ({"dependence": "gaussian"}, "trav_calibration.dependence must be one of"),
    ({"lowers_only": "yes"}, "trav_calibration.lowers_only must be true or false"),
    ({"lowers_only": True}, r"says lowers_only but y\[0\] = 0.05 > x\[0\] = 0.0"),
])
def test_bad_metadata_is_refused_naming_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        T.parse({**GOOD, **change})


@pytest.mark.parametrize("missing", ["x", "y", "method", "fitted_on", "cells"])
def test_a_missing_field_is_named(missing):
    bad = {k: v for k, v in GOOD.items() if k != missing}
    with pytest.raises(ValueError, match=f"trav_calibration.{missing} is missing"):
        T.parse(bad)
    with pytest.raises(ValueError, match="must be an object"):
        T.parse([1, 2])


def test_apply_returns_y_on_the_knots_and_interpolates_linearly():
    c = T.parse(GOOD)
    # knots that are float32 values (apply rounds p to float32 first)
    x32 = np.array(c["x"], np.float32).astype(np.float64)
    c32 = {**c, "x": list(x32)}
    np.testing.assert_array_equal(T.apply(x32, c32), c["y"])
    # half-way along a segment, and the float32 rounding of p
    assert T.apply(np.array([0.15]), c)[0] == pytest.approx(0.125, rel=1e-6)
    assert T.apply(np.array([0.95]), c)[0] == pytest.approx(0.785, rel=1e-6)
    # clamped, NaN kept, shape kept, monotone
    out = T.apply(np.array([[-0.5, np.nan], [2.0, 1.0]]), c)
    assert out.shape == (2, 2) and np.isnan(out[0, 1])
    assert out[0, 0] == 0.05 and out[1, 0] == 0.97 and out[1, 1] == 0.97
    p = np.linspace(0, 1, 1001)
    assert (np.diff(T.apply(p, c)) >= 0).all()
    assert T.apply(p, None) is p


def test_apply_rounds_p_to_float32_as_the_service_has_it():
    c = T.parse({**GOOD, "x": [0.0, 1 - 1e-9, 1.0], "y": [0.0, 0.5, 1.0]})
    # 1 - 1e-12 is 1.0 in float32: mapped to y(1), not near y(1 - 1e-9)
    assert T.apply(np.array([1 - 1e-12]), c)[0] == 1.0


def _brute_force_isotonic(y, w):
    """The least-squares non-decreasing fit over a grid of candidate values
    (for 0/1 data the optimum takes values among the weighted means of runs)."""
    n = len(y)
    cands = sorted({float(np.average(y[i:j], weights=w[i:j])) for i in range(n) for j in range(i + 1, n + 1)})
    best, arg = np.inf, None
    for f in itertools.combinations_with_replacement(cands, n):
        e = float(np.sum(w * (np.array(f) - y) ** 2))
        if e < best - 1e-12:
            best, arg = e, np.array(f)
    return arg, best


@pytest.mark.parametrize("seed", range(6))
def test_pav_is_monotone_and_minimises_squared_error_like_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 5
    y = rng.integers(0, 2, n).astype(float) if seed % 2 else rng.random(n).round(2)
    w = rng.integers(1, 4, n).astype(float)
    vals, wts, cnt = T.pav(y, w)
    fit = np.repeat(vals, cnt)
    assert (np.diff(vals) > 0).all() and cnt.sum() == n
    np.testing.assert_allclose(wts, [w[s:s + c].sum() for s, c in zip(np.r_[0, np.cumsum(cnt)[:-1]], cnt)])
    ref, best = _brute_force_isotonic(y, w)
    assert float(np.sum(w * (fit - y) ** 2)) == pytest.approx(best, abs=1e-9)
    np.testing.assert_allclose(fit, ref, atol=1e-9)


def test_pav_known_answer_and_bad_input():
    vals, wts, cnt = T.pav(np.array([1.0, 0.0, 0.0, 1.0, 1.0, 0.0]))
    np.testing.assert_allclose(np.repeat(vals, cnt), [1 / 3, 1 / 3, 1 / 3, 2 / 3, 2 / 3, 2 / 3])
    with pytest.raises(ValueError):
        T.pav(np.array([0.0, 1.0]), np.array([1.0, 0.0]))


def test_isotonic_blocks_pool_ties_in_p():
    # equal p, different gt: one value for both cells, whatever their order
    b = T.isotonic_blocks(np.array([0.5, 0.5, 0.2]), np.array([1.0, 0.0, 0.0]))
    assert list(b["value"]) == [0.0, 0.5] and list(b["weight"]) == [1.0, 2.0]
    assert (np.diff(b["mean_p"]) > 0).all()


def test_reduce_knots_keeps_the_ends_and_drops_collinear_knots_first():
    x = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    y = np.array([0.0, 0.25, 0.5, 0.9, 1.0])  # the knot at 0.25 lies on the line 0 -> 0.5
    w = np.ones(5)
    xs, ys = T.reduce_knots(x, y, w, 4)
    assert xs == [0.0, 0.5, 0.75, 1.0] and ys == [0.0, 0.5, 0.9, 1.0]
    xs, ys = T.reduce_knots(x, y, w, 2)
    assert xs == [0.0, 1.0]


def test_fit_calibrates_a_miscalibrated_p_and_gives_a_valid_map():
    rng = np.random.default_rng(0)
    q = rng.random(200_000)  # the true probability
    gt = (rng.random(q.size) < q).astype(float)
    p = q ** 3  # under-confident: reports less than it is
    cal, info = T.fit(p, gt, "synthetic")
    assert T.parse(cal) == cal and 2 <= len(cal["x"]) <= 32 and cal["cells"] == q.size
    assert cal["x"][0] == 0.0 and cal["x"][-1] == 1.0 and info["blocks"] >= len(cal["x"]) - 2
    # the map undoes the distortion: f(p) ~ p^(1/3)
    probe = np.array([0.05, 0.2, 0.5, 0.8])
    np.testing.assert_allclose(T.apply(probe, cal), probe ** (1 / 3), atol=0.04)
    brier_raw = np.mean((p - gt) ** 2)
    brier_cal = np.mean((T.apply(p, cal) - gt) ** 2)
    assert brier_cal < brier_raw and brier_cal == pytest.approx(np.mean(q * (1 - q)), abs=0.003)
    # fewer knots allowed: still valid and monotone, a little worse at most
    cal4, _ = T.fit(p, gt, "synthetic", max_knots=4)
    assert len(cal4["x"]) <= 4 and T.parse(cal4) == cal4
    assert np.mean((T.apply(p, cal4) - gt) ** 2) < brier_raw


def test_a_lowers_only_fit_never_raises_p_and_still_trims_overconfidence():
    rng = np.random.default_rng(1)
    q = rng.random(200_000)
    gt = (rng.random(q.size) < q).astype(float)
    # over-confident above 0.5, under-confident below
    p = np.where(q > 0.5, 0.5 + 0.5 * np.sqrt(np.abs(2 * q - 1)), 0.5 * (2 * q) ** 2)
    full, _ = T.fit(p, gt, "synthetic")
    low, _ = T.fit(p, gt, "synthetic", lowers_only=True, dependence="comonotone")
    assert T.parse(low) == low and low["lowers_only"] and low["dependence"] == "comonotone"
    grid = np.linspace(0, 1, 2001)
    assert (T.apply(grid, low) <= T.as_service_p(grid) + 1e-12).all()
    assert (T.apply(grid, full) > grid + 0.05).any()  # the full map lifts the low part
    # where p is over-confident the lowered map follows the full one
    hi = np.array([0.7, 0.8, 0.9])
    np.testing.assert_allclose(T.apply(hi, low), T.apply(hi, full), atol=0.02)
    b = lambda x: np.mean((x - gt) ** 2)
    assert b(T.apply(p, full)) <= b(T.apply(p, low)) < b(p)


def test_fit_degenerate_inputs():
    cal, _ = T.fit(np.zeros(10), np.ones(10), "all p 0")
    assert cal["x"] == [0.0, 1.0] and cal["y"] == [1.0, 1.0]
    cal, _ = T.fit(np.ones(10), np.r_[np.ones(5), np.zeros(5)], "all p 1")
    assert cal["x"] == [0.0, 1.0] and cal["y"] == [0.5, 0.5]
    with pytest.raises(ValueError):
        T.fit(np.zeros(3), np.ones(3), "x", max_knots=33)


def test_write_metadata_keeps_weights_and_other_keys(tmp_path):
    from test_evaluate import make_tiny_onnx

    import onnx

    from unrealnet_train.evaluate import OnnxModel

    path = make_tiny_onnx(tmp_path / "m.onnx", sigma_scale={"terrain": 2.0})
    before = onnx.load(str(path))
    w = TC.write_metadata(path, GOOD)
    after = onnx.load(str(path))
    assert w["initializers"] == len(before.graph.initializer)
    assert before.graph.SerializeToString() == after.graph.SerializeToString()
    m = OnnxModel(path, threads=1)
    assert m.trav_calibration == T.parse(GOOD) and m.sigma_scale == {"terrain": 2.0}
    assert m.metadata["name"] == "tiny"
    bad = copy.deepcopy(GOOD)
    bad["y"][0] = 0.9
    with pytest.raises(ValueError, match="non-decreasing"):
        TC.write_metadata(path, bad)
    assert OnnxModel(path, threads=1).trav_calibration == T.parse(GOOD)  # left as it was


def test_trav_calibrate_cli_fits_on_shards_and_writes_the_model(tmp_path):
    from test_evaluate import make_tiny_onnx, write_synthetic_shards

    from unrealnet_train.evaluate import OnnxModel

    net = make_tiny_onnx(tmp_path / "net.onnx")
    data = write_synthetic_shards(tmp_path / "calib", k=3, baseline=False)
    out = tmp_path / "tc.json"
    assert TC.main(["--model", str(net), "--data", str(data), "--out", str(out), "--threads", "1",
                    "--no-progress", "--write-metadata"]) == 0
    res = json.loads(out.read_text())
    cal = T.parse(res["trav_calibration"])
    assert cal["cells"] == res["after"]["cells"] == res["before"]["cells"] > 0
    assert "samples" in cal["fitted_on"] and res["samples"] == 3 and res["previous"] is None
    # in-sample, the isotonic map cannot be worse than the raw p
    assert res["after"]["brier"]["prob"] <= res["before"]["brier"]["prob"] + 1e-12
    assert OnnxModel(net, threads=1).trav_calibration == cal
    assert cal["dependence"] == "independent" and not cal["lowers_only"]
    # the comonotone, lowering fit, and a new model_version
    out_co = tmp_path / "tc_co.json"
    assert TC.main(["--model", str(net), "--data", str(data), "--out", str(out_co), "--threads", "1",
                    "--no-progress", "--dependence", "comonotone", "--lowers-only", "--write-metadata",
                    "--model-version", "9.9.9"]) == 0
    co = OnnxModel(net, threads=1)
    assert co.trav_calibration["dependence"] == "comonotone" and co.trav_calibration["lowers_only"]
    assert co.metadata["model_version"] == "9.9.9"
    assert all(y <= x for x, y in zip(co.trav_calibration["x"], co.trav_calibration["y"]))
    # and --from writes a stored map
    net2 = make_tiny_onnx(tmp_path / "net2.onnx")
    assert TC.main(["--model", str(net2), "--from", str(out), "--write-metadata"]) == 0
    assert OnnxModel(net2, threads=1).trav_calibration == cal


# --------------------------------------------------------------------------
# weighted fits and --source (fits on part of a folder, sources with shares)


def test_weighted_fit_equals_duplicated_cells_and_unit_weights_change_nothing():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 1, 400)
    gt = (rng.uniform(0, 1, 400) < p ** 2).astype(float)
    plain, _ = T.fit(p, gt, "x")
    ones, _ = T.fit(p, gt, "x", w=np.ones(400))
    assert ones["x"] == pytest.approx(plain["x"], abs=1e-12) and ones["y"] == pytest.approx(plain["y"], abs=1e-12)
    w = rng.integers(1, 4, 400)
    weighted = T.isotonic_blocks(T.as_service_p(p), gt, w.astype(float))
    dup = T.isotonic_blocks(T.as_service_p(np.repeat(p, w)), np.repeat(gt, w))
    for k in ("value", "weight", "mean_p"):
        np.testing.assert_allclose(weighted[k], dup[k], atol=1e-12)
    with pytest.raises(ValueError):
        T.fit(p, gt, "x", w=np.zeros(400))


def test_parse_source_and_weights():
    s = TC.parse_source(["d", "share=0.5", "pose_x_lt=median", "cell_x_gt=1.5"])
    assert s == {"dir": "d", "share": 0.5, "pose_x_lt": "median", "cell_x_gt": 1.5}
    for bad in (["d", "share=0"], ["d", "share=2"], ["d", "nope=1"], ["d", "cell_x_lt=median"], ["d", "x"], []):
        with pytest.raises(ValueError):
            TC.parse_source(bad)
    w = TC.source_weights([10, 30], [0.5, 0.5])
    assert w.mean() == pytest.approx(1.0) and w[:10].sum() == pytest.approx(w[10:].sum())
    assert TC.source_weights([10, 30], [None, None]) is None
    with pytest.raises(ValueError):
        TC.source_weights([10, 30], [0.5, None])
    with pytest.raises(ValueError):
        TC.source_weights([10, 30], [0.5, 0.6])


def test_placed_cells_have_world_x_and_the_filters_split_by_place():
    col = TC.PlacedCellCollector()
    valid = np.zeros((4, 4), dtype=bool)
    valid[0, 0] = valid[3, 3] = True
    z = np.zeros((4, 4))
    pose = np.array([10.0, 0, 0, 0, 0, 0, 1.0])  # identity rotation
    col.current = (0, pose, 1.0)
    col.add(z, z, z, valid)
    yaw90 = np.array([-5.0, 0, 0, 0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # x_world = -y_grid
    col.current = (1, yaw90, 1.0)
    col.add(z, z, z, valid)
    c = col.arrays()
    # grid x of row r is half - (r + 0.5) = 1.5 (row 0) / -1.5 (row 3); grid y of column 0 is 1.5
    np.testing.assert_allclose(c["cell_x"], [11.5, 8.5, -6.5, -3.5], atol=1e-12)
    assert c["sample"].tolist() == [0, 0, 1, 1] and c["pose_x"].tolist() == [10, 10, -5, -5]
    keep, used = TC.source_mask(c, {"dir": "d", "pose_x_ge": "median"})
    assert used == {"pose_x_ge": 2.5} and keep.tolist() == [True, True, False, False]
    keep, _ = TC.source_mask(c, {"dir": "d", "pose_x_ge": "median", "cell_x_gt": 10.0})
    assert keep.tolist() == [True, False, False, False]


def test_trav_calibrate_cli_with_sources(tmp_path):
    from test_evaluate import make_tiny_onnx, write_synthetic_shards

    net = make_tiny_onnx(tmp_path / "net.onnx")
    poses = np.zeros((4, 7))
    poses[:, 6] = 1.0
    poses[:, 0] = [0.0, 1.0, 2.0, 3.0]
    a = write_synthetic_shards(tmp_path / "a", k=4, baseline=False, extra={"pose": poses})
    b = write_synthetic_shards(tmp_path / "b", k=3, baseline=False)
    out = tmp_path / "tc.json"
    assert TC.main(["--model", str(net), "--source", str(a), "share=0.25", "pose_x_lt=median",
                    "--source", str(b), "share=0.75", "--out", str(out), "--threads", "1", "--no-progress"]) == 0
    res = json.loads(out.read_text())
    cal = T.parse(res["trav_calibration"])
    ra, rb = res["sources"]
    assert ra["samples"] == 4 and ra["samples_kept"] == 2 and ra["filters"] == {"pose_x_lt": 1.5}
    assert rb["samples_kept"] == 3 and cal["cells"] == ra["cells"] + rb["cells"] == res["before"]["cells"]
    assert "25 % of the weight" in cal["fitted_on"] and "pose_x_lt 1.500" in cal["fitted_on"]
    with pytest.raises(SystemExit):
        TC.main(["--model", str(net), "--source", str(a), "--data", str(b), "--out", str(out)])

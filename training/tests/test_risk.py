"""risk.py: pooled Brier / log loss, declared and false-safe shares at risk
r, reliability bins, its wiring into TravAccumulator and evaluate."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from unrealnet_train import evaluate as E
from unrealnet_train import metrics as M
from unrealnet_train import report as R
from unrealnet_train import risk


def _feed(acc, p, gt, det=None, chunks=4):
    """Feeds 1-D cells in a few 'samples' (all valid)."""
    det = p if det is None else det
    for idx in np.array_split(np.arange(p.size), chunks):
        acc.add(p[idx], det[idx], gt[idx], np.ones(idx.size, bool))


def test_brier_log_loss_and_false_safe_by_hand():
    p = np.array([1.0, 0.95, 0.9, 0.5, 0.0, 0.2])
    gt = np.array([1.0, 0.0, 1.0, 1.0, 1.0, 0.0])
    acc = risk.RiskAccumulator()
    acc.add(p, 1.0 - p, gt, np.ones(6, bool))
    r = acc.result()
    assert r["cells"] == 6 and r["traversable_share"] == pytest.approx(4 / 6)
    assert r["brier"]["prob"] == pytest.approx(np.mean((p - gt) ** 2))
    pc = np.clip(p, 1e-6, 1 - 1e-6)
    ll = -np.mean(gt * np.log(pc) + (1 - gt) * np.log(1 - pc))
    assert r["log_loss"]["prob"] == pytest.approx(ll)
    # the p = 0 cell that is traversable costs -log(1e-6), not infinity
    assert r["log_loss"]["prob"] > -math.log(1e-6) / 6
    rk = r["risk"]["prob"]
    assert set(rk) == {"0.05", "0.1", "0.2", "0.3"}
    # r = 0.05: p >= 0.95 holds for 1.0 and 0.95 (>=, not >), one of them untraversable
    assert rk["0.05"] == {"declared": 2 / 6, "false_safe": 0.5, "declared_cells": 2, "false_safe_cells": 1}
    assert rk["0.1"]["declared_cells"] == 3 and rk["0.1"]["false_safe"] == pytest.approx(1 / 3)
    # det = 1 - p: at r = 0.05 only the p = 0 cell (det 1, traversable); at r = 0.2 also
    # the p = 0.2 cell (det 0.8, not traversable)
    dk = r["risk"]["det"]
    assert dk["0.05"]["declared_cells"] == 1 and dk["0.05"]["false_safe"] == 0.0
    assert dk["0.2"]["declared_cells"] == 2 and dk["0.2"]["false_safe"] == 0.5


def test_nothing_declared_is_none_not_zero():
    acc = risk.RiskAccumulator()
    acc.add(np.array([0.1, 0.3]), np.array([0.0, 0.2]), np.array([0.0, 1.0]), np.ones(2, bool))
    rk = acc.result()["risk"]
    for m in ("prob", "det"):
        assert rk[m]["0.05"]["declared"] == 0.0 and rk[m]["0.05"]["false_safe"] is None


def test_a_calibrated_p_has_false_safe_about_r_and_an_overconfident_one_does_not():
    rng = np.random.default_rng(0)
    n = 400_000
    # p concentrated at 1 - r: the declared cells at risk r are those with p = 1 - r
    levels = np.array([0.95, 0.9, 0.8, 0.7, 0.4, 0.1])
    p = rng.choice(levels, n)
    gt = (rng.random(n) < p).astype(float)
    acc = risk.RiskAccumulator()
    _feed(acc, p, gt)
    rk = acc.result()["risk"]["prob"]
    assert rk["0.05"]["false_safe"] == pytest.approx(0.05, abs=0.004)
    # at r = 0.1 the declared cells are p = 0.95 and p = 0.9 in equal parts
    assert rk["0.1"]["false_safe"] == pytest.approx(0.075, abs=0.004)
    # uniform p: E[1 - p | p >= 1 - r] = r / 2
    pu = rng.random(n)
    gu = (rng.random(n) < pu).astype(float)
    acc = risk.RiskAccumulator()
    _feed(acc, pu, gu)
    res = acc.result()
    for k in ("0.05", "0.1", "0.2", "0.3"):
        assert res["risk"]["prob"][k]["false_safe"] == pytest.approx(float(k) / 2, abs=0.01)
        assert res["risk"]["prob"][k]["declared"] == pytest.approx(float(k), abs=0.01)
    # the reliability of a calibrated p lies on the diagonal
    rel = res["reliability"]["prob"]
    for m, o in zip(rel["mean_p"], rel["observed"]):
        assert o == pytest.approx(m, abs=0.01)
    # an overconfident p (p^0.25 claims more than it is) breaks the promise and scores worse
    over = pu ** 0.25
    acc2 = risk.RiskAccumulator()
    _feed(acc2, pu, gu, det=over)
    r2 = acc2.result()
    assert r2["risk"]["det"]["0.05"]["false_safe"] > 1.25 * 0.05
    assert r2["brier"]["det"] > r2["brier"]["prob"] and r2["log_loss"]["det"] > r2["log_loss"]["prob"]
    assert r2["brier"]["prob"] == pytest.approx(1 / 6, abs=0.003)  # E[p (1 - p)] for uniform p


def test_reliability_bins_are_equal_width_with_the_last_one_closed():
    p = np.array([0.0, 0.0999, 0.1, 0.55, 0.9, 1.0, 1.0])
    gt = np.array([0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.0])
    acc = risk.RiskAccumulator()
    acc.add(p, p, gt, np.ones(p.size, bool))
    rel = acc.result()["reliability"]
    assert rel["bins"] == 10 and rel["edges"][0] == 0.0 and rel["edges"][-1] == 1.0
    c = rel["prob"]["count"]
    assert c == [2, 1, 0, 0, 0, 1, 0, 0, 0, 3] and sum(c) == p.size
    assert rel["prob"]["mean_p"][0] == pytest.approx(0.04995)
    assert rel["prob"]["observed"][0] == 0.5 and rel["prob"]["observed"][9] == pytest.approx(2 / 3)
    assert rel["prob"]["mean_p"][2] is None and rel["prob"]["observed"][2] is None


def test_only_valid_cells_count_and_bad_inputs_are_refused():
    acc = risk.RiskAccumulator()
    valid = np.array([[True, False], [False, True]])
    p = np.array([[1.0, np.nan], [np.nan, 0.0]])  # NaN where not valid is fine
    acc.add(p, p, np.array([[1.0, 0.0], [0.0, 0.0]]), valid)
    assert acc.result()["cells"] == 2 and acc.result()["brier"]["prob"] == 0.0
    with pytest.raises(ValueError, match="not finite"):
        acc.add(p, p, np.zeros((2, 2)), np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="outside"):
        acc.add(np.array([1.5]), np.array([0.5]), np.array([1.0]), np.array([True]))
    with pytest.raises(ValueError, match="gt"):
        acc.add(np.array([0.5]), np.array([0.5]), np.array([0.5]), np.array([True]))


def test_transform_maps_prob_only():
    p = np.array([0.2, 0.6, 0.99])
    gt = np.array([0.0, 1.0, 1.0])
    acc = risk.RiskAccumulator(transform=lambda x: np.minimum(1.0, x + 0.1))
    acc.add(p, p, gt, np.ones(3, bool))
    r = acc.result()
    assert r["brier"]["prob"] == pytest.approx(np.mean((np.minimum(1, p + 0.1) - gt) ** 2))
    assert r["brier"]["det"] == pytest.approx(np.mean((p - gt) ** 2))


def _sample(rng, side=24):
    label = np.stack([rng.normal(-0.6, 0.05, (side, side))] * 2
                     + [np.abs(rng.normal(0.1, 0.1, (side, side))) for _ in range(5)]).astype(np.float32)
    label[3, :2] = np.nan
    mask = np.ones((side, side), np.uint8)
    mask[-3:] = 0
    mean = (label + rng.normal(0, 0.05, label.shape)).astype(np.float32)
    mean = np.where(np.isnan(mean), 0.1, mean)
    std = np.full(label.shape, 0.07, np.float32)
    return mean, std, label, mask


def test_trav_accumulator_feeds_its_cells_and_keeps_the_draws():
    """The sinks see exactly the MAE's cells, and adding them changes no MAE."""
    rng = np.random.default_rng(3)
    samples = [_sample(rng) for _ in range(5)]
    plain = M.TravAccumulator(7)
    acc = risk.RiskAccumulator()
    seen = []

    class Spy:
        def add(self, prob, det, gt, valid):
            seen.append((prob.copy(), det.copy(), gt.copy(), valid.copy()))

    fed = M.TravAccumulator(7, sinks=[acc, Spy()])
    for s in samples:
        plain.add(*s)
        fed.add(*s)
    assert fed.result() == plain.result()
    assert len(seen) == 5
    # the same thresholds, redrawn: the spy's cells are gt_traversability / prob_traversability's
    rng2 = np.random.default_rng(7)
    for (mean, std, label, mask), (prob, det, gt, valid) in zip(samples, seen):
        crit = M.draw_thresholds(rng2)
        g, v = M.gt_traversability(label, mask, crit)
        np.testing.assert_array_equal(v, valid)
        np.testing.assert_array_equal(g, gt)
        np.testing.assert_array_equal(prob, M.prob_traversability(mean, std, crit))
    r = acc.result()
    assert r["cells"] == sum(int(v.sum()) for *_, v in seen)
    # the per-sample MAE of the pooled accumulator is TravAccumulator's
    assert r["mae"]["prob"] == pytest.approx(plain.result()["mean"]["prob"])
    assert r["mae"]["det"] == pytest.approx(plain.result()["mean"]["det"])
    pooled = np.concatenate([np.abs(p[v] - g[v]) ** 2 for p, _, g, v in seen])
    assert r["brier"]["prob"] == pytest.approx(pooled.mean())


def test_split_risk_scores_each_group_on_its_own_cells_only():
    """Each group's scores are a RiskAccumulator's on exactly its cells; a
    scan-wide bool puts the whole sample in or out; a wrong mask set is refused."""
    rng = np.random.default_rng(5)
    shape = (6, 7)
    split = risk.SplitRisk(("left", "right", "scan"))
    want = {g: risk.RiskAccumulator() for g in ("left", "right", "scan")}
    left = np.zeros(shape, bool)
    left[:, :3] = True
    total = 0
    for k in range(4):
        prob, det = rng.random(shape), rng.random(shape)
        gt = (rng.random(shape) < 0.7).astype(float)
        valid = rng.random(shape) < 0.8
        total += int(valid.sum())
        split.set({"left": left, "right": ~left, "scan": k % 2 == 0})
        split.add(prob, det, gt, valid)
        want["left"].add(prob, det, gt, valid & left)
        want["right"].add(prob, det, gt, valid & ~left)
        if k % 2 == 0:
            want["scan"].add(prob, det, gt, valid)
    res = split.result()
    for g, acc in want.items():
        w = acc.result()
        assert res[g]["cells"] == w["cells"] and res[g]["brier"] == w["brier"]
        assert res[g]["risk"] == w["risk"]["prob"] and res[g]["risk_det"] == w["risk"]["det"]
    assert res["scan"]["samples"] == 2 and res["left"]["samples"] == 4
    assert res["left"]["cells"] + res["right"]["cells"] == total
    with pytest.raises(ValueError, match="groups"):
        split.set({"left": left})
    with pytest.raises(ValueError, match="before set"):
        split.add(prob, det, gt, valid)  # each set feeds one sample


def test_saw_floor_counts_returns_near_the_floor_under_the_sensor():
    floor = np.zeros((risk.FLOOR_RETURNS_MIN, 3))
    floor[:, 2] = -1.5 + 0.1  # 0.1 m above the floor of a sensor 1.5 m up
    walls = np.zeros((500, 3))
    walls[:, 2] = -1.5 + 0.3  # above the band
    assert risk.saw_floor(np.vstack([floor, walls]), 1.5) is True
    assert risk.saw_floor(np.vstack([floor[1:], walls]), 1.5) is False  # one return short
    assert risk.saw_floor(walls, 1.5) is False
    assert risk.saw_floor(np.zeros((0, 3)), 1.5) is False
    assert risk.saw_floor(floor, None) is None and risk.saw_floor(floor, float("nan")) is None


def _quat(axis: str, deg: float) -> list[float]:
    """``[qx, qy, qz, qw]`` of a rotation by ``deg`` about one axis."""
    h = math.radians(deg) / 2
    v = [0.0, 0.0, 0.0]
    v["xyz".index(axis)] = math.sin(h)
    return v + [math.cos(h)]


def _along_x(blind: np.ndarray, x_m: float, n: int = 140, cell: float = 0.05) -> bool:
    """The blind flag of the cell at (x_m, ~0) in G (row 0 at the largest x)."""
    return bool(blind[int((n * cell / 2 - x_m) / cell), n // 2])


def test_floor_below_view_is_the_disc_under_the_lowest_beam():
    n, cell = 140, 0.05
    k = 0.5 * n * cell - (np.arange(n) + 0.5) * cell
    x, y = np.meshgrid(k, k, indexing="ij")
    dist = np.hypot(x, y)
    level = [0.0, 0.0, 1.2] + _quat("z", 0.0)
    # level, 1 m up, lowest beam -45 deg: the floor is seen from 1 m out
    blind = risk.floor_below_view(np.array(level), 1.0, -45.0, n, cell)
    assert blind.shape == (n, n) and blind.dtype == bool
    edge = np.abs(dist - 1.0) < 1e-9
    assert np.array_equal(blind[~edge], dist[~edge] < 1.0)
    # 2 m up with a -7 deg beam (a Mid-360 on a mast): the whole 7 m grid is blind
    assert risk.floor_below_view(np.array(level), 2.0, -7.0, n, cell).all()
    # yaw does not move it (G turns with the sensor)
    yawed = [0.0, 0.0, 1.2] + _quat("z", 73.0)
    assert np.array_equal(risk.floor_below_view(np.array(yawed), 1.0, -45.0, n, cell), blind)
    # pitched 10 deg nose down: the beam ahead meets the floor at 1 / tan 55 = 0.70 m,
    # behind at 1 / tan 35 = 1.43 m
    down = risk.floor_below_view(np.array([0.0, 0.0, 1.2] + _quat("y", 10.0)), 1.0, -45.0, n, cell)
    assert _along_x(down, 0.6) and not _along_x(down, 0.8)
    assert _along_x(down, -1.35) and not _along_x(down, -1.5)
    assert down.sum() != blind.sum()
    # a sensor whose beams all point up sees no floor
    assert risk.floor_below_view(np.array(level), 1.0, 5.0, n, cell).all()
    for args in ((None, 1.0, -45.0), (level, None, -45.0), (level, float("nan"), -45.0), (level, 1.0, None)):
        assert risk.floor_below_view(args[0], args[1], args[2], n, cell) is None


def test_targets():
    res = {"trav_brier": {"prob": 0.1, "det": 0.2},
           "risk": {"0.05": {"false_safe": 0.0625}, "0.1": {"false_safe": 0.13}, "0.2": {"false_safe": None}}}
    t = risk.targets(res)
    assert t["brier"] is True
    assert t["false_safe"] == {"0.05": True, "0.1": False, "0.2": None}


def test_reliability_png(tmp_path):
    cv2 = pytest.importorskip("cv2")
    acc = risk.RiskAccumulator()
    rng = np.random.default_rng(1)
    p = rng.random(5000)
    _feed(acc, p, (rng.random(5000) < p).astype(float), det=p ** 2)
    rel = acc.result()["reliability"]
    path = risk.reliability_png(tmp_path / "sub" / "r.png", {"prob": rel["prob"], "det": rel["det"]}, "t")
    img = cv2.imread(str(path))
    assert img is not None and img.shape[2] == 3
    assert path.stat().st_size < 200_000
    assert (img != 255).any()  # something is drawn


def test_evaluate_writes_the_risk_keys_and_the_png(tmp_path):
    from test_evaluate import make_tiny_onnx, write_synthetic_shards

    net = make_tiny_onnx(tmp_path / "net.onnx")
    data = write_synthetic_shards(tmp_path / "data", k=3)
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--data", str(data), "--seed", "4", "--out", str(out),
                   "--threads", "1", "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["trav_calibration"] is None
    assert set(res["trav_brier"]) == {"prob", "det"} and set(res["trav_log_loss"]) == {"prob", "det"}
    assert set(res["risk"]) == {"0.05", "0.1", "0.2", "0.3"} and set(res["risk_det"]) == set(res["risk"])
    for v in res["risk"].values():
        assert {"declared", "false_safe"} <= set(v)
    assert res["reliability"]["bins"] == 10 and sum(res["reliability"]["prob"]["count"]) == res["trav_cells"]
    # without a map the raw numbers are the numbers
    assert res["risk_raw"] == res["risk"] and res["trav_brier_raw"] == res["trav_brier"]
    assert res["reliability_raw"] == res["reliability"] and "trav_mae_calibrated" not in res
    assert (out / "reliability.png").is_file()
    md = tmp_path / "r.md"
    assert R.main(["--results", f"s={out / 'results.json'}", "--out", str(md)]) == 0
    text = md.read_text()
    assert "## Risk" in text and "| s | 0.05 |" in text and "![s reliability](eval/reliability.png)" in text
    # the evidence split: observed + inferred cells are all the cells, and so are the scans' groups
    ev = res["risk_by_evidence"]
    assert ev["cells"]["observed"]["cells"] + ev["cells"]["inferred"]["cells"] == res["trav_cells"]
    assert sum(ev["scans"][g]["cells"] for g in ("floor_seen", "no_floor", "floor_unknown")) == res["trav_cells"]
    # no sensor model in the manifest: the view of every cell is unknown
    assert ev["view"]["view_unknown"]["cells"] == res["trav_cells"]
    assert "| s | observed cells |" in text

    # a map in the metadata: evaluate applies it to prob, keeps raw beside it
    cal = {"x": [0.0, 0.5, 1.0], "y": [0.0, 0.1, 0.2], "method": "isotonic", "fitted_on": "test", "cells": 9}
    net2 = make_tiny_onnx(tmp_path / "net2.onnx", trav_calibration=cal)
    out2 = tmp_path / "eval2"
    png = tmp_path / "figs" / "rel.png"
    assert E.main(["--model", str(net2), "--data", str(data), "--seed", "4", "--out", str(out2),
                   "--threads", "1", "--no-progress", "--reliability-png", str(png)]) == 0
    res2 = json.loads((out2 / "results.json").read_text())
    assert png.is_file() and not (out2 / "reliability.png").exists()
    assert res2["trav_calibration"]["x"] == cal["x"]
    assert res2["trav_mae"] == res["trav_mae"]  # the paper's MAE stays of the raw prob
    assert res2["risk_raw"] == res["risk"] and res2["trav_brier_raw"] == res["trav_brier"]
    assert res2["trav_brier"]["det"] == res["trav_brier"]["det"]
    # every mapped p is <= 0.2: nothing is declared at r <= 0.3, the top bins are empty
    assert all(v["declared"] == 0.0 and v["false_safe"] is None for v in res2["risk"].values())
    assert sum(res2["reliability"]["prob"]["count"][3:]) == 0
    assert "trav_mae_calibrated" in res2


def test_evaluate_splits_the_cells_by_the_sensors_view(tmp_path):
    from test_evaluate import make_tiny_onnx, write_synthetic_shards

    net = make_tiny_onnx(tmp_path / "net.onnx")
    k = 3
    # the synthetic floor lies 0.6 m under the sensor; a -30 deg beam meets it 1.04 m out
    data = write_synthetic_shards(
        tmp_path / "data", k=k, extra={"sensor_height_m": np.full(k, 0.6, np.float32),
                                       "sensor_id": np.zeros(k, np.int32)},
        manifest={"sensors": [{"name": "test", "elevation_min_deg": -30.0}]})
    out = tmp_path / "eval"
    assert E.main(["--model", str(net), "--data", str(data), "--seed", "4", "--out", str(out),
                   "--threads", "1", "--no-progress"]) == 0
    res = json.loads((out / "results.json").read_text())
    view = res["risk_by_evidence"]["view"]
    assert view["view_unknown"]["cells"] == 0
    assert view["floor_in_view"]["cells"] + view["floor_below_view"]["cells"] == res["trav_cells"]
    # every sample's valid cells within 1.04 m of the sensor, pooled
    blind = risk.floor_below_view(np.zeros(7), 0.6, -30.0, 140, 0.05)
    valid = np.ones((140, 140), bool)
    valid[:, :10] = False  # write_synthetic_shards' unlabelled columns
    assert view["floor_below_view"]["cells"] == k * int((blind & valid).sum()) > 0
    # the inferred cells of each part are that part's cells without input points
    for part in ("in_view", "below_view"):
        assert 0 < view[f"inferred_{part}"]["cells"] < view[f"floor_{part}"]["cells"]
    assert (view["inferred_in_view"]["cells"] + view["inferred_below_view"]["cells"]
            == res["risk_by_evidence"]["cells"]["inferred"]["cells"])
    # the in_view policy costs every cell but the inferred ones below the beam
    assert view["in_view_policy"]["cells"] == res["trav_cells"] - view["inferred_below_view"]["cells"]

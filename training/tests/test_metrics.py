"""Metrics on hand-built arrays with known answers."""

import math

import numpy as np
import pytest

from unrealnet_train import metrics as M

H = W = 4


def _label(value=0.0):
    return np.full((7, H, W), value, dtype=np.float32)


def test_cell_sets_partition_valid_cells():
    label = _label(1.0)
    label[3, 0, 0] = np.nan  # one feature missing in one cell
    mask = np.ones((H, W), np.uint8)
    mask[3, 3] = 0
    obs = np.zeros((H, W), np.uint8)
    obs[:2] = 1
    s = M.cell_sets(label, mask, obs)
    assert not s["both"][3, 0, 0] and s["both"][2, 0, 0]
    assert not s["both"][:, 3, 3].any()
    assert (s["observed"] | s["inpaint"]).sum() == s["both"].sum()
    assert not (s["observed"] & s["inpaint"]).any()
    assert s["observed"][:, 2:].sum() == 0
    assert s["both"].sum() == 7 * 16 - 7 - 1


def test_rmse_known_values_and_feature_mean():
    label = _label(0.0)
    pred = _label(0.0)
    pred[0] = 1.0  # terrain off by 1 everywhere
    pred[1, :2] = 2.0  # elevation off by 2 on the observed half only
    mask = np.ones((H, W), np.uint8)
    obs = np.zeros((H, W), np.uint8)
    obs[:2] = 1
    acc = M.RmseAccumulator()
    sets = M.cell_sets(label, mask, obs)
    acc.add(pred, label, sets)
    acc.add(pred, label, sets)  # a second identical sample changes nothing
    pf = acc.per_feature("both")
    assert pf[0] == pytest.approx(1.0)
    assert pf[1] == pytest.approx(math.sqrt(0.5 * 4.0))
    assert acc.per_feature("observed")[1] == pytest.approx(2.0)
    assert acc.per_feature("inpaint")[1] == pytest.approx(0.0)
    r = acc.result()
    assert r["both"] == pytest.approx((1.0 + math.sqrt(2.0)) / 7)
    assert r["observed"] == pytest.approx(3.0 / 7)
    assert r["inpaint"] == pytest.approx(1.0 / 7)
    assert r["per_feature"]["both"]["terrain"] == pytest.approx(1.0)
    assert r["cells"]["both"]["terrain"] == 32


def test_rmse_pools_cells_over_samples_not_per_sample():
    label = _label(0.0)
    mask = np.ones((H, W), np.uint8)
    obs = np.ones((H, W), np.uint8)
    acc = M.RmseAccumulator()
    sets = M.cell_sets(label, mask, obs)
    acc.add(_label(3.0), label, sets)
    acc.add(_label(0.0), label, sets)
    # sqrt(mean(9, 0)) over all cells, not mean(3, 0)
    assert acc.per_feature("both")[2] == pytest.approx(math.sqrt(4.5))


def test_rmse_rejects_unfilled_holes():
    label = _label(0.0)
    pred = _label(0.0)
    pred[0, 0, 0] = np.nan
    acc = M.RmseAccumulator()
    sets = M.cell_sets(label, np.ones((H, W)), np.ones((H, W)))
    with pytest.raises(ValueError, match="fill holes"):
        acc.add(pred, label, sets)


def test_empty_set_is_null():
    label = _label(0.0)
    acc = M.RmseAccumulator()
    acc.add(label, label, M.cell_sets(label, np.ones((H, W)), np.ones((H, W))))
    r = acc.result()
    assert r["inpaint"] is None and r["both"] == 0.0


def test_norm_cdf_matches_erf():
    z = np.linspace(-6, 6, 241)
    want = np.array([0.5 * (1 + math.erf(v / math.sqrt(2))) for v in z])
    assert np.abs(M.norm_cdf(z) - want).max() < 2e-7
    assert np.isnan(M.norm_cdf(np.nan))


def test_thresholds_seeded_and_in_range():
    a = [M.draw_thresholds(np.random.default_rng(5)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    rng = np.random.default_rng(1)
    for _ in range(200):
        c = M.draw_thresholds(rng)
        assert np.isnan(c[0]) and np.isnan(c[1])
        for name, (lo, hi) in M.THRESHOLD_RANGES.items():
            assert lo <= c[M.FEATURES.index(name)] <= hi
    w = M.equal_weights(c)
    assert w.sum() == pytest.approx(1.0) and w[0] == 0 and w[2] == pytest.approx(0.2)


CRIT = np.array([np.nan, np.nan, 0.2, 0.5, 0.05, 0.4, 0.1])


def _map(**vals):
    """[7, 1, n] map from per-feature value lists."""
    n = len(next(iter(vals.values())))
    m = np.zeros((7, 1, n))
    for k, v in vals.items():
        m[M.FEATURES.index(k), 0] = v
    return m


def test_det_traversability_hand_cases():
    w = M.equal_weights(CRIT)
    mean = _map(
        step=[0.0, 0.1, 0.2, -0.5, 0.1, np.nan],
        slope=[0.0, 0.2, 0.0, 0.0, 0.2, 0.0],
        rough=[0.0, 0.0, 0.0, 0.0, 0.05, 0.0],
    )
    got = M.det_traversability(mean, CRIT, w)[0]
    assert got[0] == pytest.approx(1.0)
    # 1 - 0.2 * (0.1/0.2 + 0.2/0.4)
    assert got[1] == pytest.approx(1 - 0.2 * (0.5 + 0.5))
    assert got[2] == 0.0  # step reaches its critical value
    assert got[3] == pytest.approx(1.0)  # negative values count as 0
    assert got[4] == pytest.approx(1 - 0.2 * (0.5 + 0.5 + 0.5))
    assert np.isnan(got[5])
    # clamped to 0 when the weighted sum exceeds 1 without any feature blocked
    heavy = M.det_traversability(
        _map(step=[0.19], local_slope=[0.49], local_rough=[0.049], slope=[0.39], rough=[0.099]),
        CRIT, np.where(np.isfinite(CRIT), 0.5, 0.0),
    )[0]
    assert heavy[0] == 0.0


def test_prob_traversability_hand_cases():
    mean = _map(step=[0.2, 0.0, 0.2], slope=[0.0, 0.0, 0.4])
    std = np.full_like(mean, 0.1)
    std[:, 0, 2] = 1e-9  # cell 2 exact: raised to MIN_STDDEV
    got = M.prob_traversability(mean, std, CRIT)[0]
    phi = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))
    others = phi(0.5 / 0.1) * phi(0.05 / 0.1) * phi(0.1 / 0.1)
    assert got[0] == pytest.approx(phi(0.0) * phi(0.4 / 0.1) * others, rel=1e-6)
    assert got[1] == pytest.approx(phi(2.0) * phi(4.0) * others, rel=1e-6)
    # step and slope exactly at their critical values, the rest far below
    assert got[2] == pytest.approx(0.25, abs=1e-6)


def test_gt_traversability():
    label = _map(step=[0.1, 0.25, 0.2, 0.1], rough=[0.0, 0.0, 0.0, np.nan])
    gt, valid = M.gt_traversability(label, np.ones((1, 4)), CRIT)
    assert list(valid[0]) == [True, True, True, False]
    assert list(gt[0, :3]) == [1.0, 0.0, 1.0]  # equal to the critical value is not exceeding


def test_trav_accumulator_perfect_prediction_det():
    rng = np.random.default_rng(0)
    label = np.abs(rng.normal(0, 0.02, (7, 8, 8)))
    label[2] = 0.0  # no steps
    acc = M.TravAccumulator(seed=3)
    acc.add(label, np.full_like(label, 1e-3), label, np.ones((8, 8)))
    r = acc.result()
    assert r["samples"] == 1
    assert r["mean"]["prob"] < 0.01  # confident, correct prediction
    assert 0 <= r["mean"]["det"] <= 1


def test_calibration_of_exact_gaussian_samples():
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 1, (7, 100, 100))
    std = rng.uniform(0.05, 2.0, (7, 100, 100))
    label = (mean + std * rng.normal(size=mean.shape)).astype(np.float32)
    obs = np.zeros((100, 100), np.uint8)
    obs[:50] = 1
    acc = M.CalibrationAccumulator()
    acc.add(mean, std, label, M.cell_sets(label, np.ones((100, 100)), obs))
    r = acc.result()
    for s in M.SETS:
        assert r[s]["within_1sigma"] == pytest.approx(0.6827, abs=0.01)
        assert r[s]["within_2sigma"] == pytest.approx(0.9545, abs=0.005)
        assert r[s]["mean_z2"] == pytest.approx(1.0, abs=0.03)
        assert r[s]["per_feature"]["slope"]["within_1sigma"] == pytest.approx(0.6827, abs=0.03)
    assert r["both"]["cells"] == 7 * 100 * 100
    assert r["ideal"]["within_1sigma"] == pytest.approx(0.6827, abs=1e-4)


def test_height_bands_split_the_error_by_terrain_relative_to_the_robots_floor():
    n = 40  # the 20-cell floor window sits at rows / cols 10..29
    label = np.full((7, n, n), 0.1, dtype=np.float32)
    label[0] = label[1] = -0.6  # floor 0.6 m below the sensor
    label[0, :5] = label[1, :5] = 1.0  # a box top 1.6 m above the floor (rows 0-4)
    label[0, 35:] = label[1, 35:] = -2.0  # a pit floor 1.4 m down (rows 35-39)
    label[0, 20, 0] = np.nan  # no terrain label: in no band
    mask = np.ones((n, n), dtype=np.uint8)
    seen = np.zeros((n, n), dtype=np.uint8)
    seen[5:35] = 1  # the floor strip observed, box top and pit not
    sets = M.cell_sets(label, mask, seen)
    pred = label.copy()
    pred[0, 20, 0] = 0.0
    pred[0, :5] = pred[1, :5] = -0.6  # the box top predicted at floor level: 1.6 m off
    pred[0, 35:] = pred[1, 35:] = -1.0  # the pit 1 m too shallow
    pred[0, 5:35] += 0.1  # 10 cm off on the floor
    acc = M.HeightBandAccumulator()
    band = acc.bands(label, mask)
    assert (band[:5] == 2).all() and (band[35:] == 0).all() and band[20, 0] == -1
    assert (band[5:35][:, 1:] == 1).all()
    acc.add("net", pred, label, band, sets)
    r = acc.result()
    assert r["samples"] == 1 and r["skipped_samples"] == 0
    both = r["methods"]["net"]["both"]
    assert both["above"]["cells"] == 5 * n and both["below"]["cells"] == 5 * n
    assert both["floor"]["cells"] == 30 * n - 1
    assert both["above"]["terrain"] == pytest.approx(1.6, abs=1e-6)
    assert both["above"]["elevation"] == pytest.approx(1.6, abs=1e-6)
    assert both["below"]["terrain"] == pytest.approx(1.0, abs=1e-6)
    assert both["floor"]["terrain"] == pytest.approx(0.1, abs=1e-6)
    assert both["floor"]["elevation"] == pytest.approx(0.0, abs=1e-6)
    sse = {"above": 200 * 1.6**2, "below": 200 * 1.0, "floor": (30 * n - 1) * 0.01}
    for k, v in sse.items():
        assert both[k]["terrain_sse_share"] == pytest.approx(v / sum(sse.values()), rel=1e-5)
    # the unobserved box top and pit are the inpaint set; the floor strip is observed
    assert r["methods"]["net"]["inpaint"]["floor"]["cells"] == 0
    assert r["methods"]["net"]["observed"]["above"]["cells"] == 0
    # a sample with no label under the sensor has no floor: skipped and counted
    label[0, 10:30, 10:30] = np.nan
    assert acc.bands(label, mask) is None and acc.result()["skipped_samples"] == 1

"""Metrics on hand-built arrays with known answers."""

import math

import numpy as np
import pytest

from unrealnet_train import fused_metrics as FM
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


def test_prob_traversability_comonotone_is_the_worst_factor():
    mean = _map(step=[0.2, 0.0, 0.2, 0.0], slope=[0.0, 0.0, 0.4, np.nan])
    std = np.full_like(mean, 0.1)
    prod = M.prob_traversability(mean, std, CRIT)[0]
    got = M.prob_traversability(mean, std, CRIT, "comonotone")[0]
    phi = lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2)))
    # cell 0: step at its critical value is the worst factor
    assert got[0] == pytest.approx(phi(0.0), rel=1e-6) and got[0] > prod[0]
    # cell 2: step and slope both at theirs: one hazard, 0.5, not the product's 0.25
    assert got[2] == pytest.approx(0.5, abs=1e-6)
    assert (got[:3] >= prod[:3]).all() and np.isnan(got[3]) and np.isnan(prod[3])
    with pytest.raises(ValueError, match="dependence"):
        M.prob_traversability(mean, std, CRIT, "gaussian")


def test_trav_accumulator_feeds_each_sink_the_p_of_its_dependence():
    rng = np.random.default_rng(1)
    label = np.abs(rng.normal(0, 0.05, (7, 8, 8)))
    mean = label + rng.normal(0, 0.05, label.shape)
    std = np.full_like(label, 0.05)

    class Sink:
        def __init__(self, dependence=None):
            if dependence:
                self.dependence = dependence
            self.got = None

        def add(self, prob, det, gt, valid):
            self.got = prob

    plain, co = Sink(), Sink("comonotone")
    M.TravAccumulator(seed=4, sinks=[plain, co]).add(mean, std, label, np.ones((8, 8)))
    crit = M.draw_thresholds(np.random.default_rng(4))
    np.testing.assert_array_equal(plain.got, M.prob_traversability(mean, std, crit))
    np.testing.assert_array_equal(co.got, M.prob_traversability(mean, std, crit, "comonotone"))
    assert (co.got > plain.got + 1e-3).mean() > 0.5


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


# --------------------------------------------------------------------------
# invalid values


def test_invalid_values_are_counted_per_feature():
    n = 6
    mean = np.zeros((7, n, n), np.float32)
    mean[0] = -0.5  # terrain
    mean[1] = -0.5  # elevation == terrain: valid
    std = np.full_like(mean, 0.1)
    f = M.FEATURES.index
    mean[f("step"), 0, :3] = -0.01  # 3 negative steps
    mean[f("elevation"), 1, :2] = -0.6  # 2 cells with elevation below terrain
    mean[f("local_slope"), 2, 0] = -0.1
    mean[f("slope"), 2, :4] = 1.7  # 4 slopes above pi/2
    mean[f("slope"), 3, 0] = np.float32(np.pi / 2)  # float32(pi/2) is fine
    mean[f("rough"), 4, :5] = -1e-4
    mean[f("local_rough"), 4, 0] = np.nan  # non-finite, not "range"
    std[f("terrain"), 5, :2] = 0.0  # two bad stddevs
    std[f("step"), 5, 5] = np.inf
    acc = M.InvalidAccumulator()
    acc.add(mean, std)
    acc.add(np.zeros_like(mean), np.ones_like(std))  # a clean sample halves the shares
    r = acc.result()
    pf = r["per_feature"]
    assert r["cells"] == 2 * n * n and r["samples"] == 2
    assert pf["step"]["range"]["count"] == 3
    assert pf["step"]["range"]["share"] == pytest.approx(3 / 72)
    assert pf["elevation"]["range"]["count"] == 2
    assert pf["local_slope"]["range"]["count"] == 1 and pf["slope"]["range"]["count"] == 4
    assert pf["rough"]["range"]["count"] == 5
    assert pf["local_rough"]["range"]["count"] == 0 and pf["local_rough"]["nonfinite_mean"]["count"] == 1
    assert pf["terrain"]["bad_stddev"]["count"] == 2 and pf["step"]["bad_stddev"]["count"] == 1
    assert pf["step"]["any"]["count"] == 4
    # cells with any feature invalid: rows 0 (3), 1 (2), 2 (4), 4 (5), 5 (2 + 1)
    assert r["any_cell"]["count"] == 3 + 2 + 4 + 5 + 3
    assert sum(pf[k]["any"]["count"] for k in M.FEATURES) == 3 + 2 + 1 + 4 + 5 + 1 + 3
    clean = M.InvalidAccumulator()
    ok = np.random.default_rng(0).uniform(0, 1.5, (7, n, n))  # slopes within pi/2
    ok[1] = ok[0] + 0.1  # elevation above terrain
    clean.add(ok, np.ones((7, n, n)))
    assert clean.result()["any_cell"]["count"] == 0


# --------------------------------------------------------------------------
# lattice artefact

N = 64


def _plane(n=N):
    r, c = np.mgrid[0:n, 0:n]
    return -0.6 + 0.001 * r - 0.0005 * c


def test_smooth_plane_has_no_lattice():
    mask = np.ones((N, N), bool)
    r = M.lattice_artifact(_plane(), mask)
    assert r["cells"] == N * N
    assert r["ptp"] < 1e-9 and r["span_p1_p99"] < 1e-9 and r["rms"] < 1e-9
    assert r["spectral_share"] == pytest.approx(0.0, abs=1e-6)


def test_checkerboard_period_2_fails_the_target():
    r, c = np.mgrid[0:N, 0:N]
    t = _plane() + 0.01 * (-1.0) ** (r + c)  # +-1 cm alternating
    res = M.lattice_artifact(t, np.ones((N, N), bool))
    assert res["ptp"] >= M.LATTICE_TARGET_M - 1e-9
    assert res["span_p1_p99"] >= M.LATTICE_TARGET_M - 1e-9
    assert res["rms"] == pytest.approx(0.01, rel=1e-6)
    assert res["spectral_share"] > 0.99 and res["share_period_2"] > 0.99
    assert res["chance_share"] < 0.5
    assert res["band_rms_m"] == pytest.approx(0.01, rel=0.01)  # the lattice's own amplitude
    # a smooth bowl of the same RMS has almost none of it at those periods
    bowl = _plane() + 0.02 * (((r - N / 2) / N) ** 2 + ((c - N / 2) / N) ** 2)
    smooth = M.lattice_artifact(bowl, np.ones((N, N), bool))
    assert smooth["band_rms_m"] < 0.1 * smooth["rms"]


def test_period_4_pattern_and_masked_floor():
    r, c = np.mgrid[0:N, 0:N]
    t = _plane() + 0.01 * np.where((c // 2) % 2 == 0, 1.0, -1.0)  # period 4 along columns
    mask = np.ones((N, N), bool)
    mask[:10] = False  # a wall
    mask[30:40, 20:30] = False  # a box in the middle
    t[~mask] = 1.0  # whatever is there is not the floor
    res = M.lattice_artifact(t, mask)
    assert res["cells"] == mask.sum()
    assert res["span_p1_p99"] >= M.LATTICE_TARGET_M - 1e-6
    assert res["share_period_4"] > 0.8 and res["spectral_share"] > 0.8
    assert res["share_period_2"] < 0.2
    # noise-free plane on the same mask: nothing
    assert M.lattice_artifact(_plane(), mask)["span_p1_p99"] < 1e-9


def test_white_noise_share_is_near_chance_and_one_spike_moves_only_ptp():
    rng = np.random.default_rng(1)
    t = _plane() + rng.normal(0, 0.001, (N, N))
    mask = np.ones((N, N), bool)
    res = M.lattice_artifact(t, mask)
    assert abs(res["spectral_share"] - res["chance_share"]) < 0.05
    t[5, 5] += 0.05
    spiked = M.lattice_artifact(t, mask)
    assert spiked["ptp"] > 0.05 and spiked["span_p1_p99"] < 0.01


def test_largest_flat_region_and_flat_floor_mask():
    label = np.zeros((7, N, N), np.float32)
    label[0] = -0.6
    label[0, :, 40:] = 0.2  # a flat box top: flat, but another region
    label[2, :, 38:42] = 0.8  # step at the box edge
    mask = np.ones((N, N), np.uint8)
    mask[0] = 0
    flat = M.flat_floor_mask(label, mask)
    assert not flat[0].any() and not flat[:, 38:42].any() and flat[1:, :38].all() and flat[1:, 42:].all()
    region = M.largest_component(flat)
    assert region[1:, :38].all() and not region[:, 42:].any()
    # the floor and the box top fitted together would be 0.8 m "peak-to-peak"
    res = M.lattice_artifact(label[0], flat)
    assert res["ptp"] < 1e-6
    assert M.lattice_artifact(label[0], flat, connected=False)["ptp"] > 0.5


def test_lattice_accumulator_median_max_and_label_reference():
    r, c = np.mgrid[0:N, 0:N]
    label = _plane()
    mask = np.ones((N, N), bool)
    acc = M.LatticeAccumulator()
    acc.add(label, mask, label)
    acc.add(label + 0.01 * (-1.0) ** (r + c), mask, label)
    acc.add(label, np.zeros((N, N), bool), label)  # no flat floor: skipped
    res = acc.result()
    assert res["samples"] == 2 and res["skipped_samples"] == 1
    assert res["headline"] == "span_p1_p99" and res["under_target"] == 0.5
    assert res["stats"]["ptp"]["max"] >= 0.02 - 1e-9 and res["stats"]["ptp"]["median"] >= 0.01 - 1e-9
    assert res["label"]["ptp"]["max"] < 1e-9


# --------------------------------------------------------------------------
# sensor breakdown


def test_sensor_height_bands():
    b = M.sensor_height_band
    assert b(0.3) == "0.3-0.6" and b(0.59) == "0.3-0.6" and b(0.6) == "0.6-1.0"
    assert b(1.2) == "1.0-1.5" and b(1.5) == "1.5-2.0" and b(2.0) == "1.5-2.0"
    assert b(0.1) == "<0.3" and b(2.5) == ">2.0" and b(None) == "unknown" and b(float("nan")) == "unknown"


def test_sensor_height_from_label_centre():
    label = np.full((7, 10, 10), np.nan, np.float32)
    label[0] = -1.7
    label[0, 4:6, 4:6] = -1.2  # the four centre cells of the even grid
    mask = np.ones((10, 10), np.uint8)
    assert M.label_sensor_height(label, mask) == pytest.approx(1.2)
    mask[4:6, 4:6] = 0
    assert M.label_sensor_height(label, mask) is None


def test_group_rmse_puts_samples_in_their_bands():
    label = np.zeros((7, H, W), np.float32)
    sets = M.cell_sets(label, np.ones((H, W)), np.ones((H, W)))
    acc = M.GroupRmseAccumulator(("0.3-0.6", "1.5-2.0"))
    for h, err in ((0.4, 0.1), (1.8, 0.5), (1.9, 0.5), (None, 1.0)):
        acc.add(M.sensor_height_band(h), {"net": label + err, "baseline": label + 2 * err}, label, sets)
    r = acc.result()
    assert list(r) == ["0.3-0.6", "1.5-2.0", "unknown"]
    assert r["1.5-2.0"]["samples"] == 2 and r["0.3-0.6"]["samples"] == 1
    assert r["0.3-0.6"]["methods"]["net"]["both"] == pytest.approx(0.1)
    assert r["1.5-2.0"]["methods"]["baseline"]["both"] == pytest.approx(1.0)
    assert r["unknown"]["methods"]["net"]["observed"] == pytest.approx(1.0)


# --------------------------------------------------------------------------
# fusion


def test_kalman_update_matches_hand_computation():
    mean = np.array([np.nan, 1.0, 1.0, 1.0, 2.0], np.float32)
    var = np.array([np.inf, 4.0, 4.0, 4.0, 1.0], np.float32)
    z = np.array([3.0, 3.0, np.nan, 3.0, 2.0], np.float32)
    s = np.array([2.0, 1.0, 1.0, np.inf, 0.0], np.float32)
    m2, v2, ok = FM.kalman_update(mean, var, z, s, rho=0.0, gate=np.inf)
    assert list(ok) == [True, True, False, False, True]
    assert m2[0] == 3.0 and v2[0] == 4.0  # unobserved: takes the measurement
    # gain 4 / (4 + 1) = 0.8: 1 + 0.8 * 2, var 0.8 * 1
    assert m2[1] == pytest.approx(2.6) and v2[1] == pytest.approx(0.8)
    assert m2[2] == 1.0 and v2[2] == 4.0 and m2[3] == 1.0 and v2[3] == 4.0  # skipped
    assert m2[4] == 2.0 and v2[4] == pytest.approx(1e-12)  # sigma 0: the 1e-12 floor
    # equal sigmas converge to the mean, variance 1/k of one
    m, v = np.full(1, np.nan, np.float32), np.full(1, np.inf, np.float32)
    for x in (1.0, 2.0, 6.0):
        m, v, _ = FM.kalman_update(m, v, np.float32([x]), np.float32([0.3]), rho=0.0, gate=np.inf)
    assert m[0] == pytest.approx(3.0, rel=1e-6) and v[0] == pytest.approx(0.09 / 3, rel=1e-5)
    # the service's default floor: the variance stops at rho * 0.09, the mean is the same
    m, v = np.full(1, np.nan, np.float32), np.full(1, np.inf, np.float32)
    for x in (1.0, 2.0, 6.0):
        m, v, _ = FM.kalman_update(m, v, np.float32([x]), np.float32([0.3]), gate=np.inf)
    assert m[0] == pytest.approx(3.0, rel=1e-6) and v[0] == pytest.approx(0.5 * 0.09, rel=1e-5)


def test_kalman_update_follows_change_and_keeps_inferred_apart():
    # a confident floor (0 +- 0.08) and an uncertain measured box face (0.8 +- 0.85):
    # beyond 3 sigma of the map, the cell is re-initialised, not averaged away
    m, v = np.float32([0.0]), np.float32([0.0064])
    m2, v2, _ = FM.kalman_update(m, v, np.float32([0.8]), np.float32([0.85]))
    assert m2[0] == pytest.approx(0.8) and v2[0] == pytest.approx(0.85 ** 2)
    # the paper's filter barely moves
    m3, _, _ = FM.kalman_update(m, v, np.float32([0.8]), np.float32([0.85]), rho=0.0, gate=np.inf)
    assert m3[0] < 0.01
    # an inferred value does not override a held measurement, and never shrinks sigma
    m4, v4, ok = FM.kalman_update(m, v, np.float32([0.8]), np.float32([0.85]),
                                 measured=[False], held=[True])
    assert not ok[0] and m4[0] == 0.0 and v4[0] == pytest.approx(0.0064)
    m5, v5, _ = FM.kalman_update(np.float32([0.1]), np.float32([0.09]), np.float32([0.1]),
                                np.float32([0.2]), measured=[False])
    assert v5[0] == pytest.approx(0.04)
    for _ in range(5):
        m5, v5, _ = FM.kalman_update(m5, v5, np.float32([0.1]), np.float32([0.2]), measured=[False])
    assert v5[0] == pytest.approx(0.04)
    # process noise grows the variance before the update
    _, v6, _ = FM.kalman_update(np.float32([0.0]), np.float32([0.01]), np.float32([np.nan]),
                               np.float32([0.1]), q=0.0025, grow_s=2.0)
    assert v6[0] == pytest.approx(0.015)


def _pose(x, y, z, yaw):
    return np.array([x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def test_resample_to_reference_shifts_and_rotates():
    n, cs = 8, 0.5
    layer = np.arange(n * n, dtype=np.float32).reshape(1, n, n)
    ref = _pose(0.0, 0.0, 1.0, 0.0)
    # the other sample 1 m ahead (+x) and 0.2 m higher: ref row r is its row r + 2
    out = FM.resample_to_reference(layer, _pose(1.0, 0.0, 1.2, 0.0), ref, cs, heights=(0,))
    np.testing.assert_allclose(out[0, :-2], layer[0, 2:] + 0.2, rtol=1e-6)
    assert np.isnan(out[0, -2:]).all()
    # the other sample turned by 90 deg at the same place: its x axis is the ref's y
    out = FM.resample_to_reference(layer, _pose(0.0, 0.0, 1.0, math.pi / 2), ref, cs, heights=())
    # ref cell (r, c) at x = 1.75 - 0.5 r, y = 1.75 - 0.5 c; in the other frame x' = y, y' = -x
    for r, c in ((0, 0), (1, 5), (7, 2)):
        assert out[0, r, c] == layer[0, c, n - 1 - r]
    assert FM.yaw_of(np.zeros(7)) == 0.0


def test_fused_accumulator_sharpens_sigma_and_scores_against_labels():
    n = 16
    rng = np.random.default_rng(0)
    label = np.zeros((7, n, n), np.float32)
    mask = np.ones((n, n), np.uint8)
    obs = np.ones((n, n), np.uint8)
    acc = FM.FusedCalibrationAccumulator(k=3, radius_m=2.0, cell_size_m=0.1)
    sizes = []
    # three samples at one place with independent unit-variance errors and sigma = 1
    for i in range(3):
        mean = rng.normal(0, 1, (7, n, n)).astype(np.float32)
        sizes.append(acc.add(0, mean, np.ones_like(mean), _pose(0.1 * i, 0, 0, 0), label, mask, obs))
    # far away: no neighbour
    sizes.append(acc.add(0, label, np.ones_like(label), _pose(50, 0, 0, 0), label, mask, obs))
    # another environment at the same place: not fused with env 0
    sizes.append(acc.add(1, label, np.ones_like(label), _pose(0, 0, 0, 0), label, mask, obs))
    assert sizes == [0, 2, 3, 0, 0]
    r = acc.result()
    assert r["samples"] == 2 and r["samples_seen"] == 5 and r["group_sizes"] == {"2": 1, "3": 1}
    # independent errors: the fused map stays calibrated (sigma^2 = 1/2, 1/3)
    assert r["fused"]["both"]["mean_z2"] == pytest.approx(1.0, abs=0.15)
    assert r["rmse"]["fused"]["both"] < r["rmse"]["single"]["both"]
    # the same error fused k times: the paper's filter would make it k times
    # overconfident (mean z^2 ~ k); the error-correlation floor stops the
    # variance at rho sigma^2, so mean z^2 is at most 1 / rho (2) times the
    # single scan's, whatever k
    acc = FM.FusedCalibrationAccumulator(k=3, radius_m=2.0, cell_size_m=0.1)
    mean = rng.normal(0, 1, (7, n, n)).astype(np.float32)
    for i in range(3):
        acc.add(0, mean, np.ones_like(mean), _pose(0, 0, 0, 0), label, mask, obs)
    r = acc.result()
    single = r["single"]["both"]["mean_z2"]
    assert r["fused"]["both"]["mean_z2"] == pytest.approx(single / FM.FUSION_ERROR_CORRELATION, rel=0.05)

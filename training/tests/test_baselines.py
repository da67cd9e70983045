"""The non-learned methods on synthetic baseline maps."""

import numpy as np
import pytest

from unrealnet_train import baselines as B
from unrealnet_train import metrics as M

N = 60


def _ramp(offset=0.0):
    """Smooth [7, N, N] map: a different plane per feature (0..1 plus offset)."""
    r, c = np.mgrid[0:N, 0:N] / (N - 1)
    return np.stack([offset + (r * (f + 1) + c * (7 - f)) / 8 for f in range(7)]).astype(np.float32)


def _with_holes(gt, seed=0, frac=0.6):
    rng = np.random.default_rng(seed)
    hole = rng.random(gt.shape[1:]) < frac
    hole[20:35, 25:45] = True  # and one large block
    base = gt.copy()
    base[:, hole] = np.nan
    return base, hole


def _rmse(pred, gt, mask):
    return float(np.sqrt(((pred - gt)[mask] ** 2).mean()))


def test_fill_zero_keeps_known_cells():
    gt = _ramp(1.0)
    base, hole = _with_holes(gt)
    out = B.fill_zero(base)
    assert out.dtype == np.float32 and np.isfinite(out).all()
    assert (out[:, hole] == 0).all()
    np.testing.assert_array_equal(out[:, ~hole], gt[:, ~hole])


def test_oracle_constant_is_gt_mean_over_evaluated_holes():
    gt = _ramp(0.5)
    samples = []
    for seed in range(3):
        base, hole = _with_holes(gt + seed, seed)
        mask = np.ones((N, N), np.uint8)
        mask[:5] = 0  # cells without a label are not evaluated
        obs = (~hole).astype(np.uint8)
        obs[40:45, :] = 1  # observed but still a hole of the baseline
        samples.append((base, gt + seed, mask, obs))
    acc = B.OracleAccumulator()
    for base, label, mask, obs in samples:
        acc.add(base, label, M.cell_sets(label, mask, obs))
    want = np.zeros(7)
    for f in range(7):
        vals = np.concatenate(
            [label[f][np.isnan(base[f]) & (mask != 0)] for base, label, mask, _ in samples]
        )
        want[f] = vals.astype(np.float64).mean()
    np.testing.assert_allclose(acc.constants(), want, rtol=1e-9)

    # the closed-form sums equal an explicit fill with those constants
    explicit = M.RmseAccumulator()
    for base, label, mask, obs in samples:
        explicit.add(B.fill_constant(base, acc.constants()), label, M.cell_sets(label, mask, obs))
    closed = M.RmseAccumulator()
    for s in M.SETS:
        closed.add_sums(s, *acc.sums(s))
        np.testing.assert_allclose(closed.per_feature(s), explicit.per_feature(s), rtol=1e-5)
        # and it beats a zero fill
        zero = M.RmseAccumulator()
        for base, label, mask, obs in samples:
            zero.add(B.fill_zero(base), label, M.cell_sets(label, mask, obs))
        assert closed.rmse(s) <= zero.rmse(s) + 1e-12


@pytest.mark.parametrize("method", ["telea", "ns"])
def test_inpainting_beats_zero_fill_on_a_ramp(method):
    gt = _ramp(0.5)
    base, hole = _with_holes(gt)
    filled, unreached = B.inpaint(base, method)
    assert unreached == 0
    assert filled.dtype == np.float32 and np.isfinite(filled).all()
    np.testing.assert_array_equal(filled[:, ~hole], gt[:, ~hole])
    mask = np.broadcast_to(hole, gt.shape)
    err = _rmse(filled, gt, mask)
    assert err < 0.25 * _rmse(B.fill_zero(base), gt, mask)
    assert err < 0.05  # a plane is interpolated closely


def test_telea_scale_removes_opencv_float_offset():
    """OpenCV's float Telea adds up to sqrt(2) image units per cell; the
    working scale makes that negligible in m / rad."""
    gt = _ramp(0.0) * 0.1  # small values, as slopes and roughness are
    base, hole = _with_holes(gt)
    mask = np.broadcast_to(hole, gt.shape)
    scaled = _rmse(B.inpaint(base, "telea")[0], gt, mask)
    assert scaled < 0.01
    unscaled = _rmse(B.inpaint(base, "telea_unscaled")[0], gt, mask)
    assert unscaled >= scaled


def test_unreachable_layer_stays_zero_and_is_counted():
    gt = _ramp(1.0)
    base, hole = _with_holes(gt)
    base[4] = np.nan  # a layer without any known cell
    for method in ("telea", "ns"):
        filled, unreached = B.inpaint(base, method)
        assert (filled[4] == 0).all()
        assert unreached == N * N
        assert np.isfinite(filled).all()


def test_no_holes_is_identity():
    gt = _ramp(0.2)
    for method in B.INPAINT_METHODS:
        out, unreached = B.inpaint(gt, method)
        np.testing.assert_array_equal(out, gt)
        assert unreached == 0

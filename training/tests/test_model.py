"""UNRealNet: sizes of the paper's table, the cell layout, the fused layers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from unrealnet_train.loss import gaussian_nll
from unrealnet_train.model import (
    LOG_STD_MAX, LOG_STD_MIN, OUTPUT_SCALE, ModelConfig, PointLinearBN, UNRealNet, build_model,
    parameter_count, predict, scatter_max, warm_start_state,
)
from unrealnet_train.pillars import pillarize
from unrealnet_train import FEATURE_NAMES


def cloud(seed=0, n=3000):
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-3.4, 3.4, (n, 2)), rng.normal(-0.6, 0.05, n)]
    return pts.astype(np.float32)


def batch_of(clouds):
    feats, cells = [], []
    for b, p in enumerate(clouds):
        f, c = pillarize(p)
        feats.append(f)
        cells.append(c + b * 19600)
    return torch.from_numpy(np.concatenate(feats)), torch.from_numpy(np.concatenate(cells))


def test_parameter_count_and_output_shapes():
    torch.manual_seed(0)
    m = UNRealNet()
    n = parameter_count(m)
    assert 1.8e6 < n < 2.3e6, n
    f, c = batch_of([cloud(0), cloud(1)])
    mean, std = m(f, c, 2)
    assert mean.shape == std.shape == (2, 7, 140, 140)
    assert torch.isfinite(mean).all() and (std > 0).all()
    scale = torch.tensor([OUTPUT_SCALE[k] for k in FEATURE_NAMES]).view(1, 7, 1, 1)
    ls = (std / scale).log()
    assert (ls >= LOG_STD_MIN - 1e-4).all() and (ls <= LOG_STD_MAX + 1e-4).all()
    # initial heights start near -1.1 m (the middle of the trained sensor heights)
    assert abs(float(mean[:, 0].detach().mean()) + 1.1) < 0.1


def test_layer_sizes_follow_the_table():
    m = UNRealNet().eval()
    sizes = {}
    for name in ("down1", "down2", "down3", "down4", "channel_fc", "up1", "up2", "up3", "up4"):
        getattr(m, name).register_forward_hook(lambda mod, i, o, name=name: sizes.__setitem__(name, tuple(o.shape[1:])))
    f, c = batch_of([cloud()])
    with torch.no_grad():
        m(f, c, 1)
    assert sizes == {
        "down1": (32, 70, 70), "down2": (64, 35, 35), "down3": (128, 17, 17), "down4": (256, 8, 8),
        "channel_fc": (256, 8, 8), "up1": (128, 17, 17), "up2": (64, 35, 35), "up3": (32, 70, 70),
        "up4": (32, 140, 140),
    }


def test_cell_index_maps_to_row_and_col_per_sample():
    m = UNRealNet().eval()
    # one point in sample 0 at cell (3, 100), one in sample 1 at cell (120, 7)
    feats = torch.rand(2, 8)
    cells = torch.tensor([3 * 140 + 100, 19600 + 120 * 140 + 7])
    with torch.no_grad():
        g = m.grid_features(feats, cells, 2)
    assert g.shape == (2, 32, 140, 140)
    nz = g.abs().sum(1).nonzero().tolist()
    expect = []
    if g[0, :, 3, 100].abs().sum() > 0:
        expect.append([0, 3, 100])
    if g[1, :, 120, 7].abs().sum() > 0:
        expect.append([1, 120, 7])
    assert nz == expect and len(expect) == 2


def test_scatter_max_equals_relu_then_max_pool_with_gradients():
    torch.manual_seed(1)
    f = torch.randn(500, 32, dtype=torch.float64, requires_grad=True)
    c = torch.randint(0, 60, (500,))
    out = scatter_max(f, c, 64, 32)
    g = torch.randn_like(out)
    out.backward(g)
    g1 = f.grad.clone()
    f.grad = None
    ref = torch.zeros(64, 32, dtype=torch.float64).scatter_reduce(
        0, c.view(-1, 1).expand(-1, 32), torch.relu(f), reduce="amax", include_self=True)
    ref.backward(g)
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(g1, f.grad)
    assert (out[60:] == 0).all()  # empty cells are zero


def test_point_linear_bn_equals_linear_then_batchnorm():
    torch.manual_seed(2)
    x = (torch.randn(4000, 8) * torch.tensor([3, 3, 1, 0.02, 0.02, 0.1, 0.1, 2.0]) + 0.3).double()
    fused = PointLinearBN(8, 32).double()
    ref = nn.Sequential(nn.Linear(8, 32), nn.BatchNorm1d(32)).double()
    with torch.no_grad():
        fused.bn.weight.uniform_(0.5, 2)
        fused.bn.bias.uniform_(-1, 1)
    ref[0].load_state_dict(fused.linear.state_dict())
    ref[1].load_state_dict(fused.bn.state_dict())
    for _ in range(2):
        y1, y2 = fused(x), ref(x)
        torch.testing.assert_close(y1, y2)
        g = torch.randn_like(y1)
        y1.backward(g)
        y2.backward(g)
    for a, b in [(fused.linear.weight, ref[0].weight), (fused.linear.bias, ref[0].bias),
                 (fused.bn.weight, ref[1].weight), (fused.bn.bias, ref[1].bias)]:
        torch.testing.assert_close(a.grad, b.grad, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(fused.bn.running_mean, ref[1].running_mean)
    torch.testing.assert_close(fused.bn.running_var, ref[1].running_var)
    fused.eval()
    ref.eval()
    torch.testing.assert_close(fused(x), ref(x))
    assert set(fused.state_dict()) == {"linear.weight", "linear.bias", "bn.weight", "bn.bias", "bn.running_mean",
                                       "bn.running_var", "bn.num_batches_tracked"}


def test_point_order_does_not_matter():
    m = UNRealNet().eval()
    f, c = batch_of([cloud(3)])
    perm = torch.randperm(len(f), generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        a = m(f, c, 1)
        b = m(f[perm], c[perm], 1)
    torch.testing.assert_close(a[0], b[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(a[1], b[1], rtol=0, atol=1e-6)


def test_two_pointnet_layers_and_config_round_trip():
    cfg = ModelConfig(pointnet_layers=2)
    m = build_model(cfg.to_dict())
    assert m.config == cfg
    f, c = batch_of([cloud()])
    mean, std = m(f, c, 1)
    assert mean.shape == (1, 7, 140, 140)
    with pytest.raises(ValueError):
        UNRealNet(ModelConfig(cells_per_side=100))


def test_predict_helper_and_a_few_steps_reduce_the_loss():
    torch.manual_seed(0)
    m = UNRealNet()
    pts = cloud(5, 4000)
    f, c = batch_of([pts])
    label = torch.full((1, 7, 140, 140), float("nan"))
    mask = torch.zeros(1, 140, 140, dtype=torch.bool)
    mask[:, 20:120, 20:120] = True
    label[:, :, 20:120, 20:120] = torch.tensor([-0.6, -0.58, 0.02, 0.05, 0.005, 0.05, 0.01]).view(1, 7, 1, 1)
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    losses = []
    for _ in range(12):
        mean, std = m(f, c, 1)
        loss = gaussian_nll(mean, std, label, mask)
        opt.zero_grad()
        loss.backward()
        assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)
        torch.nn.utils.clip_grad_norm_(m.parameters(), 5.0)  # as train.py
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] - 0.3, losses
    mean, std = predict(m, [pts, pts[:100]])
    assert mean.shape == std.shape == (2, 7, 140, 140) and mean.dtype == np.float32
    assert m.training  # restored


def test_bf16_autocast_keeps_the_pointnet_and_mean_head_in_float32():
    torch.manual_seed(0)
    m = UNRealNet()
    with torch.no_grad():  # non-trivial heads, so the UNet's output matters
        for head in (m.mean_head, m.std_head):
            head.weight.normal_(std=0.05)
    f, c = batch_of([cloud(0), cloud(1)])
    m.eval()
    with torch.no_grad():
        mean32, std32 = m(f, c, 2)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mean16, std16 = m(f, c, 2)
    assert mean16.dtype == std16.dtype == torch.float32
    # only the UNet body is rounded to 8 mantissa bits: close, not equal
    scale = torch.tensor([OUTPUT_SCALE[k] for k in FEATURE_NAMES]).view(1, 7, 1, 1)
    err = ((mean16 - mean32) / scale).abs()
    assert 0 < float(err.max()) < 0.05, float(err.max())
    assert float((std16 / std32).log().abs().max()) < 0.05
    # the PointNet grid is float32 under autocast (exact ties and the additive skip keep full precision)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        g = m.grid_features(f, c, 2)
    assert g.dtype == torch.float32
    m.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mean, std = m(f, c, 2)
    lab = torch.zeros(2, 7, 140, 140)
    gaussian_nll(mean, std, lab, torch.ones(2, 140, 140, dtype=torch.bool)).backward()
    for name, p in m.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.dtype == torch.float32, name


def test_outputs_are_valid_by_construction_even_for_extreme_raw_values():
    from unrealnet_train.model import valid_features

    torch.manual_seed(1)
    raw = torch.cat([torch.randn(2, 6, 20, 20) * 50, torch.full((1, 6, 20, 20), -1e4), torch.full((1, 6, 20, 20), 1e4)])
    f = valid_features(raw)
    i = {n: k for k, n in enumerate(FEATURE_NAMES)}
    assert torch.isfinite(f).all()
    assert (f[:, i["step"]] >= 0).all() and (f[:, i["local_rough"]] >= 0).all() and (f[:, i["rough"]] >= 0).all()
    for a in ("local_slope", "slope"):
        assert (f[:, i[a]] >= 0).all() and (f[:, i[a]] <= math.pi / 2).all()
    assert (f[:, i["elevation"]] >= f[:, i["terrain"]]).all()
    assert torch.equal(f[:, i["elevation"]], f[:, i["terrain"]] + f[:, i["step"]])
    # near the identity of the raw (normalised) value where labels lie: a 0.3 rad slope stays 0.3 rad within 2 %
    r = torch.zeros(1, 6, 1, 1)
    r[0, 4] = 0.3 / OUTPUT_SCALE["slope"]
    assert abs(float(valid_features(r)[0, i["slope"]]) - 0.3) < 0.006


def test_stddev_is_positive_and_bounded_for_extreme_inputs():
    m = UNRealNet().eval()
    with torch.no_grad():
        m.std_head.bias.fill_(1e4)
        f, c = batch_of([cloud()])
        _, hi = m(f, c, 1)
        m.std_head.bias.fill_(-1e4)
        _, lo = m(f, c, 1)
    scale = torch.tensor([OUTPUT_SCALE[k] for k in FEATURE_NAMES]).view(1, 7, 1, 1)
    assert torch.isfinite(hi).all() and (lo > 0).all()
    assert ((hi / scale).log() <= LOG_STD_MAX + 1e-3).all() and ((lo / scale).log() >= LOG_STD_MIN - 1e-3).all()


def test_upsampling_cannot_make_a_checkerboard():
    """A constant and a linear ramp stay exactly constant / linear through each
    fixed interpolation, whatever the parity of the output cell (a 3x3
    stride-2 transposed conv gives even and odd cells 2 and 1 taps)."""
    from unrealnet_train.model import LinearUp2

    for odd, h in ((True, 8), (True, 17), (False, 35), (False, 70)):
        up = LinearUp2(odd)
        const = up(torch.full((1, 3, h, h), 2.5))
        assert torch.allclose(const, torch.full_like(const, 2.5))
        ramp = torch.arange(h, dtype=torch.float32).view(1, 1, 1, h).expand(1, 3, h, h)
        y = up(ramp)[0, 0, 0]
        d = y[2:-2].diff()
        assert torch.allclose(d, torch.full_like(d, 0.5)), (odd, h, d)
    # the old layer on the same constant input: even and odd outputs differ
    t = torch.nn.ConvTranspose2d(1, 1, 3, stride=2, bias=False)
    torch.nn.init.constant_(t.weight, 1.0)
    y = t(torch.ones(1, 1, 8, 8))[0, 0, 4]
    assert y[3] != y[4]


def test_warm_start_from_a_1x_state_keeps_the_encoder_and_maps_the_heads():
    from unrealnet_train.model import RAW_MEAN_FEATURES, warm_start_state

    torch.manual_seed(3)
    new = UNRealNet()
    old = {k: v.clone() for k, v in new.state_dict().items() if not k.startswith(("up", "mean_head"))}
    old["up1.0.weight"] = torch.randn(256, 128, 3, 3)
    old["up1.0.bias"] = torch.randn(128)
    old["mean_head.weight"] = torch.randn(7, 32, 3, 3)
    old["mean_head.bias"] = torch.randn(7)
    st = warm_start_state(old, new)
    new.load_state_dict(st)
    assert torch.equal(st["down3.0.weight"], old["down3.0.weight"])
    w = st["up1.conv.weight"]
    assert w.shape == (128, 256, 3, 3) and torch.equal(w[:, :, 0], torch.zeros_like(w[:, :, 0]))
    assert torch.allclose(w[:, :, 1, 1], old["up1.0.weight"].sum((2, 3)).t() / 4)
    k = RAW_MEAN_FEATURES.index("slope")
    assert torch.equal(st["mean_head.weight"][k], old["mean_head.weight"][FEATURE_NAMES.index("slope")])


def test_warm_start_from_the_shipped_onnx_reproduces_it():
    """`train --init-onnx models/unrealnet-v1.onnx` on a fresh machine: the
    committed model's initializers give back its predictions (eval mode)."""
    from pathlib import Path

    import onnxruntime as ort

    from unrealnet_train import warmstart

    from unrealnet_train.export import read_metadata

    path = Path(__file__).resolve().parents[2] / "models" / "unrealnet-v1.onnx"
    f, c = batch_of([cloud(0)])
    # the architecture the file records (a distilled student's separable layers)
    m = UNRealNet(ModelConfig.from_dict(read_metadata(path).get("model_config") or {}))
    warmstart.init_from_onnx(m, path, f, log=lambda *_: None)
    m.eval()
    with torch.no_grad():
        mean, std = m(f, c, 1)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    om, os_ = sess.run(["mean", "stddev"], {"points": f.numpy(), "cell_index": c.numpy()})
    np.testing.assert_allclose(mean.numpy(), om, atol=2e-4)
    np.testing.assert_allclose(std.numpy(), os_, rtol=1e-3, atol=1e-5)


# --------------------------------------------------------------------------
# depthwise-separable layers (issue 30: the distilled student)


def test_separable_config_is_validated_and_round_trips():
    with pytest.raises(ValueError, match="separable"):
        ModelConfig(separable=("down5",))
    with pytest.raises(ValueError, match="separable"):
        ModelConfig(separable=("up4", "up4"))
    cfg = ModelConfig(separable=("down1", "heads"))
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert ModelConfig.from_dict({}).separable == ()


def test_separable_factors_reproduce_a_kernel_that_is_rank_one_per_input_channel():
    from unrealnet_train.model import separable_from_full

    g = torch.Generator().manual_seed(3)
    dw, pw = torch.randn(16, 1, 3, 3, generator=g), torch.randn(24, 16, 1, 1, generator=g)
    full = pw[:, :, 0, 0][:, :, None, None] * dw[:, 0][None]  # [24, 16, 3, 3]
    d2, p2 = separable_from_full(full)
    x = torch.randn(2, 16, 11, 11, generator=g)
    want = torch.nn.functional.conv2d(x, full, padding=1)
    got = torch.nn.functional.conv2d(torch.nn.functional.conv2d(x, d2, padding=1, groups=16), p2)
    torch.testing.assert_close(got, want, atol=1e-4, rtol=1e-4)
    # a kernel that is not rank one is only approximated: the factors are its best rank-1 slices
    noisy = full + 0.5 * torch.randn(full.shape, generator=g)
    d3, p3 = separable_from_full(noisy)
    err = (p3[:, :, 0, 0][:, :, None, None] * d3[:, 0][None] - noisy).square().sum()
    assert err < (full - noisy).square().sum()


def test_a_separable_student_has_fewer_multiply_adds_and_starts_from_the_teacher():
    from unrealnet_train.model import SepConv

    teacher = UNRealNet().eval()
    student = UNRealNet(ModelConfig(separable=("down1", "up3", "up4", "heads")))
    student.load_state_dict(warm_start_state(teacher.state_dict(), student))
    assert isinstance(student.down1[0], SepConv) and isinstance(student.up4.conv, SepConv)
    assert student.heads_dw is not None and student.mean_head.kernel_size == (1, 1)
    # the unchanged layers are the teacher's
    for k in ("down2.0.weight", "up1.conv.weight", "channel_fc.weight", "pointnet.0.linear.weight"):
        assert torch.equal(student.state_dict()[k], teacher.state_dict()[k]), k
    # down1's factors are the rank-1 fit of the teacher's kernel, its bias the teacher's
    assert torch.equal(student.down1[0].pw.bias, teacher.down1[0].bias)
    f, c = batch_of([cloud(0)])
    student.eval()
    with torch.no_grad():
        mean, std = student(f, c, 1)
    assert mean.shape == (1, 7, 140, 140) and torch.isfinite(mean).all() and (std > 0).all()
    n_full = sum(p.numel() for p in teacher.parameters())
    n_sep = sum(p.numel() for p in student.parameters())
    assert n_sep < n_full

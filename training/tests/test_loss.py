"""The masked Gaussian NLL (paper eq. loss_fn)."""

from __future__ import annotations

import math

import torch

from unrealnet_train.loss import gaussian_nll, per_feature_nll


def test_hand_values_and_normalisation():
    mean = torch.zeros(1, 7, 2, 2)
    std = torch.ones(1, 7, 2, 2)
    label = torch.zeros(1, 7, 2, 2)
    label[0, 0, 0, 0] = 2.0  # nll = 0.5 * 4 = 2
    std[0, 1, 0, 0] = math.e  # nll = 1
    mask = torch.zeros(1, 2, 2, dtype=torch.bool)
    mask[0, 0, 0] = True  # 7 valid entries
    loss = gaussian_nll(mean, std, label, mask)
    assert abs(float(loss) - 3.0 / 7) < 1e-6
    s, c = per_feature_nll(mean, std, label, mask)
    assert c.tolist() == [1] * 7
    assert abs(float(s.sum() / c.sum()) - float(loss)) < 1e-7


def test_minimised_at_the_sample_mean_and_spread():
    torch.manual_seed(0)
    mu0, s0 = torch.tensor([-0.6, 0.02, 0.3]), torch.tensor([0.05, 0.004, 0.1])
    label = (mu0.view(1, 3, 1, 1) + s0.view(1, 3, 1, 1) * torch.randn(8, 3, 30, 30)).double()
    mask = torch.ones(8, 30, 30, dtype=torch.bool)
    sample_mean = label.mean(dim=(0, 2, 3))
    sample_std = label.std(dim=(0, 2, 3), unbiased=False)
    torch.testing.assert_close(sample_std.float(), s0, rtol=0.05, atol=0)
    # the gradient vanishes at the sample mean and (maximum-likelihood) spread
    mu = sample_mean.clone().requires_grad_()
    log_s = sample_std.log().requires_grad_()
    loss = gaussian_nll(mu.view(1, 3, 1, 1).expand_as(label), log_s.exp().view(1, 3, 1, 1).expand_as(label), label, mask)
    loss.backward()
    assert mu.grad.abs().max() < 1e-9 and log_s.grad.abs().max() < 1e-9
    # and the minimum is a minimum: perturbing either raises the loss
    def at(m, s):
        return float(gaussian_nll(m.view(1, 3, 1, 1).expand_as(label), s.view(1, 3, 1, 1).expand_as(label), label, mask))
    best = at(sample_mean, sample_std)
    assert at(sample_mean + 0.01 * s0, sample_std) > best
    assert at(sample_mean, sample_std * 1.1) > best
    assert at(sample_mean, sample_std * 0.9) > best


def test_masked_and_nan_labels_give_no_nan_and_zero_gradients():
    torch.manual_seed(1)
    mean = torch.randn(2, 7, 5, 5, requires_grad=True)
    raw_std = torch.randn(2, 7, 5, 5, requires_grad=True)
    label = torch.randn(2, 7, 5, 5)
    mask = torch.rand(2, 5, 5) > 0.5
    label[~mask.unsqueeze(1).expand_as(label)] = float("nan")  # no value where unmasked
    label[0, 3, 0, 0] = float("nan")  # a NaN inside the mask: excluded too
    mask[0, 0, 0] = True
    loss = gaussian_nll(mean, raw_std.exp(), label, mask)
    loss.backward()
    assert torch.isfinite(loss)
    assert torch.isfinite(mean.grad).all() and torch.isfinite(raw_std.grad).all()
    invalid = ~(mask.unsqueeze(1) & torch.isfinite(label))
    assert (mean.grad[invalid] == 0).all() and (raw_std.grad[invalid] == 0).all()
    assert (mean.grad[~invalid] != 0).any()
    # a finite label outside the mask is ignored as well
    label2 = torch.nan_to_num(label, nan=100.0)
    loss2 = gaussian_nll(mean, raw_std.exp(), label2, mask & torch.isfinite(label).all(1))
    assert torch.isfinite(loss2)


def test_empty_mask_is_zero_and_per_feature_mask():
    mean = torch.zeros(1, 7, 3, 3, requires_grad=True)
    std = torch.ones(1, 7, 3, 3)
    label = torch.full((1, 7, 3, 3), float("nan"))
    loss = gaussian_nll(mean, std, label, torch.zeros(1, 3, 3, dtype=torch.uint8))
    loss.backward()
    assert float(loss.detach()) == 0.0 and (mean.grad == 0).all()
    # a [B, 7, N, N] mask selects per feature
    label = torch.ones(1, 7, 3, 3)
    m7 = torch.zeros(1, 7, 3, 3, dtype=torch.bool)
    m7[0, 2, 1, 1] = True
    assert abs(float(gaussian_nll(mean.detach(), std, label, m7)) - 0.5) < 1e-7

"""The paper's training objective (eq. `loss_fn`): masked Gaussian NLL.

For every feature f and cell (i, j) where the label exists (``label_mask`` and
a finite label value), the negative log-likelihood of the label under the
predicted factorised Gaussian, without the constant 0.5 ln(2 pi)::

    nll = ln(sigma) + 0.5 * ((y - mu) / sigma) ** 2

summed over the masked entries and divided by their number (at least 1).

No per-feature weighting: the Gaussian NLL is unit-invariant up to a constant
(measuring a feature in other units adds ln(scale) to its nll and leaves the
gradients unchanged), so heights in metres and angles in radians already
contribute comparably. `per_feature_nll` reports the mean nll per feature
(in the model's physical units) for logs.

Masked-out entries are replaced before any arithmetic, so NaN labels never
reach the graph: their gradients are exactly zero.
"""

from __future__ import annotations

import torch


def _valid(label_mean: torch.Tensor, label_mask: torch.Tensor) -> torch.Tensor:
    """[B, 7, N, N] bool: mask (broadcast from [B, N, N]) and finite label."""
    m = label_mask.bool()
    if m.dim() == label_mean.dim() - 1:
        m = m.unsqueeze(1)
    return m & torch.isfinite(label_mean)


def nll_terms(mean, stddev, label_mean, label_mask):
    """Per-entry nll (0 where masked) and the validity mask, both [B, 7, N, N]."""
    valid = _valid(label_mean, label_mask)
    y = torch.where(valid, label_mean, mean.detach())
    sigma = torch.where(valid, stddev, torch.ones_like(stddev))
    z = (y - mean) / sigma
    nll = torch.log(sigma) + 0.5 * z * z
    return torch.where(valid, nll, torch.zeros_like(nll)), valid


def gaussian_nll(mean, stddev, label_mean, label_mask) -> torch.Tensor:
    """Masked Gaussian NLL, averaged over the valid (feature, cell) entries.

    Args:
        mean, stddev: [B, 7, N, N] predictions (stddev > 0), m / rad.
        label_mean: [B, 7, N, N] labels, NaN where there is no value.
        label_mask: [B, N, N] (or [B, 7, N, N]) bool / uint8, 1 = labelled.
    """
    nll, valid = nll_terms(mean, stddev, label_mean, label_mask)
    return nll.sum() / valid.sum().clamp(min=1)


@torch.no_grad()
def per_feature_nll(mean, stddev, label_mean, label_mask):
    """(sum of nll per feature [7], count per feature [7]) for logging."""
    nll, valid = nll_terms(mean, stddev, label_mean, label_mask)
    dims = [d for d in range(nll.dim()) if d != 1]
    return nll.sum(dim=dims), valid.sum(dim=dims)

"""UNRealNet: PointNet + cell-wise max pool + UNet with Gaussian heads.

The paper's Appendix table "Network Architecture", layer by layer:

===================  ==============  ==============  ==========================
layer                input           output          here
===================  ==============  ==============  ==========================
PointNet             points x 8      32 x 140 x 140  Linear(8, 32) + BN per
                                                     point, then ReLU + max per
                                                     cell as one scatter-max
                                                     into zeros (empty pillars
                                                     0, as in PointPillars)
Downsample 1         32 x 140        32 x 70         conv 3x3 s2 p1 + ReLU
Downsample 2         32 x 70         64 x 35         conv 3x3 s2 p1 + ReLU
Downsample 3         64 x 35         128 x 17        conv 3x3 s2 p0 + ReLU
Downsample 4         128 x 17        256 x 8         conv 3x3 s2 p0 + ReLU
Channel-Wise Conv    256 x 8 x 8     256 x 8 x 8     per-channel FC over the 64
                                                     positions, no activation
Upsample 1           256 x 8         128 x 17        tconv 3x3 s2 p0 + ReLU
Upsample 2           128 x 17        64 x 35         tconv 3x3 s2 p0 + ReLU (*)
Upsample 3           64 x 35         32 x 70         tconv 3x3 s2 p1 op1 + ReLU (*)
Upsample 4           32 x 70         32 x 140        tconv 3x3 s2 p1 op1 + ReLU (*)
Mean head            32 x 140        7 x 140         conv 3x3 p1
Stddev head          32 x 140        7 x 140         conv 3x3 p1, exp
===================  ==============  ==============  ==========================

(*) UNet skips: the output of Upsample 1, 2, 3 is concatenated with the encoder
feature of the same size (Downsample 3, 2, 1 outputs) and the concatenation is
the next transposed conv's input (so Upsample 2, 3, 4 take 256, 128, 64
channels; the table lists the channels before the concatenation). At full
resolution the PointNet grid is added to Upsample 4's output (an additive skip,
both 32 x 140 x 140), so the heads take 32 channels as in the table. A 3x3
fusion conv after each concatenation would cost twice the compute (the one at
140 x 140 alone is 40 % of it) for little gain on a 2-core CPU. About 2.0 M
parameters, 1.0 M of them the channel-wise layer; about 0.4 GMAC per sample.

The table's heads have 8 channels; our labels have 7 features (terrain,
elevation, step, local_slope, local_rough, slope, rough), so the heads have 7.

Units: the heads predict normalised values; the model multiplies the mean by
fixed per-feature scales (`OUTPUT_SCALE`, buffers) and adds log(scale) to the
log-stddev, so `mean` and `stddev` come out in physical units (m, rad) in the
gravity-aligned sensor frame G (heights relative to the sensor). The raw
log-stddev is clamped to [LOG_STD_MIN, LOG_STD_MAX] = [-7, 3] before the exp
(stddev between 9e-4 and 20 times the feature's scale), so the NLL cannot
diverge on over-confident cells. The inputs are divided by fixed per-value
scales (`INPUT_SCALE`) before the PointNet so that centimetre offsets and
metre coordinates start at comparable magnitudes.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from . import FEATURE_COUNT, FEATURE_NAMES
from .pillars import PILLAR_FEATURES, PillarSpec, pillarize

#: Divisors of the eight pillar values (x, y, z, dx, dy, dz_mean, dz_min, ln1p n).
INPUT_SCALE = (3.5, 3.5, 1.0, 0.025, 0.025, 0.1, 0.1, 2.0)
#: Per-feature output scale (m or rad), about the labels' spread.
OUTPUT_SCALE = {
    "terrain": 0.5,
    "elevation": 0.5,
    "step": 0.2,
    "local_slope": 0.3,
    "local_rough": 0.01,
    "slope": 0.3,
    "rough": 0.03,
}
#: Initial mean of the height features (m, relative to the sensor).
INITIAL_MEAN_M = {"terrain": -0.6, "elevation": -0.6}
LOG_STD_MIN = -7.0
LOG_STD_MAX = 3.0


@dataclass
class ModelConfig:
    cells_per_side: int = 140
    pointnet_channels: int = 32
    pointnet_layers: int = 1  # 1 = the table; 2 adds Linear(32, 32) + BN + ReLU
    channels: tuple = (32, 64, 128, 256)
    features: int = FEATURE_COUNT

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        d = dict(d)
        d["channels"] = tuple(d.get("channels", (32, 64, 128, 256)))
        return ModelConfig(**d)


class ChannelWiseFC(nn.Module):
    """Per-channel fully connected layer over the spatial positions
    (context-encoder style): y[b, c, :] = W[c] @ x[b, c, :] + bias[c]."""

    def __init__(self, channels: int, positions: int):
        super().__init__()
        bound = 1.0 / math.sqrt(positions)
        self.weight = nn.Parameter(torch.empty(channels, positions, positions).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(channels, positions).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        y = torch.einsum("bci,cji->bcj", x.reshape(b, c, h * w), self.weight) + self.bias
        return y.reshape(b, c, h, w)


def _conv(cin, cout, k=3, s=1, p=1):
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride=s, padding=p), nn.ReLU(inplace=True))


def _tconv(cin, cout, p, op):
    return nn.Sequential(
        nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=p, output_padding=op), nn.ReLU(inplace=True)
    )


class PointLinearBN(nn.Module):
    """Linear(8, C) followed by BatchNorm1d(C), folded into one affine map.

    In training mode the batch statistics of the linear's output follow from
    the input's mean and 8 x 8 covariance (`mean_y = W mean_x + b`,
    `var_y = diag(W cov_x W^T)`), so normalising is one [M, 8] x [8, C]
    matmul instead of several passes over [M, C]. The input (pillar values)
    needs no gradient; gradients reach W, b, gamma and beta through the folded
    weights exactly as through Linear + BatchNorm1d (biased variance for
    normalising, unbiased for the running variance, momentum 0.1). Eval mode
    uses the running statistics. State-dict keys: `linear.*`, `bn.*` as for
    the two separate modules.
    """

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.linear = nn.Linear(cin, cout)
        self.bn = nn.BatchNorm1d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w, b, bn = self.linear.weight, self.linear.bias, self.bn
        if self.training and x.shape[0] > 1:
            with torch.no_grad():
                xd = x.double()
                mx = xd.mean(0)
                xc = xd - mx
                cov = (xc.t() @ xc) / x.shape[0]
            mx, cov = mx.to(x.dtype), cov.to(x.dtype)
            mean_y = w @ mx + b
            var_y = ((w @ cov) * w).sum(1).clamp(min=0)
            with torch.no_grad():
                n = x.shape[0]
                bn.running_mean.mul_(1 - bn.momentum).add_(bn.momentum * mean_y.detach())
                bn.running_var.mul_(1 - bn.momentum).add_(bn.momentum * var_y.detach() * n / (n - 1))
                bn.num_batches_tracked.add_(1)
        else:
            mean_y = bn.running_mean
            var_y = bn.running_var
        g = bn.weight * torch.rsqrt(var_y + bn.eps)
        return torch.addmm(bn.bias + (b - mean_y) * g, x, (w * g.unsqueeze(1)).t())


class _ScatterMax(torch.autograd.Function):
    """max(0, max over the cell's points) per (cell, channel); the gradient
    goes to the points that attain it (all of them on exact ties)."""

    @staticmethod
    def forward(ctx, f, cell_index, cells: int):
        idx = cell_index.view(-1, 1).expand(-1, f.shape[1])
        out = torch.zeros(cells, f.shape[1], dtype=f.dtype, device=f.device)
        out = out.scatter_reduce(0, idx, f, reduce="amax", include_self=True)
        # row gathers (index_select) are faster on CPU than gather with the expanded index
        ctx.save_for_backward(cell_index, (f != out.index_select(0, cell_index)) | (f <= 0))  # True = no gradient
        return out

    @staticmethod
    def backward(ctx, grad):
        cell_index, lose = ctx.saved_tensors
        return grad.index_select(0, cell_index).masked_fill_(lose, 0.0), None, None


def scatter_max(f: torch.Tensor, cell_index: torch.Tensor, cells: int, channels: int) -> torch.Tensor:
    """[cells, channels] = max(0, max of f's rows per cell), empty cells 0.

    With zeros and include_self this is ReLU then max pool (PointPillars'
    empty pillars are zero). Plain `scatter_reduce` when no gradient is needed
    (eval, ONNX export: ScatterElements with reduction max); in training a
    lean custom backward (gather at the winners; faster on CPU than
    scatter_reduce's own, which also splits the gradient among ties).
    """
    if torch.is_grad_enabled() and f.requires_grad and not torch.jit.is_tracing() and not torch.onnx.is_in_onnx_export():
        return _ScatterMax.apply(f, cell_index, cells)
    idx = cell_index.view(-1, 1).expand(-1, channels)
    out = torch.zeros(cells, channels, dtype=f.dtype, device=f.device)
    return out.scatter_reduce(0, idx, f, reduce="amax", include_self=True)


class UNRealNet(nn.Module):
    """forward(features [M, 8], cell_index [M] int64 (sample b's cells offset
    by b * 19600), batch_size) -> (mean, stddev), each [B, 7, 140, 140] in m
    or rad, frame G."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        cfg = config or ModelConfig()
        if cfg.cells_per_side != 140 or tuple(cfg.channels) != (32, 64, 128, 256):
            raise ValueError("the paddings below are for the paper's 140 x 140 grid and channels (32, 64, 128, 256)")
        self.config = cfg
        self.side = cfg.cells_per_side
        c0 = cfg.pointnet_channels
        c1, c2, c3, c4 = cfg.channels
        # the last ReLU is the scatter-max's (max with the empty pillar's 0)
        layers: list[nn.Module] = [PointLinearBN(PILLAR_FEATURES, c0)]
        for _ in range(cfg.pointnet_layers - 1):
            layers += [nn.ReLU(inplace=True), nn.Linear(c0, c0), nn.BatchNorm1d(c0)]
        self.pointnet = nn.Sequential(*layers)
        self.register_buffer("input_scale", torch.tensor(INPUT_SCALE, dtype=torch.float32))

        self.down1 = _conv(c0, c1, s=2, p=1)  # 140 -> 70
        self.down2 = _conv(c1, c2, s=2, p=1)  # 70 -> 35
        self.down3 = _conv(c2, c3, s=2, p=0)  # 35 -> 17
        self.down4 = _conv(c3, c4, s=2, p=0)  # 17 -> 8
        self.channel_fc = ChannelWiseFC(c4, 8 * 8)
        self.up1 = _tconv(c4, c3, p=0, op=0)  # 8 -> 17
        self.up2 = _tconv(2 * c3, c2, p=0, op=0)  # 17 -> 35, input [up1, down3]
        self.up3 = _tconv(2 * c2, c1, p=1, op=1)  # 35 -> 70, input [up2, down2]
        self.up4 = _tconv(2 * c1, c0, p=1, op=1)  # 70 -> 140, input [up3, down1]
        self.mean_head = nn.Conv2d(c0, cfg.features, 3, padding=1)
        self.std_head = nn.Conv2d(c0, cfg.features, 3, padding=1)
        for head in (self.mean_head, self.std_head):
            nn.init.normal_(head.weight, std=1e-3)
            nn.init.zeros_(head.bias)
        with torch.no_grad():  # start terrain and elevation at a typical -0.6 m (sensor 0.4-0.8 m up)
            for i, name in enumerate(FEATURE_NAMES[: cfg.features]):
                if name in INITIAL_MEAN_M:
                    self.mean_head.bias[i] = INITIAL_MEAN_M[name] / OUTPUT_SCALE[name]
        # channels_last conv weights: NHWC convolutions, ~10 % faster on CPU (values unchanged)
        self.to(memory_format=torch.channels_last)
        scale = torch.tensor([OUTPUT_SCALE[n] for n in FEATURE_NAMES[: cfg.features]], dtype=torch.float32)
        self.register_buffer("output_scale", scale.view(1, -1, 1, 1))
        self.register_buffer("log_output_scale", scale.log().view(1, -1, 1, 1))

    def grid_features(self, features: torch.Tensor, cell_index: torch.Tensor, batch_size: int) -> torch.Tensor:
        """PointNet + cell-wise max pool: [B, 32, 140, 140] (channel-first,
        [row, col] = cell index row * 140 + col)."""
        with _float32(features.device.type):
            f = self.pointnet(features.float() / self.input_scale)  # [M, C], before the ReLU
            c = self.config.pointnet_channels  # a Python int keeps the ONNX graph static
            pooled = scatter_max(f, cell_index, batch_size * self.side * self.side, c)  # ReLU + max pool
        # [B, H, W, C] seen as [B, C, H, W]: exactly the channels_last layout, no copy
        grid = pooled.view(batch_size, self.side, self.side, c).permute(0, 3, 1, 2)
        return grid.contiguous(memory_format=torch.channels_last)

    def unet(self, g: torch.Tensor) -> torch.Tensor:
        """The encoder-decoder between the pillar grid and the heads (in the
        autocast dtype when autocast is on)."""
        d1 = self.down1(g)
        d2 = self.down2(d1)
        d3 = self.down3(d2)
        d4 = self.down4(d3)
        x = self.channel_fc(d4)
        x = self.up2(torch.cat([self.up1(x), d3], 1))
        x = self.up3(torch.cat([x, d2], 1))
        return self.up4(torch.cat([x, d1], 1))

    def heads(self, x: torch.Tensor, g: torch.Tensor):
        """(mean, stddev) in m / rad from the UNet output x and the pillar grid g."""
        with _float32(x.device.type):
            x = x.float() + g
            mean = self.mean_head(x) * self.output_scale
        log_std = self.std_head(x).float().clamp(LOG_STD_MIN, LOG_STD_MAX) + self.log_output_scale
        return mean, torch.exp(log_std)

    def forward(self, features: torch.Tensor, cell_index: torch.Tensor, batch_size: int):
        g = self.grid_features(features, cell_index, batch_size)
        return self.heads(self.unet(g), g)


def _float32(device_type: str):
    """Mixed precision (`train --bf16`) covers the UNet's convolutions and the
    stddev head only. The PointNet (exact max-pool ties), the additive skip and
    the mean head stay float32 inside this context, so the means keep float32
    resolution (bfloat16 keeps 8 significant bits: 16 mm steps at 2 m); the
    bfloat16 log-stddev (|value| <= 7) is rounded by at most 0.016, 1.6 % of
    the stddev. Without autocast (eval, ONNX export) it is a no-op."""
    if torch.is_autocast_enabled(device_type):
        return torch.autocast(device_type, enabled=False)
    return contextlib.nullcontext()


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def build_model(config: dict | ModelConfig | None = None) -> UNRealNet:
    if isinstance(config, dict):
        config = ModelConfig.from_dict(config)
    return UNRealNet(config)


@torch.no_grad()
def predict(model: UNRealNet, clouds, spec: PillarSpec = PillarSpec(), device=None, batch_size: int = 4):
    """Runs the model (eval mode) on clouds in G (each float32 [n, >=3], m).

    Returns float32 numpy arrays mean, stddev of shape [len(clouds), 7, 140, 140]
    (m / rad). The model's train/eval mode is restored afterwards.
    """
    was_training = model.training
    model.eval()
    device = device or next(model.parameters()).device
    means, stds = [], []
    try:
        for s in range(0, len(clouds), batch_size):
            chunk = clouds[s : s + batch_size]
            feats, cells = [], []
            for b, pts in enumerate(chunk):
                f, c = pillarize(np.asarray(pts), spec)
                feats.append(f)
                cells.append(c + b * spec.cell_count)
            f = torch.from_numpy(np.concatenate(feats)).to(device)
            c = torch.from_numpy(np.concatenate(cells)).to(device)
            m, sd = model(f, c, len(chunk))
            means.append(m.float().cpu().numpy())
            stds.append(sd.float().cpu().numpy())
    finally:
        model.train(was_training)
    return np.concatenate(means), np.concatenate(stds)

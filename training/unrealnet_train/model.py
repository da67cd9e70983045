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
Upsample 1           256 x 8         128 x 17        conv 3x3 p1 + ReLU at 8 x 8,
                                                     then linear interpolation
                                                     to 17 (input i at 2i+1) (**)
Upsample 2           128 x 17        64 x 35         the same, 17 -> 35 (*)
Upsample 3           64 x 35         32 x 70         the same, 35 -> 70 (input i
                                                     at 2i) (*)
Upsample 4           32 x 70         32 x 140        the same, 70 -> 140 (*)
Mean head            32 x 140        7 x 140         conv 3x3 p1 to 6 raw values,
                                                     mapped to valid features
                                                     (***)
Stddev head          32 x 140        7 x 140         conv 3x3 p1, smoothly bounded
                                                     log, exp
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

(**) Changed in model 2.0: the table's transposed convolutions (3x3,
stride 2) gave a 2-, 4- and 8-cell checkerboard (a kernel not divisible by the
stride covers even and odd output cells with 2 and 1 taps). Each upsampling
is now a 3x3 convolution at the input resolution followed by a fixed linear
interpolation (`LinearUp2`: the mean of two neighbours between them, the
edge repeated at the borders), with exactly the old layer's geometry: same resolutions, channels and sampling positions, the same MACs,
and nothing in it that can tell an even from an odd output cell. The learned
kernels are warm-started from a 1.x model's transposed convolutions
(`warm_start_state`): the new kernel's centre tap is the old kernel's taps
summed over their positions / 4, the old layer's response to a smooth input.

(***) Valid by construction (model 2.0): the mean head gives six raw values
per cell (terrain, step, local_slope, local_rough, slope, rough); terrain is
their first value times its scale, step and the roughnesses are
scale * softplus_10(raw) >= 0 (softplus with sharpness 10 on the normalised
value: within 1.4 % of the feature's scale of max(raw, 0)), both slopes are
(pi/2) tanh(softplus_10(raw) 0.3 / (pi/2)) in [0, pi/2), and elevation =
terrain + step >= terrain. The stddev's log is bounded smoothly to
[LOG_STD_MIN, LOG_STD_MAX] (two softplus, no clamp) before the exp, so the
stddev is positive and finite. Nothing is clamped after the fact.

The table's heads have 8 channels; our labels have 7 features (terrain,
elevation, step, local_slope, local_rough, slope, rough), so the heads have 7.

Units: the heads predict normalised values; the model multiplies the mean by
fixed per-feature scales (`OUTPUT_SCALE`, buffers) and adds log(scale) to the
log-stddev, so `mean` and `stddev` come out in physical units (m, rad) in the
gravity-aligned sensor frame G (heights relative to the sensor). The raw
log-stddev is bounded smoothly to [LOG_STD_MIN, LOG_STD_MAX] = [-7, 3] before
the exp (stddev between 9e-4 and 20 times the feature's scale), so the NLL
cannot diverge on over-confident cells. The inputs are divided by fixed per-value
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
#: Initial mean of the height features (m, relative to the sensor; the
#: middle of the trained sensor heights 0.3-2.0 m).
INITIAL_MEAN_M = {"terrain": -1.1}
LOG_STD_MIN = -7.0
LOG_STD_MAX = 3.0
#: The mean head's raw values, in this order; elevation = terrain + step.
RAW_MEAN_FEATURES = ("terrain", "step", "local_slope", "local_rough", "slope", "rough")
#: Sharpness of the softplus that keeps step and roughness >= 0.
SOFTPLUS_BETA = 10.0
#: Features that are angles in [0, pi/2].
ANGLE_FEATURES = ("local_slope", "slope")
#: Version of the output parametrisation (metadata `heads.version`): 1 = the
#: raw heads of models 1.x, 2 = valid by construction.
HEADS_VERSION = 2
#: Version of the upsampling (metadata `upsampling`): "tconv3x3" for 1.x,
#: "conv3x3+linear" from 2.0.
UPSAMPLING = "conv3x3+linear"


@dataclass
class ModelConfig:
    cells_per_side: int = 140
    pointnet_channels: int = 32
    pointnet_layers: int = 1  # 1 = the table; 2 adds Linear(32, 32) + BN + ReLU
    channels: tuple = (32, 64, 128, 256)
    features: int = FEATURE_COUNT
    #: Convolutions made depthwise-separable (:class:`SepConv`), a subset
    #: of :data:`SEPARABLE_LAYERS`; () = the table's full 3x3 convolutions.
    separable: tuple = ()

    def __post_init__(self) -> None:
        self.separable = tuple(self.separable)
        unknown = [n for n in self.separable if n not in SEPARABLE_LAYERS]
        if unknown or len(set(self.separable)) != len(self.separable):
            raise ValueError(f"separable: {list(self.separable)} must be distinct names among {list(SEPARABLE_LAYERS)}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        d["separable"] = list(self.separable)
        return d

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        d = dict(d)
        d["channels"] = tuple(d.get("channels", (32, 64, 128, 256)))
        d["separable"] = tuple(d.get("separable", ()))
        return ModelConfig(**d)


#: The convolutions :attr:`ModelConfig.separable` may name: every 3x3
#: convolution of the UNet ("heads" = both heads, which then share one
#: depthwise 3x3 and keep a 1x1 each). Model 2.2 makes the ones at the
#: 140 x 140 and 70 x 70 levels and the last decoder level separable (2/3 of
#: the UNet's multiply-adds), model 2.3 all of them.
SEPARABLE_LAYERS = ("down1", "down2", "down3", "down4", "up1", "up2", "up3", "up4", "heads")


class SepConv(nn.Module):
    """A depthwise-separable 3x3 convolution (MobileNet): one 3x3 kernel per
    input channel (`dw`, no bias) and a 1x1 convolution (`pw`, with bias).
    cin (9 + cout) weights instead of 9 cin cout, the same receptive field."""

    def __init__(self, cin: int, cout: int, stride: int = 1, padding: int = 1):
        super().__init__()
        self.dw = nn.Conv2d(cin, cin, 3, stride=stride, padding=padding, groups=cin, bias=False)
        self.pw = nn.Conv2d(cin, cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.pw(self.dw(x))


def separable_from_full(weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The depthwise [cin, 1, 3, 3] and pointwise [cout, cin, 1, 1] weights
    whose product is nearest (least squares) to a full 3x3 kernel [cout, cin,
    3, 3]: per input channel, the best rank-1 factor of its [cout, 9] slice
    (its leading singular pair, split evenly between the two factors)."""
    cout, cin = weight.shape[:2]
    m = weight.detach().double().permute(1, 0, 2, 3).reshape(cin, cout, 9)
    u, s, vh = torch.linalg.svd(m, full_matrices=False)
    r = s[:, 0].sqrt()
    dw = (vh[:, 0, :] * r[:, None]).reshape(cin, 1, 3, 3)
    pw = (u[:, :, 0] * r[:, None]).t().reshape(cout, cin, 1, 1)
    return dw.to(weight.dtype), pw.to(weight.dtype)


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


def _conv(cin, cout, k=3, s=1, p=1, separable=False):
    conv = SepConv(cin, cout, stride=s, padding=p) if separable else nn.Conv2d(cin, cout, k, stride=s, padding=p)
    return nn.Sequential(conv, nn.ReLU(inplace=True))


def softplus(x: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """log(1 + exp(beta x)) / beta, written so it neither overflows nor needs
    a threshold branch (ONNX: Relu, Abs, Exp, Log): relu(x) + log1p(exp(-beta |x|)) / beta."""
    return torch.relu(x) + torch.log(1.0 + torch.exp(-beta * torch.abs(x))) / beta


def _up_axis(x: torch.Tensor, dim: int, odd: bool) -> torch.Tensor:
    """Linear interpolation x 2 along `dim` (see :class:`LinearUp2`)."""
    n = x.shape[dim]
    nxt = torch.cat([x.narrow(dim, 1, n - 1), x.narrow(dim, n - 1, 1)], dim)  # x[i + 1], edge repeated
    y = torch.stack([x, 0.5 * (x + nxt)], dim + 1).flatten(dim, dim + 1)  # x[0], mid, x[1], mid, ...
    return torch.cat([x.narrow(dim, 0, 1), y], dim) if odd else y


class LinearUp2(nn.Module):
    """Fixed linear interpolation to twice the resolution, per channel.

    ``odd=True``: H -> 2H + 1 with input i at output 2i + 1 (the geometry of a
    3x3 stride-2 transposed conv without padding); ``odd=False``: H -> 2H with
    input i at output 2i (padding 1, output padding 1). Cells between two
    inputs get their mean; the border cells repeat the edge. Every output cell
    is a convex combination of inputs with weights that depend only on the
    position between them, so the layer cannot make a checkerboard. (Written
    as slices, a mean and an interleave per axis: cheap memory operations in
    ONNX Runtime, where a depthwise transposed conv is several times slower.)
    """

    def __init__(self, odd: bool):
        super().__init__()
        self.odd = odd

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # channels_last like the convolutions' weights: other layouts send
        # bfloat16 convolutions down PyTorch's slow (non-oneDNN) path
        return _up_axis(_up_axis(x, 3, self.odd), 2, self.odd).contiguous(memory_format=torch.channels_last)


class Up(nn.Module):
    """Upsampling block: 3x3 conv + ReLU at the input resolution, then
    :class:`LinearUp2` (resolution x 2, the old transposed conv's geometry)."""

    def __init__(self, cin: int, cout: int, odd: bool, separable: bool = False):
        super().__init__()
        self.conv = SepConv(cin, cout) if separable else nn.Conv2d(cin, cout, 3, padding=1)
        self.up = LinearUp2(odd)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.up(torch.relu(self.conv(x)))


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

        sep = set(cfg.separable)
        self.down1 = _conv(c0, c1, s=2, p=1, separable="down1" in sep)  # 140 -> 70
        self.down2 = _conv(c1, c2, s=2, p=1, separable="down2" in sep)  # 70 -> 35
        self.down3 = _conv(c2, c3, s=2, p=0, separable="down3" in sep)  # 35 -> 17
        self.down4 = _conv(c3, c4, s=2, p=0, separable="down4" in sep)  # 17 -> 8
        self.channel_fc = ChannelWiseFC(c4, 8 * 8)
        self.up1 = Up(c4, c3, odd=True, separable="up1" in sep)  # 8 -> 17
        self.up2 = Up(2 * c3, c2, odd=True, separable="up2" in sep)  # 17 -> 35, input [up1, down3]
        self.up3 = Up(2 * c2, c1, odd=False, separable="up3" in sep)  # 35 -> 70, input [up2, down2]
        self.up4 = Up(2 * c1, c0, odd=False, separable="up4" in sep)  # 70 -> 140, input [up3, down1]
        if cfg.features != len(FEATURE_NAMES):
            raise ValueError(f"the heads are for the {len(FEATURE_NAMES)} features {FEATURE_NAMES}")
        # separable heads: one shared depthwise 3x3, then a 1x1 per head
        self.heads_dw = nn.Conv2d(c0, c0, 3, padding=1, groups=c0, bias=False) if "heads" in sep else None
        k, pad = (1, 0) if "heads" in sep else (3, 1)
        self.mean_head = nn.Conv2d(c0, len(RAW_MEAN_FEATURES), k, padding=pad)
        self.std_head = nn.Conv2d(c0, cfg.features, k, padding=pad)
        for head in (self.mean_head, self.std_head):
            nn.init.normal_(head.weight, std=1e-3)
            nn.init.zeros_(head.bias)
        with torch.no_grad():  # start terrain at a typical -1.1 m (sensor 0.3-2.0 m up)
            for i, name in enumerate(RAW_MEAN_FEATURES):
                if name in INITIAL_MEAN_M:
                    self.mean_head.bias[i] = INITIAL_MEAN_M[name] / OUTPUT_SCALE[name]
        # channels_last conv weights: NHWC convolutions, ~10 % faster on CPU (values unchanged)
        self.to(memory_format=torch.channels_last)
        scale = torch.tensor([OUTPUT_SCALE[n] for n in FEATURE_NAMES[: cfg.features]], dtype=torch.float32)
        self.register_buffer("output_scale", scale.view(1, -1, 1, 1))
        self.register_buffer("log_output_scale", scale.log().view(1, -1, 1, 1))
        raw_scale = torch.tensor([OUTPUT_SCALE[n] for n in RAW_MEAN_FEATURES], dtype=torch.float32)
        self.register_buffer("raw_scale", raw_scale.view(1, -1, 1, 1))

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
        x = self.channel_fc(d4).contiguous(memory_format=torch.channels_last)
        x = self.up2(torch.cat([self.up1(x), d3], 1))
        x = self.up3(torch.cat([x, d2], 1))
        return self.up4(torch.cat([x, d1], 1))

    def heads(self, x: torch.Tensor, g: torch.Tensor):
        """(mean, stddev) in m / rad from the UNet output x and the pillar grid g."""
        with _float32(x.device.type):
            x = x.float() + g
            if self.heads_dw is not None:
                x = self.heads_dw(x)
            mean = valid_features(self.mean_head(x))
        raw = self.std_head(x).float()
        # smooth bounds [LOG_STD_MIN, LOG_STD_MAX] (no clamp: a gradient everywhere)
        lo = LOG_STD_MIN + softplus(raw - LOG_STD_MIN)
        log_std = LOG_STD_MAX - softplus(LOG_STD_MAX - lo) + self.log_output_scale
        return mean, torch.exp(log_std)

    def forward(self, features: torch.Tensor, cell_index: torch.Tensor, batch_size: int):
        g = self.grid_features(features, cell_index, batch_size)
        return self.heads(self.unet(g), g)


def valid_features(raw: torch.Tensor) -> torch.Tensor:
    """[B, 6, H, W] raw mean-head values (RAW_MEAN_FEATURES, normalised) ->
    [B, 7, H, W] features in m / rad (FEATURE_NAMES order), valid by
    construction: step, roughnesses >= 0; slopes in [0, pi/2]; elevation =
    terrain + step."""
    half_pi = math.pi / 2
    out = {}
    for i, name in enumerate(RAW_MEAN_FEATURES):
        r, scale = raw[:, i : i + 1], OUTPUT_SCALE[name]
        if name == "terrain":
            out[name] = r * scale
        elif name in ANGLE_FEATURES:
            out[name] = half_pi * torch.tanh(softplus(r, SOFTPLUS_BETA) * (scale / half_pi))
        else:
            out[name] = softplus(r, SOFTPLUS_BETA) * scale
    out["elevation"] = out["terrain"] + out["step"]
    return torch.cat([out[n] for n in FEATURE_NAMES], 1)


def warm_start_state(old: dict, new_model: "UNRealNet") -> dict:
    """A state dict for `new_model` (model 2.x) from a 1.x or 2.x model's weights
    (`old`: a state dict, or the ONNX initializers by the same names, with
    `pointnet.0.linear.*` / `bn.*` already filled).

    Unchanged layers are copied. Each transposed conv `upK.0.weight`
    [cin, cout, 3, 3] becomes the new `upK.conv.weight` [cout, cin, 3, 3]
    with only the centre tap set, to the old taps summed / 4 (the mean over the
    four output parities of the taps each one receives: the old layer's
    response to a smooth input); biases are copied. The mean head's rows are
    picked by feature (RAW_MEAN_FEATURES; elevation's row is dropped): the
    new parametrisation is close to the identity of the old raw values
    wherever the labels lie (terrain exactly, step and roughness via softplus,
    slopes via tanh).
    """
    state = new_model.state_dict()
    out = {}
    for k, v in state.items():
        if k in old and tuple(old[k].shape) == tuple(v.shape) and k not in ("mean_head.weight", "mean_head.bias"):
            out[k] = old[k].to(v.dtype)
    for i in (1, 2, 3, 4):
        w = old.get(f"up{i}.0.weight")
        if w is None:
            continue
        new_w = torch.zeros_like(state[f"up{i}.conv.weight"])
        new_w[:, :, 1, 1] = w.sum(dim=(2, 3)).t() / 4.0
        out[f"up{i}.conv.weight"] = new_w
        out[f"up{i}.conv.bias"] = old[f"up{i}.0.bias"].to(new_w.dtype)
    if "mean_head.weight" in old:
        w, b = old["mean_head.weight"], old["mean_head.bias"]
        if w.shape[0] == len(RAW_MEAN_FEATURES):  # a 2.x model: the same raw layout
            out["mean_head.weight"], out["mean_head.bias"] = w.clone(), b.clone()
        else:
            rows = [FEATURE_NAMES.index(n) for n in RAW_MEAN_FEATURES]
            out["mean_head.weight"] = w[rows].clone()
            out["mean_head.bias"] = b[rows].clone()
    out.update(separable_state(old, state))
    missing = [k for k in state if k not in out]
    for k in missing:
        out[k] = state[k]
    return out


def separable_state(old: dict, state: dict) -> dict:
    """The separable layers of `state` (a model with `separable`) from a
    full model's weights `old`: each :class:`SepConv` `L.dw` / `L.pw` from
    the full kernel `L.weight` by :func:`separable_from_full` (its bias to
    `L.pw.bias`); separable heads: one depthwise factor of both heads'
    kernels stacked, and each head's 1x1 the least-squares fit of its own
    kernel on that factor. The starting point of a distillation
    (`unrealnet_train.distill`), not the same function."""
    out = {}
    for k in state:
        if not k.endswith(".dw.weight"):
            continue
        layer = k[: -len(".dw.weight")]
        w, b = old.get(layer + ".weight"), old.get(layer + ".bias")
        if w is None or w.dim() != 4 or w.shape[-1] != 3:
            continue
        dw, pw = separable_from_full(w)
        out[k], out[layer + ".pw.weight"] = dw, pw
        if b is not None:
            out[layer + ".pw.bias"] = b.clone()
    if "heads_dw.weight" in state and "mean_head.weight" in old and old["mean_head.weight"].shape[-1] == 3:
        wm, ws = old["mean_head.weight"], old["std_head.weight"]
        dw, _ = separable_from_full(torch.cat([wm, ws], 0))
        out["heads_dw.weight"] = dw
        d = dw.double().reshape(-1, 9)  # [cin, 9]
        for name, w in (("mean_head", wm), ("std_head", ws)):
            # per (out, in): the scalar a minimising |w[o, i] - a d[i]|^2
            a = (w.double().reshape(w.shape[0], w.shape[1], 9) * d[None]).sum(-1) / (d * d).sum(-1).clamp(min=1e-12)
            out[name + ".weight"] = a.reshape(w.shape[0], w.shape[1], 1, 1).to(w.dtype)
            out[name + ".bias"] = old[name + ".bias"].clone()
    return out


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

"""Warm start of a new run from a shipped ONNX model.

The committed `models/unrealnet-v1.onnx` holds every weight as an ONNX
initializer, so a fresh machine without any checkpoint can continue from it:

    python -m unrealnet_train.train --init-onnx models/unrealnet-v1.onnx ...

Initializers named `model.<key>` are the state-dict entries (the exporter
keeps the names). The PointNet's Linear + BatchNorm was folded on export into
one affine map of the scaled inputs (an [8, 32] matrix and a [32] bias,
recognised by their shapes since the exporter names them freely). It is
unfolded here: the Linear takes the folded map, and the BatchNorm gets
running statistics measured on the training data with gamma and beta set so
that it reproduces the folded map (in eval mode exactly; in training mode up
to the batch statistics' noise). Architecture changes since the model are
bridged by :func:`unrealnet_train.model.warm_start_state`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .model import UNRealNet, warm_start_state


def onnx_initializers(path: str | Path) -> dict[str, torch.Tensor]:
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(path))
    return {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in proto.graph.initializer}


def folded_pointnet(inits: dict[str, torch.Tensor], cin: int, cout: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The folded PointNet affine map (weight [cin, cout], bias [cout])."""
    mats = [v for k, v in inits.items() if not k.startswith("model.") and tuple(v.shape) == (cin, cout)]
    biases = [v for k, v in inits.items() if not k.startswith("model.") and tuple(v.shape) == (cout,)]
    if len(mats) != 1 or len(biases) != 1:
        raise SystemExit(f"--init-onnx: expected one folded PointNet map [{cin}, {cout}] and one bias [{cout}] "
                         f"among the initializers, found {len(mats)} and {len(biases)} (a model exported by this "
                         "package with pointnet_layers = 1?)")
    return mats[0].float(), biases[0].float()


def unfolded_pointnet(w: torch.Tensor, b: torch.Tensor, mean: torch.Tensor, var: torch.Tensor,
                      eps: float) -> dict[str, torch.Tensor]:
    """State-dict entries of the PointNet's Linear + BatchNorm that compute
    the folded map (`w` [8, C], `b` [C]) in eval mode, with BatchNorm running
    statistics `mean` and `var` (its gamma and beta undo them)."""
    bn = "pointnet.0.bn."
    return {
        "pointnet.0.linear.weight": w.t().contiguous(),
        "pointnet.0.linear.bias": b,
        bn + "running_mean": mean,
        bn + "running_var": var,
        bn + "weight": torch.sqrt(var + eps),
        bn + "bias": mean,
        bn + "num_batches_tracked": torch.tensor(0),
    }


@torch.no_grad()
def init_from_onnx(model: UNRealNet, path: str | Path, features: torch.Tensor, log=print) -> None:
    """Loads the weights of the ONNX model at `path` into `model` (in place).

    `features`: [M, 8] pillar values of some training points (unscaled, as
    `collate` gives them), for the BatchNorm statistics.
    """
    if model.config.pointnet_layers != 1:
        raise SystemExit("--init-onnx supports the table's one-layer PointNet only")
    inits = onnx_initializers(path)
    old = {k[len("model."):]: v for k, v in inits.items() if k.startswith("model.")}
    c = model.config.pointnet_channels
    w, b = folded_pointnet(inits, features.shape[1], c)
    z = (features.float() / model.input_scale) @ w + b
    mean, var = z.mean(0), z.var(0, unbiased=False)
    old.update(unfolded_pointnet(w, b, mean, var, model.pointnet[0].bn.eps))
    state = warm_start_state(old, model)
    model.load_state_dict(state)
    copied = sum(1 for k in state if k in old)
    log(f"--init-onnx {path}: {copied} of {len(state)} tensors from the model (PointNet unfolded with BatchNorm "
        f"statistics of {len(features)} points), the rest bridged or new (see model.warm_start_state)")


def sample_features(data, indices, spec, count: int = 16, seed: int = 0) -> torch.Tensor:
    """Pillar values of `count` random training samples."""
    from .data import SampleSet, collate

    rng = np.random.default_rng(seed)
    pick = rng.choice(np.asarray(indices), size=min(count, len(indices)), replace=False)
    ds = SampleSet(data, indices=None, augment=False)
    return collate([ds[int(i)] for i in pick], spec=spec)["features"]


@torch.no_grad()
def model_from_onnx(path: str | Path, config=None) -> UNRealNet:
    """The UNRealNet (eval mode) that computes what the ONNX model at `path`
    computes: its `model.*` initializers, the PointNet the folded affine map
    with an identity BatchNorm (no training data needed, unlike
    :func:`init_from_onnx`). `config` (a ModelConfig) defaults to the one in
    the model's metadata (`model_config`; the table's without one)."""
    from .model import ModelConfig

    if config is None:
        from .export import read_metadata

        config = ModelConfig.from_dict(read_metadata(path).get("model_config") or {})
    inits = onnx_initializers(path)
    net = UNRealNet(config)
    state = net.state_dict()
    for k in state:
        if "model." + k in inits:
            state[k] = inits["model." + k]
    c = net.config.pointnet_channels
    w, b = folded_pointnet(inits, 8, c)
    eps = net.pointnet[0].bn.eps
    # the identity BatchNorm: running mean 0 and variance 1 - eps (gamma 1, beta 0)
    state.update(unfolded_pointnet(w, b, torch.zeros(c), torch.full((c,), 1 - eps), eps))
    net.load_state_dict(state)
    return net.eval()

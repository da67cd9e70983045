"""The model-2.0 function in fewer passes over memory (graph 3, issue 30).

    python -m unrealnet_train.fast_graph --model models/unrealnet-v1.onnx \\
        --out models/unrealnet-v1.onnx [--model-version 2.1.0]

The exporter writes the UNet's fixed linear upsampling as slices, means and
interleaves (about 12 nodes per axis and level) and the heads'
parametrisation as one chain of small element-wise nodes per feature: 192
nodes, a third of ONNX Runtime's kernel time outside the ten convolutions.
This module rebuilds the graph after the pillar grid from the same
initializers, byte for byte (so the file stays a warm-start source:
`train --init-onnx` reads the same `model.*` tensors), with the same
function. Where the new graph wants a weight scaled or reshaped (below), a
node does it and ONNX Runtime folds it into a constant at load:

* **Upsampling** (`LinearUp2`): one `Resize` (linear, `asymmetric`: output
  o samples input o / 2, so input i lands on 2i and the mean of i and i + 1
  on 2i + 1; past the last input the edge repeats), and for the odd levels
  (H -> 2H + 1, input i at 2i + 1) one edge `Pad` of one row and column in
  front: the same cells as the exported slices.
* **Channel-wise FC**: one batched `MatMul` ([256, 64, 64] x [256, 64, 1])
  and an `Add` instead of `Einsum` with its reshapes.
* **Mean head** (`valid_features`): the 3x3 conv's weights and bias times
  the softplus sharpness 10 (so its output is z = 10 raw), a softplus of
  the five channels after terrain (terrain has none), one `Mul` and one
  `Tanh` (the slopes' argument), then one 1x1 `Conv` that forms every
  feature as a fixed linear map of (z, softplus(z1..5), tanh(...)):
  terrain = 0.05 z0, step = 0.02 s1, elevation = terrain + step, the
  roughnesses 0.001 s3 and 0.003 s5, the slopes (pi / 2) tanh(...). The
  1x1 conv also puts the features in output order.
* **Depthwise-separable layers** (`ModelConfig.separable`, a distilled
  student): a `Conv` with one group per channel, then the 1x1 `Conv` with
  the bias (and the ReLU); separable heads: the shared depthwise conv, then
  the two heads' 1x1 kernels as one 13-channel 1x1 conv.
* **Stddev head**: the conv's bias plus 7 (the lower bound's shift), so
  its output is u = raw + 7, and the exported bound log_std = 3 + log(scale)
  - softplus(10 - softplus(u)) exactly, as stddev = exp(3 + log scale) /
  (1 + e^10 / (1 + exp(u))): one `Exp`, two `Add`, two `Div`, and no `Log`
  (ONNX Runtime's `Log` is a scalar loop, 3.5 ns a value here, the others
  vectorised). It cannot overflow: exp(u) = inf gives the top of the range,
  exp(u) = 0 the bottom.

Graph 2 (models 2.1.0 and 2.2.0 as shipped) took a softplus of all 13 head
channels and the stddev as exp(10 - softplus(u)); graph 3 computes the
same values (within 1e-5 relative) with a softplus of 5 channels and no log
for the stddev: 0.5 ms less of a 7.6 ms UNet on one thread
(docs/benchmarks.md, issue 30, section 8). ONNX Runtime's own `Softplus` is
the stable form the exporter spelled out (x + log(1 + exp(-x)) for x > 0).
The PointNet, the pool and the grid's reshape are the exported nodes, untouched, so the service's `split` (where
it cuts the graph) stays the same. After writing, the new graph's outputs
are checked against the old one's on the real Ouster frame (within
`--rtol`, 1e-5 relative, plus 1e-6 absolute for values near 0).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from .export import METADATA_KEY

#: Version of the graph layout (metadata `graph.version`): 1 = the
#: exporter's, 2 = this module's until model 2.2.0, 3 = this module's now.
GRAPH_VERSION = 3
#: The softplus sharpness of the mean head (model.SOFTPLUS_BETA).
BETA = 10.0
#: model.LOG_STD_MIN, model.LOG_STD_MAX.
LOG_STD_MIN, LOG_STD_MAX = -7.0, 3.0
#: model.RAW_MEAN_FEATURES and model.FEATURE_NAMES order, model.OUTPUT_SCALE.
RAW = ("terrain", "step", "local_slope", "local_rough", "slope", "rough")
OUT = ("terrain", "elevation", "step", "local_slope", "local_rough", "slope", "rough")
SCALE = {"terrain": 0.5, "elevation": 0.5, "step": 0.2, "local_slope": 0.3, "local_rough": 0.01,
         "slope": 0.3, "rough": 0.03}
ANGLES = ("local_slope", "slope")


def _grid_tensor(graph) -> str:
    """The NCHW pillar grid: the input of the first convolution (down1)."""
    for n in graph.node:
        # down1's kernel, or its depthwise factor in a separable student
        if n.op_type == "Conv" and n.input[1] in ("model.down1.0.weight", "model.down1.0.dw.weight"):
            return n.input[0]
    raise ValueError("no Conv with model.down1.0.weight (or .dw.weight): not a UNRealNet 2.x graph")


def needed_nodes(graph, targets: list[str], stop: str | None = None) -> list:
    """The nodes `targets` depend on, in graph order; the walk does not go
    past tensor `stop` (a graph input from then on)."""
    producer = {o: i for i, n in enumerate(graph.node) for o in n.output}
    keep, todo = set(), list(targets)
    while todo:
        t = todo.pop()
        i = producer.get(t)
        if t == stop or i is None or i in keep:
            continue
        keep.add(i)
        todo.extend(x for x in graph.node[i].input if x)
    return [graph.node[i] for i in sorted(keep)]


def metadata_of(proto) -> dict:
    """The `unrealnet` metadata JSON of a loaded ModelProto."""
    return json.loads({p.key: p.value for p in proto.metadata_props}[METADATA_KEY])


def copy_metadata(src, dst, meta: dict) -> None:
    """`src`'s metadata entries into `dst`, the `unrealnet` one as `meta`."""
    for p in src.metadata_props:
        entry = dst.metadata_props.add()
        entry.key, entry.value = p.key, (json.dumps(meta, sort_keys=True) if p.key == METADATA_KEY else p.value)


#: The raw mean channels that pass a softplus (all but terrain, RAW[0]).
SOFT = RAW[1:]


def mean_head_map() -> np.ndarray:
    """The 1x1 conv [7, 16, 1, 1] from (z [6], softplus(z) [5], tanh [5]) to
    the features in output order (see the module doc); softplus and tanh of
    the channels in :data:`SOFT`."""
    p = np.zeros((len(OUT), len(RAW) + 2 * len(SOFT), 1, 1), np.float32)
    z, s, t = 0, len(RAW), len(RAW) + len(SOFT)
    for o, name in enumerate(OUT):
        if name == "terrain":
            p[o, z + RAW.index("terrain")] = SCALE["terrain"] / BETA
        elif name == "elevation":
            p[o, z + RAW.index("terrain")] = SCALE["terrain"] / BETA
            p[o, s + SOFT.index("step")] = SCALE["step"] / BETA
        elif name in ANGLES:
            p[o, t + SOFT.index(name)] = math.pi / 2
        else:
            p[o, s + SOFT.index(name)] = SCALE[name] / BETA
    return p


def slope_argument() -> np.ndarray:
    """[1, 5, 1, 1]: softplus(z) of the :data:`SOFT` channels times this is
    the slopes' tanh argument, softplus_10(raw) * scale / (pi / 2); 0 on the
    other channels."""
    k = np.zeros((1, len(SOFT), 1, 1), np.float32)
    for name in ANGLES:
        k[0, SOFT.index(name)] = SCALE[name] / (BETA * math.pi / 2)
    return k


def rebuild(proto, model_version: str | None = None, *, _resize_mode: str = "asymmetric",
            _softplus: str = "sigmoid"):
    """A new ModelProto with graph 3 after the pillar grid (see the module doc).
    (`_resize_mode`: only for the test that a wrong upsampling is caught.)"""
    import onnx
    from onnx import helper, numpy_helper

    g = proto.graph
    inits = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    grid = _grid_tensor(g)
    kept = needed_nodes(g, [grid])
    nodes = list(kept)
    new_inits: dict[str, np.ndarray] = {}

    def const(name: str, value) -> str:
        new_inits[name] = np.asarray(value)
        return name

    def node(op, inputs, name, **attrs):
        nodes.append(helper.make_node(op, inputs, [name], name=name, **attrs))
        return name

    def softplus(x: str, name: str, form: str) -> str:
        """log(1 + exp(x)) in nodes ONNX Runtime runs vectorised (its own
        `Softplus` is a scalar loop, about 13 ns a value here): `sigmoid`:
        relu(x) - log(sigmoid(|x|)); `exp`: relu(x) + log(1 + exp(-|x|))."""
        if form == "op":
            return node("Softplus", [x], name)
        a = node("Abs", [x], name + ".abs")
        r = node("Relu", [x], name + ".relu")
        if form == "sigmoid":
            return node("Sub", [r, node("Log", [node("Sigmoid", [a], name + ".sigmoid")], name + ".log")], name)
        e = node("Exp", [node("Neg", [a], name + ".neg")], name + ".exp")
        p1 = node("Add", [e, const("fast.one", np.float32(1.0))], name + ".1p")
        return node("Add", [r, node("Log", [p1], name + ".log")], name)

    def conv(x, w, b, name, stride=1, pad=1, k=3, group=1):
        return node("Conv", [x, w, b] if b else [x, w], name, kernel_shape=[k, k], strides=[stride, stride],
                    pads=[pad] * 4, dilations=[1, 1], group=group)

    def depthwise(x, w, name, stride=1, pad=1):
        """A depthwise 3x3 (model.SepConv.dw, no bias): one group per channel."""
        return conv(x, w, None, name, stride, pad, group=int(inits[w].shape[0]))

    def conv_relu(x, layer, name, stride, pad):
        if f"model.{layer}.dw.weight" in inits:  # model.SepConv: depthwise 3x3, then 1x1 with the bias
            d = depthwise(x, f"model.{layer}.dw.weight", name + ".dw", stride, pad)
            c = conv(d, f"model.{layer}.pw.weight", f"model.{layer}.pw.bias", name + ".conv", k=1, pad=0)
        else:
            c = conv(x, f"model.{layer}.weight", f"model.{layer}.bias", name + ".conv", stride, pad)
        return node("Relu", [c], name)

    d1 = conv_relu(grid, "down1.0", "fast.down1", 2, 1)
    d2 = conv_relu(d1, "down2.0", "fast.down2", 2, 1)
    d3 = conv_relu(d2, "down3.0", "fast.down3", 2, 0)
    d4 = conv_relu(d3, "down4.0", "fast.down4", 2, 0)
    c4 = inits["model.channel_fc.weight"].shape[0]  # down4's channels (its kernel may be separable)
    side4 = 8
    positions = side4 * side4
    # channel-wise FC: y[c, j] = sum_i W[c, j, i] x[c, i] + b[c, j]
    x = node("Reshape", [d4, const("fast.fc.shape_in", np.array([c4, positions, 1], np.int64))], "fast.fc.in")
    x = node("MatMul", ["model.channel_fc.weight", x], "fast.fc.matmul")
    fc_bias = node("Reshape", ["model.channel_fc.bias", const("fast.fc.shape_bias", np.array([c4, positions, 1],
                                                                                            np.int64))],
                   "fast.fc.bias")
    x = node("Add", [x, fc_bias], "fast.fc.add")
    x = node("Reshape", [x, const("fast.fc.shape_out", np.array([1, c4, side4, side4], np.int64))], "fast.fc")
    scales = const("fast.up.scales", np.array([1, 1, 2, 2], np.float32))
    odd_pads = const("fast.up.odd_pads", np.array([0, 0, 1, 1, 0, 0, 0, 0], np.int64))

    def up(x, layer, name, odd):
        c = conv_relu(x, f"{layer}.conv", name + ".relu", 1, 1)
        r = node("Resize", [c, "", scales], name + ".resize" if odd else name, mode="linear",
                 coordinate_transformation_mode=_resize_mode, nearest_mode="floor")
        return node("Pad", [r, odd_pads], name, mode="edge") if odd else r

    x = up(x, "up1", "fast.up1", odd=True)
    x = up(node("Concat", [x, d3], "fast.cat1", axis=1), "up2", "fast.up2", odd=True)
    x = up(node("Concat", [x, d2], "fast.cat2", axis=1), "up3", "fast.up3", odd=False)
    x = up(node("Concat", [x, d1], "fast.cat3", axis=1), "up4", "fast.up4", odd=False)
    x = node("Add", [x, grid], "fast.skip")
    # both heads as one 3x3 conv of 13 channels: z = 10 raw_mean (6), u = raw_std + 7 (7)
    beta = const("fast.mean.beta", np.float32(BETA))
    w = node("Concat", [node("Mul", ["model.mean_head.weight", beta], "fast.mean.weight"),
                        "model.std_head.weight"], "fast.heads.weight", axis=0)
    b = node("Concat", [node("Mul", ["model.mean_head.bias", beta], "fast.mean.bias"),
                        node("Sub", ["model.std_head.bias", const("fast.std.min", np.float32(LOG_STD_MIN))],
                             "fast.std.bias")], "fast.heads.bias", axis=0)
    if "model.heads_dw.weight" in inits:  # separable heads: the shared depthwise 3x3, then both 1x1s as one
        h = conv(depthwise(x, "model.heads_dw.weight", "fast.heads.dw"), w, b, "fast.heads", k=1, pad=0)
    else:
        h = conv(x, w, b, "fast.heads")
    n_std = inits["model.std_head.weight"].shape[0]
    sizes = const("fast.heads.sizes", np.array([1, len(SOFT), n_std], np.int64))
    nodes.append(helper.make_node("Split", [h, sizes], ["fast.mean.z0", "fast.mean.z", "fast.std.u"],
                                  name="fast.heads.split", axis=1))
    # mean: softplus of the five channels that have one, then one 1x1 conv
    # over (z, softplus, tanh(slope argument))
    sp = softplus("fast.mean.z", "fast.mean.softplus", _softplus)
    t = node("Tanh", [node("Mul", [sp, const("fast.mean.slope_arg", slope_argument())],
                           "fast.mean.arg")], "fast.mean.tanh")
    zst = node("Concat", ["fast.mean.z0", "fast.mean.z", sp, t], "fast.mean.zst", axis=1)
    node("Conv", [zst, const("fast.mean.map", mean_head_map())], "mean", kernel_shape=[1, 1])
    # stddev = exp(3 + log scale - softplus(10 - s)) = exp(3 + log scale) / (1 + exp(10 - s)),
    # s = softplus(u), and exp(10 - softplus(u)) = e^10 / (1 + e^u): no log, and
    # no overflow (e^u = inf gives the top, e^u = 0 the bottom of the range)
    one = const("fast.one", np.float32(1.0))
    span_exp = const("fast.std.span_exp", np.float32(math.exp(LOG_STD_MAX - LOG_STD_MIN)))
    eu1 = node("Add", [node("Exp", ["fast.std.u"], "fast.std.exp_u"), one], "fast.std.exp_u1")
    den = node("Add", [node("Div", [span_exp, eu1], "fast.std.exp"), one], "fast.std.den")
    top = node("Exp", [node("Add", ["model.log_output_scale", const("fast.std.max", np.float32(LOG_STD_MAX))],
                            "fast.std.log_top")], "fast.std.top")
    node("Div", [top, den], "stddev")

    used = {i for n in nodes for i in n.input}
    # (a source already rebuilt holds `fast.*` constants of its own: the new ones win)
    keep_inits = [i for i in g.initializer if i.name in used and i.name not in new_inits]
    keep_inits += [numpy_helper.from_array(v.astype(v.dtype), k) for k, v in new_inits.items()]
    graph = helper.make_graph(nodes, g.name, list(g.input), list(g.output), keep_inits)
    out = helper.make_model(graph, opset_imports=list(proto.opset_import), producer_name="unrealnet_train.fast_graph")
    out.ir_version = proto.ir_version
    meta = metadata_of(proto)
    meta["graph"] = {"version": GRAPH_VERSION, "rebuilt_from": {
        "model_version": meta.get("model_version"),
        "sha256": hashlib.sha256(proto.SerializeToString()).hexdigest()}}
    if model_version:
        meta["model_version"] = model_version
    copy_metadata(proto, out, meta)
    # value_info for every tensor (onnx.utils.Extractor, which cuts at the
    # split's grid tensor, needs it)
    out = onnx.shape_inference.infer_shapes(out, strict_mode=True)
    onnx.checker.check_model(out, full_check=True)
    return out


def exporter_graph(model: str | Path, out: str | Path) -> None:
    """Writes what the exporter (graph 1, model 2.0.0's layout) makes of the
    weights of `model` (either graph) into `out`: the UNRealNet with the
    `model.*` initializers, its PointNet the folded affine map (BatchNorm the
    identity), through `export._export_graph`. On model 2.0.0's own file
    this reproduces its graph's outputs bit for bit."""
    import torch

    from . import export as ex
    from .warmstart import model_from_onnx

    net = model_from_onnx(model)
    g = torch.Generator().manual_seed(0)
    f, cells = torch.randn(1000, 8, generator=g), torch.randint(0, 140 * 140, (1000,), generator=g)
    ex._export_graph(ex.ExportModel(net).eval(), f, cells, Path(out), lambda *_: None)
    # the source's metadata, as the exporter wrote it (no `graph` entry)
    import onnx

    src = onnx.load(str(model))
    proto = onnx.load(str(out))
    meta = metadata_of(src)
    was = meta.pop("graph", {}).get("rebuilt_from", {}).get("model_version")
    if was:
        meta["model_version"] = was
    copy_metadata(src, proto, meta)
    onnx.save_model(proto, str(out), save_as_external_data=False)


def compare(old_path, new_path, clouds, rtol: float, atol: float, threads: int = 1) -> dict:
    """How far two models' outputs lie apart on `clouds` (each [n, 3] in G):
    per output, the largest absolute difference and the largest ratio of a
    cell's difference to its tolerance atol + rtol |old| (<= 1: within)."""
    import onnxruntime as ort

    from .pillars import pillarize

    def session(p):
        o = ort.SessionOptions()
        o.intra_op_num_threads = threads
        return ort.InferenceSession(str(p), o, providers=["CPUExecutionProvider"])

    a, b = session(old_path), session(new_path)
    worst = {"mean": [0.0, 0.0], "stddev": [0.0, 0.0]}
    for cloud in clouds:
        f, c = pillarize(np.asarray(cloud, np.float32))
        ra = a.run(["mean", "stddev"], {"points": f, "cell_index": c})
        rb = b.run(["mean", "stddev"], {"points": f, "cell_index": c})
        for k, x, y in zip(("mean", "stddev"), ra, rb):
            d = np.abs(x.astype(np.float64) - y)
            worst[k][0] = max(worst[k][0], float(d.max()))
            worst[k][1] = max(worst[k][1], float((d / (atol + rtol * np.abs(x))).max()))
    return {k: tuple(v) for k, v in worst.items()}


def real_clouds() -> list[np.ndarray]:
    """The shared Ouster frames scaled by 1/4 (about 68k points on the 7 m
    grid) and at full scale (the sparse case), in G (the sensor is level)."""
    root = Path(__file__).resolve().parents[2]
    seq = root.parent / "shared" / "data" / "real" / "ouster_os1_128_seq"
    out = []
    for f in sorted(seq.glob("frame*.bin")):
        raw = np.fromfile(f, dtype="<f4").reshape(-1, 4)[:, :3]
        out += [raw * np.float32(0.25), raw]
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="a model-2.x ONNX file (graph 1)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--model-version", default=None, help="metadata model_version of the new file")
    ap.add_argument("--rtol", type=float, default=1e-5)
    ap.add_argument("--atol", type=float, default=1e-6)
    a = ap.parse_args(argv)
    import onnx

    proto = onnx.load(a.model)
    tmp = Path(a.out).with_suffix(".tmp.onnx")
    onnx.save_model(rebuild(proto, a.model_version), str(tmp), save_as_external_data=False)
    clouds = real_clouds()
    if not clouds:
        tmp.unlink()
        sys.exit("the shared Ouster frames are missing: nothing to check the new graph on")
    worst = compare(a.model, tmp, clouds, a.rtol, a.atol)
    for k, (d_abs, ratio) in worst.items():
        print(f"{k}: max |new - old| {d_abs:.3g}, at most {ratio:.3g} x ({a.atol:g} + {a.rtol:g} |old|) "
              f"over {len(clouds)} real clouds")
        if ratio > 1.0:
            tmp.unlink()
            sys.exit(f"{k} differs from the old graph past atol {a.atol:g} + rtol {a.rtol:g}: not written")
    tmp.replace(a.out)
    print(f"wrote {a.out} ({len(onnx.load(a.out).graph.node)} nodes, {len(proto.graph.node)} before)")
    return worst


if __name__ == "__main__":
    main()

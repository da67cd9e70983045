"""ONNX Runtime's profiler on the graph the service runs (cut at the pillar
grid), per node and per op type, and its latency per thread setting.

    python -m unrealnet_train.profile_unet --model models/unrealnet-v1.onnx \\
        [--model OTHER.onnx ...] [--threads 1 2] [--runs 60] [--json OUT.json]

The service computes the PointNet and the cell max-pool itself and gives ONNX
Runtime the pooled grid ([19600, 32], metadata `split.grid.tensor`); this
extracts that part of each model's graph, feeds it the grid of the real
Ouster frame scaled by 1/4 (about 68k points on the 7 m grid), and runs it
with ORT_ENABLE_ALL. With two or more models it alternates them run by run,
so that a loaded machine slows each alike. Prints, per model and thread
count, the median and p90 latency and the kernel time per op type (after
ORT's fusions and layout transforms: `FusedConv`, `ReorderInput`, ...), and
with `--nodes` the slowest nodes.
"""

from __future__ import annotations

import argparse
import collections
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from .fast_graph import metadata_of, needed_nodes, real_clouds


def cut(model: Path, out: Path) -> tuple[str, tuple]:
    """Writes the graph from the split's grid tensor to `mean` and `stddev`
    into `out`; returns the grid tensor's name and the PointNet's weight,
    bias and input scale (the split's initializers, for [`pooled_grid`])."""
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(model))
    meta = metadata_of(proto)
    grid = meta["split"]["grid"]["tensor"]
    g = proto.graph
    nodes = needed_nodes(g, ["mean", "stddev"], stop=grid)
    used = {x for n in nodes for x in n.input}
    cells = meta["grid"]["cells_per_side"] ** 2
    channels = meta["split"]["grid"]["shape"][1]
    graph = onnx.helper.make_graph(
        nodes, g.name + "-cut",
        [onnx.helper.make_tensor_value_info(grid, onnx.TensorProto.FLOAT, [cells, channels])],
        list(g.output), [i for i in g.initializer if i.name in used])
    m = onnx.helper.make_model(graph, opset_imports=list(proto.opset_import))
    m.ir_version = proto.ir_version
    onnx.save_model(m, str(out))
    s = meta["split"]["pointnet"]
    inits = {i.name: i for i in g.initializer}
    pointnet = tuple(numpy_helper.to_array(inits[s[k]]) for k in ("weight", "bias", "input_scale"))
    return grid, pointnet


def pooled_grid(cloud: np.ndarray, pointnet) -> np.ndarray:
    """The PointNet + max pool the service computes, from the model's
    PointNet initializers (`pointnet`: the split's weight, bias, scale)."""
    from .pillars import pillarize

    f, c = pillarize(cloud)
    w, b, scale = pointnet
    y = (f / scale) @ w + b
    out = np.zeros((140 * 140, w.shape[1]), np.float32)
    np.maximum.at(out, c, y.astype(np.float32))
    return out


def op_table(profile_json: Path, runs: int) -> tuple[dict, list]:
    """Per op type: total kernel µs per run; and (µs per run, node, op) per node."""
    events = json.loads(profile_json.read_text())
    by_op, by_node = collections.Counter(), collections.Counter()
    op_of = {}
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        op = e.get("args", {}).get("op_name", "?")
        node = e["name"][: -len("_kernel_time")]
        by_op[op] += e["dur"]
        by_node[node] += e["dur"]
        op_of[node] = op
    per = {k: v / runs for k, v in by_op.items()}
    nodes = sorted(((v / runs, k, op_of[k]) for k, v in by_node.items()), reverse=True)
    return per, nodes


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", required=True)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--nodes", type=int, default=0, help="list the N slowest nodes")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    import onnxruntime as ort

    cloud = real_clouds()[0]
    tmp = Path(tempfile.mkdtemp())
    cuts = []
    for i, m in enumerate(a.model):
        p = tmp / f"cut{i}.onnx"
        grid, pointnet = cut(Path(m), p)
        cuts.append((m, p, grid, pooled_grid(cloud, pointnet)))
    result = {"cloud_points": int(len(cloud)), "runs": a.runs, "models": {}}
    for threads in a.threads:
        sessions, lat = [], []
        for m, p, grid, x in cuts:
            o = ort.SessionOptions()
            o.intra_op_num_threads = threads
            o.inter_op_num_threads = 1
            # as the service: idle threads do not spin (its cores are shared)
            o.add_session_config_entry("session.intra_op.allow_spinning", "0")
            o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            sessions.append(ort.InferenceSession(str(p), o, providers=["CPUExecutionProvider"]))
            lat.append([])
        for _ in range(a.warmup):
            for s, (_, _, grid, x) in zip(sessions, cuts):
                s.run(None, {grid: x})
        for _ in range(a.runs):
            for k, (s, (_, _, grid, x)) in enumerate(zip(sessions, cuts)):
                t = time.perf_counter()
                s.run(None, {grid: x})
                lat[k].append((time.perf_counter() - t) * 1e3)
        for k, (m, p, grid, x) in enumerate(cuts):
            o = ort.SessionOptions()
            o.intra_op_num_threads = threads
            o.inter_op_num_threads = 1
            o.add_session_config_entry("session.intra_op.allow_spinning", "0")
            o.enable_profiling = True
            o.profile_file_prefix = str(tmp / f"prof{k}_{threads}")
            s = ort.InferenceSession(str(p), o, providers=["CPUExecutionProvider"])
            for _ in range(a.warmup):
                s.run(None, {grid: x})
            prof_runs = max(10, a.runs // 3)
            for _ in range(prof_runs):
                s.run(None, {grid: x})
            path = Path(s.end_profiling())
            # the warm-up runs are in the profile too
            per, nodes = op_table(path, prof_runs + a.warmup)
            lt = sorted(lat[k])
            r = {"median_ms": statistics.median(lt), "p90_ms": lt[int(0.9 * (len(lt) - 1))],
                 "kernel_ms": sum(per.values()) / 1e3,
                 "ops_ms": {op: v / 1e3 for op, v in sorted(per.items(), key=lambda kv: -kv[1])},
                 "nodes": len(nodes)}
            result["models"].setdefault(m, {})[str(threads)] = r
            print(f"\n{m}, {threads} thread(s): median {r['median_ms']:.2f} ms, p90 {r['p90_ms']:.2f} ms; "
                  f"kernels {r['kernel_ms']:.2f} ms in {len(nodes)} nodes")
            print("| op | ms per run | share |\n|---|---:|---:|")
            for op, v in r["ops_ms"].items():
                print(f"| {op} | {v:.3f} | {100 * v / r['kernel_ms']:.1f} % |")
            for us, node, op in nodes[: a.nodes]:
                print(f"  {us / 1e3:7.3f} ms  {op:18s} {node}")
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()

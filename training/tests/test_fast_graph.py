"""Graph 3 (issue 30): the model-2.0 function in fewer nodes and passes, the
weights byte for byte, the outputs within 1e-5 relative (1e-6 absolute) of
the exporter's graph on the shared real Ouster frames."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from conftest import REPO_ROOT, find_shared
from unrealnet_train.export import METADATA_KEY
from unrealnet_train.fast_graph import GRAPH_VERSION, compare, exporter_graph, real_clouds, rebuild

MODEL = REPO_ROOT / "models" / "unrealnet-v1.onnx"
RTOL, ATOL = 1e-5, 1e-6


@pytest.fixture(scope="module")
def graphs(tmp_path_factory):
    """(graph 1 from the shipped weights, graph 3 rebuilt from it)."""
    if find_shared("data", "real", "ouster_os1_128_seq", "frame0.bin") is None:
        pytest.fail("the real Ouster frames are missing (../shared/data/real)")
    d = tmp_path_factory.mktemp("graphs")
    g1 = d / "graph1.onnx"
    exporter_graph(MODEL, g1)
    g2 = d / "graph3.onnx"
    onnx.save_model(rebuild(onnx.load(str(g1))), str(g2))
    return g1, g2


def test_graph3_computes_the_exporters_function_on_real_frames(graphs):
    g1, g2 = graphs
    worst = compare(g1, g2, real_clouds(), RTOL, ATOL)
    for k, (d_abs, ratio) in worst.items():
        assert ratio <= 1.0, f"{k}: off by {d_abs:.3g}, {ratio:.3g} x the tolerance"
    nodes1, nodes2 = len(onnx.load(str(g1)).graph.node), len(onnx.load(str(g2)).graph.node)
    # 62 of 192 nodes for a full model, 66 of 196 for the separable student
    assert nodes2 * 2.5 < nodes1, f"graph 3 has {nodes2} nodes, graph 1 {nodes1}"


def test_the_shipped_model_is_graph3_with_the_exporters_weights(graphs):
    g1, g2 = graphs
    shipped = onnx.load(str(MODEL))
    meta = json.loads({p.key: p.value for p in shipped.metadata_props}[METADATA_KEY])
    assert meta["graph"]["version"] == GRAPH_VERSION
    # the shipped graph is what rebuild makes: the same outputs exactly
    worst = compare(MODEL, g2, real_clouds()[:2], 0.0, 1e-30)
    assert all(d == 0.0 for d, _ in worst.values()), worst
    # every weight the exporter's graph holds is in the shipped file, byte for byte
    ref = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(g1)).graph.initializer}
    have = {i.name: numpy_helper.to_array(i) for i in shipped.graph.initializer}
    weights = [k for k, v in ref.items() if v.size > 8]
    assert len(weights) >= 20
    for k in weights:
        assert k in have and have[k].tobytes() == ref[k].tobytes(), k


def test_a_wrong_upsampling_is_caught(graphs, tmp_path):
    """The parity check can fail: `half_pixel` samples the input a quarter
    cell off (the exporter's slices put input i exactly on output 2i)."""
    g1, _ = graphs
    bad = tmp_path / "bad.onnx"
    onnx.save_model(rebuild(onnx.load(str(g1)), _resize_mode="half_pixel"), str(bad))
    worst = compare(g1, bad, real_clouds()[:1], RTOL, ATOL)
    assert worst["mean"][1] > 100.0, worst


def test_the_mean_head_map_forms_each_feature():
    from unrealnet_train.fast_graph import mean_head_map, slope_argument

    p = mean_head_map()[:, :, 0, 0]
    z = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], np.float32)  # 10 x raw
    s = np.log1p(np.exp(z))
    # graph 3: softplus and tanh of the five raw channels after terrain only
    t = np.tanh(s[1:] * slope_argument()[0, :, 0, 0])
    out = p @ np.concatenate([z, s[1:], t])
    sp10 = s / 10.0  # softplus_10(raw)
    expect = [0.05 * z[0], 0.05 * z[0] + 0.2 * sp10[1], 0.2 * sp10[1],
              np.pi / 2 * np.tanh(sp10[2] * 0.3 / (np.pi / 2)), 0.01 * sp10[3],
              np.pi / 2 * np.tanh(sp10[4] * 0.3 / (np.pi / 2)), 0.03 * sp10[5]]
    np.testing.assert_allclose(out, expect, rtol=1e-6)


@pytest.mark.parametrize("shift", [-300.0, 300.0])
def test_the_stddev_has_no_overflow_at_either_end_of_its_range(graphs, tmp_path, shift):
    """Graph 3 forms the stddev from exp(u) (u = raw + 7): with every raw
    stddev pushed far past both ends (exp(u) = inf, or 0) it still gives the
    exporter's bounded stddev, finite, and the same means."""
    g1, _ = graphs
    proto = onnx.load(str(g1))
    for init in proto.graph.initializer:
        if init.name == "model.std_head.bias":
            init.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(init) + np.float32(shift), init.name))
    shifted = tmp_path / "shifted1.onnx"
    onnx.save_model(proto, str(shifted))
    rebuilt = tmp_path / "shifted3.onnx"
    onnx.save_model(rebuild(onnx.load(str(shifted))), str(rebuilt))
    worst = compare(shifted, rebuilt, real_clouds()[:2], RTOL, ATOL)
    for k, (d_abs, ratio) in worst.items():
        assert ratio <= 1.0, f"shift {shift}: {k} off by {d_abs:.3g}, {ratio:.3g} x the tolerance"

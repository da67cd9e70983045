"""The distillation of a cheaper student (issue 30): it starts from the
teacher, learns towards it, and its checkpoint exports to a graph the
rebuild (graph 3) reproduces. The teacher is the tiny run's full model (the
shipped 2.3.0 has every layer separable already)."""

from __future__ import annotations

import json

import onnx
import pytest
import torch

from unrealnet_train import distill, export
from unrealnet_train.fast_graph import compare, real_clouds, rebuild
from unrealnet_train.warmstart import model_from_onnx



@pytest.fixture(scope="module")
def run(tiny_data, tiny_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("distill")
    teacher = out / "teacher.onnx"
    export.export(tiny_run / "checkpoint.pt", teacher, model_version="0.0.1-test", verbose=False)
    summary = distill.main(["--teacher", str(teacher), "--data", str(tiny_data), "--out", str(out),
                            "--separable", "down1,down2,up3,up4,heads", "--batch-size", "2", "--max-steps", "6",
                            "--local-minutes", "0.15", "--val-samples", "2", "--val-every", "3",
                            "--lr", "1e-3", "--no-progress", "--threads", "1"])
    return out, summary


def test_the_student_learns_towards_the_teacher(run):
    out, summary = run
    start, final = summary["start"], summary["final"]
    # the layer-by-layer phase alone brings the student nearer than the rank-1 factors
    assert start["after_local"]["loss"] < start["loss"], start
    assert final["loss"] <= start["after_local"]["loss"], summary["history"]
    assert summary["model"]["config"]["separable"] == ["down1", "down2", "up3", "up4", "heads"]
    # each separable layer was fitted alone (the teacher has none)
    assert list(start["local_error"]) == ["down1", "down2", "up3", "up4", "heads"], start["local_error"]
    assert json.loads((out / "summary.json").read_text())["steps"] == summary["steps"] == 6


def test_a_students_checkpoint_exports_and_rebuilds_to_the_same_function(run, tmp_path):
    out, _ = run
    g1 = tmp_path / "student.onnx"
    export.export(out / "checkpoint.pt", g1, model_version="0.0.1-test", verbose=False)
    meta = export.read_metadata(g1)
    assert meta["model_config"]["separable"] == ["down1", "down2", "up3", "up4", "heads"]
    # the file is a warm-start source: the architecture comes back from its metadata
    back = model_from_onnx(g1)
    assert back.config.separable == ("down1", "down2", "up3", "up4", "heads") and back.heads_dw is not None
    g2 = tmp_path / "student_graph2.onnx"
    proto = rebuild(onnx.load(str(g1)))
    ops = [n.op_type for n in proto.graph.node]
    grouped = [n for n in proto.graph.node if n.op_type == "Conv"
               and any(a.name == "group" and a.i > 1 for a in n.attribute)]
    assert len(grouped) == 5, ops  # down1, down2, up3, up4 and the heads' depthwise convs
    onnx.save_model(proto, str(g2))
    worst = compare(g1, g2, real_clouds()[:2], 1e-5, 1e-6)
    for k, (d_abs, ratio) in worst.items():
        assert ratio <= 1.0, f"{k}: off by {d_abs:.3g}"


def test_distill_loss_is_zero_only_on_the_teachers_output():
    m = torch.randn(1, 7, 4, 4)
    s = torch.rand(1, 7, 4, 4) + 0.1
    scale = distill._scales()
    assert float(distill.distill_loss(m, s, m, s, scale)) == 0.0
    assert float(distill.distill_loss(m + 0.01, s, m, s, scale)) > 0.0
    assert float(distill.distill_loss(m, s * 1.1, m, s, scale)) > 0.0


def test_lattice_scenes_are_dense_flat_ground_below_the_sensor_with_boxes():
    import numpy as np

    rng = np.random.default_rng(5)
    for _ in range(5):
        pts = distill.lattice_scene(rng)
        assert pts.dtype == np.float32 and pts.shape[1] == 3 and np.isfinite(pts).all()
        z = pts[:, 2]
        ground = np.median(z)  # most points are ground
        assert -2.05 < ground < -0.25, ground
        assert np.percentile(z, 10) > ground - 0.03  # 5 mm noise, nothing below the floor
        assert len(pts) > 5000
    # the share replaces samples (and blanks their labels), 0 leaves them
    sample = {"points": torch.zeros(4, 3), "label_mask": torch.ones(140, 140, dtype=torch.bool), "index": 0}
    assert distill.with_lattices([sample], 0.0, rng)[0] is sample
    swapped = distill.with_lattices([sample], 1.0, rng)[0]
    assert swapped["points"].shape[0] > 5000 and not swapped["label_mask"].any()


@pytest.mark.parametrize("flag,value", [("--lattice-share", "1.5"), ("--unlabelled-weight", "-1"),
                                        ("--val-every", "0"), ("--batch-size", "0")])
def test_out_of_range_arguments_are_refused_by_name(flag, value, capsys):
    with pytest.raises(SystemExit):
        distill.parse_args(["--teacher", "t.onnx", "--data", "d", "--out", "o", flag, value])
    assert flag in capsys.readouterr().err


def test_a_student_of_a_separable_teacher_keeps_its_layers_and_factors_the_rest():
    """Model 2.3's start: the teacher's separable layers as they are, each
    full 3x3 the rank-1 factors of the teacher's kernel (its bias kept)."""
    from unrealnet_train.model import SEPARABLE_LAYERS, ModelConfig, UNRealNet

    teacher = UNRealNet(ModelConfig(separable=("down1", "up3", "up4", "heads"))).eval()  # 2.2.0's layers
    student = distill.student_of(teacher, SEPARABLE_LAYERS)
    t, s = teacher.state_dict(), student.state_dict()
    for k in ("down1.0.dw.weight", "up3.conv.pw.weight", "heads_dw.weight", "mean_head.weight", "channel_fc.weight"):
        assert torch.equal(s[k], t[k]), k
    for layer in ("down2.0", "down3.0", "down4.0", "up1.conv", "up2.conv"):
        assert torch.equal(s[layer + ".pw.bias"], t[layer + ".bias"]), layer
    assert [name for name, _, _ in distill.layer_pairs(student, teacher)] == ["down2", "down3", "down4", "up1", "up2"]

"""Training run outputs, resume, and the single-file ONNX export with metadata."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import onnx
import onnxruntime as ort
import torch

from unrealnet_train import FEATURES, train
from unrealnet_train.export import ExportModel, export, load_checkpoint, read_metadata
from unrealnet_train.pillars import PILLAR_FEATURE_NAMES, pillarize


def test_train_writes_log_checkpoint_and_summary(tiny_run, tiny_data):
    log = (tiny_run / "train.log").read_text()
    assert "parameters" in log and "step=1 " in log and "samples_per_s=" in log
    assert "epoch=0 train_loss=" in log and "val_loss=" in log
    s = json.loads((tiny_run / "summary.json").read_text())
    assert s["samples"] == {"total": 4, "train": 3, "val": 1}
    assert s["steps"] == 2 and s["epochs_completed"] == 1 and s["stopped"] == "epochs"
    assert s["hardware"]["device"] == "cpu" and s["hardware"]["torch_version"] == torch.__version__
    assert np.isfinite(s["final"]["train_loss"]) and np.isfinite(s["final"]["val_loss"])
    assert list(s["dataset_manifest_sha256"]) == [str(tiny_data)]
    assert len(s["dataset_manifest_sha256"][str(tiny_data)]) == 64
    ck = torch.load(tiny_run / "checkpoint.pt", map_location="cpu", weights_only=False)
    assert {"model", "optimizer", "scheduler", "state", "rng", "model_config", "train_idx", "val_idx"} <= set(ck)
    assert ck["state"]["step"] == 2 and ck["state"]["epoch"] == 1


def test_resume_continues_and_max_minutes_stops_cleanly(tiny_run, tiny_data, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    s = train.main(["--data", str(tiny_data), "--out", str(run), "--epochs", "2", "--batch-size", "2",
                    "--threads", "1", "--resume", "--no-progress", "--warmup-steps", "1"])
    assert s["steps"] == 4 and s["epochs_completed"] == 2
    assert "resumed from" in (run / "train.log").read_text()
    run2 = tmp_path / "run2"
    s = train.main(["--data", str(tiny_data), "--out", str(run2), "--epochs", "50", "--batch-size", "1",
                    "--threads", "1", "--max-minutes", "0.01", "--no-progress", "--no-augment"])
    assert s["stopped"] == "max_minutes" and s["steps"] >= 1 and s["epochs_completed"] < 50
    assert (run2 / "checkpoint.pt").is_file() and (run2 / "summary.json").is_file()


def test_export_matches_torch_and_carries_the_metadata(tiny_run, tiny_dataset, tmp_path):
    out = tmp_path / "models" / "unrealnet-test.onnx"
    report = export(tiny_run / "checkpoint.pt", out, name="unrealnet-test", model_version="0.0.1", verbose=False)
    assert all(c["ok"] for c in report["checks"])
    assert [p.name for p in out.parent.iterdir()] == [out.name]  # one file, no external data

    proto = onnx.load(str(out))
    assert {o.domain or "ai.onnx": o.version for o in proto.opset_import}["ai.onnx"] == 18
    assert not any(t.data_location == onnx.TensorProto.EXTERNAL for t in proto.graph.initializer)

    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    ins = {i.name: i for i in sess.get_inputs()}
    outs = {o.name: o for o in sess.get_outputs()}
    assert set(ins) == {"points", "cell_index"} and set(outs) == {"mean", "stddev"}
    assert ins["points"].type == "tensor(float)" and ins["points"].shape[1] == 8
    assert not isinstance(ins["points"].shape[0], int)  # dynamic N
    assert ins["cell_index"].type == "tensor(int64)"
    assert outs["mean"].shape == [1, 7, 140, 140] and outs["stddev"].shape == [1, 7, 140, 140]

    model, _ = load_checkpoint(tiny_run / "checkpoint.pt")
    wrapper = ExportModel(model).eval()
    for pts in (tiny_dataset.points(3), tiny_dataset.points(3)[:1]):
        f, c = pillarize(pts)
        om, os_ = sess.run(["mean", "stddev"], {"points": f, "cell_index": c})
        with torch.no_grad():
            tm, ts = wrapper(torch.from_numpy(f), torch.from_numpy(c))
        np.testing.assert_allclose(om, tm.numpy(), rtol=0, atol=1e-4)
        np.testing.assert_allclose(os_, ts.numpy(), rtol=0, atol=1e-4)
        assert (os_ > 0).all()
    # the service's warm-up input: one zero point in cell 0
    om, _ = sess.run(None, {"points": np.zeros((1, 8), np.float32), "cell_index": np.zeros(1, np.int64)})
    assert om.shape == (1, 7, 140, 140) and np.isfinite(om).all()

    meta = read_metadata(out)
    assert meta["format"] == "unrealnet-model" and meta["format_version"] == 1
    assert meta["name"] == "unrealnet-test" and meta["model_version"] == "0.0.1"
    assert meta["features"] == [{"name": n, "unit": u} for n, u in FEATURES]
    assert meta["grid"]["cell_size_m"] == 0.05 and meta["grid"]["cells_per_side"] == 140
    assert meta["grid"]["centre_xy_m"] == [0.0, 0.0] and meta["grid"]["frame"].startswith("G")
    p = meta["pillar"]
    assert (p["version"], p["z_min_m"], p["z_max_m"]) == (1, -4.0, 4.0)
    assert p["value_names"] == list(PILLAR_FEATURE_NAMES)
    assert meta["inputs"]["points"] == {"shape": ["N", 8], "dtype": "float32", "content": meta["inputs"]["points"]["content"]}
    assert meta["inputs"]["cell_index"]["dtype"] == "int64"
    assert meta["outputs"]["mean"]["shape"] == [1, 7, 140, 140]
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert meta["dataset_manifest_sha256"] == summary["dataset_manifest_sha256"]
    assert meta["training"]["samples"] == summary["samples"] and meta["training"]["hardware"] == summary["hardware"]
    assert meta["training"]["wall_time_s"] == summary["wall_time_s"]
    # model 2.0: the heads' validity, the upsampling, what it was trained on
    assert meta["heads"]["version"] == 2 and meta["upsampling"] == "conv3x3+linear"
    assert meta["trained_on"]["manifests_read"] >= 1 and meta["trained_on"]["sensors"]
    assert meta["sigma_scale"] is None  # no --sigma-scale given
    _check_split(proto, meta)


def _check_split(proto, meta):
    """The `split` metadata names the graph's pool, Gemm and Div, and the
    named tensors compute the pool: (x / scale) @ W + b, max with 0 per cell."""
    from onnx import numpy_helper

    split = meta["split"]
    assert split["version"] == 1 and split["grid"]["shape"] == [140 * 140, 32]
    producer = {o: n for n in proto.graph.node for o in n.output}
    assert producer[split["grid"]["tensor"]].op_type == "ScatterElements"
    inits = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    p = split["pointnet"]
    w, b, scale = inits[p["weight"]], inits[p["bias"]], inits[p["input_scale"]]
    assert w.shape == (8, 32) and b.shape == (32,) and scale.shape == (8,)
    x = np.random.default_rng(0).normal(size=(5, 8)).astype(np.float32)
    cells = np.array([0, 0, 3, 7, 7], np.int64)
    y = (x / scale) @ w + b
    want = np.zeros((140 * 140, 32), np.float32)
    for i, c in enumerate(cells):
        want[c] = np.maximum(want[c], y[i])
    from onnx import utils

    # the graph itself up to the pool tensor gives the same grid
    sub = utils.Extractor(proto).extract_model(["points", "cell_index"], [split["grid"]["tensor"]])
    sess = ort.InferenceSession(sub.SerializeToString(), providers=["CPUExecutionProvider"])
    (got,) = sess.run(None, {"points": x, "cell_index": cells})
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_the_shipped_model_carries_its_split_and_annotate_renews_it(tmp_path):
    from conftest import REPO_ROOT
    from unrealnet_train.export import annotate_split

    shipped = REPO_ROOT / "models" / "unrealnet-v1.onnx"
    meta = read_metadata(shipped)
    _check_split(onnx.load(str(shipped)), meta)
    copy = tmp_path / "m.onnx"
    shutil.copy(shipped, copy)
    proto = onnx.load(str(copy))
    entry = next(e for e in proto.metadata_props if e.key == "unrealnet")
    stripped = {k: v for k, v in json.loads(entry.value).items() if k != "split"}
    entry.value = json.dumps(stripped)
    onnx.save_model(proto, str(copy))
    assert "split" not in read_metadata(copy)
    assert annotate_split(copy) == meta["split"]
    renewed = onnx.load(str(copy))
    assert renewed.graph.SerializeToString() == onnx.load(str(shipped)).graph.SerializeToString()


def test_warm_restart_starts_a_new_cosine_cycle_and_survives_a_checkpoint():
    sched = train.CosineSchedule(1e-3, warmup_steps=10, total_steps=100)
    assert sched.lr(100, 0.0, None) == pytest.approx(1e-5)  # end of the first cycle: 1 % of lr
    sched.restart(3e-4, step=100, total_steps=50)
    assert sched.lr(100, 0.0, None) == pytest.approx(3e-5)  # warm-up step 1 of 10
    assert sched.lr(110, 0.0, None) > 2.5e-4  # after warm-up, near the new peak
    assert sched.lr(150, 0.0, None) == pytest.approx(3e-6)  # end of the new cycle
    again = train.CosineSchedule(1e-3, warmup_steps=10, total_steps=100)
    again.load_state_dict(sched.state_dict())
    assert again.lr(125, 0.0, None) == pytest.approx(sched.lr(125, 0.0, None))
    assert again.lr(125, 0.0, None) < 3e-4


def test_bf16_training_records_its_precision(tiny_data, tmp_path):
    s = train.main(["--data", str(tiny_data), "--out", str(tmp_path / "run"), "--epochs", "1", "--batch-size", "2",
                    "--threads", "1", "--no-progress", "--warmup-steps", "1", "--bf16"])
    assert s["precision"].startswith("bfloat16") and s["history"][-1]["bf16"] is True
    assert math.isfinite(s["final"]["val_loss"])


def test_resume_with_added_data_grows_the_training_split_and_keeps_validation(tiny_run, tiny_data, tmp_path):
    more = tmp_path / "more"
    shutil.copytree(tiny_data, more)  # 4 more samples in a new folder
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    before = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    s = train.main(["--data", str(tiny_data), str(more), "--out", str(run), "--epochs", "2", "--batch-size", "2",
                    "--threads", "1", "--resume", "--no-progress", "--warmup-steps", "1"])
    after = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)
    assert after["val_idx"] == before["val_idx"]
    assert after["train_idx"] == before["train_idx"] + [4, 5, 6, 7]
    assert s["samples"] == {"total": 8, "train": 7, "val": 1}
    assert "4 samples added since the checkpoint join the training split" in (run / "train.log").read_text()
    assert s["epochs"] == pytest.approx(2.0)  # one pass over 3 samples, then one over 7
    assert after["state"]["step"] == before["state"]["step"] + 4
    # stopped part-way through an epoch (batch 1 of 2), from a checkpoint that predates `passes`:
    # the grown split starts a new epoch instead of skipping batches of a permutation it never saw
    run3 = tmp_path / "run3"
    shutil.copytree(tiny_run, run3)
    ck = torch.load(run3 / "checkpoint.pt", map_location="cpu", weights_only=False)
    ck["state"].update(epoch=0, step_in_epoch=1, step=1)
    del ck["state"]["passes"]
    torch.save(ck, run3 / "checkpoint.pt")
    s3 = train.main(["--data", str(tiny_data), str(more), "--out", str(run3), "--epochs", "2", "--batch-size", "2",
                     "--threads", "1", "--resume", "--no-progress", "--warmup-steps", "1"])
    assert "the part-done epoch 0 (1 batches) is closed and epoch 1 starts" in (run3 / "train.log").read_text()
    assert s3["steps"] == 1 + 4 and s3["epochs_completed"] == 2
    assert s3["epochs"] == pytest.approx(0.5 + 1.0)
    # the new folder listed first would shift the old samples: refused, naming the fix
    run2 = tmp_path / "run2"
    shutil.copytree(tiny_run, run2)
    with pytest.raises(SystemExit, match="list the checkpoint's data folders first"):
        train.main(["--data", str(more), str(tiny_data), "--out", str(run2), "--epochs", "2", "--batch-size", "2",
                    "--threads", "1", "--resume", "--no-progress"])

"""Shard reading, batching and the symmetry augmentation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from unrealnet_train.data import (
    SampleSet, collate, find_shards, load_shards, sha256_file, split_indices, transform_grid, transform_points,
)
from unrealnet_train.pillars import PillarSpec, occupancy, pillarize

SYMMETRIES = [(k, m) for m in (False, True) for k in range(4)]


def test_load_shards_matches_the_raw_tensors(tiny_data, tiny_dataset):
    ds = tiny_dataset
    raw = load_file(str(find_shards([tiny_data])[0]))
    off = raw["point_offsets"]
    assert len(ds) == len(off) - 1 == 4
    assert ds.labels.shape == (4, 7, 140, 140) and ds.labels.dtype == np.float16
    for i in range(len(ds)):
        p_raw = raw["points"][off[i] : off[i + 1]]
        # the crop keeps everything pillarize keeps, in order
        f0, c0 = pillarize(p_raw)
        f1, c1 = pillarize(ds.points(i))
        np.testing.assert_array_equal(c0, c1)
        np.testing.assert_array_equal(f0, f1)
        lab = ds.label_mean(i)
        assert lab.dtype == np.float32
        np.testing.assert_array_equal(np.isnan(lab), np.isnan(raw["label_mean"][i]))
        fin = np.isfinite(lab)
        np.testing.assert_allclose(lab[fin], raw["label_mean"][i][fin], rtol=1e-3, atol=1e-3)
        np.testing.assert_array_equal(ds.label_mask(i), raw["label_mask"][i] == 1)
        np.testing.assert_array_equal(ds.input_observed(i), raw["input_observed"][i] == 1)
    np.testing.assert_array_equal(ds.pose, raw["pose"])
    np.testing.assert_array_equal(ds.env_id, raw["env_id"])
    folder = str(tiny_data)
    assert ds.manifest_sha256 == {folder: sha256_file(tiny_data / "manifest.json")}
    assert ds.manifests[folder]["samples"] == 4


def test_parent_folder_and_float32_labels_and_max_samples(tiny_data):
    ds = load_shards(tiny_data.parent, label_dtype=np.float32, max_samples=3)
    assert len(ds) == 3 and ds.labels.dtype == np.float32
    raw = load_file(str(find_shards([tiny_data])[0]))
    np.testing.assert_array_equal(ds.labels[:3], raw["label_mean"][:3])
    with pytest.raises(FileNotFoundError):
        load_shards(tiny_data / "nope")
    with pytest.raises(KeyError):
        load_shards(tiny_data, extra=("baseline_mean",))


def test_sample_set_and_collate(tiny_dataset):
    spec = PillarSpec()
    ss = SampleSet(tiny_dataset, indices=[2, 0, 3])
    items = [ss[j] for j in range(len(ss))]
    assert [it["index"] for it in items] == [2, 0, 3]
    it = items[0]
    assert it["points"].dtype == torch.float32 and it["points"].shape[1] == 3
    assert it["label_mean"].shape == (7, 140, 140) and it["label_mean"].dtype == torch.float32
    assert it["label_mask"].shape == (140, 140) and it["label_mask"].dtype == torch.bool
    b = collate(items)
    assert b["batch_size"] == 3
    assert b["features"].dtype == torch.float32 and b["cell_index"].dtype == torch.int64
    assert b["label_mean"].shape == (3, 7, 140, 140) and b["label_mask"].shape == (3, 140, 140)
    start = 0
    for j, i in enumerate([2, 0, 3]):
        f, c = pillarize(tiny_dataset.points(i))
        sl = slice(start, start + len(f))
        np.testing.assert_array_equal(b["features"][sl].numpy(), f)
        np.testing.assert_array_equal(b["cell_index"][sl].numpy(), c + j * spec.cell_count)
        start += len(f)
    assert start == len(b["features"])


def test_rotation_is_counter_clockwise_about_z():
    p = np.array([[1.0, 0.0, 0.5], [0.0, 2.0, -0.5]], np.float32)
    np.testing.assert_array_equal(transform_points(p, 1, False), [[0.0, 1.0, 0.5], [-2.0, 0.0, -0.5]])
    np.testing.assert_array_equal(transform_points(p, 0, True), [[1.0, 0.0, 0.5], [0.0, -2.0, -0.5]])
    np.testing.assert_array_equal(transform_points(p, 4, False), p)


@pytest.mark.parametrize("k,mirror", SYMMETRIES)
def test_points_and_grids_transform_consistently(k, mirror):
    """A label at a point's cell stays at the transformed point's cell."""
    rng = np.random.default_rng(k + 4 * mirror)
    pts = np.c_[rng.uniform(-3.45, 3.45, (300, 2)), rng.uniform(-1, 1, 300)].astype(np.float32)
    _, c = pillarize(pts)
    grid = np.zeros((7, 140, 140), np.float32)
    grid.reshape(7, -1)[:, c] = np.arange(1, len(c) + 1, dtype=np.float32)  # unique id per cell
    tp = transform_points(pts, k, mirror)
    _, tc = pillarize(tp)
    tg = transform_grid(grid, k, mirror)
    assert tg.flags.c_contiguous and tg.shape == grid.shape
    np.testing.assert_array_equal(tg.reshape(7, -1)[:, tc], grid.reshape(7, -1)[:, c])


@pytest.mark.parametrize("k,mirror", SYMMETRIES)
def test_augmented_sample_occupancy_matches_transformed_grid(tiny_dataset, k, mirror):
    pts = tiny_dataset.points(0)
    occ = occupancy(pillarize(pts)[1])
    occ_t = occupancy(pillarize(transform_points(pts, k, mirror))[1])
    diff = (transform_grid(occ, k, mirror) != occ_t).sum()
    assert diff <= 3, f"{diff} cells differ (only points exactly on a cell boundary may move)"


def test_augment_draws_all_symmetries_and_keeps_label_masks_aligned(tiny_dataset):
    torch.manual_seed(0)
    ss = SampleSet(tiny_dataset, indices=[1], augment=True)
    lab0, msk0 = tiny_dataset.label_mean(1), tiny_dataset.label_mask(1)
    seen = set()
    for _ in range(60):
        it = ss[0]
        lab, msk = it["label_mean"].numpy(), it["label_mask"].numpy()
        for k, m in SYMMETRIES:
            if np.array_equal(transform_grid(msk0, k, m), msk) and np.array_equal(
                np.nan_to_num(transform_grid(lab0, k, m), nan=-99), np.nan_to_num(lab, nan=-99)
            ):
                seen.add((k, m))
                break
        else:
            pytest.fail("augmented labels are not a symmetry of the originals")
    assert len(seen) >= 6  # 60 draws of 8 equally likely symmetries


def test_split_indices():
    tr, va = split_indices(100, 0.05, 0)
    assert len(va) == 5 and len(tr) == 95 and not set(tr) & set(va)
    assert sorted(np.r_[tr, va].tolist()) == list(range(100))
    tr2, va2 = split_indices(100, 0.05, 0)
    np.testing.assert_array_equal(va, va2)
    tr, va = split_indices(4, 0.01, 0)
    assert len(va) == 1 and len(tr) == 3
    tr, va = split_indices(4, 0.0, 0)
    assert len(va) == 0


def test_manifest_is_json(tiny_data):
    m = json.loads((tiny_data / "manifest.json").read_text())
    assert m["samples"] == 4

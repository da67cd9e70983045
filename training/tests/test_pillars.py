"""Pillar input: conventions, per-cell statistics, and parity with the Rust
`unrealnet pillarize` on the real Ouster frame."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from safetensors.numpy import load_file

from conftest import find_shared, find_unrealnet_bin
from unrealnet_train.pillars import PILLAR_FEATURE_NAMES, PillarSpec, cell_of, keep_mask, occupancy, pillarize

SPEC = PillarSpec()


def naive_pillarize(points: np.ndarray, spec: PillarSpec = SPEC):
    """Point-by-point reference of the spec, in plain Python floats (float64)."""
    half = 0.5 * (spec.cell_size_m * spec.cells_per_side)
    n = spec.cells_per_side
    kept = []
    for p in points:
        x, y, z = (float(v) for v in p[:3])
        if not all(math.isfinite(v) for v in (x, y, z)):
            continue
        r = (half - x) / spec.cell_size_m
        c = (half - y) / spec.cell_size_m
        if not (0.0 <= r < n and 0.0 <= c < n):
            continue
        if not (spec.z_min_m <= z <= spec.z_max_m):
            continue
        kept.append((int(math.floor(r)), int(math.floor(c)), x, y, z, p))
    stats = {}
    for row, col, _, _, z, _ in kept:
        cnt, s, mn = stats.get((row, col), (0, 0.0, math.inf))
        stats[(row, col)] = (cnt + 1, s + z, min(mn, z))
    feats, cells = [], []
    for row, col, x, y, z, p in kept:
        cnt, s, mn = stats[(row, col)]
        xc = half - (row + 0.5) * spec.cell_size_m
        yc = half - (col + 0.5) * spec.cell_size_m
        feats.append([p[0], p[1], p[2], x - xc, y - yc, z - s / cnt, z - mn, math.log1p(cnt)])
        cells.append(row * n + col)
    return np.asarray(feats, dtype=np.float32).reshape(-1, 8), np.asarray(cells, dtype=np.int64)


def test_hand_example_matches_the_rust_unit_test():
    pts = np.array([[0.01, 0.02, -0.5], [0.03, 0.04, -0.3], [10.0, 0.0, 0.0], [0.0, 0.0, 9.0]], np.float32)
    f, c = pillarize(pts)
    assert f.shape == (2, 8) and f.dtype == np.float32 and c.dtype == np.int64
    assert c[0] == c[1] == 69 * 140 + 69
    dx, dy, dzm, dzmin, lnc = f[0, 3:]
    assert abs(dx - (0.01 - 0.025)) < 1e-6 and abs(dy - (0.02 - 0.025)) < 1e-6
    assert abs(dzm + 0.1) < 1e-6 and abs(dzmin) < 1e-6 and abs(lnc - math.log(3)) < 1e-6
    assert abs(f[1, 6] - 0.2) < 1e-6
    np.testing.assert_array_equal(f[:, :3], pts[:2])


def test_grid_conventions_row0_is_largest_x_col0_is_largest_y():
    pts = np.array([
        [3.49, 0.01, 0.0],    # front row
        [-3.49, 0.01, 0.0],   # back row
        [0.01, 3.49, 0.0],    # left column
        [0.01, -3.49, 0.0],   # right column
        [3.5, 3.5, 0.0],      # exactly the front-left corner: inside, cell (0, 0)
        [-3.5, 0.0, 0.0],     # exactly the back edge: outside
        [0.0, -3.5, 0.0],     # exactly the right edge: outside
        [0.0, 0.0, 0.0],      # on the centre boundaries: the cell towards -x, -y
    ], np.float32)
    f, c = pillarize(pts)
    rows, cols = c // 140, c % 140
    assert list(zip(rows, cols)) == [(0, 69), (139, 69), (69, 0), (69, 139), (0, 0), (70, 70)]
    # the cell centre of (0, 0) is at (+3.475, +3.475)
    assert abs(f[4, 3] - 0.025) < 1e-7 and abs(f[4, 4] - 0.025) < 1e-7


def test_height_range_is_inclusive_and_non_finite_points_are_dropped():
    pts = np.array([
        [0.1, 0.1, 4.0], [0.1, 0.1, -4.0], [0.1, 0.1, 4.001], [0.1, 0.1, -4.001],
        [np.nan, 0.1, 0.0], [0.1, np.inf, 0.0], [0.1, 0.1, np.nan],
    ], np.float32)
    assert keep_mask(pts).tolist() == [True, True, False, False, False, False, False]
    f, c = pillarize(pts)
    assert f.shape == (2, 8) and np.isfinite(f).all()


def test_matches_a_naive_reference_on_random_points():
    rng = np.random.default_rng(3)
    pts = np.concatenate([
        rng.uniform(-4.0, 4.0, (3000, 3)),
        rng.uniform(-0.2, 0.2, (500, 3)),  # dense cells
        (rng.integers(-75, 75, (200, 3)) * 0.05),  # on cell boundaries (float32-rounded)
    ]).astype(np.float32)
    pts[rng.integers(0, len(pts), 20), 2] = 5.0
    f, c = pillarize(pts)
    rf, rc = naive_pillarize(pts)
    np.testing.assert_array_equal(c, rc)
    np.testing.assert_allclose(f, rf, rtol=0, atol=1e-6)
    # kept points stay in input order
    keep = keep_mask(pts)
    np.testing.assert_array_equal(f[:, :3], pts[keep])


def test_extra_columns_and_empty_input():
    f, c = pillarize(np.zeros((0, 3), np.float32))
    assert f.shape == (0, 8) and c.shape == (0,)
    pts4 = np.array([[0.1, 0.2, 0.3, 99.0]], np.float32)
    f4, c4 = pillarize(pts4)
    f3, c3 = pillarize(pts4[:, :3])
    np.testing.assert_array_equal(f4, f3)
    with pytest.raises(ValueError):
        pillarize(np.zeros((3, 2), np.float32))


def test_cell_of_and_occupancy():
    row, col, inside = cell_of(np.array([3.49, 0.0, 10.0]), np.array([3.49, 0.0, 0.0]))
    assert inside.tolist() == [True, True, False]
    assert (row[0], col[0], row[1], col[1]) == (0, 0, 70, 70)
    occ = occupancy(np.array([0, 19599]))
    assert occ.shape == (140, 140) and occ[0, 0] == 1 and occ[139, 139] == 1 and occ.sum() == 2


def test_spec_json():
    j = SPEC.to_json()
    assert j["cells_per_side"] == 140 and j["cell_size_m"] == 0.05
    assert j["z_min_m"] == -4.0 and j["z_max_m"] == 4.0 and j["version"] == 1
    assert j["centre_xy_m"] == [0.0, 0.0]
    assert len(PILLAR_FEATURE_NAMES) == 8 and PILLAR_FEATURE_NAMES[7] == "ln1p_cell_count"
    assert json.loads(SPEC.to_json_str()) == j
    assert SPEC.half_extent_m == 0.5 * (0.05 * 140)


# --------------------------------------------------------------------------
# parity with the Rust implementation


def rust_pillarize(binary, cloud_path, out_path):
    r = subprocess.run([str(binary), "pillarize", "--cloud", str(cloud_path), "--out", str(out_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (
        f"`{binary} pillarize` failed ({r.returncode}); does this build have the pillarize subcommand?\n"
        f"{r.stderr[-2000:]}"
    )
    t = load_file(str(out_path))
    return t["features"], t["cell_index"]


def assert_parity(binary, points_xyz: np.ndarray, cloud_path, tmp_path):
    rf, rc = rust_pillarize(binary, cloud_path, tmp_path / "rust.safetensors")
    f, c = pillarize(points_xyz)
    assert rf.dtype == np.float32 and rc.dtype == np.int64
    assert rf.shape == f.shape, f"Rust kept {rf.shape[0]} points, Python {f.shape[0]}"
    np.testing.assert_array_equal(rc, c)
    np.testing.assert_allclose(rf, f, rtol=0, atol=1e-5)
    return f, c


def write_bin(path, points_xyz: np.ndarray):
    pts = np.ascontiguousarray(points_xyz, dtype="<f4")
    pts.tofile(path)
    path.with_suffix(".json").write_text(json.dumps({
        "fields": ["x", "y", "z"], "stride_bytes": 12, "point_count": int(len(pts)), "dtype": "float32 little-endian",
    }))


def _binary():
    b = find_unrealnet_bin()
    if b is None:
        pytest.skip("the unrealnet binary is missing: build it or set UNREALNET_BIN")
    return b


def test_parity_with_rust_on_the_real_ouster_frame(tmp_path):
    binary = _binary()
    frame = find_shared("data", "real", "ouster_os1_128_seq", "frame0.bin")
    if frame is None:
        pytest.skip("shared/data/real/ouster_os1_128_seq/frame0.bin is not here")
    side = json.loads(frame.with_suffix(".json").read_text())
    raw = np.fromfile(frame, dtype="<f4").reshape(-1, len(side["fields"]))
    assert raw.shape[0] == side["point_count"]
    xyz = raw[:, [side["fields"].index(k) for k in ("x", "y", "z")]]
    f, c = assert_parity(binary, xyz, frame, tmp_path)
    # a car-roof sensor in a street sees little within 3.5 m (12 points of this frame)
    assert len(f) > 0
    # the same frame scaled by 1/4 about the sensor (exact in float32) puts its
    # street structure, ~60 k points, on the grid
    small = xyz * np.float32(0.25)
    path = tmp_path / "frame0_quarter.bin"
    write_bin(path, small)
    f, c = assert_parity(binary, small, path, tmp_path)
    assert len(f) > 10000 and len(np.unique(c)) > 2000


def test_parity_with_rust_on_boundary_cases(tmp_path):
    binary = _binary()
    rng = np.random.default_rng(7)
    k = np.arange(-72, 73) * 0.05
    edges = np.array(np.meshgrid(k, k[::7])).reshape(2, -1).T  # exactly on cell boundaries (as f32)
    pts = np.concatenate([
        np.c_[edges, rng.uniform(-1, 1, len(edges))],
        np.c_[rng.uniform(-3.6, 3.6, (4000, 2)), rng.uniform(-4.5, 4.5, 4000)],
        [[3.5, 3.5, 4.0], [3.5, -3.5, -4.0], [-3.5, 3.5, 0.0], [0.0, 0.0, 0.0], [1e-8, -1e-8, 1e-8]],
    ]).astype(np.float32)
    path = tmp_path / "edges.bin"
    write_bin(path, pts)
    assert_parity(binary, pts, path, tmp_path)

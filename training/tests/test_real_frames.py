"""real_frames: the street's plane, the blind disc and the figures, on a
synthetic frame and (when the shared data is there) the real Ouster frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from unrealnet_train import real_frames as RF
from unrealnet_train.report import real_frames_section

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / "ouster_os1_128_seq"


def street(height=1.9, tilt=0.01, seed=0):
    rng = np.random.default_rng(seed)
    r = rng.uniform(4.0, 15.0, 20000)
    a = rng.uniform(-np.pi, np.pi, 20000)
    x, y = r * np.cos(a), r * np.sin(a)
    z = -height + tilt * x + rng.normal(0, 0.01, len(x))
    wall = np.c_[rng.uniform(6, 8, 3000), rng.uniform(-3, 3, 3000), rng.uniform(-1.9, 1.0, 3000)]
    return np.r_[np.c_[x, y, z], wall].astype(np.float32)


def test_ground_plane_recovers_height_tilt_and_the_blind_radius():
    coef, g = RF.ground_plane(street())
    assert abs(coef[2] + 1.9) < 0.01 and abs(coef[0] - 0.01) < 0.002 and abs(coef[1]) < 0.002
    assert 4.0 <= g["nearest_ground_m"] < 4.1
    with pytest.raises(ValueError, match="no street"):
        RF.ground_plane(np.zeros((10, 3), np.float32))


def test_terrain_figures_measure_error_bias_and_coverage():
    n = 10
    ref = np.full((n, n), -1.9)
    pred = ref + 0.3
    sigma = np.full((n, n), 0.2)
    t = RF.terrain_figures(pred, sigma, ref, {"all": np.ones((n, n), bool)})["all"]
    assert t["median_abs_err_m"] == pytest.approx(0.3) and t["median_bias_m"] == pytest.approx(0.3)
    assert t["within_1_sigma"] == 0.0 and t["mean_z2"] == pytest.approx(2.25)


def test_kitti_pose_identity_and_translation():
    p = RF.kitti_poses(REAL / "poses_kitti.txt") if REAL.is_dir() else None
    if p is None:
        pytest.skip("shared real data not found")
    assert np.allclose(p[0], [0, 0, 0, 0, 0, 0, 1])
    assert 0.2 < p[1][0] < 0.3 and abs(np.linalg.norm(p[1][3:]) - 1) < 1e-6


def test_real_frame_street_is_about_1_9_m_below_the_sensor_and_the_report_renders():
    if not REAL.is_dir():
        pytest.skip("shared real data not found")
    xyz = RF.read_frame(REAL / "frame0.bin")
    coef, g = RF.ground_plane(xyz)
    assert -2.1 < coef[2] < -1.8 and g["ground_returns"] > 1000
    fake = {"frames": {"frame0.bin": {"street_height_at_sensor_m": coef[2], "points_on_grid_cells": 5,
                                      "terrain": {"all": {"median_abs_err_m": 0.05, "median_bias_m": 0.01,
                                                          "median_sigma_m": 0.1, "within_1_sigma": 0.7},
                                                  "blind_disc": {"median_abs_err_m": 0.06}},
                                      "invalid": {"terrain": 0}, "lattice": {"span_p1_p99": 0.01, "spectral_share": 0.1}}}}
    text = "\n".join(real_frames_section(json.loads(json.dumps(fake))))
    assert "frame0.bin" in text and "0.050" in text and "0.060" in text

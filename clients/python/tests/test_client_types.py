"""Conversions that need no server."""

from __future__ import annotations

import numpy as np
import pytest

from unrealnet_client import FEATURES, FeatureMap, Grid, Pose, pb
from unrealnet_client.types import limits_pb, point_cloud_pb, points_array, traversability_request


def test_grid_geometry_matches_the_cell_order():
    g = Grid(0.5, 4, 10.0, -2.0)
    x, y = g.cell_centres()
    assert x[0, 0] == pytest.approx(10.0 + 1.0 - 0.25)  # row 0: largest x
    assert y[0, 0] == pytest.approx(-2.0 + 1.0 - 0.25)  # col 0: largest y
    assert x[3, 0] < x[0, 0] and y[0, 3] < y[0, 0]
    for r in range(4):
        for c in range(4):
            assert g.cell_of(x[r, c], y[r, c]) == (r, c)
    assert g.cell_of(100.0, 0.0) is None
    assert g.ros_origin_xy_m == pytest.approx((9.0, -3.0))


def test_ros_layout_roundtrip():
    layer = np.arange(16).reshape(4, 4)
    ros = Grid.to_ros_layout(layer)
    n = 4
    for iy in range(n):
        for ix in range(n):
            assert ros[iy, ix] == layer[n - 1 - ix, n - 1 - iy]
    np.testing.assert_array_equal(Grid.from_ros_layout(ros), layer)


def test_pose_forms():
    a = Pose.of(((1, 2, 3), (0, 0, 0, 1)))
    b = Pose.of([1, 2, 3, 0, 0, 0, 1])
    assert a == b and Pose.of(a) is a
    assert Pose.from_pb(a.to_pb()) == a
    np.testing.assert_allclose(a.matrix()[:3, 3], [1, 2, 3])
    with pytest.raises(ValueError):
        Pose.of([1, 2, 3])


def test_points_are_packed_exactly():
    pts = np.random.default_rng(0).normal(size=(1000, 4)).astype(np.float32)
    msg = point_cloud_pb(pts, 42, "os1")
    assert msg.stamp_ns == 42 and msg.frame_id == "os1"
    np.testing.assert_array_equal(np.array(msg.xyz_m, dtype=np.float32).reshape(-1, 3), pts[:, :3])
    with pytest.raises(ValueError):
        points_array(np.zeros((5, 2)))


def test_feature_map_roundtrip():
    n = 3
    mean = np.random.default_rng(1).normal(size=(7, n, n)).astype(np.float32)
    std = np.abs(mean) + 0.1
    obs = np.array([[1, 0, 1], [0, 1, 0], [1, 1, 1]], bool)
    fm = FeatureMap(Grid(0.05, n), mean, std, obs)
    back = FeatureMap.from_pb(pb.FeatureMap.FromString(fm.to_pb().SerializeToString()))
    np.testing.assert_array_equal(back.mean, mean)
    np.testing.assert_array_equal(back.stddev, std)
    np.testing.assert_array_equal(back.observed, obs)
    assert back.features == FEATURES and back.unit("slope") == "rad"
    np.testing.assert_array_equal(back.layer("step"), mean[2])


def test_limits_and_requests():
    assert limits_pb().profile == "spot"
    custom = limits_pb(critical={"step": 0.3}, weights={"step": 2.0}, inscribed_radius_m=0.2)
    assert custom.custom.thresholds[0].feature == "step" and custom.custom.thresholds[0].weight == 2.0
    with pytest.raises(ValueError):
        limits_pb(profile="spot", critical={"step": 0.3})
    with pytest.raises(ValueError):
        limits_pb(critical={"step": 0.3}, weights={"slope": 1.0})
    req = traversability_request("r1", source="latest", encoding="occupancy", method="deterministic")
    assert req.latest_robot == "r1" and req.encoding == pb.COST_ENCODING_OCCUPANCY
    assert req.method == pb.TRAVERSABILITY_METHOD_DETERMINISTIC
    with pytest.raises(ValueError):
        traversability_request("r1", source="nope")
    with pytest.raises(ValueError):
        traversability_request()

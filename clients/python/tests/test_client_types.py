"""Conversions that need no server."""

from __future__ import annotations

import numpy as np
import pytest

from unrealnet_client import FEATURES, UNKNOWN_POLICIES, CostMap, FeatureMap, FusedMap, Grid, Pose, pb
from unrealnet_client.types import (
    limits_pb,
    point_cloud_pb,
    points_array,
    pose_covariance,
    traversability_request,
    unknown_horizon_pb,
    unknown_policy_pb,
)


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


def test_unknown_policy_in_requests():
    assert UNKNOWN_POLICIES == ("unknown", "lethal", "inferred", "free", "in_view")
    want = {
        None: pb.UNKNOWN_POLICY_DEFAULT,
        "unknown": pb.UNKNOWN_POLICY_UNKNOWN,
        "lethal": pb.UNKNOWN_POLICY_LETHAL,
        "inferred": pb.UNKNOWN_POLICY_INFERRED,
        "free": pb.UNKNOWN_POLICY_FREE,
        "in_view": pb.UNKNOWN_POLICY_IN_VIEW,
    }
    for name, value in want.items():
        assert unknown_policy_pb(name) == value
        req = traversability_request("r1", unknown=name)
        assert req.unknown == value
    assert traversability_request("r1").unknown_horizon_s == 0.0  # the service's default
    assert traversability_request("r1", unknown_horizon_s=2.5).unknown_horizon_s == 2.5
    for bad in ("UNKNOWN", "default", "", 0.5, True):
        with pytest.raises(ValueError, match="'unknown', 'lethal', 'inferred', 'free'"):
            traversability_request("r1", unknown=bad)
    assert unknown_horizon_pb(None) == 0.0 and unknown_horizon_pb(3600) == 3600.0
    for bad in (0, -1, float("nan"), float("inf"), "x"):
        with pytest.raises(ValueError, match="unknown_horizon_s"):
            unknown_horizon_pb(bad)


def test_pose_covariance_forms():
    m = np.arange(36, dtype=float).reshape(6, 6)
    assert pose_covariance(m) == list(range(36))
    assert pose_covariance(m.ravel()) == list(range(36))
    assert pose_covariance(m.tolist()) == list(range(36))
    for bad in (np.eye(3), np.zeros(35), np.zeros((6, 6, 1)), np.zeros(37)):
        with pytest.raises(ValueError, match="36 numbers or a 6x6"):
            pose_covariance(bad)
    bad = np.eye(6)
    bad[2, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        pose_covariance(bad)


def test_cost_map_echoes_the_policy():
    n = 2
    r = pb.TraversabilityResponse(
        grid=Grid(0.05, n).to_pb(),
        encoding=pb.COST_ENCODING_PROBABILITY,
        probability=[1.0, float("nan"), 0.5, float("nan")],
        unknown=pb.UNKNOWN_POLICY_INFERRED,
        unknown_horizon_s=4.0,
        unknown_cells=2,
        unmeasured_cells=3,
    )
    cm = CostMap.from_pb(pb.TraversabilityResponse.FromString(r.SerializeToString()))
    assert cm.unknown == "inferred" and cm.unknown_horizon_s == 4.0
    assert (cm.unknown_cells, cm.unmeasured_cells) == (2, 3)
    np.testing.assert_array_equal(cm.unknown_mask, [[False, True], [False, True]])
    nav2 = CostMap.from_pb(pb.TraversabilityResponse(grid=Grid(0.05, n).to_pb(), encoding=pb.COST_ENCODING_NAV2, nav2_cost=bytes([0, 255, 254, 253])))
    np.testing.assert_array_equal(nav2.unknown_mask, [[False, True], [False, False]])
    np.testing.assert_array_equal(nav2.lethal, [[False, False], [True, True]])


def test_fused_map_evidence_reshaped_like_counts():
    n = 3
    fm = FeatureMap(Grid(0.05, n), np.full((7, n, n), np.nan, np.float32), None, np.zeros((n, n), bool))
    counts = np.arange(n * n, dtype=np.uint32)
    seen = np.array([0, 1, 2, 0, 0, 3, 0, 1, 0], dtype=np.uint32)
    age = np.where(seen > 0, np.arange(n * n, dtype=np.float32) / 2, np.inf).astype(np.float32)
    msg = pb.FusedMap(robot_id="r1", map=fm.to_pb(), observation_count=counts, seen_count=seen, seen_age_s=age, measured_cells=4, stamp_ns=7, sequence=2)
    back = FusedMap.from_pb(pb.FusedMap.FromString(msg.SerializeToString()))
    np.testing.assert_array_equal(back.observation_count, counts.reshape(n, n))
    np.testing.assert_array_equal(back.seen_count, seen.reshape(n, n))
    np.testing.assert_array_equal(back.seen_age_s, age.reshape(n, n))
    assert back.seen_count.dtype == np.uint32 and back.seen_age_s.dtype == np.float32
    assert back.measured_cells == 4
    np.testing.assert_array_equal(back.measured(2.0), (seen > 0).reshape(n, n) & (age <= 2.0).reshape(n, n))
    # an older service sends no evidence: never seen
    old = FusedMap.from_pb(pb.FusedMap(robot_id="r1", map=fm.to_pb(), observation_count=counts))
    assert old.seen_count.shape == old.seen_age_s.shape == (n, n)
    assert (old.seen_count == 0).all() and np.isinf(old.seen_age_s).all() and old.measured_cells == 0

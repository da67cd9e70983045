"""Issue 25 against a real server: the fused map's per-cell evidence
(seen_count, seen_age_s, measured_cells), the unknown-cell policy of
traversability queries and subscriptions, and pose covariances sent with
clouds and poses."""

from __future__ import annotations

import threading

import grpc
import numpy as np
import pytest

from unrealnet_client import NAV2_UNKNOWN, UNKNOWN_POLICIES, Grid, RobotPublisher, UnrealnetError

#: The sensor 0.5 m above the map origin, level, heading +x.
LEVEL = ((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))
CELL_M = 0.05
#: A pose covariance the service accepts: 10 cm, 1 cm rad-ish (m², rad²).
COVARIANCE = np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-3])


def ground_patch(x0: float, x1: float, y0: float, y1: float, per_cell: int = 4, seed: int = 0) -> np.ndarray:
    """A flat ground patch (sensor frame, 0.5 m below the sensor) with
    ``per_cell`` points near the centre of each 5 cm cell whose centre lies
    in ``[x0, x1) x [y0, y1)``: with the sensor at the map origin every point
    falls well inside one cell of the fused map and of the network's grid."""
    rng = np.random.default_rng(seed)
    xs = (np.arange(round(x0 / CELL_M), round(x1 / CELL_M)) + 0.5) * CELL_M
    ys = (np.arange(round(y0 / CELL_M), round(y1 / CELL_M)) + 0.5) * CELL_M
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1).repeat(per_cell, axis=0)
    jitter = rng.uniform(-0.01, 0.01, size=centres.shape)
    z = -0.5 + rng.uniform(-0.005, 0.005, size=(len(centres), 1))
    return np.ascontiguousarray(np.hstack([centres + jitter, z]), dtype=np.float32)


def cells_hit(grid: Grid, points_sensor: np.ndarray, sensor_xyz=LEVEL[0]) -> np.ndarray:
    """Bool ``[N, N]`` of the grid's cells holding a point (level sensor at
    ``sensor_xyz``, heading +x: map = sensor + translation)."""
    hit = np.zeros(grid.shape, dtype=bool)
    for x, y, _ in points_sensor.astype(np.float64):
        rc = grid.cell_of(x + sensor_xyz[0], y + sensor_xyz[1])
        assert rc is not None, f"point ({x}, {y}) outside the fused map"
        hit[rc] = True
    return hit


def _ingest(server, robot: str, *clouds) -> None:
    """Ingests ``(points, stamp_ns)`` clouds, level sensor at LEVEL."""
    from unrealnet_client import Client

    with Client(server.grpc_addr, timeout=60.0) as c:
        c.wait_ready(10)
        for i, (points, stamp_ns) in enumerate(clouds, 1):
            assert c.ingest(robot, points, stamp_ns, LEVEL).sequence == i


@pytest.fixture(scope="module")
def one_scan(server):
    """A robot whose fused map is one synthetic cloud covering a 1 m x 1 m
    patch of the 10 m x 10 m window (and of the network's 7 m one)."""
    robot = "pytest-unknown-one"
    points = ground_patch(0.5, 1.5, -0.5, 0.5)
    _ingest(server, robot, (points, 2_000_000_000))
    return robot, points


def test_points_fit_the_model_grid(client, one_scan):
    _, points = one_scan
    info = client.model_info()
    assert all(info.grid.cell_of(float(x), float(y)) is not None for x, y, _ in points)


@pytest.mark.parametrize("policy", [p for p in UNKNOWN_POLICIES if p != "in_view"])
@pytest.mark.parametrize("encoding", ["probability", "nav2", "occupancy"])
def test_each_policy_round_trips(client, one_scan, policy, encoding):
    robot, _ = one_scan
    cm = client.traversability(robot, profile="spot", encoding=encoding, unknown=policy)
    assert cm.unknown == policy
    assert cm.unknown_horizon_s == pytest.approx(10.0)  # the service's default
    n = cm.grid.cells_per_side
    assert cm.values.shape == (n, n)
    # the counts describe the answer itself
    assert cm.unknown_cells == int(cm.unknown_mask.sum())
    assert 0 < cm.unmeasured_cells < n * n  # a 1 m patch of a 10 m window
    if policy == "unknown":
        assert cm.unknown_cells >= cm.unmeasured_cells > 0
    elif policy in ("free", "lethal"):
        assert cm.unknown_cells == 0
    else:  # inferred: NaN only where the network gave no value (outside its window)
        assert cm.unknown_cells < cm.unmeasured_cells


def test_in_view_without_a_sensor_view_is_refused_by_name(client, one_scan):
    # the session's server configures no robot's lidar; the policy's answers
    # are checked over every door in tests/it/same_answer.rs
    robot, _ = one_scan
    with pytest.raises(UnrealnetError) as e:
        client.traversability(robot, profile="spot", unknown="in_view")
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert "sensor_view" in e.value.message and robot in e.value.message


def test_default_policy_is_unknown(client, one_scan):
    robot, _ = one_scan
    default = client.traversability(robot, encoding="nav2")
    asked = client.traversability(robot, encoding="nav2", unknown="unknown")
    assert default.unknown == "unknown" and default.unknown_horizon_s == pytest.approx(10.0)
    np.testing.assert_array_equal(default.values, asked.values)
    assert default.unknown_cells == asked.unknown_cells == int((default.values == NAV2_UNKNOWN).sum())


def test_policies_differ_only_on_unmeasured_cells(client, one_scan):
    robot, points = one_scan
    unknown = client.traversability(robot, profile="spot", encoding="probability", unknown="unknown")
    free = client.traversability(robot, profile="spot", encoding="probability", unknown="free")
    lethal = client.traversability(robot, profile="spot", encoding="probability", unknown="lethal")
    assert unknown.sequence == free.sequence == lethal.sequence == 1
    nan = np.isnan(unknown.values)
    assert nan.sum() == unknown.unknown_cells > 0
    # where "unknown" says NaN, "free" says 1 and "lethal" 0 ...
    np.testing.assert_array_equal(free.values[nan], 1.0)
    np.testing.assert_array_equal(lethal.values[nan], 0.0)
    # ... and the measured cells are the same under every policy
    np.testing.assert_array_equal(free.values[~nan], unknown.values[~nan])
    np.testing.assert_array_equal(lethal.values[~nan], unknown.values[~nan])
    # the measured cells are the ones the points fell in
    hit = cells_hit(unknown.grid, points)
    np.testing.assert_array_equal(~nan, hit)
    assert unknown.unmeasured_cells == hit.size - hit.sum()


def test_nav2_and_occupancy_values_of_unmeasured_cells(client, one_scan):
    robot, points = one_scan
    base = client.traversability(robot, encoding="nav2", unknown="unknown")
    unmeasured = base.values == NAV2_UNKNOWN
    np.testing.assert_array_equal(unmeasured, ~cells_hit(base.grid, points))
    free = client.traversability(robot, encoding="nav2", unknown="free")
    # free (0), unless inflated next to a lethal measured cell (253)
    assert np.isin(free.values[unmeasured], [0, 253]).all()
    assert (free.values[unmeasured] == 0).mean() > 0.9
    lethal = client.traversability(robot, encoding="nav2", unknown="lethal")
    np.testing.assert_array_equal(lethal.values[unmeasured], 254)
    occ_unknown = client.traversability(robot, encoding="occupancy", unknown="unknown")
    np.testing.assert_array_equal(occ_unknown.values[unmeasured], -1)
    occ_lethal = client.traversability(robot, encoding="occupancy", unknown="lethal")
    np.testing.assert_array_equal(occ_lethal.values[unmeasured], 100)
    occ_free = client.traversability(robot, encoding="occupancy", unknown="free")
    # OccupancyGrid values follow the Nav2 costs: inscribed (253) is 99
    np.testing.assert_array_equal(occ_free.values[unmeasured], np.where(free.values[unmeasured] == 253, 99, 0))


def test_policy_in_ros_layout_and_latest(client, one_scan):
    robot, _ = one_scan
    p = client.traversability(robot, encoding="probability", unknown="free")
    ros = client.traversability(robot, encoding="probability", unknown="free", ros_layout=True)
    np.testing.assert_array_equal(ros.in_service_layout(), p.values)
    latest = client.traversability(robot, source="latest", encoding="probability", unknown="unknown")
    assert latest.source == "latest" and latest.unknown == "unknown"
    assert latest.unknown_cells == int(np.isnan(latest.values).sum()) > 0
    latest_free = client.traversability(robot, source="latest", encoding="probability", unknown="free")
    assert latest_free.unknown_cells == 0


@pytest.mark.parametrize("bad", ["Unknown", "none", "default", "", "lethal ", 1.5, object()])
def test_bad_policy_is_refused_before_any_call(bad):
    from unrealnet_client import Client

    # nothing listens here: a call would fail with UNAVAILABLE, not ValueError
    with Client("127.0.0.1:1", timeout=0.5) as c:
        with pytest.raises(ValueError, match="unknown must be one of .*'unknown', 'lethal', 'inferred', 'free'"):
            c.traversability("r1", unknown=bad)
        with pytest.raises(ValueError, match="unknown must be one of"):
            c.subscribe_cost_maps("r1", unknown=bad)


@pytest.mark.parametrize("bad", [0, 0.0, -1.0, float("nan"), float("inf"), "soon"])
def test_bad_horizon_is_refused_before_any_call(bad):
    from unrealnet_client import Client

    with Client("127.0.0.1:1", timeout=0.5) as c:
        with pytest.raises(ValueError, match="unknown_horizon_s"):
            c.traversability("r1", unknown_horizon_s=bad)
        with pytest.raises(ValueError, match="unknown_horizon_s"):
            c.subscribe_cost_maps("r1", unknown_horizon_s=bad)


def test_horizon_past_the_service_limit_names_the_field(client, one_scan):
    robot, _ = one_scan
    with pytest.raises(UnrealnetError) as e:
        client.traversability(robot, unknown_horizon_s=3601.0)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "unknown_horizon_s" in e.value.message
    cm = client.traversability(robot, unknown_horizon_s=3600.0)
    assert cm.unknown_horizon_s == pytest.approx(3600.0)


@pytest.fixture(scope="module")
def two_scans(server):
    """A robot with two clouds 2.5 s apart: patch A (x 0.5..1.5 m) at 1 s,
    patch B (x 1.0..2.0 m, half over A) at 3.5 s."""
    robot = "pytest-unknown-two"
    a = ground_patch(0.5, 1.5, -0.5, 0.5, seed=1)
    b = ground_patch(1.0, 2.0, -0.5, 0.5, seed=2)
    _ingest(server, robot, (a, 1_000_000_000), (b, 3_500_000_000))
    return robot, a, b


def test_fused_map_evidence_layers(client, two_scans):
    robot, a, b = two_scans
    fm = client.fused_map(robot)
    n = fm.map.grid.cells_per_side
    assert fm.sequence == 2 and fm.stamp_ns == 3_500_000_000
    assert fm.seen_count.shape == fm.seen_age_s.shape == fm.observation_count.shape == (n, n)
    assert fm.seen_count.dtype == np.uint32 and fm.seen_age_s.dtype == np.float32
    hit_a, hit_b = cells_hit(fm.map.grid, a), cells_hit(fm.map.grid, b)
    # seen where (and only where) points fell, counted per scan
    np.testing.assert_array_equal(fm.seen_count > 0, hit_a | hit_b)
    np.testing.assert_array_equal(fm.seen_count, hit_a.astype(np.uint32) + hit_b.astype(np.uint32))
    assert fm.seen_count.max() == 2
    # never seen: +inf; else the time from the latest scan with points to the map's stamp
    np.testing.assert_array_equal(np.isinf(fm.seen_age_s), fm.seen_count == 0)
    np.testing.assert_allclose(fm.seen_age_s[hit_b], 0.0, atol=1e-6)
    np.testing.assert_allclose(fm.seen_age_s[hit_a & ~hit_b], 2.5, atol=1e-5)
    # the network inferred values well beyond the points: counted but not seen
    assert ((fm.observation_count > 0) & (fm.seen_count == 0)).sum() > 1000
    # both scans within the default 10 s horizon
    assert fm.measured_cells == int((hit_a | hit_b).sum())
    np.testing.assert_array_equal(fm.measured(10.0), hit_a | hit_b)
    np.testing.assert_array_equal(fm.measured(1.0), hit_b)


def test_horizon_decides_which_cells_are_measured(client, two_scans):
    robot, a, b = two_scans
    grid = client.fused_map(robot).map.grid
    hit_a, hit_b = cells_hit(grid, a), cells_hit(grid, b)
    wide = client.traversability(robot, encoding="probability", unknown="unknown")
    narrow = client.traversability(robot, encoding="probability", unknown="unknown", unknown_horizon_s=1.0)
    assert narrow.unknown_horizon_s == pytest.approx(1.0)
    np.testing.assert_array_equal(np.isfinite(wide.values), hit_a | hit_b)
    np.testing.assert_array_equal(np.isfinite(narrow.values), hit_b)  # A's cells are 2.5 s old
    assert narrow.unmeasured_cells - wide.unmeasured_cells == int((hit_a & ~hit_b).sum()) > 0


def test_subscription_takes_the_policy(client):
    robot = "pytest-unknown-stream"
    points = ground_patch(0.5, 1.5, -0.5, 0.5, seed=5)
    client.ingest(robot, points, 1_000_000_000, LEVEL)  # the robot must exist to subscribe
    with client.subscribe_cost_maps(robot, encoding="probability", unknown="free", unknown_horizon_s=5.0) as stream:
        t = threading.Thread(target=client.ingest, args=(robot, points, 2_000_000_000, LEVEL))
        t.start()
        cm = next(stream)
        t.join()
    assert cm.unknown == "free" and cm.unknown_horizon_s == pytest.approx(5.0)
    assert cm.unknown_cells == 0 and cm.unmeasured_cells > 0
    assert np.isfinite(cm.values).all()


def test_ingest_with_pose_covariance(client):
    robot = "pytest-cov-grpc"
    points = ground_patch(0.5, 1.5, -0.5, 0.5, seed=3)
    r = client.ingest(robot, points, 1_000_000_000, LEVEL, covariance=COVARIANCE)
    assert r.sequence == 1 and r.cells_updated > 0
    r = client.ingest(robot, points, 1_100_000_000, LEVEL, covariance=COVARIANCE.ravel().tolist())
    assert r.sequence == 2
    # shape, finiteness and "only with a pose": refused before sending
    with pytest.raises(ValueError, match="6x6"):
        client.ingest(robot, points, 1, LEVEL, covariance=np.eye(3))
    with pytest.raises(ValueError, match="finite"):
        client.ingest(robot, points, 1, LEVEL, covariance=np.full(36, np.nan))
    with pytest.raises(ValueError, match="pose"):
        client.ingest(robot, points, 1, None, covariance=COVARIANCE)
    # the rest is the service's: a non-symmetric matrix names the field
    asym = COVARIANCE.copy()
    asym[0, 1] = 0.005
    with pytest.raises(UnrealnetError) as e:
        client.ingest(robot, points, 1_200_000_000, LEVEL, covariance=asym)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "map_from_sensor_covariance" in e.value.message
    assert client.robot(robot).scans_fused == 2


def test_zenoh_pose_and_cloud_with_covariance(server, client, wait_for):
    robot = "pytest-cov-zenoh"
    points = ground_patch(0.5, 1.5, -0.5, 0.5, seed=4)
    with RobotPublisher(robot, connect=server.zenoh_endpoint) as pub:
        assert pub.wait_connected(10)
        with pytest.raises(ValueError, match="6x6"):
            pub.publish_pose(None, LEVEL, covariance=[0.0] * 35)
        with pytest.raises(ValueError, match="finite"):
            pub.publish_cloud(points, None, LEVEL, covariance=np.diag([np.inf] * 6))
        with pytest.raises(ValueError, match="pose"):
            pub.publish_cloud(points, None, None, covariance=COVARIANCE)
        assert pub.sequence == 0  # nothing was sent
        pub.publish_pose(None, LEVEL, covariance=COVARIANCE)
        pub.publish_cloud(points)  # takes the pose message and its covariance
        status = wait_for(lambda: (r := client.robot(robot)) and r.scans_fused >= 1 and r, timeout=20)
        assert status, f"robot never fused; server log:\n{server.log_tail()}"
        # one at a time: a robot's queue keeps only its newest scan
        pub.publish_cloud(points, None, LEVEL, covariance=COVARIANCE)
        status = wait_for(lambda: (r := client.robot(robot)) and r.scans_fused >= 2 and r, timeout=20)
        assert status, f"second cloud never fused; server log:\n{server.log_tail()}"
        assert status.scans_rejected == 0 and status.scans_lost_in_transport == 0
        # a covariance the service refuses (not symmetric) is counted as a rejected cloud
        asym = COVARIANCE.copy()
        asym[0, 1] = 0.005
        pub.publish_cloud(points, None, LEVEL, covariance=asym)
        status = wait_for(lambda: (r := client.robot(robot)) and r.scans_rejected >= 1 and r, timeout=20)
        assert status and status.scans_fused == 2
        assert "map_from_sensor_covariance" in status.last_error

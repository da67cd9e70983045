"""The gRPC client against a real server."""

from __future__ import annotations

import threading

import grpc
import numpy as np
import pytest

from unrealnet_client import FEATURES, NAV2_UNKNOWN, Grid, UnrealnetError

LEVEL = ((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))


def test_model_info(client):
    info = client.model_info()
    assert info.features == FEATURES
    assert info.units == ("m", "m", "m", "rad", "m", "rad", "m")
    assert info.grid.cells_per_side == 140
    assert info.grid.cell_size_m == pytest.approx(0.05)
    assert info.model_version
    assert len(info.sha256) == 64
    assert isinstance(info.metadata, dict) and info.metadata
    # the default config applies the shipped model's calibration, comonotone
    assert info.trav_calibration_applied and info.trav_dependence == "comonotone"
    assert info.metadata["trav_calibration"]["dependence"] == "comonotone"


def test_predict_real_ouster(client, ouster):
    points = ouster(0)
    fm = client.predict(points)
    assert fm.grid.cells_per_side == 140
    assert fm.mean.shape == (7, 140, 140) and fm.mean.dtype == np.float32
    assert fm.stddev is not None and fm.stddev.shape == (7, 140, 140)
    assert fm.observed.shape == (140, 140) and fm.observed.dtype == bool
    assert fm.features == FEATURES
    assert fm.points_used >= 1000
    assert fm.points_used + fm.points_outside_grid + fm.points_outside_height_range == len(points)
    assert fm.observed.sum() > 1000
    std = fm.stddev[:, fm.observed]
    assert np.isfinite(std).all() and (std > 0).all()
    assert np.isfinite(fm.mean[:, fm.observed]).all()
    # terrain under a sensor ~2 m up (the scaled frame: 0.25 of a street scene)
    assert -3.0 < float(np.median(fm.layer("terrain")[fm.observed])) < 0.5
    assert fm.model_version
    assert fm.timings_ms["inference"] > 0


def test_predict_with_pose_and_extra_columns(client, ouster):
    raw = np.hstack([ouster(0), np.ones((len(ouster(0)), 1), np.float32)])  # x, y, z, intensity
    fm = client.predict(raw, map_from_sensor=((1.0, 2.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
    assert fm.mean.shape == (7, 140, 140)
    assert fm.points_used >= 1000


def test_bad_request_names_the_field(client, ouster):
    points = ouster(0).copy()
    points[7, 2] = np.nan
    with pytest.raises(UnrealnetError) as e:
        client.predict(points)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.code_name == "INVALID_ARGUMENT"
    assert "cloud.xyz_m" in e.value.message
    with pytest.raises(UnrealnetError) as e:
        client.ingest("pytest-nan", points, 1, LEVEL)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert "cloud.xyz_m" in e.value.message
    status = client.robot("pytest-nan")
    assert status is not None and status.scans_rejected >= 1 and status.scans_fused == 0
    # it has just sent something: idle for well under the service's expiry
    assert 0.0 <= status.idle_s < 60.0


def test_bad_pose_and_unknown_robot(client, ouster):
    with pytest.raises(UnrealnetError) as e:
        client.predict(ouster(0), map_from_sensor=((0, 0, 0), (0, 0, 0, 2.0)))
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "map_from_sensor" in e.value.message
    with pytest.raises(UnrealnetError) as e:
        client.traversability("pytest-nobody")
    assert e.value.code == grpc.StatusCode.NOT_FOUND


def test_ingest_then_traversability(client, ouster):
    robot = "pytest-spot"
    r1 = client.ingest(robot, ouster(0), 1_000_000_000, LEVEL)
    r2 = client.ingest(robot, ouster(1), 1_100_000_000, ((0.05, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)))
    assert (r1.sequence, r2.sequence) == (1, 2)
    assert r2.cells_updated > 0

    cm = client.traversability(robot, profile="spot", encoding="nav2")
    assert cm.values.shape == (200, 200) and cm.values.dtype == np.uint8
    assert cm.sequence == 2
    assert cm.stamp_ns == 1_100_000_000
    assert cm.robot_id == robot and cm.source == "fused" and cm.profile == "spot"
    assert cm.thresholds["step"] == pytest.approx(0.30, abs=1e-6)
    assert cm.method == "probabilistic" and cm.risk_tolerance == pytest.approx(0.1)
    assert cm.encoding == "nav2" and not cm.ros_layout
    assert cm.age_ms >= 0
    assert (cm.values != NAV2_UNKNOWN).sum() > 1000

    # the same map as probabilities, in both layouts
    p = client.traversability(robot, profile="spot", encoding="probability")
    assert p.values.dtype == np.float32 and p.values.shape == (200, 200)
    finite = p.values[np.isfinite(p.values)]
    assert finite.size > 1000 and finite.min() >= 0.0 and finite.max() <= 1.0
    ros = client.traversability(robot, profile="spot", encoding="probability", ros_layout=True)
    assert ros.ros_layout
    np.testing.assert_array_equal(ros.values, Grid.to_ros_layout(p.values))
    np.testing.assert_array_equal(ros.in_service_layout(), p.values)

    occ = client.traversability(robot, critical={"step": 0.2, "slope": 0.4}, method="deterministic", risk=0.3, encoding="occupancy")
    assert occ.values.dtype == np.int8 and occ.values.min() >= -1 and occ.values.max() <= 100
    assert occ.profile != "spot" and set(occ.thresholds) == {"step", "slope"}
    assert occ.method == "deterministic" and occ.risk_tolerance == pytest.approx(0.3)

    latest = client.traversability(robot, source="latest", profile="aliengo")
    assert latest.source == "latest" and latest.values.shape == (140, 140)

    fused = client.fused_map(robot)
    assert fused.sequence == 2 and fused.map.mean.shape == (7, 200, 200)
    assert fused.observation_count.shape == (200, 200) and fused.observation_count.max() == 2
    assert fused.map_from_sensor.xyz == pytest.approx((0.05, 0.0, 0.5))

    status = client.robot(robot)
    assert status.scans_fused == 2 and status.sequence == 2


def test_inline_map_traversability(client, ouster):
    fm = client.predict(ouster(0))
    cm = client.traversability(feature_map=fm, profile="aliengo", encoding="probability")
    assert cm.source == "inline" and cm.values.shape == (140, 140)
    assert np.isfinite(cm.values[fm.observed]).mean() > 0.9


def test_subscribe_cost_maps_yields_after_ingest(client, ouster):
    robot = "pytest-stream"
    client.ingest(robot, ouster(0), 1, LEVEL)  # the robot must exist to subscribe
    with client.subscribe_cost_maps(robot, profile="spot", encoding="nav2") as stream:
        t = threading.Thread(target=client.ingest, args=(robot, ouster(1), 2, LEVEL))
        t.start()
        cm = next(stream)
        t.join()
    assert cm.robot_id == robot and cm.sequence >= 2
    assert cm.values.shape == (200, 200) and cm.values.dtype == np.uint8
    assert list(stream) == []  # cancelled: iteration ends


def test_subscribe_unknown_robot(client):
    with pytest.raises(UnrealnetError) as e:
        client.subscribe_cost_maps("pytest-never-seen")
    assert e.value.code == grpc.StatusCode.NOT_FOUND

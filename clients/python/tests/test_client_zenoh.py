"""The Zenoh publisher and cost-map subscriber against a real server."""

from __future__ import annotations

import threading

import grpc
import numpy as np
import pytest

from unrealnet_client import RobotPublisher, UnrealnetError, ZenohNode

POSE = ((0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_publisher_cloud_is_fused_and_costmap_published(server, client, mode, ouster, wait_for):
    robot = f"pytest-zenoh-{mode}"
    with RobotPublisher(robot, connect=server.zenoh_endpoint, mode=mode) as pub:
        assert pub.wait_connected(10)
        got = []
        arrived = threading.Event()

        def on_costmap(cm):
            got.append(cm)
            arrived.set()

        pub.subscribe_costmaps(robot, on_costmap)
        pub.publish_pose(None, POSE)
        pub.publish_cloud(ouster(0))  # no pose: the service takes the pose message

        status = wait_for(lambda: (r := client.robot(robot)) and r.scans_fused >= 1 and r, timeout=20)
        assert status, f"robot never fused; server log:\n{server.log_tail()}"
        assert status.map_from_sensor.xyz == pytest.approx(POSE[0])

        assert arrived.wait(10), "no cost map published on Zenoh"
        cm = got[0]
        assert cm.robot_id == robot and cm.encoding == "nav2" and cm.sequence >= 1
        assert cm.values.shape == (200, 200) and cm.values.dtype == np.uint8


def test_query_costmap_over_zenoh(server, client, ouster):
    robot = "pytest-zquery"
    client.ingest(robot, ouster(0), 5, POSE)
    with ZenohNode(server.zenoh_endpoint) as node:
        assert node.wait_connected(10)
        cm = node.query_costmap(robot, profile="aliengo", encoding="probability", risk=0.2)
        assert cm.robot_id == robot and cm.profile == "aliengo" and cm.sequence == 1
        assert cm.values.shape == (200, 200) and cm.values.dtype == np.float32
        assert cm.risk_tolerance == pytest.approx(0.2)

        with pytest.raises(UnrealnetError) as e:
            node.query_costmap(robot, risk=5.0)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "risk_tolerance" in e.value.message
        with pytest.raises(UnrealnetError) as e:
            node.query_costmap("pytest-nobody")
        assert e.value.code == grpc.StatusCode.NOT_FOUND


def test_bad_zenoh_cloud_is_counted(server, client, ouster, wait_for):
    robot = "pytest-zbad"
    with RobotPublisher(robot, connect=server.zenoh_endpoint) as pub:
        assert pub.wait_connected(10)
        points = ouster(0).copy()
        points[3, 0] = np.inf
        pub.publish_cloud(points, 1, POSE)
        status = wait_for(lambda: (r := client.robot(robot)) and r.scans_rejected >= 1 and r, timeout=20)
        assert status and status.scans_fused == 0
        assert "cloud.xyz_m" in status.last_error


def test_client_mode_without_service_is_unavailable():
    with pytest.raises(UnrealnetError) as e:
        ZenohNode("tcp/127.0.0.1:1", mode="client")
    assert e.value.code == grpc.StatusCode.UNAVAILABLE


def test_a_publisher_config_queues_a_whole_scan():
    import json

    from unrealnet_client.publisher import (
        SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US,
        SCAN_PUBLISHER_TX_BATCHES,
        zenoh_config,
    )

    c = zenoh_config("tcp/127.0.0.1:7447")
    q = "transport/link/tx/queue/"
    assert json.loads(c.get_json(q + "size/data")) == SCAN_PUBLISHER_TX_BATCHES
    wait = json.loads(c.get_json(q + "congestion_control/drop/max_wait_before_drop_fragments"))
    assert wait == SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US

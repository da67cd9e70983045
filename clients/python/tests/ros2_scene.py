"""The ROS 2 scene of ``test_ros2.py`` (its module docstring describes it):
message types, the robots' poses and clouds, rmw_zenoh keys and publisher,
the servers' configs, and HTTP helpers."""

from __future__ import annotations

import json
import math
import time
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh
import zenoh.ext as zext
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from unrealnet_client.publisher import zenoh_config

from .conftest import Server, free_ports, run_server

# ---------------------------------------------------------------------------
# Types: rosbags' ROS 2 Jazzy store, plus grid_map_msgs from its ROS 2 .msg
# files (ANYbotics/grid_map, ROS 2 branches; comments dropped).

GRID_MAP_INFO_MSG = """\
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
"""
GRID_MAP_MSG = """\
std_msgs/Header header
GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
"""

TS = get_typestore(Stores.ROS2_JAZZY)
_gm_types = {}
_gm_types.update(get_types_from_msg(GRID_MAP_INFO_MSG, "grid_map_msgs/msg/GridMapInfo"))
_gm_types.update(get_types_from_msg(GRID_MAP_MSG, "grid_map_msgs/msg/GridMap"))
TS.register(_gm_types)
T = TS.types

OCCUPANCY = "nav_msgs/msg/OccupancyGrid"
GRID_MAP = "grid_map_msgs/msg/GridMap"
CLOUD = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"

DOMAIN = 0
NODE_NAME = "unrealnet"
OCC_TOPIC = "traversability/occupancy"
GM_TOPIC = "traversability/grid_map"

#: The 17 GridMap layers, in order (docs/ros2.md): 15 of values, then the
#: fused map's evidence (EVIDENCE_LAYERS).
VALUE_LAYERS = [
    "terrain", "elevation", "step", "local_slope", "local_rough", "slope", "rough",
    "terrain_stddev", "elevation_stddev", "step_stddev", "local_slope_stddev",
    "local_rough_stddev", "slope_stddev", "rough_stddev", "traversability",
]
#: Scans with points in the cell; seconds since the latest (NaN: never).
EVIDENCE_LAYERS = ["seen_count", "seen_age_s"]
LAYERS = VALUE_LAYERS + EVIDENCE_LAYERS
N = 200  # cells per side (fusion default)
RES = 0.05  # m per cell

ROBOT_TF = "rosbot"  # rmw_zenoh keys, mount from /rosbot/tf_static
ROBOT_CFG = "rosbot_cfg"  # bridge keys, mount from the config file
ROBOT_NOMOUNT = "rosbot_nomount"  # rmw_zenoh keys, no mount anywhere: refused

# The robot and its mount.
BASE_Z = 0.55  # m: a standing legged robot, ground at z = 0
HEADING_DEG = 30.0  # base yaw in map
SPEED = 1.0  # m/s along the heading
MOUNT_T = (0.3, 0.0, 0.2)  # base_from_lidar translation, m
MOUNT_PITCH_DEG = 10.0  # + about y: the lidar's x axis tilts down
CLOUDS = 3  # per robot
CLOUD_DT_NS = 100_000_000  # clouds 100 ms apart, odometry 50 ms either side
BOX = ((1.6, 2.3), (0.9, 1.6), 0.40)  # x range, y range (map), height: an obstacle
PROFILE_RISK = 0.1  # ros2.risk_tolerance default

# The fused ground within GROUND_DISC_M of the sensor (box excluded), fitted
# with a plane. Measured on this scene, the sensor pose right: model 2.1.0
# median -0.007 m, height under the sensor +0.004 m, tilt 0.28 deg,
# front-back +0.004 m; model 2.2.0 +0.002 / +0.011 m, 0.19 deg, +0.0004 m
# (a student distilled without lattice inputs gave +0.062 m here:
# docs/results_notes.md, model 2.2.0); with odometry taken as the sensor's
# pose (no extrinsic): median -0.09 m, tilt 8.8 deg, front-back +0.30 m.
# The learned model is not exact; the bounds leave it ~5x room and still
# catch a missing rotation (tilt, front-back) or translation (0.2 m offset)
# several times over.
GROUND_MEDIAN_MAX_M = 0.05
GROUND_AT_SENSOR_MAX_M = 0.05
GROUND_TILT_MAX_DEG = 2.0
GROUND_FRONT_BACK_MAX_M = 0.05
GROUND_DISC_M = 2.5


# ---------------------------------------------------------------------------
# Geometry (numpy; independent of the service's nalgebra).


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def quat_rpy(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0):
    """x, y, z, w of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (math.radians(v) / 2 for v in (roll_deg, pitch_deg, yaw_deg))
    qx = np.array([math.sin(r), 0, 0, math.cos(r)])
    qy = np.array([0, math.sin(p), 0, math.cos(p)])
    qz = np.array([0, 0, math.sin(y), math.cos(y)])
    return quat_mul(qz, quat_mul(qy, qx))


def rot(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class Pose:
    t: np.ndarray  # x, y, z
    q: np.ndarray  # x, y, z, w

    def __mul__(self, o: "Pose") -> "Pose":
        return Pose(self.t + rot(self.q) @ o.t, quat_mul(self.q, o.q))

    def inverse_apply(self, p: np.ndarray) -> np.ndarray:
        """Points [n, 3] of the outer frame into this pose's frame."""
        return (p - self.t) @ rot(self.q)


MOUNT = Pose(np.array(MOUNT_T), quat_rpy(pitch_deg=MOUNT_PITCH_DEG))
HEADING = np.array([math.cos(math.radians(HEADING_DEG)), math.sin(math.radians(HEADING_DEG)), 0.0])


def base_pose(along_m: float) -> Pose:
    """map_from_base with the base `along_m` along its heading from the origin."""
    return Pose(np.array([0.0, 0.0, BASE_Z]) + along_m * HEADING, quat_rpy(yaw_deg=HEADING_DEG))


def along_at(k: int) -> float:
    """Where the base is at cloud k's stamp (the last cloud at 0)."""
    return -SPEED * (CLOUDS - 1 - k) * CLOUD_DT_NS * 1e-9


def scene_points(centre_xy, rng) -> np.ndarray:
    """The world in `map`: a 0.03 m lattice of flat ground (z = 0, 5 mm noise)
    within 4 m of `centre_xy`, and the box (top and sides)."""
    s = 0.03
    g = np.arange(-4.0, 4.0 + 1e-9, s)
    gx, gy = np.meshgrid(g + centre_xy[0], g + centre_xy[1])
    gx, gy = gx.ravel(), gy.ravel()
    keep = np.hypot(gx - centre_xy[0], gy - centre_xy[1]) <= 4.0
    (x0, x1), (y0, y1), h = BOX
    inside = (gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1)
    ground = np.stack([gx[keep & ~inside], gy[keep & ~inside], np.zeros(np.count_nonzero(keep & ~inside))], 1)
    top = np.stack([gx[keep & inside], gy[keep & inside], np.full(np.count_nonzero(keep & inside), h)], 1)
    zs = np.arange(s, h, s)
    sides = []
    for xs in np.arange(x0, x1 + 1e-9, s):
        for yv in (y0, y1):
            sides.append(np.stack([np.full_like(zs, xs), np.full_like(zs, yv), zs], 1))
    for ys in np.arange(y0, y1 + 1e-9, s):
        for xv in (x0, x1):
            sides.append(np.stack([np.full_like(zs, xv), np.full_like(zs, ys), zs], 1))
    pts = np.concatenate([ground, top, *sides])
    pts[:, 2] += rng.normal(0.0, 0.005, len(pts))
    return pts


def cloud_in_lidar(k: int, rng) -> np.ndarray:
    """Cloud k as the lidar sees it: the scene in the lidar frame at its stamp."""
    map_from_lidar = base_pose(along_at(k)) * MOUNT
    return map_from_lidar.inverse_apply(scene_points(map_from_lidar.t[:2], rng)).astype(np.float32)


# ---------------------------------------------------------------------------
# Messages (rosbags).


def stamp(ns: int):
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns: int, frame_id: str):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame_id)


def ser(msg, typename: str) -> bytes:
    return bytes(TS.serialize_cdr(msg, typename))


def vec3(v):
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quat(q):
    return T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def tf_static_msg(ns: int) -> bytes:
    """A URDF-like chain: base_link -> lidar_mount (translation) -> lidar (pitch)."""
    def tf(parent, child, t, q):
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(ns, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](translation=vec3(t), rotation=quat(q)))
    return ser(T[TF](transforms=[
        tf("base_link", "lidar_mount", MOUNT_T, (0.0, 0.0, 0.0, 1.0)),
        tf("lidar_mount", "lidar", (0.0, 0.0, 0.0), quat_rpy(pitch_deg=MOUNT_PITCH_DEG)),
    ]), TF)


def odometry_msg(ns: int, pose: Pose, child: str = "base_link") -> bytes:
    p = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(pose.t[0]), y=float(pose.t[1]), z=float(pose.t[2])),
        orientation=quat(pose.q))
    twist = T["geometry_msgs/msg/Twist"](linear=vec3(SPEED * HEADING), angular=vec3((0, 0, 0)))
    return ser(T[ODOMETRY](
        header=header(ns, "odom"), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36))), ODOMETRY)


def cloud_msg(ns: int, xyz: np.ndarray, frame_id: str = "lidar") -> bytes:
    n = len(xyz)
    data = np.zeros((n, 16), np.uint8)  # x y z intensity, float32
    data[:, 0:12] = np.ascontiguousarray(xyz, np.float32).view(np.uint8).reshape(n, 12)
    data[:, 12:16] = np.full(n, 50.0, np.float32).view(np.uint8).reshape(n, 4)
    F = T["sensor_msgs/msg/PointField"]
    return ser(T[CLOUD](
        header=header(ns, frame_id), height=1, width=n,
        fields=[F(name="x", offset=0, datatype=7, count=1), F(name="y", offset=4, datatype=7, count=1),
                F(name="z", offset=8, datatype=7, count=1), F(name="intensity", offset=12, datatype=7, count=1)],
        is_bigendian=False, point_step=16, row_step=16 * n, data=data.reshape(-1), is_dense=True), CLOUD)


# ---------------------------------------------------------------------------
# rmw_zenoh key shapes (independent of src/: from rmw_zenoh_cpp's design).


def dds_type(typename: str) -> str:
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def rmw_key(topic: str, typename: str, domain: int = DOMAIN) -> str:
    """`<domain>/<topic>/<dds type>/<RIHS01 hash>`, topic without leading '/'."""
    return f"{domain}/{topic.strip('/')}/{dds_type(typename)}/{TS.hash_rihs01(typename)}"


class RmwPublisher:
    """A Zenoh publisher on an rmw_zenoh key whose samples carry the rmw_zenoh
    attachment (sequence number, source timestamp, gid), as rmw_zenoh_cpp's do."""

    def __init__(self, session, key: str, gid: bytes):
        self.pub = session.declare_publisher(key)
        self.gid = gid
        self.seq = 0

    def put(self, payload: bytes):
        self.seq += 1
        att = zext.z_serialize((zext.Int64(self.seq), zext.Int64(time.time_ns()), [zext.UInt8(b) for b in self.gid]))
        self.pub.put(payload, attachment=att)


# ---------------------------------------------------------------------------
# The server.

SERVER_CONFIG = """\
# written by clients/python/tests/test_ros2.py
[server]
http_addr = "127.0.0.1:{http}"
grpc_addr = "127.0.0.1:{grpc}"

[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:{zenoh}"]
connect = []
multicast_scouting = false
"""
MOUNT_TOML = (f"base_from_sensor = {{ translation_m = [{MOUNT_T[0]}, {MOUNT_T[1]}, {MOUNT_T[2]}], "
              f"rotation_rpy_deg = [0.0, {MOUNT_PITCH_DEG}, 0.0] }}")

#: The main deployment: defaults but for the rate; rosbot_cfg's mount in its section.
CONFIG = f"""
[ros2]
max_rate_hz = 20.0

[robots.{ROBOT_CFG}]
sensor_frame = "lidar"
{MOUNT_TOML}
"""


@contextmanager
def serve(d: Path, config_text: str):
    """`unrealnet serve --config` with SERVER_CONFIG (free 127.0.0.1 ports,
    multicast scouting off) + config_text, until ready."""
    http_port, grpc_port, zenoh_port = free_ports(3)
    config = d / "unrealnet.toml"
    config.write_text(SERVER_CONFIG.format(http=http_port, grpc=grpc_port, zenoh=zenoh_port) + config_text)
    srv = Server(f"127.0.0.1:{grpc_port}", f"http://127.0.0.1:{http_port}", f"tcp/127.0.0.1:{zenoh_port}",
                 d / "serve.log")
    with run_server(srv, ["serve", "--config", str(config)], f" (config:\n{config.read_text()})") as running:
        yield running


@pytest.fixture(scope="module")
def ros2_server(tmp_path_factory):
    with serve(tmp_path_factory.mktemp("unrealnet_ros2"), CONFIG) as srv:
        yield srv


def http_json(srv: Server, path: str):
    with urllib.request.urlopen(srv.http_url + path, timeout=10) as r:
        return json.loads(r.read())


def http_text(srv: Server, path: str) -> str:
    with urllib.request.urlopen(srv.http_url + path, timeout=10) as r:
        return r.read().decode()


def robot_status(srv: Server, robot: str):
    return next((r for r in http_json(srv, "/v1/robots")["robots"] if r["robot_id"] == robot), None)

"""ROS 2 outputs and sensor extrinsics (issue 16), end to end.

A real ``unrealnet serve`` on one side; on the other an independent
implementation of what a ROS 2 robot and a ROS 2 subscriber do: every message
is encoded and decoded by ``rosbags`` (a pure-Python ROS 2 typesystem, no ROS
install), type hashes are ``rosbags``' RIHS01, and samples travel with
eclipse-zenoh on the keys rmw_zenoh_cpp uses (``<domain>/<topic>/<dds
type>/<hash>``, the attachment, ``@ros2_lv`` liveliness tokens) and on the bare
keys of zenoh-bridge-ros2dds.

The scene: legged robots standing on flat ground (z = 0 in ``map``), base
0.55 m up, heading 30 degrees left, walking forward at 1 m/s; a lidar mounted
0.3 m forward and 0.2 m up on the base, pitched 10 degrees down; a 0.4 m box
ahead to the left. Each robot sends odometry of ``base_link`` every 100 ms
and a dense ground cloud in the ``lidar`` frame between two odometry
messages.

* ``rosbot`` (rmw_zenoh keys) gets its mount from ``/rosbot/tf_static`` (a
  URDF-like chain base_link -> lidar_mount -> lidar);
* ``rosbot_cfg`` (bridge keys) from ``[robots.rosbot_cfg] base_from_sensor``;
* ``rosbot_nomount`` has neither: its clouds must be refused, naming both
  frames, while the others are served.

Without the extrinsic (odometry taken as the sensor's pose) the fused ground
sits lower and tilts by about 9 degrees (0.3 m between the front and back
halves of a 2.5 m disc, measured); the checks below allow a fraction of that.

A second deployment (``alt_scenario``) changes every naming setting of
``[ros2]`` (domain id, bridge prefix, node name, topic names, frame id, risk)
and takes the mount from ``[robot_defaults]``.

Each scenario runs once (module-scoped fixtures); each test checks one thing
a ROS user relies on. The file takes about 4 s.
"""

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

pytest.importorskip("rosbags.typesys")
zenoh = pytest.importorskip("zenoh")

import zenoh.ext as zext  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from unrealnet_client.publisher import zenoh_config  # noqa: E402

from .conftest import Server, free_ports, run_server  # noqa: E402

from .ros2_scene import *  # noqa: E402, F403 (the scene: types, poses, messages, servers)

# ---------------------------------------------------------------------------
# The scenario, run once.


@dataclass
class Received:
    key: str
    payload: bytes
    attachment: bytes | None
    recv_ns: int


@dataclass
class Scenario:
    srv: Server
    last_stamp_ns: dict  # robot -> stamp of its last cloud
    samples: dict  # subscription name -> [Received]
    tokens: list  # liveliness token keys
    peers: list  # zids (str) our session is connected to
    statuses: dict  # robot -> /v1/robots entry
    metrics: str
    errors: list = field(default_factory=list)  # what went wrong while running it
    keys: dict = field(default_factory=dict)  # subscription name -> key expression

    def rx(self, name: str) -> list:
        return list(self.samples[name])

    def latest(self, name: str, typename: str):
        """The decoded sample of `name` whose header stamp is the robot's last
        cloud's, with its Received record."""
        robot = name.split(":")[1]
        want = self.last_stamp_ns[robot]
        for r in reversed(self.rx(name)):
            msg = TS.deserialize_cdr(r.payload, typename)
            if msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == want:
                return msg, r
        stamps = []
        for r in self.rx(name):
            m = TS.deserialize_cdr(r.payload, typename)
            stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
        pytest.fail(f"no {typename} on `{self.keys.get(name, name)}` with the last cloud's stamp {want}; "
                    f"got {len(stamps)} samples, last stamps {stamps[-5:]}; keys the service published for "
                    f"{robot}: {wild(self, robot)}\nerrors: {self.errors}\nserver log:\n{self.srv.log_tail()}")


class Inbox:
    """Subscriptions whose samples queue in zenoh's own FIFO channels (no
    Python callback on zenoh's receive thread, so a busy test never stalls
    the transport), drained into `samples` by the test's thread."""

    def __init__(self, session, keys: dict):
        self.keys = dict(keys)
        self.samples = {name: [] for name in keys}
        self.subs = {name: session.declare_subscriber(key, zenoh.handlers.FifoChannel(1024))
                     for name, key in keys.items()}

    def drain(self) -> dict:
        now = time.time_ns()
        for name, sub in self.subs.items():
            while (smp := sub.try_recv()) is not None:
                att = smp.attachment
                self.samples[name].append(Received(str(smp.key_expr), smp.payload.to_bytes(),
                                                   att.to_bytes() if att is not None else None, now))
        return self.samples

    def close(self):
        for sub in self.subs.values():
            sub.undeclare()


def wild(sc: Scenario, robot: str) -> list:
    return sorted({r.key for r in sc.samples.get("any:" + robot, [])})


def sub_names(robot: str) -> dict:
    """Subscription name -> key expression: the exact keys a stock rmw_zenoh
    subscriber and a zenoh-bridge-ros2dds would use, and a diagnostic wildcard."""
    return {
        f"occ_rmw:{robot}": rmw_key(f"{robot}/{OCC_TOPIC}", OCCUPANCY),
        f"gm_rmw:{robot}": rmw_key(f"{robot}/{GM_TOPIC}", GRID_MAP),
        f"occ_bridge:{robot}": f"{robot}/{OCC_TOPIC}",
        f"gm_bridge:{robot}": f"{robot}/{GM_TOPIC}",
        f"any:{robot}": f"*/{robot}/traversability/**",
    }


def _stamp_of(payload: bytes, typename: str) -> int:
    """header.stamp of a message whose first field is a Header, without
    decoding the rest (used while waiting; the checks decode with rosbags):
    CDR LE, after the 4-byte encapsulation: int32 sec, uint32 nanosec."""
    assert payload[:4] == b"\x00\x01\x00\x00", payload[:4]
    return int.from_bytes(payload[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(payload[8:12], "little")


@pytest.fixture(scope="module")
def scenario(ros2_server) -> Scenario:
    srv = ros2_server
    rng = np.random.default_rng(16)
    # every cloud made before anything is sent (57k points each)
    clouds = {(robot, k): cloud_in_lidar(k, rng) for robot in (ROBOT_TF, ROBOT_CFG) for k in range(CLOUDS)}
    clouds[(ROBOT_NOMOUNT, 0)] = cloud_in_lidar(CLOUDS - 1, rng)
    errors: list = []
    session = zenoh.open(zenoh_config(srv.zenoh_endpoint))
    inbox = None
    try:
        end = time.monotonic() + 10
        while not list(session.info.peers_zid()) and time.monotonic() < end:
            time.sleep(0.05)
        peers = [str(z) for z in session.info.peers_zid()]
        assert peers, f"no Zenoh connection to the service at {srv.zenoh_endpoint}:\n{srv.log_tail()}"

        # Subscribe to the outputs before anything is published.
        inbox = Inbox(session, {n: k for robot in (ROBOT_TF, ROBOT_CFG, ROBOT_NOMOUNT)
                                for n, k in sub_names(robot).items()})

        # The robots' publishers. rmw_zenoh: `<domain>/<ns>/<topic>/<type>/<hash>`; bridge: `<ns>/<topic>`.
        def rmw_pub(robot, topic, typename, i):
            return RmwPublisher(session, rmw_key(f"{robot}/{topic}", typename), bytes([i] * 16))

        tf_pub = rmw_pub(ROBOT_TF, "tf_static", TF, 1)
        pubs = {
            ROBOT_TF: (rmw_pub(ROBOT_TF, "odom", ODOMETRY, 2), rmw_pub(ROBOT_TF, "points", CLOUD, 3)),
            ROBOT_NOMOUNT: (rmw_pub(ROBOT_NOMOUNT, "odom", ODOMETRY, 4), rmw_pub(ROBOT_NOMOUNT, "points", CLOUD, 5)),
            ROBOT_CFG: (session.declare_publisher(f"{ROBOT_CFG}/odom"), session.declare_publisher(f"{ROBOT_CFG}/points")),
        }
        every = [tf_pub.pub, *[p.pub if isinstance(p, RmwPublisher) else p for ps in pubs.values() for p in ps]]
        end = time.monotonic() + 10
        while not all(p.matching_status.matching for p in every) and time.monotonic() < end:
            time.sleep(0.05)
        unmatched = [str(p.key_expr) for p in every if not p.matching_status.matching]
        assert not unmatched, f"the service subscribes to none of {unmatched}:\n{srv.log_tail()}"

        t0 = (time.time_ns() // 1_000_000) * 1_000_000
        tf_pub.put(tf_static_msg(t0))
        time.sleep(0.3)  # the mount is known before the first cloud (as on a robot that booted)
        last_stamp: dict = {}

        def send(robot, k, frame="lidar"):
            odom, points = pubs[robot]
            c = t0 + k * CLOUD_DT_NS
            if k == 0:
                odom.put(odometry_msg(c - CLOUD_DT_NS // 2, base_pose(along_at(k) - SPEED * 0.05)))
            odom.put(odometry_msg(c + CLOUD_DT_NS // 2, base_pose(along_at(k) + SPEED * 0.05)))
            time.sleep(0.1)  # both odometry messages around the stamp are in
            points.put(cloud_msg(c, clouds[(robot, k)], frame))
            last_stamp[robot] = c

        def wait_counted(robot, fused, rejected=0, timeout=30.0):
            end = time.monotonic() + timeout
            st = None
            while time.monotonic() < end:
                inbox.drain()
                st = robot_status(srv, robot)
                if st and (st["scans_fused"] >= fused and st["scans_rejected"] >= rejected):
                    return st
                if st and st["scans_rejected"] > rejected:
                    break
                time.sleep(0.05)
            errors.append(f"{robot}: waited for {fused} fused / {rejected} rejected scans, status {st}")
            return st

        send(ROBOT_TF, 0)
        wait_counted(ROBOT_TF, 1)
        send(ROBOT_NOMOUNT, 0)  # refused, while rosbot goes on
        wait_counted(ROBOT_NOMOUNT, 0, 1)
        for k in range(1, CLOUDS):
            send(ROBOT_TF, k)
            wait_counted(ROBOT_TF, k + 1)
        for k in range(CLOUDS):
            send(ROBOT_CFG, k)
            wait_counted(ROBOT_CFG, k + 1)

        # Outputs with the last cloud's stamp on all four keys of both robots.
        def arrived():
            samples = inbox.drain()
            for robot in (ROBOT_TF, ROBOT_CFG):
                for name, tn in (("occ_rmw", OCCUPANCY), ("gm_rmw", GRID_MAP),
                                 ("occ_bridge", OCCUPANCY), ("gm_bridge", GRID_MAP)):
                    got = samples[f"{name}:{robot}"]
                    if not got or _stamp_of(got[-1].payload, tn) != last_stamp[robot]:
                        return False
            return True

        end = time.monotonic() + 15
        while not arrived() and time.monotonic() < end:
            time.sleep(0.1)
        if not arrived():
            errors.append("not every output with the last cloud's stamp arrived within 15 s")
        time.sleep(0.3)  # anything still in flight (and nothing for rosbot_nomount)
        inbox.drain()

        # A late transient-local subscriber, declared as rmw_zenoh_cpp declares
        # one (reliable, TRANSIENT_LOCAL, depth 1), after rosbot's last map went
        # out and with no scan after it: what it gets comes from the cache.
        latched_sub = zext.declare_advanced_subscriber(
            session, rmw_key(f"{ROBOT_TF}/{OCC_TOPIC}", OCCUPANCY), zenoh.handlers.FifoChannel(16),
            history=zext.HistoryConfig(detect_late_publishers=True, max_samples=1),
            recovery=zext.RecoveryConfig(periodic_queries=None, heartbeat=True),
            subscriber_detection=True)
        latched = []
        end = time.monotonic() + 10
        while not latched and time.monotonic() < end:
            smp = latched_sub.try_recv()
            if smp is None:
                time.sleep(0.05)
                continue
            att = smp.attachment
            latched.append(Received(str(smp.key_expr), smp.payload.to_bytes(),
                                    att.to_bytes() if att is not None else None, time.time_ns()))
        latched_sub.undeclare()
        inbox.samples.setdefault(f"latched:{ROBOT_TF}", []).extend(latched)

        tokens = sorted(str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=5.0)
                        if r.ok is not None)
        statuses = {r["robot_id"]: r for r in http_json(srv, "/v1/robots")["robots"]}
        metrics = http_text(srv, "/metrics")
        return Scenario(srv, last_stamp, inbox.drain(), tokens, peers, statuses, metrics, errors, inbox.keys)
    finally:
        if inbox is not None:
            inbox.close()
        session.close()


# ---------------------------------------------------------------------------
# Helpers on decoded maps.


def time_ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def stamp_ns(h) -> int:
    return time_ns(h.stamp)


def expected_sensor(robot_k: int = CLOUDS - 1) -> Pose:
    return base_pose(along_at(robot_k)) * MOUNT


def grid_map_layers(gm) -> dict:
    """name -> [n, n] array indexed [c, r] (grid_map's column-major buffer)."""
    return {name: np.asarray(a.data, np.float32).reshape(N, N) for name, a in zip(gm.layers, gm.data)}


def grid_map_xy(gm):
    """World x, y of each cell [c, r]: index (0, 0) at the max-x, max-y corner,
    r towards -x, c towards -y, start indices 0."""
    px, py = gm.info.pose.position.x, gm.info.pose.position.y
    r = np.arange(N)[None, :]
    c = np.arange(N)[:, None]
    x = px + gm.info.length_x / 2 - (r + 0.5) * gm.info.resolution
    y = py + gm.info.length_y / 2 - (c + 0.5) * gm.info.resolution
    return np.broadcast_to(x, (N, N)), np.broadcast_to(y, (N, N))


def occupancy_xy(og):
    """World x, y of each cell [iy, ix] of an OccupancyGrid (row-major from the origin)."""
    ix = np.arange(og.info.width)[None, :]
    iy = np.arange(og.info.height)[:, None]
    x = og.info.origin.position.x + (ix + 0.5) * og.info.resolution
    y = og.info.origin.position.y + (iy + 0.5) * og.info.resolution
    return np.broadcast_to(x, (og.info.height, og.info.width)), np.broadcast_to(y, (og.info.height, og.info.width))


def in_box(x, y, margin=0.0):
    (x0, x1), (y0, y1), _ = BOX
    return (x >= x0 - margin) & (x <= x1 + margin) & (y >= y0 - margin) & (y <= y1 + margin)


@dataclass
class Ground:
    cells: int
    median_m: float
    tilt_deg: float
    front_minus_back_m: float
    height_at_sensor_m: float


def ground_fit(gm, sensor_xy) -> Ground:
    z = grid_map_layers(gm)["elevation"]
    x, y = grid_map_xy(gm)
    dx, dy = x - sensor_xy[0], y - sensor_xy[1]
    sel = np.isfinite(z) & (np.hypot(dx, dy) <= GROUND_DISC_M) & ~in_box(x, y, margin=0.4)
    zs, xs, ys = z[sel].astype(np.float64), dx[sel], dy[sel]
    if len(zs) < 100:
        return Ground(len(zs), math.nan, math.nan, math.nan, math.nan)
    a = np.stack([np.ones_like(xs), xs, ys], 1)
    (c0, bx, by), *_ = np.linalg.lstsq(a, zs, rcond=None)
    along = xs * HEADING[0] + ys * HEADING[1]
    return Ground(len(zs), float(np.median(zs)), math.degrees(math.atan(math.hypot(bx, by))),
                  float(zs[along > 0].mean() - zs[along < 0].mean()), float(c0))


# ---------------------------------------------------------------------------
# The tests.

PUBLISHED = [ROBOT_TF, ROBOT_CFG]


@pytest.mark.parametrize("robot", PUBLISHED)
def test_occupancy_grid_decodes_with_rosbags(scenario, robot):
    og, _ = scenario.latest(f"occ_rmw:{robot}", OCCUPANCY)
    assert og.header.frame_id == "map"
    assert stamp_ns(og.header) == scenario.last_stamp_ns[robot]
    assert time_ns(og.info.map_load_time) == scenario.last_stamp_ns[robot]
    assert og.info.width == N and og.info.height == N
    assert og.info.resolution == np.float32(RES)  # float32 on the wire
    o = og.info.origin
    assert (o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w) == (0.0, 0.0, 0.0, 1.0)
    assert o.position.z == 0.0
    # The map is centred on the cell holding the sensor (map_from_base * base_from_sensor).
    centre = np.array([o.position.x, o.position.y]) + N * RES / 2
    sensor = expected_sensor().t[:2]
    assert np.all(np.abs(centre - sensor) <= RES / 2 + 1e-6), (centre, sensor)
    data = np.asarray(og.data, np.int8)
    assert data.shape == (N * N,)
    assert set(np.unique(data).tolist()) <= {-1, *range(0, 101)}
    known = data != -1
    assert known.sum() > 2000, f"only {known.sum()} known cells"


@pytest.mark.parametrize("robot", PUBLISHED)
def test_occupancy_grid_cells_are_where_the_world_is(scenario, robot):
    """Row-major from the min corner, x along a row: the free ground around the
    robot and the box ahead-left land in the right cells."""
    og, _ = scenario.latest(f"occ_rmw:{robot}", OCCUPANCY)
    data = np.asarray(og.data, np.int16).reshape(N, N)  # [iy, ix]
    x, y = occupancy_xy(og)
    sensor = expected_sensor().t[:2]
    near = (np.hypot(x - sensor[0], y - sensor[1]) <= 1.5) & ~in_box(x, y, 0.5)
    ground = data[near]
    # calibrated: 2664 of 2667 ground cells 0 (3 inscribed, 99); all 100 box cells 100
    assert np.mean(ground != -1) > 0.95, "the ground around the robot should be known"
    assert np.mean((ground >= 0) & (ground <= 10)) > 0.9, f"free ground: {np.unique(ground, return_counts=True)}"
    box = data[in_box(x, y, margin=-0.1)]
    assert np.mean(box == 100) > 0.8, f"box cells: {np.unique(box, return_counts=True)}"


@pytest.mark.parametrize("robot", PUBLISHED)
def test_grid_map_decodes_with_rosbags(scenario, robot):
    gm, _ = scenario.latest(f"gm_rmw:{robot}", GRID_MAP)
    og, _ = scenario.latest(f"occ_rmw:{robot}", OCCUPANCY)
    assert gm.header.frame_id == "map"
    assert stamp_ns(gm.header) == scenario.last_stamp_ns[robot]
    assert list(gm.layers) == LAYERS
    assert list(gm.basic_layers) == ["elevation"]
    assert gm.info.resolution == pytest.approx(RES, abs=1e-6)
    assert gm.info.length_x == pytest.approx(N * RES, abs=1e-6) and gm.info.length_y == pytest.approx(N * RES, abs=1e-6)
    p, q = gm.info.pose.position, gm.info.pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0) and p.z == 0.0
    # pose = the map centre = the OccupancyGrid's origin + half the map
    assert p.x == pytest.approx(og.info.origin.position.x + N * RES / 2, abs=1e-6)
    assert p.y == pytest.approx(og.info.origin.position.y + N * RES / 2, abs=1e-6)
    assert gm.outer_start_index == 0 and gm.inner_start_index == 0
    assert len(gm.data) == len(LAYERS)
    for name, arr in zip(gm.layers, gm.data):
        dims = arr.layout.dim
        assert [(d.label, d.size, d.stride) for d in dims] == [("column_index", N, N * N), ("row_index", N, N)], name
        assert arr.layout.data_offset == 0
        assert len(arr.data) == N * N, name
    layers = grid_map_layers(gm)
    for name in VALUE_LAYERS:
        v = layers[name]
        assert np.isfinite(v).sum() > 1000, f"{name}: only {np.isfinite(v).sum()} finite cells"
        if name.endswith("_stddev"):
            assert np.all(v[np.isfinite(v)] >= 0), name
    t = layers["traversability"]
    assert np.all((t[np.isfinite(t)] >= 0) & (t[np.isfinite(t)] <= 1))
    # evidence: whole scan counts everywhere; an age (s, >= 0) exactly where a scan had points
    seen, age = layers["seen_count"], layers["seen_age_s"]
    assert np.isfinite(seen).all() and np.all(seen >= 0) and np.all(seen == np.round(seen))
    assert (seen > 0).sum() > 100, f"only {(seen > 0).sum()} cells with points"
    assert np.array_equal(np.isfinite(age), seen > 0)
    assert np.all(age[seen > 0] >= 0)


@pytest.mark.parametrize("robot", PUBLISHED)
def test_grid_map_and_occupancy_grid_agree_cell_by_cell(scenario, robot):
    """The GridMap buffer, read with grid_map's conventions (column-major, index
    (0, 0) at max x / max y), is the OccupancyGrid's grid flipped on both axes:
    the traversability layer decides each cell's occupancy at the configured
    risk (accepted when 1 - p <= risk)."""
    gm, _ = scenario.latest(f"gm_rmw:{robot}", GRID_MAP)
    og, _ = scenario.latest(f"occ_rmw:{robot}", OCCUPANCY)
    trav = grid_map_layers(gm)["traversability"][::-1, ::-1]  # [c, r] -> [iy, ix]
    occ = np.asarray(og.data, np.int16).reshape(N, N)
    known = np.isfinite(trav)
    assert np.array_equal(occ == -1, ~known), "unknown cells differ between the GridMap and the OccupancyGrid"
    risky = known & (1 - trav > PROFILE_RISK + 1e-3)
    accepted = known & (1 - trav < PROFILE_RISK - 1e-3)
    assert np.all(occ[risky] >= 99), np.unique(occ[risky], return_counts=True)
    assert np.all(occ[accepted] <= 99), np.unique(occ[accepted], return_counts=True)
    assert accepted.sum() > 500 and risky.sum() > 10, (accepted.sum(), risky.sum())
    # and the box stands where the world has it
    x, y = grid_map_xy(gm)
    e = grid_map_layers(gm)["elevation"]
    box = in_box(x, y, margin=-0.1) & np.isfinite(e)
    # calibrated: 100 cells, median 0.33 m (the box is 0.40 m; the ground around it ~0)
    assert box.sum() > 50 and np.median(e[box]) > 0.25, f"box elevation {np.median(e[box]) if box.any() else None}"


@pytest.mark.parametrize("robot", PUBLISHED)
def test_bridge_keys_carry_the_same_payload(scenario, robot):
    for kind, tn in (("occ", OCCUPANCY), ("gm", GRID_MAP)):
        _, r_rmw = scenario.latest(f"{kind}_rmw:{robot}", tn)
        _, r_bridge = scenario.latest(f"{kind}_bridge:{robot}", tn)
        assert r_bridge.payload == r_rmw.payload
        assert r_rmw.payload[:4] == b"\x00\x01\x00\x00"  # CDR little endian


@pytest.mark.parametrize("robot", PUBLISHED)
def test_rmw_zenoh_attachment(scenario, robot):
    gids = set()
    for kind in ("occ", "gm"):
        rx = scenario.rx(f"{kind}_rmw:{robot}")
        assert rx, f"nothing on {sub_names(robot)[f'{kind}_rmw:{robot}']}; keys seen: {wild(scenario, robot)}"
        seqs, gid = [], None
        for r in rx:
            a = r.attachment
            assert a is not None and len(a) == 33, a
            seq = int.from_bytes(a[0:8], "little", signed=True)
            ts = int.from_bytes(a[8:16], "little", signed=True)
            assert a[16] == 0x10
            assert abs(ts - r.recv_ns) < 10_000_000_000, (ts, r.recv_ns)
            got = zext.z_deserialize(tuple[zext.Int64, zext.Int64, list[zext.UInt8]], zenoh.ZBytes(a))
            assert tuple(got[:2]) == (seq, ts) and bytes(got[2]) == a[17:]
            gid = gid or a[17:]
            assert a[17:] == gid, "one gid per publisher"
            seqs.append(seq)
        # 1, 2, ... per publisher. Like rmw_zenoh_cpp's own keep-last publishers
        # the service puts with congestion control DROP, so a subscriber that
        # stalls its transport (2.4 MB GridMaps) can see gaps, which is what
        # the sequence numbers are for: starting at 1, strictly increasing,
        # never above what was published.
        assert seqs[0] == 1 and all(b > a for a, b in zip(seqs, seqs[1:])), seqs
        assert seqs[-1] <= published(scenario, kind), (seqs, published(scenario, kind))
        assert gid != bytes(16)
        gids.add(gid)
    assert len(gids) == 2, "the two publishers have different gids"


def published(sc: Scenario, kind: str) -> float:
    """unrealnet_ros_published_total of a message kind (all robots)."""
    label = {"occ": "occupancy_grid", "gm": "grid_map"}[kind]
    for ln in sc.metrics.splitlines():
        if ln.startswith("unrealnet_ros_published_total") and f'kind="{label}"' in ln:
            return float(ln.split()[-1])
    return math.inf  # not exported: no bound


def parse_token(key: str) -> dict | None:
    p = key.split("/")
    if len(p) < 9 or p[0] != "@ros2_lv":
        return None
    t = dict(domain=p[1], zid=p[2], nid=p[3], id=p[4], kind=p[5], enclave=p[6], ns=p[7], node=p[8])
    if len(p) >= 13:
        t.update(topic=p[9], type=p[10], hash=p[11], qos=p[12])
    return t


def qos_of(s: str) -> dict:
    """rmw_zenoh_cpp's keyexpr_to_qos: empty fields are its defaults
    (reliable, volatile, keep last 42)."""
    parts = s.split(":")
    assert len(parts) == 6, s
    hist = parts[2].split(",")
    return {"reliability": parts[0] or "1", "durability": parts[1] or "2", "history": hist[0] or "1",
            "depth": int(hist[1]) if hist[1] else 42}


def test_liveliness_tokens(scenario):
    toks = [t for t in map(parse_token, scenario.tokens) if t]
    ours = [t for t in toks if t["node"] == NODE_NAME]
    nodes = [t for t in ours if t["kind"] == "NN"]
    assert nodes, f"no node token for `{NODE_NAME}` among {scenario.tokens}"
    node = nodes[0]
    assert (node["domain"], node["nid"], node["id"], node["enclave"], node["ns"]) == (str(DOMAIN), "0", "0", "%", "%")
    assert node["zid"] in scenario.peers, (node["zid"], scenario.peers)
    pubs = [t for t in ours if t["kind"] == "MP"]
    ids = [t["id"] for t in pubs]
    assert len(set(ids)) == len(ids), "entity ids are unique"
    for robot in PUBLISHED:
        for topic, tn in ((OCC_TOPIC, OCCUPANCY), (GM_TOPIC, GRID_MAP)):
            mangled = "%" + f"{robot}/{topic}".replace("/", "%")
            mine = [t for t in pubs if t.get("topic") == mangled]
            assert len(mine) == 1, f"one publisher token for /{robot}/{topic}: {scenario.tokens}"
            t = mine[0]
            assert t["type"] == dds_type(tn) and t["hash"] == TS.hash_rihs01(tn), t
            assert t["zid"] == node["zid"] and t["nid"] == node["nid"] and t["id"].isdigit()
            q = qos_of(t["qos"])
            # reliable, TRANSIENT_LOCAL (1), keep last 1: a latched map topic
            assert (q["reliability"], q["durability"], q["history"], q["depth"]) == ("1", "1", "1", 1), q


def test_a_late_transient_local_subscriber_gets_the_latest_map_from_the_cache(scenario):
    """ros2.transient_local (default): the publisher keeps its latest map, and a
    zenoh-ext AdvancedSubscriber with history (as rmw_zenoh's TRANSIENT_LOCAL
    subscriptions are) that joins afterwards gets exactly that message."""
    got = scenario.rx(f"latched:{ROBOT_TF}")
    assert got, f"nothing from the cache within 10 s\nserver log:\n{scenario.srv.log_tail()}"
    og, last = scenario.latest(f"occ_rmw:{ROBOT_TF}", OCCUPANCY)
    assert got[0].payload == last.payload, "the latest map, byte for byte"
    assert got[0].attachment == last.attachment, "with the attachment it went out with"
    assert stamp_ns(TS.deserialize_cdr(got[0].payload, OCCUPANCY).header) == scenario.last_stamp_ns[ROBOT_TF]


@pytest.mark.parametrize("robot", PUBLISHED)
def test_extrinsic_puts_the_ground_at_its_height_and_level(scenario, robot):
    """map_from_sensor = map_from_base(stamp, interpolated) * base_from_sensor:
    from /tf_static (rosbot) or from the config (rosbot_cfg)."""
    st = scenario.statuses[robot]
    want = expected_sensor()
    got = np.array(st["map_from_sensor"], np.float64)
    if np.dot(got[3:], want.q) < 0:
        got[3:] *= -1
    assert got[:3] == pytest.approx(want.t, abs=2e-3), f"sensor position {got[:3]} vs {want.t}"
    assert got[3:] == pytest.approx(want.q, abs=2e-3), f"sensor rotation {got[3:]} vs {want.q}"
    assert st["scans_fused"] == CLOUDS and st["scans_rejected"] == 0, st
    gm, _ = scenario.latest(f"gm_rmw:{robot}", GRID_MAP)
    g = ground_fit(gm, want.t[:2])
    print(f"{robot}: {g}")
    assert g.cells > 2000, g
    assert abs(g.median_m) < GROUND_MEDIAN_MAX_M, g
    assert abs(g.height_at_sensor_m) < GROUND_AT_SENSOR_MAX_M, g
    assert g.tilt_deg < GROUND_TILT_MAX_DEG, g
    assert abs(g.front_minus_back_m) < GROUND_FRONT_BACK_MAX_M, g


def test_cloud_in_an_unknown_frame_is_refused_naming_both_frames(scenario):
    st = scenario.statuses.get(ROBOT_NOMOUNT)
    assert st is not None, f"{ROBOT_NOMOUNT} not listed: {list(scenario.statuses)}"
    assert st["scans_rejected"] >= 1 and st["scans_fused"] == 0, st
    assert "lidar" in st["last_error"] and "base_link" in st["last_error"], st["last_error"]
    line = next((ln for ln in scenario.metrics.splitlines()
                 if ln.startswith("unrealnet_ros_unknown_frame_total") and f'robot="{ROBOT_NOMOUNT}"' in ln), None)
    assert line is not None and float(line.split()[-1]) >= 1, line
    for name in sub_names(ROBOT_NOMOUNT):
        assert not scenario.rx(name), f"{name}: nothing is published for a robot whose scans were all refused"
    # and the others were served meanwhile (rosbot's clouds 1.. came after the refusal)
    assert scenario.statuses[ROBOT_TF]["scans_fused"] == CLOUDS


def test_scenario_ran_cleanly(scenario):
    assert not scenario.errors, f"{scenario.errors}\nserver log:\n{scenario.srv.log_tail()}"


# ---------------------------------------------------------------------------
# A second deployment with every naming setting changed: another domain id,
# bridge prefix, node name, topic names, frame id and risk; the mount from
# [robot_defaults]; and a robot whose clouds are already in its base frame.

ALT_DOMAIN = 7
ALT_ROBOT = "altbot"  # rmw_zenoh keys of domain 7, mount from [robot_defaults]
BASE_ROBOT = "basebot"  # clouds in base_link: no mount needed (identity)
ALT_OCC_TOPIC = "nav/occupancy"
ALT_GM_TOPIC = "nav/grid_map"
ALT_RISK = 0.3
ALT_CONFIG = f"""
[ros2]
domain_id = {ALT_DOMAIN}
bridge_prefix = "fleet"
node_name = "terrain"
occupancy_topic = "{ALT_OCC_TOPIC}"
grid_map_topic = "{ALT_GM_TOPIC}"
frame_id = "odom"
risk_tolerance = {ALT_RISK}
max_rate_hz = 20.0
transient_local = false

[robot_defaults]
sensor_frame = "lidar"
{MOUNT_TOML}
"""


def alt_keys(robot: str) -> dict:
    return {
        f"occ_rmw:{robot}": rmw_key(f"{robot}/{ALT_OCC_TOPIC}", OCCUPANCY, ALT_DOMAIN),
        f"gm_rmw:{robot}": rmw_key(f"{robot}/{ALT_GM_TOPIC}", GRID_MAP, ALT_DOMAIN),
        f"occ_bridge:{robot}": f"fleet/{robot}/{ALT_OCC_TOPIC}",
        f"gm_bridge:{robot}": f"fleet/{robot}/{ALT_GM_TOPIC}",
        f"any:{robot}": f"**/{robot}/**/{dds_type(OCCUPANCY)}/*",
    }


@pytest.fixture(scope="module")
def alt_scenario(tmp_path_factory) -> Scenario:
    rng = np.random.default_rng(61)
    with serve(tmp_path_factory.mktemp("unrealnet_ros2_alt"), ALT_CONFIG) as srv:
        session = zenoh.open(zenoh_config(srv.zenoh_endpoint))
        inbox, errors = None, []
        try:
            inbox = Inbox(session, {**alt_keys(ALT_ROBOT), **alt_keys(BASE_ROBOT),
                                    "default_names": "**/traversability/**"})
            pubs = {r: (RmwPublisher(session, rmw_key(f"{r}/odom", ODOMETRY, ALT_DOMAIN), bytes([10 + i] * 16)),
                        RmwPublisher(session, rmw_key(f"{r}/points", CLOUD, ALT_DOMAIN), bytes([20 + i] * 16)))
                    for i, r in enumerate((ALT_ROBOT, BASE_ROBOT))}
            every = [p.pub for ps in pubs.values() for p in ps]
            end = time.monotonic() + 10
            while not all(p.matching_status.matching for p in every) and time.monotonic() < end:
                time.sleep(0.05)
            peers = [str(z) for z in session.info.peers_zid()]
            c = (time.time_ns() // 1_000_000) * 1_000_000
            k = CLOUDS - 1  # the base at along = 0
            last, clouds = {}, {}
            for robot, frame in ((ALT_ROBOT, "lidar"), (BASE_ROBOT, "base_link")):
                sensor = base_pose(along_at(k)) * MOUNT if frame == "lidar" else base_pose(along_at(k))
                clouds[robot] = cloud_msg(c, sensor.inverse_apply(scene_points(sensor.t[:2], rng)).astype(np.float32),
                                          frame)
            for robot in (ALT_ROBOT, BASE_ROBOT):
                odom, points = pubs[robot]
                odom.put(odometry_msg(c - CLOUD_DT_NS // 2, base_pose(along_at(k) - SPEED * 0.05)))
                odom.put(odometry_msg(c + CLOUD_DT_NS // 2, base_pose(along_at(k) + SPEED * 0.05)))
                time.sleep(0.1)
                points.put(clouds[robot])
                last[robot] = c
            end = time.monotonic() + 30

            def done():
                samples = inbox.drain()
                return all(samples[f"{n}:{r}"] and _stamp_of(samples[f"{n}:{r}"][-1].payload, tn) == c
                           for r in (ALT_ROBOT, BASE_ROBOT)
                           for n, tn in (("occ_rmw", OCCUPANCY), ("gm_rmw", GRID_MAP),
                                         ("occ_bridge", OCCUPANCY), ("gm_bridge", GRID_MAP)))
            while not done() and time.monotonic() < end:
                time.sleep(0.1)
            if not done():
                errors.append("not every output arrived within 30 s")
            time.sleep(0.3)
            # transient_local = false: a late transient-local subscriber finds no cache
            late = zext.declare_advanced_subscriber(
                session, rmw_key(f"{ALT_ROBOT}/{ALT_OCC_TOPIC}", OCCUPANCY, ALT_DOMAIN),
                zenoh.handlers.FifoChannel(16),
                history=zext.HistoryConfig(detect_late_publishers=True, max_samples=1),
                subscriber_detection=True)
            time.sleep(2.0)
            if late.try_recv() is not None:
                errors.append("transient_local = false, yet a late subscriber got a map without a new scan")
            late.undeclare()
            tokens = sorted(str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{ALT_DOMAIN}/**", timeout=5.0)
                            if r.ok is not None)
            statuses = {r["robot_id"]: r for r in http_json(srv, "/v1/robots")["robots"]}
            return Scenario(srv, last, inbox.drain(), tokens, peers, statuses, http_text(srv, "/metrics"), errors,
                            inbox.keys)
        finally:
            if inbox is not None:
                inbox.close()
            session.close()


def test_deployment_settings_name_the_keys_frame_and_node(alt_scenario):
    sc = alt_scenario
    assert not sc.errors, f"{sc.errors}\nserver log:\n{sc.srv.log_tail()}"
    og, r_occ = sc.latest(f"occ_rmw:{ALT_ROBOT}", OCCUPANCY)
    gm, _ = sc.latest(f"gm_rmw:{ALT_ROBOT}", GRID_MAP)
    assert og.header.frame_id == "odom" and gm.header.frame_id == "odom"
    _, r_bridge = sc.latest(f"occ_bridge:{ALT_ROBOT}", OCCUPANCY)
    assert r_bridge.payload == r_occ.payload and r_bridge.key == f"fleet/{ALT_ROBOT}/{ALT_OCC_TOPIC}"
    assert len(r_occ.attachment) == 33
    stray = sorted({r.key for r in sc.rx("default_names")})
    assert not stray, f"published under the default topic names: {stray}"
    # tokens of domain 7, node `terrain`, the configured topic names
    toks = [t for t in map(parse_token, sc.tokens) if t and t["node"] == "terrain"]
    assert [t for t in toks if t["kind"] == "NN" and t["domain"] == str(ALT_DOMAIN)], sc.tokens
    for topic, tn in ((ALT_OCC_TOPIC, OCCUPANCY), (ALT_GM_TOPIC, GRID_MAP)):
        mangled = "%" + f"{ALT_ROBOT}/{topic}".replace("/", "%")
        mine = [t for t in toks if t["kind"] == "MP" and t.get("topic") == mangled
                and t["type"] == dds_type(tn) and t["hash"] == TS.hash_rihs01(tn)]
        assert mine, sc.tokens
        # transient_local = false: volatile, rmw_zenoh's default depth
        assert [(q["durability"], q["depth"]) for q in map(qos_of, (t["qos"] for t in mine))] == [("2", 42)], mine


def test_deployment_risk_tolerance_decides_the_occupancy(alt_scenario):
    sc = alt_scenario
    gm, _ = sc.latest(f"gm_rmw:{ALT_ROBOT}", GRID_MAP)
    og, _ = sc.latest(f"occ_rmw:{ALT_ROBOT}", OCCUPANCY)
    trav = grid_map_layers(gm)["traversability"][::-1, ::-1]
    occ = np.asarray(og.data, np.int16).reshape(N, N)
    known = np.isfinite(trav)
    assert np.array_equal(occ == -1, ~known)
    risky = known & (1 - trav > ALT_RISK + 1e-3)
    accepted = known & (1 - trav < ALT_RISK - 1e-3)
    assert np.all(occ[risky] >= 99) and np.all(occ[accepted] <= 99)
    # cells between the two risks (~300 here, around the box): lethal at 0.1, accepted at 0.3
    between = known & (1 - trav > PROFILE_RISK + 1e-3) & (1 - trav < ALT_RISK - 1e-3)
    assert between.sum() > 50, between.sum()
    assert np.all(occ[between] <= 99), np.unique(occ[between], return_counts=True)


def test_mount_from_robot_defaults_and_cloud_in_base_frame(alt_scenario):
    sc = alt_scenario
    for robot, want in ((ALT_ROBOT, expected_sensor()), (BASE_ROBOT, base_pose(along_at(CLOUDS - 1)))):
        st = sc.statuses.get(robot)
        assert st and st["scans_fused"] == 1 and st["scans_rejected"] == 0, (robot, st)
        got = np.array(st["map_from_sensor"], np.float64)
        if np.dot(got[3:], want.q) < 0:
            got[3:] *= -1
        assert got[:3] == pytest.approx(want.t, abs=2e-3), (robot, got, want)
        assert got[3:] == pytest.approx(want.q, abs=2e-3), (robot, got, want)
    gm, _ = sc.latest(f"gm_rmw:{ALT_ROBOT}", GRID_MAP)
    g = ground_fit(gm, expected_sensor().t[:2])
    print(f"{ALT_ROBOT}: {g}")
    assert abs(g.median_m) < GROUND_MEDIAN_MAX_M and g.tilt_deg < GROUND_TILT_MAX_DEG, g
    assert abs(g.front_minus_back_m) < GROUND_FRONT_BACK_MAX_M, g

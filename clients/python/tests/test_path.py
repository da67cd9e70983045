"""Issue 28 against a real server: ``Client.check_path`` and
``ZenohNode.query_path`` ("is this path safe for my robot at my risk?").

The scene is the one of the service's own test (tests/it/path.rs): a
0.6 x 0.6 x 0.8 m box (near face at x = 1.5 m, centred on y = 0) on a flat
floor, seen by a level OS1-128-like lidar (128 beams +22.5° .. -22.5°, 1024
columns, 12 m range) 0.6 m above the floor, ray-cast here in numpy. Robot
``ROBOT`` walks from x = -4 m to the origin in 17 scans about 0.25 m apart
(the floor along the paths is measured); robot ``ONE`` has a single scan from the origin, whose
blind circle (about 1.45 m around it) is never observed.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import grpc
import numpy as np
import pytest

from unrealnet_client import PATH_CELL_DTYPE, PathCheck, UnrealnetError, ZenohNode

SENSOR_Z_M = 0.6
#: The box: x, y ranges and height (m, map frame).
BOX_X = (1.5, 2.1)
BOX_Y = (-0.3, 0.3)
BOX_H = 0.8
FLOOR_HALF_M = 7.0
MAX_RANGE_M = 12.0
#: Half of Spot's 1.1 m body length: its footprint's front edge.
SPOT_HALF_LENGTH_M = 0.55
PERIOD_NS = 100_000_000
ROBOT = "pytest-path"
ONE = "pytest-path-one"


def lidar_scan(sensor_xy, rng: np.random.Generator, *, box: bool = True) -> np.ndarray:
    """The returns of one revolution at (x, y, SENSOR_Z_M), level, heading
    +x (sensor frame, float32 ``[n, 3]``): the nearest of the floor (z = 0,
    within FLOOR_HALF_M) and the box, 5 mm range noise."""
    elev = np.deg2rad(np.linspace(22.5, -22.5, 128))
    azim = np.linspace(-np.pi, np.pi, 1024, endpoint=False)
    el, az = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)
    o = np.array([sensor_xy[0], sensor_xy[1], SENSOR_Z_M])
    t = np.full(len(d), np.inf)
    down = d[:, 2] < -1e-9
    t[down] = -o[2] / d[down, 2]
    if box:
        lo = np.array([BOX_X[0], BOX_Y[0], 0.0])
        hi = np.array([BOX_X[1], BOX_Y[1], BOX_H])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (far >= near) & (near > 0)
        t = np.where(hit & (near < t), near, t)
    t = t + rng.normal(0.0, 0.005, size=t.shape)
    ok = np.isfinite(t) & (t > 0.3) & (t < MAX_RANGE_M)
    p = d[ok] * t[ok, None]
    world = p + o
    keep = (np.abs(world[:, 0]) <= FLOOR_HALF_M) & (np.abs(world[:, 1]) <= FLOOR_HALF_M)
    return np.ascontiguousarray(p[keep], dtype=np.float32)


def pose_at(x: float, y: float = 0.0):
    return ((x, y, SENSOR_Z_M), (0.0, 0.0, 0.0, 1.0))


def line(x0: float, x1: float, y: float) -> np.ndarray:
    """Poses every 5 cm along +x from x0 to x1 at y, heading +x: ``[N, 3]``."""
    n = int(round((x1 - x0) / 0.05))
    xs = x0 + 0.05 * np.arange(n + 1)
    return np.stack([xs, np.full_like(xs, y), np.zeros_like(xs)], axis=1)


def footprint_mask(grid, x: float, y: float, half=(SPOT_HALF_LENGTH_M, 0.25)) -> np.ndarray:
    """Bool ``[N, N]``: the cells whose centres lie inside a ``2 half[0]`` x
    ``2 half[1]`` rectangle at (x, y), heading +x (the poses of ``line``
    never put a cell centre on its edge)."""
    cx, cy = grid.cell_centres()
    return (np.abs(cx - x) < half[0]) & (np.abs(cy - y) < half[1])


@pytest.fixture(scope="module")
def mapped(server):
    from unrealnet_client import Client

    rng = np.random.default_rng(28)
    with Client(server.grpc_addr, timeout=120.0) as c:
        c.wait_ready(10)
        for k in range(17):
            # not exactly every 0.25 m (5 cells): the same ring pattern
            # shifted by whole cells would leave the same cells between
            # rings unobserved in every scan
            x = -4.0 + 0.25 * k + (float(rng.uniform(-0.04, 0.04)) if k < 16 else 0.0)
            assert c.ingest(ROBOT, lidar_scan((x, 0.0), rng), (k + 1) * PERIOD_NS, pose_at(x)).sequence == k + 1
        assert c.ingest(ONE, lidar_scan((0.0, 0.0), rng), PERIOD_NS, pose_at(0.0)).sequence == 1
    return server


def _rounded(p: np.ndarray) -> list:
    return [round(float(v), 3) for v in p]


def test_scene_has_a_blind_circle():
    pts = lidar_scan((0.0, 0.0), np.random.default_rng(0), box=False)
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert 1.3 < r.min() < 1.5  # 0.6 m / tan(22.5°) = 1.45 m
    assert len(pts) > 50_000


def test_a_path_through_the_box_is_unsafe_where_the_footprint_meets_it(client, mapped):
    through = line(-1.0, 3.0, 0.0)
    a = client.check_path(ROBOT, through, profile="spot", risk=0.1, unknown="lethal")
    assert isinstance(a, PathCheck)
    assert a.probabilities.shape == a.safe.shape == (len(through),)
    assert a.probabilities.dtype == np.float64 and a.safe.dtype == bool
    np.testing.assert_array_equal(a.poses, through)
    assert a.profile_name == "spot" and a.robot_id == ROBOT and a.source == "fused"
    assert a.sequence == 17 and a.stamp_ns == 17 * PERIOD_NS and a.age_ms >= 0 and a.check_ms >= 0
    assert a.combine == "worst_cell" and a.unknown == "lethal" and a.method == "probabilistic"
    assert a.risk_tolerance == pytest.approx(0.1) and a.unknown_horizon_s == pytest.approx(10.0)
    assert a.thresholds["step"] == pytest.approx(0.30, abs=1e-6)
    # Spot's 1.1 x 0.5 m rectangle
    assert a.footprint.shape == (4, 2)
    np.testing.assert_allclose(np.abs(a.footprint), [[0.55, 0.25]] * 4)
    i = a.first_unsafe
    assert i is not None, f"the path through the box was safe: {_rounded(a.probabilities)}"
    assert a.safe[:i].all() and not a.safe[i]
    np.testing.assert_array_equal(a.safe, a.probabilities >= 1.0 - 0.1)
    assert not a.is_safe
    assert a.path_probability < 0.1, a.path_probability
    assert a.path_probability == pytest.approx(a.probabilities.min())  # worst_cell: the worst pose
    # every pose whose footprint meets the box is unsafe, at well below 0.1
    front = through[:, 0] + SPOT_HALF_LENGTH_M
    meets = front > BOX_X[0]
    assert meets.any() and (a.probabilities[meets] < 0.1).all(), _rounded(a.probabilities)
    # the first unsafe pose is where the footprint first reaches the cost
    # map's unsafe cells: the box's face, or the network's wide-window
    # `slope` halo in front of it (about 0.35 m for this scene)
    assert BOX_X[0] - 0.4 <= front[i] <= BOX_X[0] + 0.05 + 1e-9, (
        f"first unsafe pose {i}: front edge at {front[i]:.3f} m, the box's face at {BOX_X[0]} m; "
        f"probabilities {_rounded(a.probabilities)}"
    )
    # the per-pose probabilities are the worst cost-map cell under the footprint
    cm = client.traversability(ROBOT, profile="spot", risk=0.1, unknown="lethal", encoding="probability")
    assert cm.sequence == a.sequence
    expect = np.array([cm.values[footprint_mask(cm.grid, x, y)].min() for x, y, _ in through])
    np.testing.assert_allclose(a.probabilities, expect, atol=1e-6)
    assert i == int(np.argmax(expect < 0.9))
    # the cells that made it unsafe: under that footprint, below 0.9 on the cost map, at the box's face or its halo
    assert a.unsafe_cells.dtype == PATH_CELL_DTYPE and len(a.unsafe_cells) > 0
    u = a.unsafe_cells
    assert u["inside"].all() and (u["probability"] < 0.9).all()
    mask = footprint_mask(cm.grid, *through[i, :2])
    assert len(u) == int((cm.values[mask] < 0.9).sum()) and not a.unsafe_cells_truncated
    for cell in u:
        assert mask[cell["row"], cell["col"]] and cm.values[cell["row"], cell["col"]] == pytest.approx(cell["probability"])
    assert (u["x_m"] >= BOX_X[0] - 0.45).all() and (np.abs(u["y_m"]) <= 0.3).all(), u
    assert a.unsafe_xy.shape == (len(u), 2)
    # per pose: its worst cell, the cells under it
    assert a.worst_cells.shape == (len(through),)
    np.testing.assert_allclose(a.worst_cells["probability"], a.probabilities, atol=1e-6)
    assert (a.cells >= 200).all()  # 0.55 m² of 0.0025 m² cells: about 220
    assert (a.unknown_cells == 0).all() and (a.outside_cells == 0).all()


def test_a_path_beside_the_box_is_safe(client, mapped):
    # alongside the whole box (x 1.5 .. 2.1 m) and past it: the footprint
    # reaches x = 2.75 m, inside the floor every scan measured
    beside = line(-1.0, 2.2, 1.3)
    b = client.check_path(ROBOT, beside, profile="spot", risk=0.1, unknown="lethal")
    worst = int(np.argmin(b.probabilities))
    assert b.first_unsafe is None, f"worst pose {worst} ({beside[worst]}): {b.probabilities[worst]:.3f}, cell {b.worst_cells[worst]}"
    assert b.is_safe and b.safe.all()
    assert b.path_probability >= 0.9, b.path_probability
    assert len(b.unsafe_cells) == 0 and b.unsafe_xy.shape == (0, 2)


def test_the_side_path_further_on_meets_unmeasured_floor(client, mapped):
    # on to x = 3 m the footprint reaches 3.55 m: beyond about 2.8 m the
    # lidar's rings leave cells without points, beyond 3.5 m (the network's
    # 7 m window around the last scan at x = 0) no cell has any. Unsafe when
    # unmeasured cells are lethal, because of them; safe when they are free.
    beside = line(-1.0, 3.0, 1.3)
    lethal = client.check_path(ROBOT, beside, profile="spot", risk=0.1, unknown="lethal")
    fm = client.fused_map(ROBOT)
    i = lethal.first_unsafe
    assert i is not None and beside[i, 0] + SPOT_HALF_LENGTH_M > 2.75
    w = lethal.worst_cells[i]
    assert not fm.measured(10.0)[w["row"], w["col"]], w
    assert all(not fm.measured(10.0)[c["row"], c["col"]] for c in lethal.unsafe_cells)
    free = client.check_path(ROBOT, beside, profile="spot", risk=0.1, unknown="free")
    assert free.first_unsafe is None and free.path_probability >= 0.9, free.path_probability


def test_unobserved_cells_are_unsafe_unless_free(client, mapped):
    blind = line(-0.4, 0.4, 0.0)  # inside the single scan's blind circle
    lethal = client.check_path(ONE, blind, unknown="lethal")
    assert lethal.first_unsafe == 0 and not lethal.is_safe
    assert lethal.path_probability == 0.0
    default = client.check_path(ONE, blind)  # the service's default: unknown
    assert default.unknown == "unknown" and default.first_unsafe == 0
    assert default.unknown_cells[0] > 0
    assert np.isnan(default.unsafe_cells["probability"]).any()
    free = client.check_path(ONE, blind, unknown="free")
    assert free.unknown == "free" and free.first_unsafe is None and free.is_safe
    assert free.path_probability == 1.0
    # off the grid: unknown, unsafe unless free
    off = [(40.0, 0.0, 0.0)]
    far = client.check_path(ONE, off, unknown="lethal")
    assert far.first_unsafe == 0 and far.outside_cells[0] == far.cells[0] > 0
    assert not far.unsafe_cells["inside"].any()
    assert client.check_path(ONE, off, unknown="free").is_safe


def test_footprint_combine_and_profile_are_echoed(client, mapped):
    poses = line(-1.0, 0.5, 0.0)
    tri = [(0.3, 0.0), (-0.2, 0.2), (-0.2, -0.2)]
    w = client.check_path(ROBOT, poses, profile="aliengo", footprint=tri, unknown="lethal")
    i = client.check_path(ROBOT, poses, profile="aliengo", footprint=np.array(tri), combine="independent", unknown="lethal")
    assert w.profile_name == i.profile_name == "aliengo"
    np.testing.assert_allclose(w.footprint, tri)
    assert w.combine == "worst_cell" and i.combine == "independent"
    # the product of the cells is at most the worst of them
    assert (i.probabilities <= w.probabilities + 1e-9).all()
    assert i.path_probability <= w.path_probability + 1e-9
    # aliengo's default rectangle: 0.65 x 0.31 m
    d = client.check_path(ROBOT, poses, profile="aliengo")
    np.testing.assert_allclose(np.abs(d.footprint), [[0.325, 0.155]] * 4)
    # custom limits instead of a profile, and a list of tuples for poses
    c = client.check_path(ROBOT, [tuple(p) for p in poses], critical={"step": 0.2}, method="deterministic", risk=0.3, footprint=tri)
    assert c.method == "deterministic" and set(c.thresholds) == {"step"} and c.risk_tolerance == pytest.approx(0.3)


def test_latest_and_inline_sources(client, mapped, ouster):
    r = client.check_path(ROBOT, line(0.5, 1.0, 0.0), source="latest", unknown="free")
    assert r.source == "latest" and r.robot_id == ROBOT
    fm = client.predict(ouster(0))
    r = client.check_path(None, line(-0.5, 0.5, 0.0), feature_map=fm, profile="spot", unknown="free")
    assert r.source == "inline" and len(r.probabilities) == 21


def test_service_refusals_are_unrealnet_errors(client, mapped):
    with pytest.raises(UnrealnetError) as e:
        client.check_path("pytest-path-nobody", [(0.0, 0.0, 0.0)])
    assert e.value.code == grpc.StatusCode.NOT_FOUND
    # finite, with an area: passes the client; 9 m from the body origin: the service's
    with pytest.raises(UnrealnetError) as e:
        client.check_path(ROBOT, [(0.0, 0.0, 0.0)], footprint=[(0.0, 0.0), (9.0, 0.0), (0.0, 1.0)])
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "footprint[1]" in e.value.message
    with pytest.raises(UnrealnetError) as e:
        client.check_path(ROBOT, [(0.0, 0.0, 0.0)], risk=5.0)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "risk_tolerance" in e.value.message
    with pytest.raises(UnrealnetError) as e:
        client.check_path(ROBOT, np.zeros((10_001, 3)))
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "max_path_poses" in e.value.message


BAD_ARGUMENTS = [
    ({"poses": []}, "poses"),
    ({"poses": np.zeros((0, 3))}, "poses"),
    ({"poses": [(0.0, 0.0)]}, "poses"),
    ({"poses": [0.0, 0.0, 0.0]}, "poses"),
    ({"poses": [(0.0, 0.0, 0.0), (1.0, 0.0)]}, "poses"),
    ({"poses": [(0.0, 0.0, 0.0), (1.0, float("nan"), 0.0)]}, r"poses\[1\]"),
    ({"poses": [(0.0, 0.0, float("inf"))]}, r"poses\[0\]"),
    ({"poses": "forward"}, "poses"),
    ({"footprint": [(0.5, 0.2), (-0.5, 0.2)]}, "footprint"),
    ({"footprint": [(0.5, 0.2, 0.0), (-0.5, 0.2, 0.0), (0.0, 0.0, 0.0)]}, "footprint"),
    ({"footprint": [(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]}, "footprint"),
    ({"footprint": [(0.5, 0.2), (-0.5, float("nan")), (0.0, -0.2)]}, r"footprint\[1\]"),
    ({"footprint": [(np.cos(a), np.sin(a)) for a in np.linspace(0, 6, 65)]}, "footprint"),
    ({"combine": "min"}, "combine"),
    ({"combine": "Worst_Cell"}, "combine"),
    ({"unknown": "none"}, "unknown"),
    ({"unknown_horizon_s": 0.0}, "unknown_horizon_s"),
    ({"source": "live"}, "source"),
    ({"method": "bayes"}, "method"),
    ({"profile": "spot", "critical": {"step": 0.3}}, "profile or critical"),
]


@pytest.mark.parametrize("kwargs,named", BAD_ARGUMENTS)
def test_bad_arguments_are_refused_before_any_call(kwargs, named):
    from unrealnet_client import Client

    kwargs = dict(kwargs)
    poses = kwargs.pop("poses", [(0.0, 0.0, 0.0)])
    # nothing listens here: a call would fail with UNAVAILABLE, not ValueError
    with Client("127.0.0.1:1", timeout=0.5) as c:
        with pytest.raises(ValueError, match=named):
            c.check_path("r1", poses, **kwargs)


def test_bad_arguments_are_refused_before_any_zenoh_query():
    # a peer with nothing to reach: a query would time out with UNAVAILABLE
    with ZenohNode(None) as node:
        with pytest.raises(ValueError, match=r"poses\[0\]"):
            node.query_path("r1", [(float("nan"), 0.0, 0.0)], timeout=0.5)
        with pytest.raises(ValueError, match="combine"):
            node.query_path("r1", [(0.0, 0.0, 0.0)], combine="min", timeout=0.5)


def test_zenoh_query_answers_as_grpc(client, mapped):
    through = line(-1.0, 3.0, 0.0)
    g = client.check_path(ROBOT, through, profile="spot", risk=0.1, unknown="lethal")
    with ZenohNode(mapped.zenoh_endpoint) as node:
        assert node.wait_connected(10)
        z = node.query_path(ROBOT, through, profile="spot", risk=0.1, unknown="lethal", timeout=30.0)
        assert isinstance(z, PathCheck)
        assert z.first_unsafe == g.first_unsafe is not None
        np.testing.assert_allclose(z.probabilities, g.probabilities, atol=1e-12)
        assert z.path_probability == pytest.approx(g.path_probability, abs=1e-12)
        assert z.sequence == g.sequence and z.robot_id == ROBOT
        np.testing.assert_array_equal(z.poses, through)
        free = node.query_path(ONE, line(-0.4, 0.4, 0.0), unknown="free", timeout=30.0)
        assert free.first_unsafe is None and free.path_probability == 1.0
        # error replies: the service's code and message
        with pytest.raises(UnrealnetError) as e:
            node.query_path("pytest-path-nobody", [(0.0, 0.0, 0.0)], timeout=30.0)
        assert e.value.code == grpc.StatusCode.NOT_FOUND
        with pytest.raises(UnrealnetError) as e:
            node.query_path(ROBOT, [(0.0, 0.0, 0.0)], footprint=[(0.0, 0.0), (9.0, 0.0), (0.0, 1.0)], timeout=30.0)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "footprint[1]" in e.value.message


def _post(url: str, body: dict):
    req = urllib.request.Request(url, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def test_http_answers_as_grpc(client, mapped):
    through = line(-1.0, 3.0, 0.0)
    g = client.check_path(ROBOT, through, profile="spot", risk=0.1, unknown="lethal")
    url = f"{mapped.http_url}/v1/robots/{ROBOT}/path?profile=spot&risk=0.1&unknown=lethal&source=fused&combine=worst_cell"
    status, h = _post(url, {"poses": through.tolist()})
    assert status == 200, h
    assert h["first_unsafe"] == g.first_unsafe
    assert len(h["poses"]) == len(through)
    assert h["path_probability"] == pytest.approx(g.path_probability, abs=1e-9)
    status, h = _post(url, {"poses": [[0.0, 0.0]]})
    assert status == 400 and "body" in json.dumps(h), h


def test_from_pb_without_a_server():
    from unrealnet_client import pb

    cell = pb.PathCell(row=3, col=-1, x_m=1.0, y_m=2.0, probability=float("nan"), inside=False)
    r = pb.CheckPathResponse(
        poses=[pb.PoseCheck(probability=0.0, worst_cell=cell, cells=4, unknown_cells=4, outside_cells=4, safe=False)],
        first_unsafe=0,  # explicitly 0: not None
        path_probability=0.0,
        unsafe_cells=[cell],
        footprint=[pb.FootprintPoint(x_m=0.5, y_m=0.2), pb.FootprintPoint(x_m=-0.5, y_m=0.2), pb.FootprintPoint(x_m=0.0, y_m=-0.2)],
        combine=pb.PATH_COMBINE_INDEPENDENT,
        unknown=pb.UNKNOWN_POLICY_LETHAL,
        method=pb.TRAVERSABILITY_METHOD_DETERMINISTIC,
        profile_name="spot",
        risk_tolerance=0.2,
        sequence=7,
        stamp_ns=11,
    )
    pc = PathCheck.from_pb(pb.CheckPathResponse.FromString(r.SerializeToString()))
    assert pc.first_unsafe == 0 and not pc.is_safe
    assert pc.combine == "independent" and pc.unknown == "lethal" and pc.method == "deterministic"
    assert pc.footprint.shape == (3, 2) and pc.unsafe_cells.shape == (1,) and pc.worst_cells.shape == (1,)
    assert pc.unsafe_cells[0]["col"] == -1 and not pc.unsafe_cells[0]["inside"] and np.isnan(pc.unsafe_cells[0]["probability"])
    np.testing.assert_array_equal(pc.unsafe_xy, [[1.0, 2.0]])
    assert (pc.cells, pc.unknown_cells, pc.outside_cells) == ([4], [4], [4])
    assert (pc.sequence, pc.stamp_ns, pc.risk_tolerance, pc.poses) == (7, 11, 0.2, None)
    # no first_unsafe: the path is safe
    safe = PathCheck.from_pb(pb.CheckPathResponse(poses=[pb.PoseCheck(probability=1.0, safe=True)], safe=True, path_probability=1.0))
    assert safe.first_unsafe is None and safe.is_safe and safe.unsafe_cells.shape == (0,) and safe.unsafe_xy.shape == (0, 2)
    assert safe.footprint.shape == (0, 2)

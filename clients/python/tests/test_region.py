"""Regions beyond the window against a real server: ``Client.region``
(``GetRegion``), cost maps of a region (``traversability(region=...)``)
and ``unrealnet query map-export`` (a Nav2 map_server map and a float32
GeoTIFF of the features, read back here with OpenCV, independent of the
writer).

The scene: a 0.6 x 0.6 x 0.6 m box (x 4.0 .. 4.6 m, y 0.9 .. 1.5 m) on a
flat floor (z = 0), seen by a level OS1-128-like lidar (128 beams +22.5°
.. -22.5°, 1024 columns, 12 m range) 1.0 m above the floor, ray-cast here
in numpy. Robot ``ROBOT`` walks 30 m along +x on y = 0 (x = -2 .. 28 m,
a scan every 0.5 m): the box scrolls out of its 10 m window, into the
world tiles.

The module runs its own server: ``fusion.tiles_in_memory`` at its least
(64) with a ``state.dir``, so that the box's tiles are spilled to disk and
the region reads them back; and a process noise of 1e-7 unit²/s for every
feature. With the default noise (0.0025, for local_rough 0.0004 unit²/s)
the stddevs of cells last seen 4 s before the map's stamp (robot clock)
grow to about 0.1 and every such cell's probability for spot falls below
0.9: a region cost map that far behind is lethal everywhere, which is the
filter's rule, not what the export's layout is tested with.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from unrealnet_client import FEATURES, Client, Grid, Region, UnrealnetError

from .conftest import Server, find_binary, free_ports, run_server

cv2 = pytest.importorskip("cv2", reason="the exported files are read back with OpenCV (opencv-python-headless)")

SENSOR_Z_M = 1.0
#: The box: x, y ranges and height (m, map frame).
BOX_X = (4.0, 4.6)
BOX_Y = (0.9, 1.5)
BOX_H = 0.6
MAX_RANGE_M = 12.0
PERIOD_NS = 100_000_000
ROBOT = "pytest-region"
#: Where the walk starts and ends (x, m) and the step between scans.
WALK = (-2.0, 28.0, 0.5)
#: A box around the box, 1.6 m on a side.
AROUND = (3.5, 0.4, 5.1, 2.0)
#: The export's box: 7 m along x, y from -2 m to 5 m (the network's 7 m
#: grid around the path reaches y = 3.5 m: beyond, nothing was mapped).
EXPORT = (1.0, -2.0, 8.0, 5.0)
#: The fused map's cell.
CELL_M = 0.05
#: Where the robot is when the map is snapshot (the box area no longer in
#: the network's 7 m grid, still in the 10 m window).
SNAPSHOT_X = 8.5


def lidar_scan(sensor_xy, rng: np.random.Generator) -> np.ndarray:
    """The returns of one revolution at (x, y, SENSOR_Z_M), level, heading
    +x (sensor frame, float32 ``[n, 3]``): the nearest of the floor (z = 0)
    and the box, 5 mm range noise."""
    elev = np.deg2rad(np.linspace(22.5, -22.5, 128))
    azim = np.linspace(-np.pi, np.pi, 1024, endpoint=False)
    el, az = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)
    o = np.array([sensor_xy[0], sensor_xy[1], SENSOR_Z_M])
    t = np.full(len(d), np.inf)
    down = d[:, 2] < -1e-9
    t[down] = -o[2] / d[down, 2]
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
    return np.ascontiguousarray(d[ok] * t[ok, None], dtype=np.float32)


def pose_at(x: float, y: float = 0.0):
    return ((x, y, SENSOR_Z_M), (0.0, 0.0, 0.0, 1.0))


def walk(c, robot: str, seed: int = 29):
    """Walks ``robot`` along +x through WALK; returns the number of scans
    and the fused map at SNAPSHOT_X."""
    rng = np.random.default_rng(seed)
    x0, x1, step = WALK
    n = int(round((x1 - x0) / step))
    snapshot = None
    for k in range(n + 1):
        # not exactly every 0.5 m (10 cells): the same ring pattern
        # shifted by whole cells would leave the same cells unobserved
        x = x0 + step * k + (float(rng.uniform(-0.04, 0.04)) if 0 < k < n else 0.0)
        if snapshot is None and x > SNAPSHOT_X:
            snapshot = c.fused_map(robot)
        assert c.ingest(robot, lidar_scan((x, 0.0), rng), (k + 1) * PERIOD_NS, pose_at(x)).sequence == k + 1
    return n + 1, snapshot


def box_mask(grid, shrink: float = 0.0) -> np.ndarray:
    """Bool ``[N, N]`` (service layout): cells whose centres lie in the box
    (shrunk by ``shrink`` m on every side)."""
    cx, cy = grid.cell_centres()
    return (
        (cx > BOX_X[0] + shrink) & (cx < BOX_X[1] - shrink) & (cy > BOX_Y[0] + shrink) & (cy < BOX_Y[1] - shrink)
    )


def metric(url: str, name: str) -> float:
    with urllib.request.urlopen(url + "/metrics", timeout=10) as r:
        text = r.read().decode()
    m = re.search(rf"^{name}(?:{{[^}}]*}})? (\S+)$", text, re.M)
    return float(m.group(1)) if m else float("nan")


@pytest.fixture(scope="module")
def walked(tmp_path_factory):
    """A server of its own (see the module's docs) and ROBOT's walk: yields
    the server, the scans sent and the fused map at SNAPSHOT_X."""
    tmp = tmp_path_factory.mktemp("region")
    noise = "\n".join(f"{f} = 1e-7" for f in FEATURES)
    config = f'[fusion]\ntiles_in_memory = 64\n[fusion.process_noise]\n{noise}\n[state]\ndir = "{tmp / "state"}"\n'
    (tmp / "config.toml").write_text(config)
    http_port, grpc_port, zenoh_port = free_ports(3)
    srv = Server(f"127.0.0.1:{grpc_port}", f"http://127.0.0.1:{http_port}", f"tcp/127.0.0.1:{zenoh_port}", tmp / "serve.log")
    args = ["serve", "--config", str(tmp / "config.toml"), "--http-addr", f"127.0.0.1:{http_port}", "--grpc-addr", srv.grpc_addr, "--zenoh-listen", srv.zenoh_endpoint]
    with run_server(srv, args, f"\nconfig:\n{config}") as running:
        with Client(running.grpc_addr, timeout=120.0) as c:
            c.wait_ready(10)
            scans, snapshot = walk(c, ROBOT)
        yield running, scans, snapshot


@pytest.fixture
def rc(walked):
    with Client(walked[0].grpc_addr, timeout=60.0) as c:
        c.wait_ready(10)
        yield c


def map_export(srv: Server, out: Path, *extra: str, robot: str = ROBOT) -> subprocess.CompletedProcess:
    """``unrealnet query map-export`` of ``robot`` into ``out``."""
    binary = find_binary()
    if binary is None or not binary.is_file():
        pytest.skip("no unrealnet binary")
    cmd = [str(binary), "query", "map-export", "--grpc", srv.grpc_addr, "--robot", robot, "--profile", "spot", "--risk", "0.1", "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def read_yaml(path: Path) -> dict:
    """The map_server YAML's ``key: value`` lines (numbers, lists, strings)."""
    out: dict = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        k, _, v = line.partition(":")
        v = v.strip()
        if v.startswith("["):
            out[k.strip()] = [float(x) for x in v.strip("[]").split(",")]
        else:
            try:
                out[k.strip()] = float(v)
            except ValueError:
                out[k.strip()] = v
    return out


def tiff_tags(path: Path) -> list:
    """Per page of a little-endian TIFF: {tag: values} (SHORT, LONG, DOUBLE,
    ASCII); a reader of the TIFF 6.0 layout of its own, for the GeoTIFF
    tags OpenCV does not return."""
    b = path.read_bytes()
    assert b[:4] == b"II*\x00", b[:4]
    sizes = {2: ("s", 1), 3: ("H", 2), 4: ("I", 4), 12: ("d", 8)}
    pages = []
    (ifd,) = struct.unpack_from("<I", b, 4)
    while ifd:
        (k,) = struct.unpack_from("<H", b, ifd)
        tags = {}
        for i in range(k):
            tag, typ, count, value = struct.unpack_from("<HHI4s", b, ifd + 2 + 12 * i)
            fmt, size = sizes[typ]
            raw = value if size * count <= 4 else b[struct.unpack("<I", value)[0] :][: size * count]
            tags[tag] = raw[:count].rstrip(b"\0").decode() if typ == 2 else list(struct.unpack(f"<{count}{fmt}", raw[: size * count]))
        pages.append(tags)
        (ifd,) = struct.unpack_from("<I", b, ifd + 2 + 12 * k)
    return pages


def world_pixel(origin, res: float, n: int, x: float, y: float):
    """(row, col) of the north-up image pixel holding (x, y)."""
    col = int(np.floor((x - origin[0]) / res))
    row = n - 1 - int(np.floor((y - origin[1]) / res))
    return row, col


def test_the_box_has_left_the_window(rc, walked):
    srv, scans, snapshot = walked
    fm = rc.fused_map(ROBOT)
    assert fm.sequence == scans
    assert fm.map.grid.cell_of(4.3, 1.2) is None, fm.map.grid
    assert snapshot.map.grid.cell_of(4.3, 1.2) is not None, snapshot.map.grid
    # the box's tiles went to state.dir (64 tiles held at most)
    assert metric(srv.http_url, "unrealnet_tiles_spilled_total") > 0


def test_a_region_beyond_the_window_returns_the_box(rc, walked):
    _, scans, snapshot = walked
    r = rc.region(ROBOT, AROUND)
    assert isinstance(r, Region)
    assert r.robot_id == ROBOT and r.sequence == scans and r.stamp_ns == scans * PERIOD_NS and r.region_ms >= 0
    assert r.box == AROUND
    g = r.map.grid
    assert g.cell_size_m == pytest.approx(CELL_M)
    # the square grid around the box, on the world lattice
    x0, y0 = g.ros_origin_xy_m
    eps = 1e-9  # the grid's edges are sums of floats
    assert x0 <= AROUND[0] + eps and y0 <= AROUND[1] + eps and x0 + g.extent_m >= AROUND[2] - eps and y0 + g.extent_m >= AROUND[3] - eps, g
    assert g.extent_m < AROUND[2] - AROUND[0] + 2 * CELL_M + 1e-9, g
    assert r.map.mean.shape == (7, g.cells_per_side, g.cells_per_side) and r.map.stddev is not None
    el = r.map.layer("elevation")
    box = box_mask(g, 0.1)
    floor = ~box_mask(g, -0.3)
    assert box.sum() >= 40 and np.isfinite(el[box]).all()
    # the network sees the 0.6 m box as about 0.45 m high, the floor at 0
    assert np.median(el[box]) > 0.3, np.round(el[box], 2)
    assert abs(np.nanmedian(el[floor])) < 0.05
    assert np.median(el[box]) - np.nanmedian(el[floor]) > 0.3
    assert r.map.observed[box].all() and r.map.observed.mean() > 0.9
    assert np.isfinite(r.map.layer_stddev("elevation")[box]).all()
    # what the window held when the robot was at SNAPSHOT_X (the box's
    # cells no longer in the network's grid): the same means
    s = snapshot.map
    same = 0
    for row, col in zip(*np.nonzero(box)):
        x, y = g.cell_centres()[0][row, col], g.cell_centres()[1][row, col]
        rr, cc = s.grid.cell_of(x, y)
        assert s.layer("elevation")[rr, cc] == pytest.approx(el[row, col], abs=0.02)
        same += bool(s.layer("elevation")[rr, cc] == el[row, col])
    assert same >= 0.9 * box.sum(), f"{same} of {box.sum()} box cells exactly as in the window"


def test_coarser_cells_are_block_means_and_maxima(rc, walked):
    fine = rc.region(ROBOT, AROUND)
    coarse = rc.region(ROBOT, AROUND, cell_m=0.1)
    n_fine, n = fine.map.grid.cells_per_side, coarse.map.grid.cells_per_side
    assert coarse.map.grid.cell_size_m == pytest.approx(0.1)
    assert n in (n_fine // 2, n_fine // 2 + 1), (n_fine, n)
    # every coarse cell's 2 x 2 world cells, from a fine region around it
    wide = rc.region(ROBOT, (AROUND[0] - 0.2, AROUND[1] - 0.2, AROUND[2] + 0.2, AROUND[3] + 0.2))
    w, wx, wy = wide.map, *wide.map.grid.cell_centres()
    cx, cy = coarse.map.grid.cell_centres()
    checked = 0
    for row in range(n):
        for col in range(n):
            blk = (np.abs(wx - cx[row, col]) < 0.05) & (np.abs(wy - cy[row, col]) < 0.05)
            assert blk.sum() == 4
            assert coarse.map.observed[row, col] == w.observed[blk].any()
            for f in FEATURES:
                v, got = w.layer(f)[blk], coarse.map.layer(f)[row, col]
                if not np.isfinite(v).any():
                    assert np.isnan(got)
                    continue
                if f in ("terrain", "elevation"):
                    assert got == pytest.approx(np.nanmean(v), abs=1e-5), (f, row, col, v)
                    sd = w.layer_stddev(f)[blk]
                    assert coarse.map.layer_stddev(f)[row, col] == pytest.approx(np.nanmean(sd[np.isfinite(v)]), rel=1e-4, abs=1e-6)
                else:
                    assert got == pytest.approx(np.nanmax(v), abs=1e-6), (f, row, col, v)
            checked += 1
    assert checked == n * n
    # the box is still there, coarser
    assert np.median(coarse.map.layer("elevation")[box_mask(coarse.map.grid, 0.1)]) > 0.3


def test_a_cost_map_of_the_region(rc, walked):
    r = rc.region(ROBOT, EXPORT)
    cm = rc.traversability(ROBOT, region=EXPORT, profile="spot", risk=0.1, encoding="occupancy", ros_layout=True)
    assert cm.grid == r.map.grid and cm.source == "region" and cm.ros_layout and cm.robot_id == ROBOT
    occ = cm.in_service_layout()
    # a region's cells are measured when they ever had points; unknown are
    # those that never had, and the few that had but hold no value (at the
    # box's edges: cleared by the rays that graze it)
    empty = ~np.isfinite(r.map.mean).any(axis=0)
    np.testing.assert_array_equal(occ == -1, ~r.map.observed | empty)
    # those lie on the box's outline (within 0.15 m of its sides), and are
    # few of the outline's cells (model 2.4.0: 12 of 288)
    hollow = r.map.observed & empty
    outline = box_mask(r.map.grid, -0.15) & ~box_mask(r.map.grid, 0.15)
    cx, cy = r.map.grid.cell_centres()
    assert not (hollow & ~outline).any(), list(zip(cx[hollow & ~outline], cy[hollow & ~outline]))
    assert hollow.sum() <= 0.1 * outline.sum(), (hollow.sum(), outline.sum())
    assert cm.unknown_cells == int((occ == -1).sum()) > 0 and cm.unmeasured_cells == int((~r.map.observed).sum())
    assert (occ[box_mask(r.map.grid, 0.05)] == 100).all()
    cx, cy = r.map.grid.cell_centres()
    far = (np.abs(cy) < 0.5) & (cx > 1.5) & (cx < 2.5) & r.map.observed  # the path, 1.5 m before the box
    assert far.sum() > 100 and (occ[far] < 99).mean() > 0.9, np.unique(occ[far], return_counts=True)
    free = rc.traversability(ROBOT, region=EXPORT, encoding="occupancy", unknown="free")
    assert free.unknown_cells == int((r.map.observed & empty).sum())
    # free, or inscribed (99) next to a lethal cell
    assert np.isin(free.values[~r.map.observed], (0, 99)).all() and (free.values[~r.map.observed] == 0).mean() > 0.9
    # the same request over HTTP
    b = ",".join(str(v) for v in EXPORT)
    with urllib.request.urlopen(f"{walked[0].http_url}/v1/robots/{ROBOT}/region?box={b}&cell_m=0.1", timeout=30) as h:
        j = json.loads(h.read())
    coarse = rc.region(ROBOT, EXPORT, cell_m=0.1)
    assert j["grid"]["cells_per_side"] == coarse.map.grid.cells_per_side
    el = np.array([np.nan if v is None else v for v in j["layers"]["elevation"]["mean"]], dtype=np.float32)
    np.testing.assert_array_equal(el.reshape(coarse.map.grid.shape), coarse.map.layer("elevation"))


def test_map_export_writes_a_nav2_map_and_a_geotiff(rc, walked, tmp_path):
    srv = walked[0]
    box = ",".join(str(v) for v in EXPORT)
    p = map_export(srv, tmp_path, "--region", box)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    r = rc.region(ROBOT, EXPORT)
    cm = rc.traversability(ROBOT, region=EXPORT, profile="spot", risk=0.1, encoding="occupancy", ros_layout=True)
    g, n = r.map.grid, r.map.grid.cells_per_side
    assert summary["cells_per_side"] == n and summary["sequence"] == r.sequence
    # the YAML: map_server's keys, the region grid's resolution and origin
    y = read_yaml(tmp_path / f"{ROBOT}.yaml")
    assert y["image"] == f"{ROBOT}.pgm" and y["mode"] == "trinary" and y["negate"] == 0
    assert y["resolution"] == pytest.approx(g.cell_size_m)
    np.testing.assert_allclose(y["origin"], [*g.ros_origin_xy_m, 0.0], atol=1e-9)
    # map_server's trinary reading: occupancy (255 - p) / 255 against the thresholds
    occ = lambda p: (255 - p) / 255.0  # noqa: E731
    assert occ(254) < y["free_thresh"] < occ(205) < y["occupied_thresh"] < occ(0)
    # the PGM, read with OpenCV: P5, 8-bit, n x n
    assert (tmp_path / f"{ROBOT}.pgm").read_bytes()[:2] == b"P5"
    img = cv2.imread(str(tmp_path / f"{ROBOT}.pgm"), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.dtype == np.uint8 and img.shape == (n, n)
    # first row the largest y: the OccupancyGrid's rows flipped; the service's decision
    want = np.where(cm.values == 100, 0, np.where(cm.values < 0, 205, 254)).astype(np.uint8)[::-1]
    np.testing.assert_array_equal(img, want)
    assert set(np.unique(img)) == {0, 205, 254}
    assert summary["occupied"] == int((img == 0).sum()) and summary["unknown"] == int((img == 205).sum())
    # by world position: the box occupied, the path before it free, beyond the mapped band unknown
    at = lambda x, yy: img[world_pixel(y["origin"], y["resolution"], n, x, yy)]  # noqa: E731
    # (points off the cell edges)
    assert at(4.31, 1.21) == 0 and at(4.11, 1.01) == 0 and at(4.51, 1.41) == 0
    assert at(2.01, 0.01) == 254 and at(2.01, -1.01) == 254
    assert at(4.31, 4.81) == 205 and at(1.21, -1.91) == 254
    # the GeoTIFF, read with OpenCV: 14 float32 pages, north-up like the PGM
    ok, pages = cv2.imreadmulti(str(tmp_path / f"{ROBOT}_features.tif"), flags=cv2.IMREAD_UNCHANGED)
    assert ok and len(pages) == 14
    for i, f in enumerate(FEATURES):
        for page, layer in ((pages[i], r.map.layer(f)), (pages[7 + i], r.map.layer_stddev(f))):
            assert page.dtype == np.float32 and page.shape == (n, n)
            np.testing.assert_array_equal(page, Grid.to_ros_layout(layer)[::-1])
    el = pages[1]
    row, col = world_pixel(y["origin"], y["resolution"], n, 4.31, 1.21)
    rr, cc = g.cell_of(4.31, 1.21)
    assert el[row, col] == r.map.layer("elevation")[rr, cc] and el[row, col] > 0.3
    assert np.isnan(el[world_pixel(y["origin"], y["resolution"], n, 4.31, 4.81)])
    # its georeferencing: ModelPixelScale, ModelTiepoint at the top-left corner, GDAL_NODATA
    tags = tiff_tags(tmp_path / f"{ROBOT}_features.tif")
    assert len(tags) == 14
    x_min, y_min = g.ros_origin_xy_m
    for t in tags:
        assert t[256] == [n] and t[257] == [n] and t[258] == [32] and t[339] == [3] and t[277] == [1]
        np.testing.assert_allclose(t[33550], [g.cell_size_m, g.cell_size_m, 0.0])
        np.testing.assert_allclose(t[33922], [0, 0, 0, x_min, y_min + g.extent_m, 0], atol=1e-9)
        assert t[34735][:4] == [1, 1, 0, 1] and t[42113] == "nan"
    assert [t[285] for t in tags] == [f"{f}_mean" for f in FEATURES] + [f"{f}_stddev" for f in FEATURES]
    side = json.loads((tmp_path / f"{ROBOT}_features.json").read_text())
    np.testing.assert_allclose(side["geotransform"], [x_min, g.cell_size_m, 0, y_min + g.extent_m, 0, -g.cell_size_m], atol=1e-9)
    assert [(q["feature"], q["statistic"]) for q in side["pages"]] == [(f, s) for s in ("mean", "stddev") for f in FEATURES]


def test_map_export_of_the_window_and_coarser(rc, walked, tmp_path):
    srv = walked[0]
    p = map_export(srv, tmp_path / "window")
    assert p.returncode == 0, p.stderr
    fm = rc.fused_map(ROBOT)
    y = read_yaml(tmp_path / "window" / f"{ROBOT}.yaml")
    assert y["resolution"] == pytest.approx(fm.map.grid.cell_size_m)
    np.testing.assert_allclose(y["origin"][:2], fm.map.grid.ros_origin_xy_m, atol=1e-9)
    img = cv2.imread(str(tmp_path / "window" / f"{ROBOT}.pgm"), cv2.IMREAD_UNCHANGED)
    assert img.shape == fm.map.grid.shape
    ok, pages = cv2.imreadmulti(str(tmp_path / "window" / f"{ROBOT}_features.tif"), flags=cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(pages[1], Grid.to_ros_layout(fm.map.layer("elevation"))[::-1])
    # --cell-m: coarser cells, the same box
    p = map_export(srv, tmp_path / "coarse", "--region", ",".join(str(v) for v in EXPORT), "--cell-m", "0.1")
    assert p.returncode == 0, p.stderr
    y = read_yaml(tmp_path / "coarse" / f"{ROBOT}.yaml")
    coarse = rc.region(ROBOT, EXPORT, cell_m=0.1)
    assert y["resolution"] == pytest.approx(0.1)
    np.testing.assert_allclose(y["origin"][:2], coarse.map.grid.ros_origin_xy_m, atol=1e-9)
    assert cv2.imread(str(tmp_path / "coarse" / f"{ROBOT}.pgm"), cv2.IMREAD_UNCHANGED).shape == coarse.map.grid.shape


@pytest.mark.parametrize(
    "box, cell_m, named",
    [((5.0, 0.0, 4.0, 1.0), None, "region"), ((0.0, 1.0, 1.0, 0.5), None, "region"), (AROUND, 0.07, "cell_m"), (AROUND, -0.1, "cell_m")],
)
def test_bad_regions_are_refused_naming_the_argument(rc, walked, tmp_path, box, cell_m, named):
    for call in (
        lambda: rc.region(ROBOT, box, cell_m=cell_m),
        lambda: rc.traversability(ROBOT, region=box, cell_m=cell_m),
    ):
        with pytest.raises(UnrealnetError) as e:
            call()
        assert e.value.code.name == "INVALID_ARGUMENT" and f"`{named}`" in e.value.message, e.value
    extra = ["--region", ",".join(str(v) for v in box)] + ([] if cell_m is None else ["--cell-m", str(cell_m)])
    p = map_export(walked[0], tmp_path / "bad", *extra)
    assert p.returncode != 0 and "InvalidArgument" in p.stderr and f"`{named}`" in p.stderr, p.stderr
    assert not (tmp_path / "bad" / f"{ROBOT}.pgm").exists()


def test_other_refusals(rc, walked, tmp_path):
    with pytest.raises(UnrealnetError) as e:
        rc.region("no-such-robot", AROUND)
    assert e.value.code.name == "NOT_FOUND"
    with pytest.raises(ValueError, match="region must be 4 numbers"):
        rc.region(ROBOT, (0.0, 1.0, 2.0))
    with pytest.raises(ValueError, match="cell_m goes with region"):
        rc.traversability(ROBOT, cell_m=0.1)
    with pytest.raises(ValueError, match="source='region' needs region"):
        rc.traversability(ROBOT, source="region")
    with pytest.raises(ValueError, match="region=... is the source"):
        rc.traversability(ROBOT, source="latest", region=AROUND)
    p = map_export(walked[0], tmp_path, "--region", "1,2,3")
    assert p.returncode != 0 and "--region" in p.stderr, p.stderr
    p = map_export(walked[0], tmp_path, robot="no-such-robot")
    assert p.returncode != 0 and "NotFound" in p.stderr, p.stderr

"""Typed results (dataclasses holding numpy arrays) and the conversions
between them and the ``unrealnet.v1`` protobuf messages.

Shared by the gRPC :class:`~unrealnet_client.Client` and the Zenoh
:class:`~unrealnet_client.ZenohNode`.

Conventions (see ``proto/unrealnet/v1/unrealnet.proto``): metres, radians,
nanoseconds since the Unix epoch; frames x forward, y left, z up. A grid
layer is an ``[N, N]`` array indexed ``[row, col]`` with row 0 the
forward-most row (largest x) and col 0 the left-most column (largest y),
unless a cost map was asked for with ``ros_layout=True`` (then
``[iy, ix]`` from the minimum-x, minimum-y corner, as ``nav_msgs/OccupancyGrid``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ._pb.unrealnet.v1 import unrealnet_pb2 as pb

#: The seven features, in the service's order (index into ``FeatureMap.mean``).
FEATURES: Tuple[str, ...] = ("terrain", "elevation", "step", "local_slope", "local_rough", "slope", "rough")
#: Their units.
UNITS: Tuple[str, ...] = ("m", "m", "m", "rad", "m", "rad", "m")

#: Nav2 cost values (``encoding="nav2"``): 0..252 graded.
NAV2_INSCRIBED = 253
NAV2_LETHAL = 254
NAV2_UNKNOWN = 255
#: OccupancyGrid unknown (``encoding="occupancy"``): 0..100 otherwise.
OCCUPANCY_UNKNOWN = -1
#: Most vertices of a path query's footprint polygon.
MAX_FOOTPRINT_VERTICES = 64

_METHODS = {
    "probabilistic": pb.TRAVERSABILITY_METHOD_PROBABILISTIC,
    "deterministic": pb.TRAVERSABILITY_METHOD_DETERMINISTIC,
}
_METHOD_NAMES = {v: k for k, v in _METHODS.items()}
_ENCODINGS = {
    "probability": pb.COST_ENCODING_PROBABILITY,
    "nav2": pb.COST_ENCODING_NAV2,
    "occupancy": pb.COST_ENCODING_OCCUPANCY,
}
_ENCODING_NAMES = {v: k for k, v in _ENCODINGS.items()}
_SOURCES = ("fused", "latest", "region")
#: What a cost map says about cells that are not measured (no points within
#: the unknown horizon): ``unknown`` (NaN / Nav2 255 / OccupancyGrid -1, the
#: service's default), ``lethal`` (0 / 254 / 100), ``inferred`` (costed
#: from the network's inferred values), ``free`` (1 / 0 / 0) or ``in_view``
#: (``inferred`` where the floor lies in view of the robot's latest scan,
#: ``unknown`` in the blind disc under its lidar; needs the robot's
#: ``sensor_view`` in the service's config).
UNKNOWN_POLICIES: Tuple[str, ...] = ("unknown", "lethal", "inferred", "free", "in_view")
_UNKNOWN_POLICIES = {
    "unknown": pb.UNKNOWN_POLICY_UNKNOWN,
    "lethal": pb.UNKNOWN_POLICY_LETHAL,
    "inferred": pb.UNKNOWN_POLICY_INFERRED,
    "free": pb.UNKNOWN_POLICY_FREE,
    "in_view": pb.UNKNOWN_POLICY_IN_VIEW,
}
_UNKNOWN_POLICY_NAMES = {v: k for k, v in _UNKNOWN_POLICIES.items()}
_UNKNOWN_POLICY_NAMES[pb.UNKNOWN_POLICY_DEFAULT] = "default"  # never in a response of a current service
#: How the cells under a footprint combine (``Client.check_path``):
#: ``worst_cell`` (the service's default: the worst cell's probability) or
#: ``independent`` (the product of the cells').
PATH_COMBINES: Tuple[str, ...] = ("worst_cell", "independent")
_COMBINES = {"worst_cell": pb.PATH_COMBINE_WORST_CELL, "independent": pb.PATH_COMBINE_INDEPENDENT}
_COMBINE_NAMES = {v: k for k, v in _COMBINES.items()}
_COMBINE_NAMES[pb.PATH_COMBINE_DEFAULT] = "default"  # never in a response of a current service
#: The numpy dtype of :attr:`PathCheck.unsafe_cells` / ``worst_cells``: a
#: cell's ``row``, ``col`` (may lie off the grid), centre ``x_m``, ``y_m``
#: (grid frame), ``probability`` of being traversable (NaN: unknown) and
#: whether it is ``inside`` the grid.
PATH_CELL_DTYPE = np.dtype([("row", "<i8"), ("col", "<i8"), ("x_m", "<f8"), ("y_m", "<f8"), ("probability", "<f4"), ("inside", "?")])


# --------------------------------------------------------------------------
# geometry


@dataclass(frozen=True)
class Pose:
    """A rigid transform ``parent_from_child``: translation (m) and a unit
    quaternion ``(qx, qy, qz, qw)``."""

    xyz: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_xyzw: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @classmethod
    def identity(cls) -> "Pose":
        return cls()

    @classmethod
    def of(cls, value: "PoseLike") -> "Pose":
        """A pose from a :class:`Pose`, ``(xyz, quat_xyzw)`` or 7 numbers
        ``[x, y, z, qx, qy, qz, qw]``."""
        if isinstance(value, Pose):
            return value
        if isinstance(value, pb.Pose):
            return cls.from_pb(value)
        seq = list(value)
        if len(seq) == 2:
            xyz, q = (tuple(float(v) for v in part) for part in seq)
        elif len(seq) == 7:
            xyz, q = tuple(float(v) for v in seq[:3]), tuple(float(v) for v in seq[3:])
        else:
            raise ValueError("a pose is (xyz, quat_xyzw) or [x, y, z, qx, qy, qz, qw]")
        if len(xyz) != 3 or len(q) != 4:
            raise ValueError("a pose is (xyz, quat_xyzw): 3 and 4 numbers")
        return cls(xyz, q)  # type: ignore[arg-type]

    @classmethod
    def from_pb(cls, p: pb.Pose) -> "Pose":
        return cls((p.x_m, p.y_m, p.z_m), (p.qx, p.qy, p.qz, p.qw))

    def to_pb(self) -> pb.Pose:
        (x, y, z), (qx, qy, qz, qw) = self.xyz, self.quat_xyzw
        return pb.Pose(x_m=x, y_m=y, z_m=z, qx=qx, qy=qy, qz=qz, qw=qw)

    def as_array(self) -> np.ndarray:
        """``[x, y, z, qx, qy, qz, qw]``."""
        return np.array([*self.xyz, *self.quat_xyzw], dtype=np.float64)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix."""
        qx, qy, qz, qw = self.quat_xyzw
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw) or 1.0
        qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
        m = np.eye(4)
        m[:3, :3] = [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
        m[:3, 3] = self.xyz
        return m


PoseLike = Union[Pose, Tuple[Sequence[float], Sequence[float]], Sequence[float]]


@dataclass(frozen=True)
class Grid:
    """A square grid of ``cells_per_side`` x ``cells_per_side`` cells of
    ``cell_size_m``, centred on (``centre_x_m``, ``centre_y_m``) of its frame."""

    cell_size_m: float
    cells_per_side: int
    centre_x_m: float = 0.0
    centre_y_m: float = 0.0

    @classmethod
    def from_pb(cls, g: pb.GridSpec) -> "Grid":
        return cls(g.cell_size_m, int(g.cells_per_side), g.centre_x_m, g.centre_y_m)

    def to_pb(self) -> pb.GridSpec:
        return pb.GridSpec(cell_size_m=self.cell_size_m, cells_per_side=self.cells_per_side, centre_x_m=self.centre_x_m, centre_y_m=self.centre_y_m)

    @property
    def shape(self) -> Tuple[int, int]:
        return (self.cells_per_side, self.cells_per_side)

    @property
    def extent_m(self) -> float:
        return self.cell_size_m * self.cells_per_side

    def cell_centres(self) -> Tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of every cell centre, each ``[N, N]`` in the service's
        layout (row 0 = largest x, col 0 = largest y)."""
        n, h, c = self.cells_per_side, 0.5 * self.extent_m, self.cell_size_m
        idx = np.arange(n) + 0.5
        x = self.centre_x_m + h - idx * c  # per row
        y = self.centre_y_m + h - idx * c  # per col
        return np.broadcast_to(x[:, None], (n, n)).copy(), np.broadcast_to(y[None, :], (n, n)).copy()

    def cell_of(self, x_m: float, y_m: float) -> Optional[Tuple[int, int]]:
        """``(row, col)`` of the cell holding ``(x, y)``, or ``None`` outside."""
        h = 0.5 * self.extent_m
        r = (self.centre_x_m + h - x_m) / self.cell_size_m
        c = (self.centre_y_m + h - y_m) / self.cell_size_m
        n = self.cells_per_side
        if 0 <= r < n and 0 <= c < n:
            return int(r), int(c)
        return None

    @property
    def ros_origin_xy_m(self) -> Tuple[float, float]:
        """The minimum corner: ``info.origin`` of a ROS OccupancyGrid."""
        h = 0.5 * self.extent_m
        return (self.centre_x_m - h, self.centre_y_m - h)

    @staticmethod
    def to_ros_layout(layer: np.ndarray) -> np.ndarray:
        """``[row, col]`` (service layout) -> ``[iy, ix]`` (ROS layout)."""
        return np.ascontiguousarray(layer[::-1, ::-1].T)

    @staticmethod
    def from_ros_layout(layer: np.ndarray) -> np.ndarray:
        """``[iy, ix]`` (ROS layout) -> ``[row, col]`` (service layout)."""
        return np.ascontiguousarray(layer.T[::-1, ::-1])


# --------------------------------------------------------------------------
# results


@dataclass
class FeatureMap:
    """A feature map: per feature and cell, the mean and (when the map
    carries uncertainty) the standard deviation. NaN = unknown.

    ``mean`` and ``stddev`` are float32 ``[7, N, N]`` indexed
    ``[feature, row, col]`` with the features in :data:`FEATURES` order;
    ``observed`` is bool ``[N, N]``.
    """

    grid: Grid
    mean: np.ndarray
    stddev: Optional[np.ndarray]
    observed: np.ndarray
    features: Tuple[str, ...] = FEATURES
    units: Tuple[str, ...] = UNITS
    # filled by Client.predict
    points_used: Optional[int] = None
    points_outside_grid: Optional[int] = None
    points_outside_height_range: Optional[int] = None
    model_version: Optional[str] = None
    timings_ms: dict = field(default_factory=dict)

    def index(self, feature: str) -> int:
        try:
            return self.features.index(feature)
        except ValueError:
            raise KeyError(f"unknown feature `{feature}`; the features are {', '.join(self.features)}") from None

    def layer(self, feature: str) -> np.ndarray:
        """The ``[N, N]`` mean of one feature."""
        return self.mean[self.index(feature)]

    def layer_stddev(self, feature: str) -> Optional[np.ndarray]:
        """The ``[N, N]`` standard deviation of one feature (``None`` if the
        map has none)."""
        return None if self.stddev is None else self.stddev[self.index(feature)]

    def unit(self, feature: str) -> str:
        return self.units[self.index(feature)]

    @classmethod
    def from_pb(cls, m: pb.FeatureMap) -> "FeatureMap":
        grid = Grid.from_pb(m.grid)
        n = grid.cells_per_side
        count = n * n
        mean = np.full((len(FEATURES), n, n), np.nan, dtype=np.float32)
        stddev = np.full((len(FEATURES), n, n), np.nan, dtype=np.float32)
        has_std = False
        units = list(UNITS)
        for layer in m.layers:
            if layer.name not in FEATURES:
                continue  # a newer server's extra feature
            i = FEATURES.index(layer.name)
            units[i] = layer.unit or units[i]
            mean[i] = _floats(layer.mean, count, f"layers[{layer.name}].mean").reshape(n, n)
            if len(layer.stddev):
                stddev[i] = _floats(layer.stddev, count, f"layers[{layer.name}].stddev").reshape(n, n)
                has_std = True
        if len(m.observed) == count:
            observed = np.frombuffer(m.observed, dtype=np.uint8).reshape(n, n) != 0
        else:
            observed = np.isfinite(mean).any(axis=0)
        return cls(grid, mean, stddev if has_std else None, observed, FEATURES, tuple(units))

    def to_pb(self) -> pb.FeatureMap:
        """As a message (e.g. to send as an inline map to ``traversability``)."""
        out = pb.FeatureMap(grid=self.grid.to_pb(), observed=np.ascontiguousarray(self.observed, dtype=np.uint8).tobytes())
        for i, name in enumerate(self.features):
            layer = pb.FeatureLayer(name=name, unit=self.units[i])
            mean = _packed_floats(3, self.mean[i])
            std = b"" if self.stddev is None else _packed_floats(4, self.stddev[i])
            layer.MergeFromString(mean + std)
            out.layers.append(layer)
        return out


@dataclass
class FusedMap:
    """A robot's fused map (grid axis-aligned with the map frame).

    The per-cell arrays are ``[N, N]`` in the layout of ``map`` (see
    :class:`Grid`). ``observation_count`` counts the predictions fused into a
    cell, measured or inferred; ``seen_count`` and ``seen_age_s`` are its
    evidence: the scans that had points in the cell and how long ago the
    latest did. A traversability query's ``unknown`` policy applies to the
    cells whose ``seen_age_s`` exceeds its ``unknown_horizon_s``.
    """

    robot_id: str
    map: FeatureMap
    #: ``[N, N]`` uint32: predictions fused into each cell.
    observation_count: np.ndarray
    map_from_sensor: Pose
    stamp_ns: int
    sequence: int
    #: ``[N, N]`` uint32: scans that had points in each cell.
    seen_count: Optional[np.ndarray] = None
    #: ``[N, N]`` float32: seconds (robot's clock) from the cell's latest scan
    #: with points to ``stamp_ns``; ``inf``: never had points.
    seen_age_s: Optional[np.ndarray] = None
    #: Cells with points within the service's default unknown horizon (10 s).
    measured_cells: int = 0

    def __post_init__(self) -> None:
        shape = self.observation_count.shape
        if self.seen_count is None:
            self.seen_count = np.zeros(shape, dtype=np.uint32)
        if self.seen_age_s is None:
            self.seen_age_s = np.full(shape, np.inf, dtype=np.float32)

    def measured(self, horizon_s: float = 10.0) -> np.ndarray:
        """Bool ``[N, N]``: cells with points within ``horizon_s`` seconds
        before ``stamp_ns``: what a query with that ``unknown_horizon_s``
        counts as measured (up to the float32 rounding of ``seen_age_s``)."""
        return np.asarray(self.seen_age_s) <= horizon_s

    @classmethod
    def from_pb(cls, m: pb.FusedMap) -> "FusedMap":
        fm = FeatureMap.from_pb(m.map)
        n = fm.grid.cells_per_side
        counts = np.array(m.observation_count, dtype=np.uint32).ravel()
        counts = counts.reshape(n, n) if counts.size == n * n else np.zeros((n, n), dtype=np.uint32)
        # an older service sends no evidence: nothing counts as seen
        seen = np.array(m.seen_count, dtype=np.uint32).ravel()
        seen = seen.reshape(n, n) if seen.size == n * n else np.zeros((n, n), dtype=np.uint32)
        age = np.array(m.seen_age_s, dtype=np.float32).ravel()
        age = age.reshape(n, n) if age.size == n * n else np.full((n, n), np.inf, dtype=np.float32)
        return cls(
            m.robot_id,
            fm,
            counts,
            Pose.from_pb(m.map_from_sensor),
            int(m.stamp_ns),
            int(m.sequence),
            seen_count=seen,
            seen_age_s=age,
            measured_cells=int(m.measured_cells),
        )


@dataclass
class Region:
    """A world box of a robot's map (:meth:`Client.region`), beyond its
    window: ``map`` is the square grid of cells of the asked size around
    the box (its ``grid`` in the map frame, on the world lattice), heights
    block means, step / slopes / roughness block maxima, NaN where nothing
    was mapped; ``map.observed`` is where a cell ever had points."""

    robot_id: str
    map: FeatureMap
    stamp_ns: int
    sequence: int
    region_ms: float
    #: The box asked for, ``(x_min, y_min, x_max, y_max)`` (m).
    box: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_pb(cls, r: pb.RegionResponse, box: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> "Region":
        return cls(r.robot_id, FeatureMap.from_pb(r.map), int(r.stamp_ns), int(r.sequence), r.region_ms, tuple(float(v) for v in box))  # type: ignore[arg-type]


@dataclass
class CostMap:
    """Traversability of a feature map for one robot's limits.

    ``values`` is ``[N, N]``: float32 probability of being traversable
    (``encoding="probability"``, NaN unknown), uint8 Nav2 cost
    (``"nav2"``: 0..252 graded, 253 inscribed, 254 lethal, 255 unknown) or
    int8 OccupancyGrid value (``"occupancy"``: 0..100, -1 unknown). Indexed
    ``[row, col]`` in the service's layout, or ``[iy, ix]`` when
    ``ros_layout`` (see :class:`Grid`). The other fields echo what the
    service used.

    ``unknown`` is the unknown-cell policy the service applied to the cells
    not measured within ``unknown_horizon_s`` (one of
    :data:`UNKNOWN_POLICIES`); ``unknown_cells`` counts the cells of
    ``values`` that are unknown (see :attr:`unknown_mask`) and
    ``unmeasured_cells`` those the policy decided.
    """

    grid: Grid
    values: np.ndarray
    encoding: str
    ros_layout: bool
    source: str
    robot_id: str
    profile: str
    #: feature -> critical value (feature unit) actually used.
    thresholds: dict
    #: feature -> weight (deterministic method).
    weights: dict
    method: str
    risk_tolerance: float
    inscribed_radius_m: float
    stamp_ns: int
    sequence: int
    age_ms: float
    map_from_grid: Pose
    traversability_ms: float
    #: The unknown-cell policy used: ``"unknown"``, ``"lethal"``,
    #: ``"inferred"`` or ``"free"``.
    unknown: str = "unknown"
    #: The horizon (s, robot's clock) within which a cell with points counts
    #: as measured.
    unknown_horizon_s: float = 0.0
    #: Cells of ``values`` that are unknown (NaN, Nav2 255, OccupancyGrid -1).
    unknown_cells: int = 0
    #: Cells that were not measured (their value is the policy's).
    unmeasured_cells: int = 0

    @property
    def unknown_mask(self) -> np.ndarray:
        """Bool ``[N, N]``: cells without a value (NaN, Nav2 255,
        OccupancyGrid -1); ``unknown_mask.sum() == unknown_cells``."""
        if self.encoding == "probability":
            return ~np.isfinite(self.values)
        if self.encoding == "nav2":
            return self.values == NAV2_UNKNOWN
        return self.values == OCCUPANCY_UNKNOWN

    @property
    def lethal(self) -> np.ndarray:
        """Bool ``[N, N]``: cells the robot must not enter (Nav2 lethal or
        inscribed, occupancy 100, probability below ``1 - risk_tolerance``)."""
        if self.encoding == "probability":
            with np.errstate(invalid="ignore"):
                return np.isfinite(self.values) & (self.values < 1.0 - self.risk_tolerance)
        if self.encoding == "nav2":
            return (self.values == NAV2_LETHAL) | (self.values == NAV2_INSCRIBED)
        return self.values == 100

    def in_service_layout(self) -> np.ndarray:
        """``values`` as ``[row, col]`` whatever ``ros_layout`` was."""
        return Grid.from_ros_layout(self.values) if self.ros_layout else self.values

    @classmethod
    def from_pb(cls, r: pb.TraversabilityResponse) -> "CostMap":
        grid = Grid.from_pb(r.grid)
        n = grid.cells_per_side
        enc = _ENCODING_NAMES.get(r.encoding, str(r.encoding))
        if enc == "nav2":
            values = np.frombuffer(r.nav2_cost, dtype=np.uint8).copy()
        elif enc == "occupancy":
            values = np.frombuffer(r.occupancy, dtype=np.int8).copy()
        else:
            values = _floats(r.probability, n * n, "probability")
        if values.size != n * n:
            raise ValueError(f"cost map has {values.size} cells, its grid {n * n}")
        return cls(
            grid=grid,
            values=values.reshape(n, n),
            encoding=enc,
            ros_layout=r.ros_layout,
            source=r.source,
            robot_id=r.robot_id,
            profile=r.profile_name,
            thresholds={t.feature: t.critical for t in r.thresholds},
            weights={t.feature: t.weight for t in r.thresholds},
            method=_METHOD_NAMES.get(r.method, str(r.method)),
            risk_tolerance=r.risk_tolerance,
            inscribed_radius_m=r.inscribed_radius_m,
            stamp_ns=int(r.stamp_ns),
            sequence=int(r.sequence),
            age_ms=r.age_ms,
            map_from_grid=Pose.from_pb(r.map_from_grid),
            traversability_ms=r.traversability_ms,
            unknown=_UNKNOWN_POLICY_NAMES.get(r.unknown, str(r.unknown)),
            unknown_horizon_s=r.unknown_horizon_s,
            unknown_cells=int(r.unknown_cells),
            unmeasured_cells=int(r.unmeasured_cells),
        )


@dataclass
class RobotStatus:
    """A robot the service knows and its pipeline counters."""

    robot_id: str
    scans_fused: int
    scans_dropped: int
    scans_rejected: int
    stamp_ns: int
    sequence: int
    map_from_sensor: Pose
    last_error: str
    #: seconds since the robot last sent a scan or a pose (its slot may go to
    #: a new robot after the service's ``limits.robot_idle_expiry_s``)
    idle_s: float
    #: scans refused by the robot's rate limit (``limits.max_scans_per_s``)
    scans_rate_limited: int = 0
    #: scans the robot numbered (``RobotCloud.sequence``) that never arrived
    scans_lost_in_transport: int = 0

    @classmethod
    def from_pb(cls, r: pb.RobotStatus) -> "RobotStatus":
        return cls(r.robot_id, int(r.scans_fused), int(r.scans_dropped), int(r.scans_rejected), int(r.stamp_ns), int(r.sequence), Pose.from_pb(r.map_from_sensor), r.last_error, float(r.idle_s), int(r.scans_rate_limited), int(r.scans_lost_in_transport))


@dataclass
class IngestResult:
    """What ``Client.ingest`` returns once the cloud is fused."""

    robot_id: str
    sequence: int
    cells_updated: int
    timings_ms: dict


@dataclass
class ModelInfo:
    """The loaded model."""

    name: str
    model_version: str
    grid: Grid
    features: Tuple[str, ...]
    units: Tuple[str, ...]
    #: The model's metadata (pillar spec, training, dataset hash).
    metadata: dict
    path: str
    sha256: str
    #: Whether the service maps the probabilistic method's answers through the
    #: model's ``trav_calibration`` (its config's ``model.trav_calibration``).
    trav_calibration_applied: bool = False
    #: How those answers combine the features' CDFs: ``"independent"`` (the
    #: paper's product) or ``"comonotone"`` (their minimum; model 2.4.1's
    #: calibration).
    trav_dependence: str = "independent"


@dataclass
class PathCheck:
    """The service's verdict on a path (``Client.check_path``,
    ``ZenohNode.query_path``): per pose, the probability that the robot's
    whole footprint is traversable, and where the path first is not.

    Poses and cells are in the frame of the queried map's grid (a fused
    map: the robot's map frame; ``map_from_grid`` says where the grid
    lies). Per-pose arrays have one entry per pose sent, in order.

    ``unsafe_cells`` and ``worst_cells`` are numpy structured arrays of
    :data:`PATH_CELL_DTYPE` (fields ``row``, ``col``, ``x_m``, ``y_m``,
    ``probability``, ``inside``): ``unsafe_cells`` the cells of the first
    unsafe pose below ``1 - risk_tolerance`` (its worst cell when none is
    on its own; empty when the path is safe; ``unsafe_cells_truncated``
    when the service cut the list at its ``limits.max_path_unsafe_cells``),
    ``worst_cells[i]`` the worst cell under pose ``i``. ``unsafe_xy`` is
    ``unsafe_cells``' centres as a ``[K, 2]`` array.
    """

    #: float64 ``[N]``: probability that the footprint at each pose is traversable.
    probabilities: np.ndarray
    #: bool ``[N]``: ``probabilities >= 1 - risk_tolerance``.
    safe: np.ndarray
    #: The first pose that is not safe; ``None``: the path is safe.
    first_unsafe: Optional[int]
    #: Probability that the whole path is traversable (``worst_cell``: its
    #: worst pose; ``independent``: the product over the distinct cells swept).
    path_probability: float
    #: Every pose is safe.
    is_safe: bool
    unsafe_cells: np.ndarray
    unsafe_cells_truncated: bool
    worst_cells: np.ndarray
    #: uint32 ``[N]``: cells under each footprint, of those unknown (NaN,
    #: counted as probability 0; off the grid included unless ``unknown="free"``),
    #: and of those off the grid.
    cells: np.ndarray
    unknown_cells: np.ndarray
    outside_cells: np.ndarray
    #: float64 ``[M, 2]``: the footprint polygon used, body frame (x forward, y left), m.
    footprint: np.ndarray
    #: ``"worst_cell"`` or ``"independent"``.
    combine: str
    profile_name: str
    #: feature -> critical value used.
    thresholds: dict
    method: str
    risk_tolerance: float
    #: The unknown-cell policy used (one of :data:`UNKNOWN_POLICIES`).
    unknown: str
    unknown_horizon_s: float
    source: str
    robot_id: str
    stamp_ns: int
    sequence: int
    age_ms: float
    map_from_grid: Pose
    check_ms: float
    #: float64 ``[N, 3]``: the poses sent (filled by the client; ``None`` from ``from_pb``).
    poses: Optional[np.ndarray] = None

    @property
    def unsafe_xy(self) -> np.ndarray:
        """float64 ``[K, 2]``: the centres (x, y, grid frame) of ``unsafe_cells``."""
        return np.stack([self.unsafe_cells["x_m"], self.unsafe_cells["y_m"]], axis=1).reshape(-1, 2)

    @classmethod
    def from_pb(cls, r: pb.CheckPathResponse) -> "PathCheck":
        def cells(cs: Sequence[pb.PathCell]) -> np.ndarray:
            return np.array([(c.row, c.col, c.x_m, c.y_m, c.probability, c.inside) for c in cs], dtype=PATH_CELL_DTYPE)

        return cls(
            probabilities=np.array([p.probability for p in r.poses], dtype=np.float64),
            safe=np.array([p.safe for p in r.poses], dtype=bool),
            first_unsafe=int(r.first_unsafe) if r.HasField("first_unsafe") else None,
            path_probability=r.path_probability,
            is_safe=r.safe,
            unsafe_cells=cells(r.unsafe_cells),
            unsafe_cells_truncated=r.unsafe_cells_truncated,
            worst_cells=cells([p.worst_cell for p in r.poses]),
            cells=np.array([p.cells for p in r.poses], dtype=np.uint32),
            unknown_cells=np.array([p.unknown_cells for p in r.poses], dtype=np.uint32),
            outside_cells=np.array([p.outside_cells for p in r.poses], dtype=np.uint32),
            footprint=np.array([(v.x_m, v.y_m) for v in r.footprint], dtype=np.float64).reshape(-1, 2),
            combine=_COMBINE_NAMES.get(r.combine, str(r.combine)),
            profile_name=r.profile_name,
            thresholds={t.feature: t.critical for t in r.thresholds},
            method=_METHOD_NAMES.get(r.method, str(r.method)),
            risk_tolerance=r.risk_tolerance,
            unknown=_UNKNOWN_POLICY_NAMES.get(r.unknown, str(r.unknown)),
            unknown_horizon_s=r.unknown_horizon_s,
            source=r.source,
            robot_id=r.robot_id,
            stamp_ns=int(r.stamp_ns),
            sequence=int(r.sequence),
            age_ms=r.age_ms,
            map_from_grid=Pose.from_pb(r.map_from_grid),
            check_ms=r.check_ms,
        )


# --------------------------------------------------------------------------
# requests


def points_array(points: Any, what: str = "points") -> np.ndarray:
    """``points`` as a C-contiguous float32 ``[n, 3]`` array. A ``[n, k]``
    array with ``k > 3`` (e.g. x, y, z, intensity) keeps its first three
    columns; a flat array of ``3n`` values is reshaped. Finiteness is left
    to the service, whose error names the field."""
    a = np.asarray(points, dtype=np.float32)
    if a.ndim == 1 and a.size % 3 == 0:
        a = a.reshape(-1, 3)
    if a.ndim != 2 or a.shape[1] < 3:
        raise ValueError(f"{what} must be an [n, 3] array of x, y, z (m), got shape {a.shape}")
    return np.ascontiguousarray(a[:, :3])


def point_cloud_pb(points: Any, stamp_ns: int = 0, frame_id: str = "") -> pb.PointCloud:
    """A ``PointCloud`` message; the coordinates are written as one packed
    field (fast for 100k+ points)."""
    xyz = points_array(points)
    msg = pb.PointCloud(stamp_ns=int(stamp_ns), frame_id=frame_id)
    msg.MergeFromString(_packed_floats(1, xyz))
    return msg


def limits_pb(
    profile: Optional[str] = None,
    critical: Optional[Mapping[str, float]] = None,
    weights: Optional[Mapping[str, float]] = None,
    inscribed_radius_m: Optional[float] = None,
) -> pb.RobotLimits:
    """A preset (``profile="spot"``) or custom limits (``critical={"step":
    0.3, ...}``, optional ``weights`` for the deterministic method and
    ``inscribed_radius_m`` for Nav2 inflation). Neither: ``"spot"``."""
    if critical is not None:
        if profile is not None:
            raise ValueError("give either profile or critical, not both")
        weights = dict(weights or {})
        extra = set(weights) - set(critical)
        if extra:
            raise ValueError(f"weights for features without a critical value: {sorted(extra)}")
        custom = pb.CustomLimits(
            thresholds=[pb.FeatureThreshold(feature=f, critical=float(c), weight=float(weights.get(f, 0.0))) for f, c in critical.items()],
            inscribed_radius_m=float(inscribed_radius_m or 0.0),
        )
        return pb.RobotLimits(custom=custom)
    if weights or inscribed_radius_m:
        raise ValueError("weights and inscribed_radius_m go with critical=...; a profile carries its own")
    return pb.RobotLimits(profile=profile or "spot")


def method_pb(method: Union[str, int]) -> int:
    if isinstance(method, int):
        return method
    try:
        return _METHODS[method]
    except KeyError:
        raise ValueError(f"method must be one of {list(_METHODS)}, got {method!r}") from None


def encoding_pb(encoding: Union[str, int]) -> int:
    if isinstance(encoding, int):
        return encoding
    try:
        return _ENCODINGS[encoding]
    except KeyError:
        raise ValueError(f"encoding must be one of {list(_ENCODINGS)}, got {encoding!r}") from None


def unknown_policy_pb(unknown: Union[str, int, None]) -> int:
    """The ``UnknownPolicy`` enum value of a policy name (``None``: the
    service's default, ``"unknown"``). Raises ``ValueError`` naming the
    allowed values."""
    if unknown is None:
        return pb.UNKNOWN_POLICY_DEFAULT
    if isinstance(unknown, int) and not isinstance(unknown, bool):
        return unknown
    try:
        return _UNKNOWN_POLICIES[unknown]  # type: ignore[index]
    except (KeyError, TypeError):
        raise ValueError(f"unknown must be one of {list(UNKNOWN_POLICIES)} (or None for the service default), got {unknown!r}") from None


def unknown_horizon_pb(unknown_horizon_s: Optional[float]) -> float:
    """``unknown_horizon_s`` as the message field: seconds > 0 (the service
    accepts up to 3600); ``None``: the service's default (10 s), sent as 0."""
    if unknown_horizon_s is None:
        return 0.0
    try:
        h = float(unknown_horizon_s)
    except (TypeError, ValueError):
        raise ValueError(f"unknown_horizon_s must be a number of seconds, got {unknown_horizon_s!r}") from None
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"unknown_horizon_s must be finite and > 0 s (None for the service default, 10 s), got {unknown_horizon_s!r}")
    return h


def pose_covariance(covariance: Any, what: str = "covariance") -> list:
    """A pose covariance as the 36 values of ``map_from_sensor_covariance``:
    from 36 numbers or a ``[6, 6]`` array, row-major in ROS order (x, y, z
    in the map frame, then rotation about its x, y, z axes; m², m·rad,
    rad²). Checks the shape and that every value is finite; the service
    checks the rest (symmetry, variance ranges, correlations)."""
    a = np.asarray(covariance, dtype=np.float64)
    if a.shape not in ((36,), (6, 6)):
        raise ValueError(f"{what} must be 36 numbers or a 6x6 array (row-major, ROS order x, y, z, rot x, rot y, rot z), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{what} must be finite, got {int((~np.isfinite(a)).sum())} non-finite values")
    return a.ravel().tolist()


def region_box_pb(box: Any, cell_m: Optional[float] = None) -> pb.RegionBox:
    """A ``RegionBox``: ``box`` ``(x_min, y_min, x_max, y_max)`` (m, map
    frame), ``cell_m`` the answer's cell edge (``None``: the map's cell
    size, sent as 0). Checks only that these are numbers (``ValueError``);
    the service refuses an inverted or non-finite box (naming ``region``)
    and a ``cell_m`` that is not a whole multiple of the map's cell size
    (naming ``cell_m``)."""
    try:
        v = [float(x) for x in box]
    except (TypeError, ValueError):
        raise ValueError(f"region must be 4 numbers (x_min, y_min, x_max, y_max), got {box!r:.80}") from None
    if len(v) != 4:
        raise ValueError(f"region must be 4 numbers (x_min, y_min, x_max, y_max), got {len(v)}")
    try:
        c = 0.0 if cell_m is None else float(cell_m)
    except (TypeError, ValueError):
        raise ValueError(f"cell_m must be a number of metres or None, got {cell_m!r}") from None
    return pb.RegionBox(x_min_m=v[0], y_min_m=v[1], x_max_m=v[2], y_max_m=v[3], cell_m=c)


def traversability_request(
    robot: Optional[str] = None,
    *,
    source: str = "fused",
    region: Any = None,
    cell_m: Optional[float] = None,
    feature_map: Optional[Union[FeatureMap, pb.FeatureMap]] = None,
    profile: Optional[str] = None,
    critical: Optional[Mapping[str, float]] = None,
    weights: Optional[Mapping[str, float]] = None,
    inscribed_radius_m: Optional[float] = None,
    method: Union[str, int] = "probabilistic",
    risk: float = 0.1,
    encoding: Union[str, int] = "nav2",
    ros_layout: bool = False,
    unknown: Union[str, int, None] = None,
    unknown_horizon_s: Optional[float] = None,
) -> pb.TraversabilityRequest:
    """A ``TraversabilityRequest``: of ``robot``'s fused (``source="fused"``)
    or latest single-scan (``"latest"``) map, of a world box of its map
    (``region=(x_min, y_min, x_max, y_max)``, optional ``cell_m``; then
    ``source`` is ``"region"`` or left at its default), or of
    ``feature_map`` sent inline (then ``robot`` is not given). ``unknown``:
    the policy for cells not measured within ``unknown_horizon_s`` seconds
    (see :data:`UNKNOWN_POLICIES`; ``None``: the service's defaults; a
    region's cells are measured when they ever had points)."""
    req = pb.TraversabilityRequest(
        limits=limits_pb(profile, critical, weights, inscribed_radius_m),
        method=method_pb(method),
        risk_tolerance=float(risk),
        encoding=encoding_pb(encoding),
        ros_layout=bool(ros_layout),
        unknown=unknown_policy_pb(unknown),
        unknown_horizon_s=unknown_horizon_pb(unknown_horizon_s),
    )
    if cell_m is not None and region is None:
        raise ValueError("cell_m goes with region=(x_min, y_min, x_max, y_max)")
    if feature_map is not None:
        if robot is not None or region is not None:
            raise ValueError("give either robot (and region) or feature_map, not both")
        req.inline_map.CopyFrom(feature_map.to_pb() if isinstance(feature_map, FeatureMap) else feature_map)
    elif robot is None:
        raise ValueError("give robot (with source='fused', 'latest' or 'region') or feature_map")
    elif region is not None or source == "region":
        if region is None:
            raise ValueError("source='region' needs region=(x_min, y_min, x_max, y_max)")
        if source not in ("fused", "region"):
            raise ValueError(f"region=... is the source; source must be 'region' (or left out), got {source!r}")
        req.region.CopyFrom(pb.RegionSource(robot_id=robot, box=region_box_pb(region, cell_m)))
        return req
    elif source == "fused":
        req.fused_robot = robot
    elif source == "latest":
        req.latest_robot = robot
    else:
        raise ValueError(f"source must be one of {list(_SOURCES)}, got {source!r}")
    return req


def _number_array(value: Any, what: str, cols: int, min_rows: int, hint: str) -> np.ndarray:
    """``value`` as a finite float64 ``[n, cols]`` array with ``n >= min_rows``."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be an [n, {cols}] array-like of numbers ({hint}), got {value!r:.80}") from None
    if a.ndim != 2 or a.shape[1] != cols or a.shape[0] < min_rows:
        raise ValueError(f"{what} must be an [n, {cols}] array ({hint}) with n >= {min_rows}, got shape {a.shape}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{what}[{i}] must be finite, got {a[i].tolist()}")
    return a


def path_poses(poses: Any) -> np.ndarray:
    """``poses`` (``[N, 3]`` array-like of ``(x_m, y_m, yaw_rad)``, grid
    frame, ``N >= 1``, finite) as float64 ``[N, 3]``; ``ValueError``
    naming ``poses`` otherwise."""
    return _number_array(poses, "poses", 3, 1, "x_m, y_m, yaw_rad per pose")


def path_footprint(footprint: Any) -> np.ndarray:
    """``footprint`` (a polygon, ``[M, 2]`` array-like of body-frame
    ``(x_m, y_m)``, 3 to 64 finite vertices, either winding, non-zero area)
    as float64 ``[M, 2]``; ``ValueError`` naming ``footprint`` otherwise.
    The service checks the rest (each vertex within 5 m of the body origin)."""
    a = _number_array(footprint, "footprint", 2, 3, "x_m, y_m per vertex, body frame")
    if len(a) > MAX_FOOTPRINT_VERTICES:
        raise ValueError(f"footprint must have 3 to {MAX_FOOTPRINT_VERTICES} vertices, got {len(a)}")
    x, y = a[:, 0], a[:, 1]
    if 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))) < 1e-6:
        raise ValueError("footprint has no area (its vertices lie on a line or a point)")
    return a


def combine_pb(combine: Union[str, int, None]) -> int:
    """The ``PathCombine`` enum value of ``"worst_cell"`` / ``"independent"``
    (``None``: the service's default, ``worst_cell``)."""
    if combine is None:
        return pb.PATH_COMBINE_DEFAULT
    if isinstance(combine, int) and not isinstance(combine, bool):
        return combine
    try:
        return _COMBINES[combine]  # type: ignore[index]
    except (KeyError, TypeError):
        raise ValueError(f"combine must be one of {list(PATH_COMBINES)} (or None for the service default), got {combine!r}") from None


def check_path_request(
    robot: Optional[str],
    poses: Any,
    *,
    footprint: Any = None,
    combine: Union[str, int, None] = None,
    **query: Any,
) -> pb.CheckPathRequest:
    """A ``CheckPathRequest``: ``poses`` (see :func:`path_poses`), an
    optional ``footprint`` (see :func:`path_footprint`; ``None``: the
    profile's rectangle), ``combine`` (see :data:`PATH_COMBINES`) and the
    map, limits, method, risk and unknown-cell policy as
    :func:`traversability_request` takes them (``query``: ``source``,
    ``feature_map``, ``profile``, ``critical``, ``weights``, ``method``,
    ``risk``, ``unknown``, ``unknown_horizon_s``). Everything is checked
    before a message is built (``ValueError`` naming the argument)."""
    xyyaw = path_poses(poses)
    fp = None if footprint is None else path_footprint(footprint)
    req = pb.CheckPathRequest(query=traversability_request(robot, encoding="probability", **query), combine=combine_pb(combine))
    req.poses.extend(pb.PathPose(x_m=x, y_m=y, yaw_rad=t) for x, y, t in xyyaw.tolist())
    if fp is not None:
        req.footprint.extend(pb.FootprintPoint(x_m=x, y_m=y) for x, y in fp.tolist())
    return req


# --------------------------------------------------------------------------
# fast packed floats


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _packed_floats(field_number: int, values: np.ndarray) -> bytes:
    """The wire bytes of a packed ``repeated float`` field."""
    raw = np.ascontiguousarray(values, dtype="<f4").tobytes()
    if not raw:
        return b""
    return _varint((field_number << 3) | 2) + _varint(len(raw)) + raw


def _floats(values: Sequence[float], expected: int, what: str) -> np.ndarray:
    a = np.array(values, dtype=np.float32)  # upb containers convert in C
    if a.size != expected:
        raise ValueError(f"{what} has {a.size} values, the grid has {expected} cells")
    return a


__all__ = [
    "FEATURES",
    "UNITS",
    "NAV2_INSCRIBED",
    "NAV2_LETHAL",
    "NAV2_UNKNOWN",
    "OCCUPANCY_UNKNOWN",
    "UNKNOWN_POLICIES",
    "PATH_COMBINES",
    "PATH_CELL_DTYPE",
    "MAX_FOOTPRINT_VERTICES",
    "Pose",
    "PoseLike",
    "Grid",
    "FeatureMap",
    "FusedMap",
    "Region",
    "CostMap",
    "RobotStatus",
    "IngestResult",
    "ModelInfo",
    "PathCheck",
    "points_array",
    "point_cloud_pb",
    "limits_pb",
    "unknown_policy_pb",
    "unknown_horizon_pb",
    "pose_covariance",
    "region_box_pb",
    "traversability_request",
    "path_poses",
    "path_footprint",
    "combine_pb",
    "check_path_request",
]

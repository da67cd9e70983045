"""The gRPC client of the ``unrealnet.v1.Unrealnet`` service, with typed
helpers that take and return numpy arrays.

    from unrealnet_client import Client
    with Client("127.0.0.1:50051") as c:
        fm = c.predict(points)               # FeatureMap, mean/stddev [7, N, N]
        c.ingest("spot1", points, pose=((0, 0, 0.5), (0, 0, 0, 1)))
        cm = c.traversability("spot1", profile="spot", encoding="nav2")
        print(cm.values.shape, cm.sequence, cm.unknown_cells)
        free = c.traversability("spot1", unknown="free")   # exploration: unseen = free
        rg = c.region("spot1", (-20, -5, 20, 5), cell_m=0.1)  # beyond the window
        print(rg.map.grid, rg.map.layer("elevation").shape)
        old = c.traversability("spot1", region=(-20, -5, 20, 5), encoding="occupancy", ros_layout=True)
        pc = c.check_path("spot1", [(0, 0, 0), (0.5, 0, 0), (1.0, 0, 0)], profile="spot", risk=0.1)
        print(pc.probabilities, pc.first_unsafe, pc.path_probability)
"""

from __future__ import annotations

import json
import time
from typing import Any, Iterator, Mapping, Optional

import grpc
import numpy as np

from ._pb.unrealnet.v1 import unrealnet_pb2 as pb
from ._pb.unrealnet.v1 import unrealnet_pb2_grpc as pb_grpc
from .errors import UnrealnetError
from .types import (
    CostMap,
    FeatureMap,
    FusedMap,
    Grid,
    IngestResult,
    ModelInfo,
    PathCheck,
    Pose,
    PoseLike,
    Region,
    RobotStatus,
    check_path_request,
    encoding_pb,
    limits_pb,
    method_pb,
    point_cloud_pb,
    pose_covariance,
    region_box_pb,
    traversability_request,
    unknown_horizon_pb,
    unknown_policy_pb,
)

#: The service accepts messages up to 64 MiB; so does the client.
MAX_MESSAGE_BYTES = 64 << 20


def _timings(t: pb.StageTimings) -> dict:
    return {
        "preprocess": t.preprocess_ms,
        "inference": t.inference_ms,
        "serialize": t.serialize_ms,
        "fusion": t.fusion_ms,
        "traversability": t.traversability_ms,
    }


class CostMapStream:
    """The cost maps of a robot's fused map, one per update (from
    :meth:`Client.subscribe_cost_maps`). Iterate it; :meth:`cancel` (or
    leaving a ``with`` block) ends it, after which iteration stops."""

    def __init__(self, call: Any):
        self._call = call
        self._cancelled = False

    def __iter__(self) -> Iterator[CostMap]:
        return self

    def __next__(self) -> CostMap:
        try:
            msg = next(self._call)
        except StopIteration:
            raise
        except grpc.RpcError as e:
            if self._cancelled or e.code() == grpc.StatusCode.CANCELLED:
                raise StopIteration from None
            raise UnrealnetError.from_rpc(e) from None
        return CostMap.from_pb(msg)

    def cancel(self) -> None:
        self._cancelled = True
        self._call.cancel()

    def __enter__(self) -> "CostMapStream":
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.cancel()


class Client:
    """A connection to the service's gRPC endpoint.

    ``timeout`` (seconds) is the deadline of each unary call (``None``: no
    deadline); cost-map streams have none. Every call raises
    :class:`~unrealnet_client.UnrealnetError` (with ``code`` and
    ``message``) when the service refuses it or cannot be reached.
    """

    def __init__(self, address: str = "127.0.0.1:50051", *, timeout: Optional[float] = 30.0, options: Optional[list] = None):
        opts = [
            ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
            ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
        ]
        opts.extend(options or [])
        self.address = address
        self.timeout = timeout
        self._channel = grpc.insecure_channel(address, options=opts)
        self.stub = pb_grpc.UnrealnetStub(self._channel)

    # -- plumbing --------------------------------------------------------

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()

    def wait_ready(self, timeout: float = 10.0) -> None:
        """Blocks until the channel is connected (raises ``UNAVAILABLE`` after
        ``timeout`` s)."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise UnrealnetError(grpc.StatusCode.UNAVAILABLE, f"no gRPC server at {self.address} after {timeout} s") from None

    def _call(self, method: Any, request: Any, timeout: Optional[float] = None) -> Any:
        try:
            return method(request, timeout=timeout if timeout is not None else self.timeout)
        except grpc.RpcError as e:
            raise UnrealnetError.from_rpc(e) from None

    # -- calls -----------------------------------------------------------

    def predict(self, points: Any, map_from_sensor: Optional[PoseLike] = None, *, stamp_ns: int = 0, frame_id: str = "", timeout: Optional[float] = None) -> FeatureMap:
        """Runs the network on one cloud (sensor frame, ``[n, 3]`` float32
        metres; extra columns are ignored). ``map_from_sensor``: the sensor's
        pose, of which only roll and pitch are used, to level the cloud into
        the gravity-aligned frame G; without it the sensor is taken as level.

        Returns the prediction on the model's grid in G, with
        ``points_used``, ``points_outside_*``, ``model_version`` and
        ``timings_ms`` filled.
        """
        req = pb.PredictFeaturesRequest(cloud=point_cloud_pb(points, stamp_ns, frame_id))
        if map_from_sensor is not None:
            req.map_from_sensor.CopyFrom(Pose.of(map_from_sensor).to_pb())
        r = self._call(self.stub.PredictFeatures, req, timeout)
        fm = FeatureMap.from_pb(r.map)
        fm.points_used = int(r.points_used)
        fm.points_outside_grid = int(r.points_outside_grid)
        fm.points_outside_height_range = int(r.points_outside_height_range)
        fm.model_version = r.model_version
        fm.timings_ms = _timings(r.timings)
        return fm

    def traversability(
        self,
        robot: Optional[str] = None,
        *,
        source: str = "fused",
        feature_map: Optional[FeatureMap] = None,
        profile: Optional[str] = None,
        critical: Optional[Mapping[str, float]] = None,
        weights: Optional[Mapping[str, float]] = None,
        inscribed_radius_m: Optional[float] = None,
        method: str = "probabilistic",
        risk: float = 0.1,
        encoding: str = "nav2",
        ros_layout: bool = False,
        unknown: Optional[str] = None,
        unknown_horizon_s: Optional[float] = None,
        region: Any = None,
        cell_m: Optional[float] = None,
        timeout: Optional[float] = None,
    ) -> CostMap:
        """Traversability of ``robot``'s fused map (``source="fused"``), its
        latest single-scan prediction (``"latest"``), or of ``feature_map``
        (e.g. from :meth:`predict`), for a preset (``profile="spot"`` or
        ``"aliengo"``) or custom limits (``critical={"step": 0.3, ...}``;
        features not listed do not limit). ``risk``: accepted probability of
        failure in (0, 1]. ``encoding``: ``"nav2"`` (uint8), ``"probability"``
        (float32) or ``"occupancy"`` (int8). With neither profile nor
        critical, ``"spot"``.

        ``unknown``: what the cells that are not measured (no points within
        ``unknown_horizon_s`` seconds, on the robot's clock, before the
        map's latest scan; a ``"latest"`` map: no points in its scan) are:
        ``"unknown"`` (NaN / Nav2 255 / OccupancyGrid -1), ``"lethal"``
        (0 / 254 / 100), ``"inferred"`` (costed from the network's inferred
        values) or ``"free"`` (1 / 0 / 0); ``None``: the service's default,
        ``"unknown"``. ``unknown_horizon_s``: seconds in (0, 3600];
        ``None``: the service's default, 10 s. Both are checked before
        anything is sent (``ValueError``); the answer's ``unknown``,
        ``unknown_horizon_s``, ``unknown_cells`` and ``unmeasured_cells``
        say what was used and how many cells it decided.

        ``region=(x_min, y_min, x_max, y_max)`` (m, map frame; with an
        optional ``cell_m``): the cost map of that world box of ``robot``'s
        map, beyond its window, on the grid :meth:`region` answers; its
        cells are measured when they ever had points (the horizon does not
        apply)."""
        req = traversability_request(
            robot,
            source=source,
            region=region,
            cell_m=cell_m,
            feature_map=feature_map,
            profile=profile,
            critical=critical,
            weights=weights,
            inscribed_radius_m=inscribed_radius_m,
            method=method,
            risk=risk,
            encoding=encoding,
            ros_layout=ros_layout,
            unknown=unknown,
            unknown_horizon_s=unknown_horizon_s,
        )
        return CostMap.from_pb(self._call(self.stub.QueryTraversability, req, timeout))

    def check_path(
        self,
        robot: Optional[str],
        poses: Any,
        *,
        profile: Optional[str] = None,
        critical: Optional[Mapping[str, float]] = None,
        weights: Optional[Mapping[str, float]] = None,
        risk: float = 0.1,
        footprint: Any = None,
        unknown: Optional[str] = None,
        source: str = "fused",
        feature_map: Optional[FeatureMap] = None,
        method: str = "probabilistic",
        combine: Optional[str] = None,
        unknown_horizon_s: Optional[float] = None,
        timeout: Optional[float] = None,
    ) -> PathCheck:
        """Is this path safe for my robot at my risk? Per pose, the
        probability that the robot's whole footprint is traversable on
        ``robot``'s fused map (``source="fused"``), its latest single-scan
        prediction (``"latest"``) or ``feature_map`` (then ``robot`` is
        ``None``); the first unsafe pose; the cells that made it unsafe.

        ``poses``: ``[N, 3]`` array-like of ``(x_m, y_m, yaw_rad)``,
        ``N >= 1``, in the frame of the queried map's grid (a fused map:
        the robot's map frame; yaw about +z from +x). ``footprint``: the
        robot's polygon, ``[M, 2]`` array-like of body-frame ``(x_m, y_m)``
        (x forward, y left), 3 to 64 vertices, either winding; ``None``: the
        profile's rectangle (spot 1.1 x 0.5 m, aliengo 0.65 x 0.31 m).
        ``combine``: ``"worst_cell"`` (``None``, the service's default: the
        worst cell under the footprint) or ``"independent"`` (the product of
        the cells' probabilities).

        ``profile`` / ``critical`` / ``weights``, ``method``, ``risk``,
        ``unknown`` and ``unknown_horizon_s`` as for :meth:`traversability`.
        A pose is safe when its probability is at least ``1 - risk``; a
        pose over cells that are not measured (or off the grid) is unsafe
        unless ``unknown="free"`` (the default ``"unknown"`` and
        ``"lethal"`` both count them as probability 0; ``"inferred"``
        costs them from the network's inferred values).

        Poses, footprint, combine and the unknown-cell arguments are checked
        before anything is sent (``ValueError`` naming the argument); the
        service's refusals raise :class:`UnrealnetError`."""
        req = check_path_request(
            robot,
            poses,
            footprint=footprint,
            combine=combine,
            source=source,
            feature_map=feature_map,
            profile=profile,
            critical=critical,
            weights=weights,
            method=method,
            risk=risk,
            unknown=unknown,
            unknown_horizon_s=unknown_horizon_s,
        )
        result = PathCheck.from_pb(self._call(self.stub.CheckPath, req, timeout))
        result.poses = np.array([(p.x_m, p.y_m, p.yaw_rad) for p in req.poses], dtype=np.float64)
        return result

    def fused_map(self, robot: str, *, timeout: Optional[float] = None) -> FusedMap:
        """A snapshot of ``robot``'s fused map, with its evidence per cell
        (``seen_count``, ``seen_age_s``) and ``measured_cells``."""
        return FusedMap.from_pb(self._call(self.stub.GetFusedMap, pb.GetFusedMapRequest(robot_id=robot), timeout))

    def region(self, robot: str, box: Any, *, cell_m: Optional[float] = None, timeout: Optional[float] = None) -> Region:
        """``robot``'s map over the world box ``box`` = ``(x_min, y_min,
        x_max, y_max)`` (m, map frame), from its window and the tiles of
        what scrolled out of it, at the map's cell size (``cell_m=None``)
        or a whole multiple of it. The answer's ``map`` is the square grid
        around the box (on the world lattice: the extra cells along the
        shorter side hold what the map has there): heights block means
        (stddev the mean of the cells'), step / slopes / roughness block
        maxima, NaN where nothing was mapped, ``map.observed`` where a cell
        ever had points. An inverted or non-finite box raises
        ``INVALID_ARGUMENT`` naming ``region``, a ``cell_m`` that is not a
        whole multiple one naming ``cell_m``."""
        req = pb.GetRegionRequest(robot_id=robot, box=region_box_pb(box, cell_m))
        b = req.box
        return Region.from_pb(self._call(self.stub.GetRegion, req, timeout), (b.x_min_m, b.y_min_m, b.x_max_m, b.y_max_m))

    def robots(self, *, timeout: Optional[float] = None) -> list:
        """The robots the service knows (``list[RobotStatus]``)."""
        r = self._call(self.stub.ListRobots, pb.ListRobotsRequest(), timeout)
        return [RobotStatus.from_pb(s) for s in r.robots]

    def robot(self, robot: str, *, timeout: Optional[float] = None) -> Optional[RobotStatus]:
        """One robot's status, or ``None`` if the service does not know it."""
        return next((r for r in self.robots(timeout=timeout) if r.robot_id == robot), None)

    def model_info(self, *, timeout: Optional[float] = None) -> ModelInfo:
        """The loaded model and its metadata."""
        m = self._call(self.stub.GetModelInfo, pb.GetModelInfoRequest(), timeout)
        try:
            meta = json.loads(m.metadata_json) if m.metadata_json else {}
        except ValueError:
            meta = {"raw": m.metadata_json}
        return ModelInfo(m.name, m.model_version, Grid.from_pb(m.grid), tuple(m.features), tuple(m.units), meta, m.path,
                         m.sha256, m.trav_calibration_applied, m.trav_dependence or "independent")

    def ingest(
        self,
        robot: str,
        points: Any,
        stamp_ns: Optional[int] = None,
        pose: Optional[PoseLike] = None,
        *,
        covariance: Any = None,
        frame_id: str = "",
        timeout: Optional[float] = None,
    ) -> IngestResult:
        """Sends one cloud (sensor frame) into ``robot``'s pipeline and returns
        once it is fused. ``pose``: the sensor's pose in the robot's map frame
        at ``stamp_ns`` (default: now); ``None`` uses the latest pose the
        service received for the robot (or identity).

        ``covariance``: the uncertainty of ``pose`` (only with it), 36
        numbers or a ``[6, 6]`` array, row-major in ROS order (x, y, z in the
        map frame, then rotation about its x, y, z axes; m², m·rad, rad²);
        ``None``: the pose is taken as exact. Its shape and finiteness are
        checked here (``ValueError``), the rest by the service."""
        if covariance is not None and pose is None:
            raise ValueError("covariance is of the pose sent with the cloud: give pose=... with it")
        cov = None if covariance is None else pose_covariance(covariance)
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        req = pb.RobotCloud(robot_id=robot, cloud=point_cloud_pb(points, stamp, frame_id))
        if pose is not None:
            req.map_from_sensor.CopyFrom(Pose.of(pose).to_pb())
        if cov is not None:
            req.map_from_sensor_covariance.extend(cov)
        r = self._call(self.stub.IngestCloud, req, timeout)
        return IngestResult(r.robot_id, int(r.sequence), int(r.cells_updated), _timings(r.timings))

    def subscribe_cost_maps(
        self,
        robot: str,
        *,
        profile: Optional[str] = None,
        critical: Optional[Mapping[str, float]] = None,
        weights: Optional[Mapping[str, float]] = None,
        inscribed_radius_m: Optional[float] = None,
        method: str = "probabilistic",
        risk: float = 0.1,
        encoding: str = "nav2",
        ros_layout: bool = False,
        unknown: Optional[str] = None,
        unknown_horizon_s: Optional[float] = None,
        wait: bool = True,
    ) -> CostMapStream:
        """Cost maps of ``robot``'s fused map, one each time it is updated
        after the subscription (arguments as :meth:`traversability`). The
        robot must be known to the service (``NOT_FOUND`` otherwise).

        With ``wait`` (default) this returns once the service has accepted
        the subscription, so an update made after it is not missed; errors
        in the request are raised here.
        """
        req = pb.SubscribeCostMapsRequest(
            robot_id=robot,
            limits=limits_pb(profile, critical, weights, inscribed_radius_m),
            method=method_pb(method),
            risk_tolerance=float(risk),
            encoding=encoding_pb(encoding),
            ros_layout=bool(ros_layout),
            unknown=unknown_policy_pb(unknown),
            unknown_horizon_s=unknown_horizon_pb(unknown_horizon_s),
        )
        call = self.stub.SubscribeCostMaps(req)
        if wait:
            try:
                call.initial_metadata()  # the service subscribes before its response headers
            except grpc.RpcError as e:
                raise UnrealnetError.from_rpc(e) from None
            if call.done():
                code = call.code()
                if code is not None and code != grpc.StatusCode.OK:
                    raise UnrealnetError(code, call.details() or "")
        return CostMapStream(call)


__all__ = ["Client", "CostMapStream", "MAX_MESSAGE_BYTES"]

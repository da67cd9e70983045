"""The Zenoh side of the service: robots publish clouds and poses, planners
receive the cost maps the service publishes, or query one.

Keys (``{p}`` = ``key_prefix``, default ``unrealnet``):

* ``{p}/robots/{robot}/cloud``: robot -> service, ``unrealnet.v1.RobotCloud``
* ``{p}/robots/{robot}/pose``: robot -> service, ``unrealnet.v1.RobotPose``
* ``{p}/robots/{robot}/costmap``: service -> all, ``TraversabilityResponse``
  (Nav2 costs of the fused map for the service's ``zenoh.publish_profile``)
* ``{p}/query/costmap``: queryable, ``TraversabilityRequest`` ->
  ``TraversabilityResponse`` or an error reply ``{"code", "message"}``
* ``{p}/query/path``: queryable, ``CheckPathRequest`` ->
  ``CheckPathResponse`` or an error reply as above

    from unrealnet_client import RobotPublisher
    with RobotPublisher("spot1", connect="tcp/127.0.0.1:7447") as pub:
        pub.publish_pose(stamp_ns, ((0, 0, 0.5), (0, 0, 0, 1)))
        pub.publish_cloud(points, stamp_ns)   # uses the latest pose
        pub.publish_pose(stamp_ns, pose, covariance=np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-3]))
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any, Callable, Optional, Sequence, Union

import grpc
import numpy as np
import zenoh

from ._pb.unrealnet.v1 import unrealnet_pb2 as pb
from .errors import UnrealnetError
from .types import CostMap, PathCheck, Pose, PoseLike, check_path_request, point_cloud_pb, pose_covariance, traversability_request

log = logging.getLogger(__name__)


def _endpoints(v: Union[str, Sequence[str], None]) -> list:
    if v is None:
        return []
    return [v] if isinstance(v, str) else list(v)


#: Transmit-queue batches of a session that publishes scans (see
#: :func:`zenoh_config`).
SCAN_PUBLISHER_TX_BATCHES = 16
#: Longest wait, µs, to queue every fragment of one scan (one period at 10 Hz).
SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US = 100_000


def zenoh_config(
    connect: Union[str, Sequence[str], None] = "tcp/127.0.0.1:7447",
    *,
    mode: str = "peer",
    listen: Union[str, Sequence[str], None] = None,
    multicast_scouting: bool = False,
) -> "zenoh.Config":
    """A Zenoh config: ``mode`` ``"peer"`` or ``"client"``, explicit
    endpoints, multicast scouting off (as the service's default), and the
    transmit queue of a scan publisher: room for 16 batches of 64 KiB and up
    to 100 ms to queue every fragment of one message before congestion
    control DROP drops it (Zenoh's defaults, 2 batches and 50 ms, drop a
    68k-point cloud, about 27 batches, whenever the robot's CPU is busy for
    that long; the Rust robots use the same values,
    ``unrealnet_api::zenoh::scan_publisher_config``)."""
    if mode not in ("peer", "client"):
        raise ValueError(f"mode must be 'peer' or 'client', got {mode!r}")
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("connect/endpoints", json.dumps(_endpoints(connect)))
    if mode == "peer":
        c.insert_json5("listen/endpoints", json.dumps(_endpoints(listen)))
    c.insert_json5("scouting/multicast/enabled", "true" if multicast_scouting else "false")
    c.insert_json5("transport/link/tx/queue/size/data", str(SCAN_PUBLISHER_TX_BATCHES))
    c.insert_json5(
        "transport/link/tx/queue/congestion_control/drop/max_wait_before_drop_fragments",
        str(SCAN_PUBLISHER_MAX_WAIT_FRAGMENTS_US),
    )
    return c


class ZenohNode:
    """A Zenoh session on the service's keys: receive published cost maps
    (:meth:`subscribe_costmaps`), query one (:meth:`query_costmap`) or ask
    whether a path is safe (:meth:`query_path`).

    ``session``: an already open ``zenoh.Session`` to use (not closed by
    :meth:`close`); otherwise one is opened from ``connect``, ``mode`` and
    ``listen`` (see :func:`zenoh_config`).
    """

    def __init__(
        self,
        connect: Union[str, Sequence[str], None] = "tcp/127.0.0.1:7447",
        key_prefix: str = "unrealnet",
        *,
        mode: str = "peer",
        listen: Union[str, Sequence[str], None] = None,
        session: Optional["zenoh.Session"] = None,
    ):
        self.key_prefix = key_prefix
        self._own_session = session is None
        if session is None:
            try:
                session = zenoh.open(zenoh_config(connect, mode=mode, listen=listen))
            except zenoh.ZError as e:  # client mode with no reachable endpoint, bad endpoint syntax
                raise UnrealnetError(grpc.StatusCode.UNAVAILABLE, f"cannot open the Zenoh session ({mode}, connect {_endpoints(connect)}): {e}") from None
        self.session = session
        self._subscribers: list = []
        self._lock = threading.Lock()

    # -- plumbing --------------------------------------------------------

    def key(self, *parts: str) -> str:
        return "/".join((self.key_prefix, *parts))

    def connected(self) -> bool:
        """Whether the session reaches another Zenoh node (peer or router)."""
        info = self.session.info
        return bool(info.peers_zid() or info.routers_zid())

    def wait_connected(self, timeout: float = 5.0) -> bool:
        """Waits until :meth:`connected` (``False`` after ``timeout`` s)."""
        end = time.monotonic() + timeout
        while not self.connected():
            if time.monotonic() > end:
                return False
            time.sleep(0.02)
        return True

    def close(self) -> None:
        with self._lock:
            subs, self._subscribers = self._subscribers, []
        for s in subs:
            try:
                s.undeclare()
            except Exception:  # already gone with the session
                pass
        if self._own_session and not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> "ZenohNode":
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()

    # -- cost maps ---------------------------------------------------------

    def subscribe_costmaps(self, robot: Optional[str], callback: Callable[[CostMap], Any]) -> Any:
        """Calls ``callback(CostMap)`` (on a Zenoh thread) for each cost map
        the service publishes for ``robot`` (``None`` or ``"*"``: every
        robot; the cost map's ``robot_id`` says which). Returns the Zenoh
        subscriber; ``.undeclare()`` it (or :meth:`close` this node) to stop."""
        key = self.key("robots", robot or "*", "costmap")

        def on_sample(sample: Any) -> None:
            try:
                msg = pb.TraversabilityResponse.FromString(sample.payload.to_bytes())
                cm = CostMap.from_pb(msg)
            except Exception as e:  # a foreign or corrupt payload
                log.warning("unrealnet: ignoring a bad cost map on %s: %s", sample.key_expr, e)
                return
            try:
                callback(cm)
            except Exception:
                log.exception("unrealnet: cost map callback failed")

        sub = self.session.declare_subscriber(key, on_sample)
        with self._lock:
            self._subscribers.append(sub)
        return sub

    def query_costmap(self, robot: Optional[str] = None, *, timeout: float = 10.0, **request_kwargs: Any) -> CostMap:
        """Asks the service's queryable for a cost map: the same arguments as
        :meth:`Client.traversability` (``source``, ``profile`` or
        ``critical``, ``method``, ``risk``, ``encoding``, ``ros_layout``,
        ``unknown``, ``unknown_horizon_s``, ``feature_map``). Raises :class:`UnrealnetError` on an error reply
        (its code and message) or when no service answers in ``timeout`` s
        (``UNAVAILABLE``)."""
        req = traversability_request(robot, **request_kwargs)
        return self._query("costmap", req.SerializeToString(), lambda b: CostMap.from_pb(pb.TraversabilityResponse.FromString(b)), timeout)

    def query_path(self, robot: Optional[str], poses: Any, *, timeout: float = 10.0, **request_kwargs: Any) -> PathCheck:
        """Asks the service's path queryable (``{p}/query/path``) whether a
        path is safe: the same arguments as :meth:`Client.check_path`
        (``poses``, ``footprint``, ``combine``, ``source``, ``profile`` or
        ``critical``, ``method``, ``risk``, ``unknown``,
        ``unknown_horizon_s``, ``feature_map``), checked before anything is
        sent (``ValueError``). Raises :class:`UnrealnetError` on an error
        reply (its code and message) or when no service answers in
        ``timeout`` s (``UNAVAILABLE``)."""
        req = check_path_request(robot, poses, **request_kwargs)
        result = self._query("path", req.SerializeToString(), lambda b: PathCheck.from_pb(pb.CheckPathResponse.FromString(b)), timeout)
        result.poses = np.array([(p.x_m, p.y_m, p.yaw_rad) for p in req.poses], dtype=np.float64)
        return result

    def _query(self, name: str, payload: bytes, parse: Callable[[bytes], Any], timeout: float) -> Any:
        """Queries ``{p}/query/{name}`` with ``payload``: ``parse`` of the
        first reply that parses, else the service's error reply raised."""
        key = self.key("query", name)
        replies = self.session.get(key, payload=payload, timeout=timeout)
        error: Optional[UnrealnetError] = None
        for reply in replies:
            ok = reply.ok
            if ok is not None:
                try:
                    return parse(ok.payload.to_bytes())
                except Exception as e:
                    error = UnrealnetError(grpc.StatusCode.INTERNAL, f"undecodable reply on {ok.key_expr}: {e}")
                    continue
            err = reply.err
            if err is not None and error is None:
                error = UnrealnetError.from_zenoh_reply(err.payload.to_bytes())
        if error is not None:
            raise error
        raise UnrealnetError(grpc.StatusCode.UNAVAILABLE,
                             f"no reply on {key} within {timeout} s: no service that serves this robot is connected "
                             "(a fleet group answers only for the robots of its zenoh.robots; is the owner up?)")


class RobotPublisher(ZenohNode):
    """Publishes one robot's clouds and poses to the service over Zenoh.

    ``congestion_control``: Zenoh's ``DROP`` (default: a slow link drops
    clouds instead of stalling the robot) or ``BLOCK``.
    """

    def __init__(
        self,
        robot_id: str,
        connect: Union[str, Sequence[str], None] = "tcp/127.0.0.1:7447",
        key_prefix: str = "unrealnet",
        *,
        mode: str = "peer",
        listen: Union[str, Sequence[str], None] = None,
        session: Optional["zenoh.Session"] = None,
        congestion_control: Optional["zenoh.CongestionControl"] = None,
    ):
        if not robot_id or "/" in robot_id or "*" in robot_id:
            raise ValueError(f"robot_id must be one key segment without wildcards, got {robot_id!r}")
        super().__init__(connect, key_prefix, mode=mode, listen=listen, session=session)
        self.robot_id = robot_id
        #: clouds published so far; each carries the next number so the
        #: service counts scans lost in transport
        self.sequence = 0
        cc = {} if congestion_control is None else {"congestion_control": congestion_control}
        self._cloud = self.session.declare_publisher(self.key("robots", robot_id, "cloud"), **cc)
        self._pose = self.session.declare_publisher(self.key("robots", robot_id, "pose"), **cc)

    def publish_cloud(self, points: Any, stamp_ns: Optional[int] = None, pose: Optional[PoseLike] = None, *, covariance: Any = None, frame_id: str = "") -> None:
        """Publishes a cloud (sensor frame, ``[n, 3]`` float32 m) taken at
        ``stamp_ns`` (default: now). ``pose``: the sensor's pose in the map
        frame, ``(xyz, quat_xyzw)``; ``None`` lets the service use the pose
        message nearest in time (see :meth:`publish_pose`). ``covariance``:
        the uncertainty of ``pose`` (only with it), 36 numbers or a
        ``[6, 6]`` array, row-major in ROS order (x, y, z, rotation about
        x, y, z; m², m·rad, rad²); shape and finiteness are checked here
        (``ValueError``), the rest by the service, which counts a refused
        cloud as rejected. Each cloud is numbered (``RobotCloud.sequence``:
        1, 2, ...) so that the service counts the ones lost in transport."""
        if covariance is not None and pose is None:
            raise ValueError("covariance is of the pose sent with the cloud: give pose=... with it (or send it with publish_pose)")
        cov = None if covariance is None else pose_covariance(covariance)
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        msg = pb.RobotCloud(robot_id=self.robot_id, cloud=point_cloud_pb(points, stamp, frame_id))
        if pose is not None:
            msg.map_from_sensor.CopyFrom(Pose.of(pose).to_pb())
        if cov is not None:
            msg.map_from_sensor_covariance.extend(cov)
        self.sequence += 1
        msg.sequence = self.sequence
        self._cloud.put(msg.SerializeToString())

    def publish_pose(self, stamp_ns: Optional[int], pose: PoseLike, *, covariance: Any = None) -> None:
        """Publishes the sensor's pose in the map frame at ``stamp_ns``
        (default: now). ``covariance``: its uncertainty, 36 numbers or a
        ``[6, 6]`` array row-major in ROS order (m², m·rad, rad²; checked as
        in :meth:`publish_cloud`); clouds that take their pose from these
        messages take its covariance too. ``None``: exact."""
        cov = None if covariance is None else pose_covariance(covariance)
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        msg = pb.RobotPose(robot_id=self.robot_id, stamp_ns=stamp, map_from_sensor=Pose.of(pose).to_pb())
        if cov is not None:
            msg.map_from_sensor_covariance.extend(cov)
        self._pose.put(msg.SerializeToString())

    def close(self) -> None:
        for p in (self._cloud, self._pose):
            try:
                p.undeclare()
            except Exception:
                pass
        super().close()


__all__ = ["ZenohNode", "RobotPublisher", "zenoh_config"]

"""Python client of the unrealnet traversability service.

* :class:`Client`: the gRPC API (predict, traversability, path checks,
  fused maps, regions beyond the window, ingestion, cost-map streams) with numpy arrays in and out.
* :class:`RobotPublisher` / :class:`ZenohNode`: the Zenoh keys (publish a
  robot's clouds and poses; receive or query cost maps; query path checks).

Conventions: metres, radians, nanoseconds since the Unix epoch; x forward,
y left, z up. Grid layers are ``[row, col]`` arrays, row 0 the largest x,
col 0 the largest y (``ros_layout=True`` cost maps: ``[iy, ix]`` from the
minimum corner).
"""

from .client import MAX_MESSAGE_BYTES, Client, CostMapStream
from .errors import UnrealnetError
from .publisher import RobotPublisher, ZenohNode, zenoh_config
from .types import (
    FEATURES,
    NAV2_INSCRIBED,
    NAV2_LETHAL,
    NAV2_UNKNOWN,
    OCCUPANCY_UNKNOWN,
    PATH_CELL_DTYPE,
    PATH_COMBINES,
    UNITS,
    UNKNOWN_POLICIES,
    CostMap,
    FeatureMap,
    FusedMap,
    Grid,
    IngestResult,
    ModelInfo,
    PathCheck,
    Pose,
    Region,
    RobotStatus,
)
from ._pb.unrealnet.v1 import unrealnet_pb2 as pb

__version__ = "0.1.0"

__all__ = [
    "Client",
    "CostMapStream",
    "MAX_MESSAGE_BYTES",
    "UnrealnetError",
    "RobotPublisher",
    "ZenohNode",
    "zenoh_config",
    "FEATURES",
    "UNITS",
    "NAV2_INSCRIBED",
    "NAV2_LETHAL",
    "NAV2_UNKNOWN",
    "OCCUPANCY_UNKNOWN",
    "UNKNOWN_POLICIES",
    "PATH_COMBINES",
    "PATH_CELL_DTYPE",
    "CostMap",
    "FeatureMap",
    "FusedMap",
    "Grid",
    "IngestResult",
    "ModelInfo",
    "PathCheck",
    "Pose",
    "Region",
    "RobotStatus",
    "pb",
]

from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TraversabilityMethod(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TRAVERSABILITY_METHOD_PROBABILISTIC: _ClassVar[TraversabilityMethod]
    TRAVERSABILITY_METHOD_DETERMINISTIC: _ClassVar[TraversabilityMethod]

class CostEncoding(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    COST_ENCODING_PROBABILITY: _ClassVar[CostEncoding]
    COST_ENCODING_NAV2: _ClassVar[CostEncoding]
    COST_ENCODING_OCCUPANCY: _ClassVar[CostEncoding]

class UnknownPolicy(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    UNKNOWN_POLICY_DEFAULT: _ClassVar[UnknownPolicy]
    UNKNOWN_POLICY_UNKNOWN: _ClassVar[UnknownPolicy]
    UNKNOWN_POLICY_LETHAL: _ClassVar[UnknownPolicy]
    UNKNOWN_POLICY_INFERRED: _ClassVar[UnknownPolicy]
    UNKNOWN_POLICY_FREE: _ClassVar[UnknownPolicy]
    UNKNOWN_POLICY_IN_VIEW: _ClassVar[UnknownPolicy]

class PathCombine(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PATH_COMBINE_DEFAULT: _ClassVar[PathCombine]
    PATH_COMBINE_WORST_CELL: _ClassVar[PathCombine]
    PATH_COMBINE_INDEPENDENT: _ClassVar[PathCombine]
TRAVERSABILITY_METHOD_PROBABILISTIC: TraversabilityMethod
TRAVERSABILITY_METHOD_DETERMINISTIC: TraversabilityMethod
COST_ENCODING_PROBABILITY: CostEncoding
COST_ENCODING_NAV2: CostEncoding
COST_ENCODING_OCCUPANCY: CostEncoding
UNKNOWN_POLICY_DEFAULT: UnknownPolicy
UNKNOWN_POLICY_UNKNOWN: UnknownPolicy
UNKNOWN_POLICY_LETHAL: UnknownPolicy
UNKNOWN_POLICY_INFERRED: UnknownPolicy
UNKNOWN_POLICY_FREE: UnknownPolicy
UNKNOWN_POLICY_IN_VIEW: UnknownPolicy
PATH_COMBINE_DEFAULT: PathCombine
PATH_COMBINE_WORST_CELL: PathCombine
PATH_COMBINE_INDEPENDENT: PathCombine

class Pose(_message.Message):
    __slots__ = ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    Z_M_FIELD_NUMBER: _ClassVar[int]
    QX_FIELD_NUMBER: _ClassVar[int]
    QY_FIELD_NUMBER: _ClassVar[int]
    QZ_FIELD_NUMBER: _ClassVar[int]
    QW_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    z_m: float
    qx: float
    qy: float
    qz: float
    qw: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., z_m: _Optional[float] = ..., qx: _Optional[float] = ..., qy: _Optional[float] = ..., qz: _Optional[float] = ..., qw: _Optional[float] = ...) -> None: ...

class PointCloud(_message.Message):
    __slots__ = ("xyz_m", "stamp_ns", "frame_id")
    XYZ_M_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    xyz_m: _containers.RepeatedScalarFieldContainer[float]
    stamp_ns: int
    frame_id: str
    def __init__(self, xyz_m: _Optional[_Iterable[float]] = ..., stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ...) -> None: ...

class GridSpec(_message.Message):
    __slots__ = ("cell_size_m", "cells_per_side", "centre_x_m", "centre_y_m")
    CELL_SIZE_M_FIELD_NUMBER: _ClassVar[int]
    CELLS_PER_SIDE_FIELD_NUMBER: _ClassVar[int]
    CENTRE_X_M_FIELD_NUMBER: _ClassVar[int]
    CENTRE_Y_M_FIELD_NUMBER: _ClassVar[int]
    cell_size_m: float
    cells_per_side: int
    centre_x_m: float
    centre_y_m: float
    def __init__(self, cell_size_m: _Optional[float] = ..., cells_per_side: _Optional[int] = ..., centre_x_m: _Optional[float] = ..., centre_y_m: _Optional[float] = ...) -> None: ...

class FeatureLayer(_message.Message):
    __slots__ = ("name", "unit", "mean", "stddev")
    NAME_FIELD_NUMBER: _ClassVar[int]
    UNIT_FIELD_NUMBER: _ClassVar[int]
    MEAN_FIELD_NUMBER: _ClassVar[int]
    STDDEV_FIELD_NUMBER: _ClassVar[int]
    name: str
    unit: str
    mean: _containers.RepeatedScalarFieldContainer[float]
    stddev: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, name: _Optional[str] = ..., unit: _Optional[str] = ..., mean: _Optional[_Iterable[float]] = ..., stddev: _Optional[_Iterable[float]] = ...) -> None: ...

class FeatureMap(_message.Message):
    __slots__ = ("grid", "layers", "observed")
    GRID_FIELD_NUMBER: _ClassVar[int]
    LAYERS_FIELD_NUMBER: _ClassVar[int]
    OBSERVED_FIELD_NUMBER: _ClassVar[int]
    grid: GridSpec
    layers: _containers.RepeatedCompositeFieldContainer[FeatureLayer]
    observed: bytes
    def __init__(self, grid: _Optional[_Union[GridSpec, _Mapping]] = ..., layers: _Optional[_Iterable[_Union[FeatureLayer, _Mapping]]] = ..., observed: _Optional[bytes] = ...) -> None: ...

class PredictFeaturesRequest(_message.Message):
    __slots__ = ("cloud", "map_from_sensor")
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_FIELD_NUMBER: _ClassVar[int]
    cloud: PointCloud
    map_from_sensor: Pose
    def __init__(self, cloud: _Optional[_Union[PointCloud, _Mapping]] = ..., map_from_sensor: _Optional[_Union[Pose, _Mapping]] = ...) -> None: ...

class PredictFeaturesResponse(_message.Message):
    __slots__ = ("map", "points_used", "points_outside_grid", "points_outside_height_range", "timings", "model_version")
    MAP_FIELD_NUMBER: _ClassVar[int]
    POINTS_USED_FIELD_NUMBER: _ClassVar[int]
    POINTS_OUTSIDE_GRID_FIELD_NUMBER: _ClassVar[int]
    POINTS_OUTSIDE_HEIGHT_RANGE_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    map: FeatureMap
    points_used: int
    points_outside_grid: int
    points_outside_height_range: int
    timings: StageTimings
    model_version: str
    def __init__(self, map: _Optional[_Union[FeatureMap, _Mapping]] = ..., points_used: _Optional[int] = ..., points_outside_grid: _Optional[int] = ..., points_outside_height_range: _Optional[int] = ..., timings: _Optional[_Union[StageTimings, _Mapping]] = ..., model_version: _Optional[str] = ...) -> None: ...

class StageTimings(_message.Message):
    __slots__ = ("preprocess_ms", "inference_ms", "serialize_ms", "fusion_ms", "traversability_ms")
    PREPROCESS_MS_FIELD_NUMBER: _ClassVar[int]
    INFERENCE_MS_FIELD_NUMBER: _ClassVar[int]
    SERIALIZE_MS_FIELD_NUMBER: _ClassVar[int]
    FUSION_MS_FIELD_NUMBER: _ClassVar[int]
    TRAVERSABILITY_MS_FIELD_NUMBER: _ClassVar[int]
    preprocess_ms: float
    inference_ms: float
    serialize_ms: float
    fusion_ms: float
    traversability_ms: float
    def __init__(self, preprocess_ms: _Optional[float] = ..., inference_ms: _Optional[float] = ..., serialize_ms: _Optional[float] = ..., fusion_ms: _Optional[float] = ..., traversability_ms: _Optional[float] = ...) -> None: ...

class FeatureThreshold(_message.Message):
    __slots__ = ("feature", "critical", "weight")
    FEATURE_FIELD_NUMBER: _ClassVar[int]
    CRITICAL_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    feature: str
    critical: float
    weight: float
    def __init__(self, feature: _Optional[str] = ..., critical: _Optional[float] = ..., weight: _Optional[float] = ...) -> None: ...

class RobotLimits(_message.Message):
    __slots__ = ("profile", "custom")
    PROFILE_FIELD_NUMBER: _ClassVar[int]
    CUSTOM_FIELD_NUMBER: _ClassVar[int]
    profile: str
    custom: CustomLimits
    def __init__(self, profile: _Optional[str] = ..., custom: _Optional[_Union[CustomLimits, _Mapping]] = ...) -> None: ...

class CustomLimits(_message.Message):
    __slots__ = ("thresholds", "inscribed_radius_m")
    THRESHOLDS_FIELD_NUMBER: _ClassVar[int]
    INSCRIBED_RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    thresholds: _containers.RepeatedCompositeFieldContainer[FeatureThreshold]
    inscribed_radius_m: float
    def __init__(self, thresholds: _Optional[_Iterable[_Union[FeatureThreshold, _Mapping]]] = ..., inscribed_radius_m: _Optional[float] = ...) -> None: ...

class TraversabilityRequest(_message.Message):
    __slots__ = ("inline_map", "fused_robot", "latest_robot", "region", "limits", "method", "risk_tolerance", "encoding", "ros_layout", "unknown", "unknown_horizon_s")
    INLINE_MAP_FIELD_NUMBER: _ClassVar[int]
    FUSED_ROBOT_FIELD_NUMBER: _ClassVar[int]
    LATEST_ROBOT_FIELD_NUMBER: _ClassVar[int]
    REGION_FIELD_NUMBER: _ClassVar[int]
    LIMITS_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    RISK_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    ROS_LAYOUT_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_HORIZON_S_FIELD_NUMBER: _ClassVar[int]
    inline_map: FeatureMap
    fused_robot: str
    latest_robot: str
    region: RegionSource
    limits: RobotLimits
    method: TraversabilityMethod
    risk_tolerance: float
    encoding: CostEncoding
    ros_layout: bool
    unknown: UnknownPolicy
    unknown_horizon_s: float
    def __init__(self, inline_map: _Optional[_Union[FeatureMap, _Mapping]] = ..., fused_robot: _Optional[str] = ..., latest_robot: _Optional[str] = ..., region: _Optional[_Union[RegionSource, _Mapping]] = ..., limits: _Optional[_Union[RobotLimits, _Mapping]] = ..., method: _Optional[_Union[TraversabilityMethod, str]] = ..., risk_tolerance: _Optional[float] = ..., encoding: _Optional[_Union[CostEncoding, str]] = ..., ros_layout: _Optional[bool] = ..., unknown: _Optional[_Union[UnknownPolicy, str]] = ..., unknown_horizon_s: _Optional[float] = ...) -> None: ...

class TraversabilityResponse(_message.Message):
    __slots__ = ("grid", "probability", "nav2_cost", "occupancy", "source", "robot_id", "thresholds", "profile_name", "method", "risk_tolerance", "encoding", "ros_layout", "inscribed_radius_m", "stamp_ns", "sequence", "age_ms", "map_from_grid", "traversability_ms", "unknown", "unknown_horizon_s", "unknown_cells", "unmeasured_cells")
    GRID_FIELD_NUMBER: _ClassVar[int]
    PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    NAV2_COST_FIELD_NUMBER: _ClassVar[int]
    OCCUPANCY_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    THRESHOLDS_FIELD_NUMBER: _ClassVar[int]
    PROFILE_NAME_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    RISK_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    ROS_LAYOUT_FIELD_NUMBER: _ClassVar[int]
    INSCRIBED_RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    AGE_MS_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_GRID_FIELD_NUMBER: _ClassVar[int]
    TRAVERSABILITY_MS_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_HORIZON_S_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_CELLS_FIELD_NUMBER: _ClassVar[int]
    UNMEASURED_CELLS_FIELD_NUMBER: _ClassVar[int]
    grid: GridSpec
    probability: _containers.RepeatedScalarFieldContainer[float]
    nav2_cost: bytes
    occupancy: bytes
    source: str
    robot_id: str
    thresholds: _containers.RepeatedCompositeFieldContainer[FeatureThreshold]
    profile_name: str
    method: TraversabilityMethod
    risk_tolerance: float
    encoding: CostEncoding
    ros_layout: bool
    inscribed_radius_m: float
    stamp_ns: int
    sequence: int
    age_ms: float
    map_from_grid: Pose
    traversability_ms: float
    unknown: UnknownPolicy
    unknown_horizon_s: float
    unknown_cells: int
    unmeasured_cells: int
    def __init__(self, grid: _Optional[_Union[GridSpec, _Mapping]] = ..., probability: _Optional[_Iterable[float]] = ..., nav2_cost: _Optional[bytes] = ..., occupancy: _Optional[bytes] = ..., source: _Optional[str] = ..., robot_id: _Optional[str] = ..., thresholds: _Optional[_Iterable[_Union[FeatureThreshold, _Mapping]]] = ..., profile_name: _Optional[str] = ..., method: _Optional[_Union[TraversabilityMethod, str]] = ..., risk_tolerance: _Optional[float] = ..., encoding: _Optional[_Union[CostEncoding, str]] = ..., ros_layout: _Optional[bool] = ..., inscribed_radius_m: _Optional[float] = ..., stamp_ns: _Optional[int] = ..., sequence: _Optional[int] = ..., age_ms: _Optional[float] = ..., map_from_grid: _Optional[_Union[Pose, _Mapping]] = ..., traversability_ms: _Optional[float] = ..., unknown: _Optional[_Union[UnknownPolicy, str]] = ..., unknown_horizon_s: _Optional[float] = ..., unknown_cells: _Optional[int] = ..., unmeasured_cells: _Optional[int] = ...) -> None: ...

class GetFusedMapRequest(_message.Message):
    __slots__ = ("robot_id",)
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    def __init__(self, robot_id: _Optional[str] = ...) -> None: ...

class FusedMap(_message.Message):
    __slots__ = ("robot_id", "map", "observation_count", "map_from_sensor", "stamp_ns", "sequence", "seen_count", "seen_age_s", "measured_cells")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    MAP_FIELD_NUMBER: _ClassVar[int]
    OBSERVATION_COUNT_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    SEEN_COUNT_FIELD_NUMBER: _ClassVar[int]
    SEEN_AGE_S_FIELD_NUMBER: _ClassVar[int]
    MEASURED_CELLS_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    map: FeatureMap
    observation_count: _containers.RepeatedScalarFieldContainer[int]
    map_from_sensor: Pose
    stamp_ns: int
    sequence: int
    seen_count: _containers.RepeatedScalarFieldContainer[int]
    seen_age_s: _containers.RepeatedScalarFieldContainer[float]
    measured_cells: int
    def __init__(self, robot_id: _Optional[str] = ..., map: _Optional[_Union[FeatureMap, _Mapping]] = ..., observation_count: _Optional[_Iterable[int]] = ..., map_from_sensor: _Optional[_Union[Pose, _Mapping]] = ..., stamp_ns: _Optional[int] = ..., sequence: _Optional[int] = ..., seen_count: _Optional[_Iterable[int]] = ..., seen_age_s: _Optional[_Iterable[float]] = ..., measured_cells: _Optional[int] = ...) -> None: ...

class SubscribeCostMapsRequest(_message.Message):
    __slots__ = ("robot_id", "limits", "method", "risk_tolerance", "encoding", "ros_layout", "unknown", "unknown_horizon_s")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    LIMITS_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    RISK_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    ROS_LAYOUT_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_HORIZON_S_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    limits: RobotLimits
    method: TraversabilityMethod
    risk_tolerance: float
    encoding: CostEncoding
    ros_layout: bool
    unknown: UnknownPolicy
    unknown_horizon_s: float
    def __init__(self, robot_id: _Optional[str] = ..., limits: _Optional[_Union[RobotLimits, _Mapping]] = ..., method: _Optional[_Union[TraversabilityMethod, str]] = ..., risk_tolerance: _Optional[float] = ..., encoding: _Optional[_Union[CostEncoding, str]] = ..., ros_layout: _Optional[bool] = ..., unknown: _Optional[_Union[UnknownPolicy, str]] = ..., unknown_horizon_s: _Optional[float] = ...) -> None: ...

class RobotCloud(_message.Message):
    __slots__ = ("robot_id", "cloud", "map_from_sensor", "sequence", "map_from_sensor_covariance")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    cloud: PointCloud
    map_from_sensor: Pose
    sequence: int
    map_from_sensor_covariance: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, robot_id: _Optional[str] = ..., cloud: _Optional[_Union[PointCloud, _Mapping]] = ..., map_from_sensor: _Optional[_Union[Pose, _Mapping]] = ..., sequence: _Optional[int] = ..., map_from_sensor_covariance: _Optional[_Iterable[float]] = ...) -> None: ...

class RobotPose(_message.Message):
    __slots__ = ("robot_id", "stamp_ns", "map_from_sensor", "map_from_sensor_covariance")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    stamp_ns: int
    map_from_sensor: Pose
    map_from_sensor_covariance: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, robot_id: _Optional[str] = ..., stamp_ns: _Optional[int] = ..., map_from_sensor: _Optional[_Union[Pose, _Mapping]] = ..., map_from_sensor_covariance: _Optional[_Iterable[float]] = ...) -> None: ...

class IngestCloudResponse(_message.Message):
    __slots__ = ("robot_id", "sequence", "cells_updated", "timings")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    CELLS_UPDATED_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    sequence: int
    cells_updated: int
    timings: StageTimings
    def __init__(self, robot_id: _Optional[str] = ..., sequence: _Optional[int] = ..., cells_updated: _Optional[int] = ..., timings: _Optional[_Union[StageTimings, _Mapping]] = ...) -> None: ...

class ListRobotsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class RobotStatus(_message.Message):
    __slots__ = ("robot_id", "scans_fused", "scans_dropped", "scans_rejected", "stamp_ns", "sequence", "map_from_sensor", "last_error", "idle_s", "scans_rate_limited", "scans_lost_in_transport")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    SCANS_FUSED_FIELD_NUMBER: _ClassVar[int]
    SCANS_DROPPED_FIELD_NUMBER: _ClassVar[int]
    SCANS_REJECTED_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_SENSOR_FIELD_NUMBER: _ClassVar[int]
    LAST_ERROR_FIELD_NUMBER: _ClassVar[int]
    IDLE_S_FIELD_NUMBER: _ClassVar[int]
    SCANS_RATE_LIMITED_FIELD_NUMBER: _ClassVar[int]
    SCANS_LOST_IN_TRANSPORT_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    scans_fused: int
    scans_dropped: int
    scans_rejected: int
    stamp_ns: int
    sequence: int
    map_from_sensor: Pose
    last_error: str
    idle_s: float
    scans_rate_limited: int
    scans_lost_in_transport: int
    def __init__(self, robot_id: _Optional[str] = ..., scans_fused: _Optional[int] = ..., scans_dropped: _Optional[int] = ..., scans_rejected: _Optional[int] = ..., stamp_ns: _Optional[int] = ..., sequence: _Optional[int] = ..., map_from_sensor: _Optional[_Union[Pose, _Mapping]] = ..., last_error: _Optional[str] = ..., idle_s: _Optional[float] = ..., scans_rate_limited: _Optional[int] = ..., scans_lost_in_transport: _Optional[int] = ...) -> None: ...

class ListRobotsResponse(_message.Message):
    __slots__ = ("robots",)
    ROBOTS_FIELD_NUMBER: _ClassVar[int]
    robots: _containers.RepeatedCompositeFieldContainer[RobotStatus]
    def __init__(self, robots: _Optional[_Iterable[_Union[RobotStatus, _Mapping]]] = ...) -> None: ...

class GetModelInfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ModelInfo(_message.Message):
    __slots__ = ("name", "model_version", "grid", "features", "units", "metadata_json", "path", "sha256", "trav_calibration_applied", "trav_dependence")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    GRID_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    UNITS_FIELD_NUMBER: _ClassVar[int]
    METADATA_JSON_FIELD_NUMBER: _ClassVar[int]
    PATH_FIELD_NUMBER: _ClassVar[int]
    SHA256_FIELD_NUMBER: _ClassVar[int]
    TRAV_CALIBRATION_APPLIED_FIELD_NUMBER: _ClassVar[int]
    TRAV_DEPENDENCE_FIELD_NUMBER: _ClassVar[int]
    name: str
    model_version: str
    grid: GridSpec
    features: _containers.RepeatedScalarFieldContainer[str]
    units: _containers.RepeatedScalarFieldContainer[str]
    metadata_json: str
    path: str
    sha256: str
    trav_calibration_applied: bool
    trav_dependence: str
    def __init__(self, name: _Optional[str] = ..., model_version: _Optional[str] = ..., grid: _Optional[_Union[GridSpec, _Mapping]] = ..., features: _Optional[_Iterable[str]] = ..., units: _Optional[_Iterable[str]] = ..., metadata_json: _Optional[str] = ..., path: _Optional[str] = ..., sha256: _Optional[str] = ..., trav_calibration_applied: _Optional[bool] = ..., trav_dependence: _Optional[str] = ...) -> None: ...

class PathPose(_message.Message):
    __slots__ = ("x_m", "y_m", "yaw_rad")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    YAW_RAD_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    yaw_rad: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., yaw_rad: _Optional[float] = ...) -> None: ...

class FootprintPoint(_message.Message):
    __slots__ = ("x_m", "y_m")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ...) -> None: ...

class CheckPathRequest(_message.Message):
    __slots__ = ("query", "poses", "footprint", "combine")
    QUERY_FIELD_NUMBER: _ClassVar[int]
    POSES_FIELD_NUMBER: _ClassVar[int]
    FOOTPRINT_FIELD_NUMBER: _ClassVar[int]
    COMBINE_FIELD_NUMBER: _ClassVar[int]
    query: TraversabilityRequest
    poses: _containers.RepeatedCompositeFieldContainer[PathPose]
    footprint: _containers.RepeatedCompositeFieldContainer[FootprintPoint]
    combine: PathCombine
    def __init__(self, query: _Optional[_Union[TraversabilityRequest, _Mapping]] = ..., poses: _Optional[_Iterable[_Union[PathPose, _Mapping]]] = ..., footprint: _Optional[_Iterable[_Union[FootprintPoint, _Mapping]]] = ..., combine: _Optional[_Union[PathCombine, str]] = ...) -> None: ...

class PathCell(_message.Message):
    __slots__ = ("row", "col", "x_m", "y_m", "probability", "inside")
    ROW_FIELD_NUMBER: _ClassVar[int]
    COL_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    INSIDE_FIELD_NUMBER: _ClassVar[int]
    row: int
    col: int
    x_m: float
    y_m: float
    probability: float
    inside: bool
    def __init__(self, row: _Optional[int] = ..., col: _Optional[int] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., probability: _Optional[float] = ..., inside: _Optional[bool] = ...) -> None: ...

class PoseCheck(_message.Message):
    __slots__ = ("probability", "worst_cell", "cells", "unknown_cells", "outside_cells", "safe")
    PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    WORST_CELL_FIELD_NUMBER: _ClassVar[int]
    CELLS_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_CELLS_FIELD_NUMBER: _ClassVar[int]
    OUTSIDE_CELLS_FIELD_NUMBER: _ClassVar[int]
    SAFE_FIELD_NUMBER: _ClassVar[int]
    probability: float
    worst_cell: PathCell
    cells: int
    unknown_cells: int
    outside_cells: int
    safe: bool
    def __init__(self, probability: _Optional[float] = ..., worst_cell: _Optional[_Union[PathCell, _Mapping]] = ..., cells: _Optional[int] = ..., unknown_cells: _Optional[int] = ..., outside_cells: _Optional[int] = ..., safe: _Optional[bool] = ...) -> None: ...

class CheckPathResponse(_message.Message):
    __slots__ = ("poses", "first_unsafe", "safe", "path_probability", "unsafe_cells", "unsafe_cells_truncated", "footprint", "combine", "profile_name", "thresholds", "method", "risk_tolerance", "unknown", "unknown_horizon_s", "source", "robot_id", "stamp_ns", "sequence", "age_ms", "map_from_grid", "check_ms")
    POSES_FIELD_NUMBER: _ClassVar[int]
    FIRST_UNSAFE_FIELD_NUMBER: _ClassVar[int]
    SAFE_FIELD_NUMBER: _ClassVar[int]
    PATH_PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    UNSAFE_CELLS_FIELD_NUMBER: _ClassVar[int]
    UNSAFE_CELLS_TRUNCATED_FIELD_NUMBER: _ClassVar[int]
    FOOTPRINT_FIELD_NUMBER: _ClassVar[int]
    COMBINE_FIELD_NUMBER: _ClassVar[int]
    PROFILE_NAME_FIELD_NUMBER: _ClassVar[int]
    THRESHOLDS_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    RISK_TOLERANCE_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_FIELD_NUMBER: _ClassVar[int]
    UNKNOWN_HORIZON_S_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    AGE_MS_FIELD_NUMBER: _ClassVar[int]
    MAP_FROM_GRID_FIELD_NUMBER: _ClassVar[int]
    CHECK_MS_FIELD_NUMBER: _ClassVar[int]
    poses: _containers.RepeatedCompositeFieldContainer[PoseCheck]
    first_unsafe: int
    safe: bool
    path_probability: float
    unsafe_cells: _containers.RepeatedCompositeFieldContainer[PathCell]
    unsafe_cells_truncated: bool
    footprint: _containers.RepeatedCompositeFieldContainer[FootprintPoint]
    combine: PathCombine
    profile_name: str
    thresholds: _containers.RepeatedCompositeFieldContainer[FeatureThreshold]
    method: TraversabilityMethod
    risk_tolerance: float
    unknown: UnknownPolicy
    unknown_horizon_s: float
    source: str
    robot_id: str
    stamp_ns: int
    sequence: int
    age_ms: float
    map_from_grid: Pose
    check_ms: float
    def __init__(self, poses: _Optional[_Iterable[_Union[PoseCheck, _Mapping]]] = ..., first_unsafe: _Optional[int] = ..., safe: _Optional[bool] = ..., path_probability: _Optional[float] = ..., unsafe_cells: _Optional[_Iterable[_Union[PathCell, _Mapping]]] = ..., unsafe_cells_truncated: _Optional[bool] = ..., footprint: _Optional[_Iterable[_Union[FootprintPoint, _Mapping]]] = ..., combine: _Optional[_Union[PathCombine, str]] = ..., profile_name: _Optional[str] = ..., thresholds: _Optional[_Iterable[_Union[FeatureThreshold, _Mapping]]] = ..., method: _Optional[_Union[TraversabilityMethod, str]] = ..., risk_tolerance: _Optional[float] = ..., unknown: _Optional[_Union[UnknownPolicy, str]] = ..., unknown_horizon_s: _Optional[float] = ..., source: _Optional[str] = ..., robot_id: _Optional[str] = ..., stamp_ns: _Optional[int] = ..., sequence: _Optional[int] = ..., age_ms: _Optional[float] = ..., map_from_grid: _Optional[_Union[Pose, _Mapping]] = ..., check_ms: _Optional[float] = ...) -> None: ...

class RegionBox(_message.Message):
    __slots__ = ("x_min_m", "y_min_m", "x_max_m", "y_max_m", "cell_m")
    X_MIN_M_FIELD_NUMBER: _ClassVar[int]
    Y_MIN_M_FIELD_NUMBER: _ClassVar[int]
    X_MAX_M_FIELD_NUMBER: _ClassVar[int]
    Y_MAX_M_FIELD_NUMBER: _ClassVar[int]
    CELL_M_FIELD_NUMBER: _ClassVar[int]
    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float
    cell_m: float
    def __init__(self, x_min_m: _Optional[float] = ..., y_min_m: _Optional[float] = ..., x_max_m: _Optional[float] = ..., y_max_m: _Optional[float] = ..., cell_m: _Optional[float] = ...) -> None: ...

class RegionSource(_message.Message):
    __slots__ = ("robot_id", "box")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    box: RegionBox
    def __init__(self, robot_id: _Optional[str] = ..., box: _Optional[_Union[RegionBox, _Mapping]] = ...) -> None: ...

class GetRegionRequest(_message.Message):
    __slots__ = ("robot_id", "box")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    box: RegionBox
    def __init__(self, robot_id: _Optional[str] = ..., box: _Optional[_Union[RegionBox, _Mapping]] = ...) -> None: ...

class RegionResponse(_message.Message):
    __slots__ = ("robot_id", "map", "stamp_ns", "sequence", "region_ms")
    ROBOT_ID_FIELD_NUMBER: _ClassVar[int]
    MAP_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    REGION_MS_FIELD_NUMBER: _ClassVar[int]
    robot_id: str
    map: FeatureMap
    stamp_ns: int
    sequence: int
    region_ms: float
    def __init__(self, robot_id: _Optional[str] = ..., map: _Optional[_Union[FeatureMap, _Mapping]] = ..., stamp_ns: _Optional[int] = ..., sequence: _Optional[int] = ..., region_ms: _Optional[float] = ...) -> None: ...

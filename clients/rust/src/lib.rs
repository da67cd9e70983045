//! Rust client of the unrealnet service: the generated gRPC stubs ([`pb`])
//! and [`Client`], a thin typed wrapper for the common calls.
//!
//! Frames, units and cell order are documented in
//! `proto/unrealnet/v1/unrealnet.proto`: metres and radians, x forward,
//! y left, z up; layers row-major with row 0 the forward-most row and col 0
//! the left-most column.

/// The generated protobuf types and the tonic client (the workspace's one
/// copy of the generated code, shared with the server).
pub use unrealnet_proto::pb;

use pb::unrealnet_client::UnrealnetClient;
use tonic::transport::Channel;

/// Largest message accepted or sent (a fused map with all layers is ~2 MB,
/// a 130k-point cloud ~1.6 MB); the server's default limit.
pub use unrealnet_proto::MAX_MESSAGE_BYTES;

/// A connected client.
#[derive(Debug, Clone)]
pub struct Client {
    inner: UnrealnetClient<Channel>,
}

/// Where a cost map's features come from.
#[derive(Debug, Clone)]
pub enum Source {
    /// The robot's fused map.
    Fused(String),
    /// The robot's latest single-scan prediction.
    Latest(String),
    /// A world box `[x_min, y_min, x_max, y_max]` (m, map frame) of the
    /// robot's map, beyond its window (its tiles), at the map's cell size
    /// (`None`) or a whole multiple of it (see [`Client::region`]). A cell
    /// is measured when it ever had points (no unknown horizon).
    Region(String, [f64; 4], Option<f64>),
}

/// A region's box message: `[x_min, y_min, x_max, y_max]` (m) and the cell
/// edge (`None`: the map's cell size, sent as 0).
pub fn region_box(bbox: [f64; 4], cell_m: Option<f64>) -> pb::RegionBox {
    let [x_min_m, y_min_m, x_max_m, y_max_m] = bbox;
    pb::RegionBox {
        x_min_m,
        y_min_m,
        x_max_m,
        y_max_m,
        cell_m: cell_m.unwrap_or(0.0),
    }
}

impl Source {
    /// The request's `source` field.
    pub fn to_pb(&self) -> pb::traversability_request::Source {
        use pb::traversability_request::Source as S;
        match self {
            Source::Fused(r) => S::FusedRobot(r.clone()),
            Source::Latest(r) => S::LatestRobot(r.clone()),
            Source::Region(r, bbox, cell_m) => S::Region(pb::RegionSource {
                robot_id: r.clone(),
                r#box: Some(region_box(*bbox, *cell_m)),
            }),
        }
    }
}

/// A cost-map request of `source` for a named profile at `risk_tolerance`
/// with the service's defaults otherwise (probabilistic method, service
/// layout, default unknown-cell policy and horizon): set its other fields
/// (`ros_layout`, `unknown`, ...) and send it with
/// [`Client::query_traversability`].
pub fn traversability_request(
    source: &Source,
    profile: &str,
    risk_tolerance: f64,
    encoding: pb::CostEncoding,
) -> pb::TraversabilityRequest {
    pb::TraversabilityRequest {
        source: Some(source.to_pb()),
        limits: Some(pb::RobotLimits {
            limits: Some(pb::robot_limits::Limits::Profile(profile.into())),
        }),
        method: pb::TraversabilityMethod::Probabilistic as i32,
        risk_tolerance,
        encoding: encoding as i32,
        ..Default::default()
    }
}

impl Client {
    /// Connects to `addr` (`http://127.0.0.1:50051`).
    pub async fn connect(addr: impl Into<String>) -> Result<Self, tonic::transport::Error> {
        let inner = UnrealnetClient::connect(addr.into())
            .await?
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        Ok(Self { inner })
    }

    /// The generated client, for calls without a helper here.
    pub fn raw(&mut self) -> &mut UnrealnetClient<Channel> {
        &mut self.inner
    }

    /// Features of one cloud (`xyz_m`: x, y, z, ... in the sensor frame, m).
    pub async fn predict(
        &mut self,
        xyz_m: Vec<f32>,
    ) -> Result<pb::PredictFeaturesResponse, tonic::Status> {
        let req = pb::PredictFeaturesRequest {
            cloud: Some(pb::PointCloud {
                xyz_m,
                stamp_ns: 0,
                frame_id: String::new(),
            }),
            map_from_sensor: None,
        };
        Ok(self.inner.predict_features(req).await?.into_inner())
    }

    /// A cost map for a named profile (`spot`, `aliengo`) at `risk_tolerance`
    /// in (0, 1], encoded per `encoding`, with the service's default
    /// unknown-cell policy (cells without points in the last 10 s are
    /// unknown: NaN, Nav2 255, OccupancyGrid -1).
    pub async fn cost_map(
        &mut self,
        source: Source,
        profile: &str,
        risk_tolerance: f64,
        encoding: pb::CostEncoding,
    ) -> Result<pb::TraversabilityResponse, tonic::Status> {
        self.cost_map_with_unknown(
            source,
            profile,
            risk_tolerance,
            encoding,
            pb::UnknownPolicy::Default,
            0.0,
        )
        .await
    }

    /// [`Self::cost_map`] with an unknown-cell policy: what cells without
    /// points within `unknown_horizon_s` seconds (in (0, 3600]; 0: the
    /// default 10 s) are: unknown, lethal, costed from the inferred values,
    /// or free.
    pub async fn cost_map_with_unknown(
        &mut self,
        source: Source,
        profile: &str,
        risk_tolerance: f64,
        encoding: pb::CostEncoding,
        unknown: pb::UnknownPolicy,
        unknown_horizon_s: f64,
    ) -> Result<pb::TraversabilityResponse, tonic::Status> {
        let req = pb::TraversabilityRequest {
            unknown: unknown as i32,
            unknown_horizon_s,
            ..traversability_request(&source, profile, risk_tolerance, encoding)
        };
        self.query_traversability(req).await
    }

    /// Sends a cost-map request as it is (e.g. one from
    /// [`traversability_request`] with `ros_layout` set).
    pub async fn query_traversability(
        &mut self,
        req: pb::TraversabilityRequest,
    ) -> Result<pb::TraversabilityResponse, tonic::Status> {
        Ok(self.inner.query_traversability(req).await?.into_inner())
    }

    /// Is this path safe? `poses` `(x_m, y_m, yaw_rad)` in the map's grid
    /// frame (a fused map: the map frame); the profile's footprint
    /// (`footprint` empty) or a polygon `(x_m, y_m)` in the body frame (x
    /// forward, y left); `unknown`: what unmeasured cells are (a pose over
    /// unknown cells is unsafe unless `Free`). The answer has, per pose, the
    /// probability that the whole footprint is traversable, and the first
    /// pose unsafe at `risk_tolerance` (`first_unsafe`, absent when safe).
    #[allow(clippy::too_many_arguments)]
    pub async fn check_path(
        &mut self,
        source: Source,
        profile: &str,
        risk_tolerance: f64,
        unknown: pb::UnknownPolicy,
        poses: &[(f64, f64, f64)],
        footprint: &[(f64, f64)],
        combine: pb::PathCombine,
    ) -> Result<pb::CheckPathResponse, tonic::Status> {
        let req = pb::CheckPathRequest {
            query: Some(pb::TraversabilityRequest {
                source: Some(source.to_pb()),
                limits: Some(pb::RobotLimits {
                    limits: Some(pb::robot_limits::Limits::Profile(profile.into())),
                }),
                risk_tolerance,
                unknown: unknown as i32,
                ..Default::default()
            }),
            poses: poses
                .iter()
                .map(|&(x_m, y_m, yaw_rad)| pb::PathPose { x_m, y_m, yaw_rad })
                .collect(),
            footprint: footprint
                .iter()
                .map(|&(x_m, y_m)| pb::FootprintPoint { x_m, y_m })
                .collect(),
            combine: combine as i32,
        };
        Ok(self.inner.check_path(req).await?.into_inner())
    }

    /// A robot's fused map.
    pub async fn fused_map(&mut self, robot_id: &str) -> Result<pb::FusedMap, tonic::Status> {
        Ok(self
            .inner
            .get_fused_map(pb::GetFusedMapRequest {
                robot_id: robot_id.into(),
            })
            .await?
            .into_inner())
    }

    /// Robot `robot_id`'s map over a world box `(x_min, y_min, x_max,
    /// y_max)` (m, map frame), from its window and the tiles of what
    /// scrolled out of it, at the map's cell size (`cell_m` `None`) or a
    /// whole multiple of it. The answer is the square grid of cells around
    /// the box (on the world lattice); heights are block means, step,
    /// slopes and roughness block maxima, NaN where nothing was mapped;
    /// `map.observed` is 1 where a cell ever had points. An inverted or
    /// non-finite box is refused (`INVALID_ARGUMENT` naming `region`), so
    /// is a `cell_m` that is not a whole multiple (naming `cell_m`).
    pub async fn region(
        &mut self,
        robot_id: &str,
        (x_min, y_min, x_max, y_max): (f64, f64, f64, f64),
        cell_m: Option<f64>,
    ) -> Result<pb::RegionResponse, tonic::Status> {
        Ok(self
            .inner
            .get_region(pb::GetRegionRequest {
                robot_id: robot_id.into(),
                r#box: Some(region_box([x_min, y_min, x_max, y_max], cell_m)),
            })
            .await?
            .into_inner())
    }

    /// The robots the service knows.
    pub async fn robots(&mut self) -> Result<Vec<pb::RobotStatus>, tonic::Status> {
        Ok(self
            .inner
            .list_robots(pb::ListRobotsRequest {})
            .await?
            .into_inner()
            .robots)
    }

    /// The loaded model.
    pub async fn model_info(&mut self) -> Result<pb::ModelInfo, tonic::Status> {
        Ok(self
            .inner
            .get_model_info(pb::GetModelInfoRequest {})
            .await?
            .into_inner())
    }
}

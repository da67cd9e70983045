//! Protobuf messages <-> domain types, with validation naming the field.

use crate::config::LimitsConfig;
use crate::core::feature_map::{FEATURE_COUNT, Feature, FeatureMap};
use crate::core::grid::GridSpec;
use crate::core::pose_covariance::PoseCovariance;
use crate::core::profile::RobotProfile;
use crate::core::traversability::Method;
use crate::error::{Error, Result};
use crate::model::Prediction;
use crate::pb;
use crate::service::cloud::ValidatedCloud;
use crate::service::query::{
    Cells, Encoding, Limits, QueryParams, Source, TravQuery, TravResult, UnknownPolicy,
};
use crate::service::robot::FusedSnapshot;
use crate::service::{check_inline_cells, pose_from_parts, pose7};
use nalgebra::Isometry3;
use std::collections::BTreeMap;

/// Pose message -> isometry.
pub fn pose_from_pb(p: &pb::Pose, field: &str) -> Result<Isometry3<f64>> {
    pose_from_parts(field, [p.x_m, p.y_m, p.z_m], [p.qx, p.qy, p.qz, p.qw])
}

/// Isometry -> pose message.
pub fn pose_to_pb(p: &Isometry3<f64>) -> pb::Pose {
    pose7_to_pb(pose7(p))
}

/// `[x, y, z, qx, qy, qz, qw]` (see [`pose7`]) -> pose message.
pub fn pose7_to_pb([x_m, y_m, z_m, qx, qy, qz, qw]: [f64; 7]) -> pb::Pose {
    pb::Pose {
        x_m,
        y_m,
        z_m,
        qx,
        qy,
        qz,
        qw,
    }
}

/// A cloud message and its optional pose -> a validated cloud; errors name
/// `cloud.xyz_m` / `map_from_sensor`.
pub fn cloud_from_pb(
    service: &crate::service::Service,
    cloud: Option<&pb::PointCloud>,
    pose: Option<&pb::Pose>,
) -> Result<ValidatedCloud> {
    let cloud = cloud.ok_or_else(|| Error::invalid("cloud", "is missing"))?;
    let pose = pose
        .map(|p| pose_from_pb(p, "map_from_sensor"))
        .transpose()?;
    service.validate_flat_cloud(&cloud.xyz_m, cloud.stamp_ns, pose, "cloud.xyz_m")
}

/// A `RobotCloud` (gRPC IngestCloud, Zenoh `.../cloud`) -> a validated
/// cloud with its pose and the pose's covariance; errors name
/// `cloud.xyz_m`, `map_from_sensor` or `map_from_sensor_covariance`.
pub fn robot_cloud_from_pb(
    service: &crate::service::Service,
    msg: &pb::RobotCloud,
) -> Result<ValidatedCloud> {
    let covariance = pose_covariance_from_pb(
        &msg.map_from_sensor_covariance,
        "map_from_sensor_covariance",
    )?;
    cloud_from_pb(service, msg.cloud.as_ref(), msg.map_from_sensor.as_ref())?
        .with_pose_covariance(covariance, "map_from_sensor_covariance")
}

/// A pose covariance message field (36 values row-major, ROS order, or
/// empty: none) -> a checked covariance; errors name `field`.
pub fn pose_covariance_from_pb(values: &[f64], field: &str) -> Result<Option<PoseCovariance>> {
    PoseCovariance::from_row_major(values, field)
}

/// Grid -> message.
pub fn grid_to_pb(g: &GridSpec) -> pb::GridSpec {
    pb::GridSpec {
        cell_size_m: g.cell_size_m(),
        cells_per_side: g.cells_per_side() as u32,
        centre_x_m: g.centre_xy_m()[0],
        centre_y_m: g.centre_xy_m()[1],
    }
}

/// Message -> grid (validated).
pub fn grid_from_pb(g: Option<&pb::GridSpec>, field: &str) -> Result<GridSpec> {
    let g = g.ok_or_else(|| Error::invalid(field, "is missing"))?;
    GridSpec::from_parts(
        g.cell_size_m,
        g.cells_per_side as usize,
        [g.centre_x_m, g.centre_y_m],
    )
    .map_err(|e| Error::invalid(field, e.to_string()))
}

/// Feature map -> message.
pub fn map_to_pb(m: &FeatureMap) -> pb::FeatureMap {
    let layers = Feature::ALL
        .iter()
        .map(|&f| pb::FeatureLayer {
            name: f.name().into(),
            unit: f.unit().into(),
            mean: m.layer(f).to_vec(),
            stddev: m.stddev_layer(f).map(<[f32]>::to_vec).unwrap_or_default(),
        })
        .collect();
    pb::FeatureMap {
        grid: Some(grid_to_pb(&m.grid())),
        layers,
        observed: m.observed().iter().map(|&o| u8::from(o)).collect(),
    }
}

/// Message -> feature map (validated shapes and values). Layers are matched
/// by name; a map needs all seven. An empty `observed` marks cells with any
/// finite mean.
///
/// Every size is checked before anything is allocated: the declared grid
/// against `limits.max_inline_map_cells`, and every layer against the grid
/// (a map whose layers cannot fill the grid it declares is refused without
/// allocating that grid). So a 24-byte request declaring 8192 x 8192 cells
/// costs nothing.
pub fn map_from_pb(m: &pb::FeatureMap, field: &str, limits: &LimitsConfig) -> Result<FeatureMap> {
    let grid = grid_from_pb(m.grid.as_ref(), &format!("{field}.grid"))?;
    let n = grid.cell_count();
    check_inline_cells(n, &format!("{field}.grid.cells_per_side"), limits)?;
    // shapes first, with no allocation of the grid's size
    let mut seen = [false; FEATURE_COUNT];
    let mut layer_of = Vec::with_capacity(m.layers.len());
    for (i, layer) in m.layers.iter().enumerate() {
        let f = Feature::from_name(&layer.name)
            .map_err(|e| Error::invalid(format!("{field}.layers[{i}].name"), e.to_string()))?;
        if std::mem::replace(&mut seen[f.index()], true) {
            return Err(Error::invalid(
                format!("{field}.layers[{i}]"),
                format!("feature `{}` appears twice", f.name()),
            ));
        }
        if layer.mean.len() != n {
            return Err(Error::invalid(
                format!("{field}.layers[{i}].mean"),
                format!("has {} values, the grid has {n} cells", layer.mean.len()),
            ));
        }
        if !layer.stddev.is_empty() && layer.stddev.len() != n {
            return Err(Error::invalid(
                format!("{field}.layers[{i}].stddev"),
                format!(
                    "has {} values, the grid has {n} cells (or send none)",
                    layer.stddev.len()
                ),
            ));
        }
        layer_of.push(f);
    }
    if let Some(missing) = Feature::ALL.iter().find(|f| !seen[f.index()]) {
        return Err(Error::invalid(
            format!("{field}.layers"),
            format!(
                "feature `{}` is missing; a map needs all seven",
                missing.name()
            ),
        ));
    }
    let with_stddev = m.layers.iter().filter(|l| !l.stddev.is_empty()).count();
    if with_stddev != 0 && with_stddev != m.layers.len() {
        return Err(Error::invalid(
            format!("{field}.layers"),
            "either every layer carries stddev or none does",
        ));
    }
    if !m.observed.is_empty() && m.observed.len() != n {
        return Err(Error::invalid(
            format!("{field}.observed"),
            format!("has {} bytes, the grid has {n} cells", m.observed.len()),
        ));
    }
    // the sizes are those of data the caller sent: now copy
    let mut mean = vec![f32::NAN; FEATURE_COUNT * n];
    let mut stddev: Option<Vec<f32>> =
        (with_stddev != 0).then(|| vec![f32::NAN; FEATURE_COUNT * n]);
    for (layer, f) in m.layers.iter().zip(layer_of) {
        mean[f.index() * n..(f.index() + 1) * n].copy_from_slice(&layer.mean);
        if let Some(s) = stddev.as_mut() {
            s[f.index() * n..(f.index() + 1) * n].copy_from_slice(&layer.stddev);
        }
    }
    let observed = if m.observed.is_empty() {
        (0..n)
            .map(|c| (0..FEATURE_COUNT).any(|f| mean[f * n + c].is_finite()))
            .collect()
    } else {
        m.observed.iter().map(|&b| b != 0).collect()
    };
    let map = FeatureMap::new(grid, mean, stddev, observed)?;
    map.validate_values()
        .map_err(|e| Error::invalid(field, e.to_string()))?;
    Ok(map)
}

/// Limits message -> domain limits (`None` when the caller sent none: the
/// query model says what that means).
pub fn limits_from_pb(l: Option<&pb::RobotLimits>, field: &str) -> Result<Option<Limits>> {
    match l.and_then(|l| l.limits.as_ref()) {
        None => Ok(None),
        Some(pb::robot_limits::Limits::Profile(name)) => Ok(Some(Limits::Profile(name.clone()))),
        Some(pb::robot_limits::Limits::Custom(c)) => {
            let mut critical = BTreeMap::new();
            let mut weights = BTreeMap::new();
            for (i, t) in c.thresholds.iter().enumerate() {
                if critical.insert(t.feature.clone(), t.critical).is_some() {
                    return Err(Error::invalid(
                        format!("{field}.custom.thresholds[{i}]"),
                        format!("feature `{}` given twice", t.feature),
                    ));
                }
                if t.weight != 0.0 {
                    weights.insert(t.feature.clone(), t.weight);
                }
            }
            // 0: none; the value is checked once, by the profile it makes
            let radius = (c.inscribed_radius_m != 0.0).then_some(c.inscribed_radius_m);
            Ok(Some(Limits::Custom {
                critical,
                weights,
                inscribed_radius_m: radius,
            }))
        }
    }
}

/// Method enum -> domain.
pub fn method_from_pb(v: i32) -> Result<Method> {
    match pb::TraversabilityMethod::try_from(v) {
        Ok(pb::TraversabilityMethod::Probabilistic) => Ok(Method::Probabilistic),
        Ok(pb::TraversabilityMethod::Deterministic) => Ok(Method::Deterministic),
        Err(_) => Err(Error::invalid("method", format!("unknown value {v}"))),
    }
}

/// Encoding enum -> domain.
pub fn encoding_from_pb(v: i32) -> Result<Encoding> {
    match pb::CostEncoding::try_from(v) {
        Ok(pb::CostEncoding::Probability) => Ok(Encoding::Probability),
        Ok(pb::CostEncoding::Nav2) => Ok(Encoding::Nav2),
        Ok(pb::CostEncoding::Occupancy) => Ok(Encoding::Occupancy),
        Err(_) => Err(Error::invalid("encoding", format!("unknown value {v}"))),
    }
}

/// Unknown-cell policy enum -> domain (`None` for the zero value, "the
/// default").
pub fn unknown_policy_from_pb(v: i32) -> Result<Option<UnknownPolicy>> {
    match pb::UnknownPolicy::try_from(v) {
        Ok(pb::UnknownPolicy::Default) => Ok(None),
        Ok(pb::UnknownPolicy::Unknown) => Ok(Some(UnknownPolicy::Unknown)),
        Ok(pb::UnknownPolicy::Lethal) => Ok(Some(UnknownPolicy::Lethal)),
        Ok(pb::UnknownPolicy::Inferred) => Ok(Some(UnknownPolicy::Inferred)),
        Ok(pb::UnknownPolicy::Free) => Ok(Some(UnknownPolicy::Free)),
        Ok(pb::UnknownPolicy::InView) => Ok(Some(UnknownPolicy::InView)),
        Err(_) => Err(Error::invalid(
            "unknown",
            format!(
                "unknown value {v}: must be UNKNOWN_POLICY_DEFAULT, _UNKNOWN, _LETHAL, _INFERRED, _FREE or _IN_VIEW (0 to 5)"
            ),
        )),
    }
}

/// Domain unknown-cell policy -> enum.
pub fn unknown_policy_to_pb(p: UnknownPolicy) -> pb::UnknownPolicy {
    match p {
        UnknownPolicy::Unknown => pb::UnknownPolicy::Unknown,
        UnknownPolicy::Lethal => pb::UnknownPolicy::Lethal,
        UnknownPolicy::Inferred => pb::UnknownPolicy::Inferred,
        UnknownPolicy::Free => pb::UnknownPolicy::Free,
        UnknownPolicy::InView => pb::UnknownPolicy::InView,
    }
}

/// The question fields of a traversability request or subscription, as
/// they come on the wire.
#[derive(Debug, Clone, Copy)]
pub struct PbParams<'a> {
    /// `limits`.
    pub limits: Option<&'a pb::RobotLimits>,
    /// `method` (enum value).
    pub method: i32,
    /// `risk_tolerance`.
    pub risk_tolerance: f64,
    /// `encoding` (enum value).
    pub encoding: i32,
    /// `ros_layout`.
    pub ros_layout: bool,
    /// `unknown` (enum value).
    pub unknown: i32,
    /// `unknown_horizon_s`.
    pub unknown_horizon_s: f64,
}

/// The [`PbParams`] of a request or subscription message `r` (both carry
/// the same question fields under the same names).
macro_rules! pb_params {
    ($r:expr) => {
        PbParams {
            limits: $r.limits.as_ref(),
            method: $r.method,
            risk_tolerance: $r.risk_tolerance,
            encoding: $r.encoding,
            ros_layout: $r.ros_layout,
            unknown: $r.unknown,
            unknown_horizon_s: $r.unknown_horizon_s,
        }
    };
}
pub(crate) use pb_params;

/// The question fields of a traversability request or subscription. Proto3
/// has no field presence: a risk or unknown horizon of 0 means "none
/// given"; the method, encoding and unknown-policy enums' zero values are
/// the query model's defaults.
pub fn params_from_pb(p: PbParams<'_>) -> Result<QueryParams> {
    Ok(QueryParams {
        limits: limits_from_pb(p.limits, "limits")?,
        method: Some(method_from_pb(p.method)?),
        risk_tolerance: (p.risk_tolerance != 0.0).then_some(p.risk_tolerance),
        encoding: Some(encoding_from_pb(p.encoding)?),
        ros_layout: Some(p.ros_layout),
        unknown: unknown_policy_from_pb(p.unknown)?,
        unknown_horizon_s: (p.unknown_horizon_s != 0.0).then_some(p.unknown_horizon_s),
    })
}

/// Subscription -> the query it asks of each new fused map.
pub fn subscription_from_pb(r: &pb::SubscribeCostMapsRequest) -> Result<TravQuery> {
    let params = params_from_pb(pb_params!(r))?;
    TravQuery::new(Source::Fused(r.robot_id.clone()), params)
}

/// Request -> query; an inline map is checked against `limits` before it is
/// allocated (see [`map_from_pb`]).
pub fn query_from_pb(r: &pb::TraversabilityRequest, limits: &LimitsConfig) -> Result<TravQuery> {
    let source = source_of(r)?;
    let params = params_from_pb(pb_params!(r))?;
    // the fields are checked before an inline map is copied
    TravQuery::build(params, || source_from_pb(source, limits))
}

/// The robot whose map a request's source reads (`None`: an inline map, or
/// no source).
pub(crate) fn robot_of_source(r: &pb::TraversabilityRequest) -> Option<&str> {
    use pb::traversability_request::Source as S;
    match r.source.as_ref()? {
        S::FusedRobot(id) | S::LatestRobot(id) => Some(id),
        S::Region(r) => Some(&r.robot_id),
        S::InlineMap(_) => None,
    }
}

/// A request's source, present.
pub(crate) fn source_of(
    r: &pb::TraversabilityRequest,
) -> Result<&pb::traversability_request::Source> {
    r.source.as_ref().ok_or_else(|| {
        Error::invalid(
            "source",
            "is missing: give inline_map, fused_robot or latest_robot",
        )
    })
}

/// A request's source; an inline map is checked against `limits` before it
/// is allocated.
pub(crate) fn source_from_pb(
    source: &pb::traversability_request::Source,
    limits: &LimitsConfig,
) -> Result<Source> {
    use pb::traversability_request::Source as S;
    Ok(match source {
        S::InlineMap(m) => Source::Inline(Box::new(map_from_pb(m, "inline_map", limits)?)),
        S::FusedRobot(id) => Source::Fused(id.clone()),
        S::LatestRobot(id) => Source::Latest(id.clone()),
        S::Region(r) => Source::Region(r.robot_id.clone(), region_from_pb(r.r#box.as_ref())?),
    })
}

/// A region's box -> the core's spec (`cell_m` 0: the map's cell size).
pub fn region_from_pb(
    b: Option<&pb::RegionBox>,
) -> Result<crate::core::fusion::region::RegionSpec> {
    let b =
        b.ok_or_else(|| Error::invalid("box", "is missing: x_min_m, y_min_m, x_max_m, y_max_m"))?;
    Ok(crate::core::fusion::region::RegionSpec {
        x_min_m: b.x_min_m,
        y_min_m: b.y_min_m,
        x_max_m: b.x_max_m,
        y_max_m: b.y_max_m,
        cell_m: (b.cell_m != 0.0).then_some(b.cell_m),
    })
}

/// A profile's critical values and weights, for echoing.
pub(crate) fn thresholds_to_pb(profile: &RobotProfile) -> Vec<pb::FeatureThreshold> {
    Feature::ALL
        .iter()
        .filter_map(|f| {
            profile.critical()[f.index()].map(|c| pb::FeatureThreshold {
                feature: f.name().into(),
                critical: f64::from(c),
                weight: f64::from(profile.weights()[f.index()]),
            })
        })
        .collect()
}

/// A method's enum value.
pub(crate) fn method_to_pb(m: Method) -> pb::TraversabilityMethod {
    match m {
        Method::Probabilistic => pb::TraversabilityMethod::Probabilistic,
        Method::Deterministic => pb::TraversabilityMethod::Deterministic,
    }
}

/// Result -> response.
pub fn trav_to_pb(t: &TravResult) -> pb::TraversabilityResponse {
    let mut out = pb::TraversabilityResponse {
        grid: Some(grid_to_pb(&t.grid)),
        source: t.source.into(),
        robot_id: t.robot_id.clone(),
        thresholds: thresholds_to_pb(&t.profile),
        profile_name: t.profile.name().to_string(),
        method: method_to_pb(t.method) as i32,
        risk_tolerance: t.risk_tolerance,
        ros_layout: t.ros_layout,
        inscribed_radius_m: t.profile.inscribed_radius_m().unwrap_or(0.0),
        stamp_ns: t.stamp_ns,
        sequence: t.sequence,
        age_ms: t.age_ms,
        map_from_grid: Some(pose_to_pb(&t.map_from_grid)),
        traversability_ms: t.traversability_ms,
        unknown: unknown_policy_to_pb(t.unknown) as i32,
        unknown_horizon_s: t.unknown_horizon_s,
        unknown_cells: t.unknown_cells as u64,
        unmeasured_cells: t.unmeasured_cells as u64,
        ..Default::default()
    };
    match &t.cells {
        Cells::Probability(p) => {
            out.probability = p.clone();
            out.encoding = pb::CostEncoding::Probability as i32;
        }
        Cells::Nav2(c) => {
            out.nav2_cost = c.clone();
            out.encoding = pb::CostEncoding::Nav2 as i32;
        }
        Cells::Occupancy(o) => {
            out.occupancy = o.iter().map(|&v| v as u8).collect();
            out.encoding = pb::CostEncoding::Occupancy as i32;
        }
    }
    out
}

/// Snapshot -> message.
pub fn fused_to_pb(s: &FusedSnapshot) -> pb::FusedMap {
    pb::FusedMap {
        robot_id: s.robot_id.clone(),
        map: Some(map_to_pb(&s.map)),
        observation_count: s.counts.clone(),
        map_from_sensor: Some(pose_to_pb(&s.map_from_sensor)),
        stamp_ns: s.stamp_ns,
        sequence: s.sequence,
        seen_count: s.seen_count.clone(),
        seen_age_s: s.seen_age_s(),
        measured_cells: s.measured_cells() as u64,
    }
}

/// Prediction -> response.
pub fn prediction_to_pb(
    p: &Prediction,
    model_version: &str,
    serialize_ms: f64,
) -> pb::PredictFeaturesResponse {
    pb::PredictFeaturesResponse {
        map: Some(map_to_pb(&p.map)),
        points_used: p.points_used as u64,
        points_outside_grid: p.points_outside_grid as u64,
        points_outside_height_range: p.points_outside_height_range as u64,
        timings: Some(pb::StageTimings {
            preprocess_ms: p.preprocess_ms,
            inference_ms: p.inference_ms,
            serialize_ms,
            ..Default::default()
        }),
        model_version: model_version.into(),
    }
}

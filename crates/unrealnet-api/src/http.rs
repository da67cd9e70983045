//! The HTTP/JSON front-end (axum) for debugging and the web view.
//!
//! | route | what |
//! |---|---|
//! | `GET /` | the web view |
//! | `GET /healthz`, `GET /readyz` | liveness; readiness (model loaded) |
//! | `GET /metrics` | Prometheus text format |
//! | `GET /v1/model` | model metadata |
//! | `POST /v1/predict` | a cloud in, features out: JSON `{"xyz_m": [...], "map_from_sensor": {...}}` or raw little-endian float32 (`application/octet-stream`, `?fields=3` x,y,z or `4` x,y,z,intensity per point) |
//! | `GET /v1/robots` | robots and their pipeline counters |
//! | `GET /v1/robots/{robot}/map` | the fused map (`?layers=true` for all cells) |
//! | `GET /v1/robots/{robot}/costmap` | traversability of the fused (or `?source=latest`) map: `profile=spot` or `critical=step:0.3,slope:0.5` (required), `weights=...`, `inscribed_radius_m`, `method`, `risk`, `encoding=probability|nav2|occupancy`, `ros_layout`, `unknown=unknown|lethal|inferred|free` (cells without points within the horizon), `unknown_horizon_s`; defaults are the query model's (`service::query`) |
//! | `GET /v1/robots/{robot}/layers/{layer}.png` | a picture: a feature name (mean), `{feature}_stddev`, `observed`, `count`, `seen_count` (scans with points), `seen_age` (s since the cell last had points; never: grey), `traversability` or `nav2` (with the costmap parameters) |
//! | `POST /v1/robots/{robot}/cloud` | ingest a cloud: JSON as for predict, plus `stamp_ns`, or raw float32 with `?fields=` as for predict (no pose: the robot's pose messages are used); `?sequence=N` numbers the scan (gaps: `scans_lost_in_transport`) |
//!
//! Errors are JSON `{"error": {"code": "invalid_argument", "message": "..."}}`
//! with 400, 401, 403, 404, 409, 413, 429, 503, 504 or 500.

use crate::core::feature_map::{Feature, FeatureMap, LayerSummary};
use crate::core::traversability::Method;
use crate::error::{Error, Result};
use crate::service::auth::{Action, authorize};
use crate::service::cloud::ValidatedCloud;
use crate::service::query::{
    Cells, Encoding, Limits, QueryParams, Source, TravQuery, TravResult, UnknownPolicy,
};
use crate::service::sender::Sender;
use crate::service::{Service, pose_from_parts, pose7};
use crate::status::{class, http_code, public_message};
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;
use unrealnet_core::render;

/// The web view page (served as is; the user builds nothing).
const INDEX_HTML: &str = include_str!("../web/index.html");

/// A domain error as an HTTP response.
pub struct ApiError(Error);

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        ApiError(e)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        crate::status::log_internal(&self.0);
        let body =
            json!({ "error": { "code": class(&self.0), "message": public_message(&self.0) } });
        (http_code(&self.0), Json(body)).into_response()
    }
}

type ApiResult<T> = std::result::Result<T, ApiError>;

#[derive(Clone)]
struct AppState {
    service: Arc<Service>,
}

mod queries;

/// The router over `service`.
pub fn router(service: Arc<Service>) -> Router {
    let limit = service.config().server.max_message_bytes;
    health_routes()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route("/v1/model", get(model_info))
        .route("/v1/predict", post(predict))
        .route("/v1/robots", get(robots))
        .route("/v1/robots/{robot}/map", get(fused_map))
        .route("/v1/robots/{robot}/costmap", get(costmap))
        .route("/v1/robots/{robot}/path", post(queries::check_path))
        .route("/v1/robots/{robot}/region", get(queries::region))
        .route("/v1/robots/{robot}/layers/{layer}", get(layer_png))
        .route("/v1/robots/{robot}/cloud", post(ingest))
        .fallback(|| async {
            ApiError(Error::NotFound {
                what: "this route (see the API list at /)".into(),
            })
        })
        .layer(DefaultBodyLimit::max(limit))
        .layer(axum::middleware::from_fn_with_state(
            service.clone(),
            budget_bodies,
        ))
        .layer(axum::middleware::from_fn_with_state(
            service.clone(),
            require_token,
        ))
        .layer(axum::middleware::from_fn(request_span))
        .with_state(AppState { service })
}

/// `/healthz`, `/readyz` and `/metrics`: served on the API's listener and
/// on the health listener, without a token on either.
fn health_routes() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
}

/// The health listener's router (`server.health_addr`): [`health_routes`]
/// only.
pub fn health_router(service: Arc<Service>) -> Router {
    health_routes()
        .fallback(|| async {
            ApiError(Error::NotFound {
                what: "this route: the health listener serves /healthz, /readyz and /metrics"
                    .into(),
            })
        })
        .with_state(AppState { service })
}

/// Serves the health listener on `listener` until `shutdown` resolves: plain
/// HTTP with the connection limits of `[server]` counted apart (`frontend =
/// "health"`), so the API's open connections do not count against it.
pub async fn serve_health(
    service: Arc<Service>,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let settings = crate::conn::ConnSettings::new("health", &service.config().server);
    let metrics = service.metrics.clone();
    crate::conn::serve(
        listener,
        health_router(service),
        None,
        settings,
        metrics,
        shutdown,
    )
    .await
}

/// What a request to `path` does, for [`crate::service::auth::authorize`]:
/// `None` for the open routes (`/`, `/healthz`, `/readyz`, `/metrics`);
/// a path with no rule of its own is [`Action::Other`] (admin only), so a
/// new route is closed until it gets one.
fn route_action(path: &str) -> Option<Action<'_>> {
    let mut it = path.split('/');
    let s: [Option<&str>; 6] = std::array::from_fn(|_| it.next());
    if it.next().is_some() {
        return Some(Action::Other);
    }
    Some(match s {
        [
            Some(""),
            Some("" | "healthz" | "readyz" | "metrics"),
            None,
            ..,
        ] => return None,
        [Some(""), Some("v1"), Some("model"), None, ..] => Action::ModelInfo,
        [Some(""), Some("v1"), Some("predict"), None, ..] => Action::Compute,
        [Some(""), Some("v1"), Some("robots"), None, ..] => Action::ListRobots,
        [
            Some(""),
            Some("v1"),
            Some("robots"),
            Some(r),
            Some("cloud"),
            None,
        ] => Action::Ingest(r),
        [
            Some(""),
            Some("v1"),
            Some("robots"),
            Some(r),
            Some("map" | "costmap" | "path" | "region"),
            None,
        ]
        | [
            Some(""),
            Some("v1"),
            Some("robots"),
            Some(r),
            Some("layers"),
            Some(_),
        ] => Action::ReadRobot(r),
        _ => Action::Other,
    })
}

/// A refused request, counted as the handlers count theirs.
fn refused(svc: &Service, e: Error) -> Response {
    svc.metrics.request("http", class(&e));
    let unauthenticated = matches!(e, Error::Unauthenticated { .. });
    let mut resp = ApiError(e).into_response();
    if unauthenticated {
        resp.headers_mut()
            .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    }
    resp
}

/// `%XX` and `+` of a query value decoded (`None`: not UTF-8 or a bad escape).
fn query_decode(v: &str) -> Option<String> {
    let b = v.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
                out.push(u8::from_str_radix(hex, 16).ok()?);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).ok()
}

/// With `[auth]` on, every route but the open ones needs a token
/// (`Authorization: Bearer <token>`, or `?access_token=<token>` for the
/// browser view, removed from the query before the handler sees it), and
/// the token's role and robots must allow what the route does (the rule
/// gRPC applies: `auth::authorize`). Checked before the body is read.
async fn require_token(
    State(svc): State<Arc<Service>>,
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    if !svc.auth().enabled() {
        return next.run(req).await;
    }
    let query = req.uri().query().unwrap_or("");
    let token_param = query
        .split('&')
        .find_map(|kv| kv.strip_prefix("access_token="));
    let mut sender = None;
    let verdict = match route_action(req.uri().path()) {
        None => return next.run(req).await,
        Some(action) => {
            let header = req
                .headers()
                .get(header::AUTHORIZATION)
                .map(|v| v.to_str().unwrap_or(""));
            let token = match token_param.map(query_decode) {
                Some(None) => Err(Error::Unauthenticated {
                    what: "the access_token parameter is not valid percent-encoded UTF-8".into(),
                }),
                Some(Some(t)) => Ok(Some(t)),
                None => Ok(None),
            };
            token.and_then(|t| {
                let robot = match action {
                    Action::Ingest(r) | Action::ReadRobot(r) => Some(r),
                    _ => None,
                };
                if let Some(p) = svc.auth().authenticate(header, t.as_deref())? {
                    authorize(p, action)?;
                    sender = Some(Sender::Token(p.name.clone()));
                }
                // robot ids need no escapes: an escaped one could match a
                // scope that its decoded form does not
                match robot {
                    Some(r) if r.contains('%') => Err(Error::invalid(
                        "robot",
                        format!(
                            "`{r}`: robot ids (A-Z, a-z, 0-9, `_`, `-`) are not percent-encoded"
                        ),
                    )),
                    _ => Ok(()),
                }
            })
        }
    };
    if let Err(e) = verdict {
        return refused(&svc, e);
    }
    if token_param.is_some() {
        let path = req.uri().path();
        let rest: Vec<&str> = query
            .split('&')
            .filter(|kv| !kv.starts_with("access_token=") && !kv.is_empty())
            .collect();
        let pq = if rest.is_empty() {
            path.to_string()
        } else {
            format!("{path}?{}", rest.join("&"))
        };
        match pq.parse::<axum::http::Uri>() {
            Ok(uri) => *req.uri_mut() = uri,
            Err(e) => return refused(&svc, Error::invalid("uri", e.to_string())),
        }
    }
    if let Some(s) = sender {
        req.extensions_mut().insert(s);
    }
    next.run(req).await
}

/// Counts a request's body against `server.max_request_bytes_in_flight`
/// ([`crate::budget`]); past it the body ends with an error naming the
/// budget (the handler's body extraction answers it).
async fn budget_bodies(
    State(service): State<Arc<Service>>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let length = req
        .headers()
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<usize>().ok());
    let announced = crate::budget::Announced::Length(length);
    next.run(crate::budget::budgeted(req, &service, announced, |m| {
        m.into()
    }))
    .await
}

/// Serves HTTP on `listener` until `shutdown` resolves (connection limits,
/// timeouts and the shutdown grace of [`crate::conn`]).
pub async fn serve(
    service: Arc<Service>,
    listener: tokio::net::TcpListener,
    tls: crate::conn::Tls,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let settings = crate::conn::ConnSettings::new("http", &service.config().server);
    let metrics = service.metrics.clone();
    crate::conn::serve(listener, router(service), tls, settings, metrics, shutdown).await
}

/// Runs each request inside an `http` span naming its method and path, so
/// every log line it causes carries them.
async fn request_span(req: axum::extract::Request, next: axum::middleware::Next) -> Response {
    use tracing::Instrument;
    let span = tracing::info_span!("http", method = %req.method(), path = %req.uri().path());
    next.run(req).instrument(span).await
}

/// The request's deadline (`x-request-timeout-ms` / `grpc-timeout`, or
/// `server.request_timeout_s`). Taken when the handler starts, so the time
/// the body took to arrive does not count.
fn deadline_of(svc: &Service, headers: &HeaderMap) -> Result<crate::core::deadline::Deadline> {
    crate::deadline::of_request(headers, svc.config().server.request_timeout_s)
}

fn counted<T>(s: &Service, r: Result<T>) -> ApiResult<T> {
    match r {
        Ok(v) => {
            s.metrics.request("http", "ok");
            Ok(v)
        }
        Err(e) => {
            s.metrics.request("http", class(&e));
            Err(ApiError(e))
        }
    }
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::internal("worker", e))?
}

async fn readyz(State(st): State<AppState>) -> Json<Value> {
    let m = st.service.model().metadata();
    Json(json!({ "ready": true, "model": m.name, "model_version": m.model_version }))
}

async fn metrics(State(st): State<AppState>) -> impl IntoResponse {
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        st.service.metrics.encode(),
    )
}

async fn model_info(State(st): State<AppState>) -> Json<Value> {
    let m = st.service.model();
    Json(
        json!({ "path": m.path(), "sha256": m.sha256(), "metadata": m.metadata(),
        "trav_calibration_applied": st.service.trav_calibration_applied(),
        "trav_dependence": st.service.trav_dependence().name() }),
    )
}

/// JSON body of predict and ingest.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CloudBody {
    /// x, y, z, x, y, z, ... (m, sensor frame)
    #[serde(default)]
    xyz_m: Vec<f32>,
    /// `[x, y, z, qx, qy, qz, qw]`
    #[serde(default)]
    map_from_sensor: Option<[f64; 7]>,
    /// Its covariance: 36 values, 6 x 6 row-major in ROS order (x, y, z,
    /// rotation about the map's x, y, z; m², m·rad, rad²); absent or empty:
    /// none. Only with `map_from_sensor`.
    #[serde(default)]
    map_from_sensor_covariance: Vec<f64>,
    #[serde(default)]
    stamp_ns: u64,
}

/// Query of predict and map.
#[derive(Debug, Deserialize, Default)]
struct LayersQuery {
    #[serde(default)]
    layers: bool,
    #[serde(default)]
    fields: Option<usize>,
    /// The sender's scan counter (ingest only; 0 or absent: not numbered).
    #[serde(default)]
    sequence: u64,
}

fn parse_cloud(
    svc: &Service,
    headers: &HeaderMap,
    q: &LayersQuery,
    body: &Bytes,
) -> Result<ValidatedCloud> {
    let ctype = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if ctype.starts_with("application/octet-stream") {
        let fields = q.fields.unwrap_or(3);
        if !(3..=16).contains(&fields) {
            return Err(Error::invalid(
                "fields",
                format!("must be 3 to 16 float32 values per point, got {fields}"),
            ));
        }
        let stride = 4 * fields;
        if !body.len().is_multiple_of(stride) {
            return Err(Error::invalid(
                "body",
                format!(
                    "{} bytes is not a whole number of points of {fields} float32 values (fields={fields}: {stride} bytes each)",
                    body.len()
                ),
            ));
        }
        let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let points: Vec<[f32; 3]> = body
            .chunks_exact(stride)
            .map(|p| [f(&p[0..4]), f(&p[4..8]), f(&p[8..12])])
            .collect();
        svc.validate_cloud(points, 0, None, "body")
    } else if ctype.starts_with("application/json") {
        if let Some(f) = q.fields.filter(|&f| f != 3) {
            return Err(Error::invalid(
                "fields",
                format!(
                    "{f} applies to application/octet-stream bodies only; JSON `xyz_m` is x, y, z per point"
                ),
            ));
        }
        let b: CloudBody = serde_json::from_slice(body)
            .map_err(|e| Error::invalid("body", format!("not the expected JSON ({e})")))?;
        let pose = b
            .map_from_sensor
            .map(|p| {
                pose_from_parts(
                    "map_from_sensor",
                    [p[0], p[1], p[2]],
                    [p[3], p[4], p[5], p[6]],
                )
            })
            .transpose()?;
        let covariance = crate::core::pose_covariance::PoseCovariance::from_row_major(
            &b.map_from_sensor_covariance,
            "map_from_sensor_covariance",
        )?;
        svc.validate_flat_cloud(&b.xyz_m, b.stamp_ns, pose, "xyz_m")?
            .with_pose_covariance(covariance, "map_from_sensor_covariance")
    } else {
        Err(Error::invalid(
            "content-type",
            format!("`{ctype}` is not application/json or application/octet-stream"),
        ))
    }
}

fn summaries(map: &FeatureMap) -> Value {
    let mut out = serde_json::Map::new();
    for f in Feature::ALL {
        let mean = LayerSummary::of(map.layer(f), map.observed());
        let std = map
            .stddev_layer(f)
            .and_then(|s| LayerSummary::of(s, map.observed()));
        out.insert(
            f.name().into(),
            json!({ "unit": f.unit(), "mean": mean, "stddev": std }),
        );
    }
    Value::Object(out)
}

fn layers_json(map: &FeatureMap) -> Value {
    let nan_null = |v: &[f32]| {
        v.iter()
            .map(|x| if x.is_finite() { json!(x) } else { Value::Null })
            .collect::<Vec<_>>()
    };
    let mut out = serde_json::Map::new();
    for f in Feature::ALL {
        let std = map.stddev_layer(f).map(nan_null);
        out.insert(
            f.name().into(),
            json!({ "mean": nan_null(map.layer(f)), "stddev": std }),
        );
    }
    Value::Object(out)
}

async fn predict(
    State(st): State<AppState>,
    Query(q): Query<LayersQuery>,
    headers: HeaderMap,
    body: Bytes,
) -> ApiResult<Json<Value>> {
    let svc = st.service.clone();
    let r = blocking(move || {
        let deadline = deadline_of(&svc, &headers)?;
        let cloud = parse_cloud(&svc, &headers, &q, &body)?;
        let p = svc.predict_until(&cloud, &deadline)?;
        let mut v = json!({
            "grid": p.map.grid(), "observed_cells": p.map.observed_cells(), "points_used": p.points_used,
            "points_outside_grid": p.points_outside_grid, "points_outside_height_range": p.points_outside_height_range,
            "features": summaries(&p.map),
            "timings_ms": { "preprocess": p.preprocess_ms, "inference": p.inference_ms },
            "model_version": svc.model().metadata().model_version,
        });
        if q.layers {
            v["layers"] = layers_json(&p.map);
        }
        Ok(Json(v))
    })
    .await;
    counted(&st.service, r)
}

async fn ingest(
    State(st): State<AppState>,
    Path(robot): Path<String>,
    Query(q): Query<LayersQuery>,
    headers: HeaderMap,
    ext: axum::http::Extensions,
    body: Bytes,
) -> ApiResult<Json<Value>> {
    let svc = st.service.clone();
    let sender = crate::conn::sender_of(&ext);
    let r = async {
        let rx = svc.submit(&robot, &sender, q.sequence, || {
            parse_cloud(&svc, &headers, &q, &body)
        })?;
        let o = rx.await.map_err(|_| Error::internal("ingest", "worker stopped"))??;
        Ok(Json(json!({ "robot_id": robot, "sequence": o.sequence, "cells_updated": o.cells_updated,
            "timings_ms": { "preprocess": o.preprocess_ms, "inference": o.inference_ms, "fusion": o.fusion_ms } })))
    }
    .await;
    counted(&st.service, r)
}

async fn robots(State(st): State<AppState>) -> ApiResult<Json<Value>> {
    let r = st.service.robots().map(|rs| Json(json!({ "robots": rs })));
    counted(&st.service, r)
}

async fn fused_map(
    State(st): State<AppState>,
    Path(robot): Path<String>,
    Query(q): Query<LayersQuery>,
) -> ApiResult<Json<Value>> {
    let r = st.service.fused_map(&robot).map(|s| {
        let mut v = json!({
            "robot_id": s.robot_id, "grid": s.map.grid(), "observed_cells": s.map.observed_cells(),
            "measured_cells": s.measured_cells(),
            "map_from_sensor": pose7(&s.map_from_sensor), "stamp_ns": s.stamp_ns, "sequence": s.sequence, "age_ms": s.age_ms,
            "features": summaries(&s.map),
        });
        if q.layers {
            v["layers"] = layers_json(&s.map);
            v["observation_count"] = json!(s.counts);
            v["seen_count"] = json!(s.seen_count);
            // JSON has no infinity: null is "never had points"
            let ages: Vec<Option<f32>> = s.seen_age_s().into_iter().map(|a| a.is_finite().then_some(a)).collect();
            v["seen_age_s"] = json!(ages);
        }
        Json(v)
    });
    counted(&st.service, r)
}

/// Parses `name:value,name:value`.
fn pairs(field: &str, s: &str) -> Result<BTreeMap<String, f64>> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let (k, v) = p
                .split_once(':')
                .ok_or_else(|| Error::invalid(field, format!("`{p}` is not feature:value")))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| Error::invalid(field, format!("`{v}` in `{p}` is not a number")))?;
            Ok((k.trim().to_string(), v))
        })
        .collect()
}

fn query_from_params(robot: &str, q: &HashMap<String, String>) -> Result<TravQuery> {
    let (source, params) = params_from_query(robot, q, &[])?;
    TravQuery::new(source, params)
}

/// The cost-map question of a query string (`extra`: more keys the route
/// accepts, read by its handler): the source and the parameters, unknown
/// keys refused.
fn params_from_query(
    robot: &str,
    q: &HashMap<String, String>,
    extra: &[&str],
) -> Result<(Source, QueryParams)> {
    let known = [
        "source",
        "profile",
        "critical",
        "weights",
        "inscribed_radius_m",
        "method",
        "risk",
        "encoding",
        "ros_layout",
        "unknown",
        "unknown_horizon_s",
        "box",
        "cell_m",
    ];
    if let Some(k) = q
        .keys()
        .find(|k| !known.contains(&k.as_str()) && !extra.contains(&k.as_str()))
    {
        let all: Vec<&str> = known.iter().chain(extra).copied().collect();
        return Err(Error::invalid(
            k.as_str(),
            format!("unknown parameter; known: {}", all.join(", ")),
        ));
    }
    let source = match q.get("source").map(String::as_str).unwrap_or("fused") {
        "fused" => Source::Fused(robot.into()),
        "latest" => Source::Latest(robot.into()),
        "region" => {
            let b = q.get("box").ok_or_else(|| {
                Error::invalid("box", "source=region needs box=x_min,y_min,x_max,y_max (m)")
            })?;
            Source::Region(robot.into(), queries::region_of(b, q.get("cell_m"))?)
        }
        s => {
            return Err(Error::invalid(
                "source",
                format!("`{s}` must be fused, latest or region"),
            ));
        }
    };
    let limits = match (q.get("profile"), q.get("critical")) {
        (Some(_), Some(_)) => {
            return Err(Error::invalid(
                "profile",
                "give either profile or critical, not both",
            ));
        }
        (Some(p), None) => Some(Limits::Profile(p.clone())),
        (None, Some(c)) => Some(Limits::Custom {
            critical: pairs("critical", c)?,
            weights: q
                .get("weights")
                .map(|w| pairs("weights", w))
                .transpose()?
                .unwrap_or_default(),
            inscribed_radius_m: q
                .get("inscribed_radius_m")
                .map(|r| {
                    r.parse().map_err(|_| {
                        Error::invalid("inscribed_radius_m", format!("`{r}` is not a number"))
                    })
                })
                .transpose()?,
        }),
        (None, None) => None,
    };
    let method = q
        .get("method")
        .map(|m| match m.as_str() {
            "probabilistic" => Ok(Method::Probabilistic),
            "deterministic" => Ok(Method::Deterministic),
            m => Err(Error::invalid(
                "method",
                format!("`{m}` must be probabilistic or deterministic"),
            )),
        })
        .transpose()?;
    let risk_tolerance = q
        .get("risk")
        .map(|r| {
            r.parse()
                .map_err(|_| Error::invalid("risk", format!("`{r}` is not a number")))
        })
        .transpose()?;
    let encoding: Option<Encoding> = q.get("encoding").map(|e| e.parse()).transpose()?;
    let ros_layout = q
        .get("ros_layout")
        .map(|v| match v.as_str() {
            "true" | "1" => Ok(true),
            "false" | "0" => Ok(false),
            v => Err(Error::invalid(
                "ros_layout",
                format!("`{v}` must be true or false"),
            )),
        })
        .transpose()?;
    let unknown: Option<UnknownPolicy> = q.get("unknown").map(|u| u.parse()).transpose()?;
    let unknown_horizon_s = q
        .get("unknown_horizon_s")
        .map(|h| {
            h.parse().map_err(|_| {
                Error::invalid(
                    "unknown_horizon_s",
                    format!("`{h}` is not a number of seconds"),
                )
            })
        })
        .transpose()?;
    Ok((
        source,
        QueryParams {
            limits,
            method,
            risk_tolerance,
            encoding,
            ros_layout,
            unknown,
            unknown_horizon_s,
        },
    ))
}

fn trav_json(t: &TravResult) -> Value {
    let cells = match &t.cells {
        Cells::Probability(p) => json!(
            p.iter()
                .map(|x| if x.is_finite() { json!(x) } else { Value::Null })
                .collect::<Vec<_>>()
        ),
        Cells::Nav2(c) => json!(c),
        Cells::Occupancy(o) => json!(o),
    };
    let encoding = match &t.cells {
        Cells::Probability(_) => "probability",
        Cells::Nav2(_) => "nav2",
        Cells::Occupancy(_) => "occupancy",
    };
    json!({
        "grid": t.grid, "cells": cells, "encoding": encoding, "source": t.source, "robot_id": t.robot_id,
        "profile": { "name": t.profile.name(), "critical": t.profile.critical_by_name(), "inscribed_radius_m": t.profile.inscribed_radius_m() },
        "method": t.method, "risk_tolerance": t.risk_tolerance, "ros_layout": t.ros_layout,
        "unknown": t.unknown, "unknown_horizon_s": t.unknown_horizon_s,
        "unknown_cells": t.unknown_cells, "unmeasured_cells": t.unmeasured_cells,
        "stamp_ns": t.stamp_ns, "sequence": t.sequence, "age_ms": t.age_ms,
        "map_from_grid": pose7(&t.map_from_grid), "traversability_ms": t.traversability_ms,
    })
}

async fn costmap(
    State(st): State<AppState>,
    Path(robot): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> ApiResult<Json<Value>> {
    let svc = st.service.clone();
    let r = blocking(move || {
        let deadline = deadline_of(&svc, &headers)?;
        let query = query_from_params(&robot, &q)?.with_deadline(deadline);
        Ok(Json(trav_json(&svc.traversability(&query)?)))
    })
    .await;
    counted(&st.service, r)
}

fn png_response(bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        bytes,
    )
        .into_response()
}

async fn layer_png(
    State(st): State<AppState>,
    Path((robot, layer)): Path<(String, String)>,
    Query(mut q): Query<HashMap<String, String>>,
) -> ApiResult<Response> {
    let svc = st.service.clone();
    let r = blocking(move || {
        let name = layer.strip_suffix(".png").unwrap_or(&layer).to_string();
        let snap = svc.fused_map(&robot)?;
        let side = snap.map.grid().cells_per_side();
        let scale = render::scale_for(side);
        let rgb = match name.as_str() {
            "traversability" | "nav2" => {
                q.insert("encoding".into(), if name == "nav2" { "nav2" } else { "probability" }.into());
                let t = svc.traversability(&query_from_params(&robot, &q)?)?;
                match t.cells {
                    Cells::Probability(p) => render::heat_map_rgb(&p, side, (0.0, 1.0), scale),
                    Cells::Nav2(c) => render::nav2_map_rgb(&c, side, scale),
                    Cells::Occupancy(_) => return Err(Error::internal("png", "unexpected encoding")),
                }
            }
            "observed" => {
                let v: Vec<f32> = snap.map.observed().iter().map(|&o| f32::from(u8::from(o))).collect();
                render::heat_map_rgb(&v, side, (0.0, 1.0), scale)
            }
            "count" => {
                let v: Vec<f32> = snap.counts.iter().map(|&c| c as f32).collect();
                render::heat_map_rgb(&v, side, render::finite_range(&v), scale)
            }
            "seen_count" => {
                let v: Vec<f32> = snap.seen_count.iter().map(|&c| c as f32).collect();
                render::heat_map_rgb(&v, side, render::finite_range(&v), scale)
            }
            "seen_age" => {
                // never seen (+inf) is drawn as unknown
                let v: Vec<f32> = snap.seen_age_s().into_iter().map(|a| if a.is_finite() { a } else { f32::NAN }).collect();
                render::heat_map_rgb(&v, side, render::finite_range(&v), scale)
            }
            other => {
                let (fname, std) = match other.strip_suffix("_stddev") { Some(f) => (f, true), None => (other, false) };
                let f = Feature::from_name(fname).map_err(|_| Error::NotFound {
                    what: format!("layer `{other}` (layers: the feature names, `<feature>_stddev`, observed, count, seen_count, seen_age, traversability, nav2)"),
                })?;
                let v = if std {
                    snap.map.stddev_layer(f).map(<[f32]>::to_vec).unwrap_or_default()
                } else {
                    snap.map.layer(f).to_vec()
                };
                render::heat_map_rgb(&v, side, render::finite_range(&v), scale)
            }
        };
        render::encode_png_rgb(side * scale, side * scale, &rgb)
    })
    .await;
    counted(&st.service, r).map(png_response)
}

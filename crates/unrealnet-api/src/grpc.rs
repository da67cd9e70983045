//! The gRPC front-end (tonic): the `unrealnet.v1.Unrealnet` service,
//! `grpc.health.v1` and server reflection.

use crate::convert::{self, fused_to_pb, grid_to_pb, prediction_to_pb, trav_to_pb};
use crate::core::deadline::Deadline;
use crate::core::feature_map::Feature;
use crate::error::{Error, Result};
use crate::pb::{
    self,
    unrealnet_server::{Unrealnet, UnrealnetServer},
};
use crate::service::Service;
use crate::service::auth::{Action, authorize};
use crate::service::sender::Sender;
use crate::status::{class, to_status};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

/// Opens a call ([`GrpcApi::open`]) into its message and deadline, or
/// answers the refusal.
macro_rules! open {
    ($api:expr, $req:expr, $action:expr) => {
        match $api.open($req, $action) {
            Ok(opened) => opened,
            Err(e) => return $api.done(Err(e)),
        }
    };
}

/// The gRPC service over the shared [`Service`].
#[derive(Debug, Clone)]
pub struct GrpcApi {
    service: Arc<Service>,
}

impl GrpcApi {
    /// Wraps the service.
    pub fn new(service: Arc<Service>) -> Self {
        Self { service }
    }

    /// The opening of every call, before its message is looked at:
    /// authenticates the `authorization` metadata (`Bearer <token>`),
    /// authorises what `action` says the call does (`auth::authorize`, the
    /// rule HTTP applies too; everything passes when auth is off), then reads
    /// the call's deadline (its `grpc-timeout`, else
    /// `server.request_timeout_s`), and who sent it (the token's entry,
    /// else the peer address: [`Sender`]). Handlers open with [`open!`].
    fn open<T>(
        &self,
        req: Request<T>,
        action: impl for<'a> FnOnce(&'a T) -> Action<'a>,
    ) -> Result<(T, Deadline, Sender)> {
        let value = req
            .metadata()
            .get("authorization")
            .map(|v| v.to_str().unwrap_or(""));
        let who = self.service.auth().authenticate(value, None)?;
        if let Some(p) = who {
            authorize(p, action(req.get_ref()))?;
        }
        let sender = match who {
            Some(p) => Sender::Token(p.name.clone()),
            None => crate::conn::sender_of(req.extensions()),
        };
        let deadline = crate::deadline::of_request(
            req.metadata().as_ref(),
            self.service.config().server.request_timeout_s,
        )?;
        Ok((req.into_inner(), deadline, sender))
    }

    fn done<T>(&self, r: Result<T>) -> std::result::Result<Response<T>, Status> {
        match r {
            Ok(v) => {
                self.service.metrics.request("grpc", "ok");
                Ok(Response::new(v))
            }
            Err(e) => {
                self.service.metrics.request("grpc", class(&e));
                Err(to_status(&e))
            }
        }
    }
}

/// What a traversability query reads: a robot's map, or an inline one.
fn query_action(r: &pb::TraversabilityRequest) -> Action<'_> {
    crate::convert::robot_of_source(r).map_or(Action::Compute, Action::ReadRobot)
}

/// Runs blocking work off the async threads.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::internal("worker", e))?
}

type CostMapStream =
    Pin<Box<dyn Stream<Item = std::result::Result<pb::TraversabilityResponse, Status>> + Send>>;

#[tonic::async_trait]
impl Unrealnet for GrpcApi {
    async fn predict_features(
        &self,
        req: Request<pb::PredictFeaturesRequest>,
    ) -> std::result::Result<Response<pb::PredictFeaturesResponse>, Status> {
        let (r, deadline, _) = open!(self, req, |_| Action::Compute);
        let svc = self.service.clone();
        let out = blocking(move || {
            let cloud = convert::cloud_from_pb(&svc, r.cloud.as_ref(), r.map_from_sensor.as_ref())?;
            let pred = svc.predict_until(&cloud, &deadline)?;
            let t = Instant::now();
            let mut msg = prediction_to_pb(&pred, &svc.model().metadata().model_version, 0.0);
            let serialize_ms = t.elapsed().as_secs_f64() * 1e3;
            svc.metrics.observe_ms("serialize", serialize_ms);
            if let Some(t) = msg.timings.as_mut() {
                t.serialize_ms = serialize_ms;
            }
            Ok(msg)
        })
        .await;
        self.done(out)
    }

    async fn query_traversability(
        &self,
        req: Request<pb::TraversabilityRequest>,
    ) -> std::result::Result<Response<pb::TraversabilityResponse>, Status> {
        let (r, deadline, _) = open!(self, req, query_action);
        let svc = self.service.clone();
        let out = blocking(move || {
            let q = convert::query_from_pb(&r, &svc.config().limits)?.with_deadline(deadline);
            Ok(trav_to_pb(&svc.traversability(&q)?))
        })
        .await;
        self.done(out)
    }

    async fn check_path(
        &self,
        req: Request<pb::CheckPathRequest>,
    ) -> std::result::Result<Response<pb::CheckPathResponse>, Status> {
        let (r, deadline, _) = open!(self, req, |r: &pb::CheckPathRequest| r
            .query
            .as_ref()
            .map_or(Action::Compute, query_action));
        let svc = self.service.clone();
        let out = blocking(move || {
            let q = crate::convert_path::path_from_pb(&r, &svc.config().limits)?
                .with_deadline(deadline);
            Ok(crate::convert_path::path_to_pb(&svc.check_path(&q)?))
        })
        .await;
        self.done(out)
    }

    async fn get_region(
        &self,
        req: Request<pb::GetRegionRequest>,
    ) -> std::result::Result<Response<pb::RegionResponse>, Status> {
        let (r, _deadline, _) = open!(self, req, |r| Action::ReadRobot(&r.robot_id));
        let svc = self.service.clone();
        let out = blocking(move || {
            let spec = convert::region_from_pb(r.r#box.as_ref())?;
            let g = svc.region(&r.robot_id, &spec)?;
            Ok(pb::RegionResponse {
                robot_id: g.robot_id,
                map: Some(convert::map_to_pb(&g.map)),
                stamp_ns: g.stamp_ns,
                sequence: g.sequence,
                region_ms: g.region_ms,
            })
        })
        .await;
        self.done(out)
    }

    async fn get_fused_map(
        &self,
        req: Request<pb::GetFusedMapRequest>,
    ) -> std::result::Result<Response<pb::FusedMap>, Status> {
        let (r, _deadline, _) = open!(self, req, |r| Action::ReadRobot(&r.robot_id));
        let out = self.service.fused_map(&r.robot_id).map(|s| fused_to_pb(&s));
        self.done(out)
    }

    type SubscribeCostMapsStream = CostMapStream;

    async fn subscribe_cost_maps(
        &self,
        req: Request<pb::SubscribeCostMapsRequest>,
    ) -> std::result::Result<Response<CostMapStream>, Status> {
        let (r, _deadline, _) = open!(self, req, |r| Action::ReadRobot(&r.robot_id));
        let setup = (|| -> Result<_> {
            // refuse bad limits, radius or risk now, not in the stream
            let q = convert::subscription_from_pb(&r)?;
            self.service.check_query_on_fused(&q)?;
            let slot = self.service.subscription_slot()?;
            Ok((q, self.service.subscribe(&r.robot_id)?, slot))
        })();
        let (q, mut rx, slot) = match setup {
            Ok(v) => v,
            Err(e) => return self.done::<CostMapStream>(Err(e)),
        };
        let svc = self.service.clone();
        let stopped = self.service.stopped();
        let stream = async_stream(move |tx| async move {
            let _slot = slot;
            tokio::pin!(stopped);
            loop {
                tokio::select! {
                    r = rx.changed() => if r.is_err() { return },
                    // the client went away: free the slot now, not at the
                    // next map update
                    () = tx.closed() => return,
                    () = &mut stopped => {
                        let _ = tx.send(Err(Status::unavailable(
                            "the server is shutting down; resubscribe to another replica or after restart",
                        ))).await;
                        return;
                    }
                }
                let (svc, q) = (svc.clone(), q.clone());
                let msg = blocking(move || Ok(trav_to_pb(&svc.traversability(&q)?)))
                    .await
                    .map_err(|e| to_status(&e));
                if tx.send(msg).await.is_err() {
                    return;
                }
            }
        });
        self.done(Ok(stream))
    }

    async fn ingest_cloud(
        &self,
        req: Request<pb::RobotCloud>,
    ) -> std::result::Result<Response<pb::IngestCloudResponse>, Status> {
        let (r, _deadline, sender) = open!(self, req, |r| Action::Ingest(&r.robot_id));
        let svc = self.service.clone();
        let out = async {
            let rx = svc.submit(&r.robot_id, &sender, r.sequence, || {
                convert::robot_cloud_from_pb(&svc, &r)
            })?;
            let o = rx
                .await
                .map_err(|_| Error::internal("ingest", "worker stopped"))??;
            Ok(pb::IngestCloudResponse {
                robot_id: r.robot_id.clone(),
                sequence: o.sequence,
                cells_updated: o.cells_updated as u64,
                timings: Some(pb::StageTimings {
                    preprocess_ms: o.preprocess_ms,
                    inference_ms: o.inference_ms,
                    fusion_ms: o.fusion_ms,
                    ..Default::default()
                }),
            })
        }
        .await;
        self.done(out)
    }

    async fn list_robots(
        &self,
        req: Request<pb::ListRobotsRequest>,
    ) -> std::result::Result<Response<pb::ListRobotsResponse>, Status> {
        let (_, _deadline, _) = open!(self, req, |_| Action::ListRobots);
        let out = self.service.robots().map(|rs| pb::ListRobotsResponse {
            robots: rs
                .into_iter()
                .map(|r| pb::RobotStatus {
                    robot_id: r.robot_id,
                    scans_fused: r.scans_fused,
                    scans_dropped: r.scans_dropped,
                    scans_rejected: r.scans_rejected,
                    stamp_ns: r.stamp_ns,
                    sequence: r.sequence,
                    map_from_sensor: Some(convert::pose7_to_pb(r.map_from_sensor)),
                    last_error: r.last_error,
                    idle_s: r.idle_s,
                    scans_rate_limited: r.scans_rate_limited,
                    scans_lost_in_transport: r.scans_lost_in_transport,
                })
                .collect(),
        });
        self.done(out)
    }

    async fn get_model_info(
        &self,
        req: Request<pb::GetModelInfoRequest>,
    ) -> std::result::Result<Response<pb::ModelInfo>, Status> {
        let (_, _deadline, _) = open!(self, req, |_| Action::ModelInfo);
        let m = self.service.model();
        let meta = m.metadata();
        let info = pb::ModelInfo {
            name: meta.name.clone(),
            model_version: meta.model_version.clone(),
            grid: Some(grid_to_pb(&meta.grid_spec())),
            features: Feature::ALL.iter().map(|f| f.name().to_string()).collect(),
            units: Feature::ALL.iter().map(|f| f.unit().to_string()).collect(),
            metadata_json: serde_json::to_string(meta).unwrap_or_default(),
            path: m.path().display().to_string(),
            sha256: m.sha256().to_string(),
            trav_calibration_applied: self.service.trav_calibration_applied(),
            trav_dependence: self.service.trav_dependence().name().to_string(),
        };
        self.done(Ok(info))
    }
}

/// A stream fed by a task through a bounded channel.
fn async_stream<F, Fut>(f: F) -> CostMapStream
where
    F: FnOnce(
        tokio::sync::mpsc::Sender<std::result::Result<pb::TraversabilityResponse, Status>>,
    ) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tokio::spawn(f(tx));
    Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
}

/// Serves gRPC on `listener` until `shutdown` resolves.
pub async fn serve(
    service: Arc<Service>,
    listener: tokio::net::TcpListener,
    tls: crate::conn::Tls,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let max = service.config().server.max_message_bytes;
    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<UnrealnetServer<GrpcApi>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let settings = crate::conn::ConnSettings::new("grpc", &service.config().server);
    let metrics = service.metrics.clone();
    let gate = service.clone();
    let api = UnrealnetServer::new(GrpcApi::new(service))
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    let app = tonic::service::Routes::new(health_service)
        .add_service(reflection)
        .add_service(api)
        .prepare()
        .into_axum_router()
        .layer(axum::middleware::from_fn_with_state(
            gate,
            authenticate_first,
        ))
        .layer(axum::middleware::from_fn(grpc_span));
    crate::conn::serve(listener, app, tls, settings, metrics, shutdown).await
}

/// The path prefix of the unrealnet API's calls (health and reflection,
/// which carry no robot data, stay open).
const API_PATH_PREFIX: &str = "/unrealnet.v1.Unrealnet/";

/// Authenticates a call of the unrealnet API from its headers, before its
/// message is read: with auth on, a call without a valid bearer token is
/// answered UNAUTHENTICATED at once (the same status and message as the
/// handlers give, counted the same way), so an anonymous 60 MB message is
/// never buffered. Authorisation for a robot needs the message (the robot
/// id is in it) and stays in each handler. Then the body is counted
/// against `server.max_request_bytes_in_flight` ([`crate::budget`]).
async fn authenticate_first(
    axum::extract::State(service): axum::extract::State<Arc<Service>>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    if service.auth().enabled() && req.uri().path().starts_with(API_PATH_PREFIX) {
        let value = req
            .headers()
            .get("authorization")
            .map(|v| v.to_str().unwrap_or(""));
        if let Err(e) = service.auth().authenticate(value, None) {
            service.metrics.request("grpc", class(&e));
            return to_status(&e).into_http::<axum::body::Body>();
        }
    }
    // the message's bytes count against the server-wide budget as they come
    let req = crate::budget::budgeted(req, &service, crate::budget::Announced::GrpcPrefix, |m| {
        Box::new(Status::resource_exhausted(m))
    });
    next.run(req).await
}

/// Runs each call inside a `grpc` span naming its method path.
async fn grpc_span(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use tracing::Instrument;
    let span = tracing::info_span!("grpc", path = %req.uri().path());
    next.run(req).instrument(span).await
}

//! The gRPC front-end (tonic): the `unrealnet.v1.Unrealnet` service,
//! `grpc.health.v1` and server reflection.

use crate::api::convert::{self, fused_to_pb, grid_to_pb, prediction_to_pb, trav_to_pb};
use crate::api::pb::{
    self,
    unrealnet_server::{Unrealnet, UnrealnetServer},
};
use crate::api::status::{class, to_status};
use crate::core::feature_map::Feature;
use crate::error::{Error, Result};
use crate::service::Service;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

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
        let r = req.into_inner();
        let svc = self.service.clone();
        let out = blocking(move || {
            let cloud = convert::cloud_from_pb(&svc, r.cloud.as_ref(), r.map_from_sensor.as_ref())?;
            let pred = svc.predict(&cloud)?;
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
        let r = req.into_inner();
        let svc = self.service.clone();
        let out = blocking(move || {
            let q = convert::query_from_pb(&r, &svc.config().limits)?;
            Ok(trav_to_pb(&svc.traversability(&q)?))
        })
        .await;
        self.done(out)
    }

    async fn get_fused_map(
        &self,
        req: Request<pb::GetFusedMapRequest>,
    ) -> std::result::Result<Response<pb::FusedMap>, Status> {
        let r = req.into_inner();
        let out = self.service.fused_map(&r.robot_id).map(|s| fused_to_pb(&s));
        self.done(out)
    }

    type SubscribeCostMapsStream = CostMapStream;

    async fn subscribe_cost_maps(
        &self,
        req: Request<pb::SubscribeCostMapsRequest>,
    ) -> std::result::Result<Response<CostMapStream>, Status> {
        let r = req.into_inner();
        let setup = (|| -> Result<_> {
            // refuse bad limits, radius or risk now, not in the stream
            let q = convert::subscription_from_pb(&r)?;
            self.service.check_query_on_fused(&q)?;
            Ok((q, self.service.subscribe(&r.robot_id)?))
        })();
        let (q, mut rx) = match setup {
            Ok(v) => v,
            Err(e) => return self.done::<CostMapStream>(Err(e)),
        };
        let svc = self.service.clone();
        let stream = async_stream(move |tx| async move {
            loop {
                if rx.changed().await.is_err() {
                    return;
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
        let r = req.into_inner();
        let svc = self.service.clone();
        let out = async {
            let cloud = convert::cloud_from_pb(&svc, r.cloud.as_ref(), r.map_from_sensor.as_ref())
                .inspect_err(|e| svc.record_rejection(&r.robot_id, e))?;
            let rx = svc.ingest(&r.robot_id, cloud)?;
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
        _req: Request<pb::ListRobotsRequest>,
    ) -> std::result::Result<Response<pb::ListRobotsResponse>, Status> {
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
                })
                .collect(),
        });
        self.done(out)
    }

    async fn get_model_info(
        &self,
        _req: Request<pb::GetModelInfoRequest>,
    ) -> std::result::Result<Response<pb::ModelInfo>, Status> {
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
    let api = UnrealnetServer::new(GrpcApi::new(service))
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    tonic::transport::Server::builder()
        .trace_fn(|req| tracing::info_span!("grpc", path = %req.uri().path()))
        .add_service(health_service)
        .add_service(reflection)
        .add_service(api)
        .serve_with_incoming_shutdown(
            // TCP_NODELAY: a cost map's last segment must not wait for the
            // client's delayed ACK (40 ms per answer under load without it)
            tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true)),
            shutdown,
        )
        .await?;
    Ok(())
}

//! Starting and stopping the whole server: gRPC, HTTP and Zenoh front-ends
//! over one [`Service`]. Used by `unrealnet serve`, the demo and the tests.

use crate::config::ValidConfig;
use crate::error::{Error, Result};
use crate::service::Service;
use crate::service::sender::Sender;
use std::net::SocketAddr;
use std::sync::Arc;

/// A running server.
pub struct Running {
    /// The service.
    pub service: Arc<Service>,
    /// Bound HTTP address.
    pub http_addr: SocketAddr,
    /// Bound gRPC address.
    pub grpc_addr: SocketAddr,
    /// Bound health listener address (`server.health_addr`), when set.
    pub health_addr: Option<SocketAddr>,
    /// The Zenoh front-end, when enabled.
    pub zenoh: Option<crate::zenoh::ZenohFrontend>,
    stop: tokio::sync::watch::Sender<bool>,
    tasks: Vec<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

async fn bind(field: &str, addr: &str) -> Result<tokio::net::TcpListener> {
    tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| Error::Unavailable {
            what: format!("cannot listen on {addr} ({field}): {e}"),
        })
}

/// Loads the model, binds the sockets and starts every front-end. The config
/// was validated at the edge (its type says so) and the model is loaded and
/// checked before anything binds.
pub async fn start(config: ValidConfig) -> Result<Running> {
    let service = tokio::task::spawn_blocking(move || Service::from_config(config))
        .await
        .map_err(|e| Error::internal("model load", e))??;
    start_with(service).await
}

/// Starts the front-ends over an existing service.
pub async fn start_with(service: Arc<Service>) -> Result<Running> {
    let cfg = service.config().clone();
    // the front-ends' own checks before anything binds (crate::validate):
    // the Zenoh config here, the certificates as the acceptor is built
    let anonymous_zenoh = crate::zenoh::check_config(&cfg.zenoh, cfg.auth.enabled)?;
    if let Some(why) = &anonymous_zenoh {
        // allowed (zenoh.allow_anonymous), and said so at every start
        tracing::warn!(
            "zenoh.allow_anonymous = true: {why}; gRPC and HTTP check tokens, Zenoh does not"
        );
    }
    let tls = crate::tls::acceptor(&cfg.tls)?;
    let http = bind("server.http_addr", &cfg.server.http_addr).await?;
    let grpc = bind("server.grpc_addr", &cfg.server.grpc_addr).await?;
    let health = match cfg.server.health_addr.as_str() {
        "" => None,
        addr => Some(bind("server.health_addr", addr).await?),
    };
    let health_addr = health
        .as_ref()
        .map(|l| l.local_addr().map_err(|e| Error::internal("bind", e)))
        .transpose()?;
    let (http_addr, grpc_addr) = (
        http.local_addr().map_err(|e| Error::internal("bind", e))?,
        grpc.local_addr().map_err(|e| Error::internal("bind", e))?,
    );
    let (stop, stop_rx) = tokio::sync::watch::channel(false);
    let until = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let mut tasks = vec![
        tokio::spawn(crate::http::serve(
            service.clone(),
            http,
            tls.clone(),
            until(stop_rx.clone()),
        )),
        tokio::spawn(crate::grpc::serve(
            service.clone(),
            grpc,
            tls,
            until(stop_rx.clone()),
        )),
    ];
    if let Some(listener) = health {
        tasks.push(tokio::spawn(crate::http::serve_health(
            service.clone(),
            listener,
            until(stop_rx.clone()),
        )));
    }
    if let Some(every) = service.checkpoint_interval() {
        tasks.push(tokio::spawn(crate::service::checkpoint::run_interval(
            Arc::downgrade(&service),
            every,
            until(stop_rx.clone()),
        )));
    }
    let zenoh = if cfg.zenoh.enabled {
        let principals = cfg.auth.enabled.then(|| service.auth().principals());
        let session = crate::zenoh::open(&cfg.zenoh, principals.as_deref()).await?;
        // its peers authenticated (a login, certificates, or the router's)
        // with auth on and no anonymous listener allowed
        let sender = Sender::zenoh(cfg.auth.enabled && anonymous_zenoh.is_none());
        Some(crate::zenoh::start(service.clone(), session, sender).await?)
    } else {
        None
    };
    Ok(Running {
        service,
        http_addr,
        grpc_addr,
        health_addr,
        zenoh,
        stop,
        tasks,
    })
}

impl Running {
    /// Stops the front-ends and waits for them: open cost-map streams end
    /// at once with UNAVAILABLE, the listeners close, in-flight requests
    /// get `server.shutdown_grace_s` to finish (then their connections are
    /// dropped), and the Zenoh front-end stops.
    pub async fn shutdown(self) {
        self.service.begin_shutdown();
        let _ = self.stop.send(true);
        for t in self.tasks {
            let _ = t.await;
        }
        drop(self.zenoh);
        // the maps as they are now, after the front-ends stopped
        let svc = self.service.clone();
        match tokio::task::spawn_blocking(move || svc.checkpoint_all()).await {
            Ok(Ok(r)) if r.enabled => tracing::info!(
                written = r.written,
                failed = r.failed,
                "fused maps checkpointed at shutdown"
            ),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!("checkpoint at shutdown failed: {e}"),
            Err(e) => tracing::warn!("checkpoint at shutdown failed: {e}"),
        }
    }
}

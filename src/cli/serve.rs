//! `unrealnet serve`: the service with its gRPC, HTTP and Zenoh front-ends.

use crate::config::{Config, ValidConfig};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `unrealnet serve` (they override the config file and the
/// environment).
#[derive(Debug, Args, Default)]
pub struct ServeArgs {
    /// TOML config (see deploy/unrealnet.toml); defaults run without one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// HTTP/JSON and web view address.
    #[arg(long)]
    pub http_addr: Option<String>,
    /// gRPC address.
    #[arg(long)]
    pub grpc_addr: Option<String>,
    /// The ONNX model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long)]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. a zenohd router.
    #[arg(long)]
    pub zenoh_connect: Vec<String>,
    /// Run without Zenoh.
    #[arg(long)]
    pub no_zenoh: bool,
}

/// The config from file, environment and arguments, validated.
pub fn build_config(a: &ServeArgs) -> crate::Result<ValidConfig> {
    unrealnet_api::validate(config_from(a)?)
}

/// The config from file, environment and arguments, not yet validated (for
/// callers that adjust it first, e.g. `loadtest` raising `limits.max_robots`).
pub fn config_from(a: &ServeArgs) -> crate::Result<Config> {
    let mut c = Config::load(a.config.as_deref())?;
    if let Some(v) = &a.http_addr {
        c.server.http_addr = v.clone();
    }
    if let Some(v) = &a.grpc_addr {
        c.server.grpc_addr = v.clone();
    }
    if let Some(v) = &a.model {
        c.model.path = v.clone();
    }
    if !a.zenoh_listen.is_empty() {
        c.zenoh.listen = a.zenoh_listen.clone();
    }
    if !a.zenoh_connect.is_empty() {
        c.zenoh.connect = a.zenoh_connect.clone();
    }
    if a.no_zenoh {
        c.zenoh.enabled = false;
    }
    Ok(c)
}

/// Runs `unrealnet serve` until Ctrl-C.
pub fn run(a: &ServeArgs) -> anyhow::Result<()> {
    let config = build_config(a)?;
    let rt = tokio::runtime::Runtime::new()?;
    let served = rt.block_on(async move {
        let running = crate::server::start(config).await?;
        let m = running.service.model().metadata();
        // the scheme the listeners really speak (TLS on: https only)
        let scheme = if running.service.config().tls.enabled {
            "https"
        } else {
            "http"
        };
        tracing::info!(
            model = %m.name,
            version = %m.model_version,
            http = %running.http_addr,
            grpc = %running.grpc_addr,
            health = ?running.health_addr,
            zenoh = running.zenoh.is_some(),
            "unrealnet serving: web view {scheme}://{}/",
            running.http_addr
        );
        if let Some(w) = crate::service::malloc::arena_warning() {
            tracing::warn!("{w}");
        }
        shutdown_signal().await;
        let grace_s = running.service.config().server.shutdown_grace_s;
        tracing::info!(grace_s, "shutting down");
        running.shutdown().await;
        tracing::info!("stopped");
        anyhow::Ok(())
    });
    // work still running after the grace period (a scan in the model, a
    // query past its deadline check) is not waited for
    rt.shutdown_timeout(std::time::Duration::from_millis(500));
    served
}

/// Resolves on Ctrl-C (SIGINT) or SIGTERM (containers, systemd).
pub async fn shutdown_signal() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term => {}
    }
}

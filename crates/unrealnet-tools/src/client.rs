//! How the load generator talks to a service with `[auth]` and `[tls]` on:
//! a gRPC client that sends `authorization: Bearer TOKEN` on every call
//! (`--token`, `--token-file`) over TLS verified against `--tls-ca`, and a
//! TLS connector for the HTTP side (`/metrics`, the hostile slow
//! connections). Without those flags: plain gRPC and HTTP, no token.

use crate::args::LoadtestArgs;
use crate::error::{Error, Result};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, ServerName};
use std::sync::Arc;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use unrealnet_proto::pb;
use unrealnet_proto::pb::unrealnet_client::UnrealnetClient;

/// Adds the bearer token, when there is one, to every request.
#[derive(Debug, Clone, Default)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl tonic::service::Interceptor for Bearer {
    fn call(
        &mut self,
        mut r: tonic::Request<()>,
    ) -> std::result::Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            r.metadata_mut().insert("authorization", v.clone());
        }
        Ok(r)
    }
}

/// The generated client behind the interceptor.
pub type Raw = UnrealnetClient<InterceptedService<Channel, Bearer>>;

/// Token and TLS settings of the run, read and checked once.
#[derive(Clone, Default)]
pub struct Security {
    /// The bearer token (`None`: none sent).
    pub token: Option<String>,
    /// The CA's PEM (`None`: plaintext).
    ca_pem: Option<Vec<u8>>,
    /// `--tls-domain`.
    domain: Option<String>,
}

impl std::fmt::Debug for Security {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // never the token
        f.debug_struct("Security")
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .field("tls", &self.ca_pem.is_some())
            .field("domain", &self.domain)
            .finish()
    }
}

impl Security {
    /// From --token / --token-file, --tls-ca and --tls-domain (checked).
    pub fn from_args(a: &LoadtestArgs) -> Result<Self> {
        Ok(Self {
            token: a.bearer_token()?,
            ca_pem: a.tls_ca_pem()?,
            domain: a.tls_domain.clone(),
        })
    }

    /// Whether gRPC and HTTP go over TLS.
    pub fn tls(&self) -> bool {
        self.ca_pem.is_some()
    }

    /// `host:port` or a URL as the gRPC URL: `https://` with TLS, else
    /// `http://`.
    pub fn grpc_url(&self, addr: &str) -> String {
        if addr.contains("://") {
            addr.to_string()
        } else if self.tls() {
            format!("https://{addr}")
        } else {
            format!("http://{addr}")
        }
    }

    fn bearer(&self) -> Result<Bearer> {
        let Some(t) = &self.token else {
            return Ok(Bearer(None));
        };
        MetadataValue::try_from(format!("Bearer {t}"))
            .map(|v| Bearer(Some(v)))
            .map_err(|_| Error::invalid("--token", "not a valid gRPC metadata value"))
    }

    /// A connected gRPC client of `url` (`http://` or `https://`).
    pub async fn connect(&self, url: &str) -> Result<GrpcClient> {
        let fail = |e: &dyn std::fmt::Display| Error::Unavailable {
            what: format!("cannot connect to gRPC {url}: {e}"),
        };
        let mut ep = Endpoint::from_shared(url.to_string()).map_err(|e| fail(&e))?;
        if let Some(pem) = &self.ca_pem {
            let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
            if let Some(d) = &self.domain {
                tls = tls.domain_name(d.clone());
            }
            ep = ep.tls_config(tls).map_err(|e| fail(&e))?;
        }
        let channel = ep.connect().await.map_err(|e| {
            // tonic's Display says only "transport error"
            fail(&format!(
                "{e}: {}",
                std::error::Error::source(&e).map_or(String::new(), |s| s.to_string())
            ))
        })?;
        let inner = UnrealnetClient::with_interceptor(channel, self.bearer()?)
            .max_decoding_message_size(unrealnet_client::MAX_MESSAGE_BYTES)
            .max_encoding_message_size(unrealnet_client::MAX_MESSAGE_BYTES);
        Ok(GrpcClient { inner })
    }

    /// The TLS connector of the HTTP side and the name to verify for
    /// `host` (`None` without --tls-ca); ALPN `alpn`.
    pub fn tls_connector(
        &self,
        host: &str,
        alpn: &[u8],
    ) -> Result<Option<(tokio_rustls::TlsConnector, ServerName<'static>)>> {
        let Some(pem) = &self.ca_pem else {
            return Ok(None);
        };
        let bad = |what: String| Error::invalid("--tls-ca", what);
        let mut roots = rustls::RootCertStore::empty();
        for c in CertificateDer::pem_slice_iter(pem) {
            let c = c.map_err(|e| bad(format!("bad PEM: {e}")))?;
            roots
                .add(c)
                .map_err(|e| bad(format!("bad CA certificate: {e}")))?;
        }
        let mut cfg = rustls::ClientConfig::builder_with_provider(unrealnet_api::tls::provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| Error::internal("TLS client config", e))?
            .with_root_certificates(roots)
            .with_no_client_auth();
        cfg.alpn_protocols = vec![alpn.to_vec()];
        let name = self.domain.as_deref().unwrap_or(host).to_string();
        let name = ServerName::try_from(name.clone()).map_err(|_| {
            Error::invalid(
                "--tls-domain",
                format!("`{name}` is not a DNS name or IP address"),
            )
        })?;
        Ok(Some((
            tokio_rustls::TlsConnector::from(Arc::new(cfg)),
            name,
        )))
    }
}

/// The host of `host:port` (an IPv6 address without its brackets).
pub fn host_of(addr: &str) -> &str {
    let hostport = addr.split_once("://").map_or(addr, |(_, r)| r);
    let hostport = hostport.split('/').next().unwrap_or(hostport);
    match hostport.rsplit_once(':') {
        Some((h, _)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => hostport,
    }
}

/// A gRPC client with the run's token on every call.
#[derive(Debug, Clone)]
pub struct GrpcClient {
    inner: Raw,
}

impl GrpcClient {
    /// The generated client.
    pub fn raw(&mut self) -> &mut Raw {
        &mut self.inner
    }

    /// The robots the service knows (ListRobots).
    pub async fn robots(&mut self) -> std::result::Result<Vec<pb::RobotStatus>, tonic::Status> {
        Ok(self
            .inner
            .list_robots(pb::ListRobotsRequest {})
            .await?
            .into_inner()
            .robots)
    }

    /// A Nav2 cost map (Spot, probabilistic, risk 0.1) of `robot`'s fused map.
    pub async fn fused_cost_map(
        &mut self,
        robot: &str,
    ) -> std::result::Result<pb::TraversabilityResponse, tonic::Status> {
        use pb::traversability_request::Source as S;
        let req = pb::TraversabilityRequest {
            source: Some(S::FusedRobot(robot.to_string())),
            limits: Some(pb::RobotLimits {
                limits: Some(pb::robot_limits::Limits::Profile("spot".into())),
            }),
            method: pb::TraversabilityMethod::Probabilistic as i32,
            risk_tolerance: 0.1,
            encoding: pb::CostEncoding::Nav2 as i32,
            ..Default::default()
        };
        Ok(self.inner.query_traversability(req).await?.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_of_addresses_and_urls() {
        assert_eq!(host_of("127.0.0.1:50051"), "127.0.0.1");
        assert_eq!(host_of("https://localhost:50051/"), "localhost");
        assert_eq!(host_of("[::1]:8080"), "::1");
        assert_eq!(host_of("svc"), "svc");
    }

    #[test]
    fn urls_follow_tls_and_the_token_is_never_printed() {
        let s = Security {
            token: Some("secret-token".into()),
            ..Default::default()
        };
        assert_eq!(s.grpc_url("h:1"), "http://h:1");
        assert!(!format!("{s:?}").contains("secret-token"));
        let tls = Security {
            ca_pem: Some(Vec::new()),
            ..Default::default()
        };
        assert_eq!(tls.grpc_url("h:1"), "https://h:1");
        assert_eq!(tls.grpc_url("https://h:1"), "https://h:1");
    }
}

//! The `[tls]` section: which PEM files the gRPC and HTTP front-ends serve
//! TLS (and mTLS) with. Plain paths; the front-end reads and checks them
//! (`unrealnet_api::tls`) before anything binds.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The `[tls]` section.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct TlsConfig {
    /// Serve gRPC and HTTP over TLS only (off by default).
    pub enabled: bool,
    /// The server's certificate chain, PEM (leaf first); `""`: none.
    #[serde(with = "crate::auth::opt_path")]
    pub cert_file: Option<PathBuf>,
    /// The server's private key, PEM (PKCS#8, PKCS#1 or SEC1); `""`: none.
    #[serde(with = "crate::auth::opt_path")]
    pub key_file: Option<PathBuf>,
    /// CA certificates, PEM: when set, every client must present a
    /// certificate they signed (mTLS); `""`: no client certificates asked.
    #[serde(with = "crate::auth::opt_path")]
    pub client_ca_file: Option<PathBuf>,
}

impl TlsConfig {
    /// Applies `UNREALNET_TLS_*` overrides from `get`.
    pub fn apply_vars(&mut self, get: &impl Fn(&str) -> Option<String>) -> Result<()> {
        let path = |v: String| (!v.is_empty()).then(|| PathBuf::from(v));
        if let Some(v) = get("UNREALNET_TLS_ENABLED") {
            self.enabled = v.parse().map_err(|_| {
                Error::invalid(
                    "UNREALNET_TLS_ENABLED",
                    format!("`{v}` is not true or false"),
                )
            })?;
        }
        if let Some(v) = get("UNREALNET_TLS_CERT_FILE") {
            self.cert_file = path(v);
        }
        if let Some(v) = get("UNREALNET_TLS_KEY_FILE") {
            self.key_file = path(v);
        }
        if let Some(v) = get("UNREALNET_TLS_CLIENT_CA_FILE") {
            self.client_ca_file = path(v);
        }
        Ok(())
    }
}

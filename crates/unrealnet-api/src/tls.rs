//! TLS for the gRPC and HTTP front-ends (rustls, ring provider).
//!
//! The `[tls]` section ([`TlsConfig`]) names PEM files: the server's
//! certificate chain and private key, and optionally the CA whose
//! certificates clients must present (mTLS). [`acceptor`] builds the
//! `tokio_rustls::TlsAcceptor` the accept loop wraps each connection in;
//! ALPN offers `h2` and `http/1.1` (gRPC clients pick `h2`, browsers and
//! curl either). One acceptor serves both ports.

use crate::error::{Error, Result};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use std::sync::Arc;
pub use unrealnet_service::config::TlsConfig;

fn required<'a>(field: &str, p: &'a Option<PathBuf>) -> Result<&'a Path> {
    p.as_deref().ok_or_else(|| {
        Error::invalid(
            field,
            "tls.enabled is true but no PEM file is named (tls.cert_file and tls.key_file are both needed)",
        )
    })
}

fn read(field: &str, p: &Path) -> Result<Vec<u8>> {
    std::fs::read(p).map_err(|e| Error::invalid(field, format!("cannot read {}: {e}", p.display())))
}

fn certs(field: &str, p: &Path) -> Result<Vec<CertificateDer<'static>>> {
    let pem = read(field, p)?;
    let certs = CertificateDer::pem_slice_iter(&pem)
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| {
            Error::invalid(
                field,
                format!("{} is not PEM certificates: {e}", p.display()),
            )
        })?;
    if certs.is_empty() {
        return Err(Error::invalid(
            field,
            format!("{} holds no `BEGIN CERTIFICATE` block", p.display()),
        ));
    }
    Ok(certs)
}

fn key(field: &str, p: &Path) -> Result<PrivateKeyDer<'static>> {
    let pem = read(field, p)?;
    PrivateKeyDer::from_pem_slice(&pem).map_err(|e| {
        Error::invalid(
            field,
            format!(
                "{} holds no PEM private key (PKCS#8, PKCS#1 or SEC1): {e}",
                p.display()
            ),
        )
    })
}

/// The crypto provider of every TLS use in the service: rustls' *ring*
/// provider (X25519, P-256 and P-384 key exchange; AES-GCM and
/// ChaCha20-Poly1305). rustls 0.23.48 deprecated it for lacking the
/// post-quantum hybrid key exchange that only its aws-lc-rs provider has;
/// aws-lc-rs builds a C library with cmake, which this project's offline
/// builds avoid. Switch here (and the `ring` features in Cargo.toml) to
/// adopt it.
#[allow(deprecated)]
pub fn provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// The rustls server config `cfg` asks for; `None` when TLS is off.
pub fn server_config(cfg: &TlsConfig) -> Result<Option<Arc<rustls::ServerConfig>>> {
    if !cfg.enabled {
        return Ok(None);
    }
    let cert_path = required("tls.cert_file", &cfg.cert_file)?;
    let key_path = required("tls.key_file", &cfg.key_file)?;
    let chain = certs("tls.cert_file", cert_path)?;
    let key = key("tls.key_file", key_path)?;
    let provider = provider();
    let builder = rustls::ServerConfig::builder_with_provider(provider.clone())
        .with_safe_default_protocol_versions()
        .map_err(|e| Error::invalid("tls", format!("no TLS protocol version: {e}")))?;
    let builder = match &cfg.client_ca_file {
        None => builder.with_no_client_auth(),
        Some(ca_path) => {
            let mut roots = rustls::RootCertStore::empty();
            for c in certs("tls.client_ca_file", ca_path)? {
                roots.add(c).map_err(|e| {
                    Error::invalid(
                        "tls.client_ca_file",
                        format!(
                            "{}: a certificate is not a usable CA: {e}",
                            ca_path.display()
                        ),
                    )
                })?;
            }
            let verifier =
                rustls::server::WebPkiClientVerifier::builder_with_provider(roots.into(), provider)
                    .build()
                    .map_err(|e| {
                        Error::invalid("tls.client_ca_file", format!("{}: {e}", ca_path.display()))
                    })?;
            builder.with_client_cert_verifier(verifier)
        }
    };
    let mut sc = builder.with_single_cert(chain, key).map_err(|e| {
        Error::invalid(
            "tls.key_file",
            format!(
                "{} does not go with the certificate in {}: {e}",
                key_path.display(),
                cert_path.display()
            ),
        )
    })?;
    sc.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(Some(Arc::new(sc)))
}

/// The TLS acceptor of both front-ends (`None`: serve plain TCP). The config
/// was validated already; this builds it again from the files (call once,
/// at start).
pub fn acceptor(cfg: &TlsConfig) -> Result<Option<tokio_rustls::TlsAcceptor>> {
    Ok(server_config(cfg)?.map(tokio_rustls::TlsAcceptor::from))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_by_default_and_missing_files_are_named() {
        assert!(acceptor(&TlsConfig::default()).unwrap().is_none());
        let mut c = TlsConfig {
            enabled: true,
            ..Default::default()
        };
        let e = server_config(&c).unwrap_err().to_string();
        assert!(e.contains("tls.cert_file"), "{e}");
        c.cert_file = Some("/nonexistent/tls.crt".into());
        c.key_file = Some("/nonexistent/tls.key".into());
        let e = server_config(&c).unwrap_err().to_string();
        assert!(
            e.contains("tls.cert_file") && e.contains("/nonexistent/tls.crt"),
            "{e}"
        );
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.pem");
        std::fs::write(&junk, "hello").unwrap();
        c.cert_file = Some(junk.clone());
        let e = server_config(&c).unwrap_err().to_string();
        assert!(e.contains("no `BEGIN CERTIFICATE`"), "{e}");
    }
}

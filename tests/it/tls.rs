//! TLS and mTLS on the real server (`[tls]` on): HTTPS and gRPC over TLS
//! with ALPN, plaintext refused, client certificates required with
//! `client_ca_file`. Certificates are made here with rcgen (no key is
//! committed).

use crate::it::service::test_config;
use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use unrealnet::api::pb;
use unrealnet::api::tls::TlsConfig;
use unrealnet::config::Config;
use unrealnet::server::{self, Running};

/// PEM files: a CA, a server certificate for localhost/127.0.0.1 and a
/// client certificate signed by it, and a client certificate of another CA.
struct Pki {
    ca: PathBuf,
    server_cert: PathBuf,
    server_key: PathBuf,
    client: (String, String),
    stranger: (String, String),
}

pub(super) fn ca(name: &str) -> CertifiedIssuer<'static, KeyPair> {
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name
        .push(rcgen::DnType::CommonName, name.to_string());
    CertifiedIssuer::self_signed(p, KeyPair::generate().unwrap()).unwrap()
}

fn leaf(names: &[&str], issuer: &CertifiedIssuer<'static, KeyPair>) -> (String, String) {
    let key = KeyPair::generate().unwrap();
    let p =
        CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    let cert = p.signed_by(&key, issuer).unwrap();
    (cert.pem(), key.serialize_pem())
}

fn pki(dir: &Path) -> Pki {
    let ca1 = ca("unrealnet test CA");
    let ca2 = ca("another CA");
    let (sc, sk) = leaf(&["localhost", "127.0.0.1"], &ca1);
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    Pki {
        ca: write("ca.crt", &ca1.pem()),
        server_cert: write("tls.crt", &sc),
        server_key: write("tls.key", &sk),
        client: leaf(&["robot-a"], &ca1),
        stranger: leaf(&["robot-x"], &ca2),
    }
}

async fn tls_server(p: &Pki, mtls: bool) -> Running {
    let mut c: Config = (*test_config(None)).clone();
    c.tls = TlsConfig {
        enabled: true,
        cert_file: Some(p.server_cert.clone()),
        key_file: Some(p.server_key.clone()),
        client_ca_file: mtls.then(|| p.ca.clone()),
    };
    server::start(c.into_valid().unwrap()).await.unwrap()
}

fn connector(
    p: &Pki,
    client: Option<&(String, String)>,
    alpn: &[u8],
) -> tokio_rustls::TlsConnector {
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_file_iter(&p.ca).unwrap() {
        roots.add(c.unwrap()).unwrap();
    }
    let b = rustls::ClientConfig::builder_with_provider(unrealnet::api::tls::provider())
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots);
    let mut cfg = match client {
        None => b.with_no_client_auth(),
        Some((cert, key)) => b
            .with_client_auth_cert(
                vec![CertificateDer::from_pem_slice(cert.as_bytes()).unwrap()],
                PrivateKeyDer::from_pem_slice(key.as_bytes()).unwrap(),
            )
            .unwrap(),
    };
    cfg.alpn_protocols = vec![alpn.to_vec()];
    tokio_rustls::TlsConnector::from(Arc::new(cfg))
}

/// GET over TLS: the status line, or the error (handshake or I/O).
async fn https_get(
    addr: SocketAddr,
    tls: &tokio_rustls::TlsConnector,
    path: &str,
) -> Result<String, String> {
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let name = ServerName::try_from("localhost").unwrap();
    let mut s = tls.connect(name, tcp).await.map_err(|e| e.to_string())?;
    assert_eq!(s.get_ref().1.alpn_protocol(), Some(&b"http/1.1"[..]));
    let req = format!("GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes())
        .await
        .map_err(|e| e.to_string())?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&buf).to_string();
    Ok(text.lines().next().unwrap_or("").to_string())
}

/// A gRPC channel over the test's TLS connector (ALPN h2).
async fn grpc_channel(
    addr: SocketAddr,
    tls: tokio_rustls::TlsConnector,
) -> Result<tonic::transport::Channel, tonic::transport::Error> {
    let connect = tower::service_fn(move |_: tonic::codegen::http::Uri| {
        let tls = tls.clone();
        async move {
            let tcp = tokio::net::TcpStream::connect(addr).await?;
            let name = ServerName::try_from("localhost").map_err(std::io::Error::other)?;
            let s = tls.connect(name, tcp).await?;
            Ok::<_, std::io::Error>(hyper_util::rt::TokioIo::new(s))
        }
    });
    tonic::transport::Endpoint::from_static("http://localhost")
        .connect_with_connector(connect)
        .await
}

/// A plaintext HTTP request to a TLS port gets no HTTP answer.
async fn plaintext_refused(addr: SocketAddr) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let _ = s
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await;
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(std::time::Duration::from_secs(5), s.read_to_end(&mut buf)).await;
    assert!(
        !String::from_utf8_lossy(&buf).contains(" 200 "),
        "a plaintext request was served: {}",
        String::from_utf8_lossy(&buf)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn https_and_grpc_over_tls_plaintext_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = pki(dir.path());
    let r = tls_server(&p, false).await;
    let line = https_get(r.http_addr, &connector(&p, None, b"http/1.1"), "/healthz")
        .await
        .unwrap();
    assert!(line.contains(" 200"), "{line}");
    plaintext_refused(r.http_addr).await;
    plaintext_refused(r.grpc_addr).await;
    let ch = grpc_channel(r.grpc_addr, connector(&p, None, b"h2"))
        .await
        .unwrap();
    let info = pb::unrealnet_client::UnrealnetClient::new(ch)
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.features.len(), 7);
    // plaintext gRPC is refused
    let plain = tonic::transport::Channel::from_shared(format!("http://{}", r.grpc_addr))
        .unwrap()
        .connect()
        .await;
    if let Ok(ch) = plain {
        let res = pb::unrealnet_client::UnrealnetClient::new(ch)
            .get_model_info(pb::GetModelInfoRequest {})
            .await;
        assert!(res.is_err(), "plaintext gRPC was served");
    }
    r.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mtls_requires_a_certificate_of_the_client_ca() {
    let dir = tempfile::tempdir().unwrap();
    let p = pki(dir.path());
    let r = tls_server(&p, true).await;
    let ok = https_get(
        r.http_addr,
        &connector(&p, Some(&p.client), b"http/1.1"),
        "/healthz",
    )
    .await
    .unwrap();
    assert!(ok.contains(" 200"), "{ok}");
    for (who, c) in [
        ("no certificate", None),
        ("another CA's", Some(&p.stranger)),
    ] {
        let got = https_get(r.http_addr, &connector(&p, c, b"http/1.1"), "/healthz").await;
        // TLS 1.3: the refusal may come at the first read rather than the handshake
        assert!(
            got.as_ref().map_or(true, |l| !l.contains(" 200")),
            "{who}: served: {got:?}"
        );
    }
    let ch = grpc_channel(r.grpc_addr, connector(&p, Some(&p.client), b"h2"))
        .await
        .unwrap();
    pb::unrealnet_client::UnrealnetClient::new(ch)
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap();
    r.shutdown().await;
}

#[test]
fn tls_files_are_checked_by_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let p = pki(dir.path());
    let c = Config {
        tls: TlsConfig {
            enabled: true,
            cert_file: Some(p.server_cert.clone()),
            key_file: Some(p.server_key.clone()),
            client_ca_file: None,
        },
        ..Default::default()
    };
    unrealnet::api::validate(c.clone()).unwrap();
    let acc = unrealnet::api::tls::acceptor(&c.tls).unwrap();
    assert!(acc.is_some());
    let sc = unrealnet::api::tls::server_config(&c.tls).unwrap().unwrap();
    assert_eq!(
        sc.alpn_protocols,
        vec![b"h2".to_vec(), b"http/1.1".to_vec()]
    );
    // mTLS: a client-cert verifier over the CA
    let mut m = c.clone();
    m.tls.client_ca_file = Some(p.ca.clone());
    unrealnet::api::validate(m.clone()).unwrap();
    // a key that is not the certificate's
    let other = dir.path().join("other.key");
    std::fs::write(&other, KeyPair::generate().unwrap().serialize_pem()).unwrap();
    let mut bad = c.clone();
    bad.tls.key_file = Some(other);
    let e = unrealnet::api::validate(bad).unwrap_err().to_string();
    assert!(e.contains("tls.key_file"), "{e}");
    // a missing file, a key where a certificate belongs, a CA file of junk
    let mut bad = c.clone();
    bad.tls.cert_file = Some(dir.path().join("missing.crt"));
    let e = unrealnet::api::validate(bad).unwrap_err().to_string();
    assert!(
        e.contains("tls.cert_file") && e.contains("missing.crt"),
        "{e}"
    );
    let mut bad = c.clone();
    bad.tls.cert_file = Some(p.server_key.clone());
    let e = unrealnet::api::validate(bad).unwrap_err().to_string();
    assert!(e.contains("tls.cert_file"), "{e}");
    let mut bad = m.clone();
    let junk = dir.path().join("junk.pem");
    std::fs::write(&junk, "not pem").unwrap();
    bad.tls.client_ca_file = Some(junk);
    let e = unrealnet::api::validate(bad).unwrap_err().to_string();
    assert!(e.contains("tls.client_ca_file"), "{e}");
    // the environment
    let mut e = Config::default();
    e.apply_vars(|k| match k {
        "UNREALNET_TLS_ENABLED" => Some("true".into()),
        "UNREALNET_TLS_CERT_FILE" => Some(p.server_cert.display().to_string()),
        "UNREALNET_TLS_KEY_FILE" => Some(p.server_key.display().to_string()),
        _ => None,
    })
    .unwrap();
    assert_eq!(e.tls, c.tls);
    unrealnet::api::validate(e).unwrap();
}

//! Zenoh over TLS with client certificates (issue 27, item 1): the
//! service's Zenoh listener on `tls/` with `enable_mtls`, `[auth]` on, and
//! the access control built from the tokens file, whose subjects are the
//! client certificates' common names. A robot with a certificate of the CA
//! named `fleet-a-01` is fused and cannot put fleet-a-02's cloud; a peer
//! with a certificate of another CA, or none, never gets a session.
//! Certificates are made here with rcgen.

use super::service::free_port;
use super::tls::ca;
use super::zenoh_acl::{publish_for_self_and_other, zenoh_tokens_file};
use rcgen::{CertificateParams, CertifiedIssuer, DnType, KeyPair};
use std::path::{Path, PathBuf};
use std::time::Duration;
use unrealnet::config::Config;
use unrealnet::server;

/// A certificate named `cn` (common name; also its DNS/IP names `sans`)
/// signed by `issuer`, written as `{file}.pem` and `{file}-key.pem`.
fn leaf(
    dir: &Path,
    file: &str,
    cn: &str,
    sans: &[&str],
    issuer: &CertifiedIssuer<'static, KeyPair>,
) -> (PathBuf, PathBuf) {
    let key = KeyPair::generate().unwrap();
    let mut p =
        CertificateParams::new(sans.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    p.distinguished_name.push(DnType::CommonName, cn);
    let cert = p.signed_by(&key, issuer).unwrap();
    let (c, k) = (
        dir.join(format!("{file}.pem")),
        dir.join(format!("{file}-key.pem")),
    );
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    (c, k)
}

fn json(p: &Path) -> String {
    serde_json::to_string(p).unwrap()
}

/// A Zenoh client connecting to `endpoint` over TLS, trusting `ca` and
/// presenting `cert` (if any).
async fn tls_client(
    endpoint: &str,
    ca: &Path,
    cert: Option<&(PathBuf, PathBuf)>,
) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"")?;
    c.insert_json5("connect/endpoints", &serde_json::to_string(&[endpoint])?)?;
    c.insert_json5("scouting/multicast/enabled", "false")?;
    c.insert_json5("transport/link/tls/root_ca_certificate", &json(ca))?;
    if let Some((crt, key)) = cert {
        c.insert_json5("transport/link/tls/enable_mtls", "true")?;
        c.insert_json5("transport/link/tls/connect_certificate", &json(crt))?;
        c.insert_json5("transport/link/tls/connect_private_key", &json(key))?;
    }
    zenoh::open(c).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zenoh_over_mtls_holds_each_certificate_to_its_robots() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (ca1, ca2) = (ca("unrealnet test CA"), ca("another CA"));
    let ca_file = d.join("ca.pem");
    std::fs::write(&ca_file, ca1.pem()).unwrap();
    let server = leaf(d, "server", "unrealnet", &["localhost", "127.0.0.1"], &ca1);
    let robot = leaf(d, "fleet-a-01", "fleet-a-01", &["fleet-a-01"], &ca1);
    let stranger = leaf(d, "stranger", "fleet-a-02", &["fleet-a-02"], &ca2);
    let zenoh_file = d.join("zenoh-tls.json5");
    std::fs::write(
        &zenoh_file,
        format!(
            "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {}, listen_certificate: {}, \
             listen_private_key: {}, enable_mtls: true }} }} }} }}",
            json(&ca_file),
            json(&server.0),
            json(&server.1)
        ),
    )
    .unwrap();
    let port = free_port();
    let mut c = Config::default();
    c.server.http_addr = "127.0.0.1:0".into();
    c.server.grpc_addr = "127.0.0.1:0".into();
    c.model.path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/unrealnet-v1.onnx");
    c.limits.max_points = 150_000;
    c.auth.enabled = true;
    c.auth.tokens_file = Some(zenoh_tokens_file(d));
    c.zenoh.mode = "peer".into();
    c.zenoh.listen = vec![format!("tls/127.0.0.1:{port}")];
    c.zenoh.config_file = Some(zenoh_file);
    // tls/ with client certificates is an authenticating listener
    let r = server::start(unrealnet::api::validate(c).unwrap())
        .await
        .unwrap();
    let svc = r.service.clone();
    let endpoint = format!("tls/localhost:{port}");

    // no certificate, or one of another CA: no session
    assert!(
        tls_client(&endpoint, &ca_file, None).await.is_err(),
        "a Zenoh peer without a client certificate was let in"
    );
    assert!(
        tls_client(&endpoint, &ca_file, Some(&stranger))
            .await
            .is_err(),
        "a certificate of another CA was let in"
    );
    let a = tls_client(&endpoint, &ca_file, Some(&robot)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    // its own cloud is fused, the one for fleet-a-02 (sent first) never
    publish_for_self_and_other(&a, &svc).await;
    a.close().await.unwrap();
    r.shutdown().await;
}

//! The one accept loop of the gRPC and HTTP front-ends: HTTP/1 and HTTP/2
//! (gRPC) over hyper, with the connection limits, timeouts and graceful
//! shutdown of `[server]` in the config.
//!
//! * At most `max_connections` open connections per front-end, and
//!   `max_connections_per_ip` from one peer. At a limit, the oldest
//!   connection that has not sent a byte yet (from that peer, or from anyone
//!   for the total) is closed to make room (`reason="evicted"`), so idle
//!   sockets cannot lock a health probe, or the robots behind one NAT, out;
//!   when every connection is in use the new one is closed right after
//!   `accept` (so it holds no file descriptor). Both are counted in
//!   `unrealnet_connections_closed_total{reason="evicted"|"limit"|"limit_per_ip"}`.
//! * A connection that sends nothing within `header_timeout_s`, or whose
//!   HTTP/1 request headers take longer, is closed; so is one without a byte
//!   in either direction for `idle_timeout_s`. HTTP/2 pings every
//!   `keepalive_s` keep live streams busy and drop peers that stopped
//!   answering (abandoned streams end).
//! * `max_streams_per_connection` concurrent HTTP/2 streams.
//! * On shutdown the listener closes at once, every connection is asked to
//!   finish (HTTP/2 GOAWAY, HTTP/1 close after the current response) and the
//!   loop waits up to `shutdown_grace_s` for them; what is still open then
//!   is dropped, so shutdown always ends.

use crate::config::ServerConfig;
use crate::service::metrics::Metrics;
use crate::service::sender::Sender;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::service::TowerToHyperService;
use std::collections::HashMap;
use std::future::Future;
use std::net::IpAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// Connection settings of one front-end, from `[server]`.
#[derive(Debug, Clone)]
pub struct ConnSettings {
    /// `grpc` or `http` (metric label and log field).
    pub frontend: &'static str,
    /// Open connections in all.
    pub max_connections: usize,
    /// Open connections from one IP address.
    pub max_connections_per_ip: usize,
    /// Time to the first byte and to complete HTTP/1 headers.
    pub header_timeout: Duration,
    /// Time without a byte in either direction.
    pub idle_timeout: Duration,
    /// HTTP/2 keep-alive ping interval (and its answer's timeout).
    pub keepalive: Duration,
    /// HTTP/2 concurrent streams per connection.
    pub max_streams_per_connection: u32,
    /// Longest wait for open connections at shutdown.
    pub grace: Duration,
    /// Longest time from a request's first byte to its response headers.
    pub request_timeout: Duration,
}

impl ConnSettings {
    /// The settings of `frontend` from the (validated) server config.
    pub fn new(frontend: &'static str, c: &ServerConfig) -> Self {
        Self {
            frontend,
            max_connections: c.max_connections,
            max_connections_per_ip: c.max_connections_per_ip,
            header_timeout: Duration::from_secs_f64(c.header_timeout_s),
            idle_timeout: Duration::from_secs_f64(c.idle_timeout_s),
            keepalive: Duration::from_secs_f64(c.keepalive_s),
            max_streams_per_connection: c.max_streams_per_connection,
            grace: Duration::from_secs_f64(c.shutdown_grace_s),
            request_timeout: Duration::from_secs_f64(c.request_timeout_s),
        }
    }
}

/// The peer address of a request's connection (a request extension).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerIp(pub IpAddr);

/// Who sent a request, from its extensions: the [`Sender`] the auth check
/// put there (a token's entry), else its connection's peer address, else
/// the process itself (a request that came through no listener).
pub fn sender_of(ext: &axum::http::Extensions) -> Sender {
    if let Some(s) = ext.get::<Sender>() {
        return s.clone();
    }
    ext.get::<PeerIp>()
        .map_or(Sender::Local, |p| Sender::Peer(p.0))
}

/// Open connections, in all and per peer address.
#[derive(Default)]
struct Open {
    per_ip: Mutex<HashMap<IpAddr, PerIp>>,
}

/// One peer address's open connections.
#[derive(Default)]
struct PerIp {
    /// How many.
    n: usize,
    /// Their activity (dropped with their task), for eviction.
    conns: Vec<std::sync::Weak<Activity>>,
}

/// The oldest connection among `conns` that has not sent a byte yet and is
/// not being evicted already.
fn evictable(conns: &[std::sync::Weak<Activity>]) -> Option<Arc<Activity>> {
    conns
        .iter()
        .filter_map(std::sync::Weak::upgrade)
        .filter(|a| !a.got_bytes.load(Ordering::Relaxed) && !a.evicting.load(Ordering::Relaxed))
        .min_by_key(|a| a.since)
}

/// One admitted connection; dropping it frees its place.
struct Slot {
    open: Arc<Open>,
    ip: IpAddr,
    gauge: prometheus_client::metrics::gauge::Gauge,
}

impl Open {
    /// A place for a connection from `ip` (whose traffic `activity` will
    /// record), or the limit it would break. At a limit, the oldest
    /// connection that has not sent a byte yet (from `ip` for the per-peer
    /// limit, from anyone for the total) is evicted to make room: idle
    /// sockets cannot lock out a health probe or a robot behind the same
    /// address. The evicted one closes at once; its place is freed when
    /// its task ends, so the count may pass the limit by the evicted
    /// connections for that moment.
    fn admit(
        self: &Arc<Self>,
        ip: IpAddr,
        activity: &Arc<Activity>,
        s: &ConnSettings,
        gauge: &prometheus_client::metrics::gauge::Gauge,
    ) -> Result<Slot, &'static str> {
        let mut m = self.per_ip.lock().unwrap_or_else(|p| p.into_inner());
        let total: usize = m.values().map(|p| p.n).sum();
        if total >= s.max_connections {
            let victim = m
                .values()
                .filter_map(|p| evictable(&p.conns))
                .min_by_key(|a| a.since);
            match victim {
                Some(v) => v.evict(),
                None => return Err("limit"),
            }
        }
        let entry = m.entry(ip).or_default();
        entry.conns.retain(|w| w.strong_count() > 0);
        if entry.n >= s.max_connections_per_ip {
            match evictable(&entry.conns) {
                Some(v) => v.evict(),
                None => return Err("limit_per_ip"),
            }
        }
        entry.n += 1;
        entry.conns.push(Arc::downgrade(activity));
        gauge.inc();
        Ok(Slot {
            open: self.clone(),
            ip,
            gauge: gauge.clone(),
        })
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut m = self.open.per_ip.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = m.get_mut(&self.ip) {
            p.n -= 1;
            if p.n == 0 {
                m.remove(&self.ip);
            }
        }
        self.gauge.dec();
    }
}

/// When a connection last moved a byte, and whether it has sent one yet;
/// how the accept loop evicts it.
struct Activity {
    since: Instant,
    last_ms: AtomicU64,
    got_bytes: AtomicBool,
    /// Asked to close to make room ([`Open::admit`]).
    evicting: AtomicBool,
    evict: tokio::sync::Notify,
}

impl Activity {
    fn new() -> Arc<Self> {
        Arc::new(Self {
            since: Instant::now(),
            last_ms: AtomicU64::new(0),
            got_bytes: AtomicBool::new(false),
            evicting: AtomicBool::new(false),
            evict: tokio::sync::Notify::new(),
        })
    }

    /// Asks the connection to close (it has sent nothing yet).
    fn evict(&self) {
        self.evicting.store(true, Ordering::Relaxed);
        self.evict.notify_one();
    }

    fn touch(&self) {
        let ms = self.since.elapsed().as_millis() as u64;
        self.last_ms.store(ms, Ordering::Relaxed);
    }

    fn idle_for(&self) -> Duration {
        let last = Duration::from_millis(self.last_ms.load(Ordering::Relaxed));
        self.since.elapsed().saturating_sub(last)
    }
}

/// A stream that records its traffic in an [`Activity`].
struct Watched<T> {
    inner: T,
    activity: Arc<Activity>,
}

impl<T: AsyncRead + Unpin> AsyncRead for Watched<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        if buf.filled().len() > before {
            self.activity.touch();
            self.activity.got_bytes.store(true, Ordering::Relaxed);
        }
        r
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Watched<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        let r = Pin::new(&mut self.inner).poll_write(cx, buf);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch();
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        let r = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            self.activity.touch();
        }
        r
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// Resolves with the reason once the connection has been silent too long:
/// no first byte within `header_timeout`, or no byte for `idle_timeout`.
async fn idle_watch(activity: Arc<Activity>, s: &ConnSettings) -> &'static str {
    let tick = (s.header_timeout.min(s.idle_timeout) / 4).max(Duration::from_millis(25));
    loop {
        tokio::time::sleep(tick).await;
        if !activity.got_bytes.load(Ordering::Relaxed) {
            if activity.since.elapsed() >= s.header_timeout {
                return "first_byte_timeout";
            }
        } else if activity.idle_for() >= s.idle_timeout {
            return "idle";
        }
    }
}

/// A TLS acceptor, when the front-end serves TLS.
pub type Tls = Option<tokio_rustls::TlsAcceptor>;

/// Serves `app` on `listener` until `shutdown` resolves, then drains the
/// open connections for at most `settings.grace`.
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: axum::Router,
    tls: Tls,
    settings: ConnSettings,
    metrics: Arc<Metrics>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let settings = Arc::new(settings);
    let frontend = settings.frontend;
    let app = app.layer(axum::middleware::from_fn_with_state(
        (frontend, settings.request_timeout),
        request_timeout,
    ));
    let mut builder = auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(settings.header_timeout)
        .keep_alive(true);
    builder
        .http2()
        .timer(TokioTimer::new())
        .max_concurrent_streams(settings.max_streams_per_connection)
        .keep_alive_interval(Some(settings.keepalive))
        .keep_alive_timeout(settings.keepalive)
        .adaptive_window(true);
    let builder = Arc::new(builder);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let open = Arc::new(Open::default());
    let gauge = metrics.connections(frontend);
    tokio::pin!(shutdown);
    loop {
        let (tcp, peer) = tokio::select! {
            r = listener.accept() => match r {
                Ok(v) => v,
                Err(e) => {
                    // EMFILE and friends: back off instead of spinning
                    tracing::warn!(frontend, "accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let activity = Activity::new();
        let slot = match open.admit(peer.ip(), &activity, &settings, &gauge) {
            Ok(s) => s,
            Err(reason) => {
                metrics.connection_closed(frontend, reason);
                tracing::debug!(frontend, %peer, reason, "connection refused");
                continue;
            }
        };
        if let Err(e) = tcp.set_nodelay(true) {
            // no answer waits for a delayed ACK (40 ms per cost map without)
            tracing::debug!("TCP_NODELAY not set: {e}");
        }
        let (builder, settings, metrics, tls) = (
            builder.clone(),
            settings.clone(),
            metrics.clone(),
            tls.clone(),
        );
        // every request of the connection knows its peer (per-sender admission)
        let app = app.clone().layer(axum::Extension(PeerIp(peer.ip())));
        let watcher = graceful.watcher();
        tokio::spawn(async move {
            let _slot = slot;
            let watched = Watched {
                inner: tcp,
                activity: activity.clone(),
            };
            let closed = match tls {
                None => drive(watched, &builder, app, watcher, activity, &settings).await,
                Some(acceptor) => {
                    let handshake =
                        tokio::time::timeout(settings.header_timeout, acceptor.accept(watched));
                    let evicted = activity.clone();
                    let handshake = async {
                        tokio::select! {
                            r = handshake => Some(r),
                            () = evicted.evict.notified() => None,
                        }
                    };
                    match handshake.await {
                        None => Some("evicted"),
                        Some(r) => match r {
                            Ok(Ok(stream)) => {
                                drive(stream, &builder, app, watcher, activity, &settings).await
                            }
                            Ok(Err(e)) => {
                                tracing::debug!(frontend, %peer, "TLS handshake failed: {e}");
                                Some("tls_handshake")
                            }
                            Err(_) => Some("first_byte_timeout"),
                        },
                    }
                }
            };
            if let Some(reason) = closed {
                metrics.connection_closed(frontend, reason);
                tracing::debug!(frontend, %peer, reason, "connection closed by the server");
            }
        });
    }
    drop(listener);
    let still_open = graceful.count();
    if tokio::time::timeout(settings.grace, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            frontend,
            grace_s = settings.grace.as_secs_f64(),
            "connections still open after the shutdown grace period: closing them"
        );
    } else if still_open > 0 {
        tracing::info!(frontend, connections = still_open, "connections drained");
    }
    Ok(())
}

/// Serves `app` on one connection's stream (plain or TLS) until it ends
/// or goes silent; the reason when the server closed it.
async fn drive<I>(
    io: I,
    builder: &auto::Builder<TokioExecutor>,
    app: axum::Router,
    watcher: hyper_util::server::graceful::Watcher,
    activity: Arc<Activity>,
    s: &ConnSettings,
) -> Option<&'static str>
where
    I: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let svc = TowerToHyperService::new(app);
    let conn = watcher.watch(builder.serve_connection_with_upgrades(TokioIo::new(io), svc));
    let evicted = activity.clone();
    tokio::select! {
        r = conn => log_end(s.frontend, r),
        reason = idle_watch(activity, s) => Some(reason),
        () = evicted.evict.notified() => Some("evicted"),
    }
}

/// Logs how a connection ended; a timeout of hyper's own (HTTP/1 headers
/// not finished in `header_timeout`, an HTTP/2 ping not answered) is a
/// close by the server, counted like the watchdog's.
fn log_end(
    frontend: &str,
    r: Result<(), Box<dyn std::error::Error + Send + Sync>>,
) -> Option<&'static str> {
    let e = r.err()?;
    tracing::debug!(frontend, "connection ended: {e}");
    let timeout = e
        .downcast_ref::<hyper::Error>()
        .is_some_and(hyper::Error::is_timeout);
    timeout.then_some("header_timeout")
}

/// Ends a request that is still running `limit` after its first byte
/// (slowly sent bodies included) with 504 on HTTP or DEADLINE_EXCEEDED on
/// gRPC; its blocking work stops at its own deadline checks.
pub async fn request_timeout(
    axum::extract::State((frontend, limit)): axum::extract::State<(&'static str, Duration)>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(r) => r,
        Err(_) => {
            let msg = format!(
                "the request did not finish within server.request_timeout_s ({} s)",
                limit.as_secs_f64()
            );
            if frontend == "grpc" {
                tonic::Status::deadline_exceeded(msg).into_http::<axum::body::Body>()
            } else {
                let body =
                    serde_json::json!({ "error": { "code": "deadline_exceeded", "message": msg } });
                (axum::http::StatusCode::GATEWAY_TIMEOUT, axum::Json(body)).into_response()
            }
        }
    }
}

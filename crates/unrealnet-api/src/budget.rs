//! The server-wide budget of request body bytes in flight
//! (`server.max_request_bytes_in_flight`, [`Service::request_bytes`]): each
//! request body of gRPC and HTTP is wrapped in a [`Budgeted`] body that
//! takes one permit per byte as its frames arrive and gives them back when
//! the body is dropped (once the message is decoded or the request ends).
//! A request reserves what it announces on its first bytes: a gRPC
//! message's 5-byte prefix gives its length, an HTTP body its
//! `Content-Length`; so of several large requests at once, those that fit
//! are taken whole and the others are refused before their bytes are read,
//! instead of every one being cut halfway. Bytes past what was announced
//! (a second message, a body without a length) are taken as they come. A
//! request that does not fit ends with an error at once (gRPC
//! RESOURCE_EXHAUSTED, HTTP 400 naming the key), never a wait: requests
//! that each hold part of the budget cannot deadlock waiting for each
//! other, and concurrent large requests cannot sum in memory.

use crate::service::Service;
use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Boxed body error (what axum and tonic take).
type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// `req` with its body counted against `service`'s budget (the one wrapping
/// the gRPC and HTTP front-ends share); `refuse` makes the error a refused
/// body ends with.
pub fn budgeted(
    req: axum::extract::Request,
    service: &Service,
    announced: Announced,
    refuse: fn(String) -> BoxError,
) -> axum::extract::Request {
    req.map(|body| axum::body::Body::new(Budgeted::new(body, service, announced, refuse)))
}

/// What a body announces of its size before it is read.
#[derive(Debug, Clone, Copy)]
pub enum Announced {
    /// A gRPC message: its 5-byte prefix (flag, length) gives its size.
    GrpcPrefix,
    /// An HTTP body's `Content-Length`, if it has one.
    Length(Option<usize>),
}

/// A request body whose bytes count against the budget while it lives.
pub struct Budgeted<B> {
    inner: B,
    budget: Arc<Semaphore>,
    held: Option<OwnedSemaphorePermit>,
    /// The budget's size, for the refusal's message.
    max: usize,
    /// Builds the refusal (a gRPC status, or an HTTP error).
    refuse: fn(String) -> BoxError,
    announced: Announced,
    /// The first bytes of a gRPC body, until its prefix is complete.
    prefix: Vec<u8>,
    /// Whether what the body announced was reserved already.
    reserved: bool,
    /// Bytes seen so far.
    seen: usize,
}

impl<B> Budgeted<B> {
    /// `inner` counted against `service`'s budget; `refuse` makes the error
    /// a refused frame ends the body with.
    pub fn new(
        inner: B,
        service: &Service,
        announced: Announced,
        refuse: fn(String) -> BoxError,
    ) -> Self {
        Self {
            inner,
            budget: service.request_bytes().clone(),
            held: None,
            max: service.config().server.max_request_bytes_in_flight,
            refuse,
            announced,
            prefix: Vec::new(),
            reserved: false,
            seen: 0,
        }
    }

    /// Bytes this body holds of the budget now.
    pub fn held(&self) -> usize {
        self.held
            .as_ref()
            .map_or(0, OwnedSemaphorePermit::num_permits)
    }

    /// The size the body announced, once known (`None`: not yet, or none).
    fn announced_size(&mut self, data: &[u8]) -> Option<usize> {
        match self.announced {
            Announced::Length(n) => n,
            Announced::GrpcPrefix => {
                let need = 5usize.saturating_sub(self.prefix.len());
                self.prefix.extend_from_slice(&data[..need.min(data.len())]);
                (self.prefix.len() == 5).then(|| {
                    let len = u32::from_be_bytes([
                        self.prefix[1],
                        self.prefix[2],
                        self.prefix[3],
                        self.prefix[4],
                    ]);
                    5 + len as usize
                })
            }
        }
    }

    /// Holds at least `bytes` of the budget, or says why not.
    fn hold(&mut self, bytes: usize) -> Result<(), String> {
        let more = bytes.saturating_sub(self.held());
        if more == 0 {
            return Ok(());
        }
        let taken = u32::try_from(more)
            .ok()
            .and_then(|n| self.budget.clone().try_acquire_many_owned(n).ok());
        match taken {
            Some(p) => {
                match &mut self.held {
                    Some(held) => held.merge(p),
                    None => self.held = Some(p),
                }
                Ok(())
            }
            None => {
                // give back what this request holds: it ends here
                self.held = None;
                Err(format!(
                    "the request needs {bytes} bytes of request bodies in flight and the server holds \
                     server.max_request_bytes_in_flight ({} bytes) of them already; refused before it was read, try again",
                    self.max
                ))
            }
        }
    }
}

impl<B> Body for Budgeted<B>
where
    B: Body<Data = Bytes> + Unpin,
    B::Error: Into<BoxError>,
{
    type Data = Bytes;
    type Error = BoxError;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, BoxError>>> {
        let this = self.get_mut();
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(data) = frame.data_ref() {
                    this.seen += data.len();
                    let mut want = this.seen;
                    if !this.reserved
                        && let Some(size) = this.announced_size(data)
                    {
                        this.reserved = true;
                        want = want.max(size);
                    }
                    if let Err(why) = this.hold(want) {
                        return Poll::Ready(Some(Err((this.refuse)(why))));
                    }
                }
                Poll::Ready(Some(Ok(frame)))
            }
            Poll::Ready(Some(Err(e))) => Poll::Ready(Some(Err(e.into()))),
            Poll::Ready(None) => Poll::Ready(None),
            Poll::Pending => Poll::Pending,
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

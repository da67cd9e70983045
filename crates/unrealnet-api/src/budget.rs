//! The server-wide budget of request body bytes in flight
//! (`server.max_request_bytes_in_flight`, [`Service::request_bytes`]): each
//! request body of gRPC and HTTP is wrapped in a [`Budgeted`] body that
//! takes one permit per byte as its frames arrive and gives them back when
//! the body is dropped (once the message is decoded or the request ends).
//! A frame that would pass the budget ends the body with an error at once
//! (gRPC RESOURCE_EXHAUSTED, HTTP 413), never a wait: requests that each
//! hold part of the budget cannot deadlock waiting for each other, and
//! concurrent large requests are refused instead of summing in memory.

use crate::service::Service;
use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Boxed body error (what axum and tonic take).
type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// A request body whose bytes count against the budget while it lives.
pub struct Budgeted<B> {
    inner: B,
    budget: Arc<Semaphore>,
    held: Option<OwnedSemaphorePermit>,
    /// The budget's size, for the refusal's message.
    max: usize,
    /// Builds the refusal (a gRPC status, or an HTTP error).
    refuse: fn(String) -> BoxError,
}

impl<B> Budgeted<B> {
    /// `inner` counted against `service`'s budget; `refuse` makes the error
    /// a refused frame ends the body with.
    pub fn new(inner: B, service: &Service, refuse: fn(String) -> BoxError) -> Self {
        Self {
            inner,
            budget: service.request_bytes().clone(),
            held: None,
            max: service.config().server.max_request_bytes_in_flight,
            refuse,
        }
    }

    /// Bytes this body holds of the budget now.
    pub fn held(&self) -> usize {
        self.held
            .as_ref()
            .map_or(0, OwnedSemaphorePermit::num_permits)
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
                let n = frame.data_ref().map_or(0, Bytes::len);
                if n > 0 {
                    let permits = u32::try_from(n).unwrap_or(u32::MAX);
                    match this.budget.clone().try_acquire_many_owned(permits) {
                        Ok(p) => match &mut this.held {
                            Some(held) => held.merge(p),
                            None => this.held = Some(p),
                        },
                        Err(_) => {
                            let held = this.held();
                            // give back what this request holds: it ends here
                            this.held = None;
                            return Poll::Ready(Some(Err((this.refuse)(format!(
                                "the server holds server.max_request_bytes_in_flight ({} bytes) of request \
                                 bodies in flight already; this request's {} bytes so far were refused, try again",
                                this.max,
                                held + n
                            )))));
                        }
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

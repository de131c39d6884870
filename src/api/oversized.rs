//! Requests that declare a body over the upload limit are answered `413` before any handler
//! runs, and the client is still heard out.
//!
//! A server that answers early and closes a connection with unread request data in its
//! receive buffer resets it, and the client, still writing, then loses the answer (a broken
//! pipe instead of the problem that says why). So the body is read and discarded first, up to
//! a bound in bytes and in time ("lingering close"). A client that sent
//! `Expect: 100-continue`, as curl does for large uploads, is answered at once and never sends
//! the body.

use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use futures::StreamExt;

use super::ApiError;

/// Most bytes beyond the limit read and discarded before answering.
const DRAIN_BYTES: u64 = 64 << 20;
/// Longest time spent discarding.
const DRAIN_TIME: Duration = Duration::from_secs(10);

pub async fn refuse_oversized(State(limit): State<u64>, request: Request, next: Next) -> Response {
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    let Some(length) = declared.filter(|&length| length > limit) else {
        return next.run(request).await;
    };
    let expects_continue = request
        .headers()
        .get(header::EXPECT)
        .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
    if !expects_continue && length <= limit.saturating_add(DRAIN_BYTES) {
        let mut body = request.into_body().into_data_stream();
        let _ = tokio::time::timeout(DRAIN_TIME, async {
            while let Some(Ok(_)) = body.next().await {}
        })
        .await;
    }
    ApiError::PayloadTooLarge(format!(
        "the request body is {length} bytes; the upload limit is {limit} bytes"
    ))
    .into_response()
}

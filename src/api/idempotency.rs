//! `Idempotency-Key` on the requests that create something (`POST /scenes`, `POST /jobs`): a
//! client that lost the answer to a network error sends the request again with the same key
//! and gets the first answer, marked `Idempotent-Replayed: true`, instead of a second scene or
//! job. A key sent with another request is a `422`; one whose first request is still being
//! handled is a `409` with `Retry-After`. Other routes ignore the header: they are idempotent
//! already, or (an `/act` step) recovered by the episode.

use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::{ApiError, AppState};
use crate::store::idempotency::{Claim, StoredAnswer};

pub const IDEMPOTENCY_KEY: &str = "idempotency-key";
pub const REPLAYED: &str = "idempotent-replayed";
/// The longest key taken.
const MAX_KEY_LEN: usize = 255;
/// The largest answer kept (the routes answer with a record of a few kilobytes).
const MAX_ANSWER_BYTES: usize = 1 << 20;

/// The routes whose requests a key makes safe to send again.
fn takes_key(method: &Method, path: &str) -> bool {
    method == Method::POST && matches!(path, "/scenes" | "/jobs")
}

/// The request's key, if it sent one: 1 to 255 printable ASCII characters, without spaces; in
/// double quotes (the IETF draft's structured-field string), the quotes are not part of it.
fn key_of(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(value) = headers.get(IDEMPOTENCY_KEY) else {
        return Ok(None);
    };
    let text = value.to_str().unwrap_or_default().trim();
    let key = text
        .strip_prefix('"')
        .and_then(|t| t.strip_suffix('"'))
        .filter(|t| !t.is_empty())
        .unwrap_or(text);
    if key.is_empty() || key.len() > MAX_KEY_LEN || !key.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(ApiError::BadRequest(format!(
            "header Idempotency-Key: 1 to {MAX_KEY_LEN} printable ASCII characters, without spaces (a UUID, say)"
        )));
    }
    Ok(Some(key.to_owned()))
}

/// What makes two requests the same request: the query, the content type and the body.
fn digest(query: Option<&str>, content_type: Option<&HeaderValue>, body: &[u8]) -> String {
    let mut hash = Sha256::new();
    for part in [
        query.unwrap_or_default().as_bytes(),
        content_type.map(HeaderValue::as_bytes).unwrap_or_default(),
    ] {
        hash.update((part.len() as u64).to_le_bytes());
        hash.update(part);
    }
    hash.update(body);
    format!("{:x}", hash.finalize())
}

fn replayed(answer: StoredAnswer) -> Response {
    let mut response = Response::new(Body::from(answer.body));
    *response.status_mut() = StatusCode::from_u16(answer.status).unwrap_or(StatusCode::OK);
    let headers = response.headers_mut();
    headers.insert(REPLAYED, HeaderValue::from_static("true"));
    for (name, value) in [
        (header::LOCATION, answer.location),
        (header::CONTENT_TYPE, answer.content_type),
    ] {
        if let Some(value) = value.and_then(|v| HeaderValue::from_str(&v).ok()) {
            headers.insert(name, value);
        }
    }
    response
}

/// A claim that is released unless its request is answered with success (it failed, or it
/// was dropped at the request timeout), so that a retry runs it again.
struct Claimed {
    state: AppState,
    key: Option<String>,
}

impl Claimed {
    async fn release(&mut self) {
        if let Some(key) = self.key.take() {
            if let Err(error) = self.state.store.release_idempotency_key(&key).await {
                tracing::warn!(%error, "an idempotency key was not released");
            }
        }
    }
}

impl Drop for Claimed {
    fn drop(&mut self) {
        if let Some(key) = self.key.take() {
            let store = self.state.store.clone();
            tokio::spawn(async move {
                if let Err(error) = store.release_idempotency_key(&key).await {
                    tracing::warn!(%error, "an idempotency key was not released");
                }
            });
        }
    }
}

pub async fn replay_or_run(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    if !takes_key(request.method(), request.uri().path()) {
        return Ok(next.run(request).await);
    }
    let Some(key) = key_of(request.headers())? else {
        return Ok(next.run(request).await);
    };
    let (parts, body) = request.into_parts();
    let limit = usize::try_from(state.settings.max_upload_bytes).unwrap_or(usize::MAX);
    let bytes = axum::body::to_bytes(body, limit).await.map_err(|_| {
        ApiError::PayloadTooLarge(format!(
            "the request body is over the upload limit of {limit} bytes"
        ))
    })?;
    let route = format!("{} {}", parts.method, parts.uri.path());
    // An upload's hundreds of megabytes take a second to hash: off the async workers.
    let (query, content_type, body) = (
        parts.uri.query().map(str::to_owned),
        parts.headers.get(header::CONTENT_TYPE).cloned(),
        bytes.clone(),
    );
    let digest =
        tokio::task::spawn_blocking(move || digest(query.as_deref(), content_type.as_ref(), &body))
            .await
            .map_err(super::error::join_error)?;
    match state
        .store
        .claim_idempotency_key(&key, &route, &digest)
        .await?
    {
        Claim::Fresh => {}
        Claim::Answered(answer) => return Ok(replayed(answer)),
        Claim::InProgress => {
            let mut busy = ApiError::Conflict(format!(
                "a request with Idempotency-Key {key} is still being handled; send it again once that one is answered"
            ))
            .into_response();
            busy.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
            return Ok(busy);
        }
        Claim::OtherRequest { route: first } => {
            return Err(ApiError::Unprocessable(format!(
                "Idempotency-Key {key} was sent with another request ({first}, or another body or query); a new request needs a new key"
            )))
        }
    }
    let mut claimed = Claimed {
        state: state.clone(),
        key: Some(key.clone()),
    };
    let response = next
        .run(Request::from_parts(parts, Body::from(bytes)))
        .await;
    if !response.status().is_success() {
        claimed.release().await;
        return Ok(response);
    }
    let (parts, body) = response.into_parts();
    let body = axum::body::to_bytes(body, MAX_ANSWER_BYTES)
        .await
        .map_err(|e| ApiError::internal(format!("reading an answer to keep: {e}")))?;
    let header_text = |name| {
        parts
            .headers
            .get(name)
            .and_then(|v: &HeaderValue| v.to_str().ok())
            .map(str::to_owned)
    };
    let answer = StoredAnswer {
        status: parts.status.as_u16(),
        location: header_text(header::LOCATION),
        content_type: header_text(header::CONTENT_TYPE),
        body: String::from_utf8_lossy(&body).into_owned(),
    };
    match state.store.answer_idempotency_key(&key, &answer).await {
        Ok(()) => claimed.key = None,
        Err(error) => tracing::warn!(%error, %key, "an idempotency key's answer was not kept"),
    }
    Ok(Response::from_parts(parts, Body::from(body)).into_response())
}

//! [`ApiError`]: every way a request can fail, answered as RFC 9457 `application/problem+json`
//! with a `type` naming the kind of problem, a `title`, the `status` and a `detail` naming this
//! one. Client errors are logged at debug (they are the client's to fix), server errors at
//! error.

use std::time::Duration;

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::infer::act::ActError;
use crate::infer::InferError;
use crate::jobs::submit::SubmitError;
use crate::scene::SceneError;
use crate::store::StoreError;

pub const PROBLEM_JSON: &str = "application/problem+json";

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    Unauthorized(String),
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    MethodNotAllowed(String),
    #[error("{0}")]
    Conflict(String),
    #[error("{0}")]
    PayloadTooLarge(String),
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// Well-formed but impossible: an invalid scene, an unknown config key, an image that
    /// matches no view.
    #[error("{0}")]
    Unprocessable(String),
    #[error("the request took longer than {0:?}")]
    Timeout(Duration),
    /// Temporarily unable to serve; `retry_after` in seconds becomes a `Retry-After` header.
    #[error("{detail}")]
    Unavailable {
        detail: String,
        retry_after: Option<u64>,
    },
    #[error("{0}")]
    Internal(String),
}

#[derive(Serialize)]
struct Problem<'a> {
    #[serde(rename = "type")]
    kind: String,
    title: &'a str,
    status: u16,
    detail: String,
}

impl ApiError {
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed(_) => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Unprocessable(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::Timeout(_) | ApiError::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The problem type's short name: the last segment of its `type` URI.
    pub fn slug(&self) -> &'static str {
        match self {
            ApiError::BadRequest(_) => "bad-request",
            ApiError::Unauthorized(_) => "unauthorized",
            ApiError::NotFound(_) => "not-found",
            ApiError::MethodNotAllowed(_) => "method-not-allowed",
            ApiError::Conflict(_) => "conflict",
            ApiError::PayloadTooLarge(_) => "payload-too-large",
            ApiError::UnsupportedMediaType(_) => "unsupported-media-type",
            ApiError::Unprocessable(_) => "unprocessable",
            ApiError::Timeout(_) => "timeout",
            ApiError::Unavailable { .. } => "unavailable",
            ApiError::Internal(_) => "internal",
        }
    }

    fn title(&self) -> &'static str {
        match self {
            ApiError::BadRequest(_) => "Bad request",
            ApiError::Unauthorized(_) => "Authentication required",
            ApiError::NotFound(_) => "Not found",
            ApiError::MethodNotAllowed(_) => "Method not allowed",
            ApiError::Conflict(_) => "Conflict with the current state",
            ApiError::PayloadTooLarge(_) => "Request body too large",
            ApiError::UnsupportedMediaType(_) => "Unsupported media type",
            ApiError::Unprocessable(_) => "Request cannot be processed",
            ApiError::Timeout(_) => "Request timed out",
            ApiError::Unavailable { .. } => "Service unavailable",
            ApiError::Internal(_) => "Internal server error",
        }
    }

    /// Wraps a failure that is the server's, not the client's.
    pub fn internal(error: impl std::fmt::Display) -> ApiError {
        ApiError::Internal(error.to_string())
    }
}

/// The `type` URI of a problem slug.
pub fn problem_type(slug: &str) -> String {
    format!("urn:hausr:problem:{slug}")
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let detail = self.to_string();
        if status.is_server_error()
            && !matches!(self, ApiError::Timeout(_) | ApiError::Unavailable { .. })
        {
            tracing::error!(status = status.as_u16(), %detail, "request failed");
        } else {
            tracing::debug!(status = status.as_u16(), %detail, "request refused");
        }
        let body = Problem {
            kind: problem_type(self.slug()),
            title: self.title(),
            status: status.as_u16(),
            detail,
        };
        let mut response =
            (status, serde_json::to_string(&body).unwrap_or_default()).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        match &self {
            ApiError::Unauthorized(_) => {
                headers.insert(
                    header::WWW_AUTHENTICATE,
                    HeaderValue::from_static("Bearer realm=\"hausr\""),
                );
            }
            ApiError::Unavailable {
                retry_after: Some(seconds),
                ..
            } => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from(*seconds));
            }
            _ => {}
        }
        response
    }
}

impl From<StoreError> for ApiError {
    fn from(error: StoreError) -> ApiError {
        match error {
            StoreError::NotFound { .. } => ApiError::NotFound(error.to_string()),
            StoreError::Conflict(detail) => ApiError::Conflict(detail),
            StoreError::Database(sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed) => {
                ApiError::Unavailable {
                    detail: format!("the database is not available: {error}"),
                    retry_after: Some(1),
                }
            }
            other => ApiError::internal(other),
        }
    }
}

impl From<SubmitError> for ApiError {
    fn from(error: SubmitError) -> ApiError {
        match error {
            SubmitError::Invalid(reason) => ApiError::Unprocessable(reason),
            SubmitError::Store(e) => e.into(),
        }
    }
}

impl From<InferError> for ApiError {
    fn from(error: InferError) -> ApiError {
        match error {
            InferError::Unknown(detail) | InferError::Invalid(detail) => {
                ApiError::Unprocessable(detail)
            }
            InferError::Busy {
                detail,
                retry_after,
            } => ApiError::Unavailable {
                detail,
                retry_after: Some(retry_after),
            },
            InferError::Internal(detail) => ApiError::Internal(detail),
        }
    }
}

/// `/act`'s refusals: the request's fault is `422`, an episode this server does not know
/// `404`, the store's and the model service's failures as theirs are everywhere.
impl From<ActError> for ApiError {
    fn from(error: ActError) -> ApiError {
        match error {
            ActError::Refused(detail) => ApiError::Unprocessable(detail),
            ActError::UnknownEpisode(detail) => ApiError::NotFound(detail),
            ActError::Infer(e) => e.into(),
            ActError::Store(e) => e.into(),
            ActError::Internal(detail) => ApiError::Internal(detail),
        }
    }
}

/// An uploaded scene that cannot be read: the client's file is at fault.
pub fn scene_upload_error(error: SceneError) -> ApiError {
    match error {
        SceneError::UnknownFormat { .. } => ApiError::UnsupportedMediaType(error.to_string()),
        SceneError::TooLarge { .. } => ApiError::PayloadTooLarge(error.to_string()),
        // Named as the upload's query parameters, which the request left out.
        SceneError::MissingOptions { .. } => ApiError::BadRequest(error.to_string()),
        SceneError::Io { .. } | SceneError::Invalid { .. } | SceneError::UnsafeArchive { .. } => {
            ApiError::Unprocessable(error.to_string())
        }
    }
}

/// A blocking task that panicked or was cancelled.
pub fn join_error(error: tokio::task::JoinError) -> ApiError {
    ApiError::internal(format!("a worker thread failed: {error}"))
}

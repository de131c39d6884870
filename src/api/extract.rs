//! Request extractors whose failures are [`ApiError`]s (axum's own answer in plain text):
//! JSON bodies, query strings, uploaded files (raw body or multipart), and ids in paths.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Multipart, Query, Request};
use axum::http::request::Parts;
use axum::http::{header, StatusCode};
use serde::de::DeserializeOwned;

use super::ApiError;
use crate::store::Id;

/// Maps one of axum's rejections (status and text) onto a problem.
fn rejection(status: StatusCode, text: String) -> ApiError {
    match status {
        StatusCode::PAYLOAD_TOO_LARGE => {
            ApiError::PayloadTooLarge(format!("the request body exceeds the upload limit: {text}"))
        }
        StatusCode::UNSUPPORTED_MEDIA_TYPE => ApiError::UnsupportedMediaType(text),
        StatusCode::UNPROCESSABLE_ENTITY => ApiError::Unprocessable(text),
        status if status.is_server_error() => ApiError::Internal(text),
        _ => ApiError::BadRequest(text),
    }
}

/// A JSON body: malformed JSON is `400`, JSON of the wrong shape (unknown field, wrong type)
/// `422`, another content type `415`.
pub struct ApiJson<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        match axum::Json::<T>::from_request(request, state).await {
            Ok(axum::Json(value)) => Ok(ApiJson(value)),
            Err(e) => Err(rejection(e.status(), e.body_text())),
        }
    }
}

/// A query string; one that does not parse is `400`.
pub struct ApiQuery<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        match Query::<T>::from_request_parts(parts, state).await {
            Ok(Query(value)) => Ok(ApiQuery(value)),
            Err(e) => Err(ApiError::BadRequest(e.body_text())),
        }
    }
}

/// An uploaded file: the raw request body, or the first file part of a
/// `multipart/form-data` body (what an HTML form sends).
pub struct Upload {
    pub bytes: Bytes,
    /// The part's file name, for multipart uploads that give one.
    pub filename: Option<String>,
}

impl<S: Send + Sync> FromRequest<S> for Upload {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        if is_content_type(request.headers(), "multipart/form-data") {
            let mut multipart = Multipart::from_request(request, state)
                .await
                .map_err(|e| rejection(e.status(), e.body_text()))?;
            while let Some(field) = multipart
                .next_field()
                .await
                .map_err(|e| rejection(e.status(), e.body_text()))?
            {
                if !is_file_part(&field) {
                    continue;
                }
                let filename = field.file_name().map(str::to_owned);
                let bytes = field
                    .bytes()
                    .await
                    .map_err(|e| rejection(e.status(), e.body_text()))?;
                return Ok(Upload { bytes, filename });
            }
            return Err(no_file_part());
        }
        let bytes = Bytes::from_request(request, state)
            .await
            .map_err(|e| rejection(e.status(), e.body_text()))?;
        Ok(Upload {
            bytes,
            filename: None,
        })
    }
}

/// Text fields (form inputs) are skipped: a file is a part with a file name or, from clients
/// that send none, a part named like one.
fn is_file_part(field: &axum::extract::multipart::Field<'_>) -> bool {
    field.file_name().is_some() || matches!(field.name(), Some("file" | "image" | "scene"))
}

fn no_file_part() -> ApiError {
    ApiError::BadRequest(
        "the multipart body has no file part (a part with a filename, or named 'file')".into(),
    )
}

/// Every uploaded file, in the order sent: the raw request body as one file, or each file
/// part of a `multipart/form-data` body.
pub struct Uploads(pub Vec<Bytes>);

impl<S: Send + Sync> FromRequest<S> for Uploads {
    type Rejection = ApiError;

    async fn from_request(request: Request, state: &S) -> Result<Self, ApiError> {
        if !is_content_type(request.headers(), "multipart/form-data") {
            let bytes = Bytes::from_request(request, state)
                .await
                .map_err(|e| rejection(e.status(), e.body_text()))?;
            return Ok(Uploads(vec![bytes]));
        }
        let mut multipart = Multipart::from_request(request, state)
            .await
            .map_err(|e| rejection(e.status(), e.body_text()))?;
        let mut files = Vec::new();
        while let Some(field) = multipart
            .next_field()
            .await
            .map_err(|e| rejection(e.status(), e.body_text()))?
        {
            if is_file_part(&field) {
                files.push(
                    field
                        .bytes()
                        .await
                        .map_err(|e| rejection(e.status(), e.body_text()))?,
                );
            }
        }
        if files.is_empty() {
            return Err(no_file_part());
        }
        Ok(Uploads(files))
    }
}

/// Whether the request's content type is `essence` (parameters and case ignored).
pub fn is_content_type(headers: &axum::http::HeaderMap, essence: &str) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case(essence))
}

/// Parses an id from a path segment. Ids are parsed before anything touches the store or the
/// data dir; one that is not a UUID names nothing, so it is `404`.
pub fn parse_id(what: &str, text: &str) -> Result<Id, ApiError> {
    text.parse()
        .map_err(|_| ApiError::NotFound(format!("no {what} with id '{text}' (ids are UUIDs)")))
}

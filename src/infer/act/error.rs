//! Why `/act` did not answer; the HTTP route maps each onto a status.

use crate::infer::decode_pool::DecodeFailed;
use crate::infer::InferError;
use crate::store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum ActError {
    /// The request cannot be answered as sent (`422`); the message names the field at fault.
    #[error("{0}")]
    Refused(String),
    /// A step of an episode this server does not know (`404`).
    #[error("{0}")]
    UnknownEpisode(String),
    /// What serving the checkpoint said: unknown, invalid, busy, failed.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// The store failed (or has no such row), as every route reports it.
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Internal(String),
}

/// A refusal of the request (`422`).
pub(super) fn refused(detail: impl Into<String>) -> ActError {
    ActError::Refused(detail.into())
}

/// A decoding thread that failed.
pub(super) fn decode_failed(error: DecodeFailed) -> ActError {
    ActError::Internal(error.to_string())
}

/// A blocking task that panicked or was cancelled.
pub(super) fn join_error(error: tokio::task::JoinError) -> ActError {
    ActError::Internal(format!("a worker thread failed: {error}"))
}

//! Errors of the store. `NotFound` and `Conflict` are the caller's to explain; the others mean
//! the database or the data dir is in trouble.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("no {what} with id {id}")]
    NotFound { what: &'static str, id: String },

    /// The change contradicts the state (e.g. deleting a scene a queued job uses).
    #[error("{0}")]
    Conflict(String),

    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),

    /// The database (or another service the store needs) could not be reached; the message
    /// names it and its URL without a password.
    #[error("{0}")]
    Unreachable(String),

    #[error("database migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),

    /// A connection setting did not take effect (read back after connecting).
    #[error("database setting: {0}")]
    Setting(String),

    #[error("{path}: {reason}")]
    Io { path: String, reason: String },

    /// A stored file or column that should parse does not.
    #[error("corrupt store: {0}")]
    Corrupt(String),

    /// The object store failed an operation; the message names it.
    #[error("{0}")]
    Objects(String),

    #[error(transparent)]
    Scene(#[from] crate::scene::SceneError),
}

impl StoreError {
    pub fn not_found(what: &'static str, id: impl ToString) -> StoreError {
        StoreError::NotFound {
            what,
            id: id.to_string(),
        }
    }

    pub fn io(path: &std::path::Path, error: impl std::fmt::Display) -> StoreError {
        StoreError::Io {
            path: path.display().to_string(),
            reason: error.to_string(),
        }
    }

    pub fn corrupt(what: impl std::fmt::Display) -> StoreError {
        StoreError::Corrupt(what.to_string())
    }
}

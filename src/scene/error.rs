//! Errors of reading, validating and writing scenes. Every variant names the file (`file`)
//! and, where it applies, the dataset or field and the state, so a user can find the problem.

use thiserror::Error;

use super::capture::MissingOption;

#[derive(Debug, Error)]
pub enum SceneError {
    #[error("{file}: {reason}")]
    Io { file: String, reason: String },

    #[error("{file}: not a scene file (expected HDF5, zip or tar.gz by content)")]
    UnknownFormat { file: String },

    #[error("{file}: {what} exceeds the limit of {limit} bytes")]
    TooLarge {
        file: String,
        what: String,
        limit: u64,
    },

    #[error("{file}: {}{}: {reason}", field, state.map(|s| format!(" (state {s})")).unwrap_or_default())]
    Invalid {
        file: String,
        /// Dataset (HDF5), manifest field or archive entry at fault.
        field: String,
        state: Option<usize>,
        reason: String,
    },

    #[error("{file}: archive rejected: {reason}")]
    UnsafeArchive { file: String, reason: String },

    /// A capture that needs build options it was not given. Shown with the options named as
    /// fields (query parameters); the CLI names its flags ([`MissingOption::message`]).
    #[error("{file}: {}", missing.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
    MissingOptions {
        file: String,
        missing: Vec<MissingOption>,
    },
}

impl SceneError {
    pub fn missing(source: &str, missing: Vec<MissingOption>) -> SceneError {
        SceneError::MissingOptions {
            file: source.to_string(),
            missing,
        }
    }

    pub fn io(source: &str, error: impl std::fmt::Display) -> SceneError {
        SceneError::Io {
            file: source.to_string(),
            reason: error.to_string(),
        }
    }

    pub fn invalid(
        source: &str,
        field: impl Into<String>,
        state: Option<usize>,
        reason: impl Into<String>,
    ) -> SceneError {
        SceneError::Invalid {
            file: source.to_string(),
            field: field.into(),
            state,
            reason: reason.into(),
        }
    }
}

//! COLMAP sparse models (being written).
use super::{Capture, Files};
use crate::scene::SceneError;

/// The capture's root for a model in `dir` (`x/sparse/0/` → `x/`).
pub fn capture_root(dir: &str) -> String {
    dir.to_string()
}

pub fn read(source: &str, _files: &Files, root: &str) -> Result<Capture, SceneError> {
    Err(SceneError::invalid(
        source,
        format!("{root}sparse"),
        None,
        "not read yet",
    ))
}

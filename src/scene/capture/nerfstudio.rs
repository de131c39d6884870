//! nerfstudio's `transforms.json` (being written).
use super::{Capture, Files};
use crate::scene::SceneError;

pub fn read(source: &str, _files: &Files, root: &str) -> Result<Capture, SceneError> {
    Err(SceneError::invalid(
        source,
        format!("{root}transforms.json"),
        None,
        "not read yet",
    ))
}

//! Robot odometry logs `poses.csv` (being written).
use super::{Capture, Files, ReadOptions};
use crate::scene::SceneError;

pub fn read(
    source: &str,
    _files: &Files,
    root: &str,
    _options: &ReadOptions,
) -> Result<Capture, SceneError> {
    Err(SceneError::invalid(
        source,
        format!("{root}poses.csv"),
        None,
        "not read yet",
    ))
}

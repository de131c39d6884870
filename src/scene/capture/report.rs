//! What building a scene from a capture found: shown by the CLI, answered by the capture job,
//! kept in the scene and drawn as its map.

use serde::{Deserialize, Serialize};

/// The report of one build (filled in as the builder is written).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CaptureReport {
    pub layout: String,
    pub frames_read: usize,
    pub frames_used: usize,
}

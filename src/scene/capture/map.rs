//! A captured scene's top-down map (being written by the lead; a stub so the route builds).
use crate::scene::{Scene, SceneError};

/// The scene drawn from above as PNG.
pub fn map_png(_scene: &Scene) -> Result<Vec<u8>, SceneError> {
    todo!("capture::map::map_png is being written")
}

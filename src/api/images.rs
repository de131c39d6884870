//! Images arriving in requests: decoded with size limits (a small file can claim a huge
//! image), and goal images matched to a scene's views after the training preprocessing. All
//! functions here are CPU work: call them from a blocking thread.

use std::io::Cursor;

use image::{ImageFormat, RgbImage};

use super::ApiError;
use crate::env::decode::{self, DecodeError};
use crate::env::preprocess_view;
use crate::scene_cache::LoadedScene;

pub use crate::env::decode::MAX_IMAGE_SIDE;

/// A refusal of an image as a problem: not PNG or JPEG by its first bytes is `415`, anything
/// else (corrupt, too large, CMYK) `422`.
pub fn decode_error(error: DecodeError) -> ApiError {
    match error {
        DecodeError::NotAnImage => ApiError::UnsupportedMediaType(error.to_string()),
        other => ApiError::Unprocessable(other.to_string()),
    }
}

/// Decodes a PNG or JPEG (told apart by content) into RGB, in full.
pub fn decode_image(bytes: &[u8]) -> Result<RgbImage, ApiError> {
    decode::decode_rgb(bytes).map_err(decode_error)
}

/// Decodes a PNG or JPEG straight to its preprocessed frame at `resolution`, as cheaply as
/// the format allows ([`decode::decode_frame`]).
pub fn decode_frame(bytes: &[u8], resolution: u32) -> Result<Vec<u8>, ApiError> {
    decode::decode_frame(bytes, resolution).map_err(decode_error)
}

pub fn encode_png(image: &RgbImage) -> Result<Vec<u8>, ApiError> {
    let mut out = Cursor::new(Vec::new());
    image
        .write_to(&mut out, ImageFormat::Png)
        .map_err(ApiError::internal)?;
    Ok(out.into_inner())
}

/// The scene state an image shows.
#[derive(Debug, Clone, Copy)]
pub struct GoalMatch {
    pub state: usize,
    /// Mean absolute difference (0..255) between the preprocessed image and the state's
    /// preprocessed view.
    pub distance: f32,
}

/// Matches `image` to the nearest view of the scene, both preprocessed as in training; an
/// image farther than `max_distance` from every view is `422`: a goal is never guessed.
pub fn match_goal(
    loaded: &LoadedScene,
    image: &RgbImage,
    max_distance: f32,
) -> Result<GoalMatch, ApiError> {
    let frames = loaded.match_frames();
    let frame = preprocess_view(image, frames.resolution());
    let (state, distance) = frames.nearest(&frame);
    if distance > max_distance {
        return Err(ApiError::Unprocessable(format!(
            "the image matches no view of scene '{}' closely enough: the nearest is state {state} at a mean \
             difference of {distance:.1}/255, and at most {max_distance:.1} is accepted",
            loaded.scene.name()
        )));
    }
    Ok(GoalMatch { state, distance })
}

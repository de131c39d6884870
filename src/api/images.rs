//! Images arriving in requests: decoded with size limits (a small file can claim a huge
//! image), and goal images matched to a scene's views by the one goal-matching rule. All
//! functions here are CPU work: call them from a blocking thread.

use std::io::Cursor;

use image::{ImageFormat, RgbImage};

use super::ApiError;
use crate::env::decode::{self, DecodeError};
use crate::env::goal_match::{GoalMatch, Refusal, MIN_MARGIN};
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

/// Matches `image` to a state of the scene by the one goal-matching rule
/// ([`crate::env::goal_match`]). An image farther than `max_distance` from every view, or as
/// near two states as to tell them apart, is `422` naming them: a goal is never guessed.
pub fn match_goal(
    loaded: &LoadedScene,
    image: &RgbImage,
    max_distance: f32,
) -> Result<GoalMatch, ApiError> {
    let matched = loaded.goal_views().match_image(image);
    let (best, name) = (matched.best, loaded.scene.name());
    let refusal = matched.refusal(max_distance);
    if refusal == Some(Refusal::TooFar) {
        return Err(ApiError::Unprocessable(format!(
            "the image matches no view of scene '{name}' closely enough: the nearest is state {} at a mean \
             difference of {:.1}/255 (brightness and contrast normalised), and at most {max_distance:.1} is accepted",
            best.state, best.distance
        )));
    }
    if let (Some(Refusal::Ambiguous), Some(runner_up)) = (refusal, matched.runner_up) {
        return Err(ApiError::Unprocessable(format!(
            "the image matches two views of scene '{name}' about as well: state {} at {:.1}/255 and state {} at {:.1}/255, \
             closer than the {MIN_MARGIN:.1} that tells places apart; take a photo that shows more of the place",
            best.state, best.distance, runner_up.state, runner_up.distance
        )));
    }
    Ok(matched)
}

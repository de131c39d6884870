//! Images arriving in requests: decoded with size limits (a small file can claim a huge
//! image), and goal images matched to a scene's views by the one goal-matching rule. All
//! functions here are CPU work: call them from a blocking thread.

use std::io::Cursor;

use image::{ImageFormat, RgbImage};

use super::ApiError;
use crate::env::decode::{self, DecodeError};
use crate::env::goal_match::{GoalMatch, Refusal, MAX_TURN_PHOTOS, MIN_MARGIN};
use crate::scene_cache::LoadedScene;

/// A refusal of an image as a problem: not PNG or JPEG by its first bytes is `415`, anything
/// else (corrupt, too large, CMYK) `422`.
pub fn decode_error(error: DecodeError) -> ApiError {
    match error {
        DecodeError::NotAnImage => ApiError::UnsupportedMediaType(error.to_string()),
        other => ApiError::Unprocessable(other.to_string()),
    }
}

/// Decodes PNGs or JPEGs (told apart by content) into RGB, in full; with several, a refusal
/// names which one (as "image 2 of 4").
pub fn decode_images(files: &[impl AsRef<[u8]>]) -> Result<Vec<RgbImage>, ApiError> {
    let n = files.len();
    let name = |i: usize, detail: String| match n {
        1 => detail,
        _ => format!("image {} of {n}: {detail}", i + 1),
    };
    files
        .iter()
        .enumerate()
        .map(|(i, bytes)| {
            decode::decode_rgb(bytes.as_ref()).map_err(|e| match decode_error(e) {
                ApiError::UnsupportedMediaType(d) => ApiError::UnsupportedMediaType(name(i, d)),
                ApiError::Unprocessable(d) => ApiError::Unprocessable(name(i, d)),
                other => other,
            })
        })
        .collect()
}

pub fn encode_png(image: &RgbImage) -> Result<Vec<u8>, ApiError> {
    let mut out = Cursor::new(Vec::new());
    image
        .write_to(&mut out, ImageFormat::Png)
        .map_err(ApiError::internal)?;
    Ok(out.into_inner())
}

/// Matches a goal's photos (one, or a turn of them: [`crate::env::goal_match::GoalViews::match_turn`])
/// to a state of the scene by the one goal-matching rule ([`crate::env::goal_match`]). Photos
/// farther than `max_distance` from every view, or as near two states as to tell them apart,
/// are `422` naming them: a goal is never guessed.
pub fn match_goal(
    loaded: &LoadedScene,
    images: &[RgbImage],
    max_distance: f32,
) -> Result<GoalMatch, ApiError> {
    let matched = loaded.goal_views().match_turn(images);
    let (best, name) = (matched.best, loaded.scene.name());
    let what = match images.len() {
        1 => "the image matches".to_owned(),
        n => format!("the turn of {n} images matches"),
    };
    let refusal = matched.refusal(max_distance);
    if refusal == Some(Refusal::TooFar) {
        return Err(ApiError::Unprocessable(format!(
            "{what} no view of scene '{name}' closely enough: the nearest is state {} at a mean \
             difference of {:.1}/255 (brightness and contrast normalised), and at most {max_distance:.1} is accepted",
            best.state, best.distance
        )));
    }
    if let (Some(Refusal::Ambiguous), Some(runner_up)) = (refusal, matched.runner_up) {
        return Err(ApiError::Unprocessable(format!(
            "{what} two views of scene '{name}' about as well: state {} at {:.1}/255 and state {} at {:.1}/255, \
             closer than the {MIN_MARGIN:.1} that tells places apart; take a photo that shows more of the place, \
             or send the goal as a turn: up to {MAX_TURN_PHOTOS} photos, each after a right turn in place",
            best.state, best.distance, runner_up.state, runner_up.distance
        )));
    }
    Ok(matched)
}

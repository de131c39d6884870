//! Images arriving in requests: decoded with size limits (a small file can claim a huge
//! image), and goal images matched to a scene's views after the training preprocessing. All
//! functions here are CPU work: call them from a blocking thread.

use std::io::Cursor;

use image::{ImageFormat, ImageReader, RgbImage};

use super::ApiError;
use crate::env::preprocess_view;
use crate::store::cache::LoadedScene;

/// Largest accepted image side, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// Most memory a decoder may allocate for one image.
const MAX_DECODE_BYTES: u64 = 256 << 20;

/// Decodes a PNG or JPEG (told apart by content) into RGB.
pub fn decode_image(bytes: &[u8]) -> Result<RgbImage, ApiError> {
    let format = image::guess_format(bytes).ok();
    if !matches!(format, Some(ImageFormat::Png | ImageFormat::Jpeg)) {
        return Err(ApiError::UnsupportedMediaType(
            "expected a PNG or JPEG image (recognised by its first bytes)".into(),
        ));
    }
    let mut reader = ImageReader::new(Cursor::new(bytes));
    reader.set_format(format.expect("checked above"));
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    reader.limits(limits);
    let image = reader
        .decode()
        .map_err(|e| ApiError::Unprocessable(format!("the image does not decode: {e}")))?;
    Ok(image.into_rgb8())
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

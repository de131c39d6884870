//! A request's views decoded to the checkpoint's frames: raw frames from base64 on the request
//! path, images on the decoding threads through the frame cache.

use std::sync::Arc;

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;

use super::error::{decode_failed, refused, ActError};
use super::request::Frames;
use crate::domain::FrameFormat;
use crate::env::decode::decode_to;
use crate::env::planar;
use crate::infer::InferenceService;
use crate::nets::STACK;
use crate::store::Id;

/// The four frames of a window request (one view repeated for a first frame), `4 × format`.
/// The raw path is decoded here: a base64 decode of ~50 kB is tens of microseconds, less than a
/// hop to the blocking pool. Images are decoded on blocking threads.
pub(super) async fn window_pixels(
    service: &InferenceService,
    frames: Frames,
    format: FrameFormat,
) -> Result<Vec<u8>, ActError> {
    Ok(match frames {
        Frames::Raw(text) => {
            let pixels = decode_base64("frames_raw", &text)?;
            check_raw_len(&pixels, format)?;
            raw_to_planes(pixels, format)
        }
        Frames::Images(images) => image_frames(service, images, format).await?,
        Frames::OneRaw(text) => one_raw("frame_raw", &text, format)?.repeat(STACK as usize),
        Frames::OneImage(text) => one_image(service, text, format)
            .await?
            .repeat(STACK as usize),
    })
}

/// A step's newest view as the model takes it: `"frame"` (a base64 PNG/JPEG) or `"frame_raw"`.
pub(super) async fn step_frame(
    service: &InferenceService,
    id: Id,
    frame: Option<String>,
    frame_raw: Option<String>,
    format: FrameFormat,
) -> Result<Vec<u8>, ActError> {
    match (frame, frame_raw) {
        (Some(_), Some(_)) => Err(refused("give \"frame\" or \"frame_raw\", not both")),
        (Some(text), None) => one_image(service, text, format).await,
        (None, Some(text)) => one_raw("frame_raw", &text, format),
        (None, None) => Err(refused(format!(
            "a step of episode {id} needs its newest view: \"frame\" (a base64 PNG/JPEG) or \"frame_raw\" (base64 of {})",
            format.describe()
        ))),
    }
}

/// One raw frame of `format`, as the model takes it.
pub(super) fn one_raw(field: &str, text: &str, format: FrameFormat) -> Result<Vec<u8>, ActError> {
    let pixels = decode_base64(field, text)?;
    if pixels.len() != format.bytes() {
        return Err(refused(format!(
            "{field} holds {} bytes; this checkpoint takes one frame of {}",
            pixels.len(),
            format.describe()
        )));
    }
    Ok(raw_to_planes(pixels, format))
}

/// Raw frames as a robot lays them out (colour interleaved, as a camera's array is) → as the
/// model takes them (colour as three planes).
fn raw_to_planes(pixels: Vec<u8>, format: FrameFormat) -> Vec<u8> {
    if format.colour {
        pixels
            .chunks_exact(format.bytes())
            .flat_map(planar)
            .collect()
    } else {
        pixels
    }
}

/// One image, through the frame cache.
pub(super) async fn one_image(
    service: &InferenceService,
    text: String,
    format: FrameFormat,
) -> Result<Vec<u8>, ActError> {
    let cache = service.frames();
    let key = cache.key(format, &text);
    if let Some(frame) = cache.get(&key) {
        return Ok(frame.to_vec());
    }
    let frame: Arc<[u8]> = service
        .decode(move || image_frame("frame", &text, format))
        .await
        .map_err(decode_failed)??
        .into();
    cache.insert(key, frame.clone());
    Ok(frame.to_vec())
}

/// The four views preprocessed, oldest first. Views sent before come from the frame cache (a
/// hit costs one keyed hash of the text); the others are decoded side by side on the decoding
/// threads, so a lone robot's new views use every core.
pub(super) async fn image_frames(
    service: &InferenceService,
    images: Vec<String>,
    format: FrameFormat,
) -> Result<Vec<u8>, ActError> {
    let cache = service.frames();
    let mut frames: Vec<Option<Arc<[u8]>>> = Vec::with_capacity(images.len());
    let mut pending = Vec::new();
    for (index, text) in images.into_iter().enumerate() {
        let key = cache.key(format, &text);
        match cache.get(&key) {
            Some(frame) => frames.push(Some(frame)),
            None => {
                frames.push(None);
                let decode =
                    service.decode(move || image_frame(&format!("frames[{index}]"), &text, format));
                pending.push(async move { (index, key, decode.await) });
            }
        }
    }
    // Side by side; every decode is awaited, so a bad frame leaves no work running unseen, and
    // the lowest-numbered bad frame is the one reported.
    for (index, key, decoded) in futures::future::join_all(pending).await {
        let frame: Arc<[u8]> = decoded.map_err(decode_failed)??.into();
        cache.insert(key, frame.clone());
        frames[index] = Some(frame);
    }
    let mut pixels = Vec::with_capacity(STACK as usize * format.bytes());
    for frame in frames.into_iter().flatten() {
        pixels.extend_from_slice(&frame);
    }
    Ok(pixels)
}

/// Base64 (standard alphabet, padded), optionally as a `data:` URL as browsers make them.
pub(super) fn decode_base64(field: &str, text: &str) -> Result<Vec<u8>, ActError> {
    let payload = match text.strip_prefix("data:") {
        Some(rest) => rest.split_once(";base64,").map_or(text, |(_, data)| data),
        None => text,
    };
    // SIMD decoding: the 64 KB of a raw-frames request decode 5× faster than with `base64`,
    // which a server answering thousands of requests a second feels. Its errors say nothing
    // of where, so a failure is decoded again by `base64` for a message that does.
    base64_simd::STANDARD
        .decode_to_vec(payload)
        .or_else(|_| BASE64.decode(payload))
        .map_err(|e| refused(format!("{field} is not valid base64: {e}")))
}

/// `frames_raw`'s bytes: four frames of the checkpoint's format.
pub(super) fn check_raw_len(pixels: &[u8], format: FrameFormat) -> Result<(), ActError> {
    if pixels.len() != STACK as usize * format.bytes() {
        return Err(refused(format!(
            "frames_raw holds {} bytes; this checkpoint takes {STACK} frames of {}, {} bytes",
            pixels.len(),
            format.describe(),
            STACK as usize * format.bytes()
        )));
    }
    Ok(())
}

/// A base64 image → the training preprocessing of `format`. Blocking. Every refusal of the
/// image (not PNG or JPEG, corrupt, too large) names the field.
pub(super) fn image_frame(
    field: &str,
    text: &str,
    format: FrameFormat,
) -> Result<Vec<u8>, ActError> {
    let bytes = decode_base64(field, text)?;
    if bytes.is_empty() {
        return Err(refused(format!(
            "{field} is empty: expected a PNG or JPEG image"
        )));
    }
    decode_to(&bytes, format).map_err(|e| refused(format!("{field}: {e}")))
}

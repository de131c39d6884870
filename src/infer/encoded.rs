//! `/act` for a model behind the pretrained encoder (`net.encoder`, colour frames of
//! preprocessing version 4). The encoder runs on the model's inference thread, over every frame
//! of a batch it has not seen, in one forward; each frame's features are then kept under a key
//! of its bytes. A robot's episode step sends one new view and three it sent before, so a step
//! encodes one frame.

use std::hash::BuildHasher;

use lru::LruCache;
use tch::{Kind, Tensor};

use super::batch_size::batch_bucket;
use crate::domain::{ENCODER_FEATURES, ENCODER_RESOLUTION};
use crate::nets::encoder::PretrainedEncoder;
use crate::nets::STACK;

/// Frames per encoder forward: per frame, 16 cost the least of the sizes measured
/// (docs/serving.md), and the sizes up to it are few enough to warm up when the model loads.
const MOST_PER_FORWARD: usize = 16;

/// Keys of frames' bytes: a SipHash under a key drawn when the model loads, so no client can
/// aim a collision at another's features (the frame cache's argument).
#[derive(Default)]
pub struct FrameKeys(std::collections::hash_map::RandomState);

impl FrameKeys {
    pub fn key(&self, frame: &[u8]) -> u64 {
        self.0.hash_one(frame)
    }
}

/// One request's four colour frames (`4 × 3 × R × R`, planes, oldest first) and their keys.
pub struct ColourFrames {
    pixels: Vec<u8>,
    keys: [u64; STACK as usize],
}

impl ColourFrames {
    /// `pixels`: four frames of `frame_len` bytes; callers check the length.
    pub fn new(pixels: Vec<u8>, frame_len: usize, keys: &FrameKeys) -> ColourFrames {
        assert_eq!(
            pixels.len(),
            STACK as usize * frame_len,
            "four colour frames"
        );
        let mut chunks = pixels.chunks_exact(frame_len);
        let keys = std::array::from_fn(|_| keys.key(chunks.next().expect("four frames")));
        ColourFrames { pixels, keys }
    }

    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    fn frames(&self) -> impl Iterator<Item = (u64, &[u8])> {
        let frame_len = self.pixels.len() / STACK as usize;
        self.keys
            .iter()
            .copied()
            .zip(self.pixels.chunks_exact(frame_len))
    }
}

/// The inference thread's encoder and the features of the frames it has encoded.
pub struct EncodedFrames {
    encoder: PretrainedEncoder,
    kept: LruCache<u64, Tensor>,
}

impl EncodedFrames {
    /// An encoder of the thread's own, keeping `capacity` frames' features (5 kB each).
    pub fn open(capacity: usize) -> Result<EncodedFrames, String> {
        Ok(EncodedFrames {
            encoder: PretrainedEncoder::open().map_err(|e| format!("{e:#}"))?,
            kept: super::bounded(capacity),
        })
    }

    /// Features `[B, 4, 1280]` (f32) of the requests' frames: kept ones looked up, the rest
    /// (each distinct frame once) encoded and kept.
    pub fn states(&mut self, requests: &[&ColourFrames]) -> Result<Tensor, String> {
        let mut missing: Vec<(u64, &[u8])> = Vec::new();
        for (key, frame) in requests.iter().flat_map(|r| r.frames()) {
            if !self.kept.contains(&key) && !missing.iter().any(|(k, _)| *k == key) {
                missing.push((key, frame));
            }
        }
        let frames: Vec<&[u8]> = missing.iter().map(|(_, f)| *f).collect();
        let fresh = self.encode(&frames)?;
        for ((key, _), features) in missing.iter().zip(fresh) {
            self.kept.put(*key, features);
        }
        let mut rows = Vec::with_capacity(requests.len() * STACK as usize);
        for (key, _) in requests.iter().flat_map(|r| r.frames()) {
            // Every key was looked up or put above, and a batch's frames fit the cache.
            rows.push(
                self.kept
                    .get(&key)
                    .ok_or("a frame's features left the cache within its batch")?
                    .shallow_clone(),
            );
        }
        Tensor::f_stack(&rows, 0)
            .and_then(|t| t.f_view([requests.len() as i64, STACK, ENCODER_FEATURES]))
            .map_err(|e| format!("libtorch: {e}"))
    }

    /// Features `[N, 1280]` of colour frames ([`crate::nets::encoder::standardise`]d, as
    /// training's), one row each, in forwards of at most
    /// [`MOST_PER_FORWARD`] frames padded to [`batch_bucket`]'s sizes.
    pub fn encode(&self, frames: &[&[u8]]) -> Result<Vec<Tensor>, String> {
        let r = i64::from(ENCODER_RESOLUTION);
        let mut out = Vec::with_capacity(frames.len());
        for chunk in frames.chunks(MOST_PER_FORWARD) {
            let padded = batch_bucket(chunk.len());
            let mut pixels = chunk.concat();
            pixels.resize(padded * 3 * (r * r) as usize, 0);
            let features = self
                .encoder
                .features(&Tensor::from_slice(&pixels).view([padded as i64, 3, r, r]))
                .map_err(|e| format!("{e:#}"))?;
            let features = crate::nets::encoder::standardise(&features);
            out.extend((0..chunk.len() as i64).map(|i| features.get(i).to_kind(Kind::Float)));
        }
        Ok(out)
    }

    /// Runs the encoder at every size a forward of it takes, so no request pays for oneDNN
    /// building its kernels.
    pub fn warm_up(&self) -> Result<(), String> {
        let frame = vec![0u8; 3 * (ENCODER_RESOLUTION as usize).pow(2)];
        let mut size = 1;
        while size <= MOST_PER_FORWARD {
            let size_now = batch_bucket(size);
            self.encode(&vec![frame.as_slice(); size_now])?;
            size = size_now + 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_requests_frames_are_keyed_by_their_bytes() {
        let keys = FrameKeys::default();
        let frame_len = 3 * 4 * 4;
        let pixels: Vec<u8> = (0..4 * frame_len)
            .map(|i| if i < 2 * frame_len { 7 } else { i as u8 })
            .collect();
        let frames = ColourFrames::new(pixels, frame_len, &keys);
        assert_eq!(frames.keys[0], frames.keys[1], "equal frames, equal keys");
        assert_ne!(frames.keys[1], frames.keys[2]);
        assert_ne!(frames.keys[2], frames.keys[3]);
        assert_eq!(frames.keys[3], keys.key(&frames.pixels[3 * frame_len..]));
    }
}

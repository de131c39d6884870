//! View preprocessing: RGB of any size → square 8-bit grayscale at the network's resolution
//! (110×110 in the paper). Training, goal matching and `/act` all call [`preprocess_view`], so a
//! served frame is exactly a trained frame.

use crate::scene::Scene;
use image::{imageops, RgbImage};

pub use crate::spec::DEFAULT_RESOLUTION;

/// Grayscale (Rec. 709 luma), then a triangle-filtered resize to `resolution`², row-major.
pub fn preprocess_view(view: &RgbImage, resolution: u32) -> Vec<u8> {
    let gray = imageops::grayscale(view);
    if gray.dimensions() == (resolution, resolution) {
        return gray.into_raw();
    }
    imageops::resize(
        &gray,
        resolution,
        resolution,
        imageops::FilterType::Triangle,
    )
    .into_raw()
}

/// Every state's preprocessed frame, computed once per scene and resolution. Environments hold
/// state indices and read frames from here only when a batch is written.
#[derive(Debug, Clone)]
pub struct SceneFrames {
    resolution: u32,
    frame_len: usize,
    pixels: Vec<u8>,
}

impl SceneFrames {
    pub fn new(scene: &Scene, resolution: u32) -> SceneFrames {
        assert!(resolution > 0, "resolution must be positive");
        let frame_len = (resolution * resolution) as usize;
        let mut pixels = vec![0u8; frame_len * scene.len()];
        let workers = crate::device::available_cores().clamp(1, 8);
        let per_worker = scene.len().div_ceil(workers).max(1);
        std::thread::scope(|scope| {
            for (chunk_index, chunk) in pixels.chunks_mut(per_worker * frame_len).enumerate() {
                scope.spawn(move || {
                    for (offset, frame) in chunk.chunks_mut(frame_len).enumerate() {
                        let state = chunk_index * per_worker + offset;
                        frame.copy_from_slice(&preprocess_view(scene.view(state), resolution));
                    }
                });
            }
        });
        SceneFrames {
            resolution,
            frame_len,
            pixels,
        }
    }

    pub fn resolution(&self) -> u32 {
        self.resolution
    }

    /// Pixels per frame (`resolution²`).
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    pub fn len(&self) -> usize {
        self.pixels.len() / self.frame_len
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    #[inline]
    pub fn frame(&self, state: usize) -> &[u8] {
        &self.pixels[state * self.frame_len..(state + 1) * self.frame_len]
    }

    /// All frames back to back, `[states, resolution, resolution]`.
    pub fn as_slice(&self) -> &[u8] {
        &self.pixels
    }

    /// Copies the frames of `stack` (oldest first) into `out`, which holds `stack.len()` frames.
    #[inline]
    pub fn write_stack(&self, stack: &[u32], out: &mut [u8]) {
        for (state, dst) in stack.iter().zip(out.chunks_exact_mut(self.frame_len)) {
            dst.copy_from_slice(self.frame(*state as usize));
        }
    }

    /// The state whose frame is nearest `frame` by mean absolute difference, and that difference
    /// in 0..=255 units. Used to match goal images to views.
    pub fn nearest(&self, frame: &[u8]) -> (usize, f32) {
        assert_eq!(frame.len(), self.frame_len, "frame at the wrong resolution");
        let mut best = (0, f32::INFINITY);
        for state in 0..self.len() {
            let total: u64 = self
                .frame(state)
                .iter()
                .zip(frame)
                .map(|(&a, &b)| u64::from(a.abs_diff(b)))
                .sum();
            let mean = total as f32 / self.frame_len as f32;
            if mean < best.1 {
                best = (state, mean);
            }
        }
        best
    }
}

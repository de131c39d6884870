//! View preprocessing: a view of any size → square 8-bit grayscale at the network's resolution
//! (110×110 in the paper); preprocessing version 3 then brings each frame to one brightness and
//! contrast ([`to_version`]). Training, goal matching and `/act` all go through [`preprocess_gray`]
//! (RGB views through [`preprocess_view`], which is [`luma`] then [`preprocess_gray`]), so a
//! served frame is a trained frame. `/act`'s JPEG frames reach [`preprocess_gray`] as the luma
//! plane libjpeg-turbo decodes, scaled in the DCT domain ([`super::decode`]): [`luma`] is the
//! luma a JPEG stores, so that plane is what decoding in full and calling [`luma`] would give.

use std::cell::RefCell;

use crate::scene::Scene;
use fast_image_resize as fr;
use image::RgbImage;

use crate::domain::NORMALISED_PREPROCESSING;

/// Rec. 601 luma, Y = 0.299 R + 0.587 G + 0.114 B, in libjpeg's 16-bit fixed point and rounding
/// (`jccolor.c`): the Y plane of a JPEG is this function of the pixels that were encoded, so
/// reading it instead of decoding colour changes nothing but rounding. Row-major,
/// width × height.
pub fn luma(view: &RgbImage) -> Vec<u8> {
    view.as_raw()
        .chunks_exact(3)
        .map(|p| {
            let y = 19_595 * u32::from(p[0]) + 38_470 * u32::from(p[1]) + 7_471 * u32::from(p[2]);
            ((y + 32_768) >> 16) as u8
        })
        .collect()
}

thread_local! {
    // The resizer keeps its scratch buffers between calls: one per thread, reused.
    static RESIZER: RefCell<fr::Resizer> = RefCell::new(fr::Resizer::new());
}

/// A gray plane (`width × height`, row-major) resized to `resolution²` with a bilinear
/// (triangle) filter whose support widens with the downscale, as an area filter does, in
/// `fast_image_resize`'s SIMD fixed-point arithmetic.
pub fn preprocess_gray(gray: &[u8], width: u32, height: u32, resolution: u32) -> Vec<u8> {
    assert_eq!(
        gray.len(),
        width as usize * height as usize,
        "a gray plane of {width}×{height}"
    );
    if (width, height) == (resolution, resolution) {
        return gray.to_vec();
    }
    let src = fr::images::ImageRef::new(width, height, gray, fr::PixelType::U8)
        .expect("the plane's length was checked");
    let mut dst = fr::images::Image::new(resolution, resolution, fr::PixelType::U8);
    let options =
        fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
    RESIZER.with(|resizer| {
        resizer
            .borrow_mut()
            .resize(&src, &mut dst, &options)
            .expect("U8 to U8 of non-zero sizes")
    });
    dst.into_vec()
}

/// An RGB view → the network's input: [`luma`], then [`preprocess_gray`].
pub fn preprocess_view(view: &RgbImage, resolution: u32) -> Vec<u8> {
    preprocess_gray(&luma(view), view.width(), view.height(), resolution)
}

/// An RGB view → preprocessing version 4's frame (the pretrained encoder's input): each
/// channel resized to `resolution²` by the same bilinear convolution as [`preprocess_gray`],
/// laid out as three planes (R, G, B), `3 × resolution²` bytes.
pub fn preprocess_colour(view: &RgbImage, resolution: u32) -> Vec<u8> {
    let interleaved = if view.dimensions() == (resolution, resolution) {
        view.as_raw().clone()
    } else {
        let src = fr::images::ImageRef::new(
            view.width(),
            view.height(),
            view.as_raw(),
            fr::PixelType::U8x3,
        )
        .expect("an RGB image's length");
        let mut dst = fr::images::Image::new(resolution, resolution, fr::PixelType::U8x3);
        let options = fr::ResizeOptions::new()
            .resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
        RESIZER.with(|resizer| {
            resizer
                .borrow_mut()
                .resize(&src, &mut dst, &options)
                .expect("U8x3 to U8x3 of non-zero sizes")
        });
        dst.into_vec()
    };
    planar(&interleaved)
}

/// Interleaved RGB bytes → three planes, R then G then B.
pub fn planar(interleaved: &[u8]) -> Vec<u8> {
    let n = interleaved.len() / 3;
    let mut out = vec![0u8; 3 * n];
    for (i, p) in interleaved.chunks_exact(3).enumerate() {
        out[i] = p[0];
        out[n + i] = p[1];
        out[2 * n + i] = p[2];
    }
    out
}

/// The brightness and contrast every matched frame is brought to, grey levels.
pub const NORMALISED_MEAN: f64 = 128.0;
pub const NORMALISED_SD: f64 = 32.0;
/// A frame at one brightness and contrast: mean [`NORMALISED_MEAN`] and standard deviation
/// [`NORMALISED_SD`], clamped to 0..=255. A flat frame (deviation under one grey level) keeps
/// its deviations unscaled.
pub fn normalise(frame: &[u8]) -> Vec<u8> {
    let n = frame.len().max(1) as f64;
    let mean = frame.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let variance = frame
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n;
    let scale = NORMALISED_SD / variance.sqrt().max(1.0);
    frame
        .iter()
        .map(|&v| {
            (NORMALISED_MEAN + (f64::from(v) - mean) * scale)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// A frame preprocessed to version 2 (luma, resized), taken to `preprocessing`: version 3
/// normalises its brightness and contrast ([`normalise`]); version 2 leaves it as it is.
pub fn to_version(frame: Vec<u8>, preprocessing: u32) -> Vec<u8> {
    if preprocessing == NORMALISED_PREPROCESSING {
        normalise(&frame)
    } else {
        frame
    }
}

/// An RGB view → its frame at preprocessing version `preprocessing`, as [`SceneFrames::at_version`]
/// makes every view's.
pub fn preprocess_at(view: &RgbImage, resolution: u32, preprocessing: u32) -> Vec<u8> {
    if preprocessing == crate::domain::COLOUR_PREPROCESSING {
        preprocess_colour(view, resolution)
    } else {
        to_version(preprocess_view(view, resolution), preprocessing)
    }
}

/// Every view's preprocessed frame, computed once per scene and resolution, numbered as
/// [`Scene::view_index`] numbers views: frame `s` is state `s`'s best view for every state,
/// and a state's other views follow all of them. Environments hold frame numbers and read
/// frames from here only when a batch is written.
#[derive(Debug, Clone)]
pub struct SceneFrames {
    resolution: u32,
    frame_len: usize,
    pixels: Vec<u8>,
    /// The state each frame past the best views shows.
    more_states: Vec<u32>,
}

impl SceneFrames {
    pub fn new(scene: &Scene, resolution: u32) -> SceneFrames {
        SceneFrames::with(scene, resolution, 1, preprocess_view)
    }

    /// Preprocessing version 4's colour frames ([`preprocess_colour`]), `3 × R × R` each.
    pub fn colour(scene: &Scene, resolution: u32) -> SceneFrames {
        SceneFrames::with(scene, resolution, 3, preprocess_colour)
    }

    fn with(
        scene: &Scene,
        resolution: u32,
        channels: usize,
        preprocess: fn(&RgbImage, u32) -> Vec<u8>,
    ) -> SceneFrames {
        assert!(resolution > 0, "resolution must be positive");
        let frame_len = channels * (resolution * resolution) as usize;
        let views: Vec<(usize, &RgbImage)> = scene.all_views().collect();
        let mut pixels = vec![0u8; frame_len * views.len()];
        let workers = crate::device::available_cores().clamp(1, 8);
        let per_worker = views.len().div_ceil(workers).max(1);
        std::thread::scope(|scope| {
            for (chunk, out) in views
                .chunks(per_worker)
                .zip(pixels.chunks_mut(per_worker * frame_len))
            {
                scope.spawn(move || {
                    for ((_, view), frame) in chunk.iter().zip(out.chunks_mut(frame_len)) {
                        frame.copy_from_slice(&preprocess(view, resolution));
                    }
                });
            }
        });
        SceneFrames {
            resolution,
            frame_len,
            pixels,
            more_states: views[scene.len()..]
                .iter()
                .map(|&(s, _)| s as u32)
                .collect(),
        }
    }

    /// [`SceneFrames::new`] taken to preprocessing version `preprocessing` ([`to_version`]).
    pub fn at_version(scene: &Scene, resolution: u32, preprocessing: u32) -> SceneFrames {
        if preprocessing == crate::domain::COLOUR_PREPROCESSING {
            return SceneFrames::colour(scene, resolution);
        }
        let frames = SceneFrames::new(scene, resolution);
        if preprocessing == NORMALISED_PREPROCESSING {
            frames.map_frames(normalise)
        } else {
            frames
        }
    }

    pub fn resolution(&self) -> u32 {
        self.resolution
    }

    /// Bytes per frame (`resolution²`, three times that for colour frames).
    pub fn frame_len(&self) -> usize {
        self.frame_len
    }

    /// Channels of a frame: 1 (grey) or 3 (colour planes, preprocessing version 4).
    pub fn channels(&self) -> usize {
        self.frame_len / (self.resolution as usize).pow(2)
    }

    /// Frames of all views.
    pub fn len(&self) -> usize {
        self.pixels.len() / self.frame_len
    }

    /// States: frames `0..state_count()` are their best views.
    pub fn state_count(&self) -> usize {
        self.len() - self.more_states.len()
    }

    /// The state frame `frame` shows.
    #[inline]
    pub fn state_of(&self, frame: usize) -> usize {
        let states = self.state_count();
        if frame < states {
            frame
        } else {
            self.more_states[frame - states] as usize
        }
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Frame `frame`: for a state's number, the state's best view.
    #[inline]
    pub fn frame(&self, frame: usize) -> &[u8] {
        &self.pixels[frame * self.frame_len..(frame + 1) * self.frame_len]
    }

    /// The same frames, each passed through `f` (which keeps its length).
    pub fn map_frames(&self, f: impl Fn(&[u8]) -> Vec<u8>) -> SceneFrames {
        let mut pixels = Vec::with_capacity(self.pixels.len());
        for frame in self.pixels.chunks_exact(self.frame_len) {
            let mapped = f(frame);
            assert_eq!(
                mapped.len(),
                self.frame_len,
                "a mapped frame keeps its length"
            );
            pixels.extend(mapped);
        }
        SceneFrames {
            pixels,
            more_states: self.more_states.clone(),
            ..*self
        }
    }

    /// All frames back to back, `[frames, resolution, resolution]`.
    pub fn as_slice(&self) -> &[u8] {
        &self.pixels
    }

    /// Copies the frames of `stack` (frame numbers, oldest first) into `out`, which holds
    /// `stack.len()` frames.
    #[inline]
    pub fn write_stack(&self, stack: &[u32], out: &mut [u8]) {
        for (frame, dst) in stack.iter().zip(out.chunks_exact_mut(self.frame_len)) {
            dst.copy_from_slice(self.frame(*frame as usize));
        }
    }
}

//! Which preprocessing a checkpoint's frames went through: the versions this code trains on
//! and serves, and what each does to a camera frame, in words. Below the configuration (which
//! checks a job's version) and the checkpoint's metadata (which records it).

/// The preprocessing of frames this code trains on and serves: 2 is Rec. 601 luma (a JPEG's Y
/// plane) and `fast_image_resize`'s bilinear convolution; 1 was Rec. 709 luma and `image`'s
/// triangle filter (issue 18 changed it), which this server no longer produces.
pub const PREPROCESSING_VERSION: u32 = 2;

/// Version 2, then each frame brought to one brightness and contrast (mean 128, standard
/// deviation 32 grey levels), so that an exposure the camera chose is not what the network sees.
pub const NORMALISED_PREPROCESSING: u32 = 3;

/// Colour for the pretrained encoder (`net.encoder`): the RGB view squashed to 96×96 by the
/// same bilinear convolution per channel, 8 bits per channel; the encoder's module applies
/// ImageNet's normalisation itself, in training and serving alike.
pub const COLOUR_PREPROCESSING: u32 = 4;

/// The preprocessing versions this server can feed a model the frames it was trained on, and
/// a job may train on.
pub const SERVED_PREPROCESSING: &[u32] = &[
    PREPROCESSING_VERSION,
    NORMALISED_PREPROCESSING,
    COLOUR_PREPROCESSING,
];

/// One preprocessed frame as a model takes it: its side, and whether it is grey (one byte a
/// pixel) or colour (preprocessing version 4: three planes, R then G then B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameFormat {
    pub resolution: u32,
    pub colour: bool,
}

impl FrameFormat {
    /// The frames of a checkpoint of `resolution` trained on preprocessing `version`.
    pub fn of(resolution: u32, version: u32) -> FrameFormat {
        FrameFormat {
            resolution,
            colour: version == COLOUR_PREPROCESSING,
        }
    }

    /// A grey frame of side `resolution`.
    pub fn grey(resolution: u32) -> FrameFormat {
        FrameFormat {
            resolution,
            colour: false,
        }
    }

    pub fn channels(self) -> usize {
        if self.colour {
            3
        } else {
            1
        }
    }

    /// Bytes of one frame.
    pub fn bytes(self) -> usize {
        self.channels() * (self.resolution as usize).pow(2)
    }

    /// What a raw frame holds, in words: how a robot lays out `frame_raw`'s bytes.
    pub fn describe(self) -> String {
        let r = self.resolution;
        if self.colour {
            format!(
                "{r}×{r} 8-bit RGB (row-major, R G B interleaved, {} bytes)",
                self.bytes()
            )
        } else {
            format!("{r}×{r} 8-bit grayscale ({} bytes)", self.bytes())
        }
    }
}

/// What [`COLOUR_PREPROCESSING`] does to a camera frame, in words.
pub const COLOUR: &str = "8-bit RGB, each channel squashed to 96×96 (no crop) by the same bilinear convolution as version 2 (fast_image_resize's Bilinear on RGB8), then scaled to [0, 1] and normalised by ImageNet's mean (0.485, 0.456, 0.406) and standard deviation (0.229, 0.224, 0.225) inside the encoder";

/// What [`PREPROCESSING_VERSION`] does to a camera frame, in words (the camera contract).
pub const PREPROCESSING: &str = "8-bit gray by Rec. 601 luma (Y = (19595 R + 38470 G + 7471 B + 32768) >> 16, a JPEG's Y plane), then the whole frame squashed to R×R (no crop: the aspect ratio is not kept) by a bilinear convolution whose support widens with the downscale (fast_image_resize's Bilinear, like PIL's BILINEAR with reducing_gap off)";

/// What [`NORMALISED_PREPROCESSING`] adds, in words. A robot sends version 2's frames to every
/// checkpoint: the server normalises them for a version-3 model.
pub const NORMALISATION: &str = "then each frame brought to mean 128 and standard deviation 32 grey levels (v' = 128 + (v - mean) × 32 / max(sd, 1), rounded, clamped to 0..255); the server does this step itself: send version 2's frames";

/// What preprocessing version `version` does to a camera frame, in words.
pub fn preprocessing_description(version: u32) -> String {
    if version == NORMALISED_PREPROCESSING {
        format!("{PREPROCESSING}, {NORMALISATION}")
    } else if version == COLOUR_PREPROCESSING {
        COLOUR.to_string()
    } else {
        PREPROCESSING.to_string()
    }
}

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

/// The preprocessing versions this server can feed a model the frames it was trained on.
pub const SERVED_PREPROCESSING: &[u32] = &[PREPROCESSING_VERSION, NORMALISED_PREPROCESSING];

/// The preprocessing versions a job may train on: the served ones and colour.
pub const TRAINED_PREPROCESSING: &[u32] = &[
    PREPROCESSING_VERSION,
    NORMALISED_PREPROCESSING,
    COLOUR_PREPROCESSING,
];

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

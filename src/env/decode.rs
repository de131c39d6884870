//! Views sent as image files (PNG or JPEG, told apart by their first bytes) → the network's
//! input, decoding no more than the network reads.
//!
//! - JPEG ([`decode_frame`]): libjpeg-turbo decodes the luma plane only (a JPEG's Y is the
//!   [`luma`] of its pixels, so colour is never reconstructed) and scales it in the DCT domain by
//!   the smallest factor n/8 that keeps both sides at or above the resolution; [`preprocess_gray`]
//!   resizes the rest of the way. The result differs from decoding in full and calling
//!   [`preprocess_view`] ([`decode_frame_full`]) by rounding and the DCT's own low-pass: the
//!   tests bound it, the bench reports it.
//! - PNG has no scaled decode: it is inflated in full, then [`luma`] and [`preprocess_gray`].
//!   That equals [`decode_frame_full`] exactly.
//!
//! Every size is read from the header and checked before anything is decoded, so a small file
//! claiming a huge image costs a header parse.

use std::cell::RefCell;
use std::io::Cursor;

use image::codecs::png::PngDecoder;
use image::{DynamicImage, ImageDecoder, RgbImage};
use turbojpeg::{Colorspace, DecompressHeader, Decompressor, PixelFormat, ScalingFactor, Subsamp};

use super::preprocess::{luma, preprocess_colour, preprocess_gray, preprocess_view};
use crate::domain::FrameFormat;

/// Largest accepted image side, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// Most memory a decoder may allocate for one image.
pub const MAX_DECODE_BYTES: u64 = 256 << 20;
/// Most scans a progressive JPEG may have. Real encoders write about ten; a file of thousands
/// of tiny scans makes libjpeg re-walk the coefficients each time (the "progressive bomb").
pub const MAX_JPEG_SCANS: u32 = 100;

/// Why an image was not turned into a frame.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Neither PNG nor JPEG by its first bytes.
    #[error("expected a PNG or JPEG image (recognised by its first bytes)")]
    NotAnImage,
    /// A well-formed image this service does not take (too large, CMYK, more than 8 bits).
    #[error("{0}")]
    Refused(String),
    /// Truncated or corrupt data.
    #[error("the image does not decode: {0}")]
    Corrupt(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Jpeg,
}

/// The format by its signature (never by a file name or a content type).
pub fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]) {
        Some(Format::Png)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Format::Jpeg)
    } else {
        None
    }
}

/// An image → its preprocessed frame at `resolution` (`resolution²` bytes), the cheap way.
pub fn decode_frame(bytes: &[u8], resolution: u32) -> Result<Vec<u8>, DecodeError> {
    match sniff(bytes).ok_or(DecodeError::NotAnImage)? {
        Format::Jpeg => with_decompressor(|d| {
            let header = jpeg_header(d, bytes)?;
            let scale = jpeg_scale(&header, resolution);
            let (gray, width, height) = jpeg_luma(d, bytes, &header, scale)?;
            Ok(preprocess_gray(&gray, width, height, resolution))
        }),
        Format::Png => {
            let (gray, width, height) = png_luma(bytes)?;
            Ok(preprocess_gray(&gray, width, height, resolution))
        }
    }
}

/// An image → its frame of `format`: [`decode_frame`] for a grey one, [`decode_colour_frame`]
/// for a colour one.
pub fn decode_to(bytes: &[u8], format: FrameFormat) -> Result<Vec<u8>, DecodeError> {
    if format.colour {
        decode_colour_frame(bytes, format.resolution)
    } else {
        decode_frame(bytes, format.resolution)
    }
}

/// An image → preprocessing version 4's colour frame at `resolution` (three planes,
/// [`preprocess_colour`]). A JPEG is decoded in colour at the same DCT scale as
/// [`decode_frame`] picks, so a 640×480 camera frame inflates a quarter of its pixels.
pub fn decode_colour_frame(bytes: &[u8], resolution: u32) -> Result<Vec<u8>, DecodeError> {
    let view = match sniff(bytes).ok_or(DecodeError::NotAnImage)? {
        Format::Jpeg => with_decompressor(|d| {
            let header = jpeg_header(d, bytes)?;
            jpeg_rgb(d, bytes, &header, jpeg_scale(&header, resolution))
        })?,
        Format::Png => png_image(bytes)?.into_rgb8(),
    };
    Ok(preprocess_colour(&view, resolution))
}

/// The reference [`decode_frame`] is held to: the whole image decoded to RGB, then
/// [`preprocess_view`] as for a training view.
pub fn decode_frame_full(bytes: &[u8], resolution: u32) -> Result<Vec<u8>, DecodeError> {
    Ok(preprocess_view(&decode_rgb(bytes)?, resolution))
}

/// An image decoded in full to 8-bit RGB (alpha dropped, 16 bits rounded to 8), under the same
/// checks as [`decode_frame`]. For goal images, which are stored.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, DecodeError> {
    match sniff(bytes).ok_or(DecodeError::NotAnImage)? {
        Format::Jpeg => with_decompressor(|d| {
            let header = jpeg_header(d, bytes)?;
            jpeg_rgb(d, bytes, &header, ScalingFactor::ONE)
        }),
        Format::Png => Ok(png_image(bytes)?.into_rgb8()),
    }
}

thread_local! {
    // A decompressor allocates libjpeg's state; decoding threads keep theirs between images.
    static DECOMPRESSOR: RefCell<Option<Decompressor>> = const { RefCell::new(None) };
}

fn with_decompressor<T>(
    f: impl FnOnce(&mut Decompressor) -> Result<T, DecodeError>,
) -> Result<T, DecodeError> {
    DECOMPRESSOR.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.is_none() {
            let mut decompressor = Decompressor::new()
                .map_err(|e| DecodeError::Corrupt(format!("cannot start a JPEG decoder: {e}")))?;
            decompressor
                .set_scan_limit(MAX_JPEG_SCANS)
                .map_err(corrupt)?;
            *slot = Some(decompressor);
        }
        let result = f(slot.as_mut().expect("set above"));
        if result.is_err() {
            // A handle that failed is not trusted with the next image: after some header
            // errors (an empty image) libjpeg-turbo 3.1 leaves it reading every later file as
            // "Bogus marker length". Errors are rare, a new handle is cheap.
            *slot = None;
        }
        result
    })
}

fn corrupt(error: turbojpeg::Error) -> DecodeError {
    let text = error.to_string();
    DecodeError::Corrupt(
        text.strip_prefix("TurboJPEG error: ")
            .unwrap_or(&text)
            .to_string(),
    )
}

fn check_sides(width: u64, height: u64) -> Result<(), DecodeError> {
    if width == 0 || height == 0 {
        return Err(DecodeError::Refused(format!(
            "the image is {width}×{height}: it holds no pixels"
        )));
    }
    let max = u64::from(MAX_IMAGE_SIDE);
    if width > max || height > max {
        return Err(DecodeError::Refused(format!(
            "the image is {width}×{height}; at most {MAX_IMAGE_SIDE} pixels a side are accepted"
        )));
    }
    Ok(())
}

/// The header, checked: sides, colour space, and for progressive files the coefficient buffer
/// libjpeg must hold (two bytes per coefficient of every component, the whole image at once).
fn jpeg_header(d: &mut Decompressor, bytes: &[u8]) -> Result<DecompressHeader, DecodeError> {
    let header = d.read_header(bytes).map_err(corrupt)?;
    check_sides(header.width as u64, header.height as u64)?;
    if matches!(header.colorspace, Colorspace::CMYK | Colorspace::YCCK) {
        return Err(DecodeError::Refused(
            "CMYK JPEGs (print colour) are not accepted: send an RGB (YCbCr) or grayscale JPEG"
                .into(),
        ));
    }
    if header.is_progressive {
        let pixels = header.width as u64 * header.height as u64;
        let chroma = match header.subsamp {
            Subsamp::Gray => 0.0,
            Subsamp::None => 2.0,
            Subsamp::Sub2x1 | Subsamp::Sub1x2 => 1.0,
            Subsamp::Sub2x2 => 0.5,
            _ => 2.0,
        };
        let bytes = (2.0 * pixels as f64 * (1.0 + chroma)) as u64;
        if bytes > MAX_DECODE_BYTES {
            return Err(DecodeError::Refused(format!(
                "a progressive {}×{} JPEG needs {} MiB to decode; at most {} MiB are allowed (send a baseline JPEG, or a smaller one)",
                header.width,
                header.height,
                bytes >> 20,
                MAX_DECODE_BYTES >> 20
            )));
        }
    }
    Ok(header)
}

/// The smallest of 1/8, 1/4 and 1/2 at which both sides stay at or above `resolution` (1 when
/// none does): libjpeg-turbo then computes a 1×1, 2×2 or 4×4 inverse DCT per 8×8 block instead
/// of the full one, with SIMD code for each. The other multiples of 1/8 it offers are left out:
/// their inverse DCTs are scalar, and at 3/8 (the smallest fit for 300-pixel-high views at 110)
/// the frame ended up farther from the full decode than at 1/2, and no faster.
/// Lossless JPEGs have no DCT to scale.
pub fn jpeg_scale(header: &DecompressHeader, resolution: u32) -> ScalingFactor {
    if header.is_lossless {
        return ScalingFactor::ONE;
    }
    let resolution = resolution as usize;
    [
        ScalingFactor::ONE_EIGHTH,
        ScalingFactor::ONE_QUARTER,
        ScalingFactor::ONE_HALF,
    ]
    .into_iter()
    .find(|s| s.scale(header.width) >= resolution && s.scale(header.height) >= resolution)
    .unwrap_or(ScalingFactor::ONE)
}

/// The luma plane at `scale`, and its width and height.
fn jpeg_luma(
    d: &mut Decompressor,
    bytes: &[u8],
    header: &DecompressHeader,
    scale: ScalingFactor,
) -> Result<(Vec<u8>, u32, u32), DecodeError> {
    d.set_scaling_factor(scale).map_err(corrupt)?;
    let scaled = header.scaled(scale);
    let (width, height) = (scaled.width, scaled.height);
    let mut gray = vec![0u8; width * height];
    d.decompress(
        bytes,
        turbojpeg::Image {
            pixels: gray.as_mut_slice(),
            width,
            pitch: width,
            height,
            format: PixelFormat::GRAY,
        },
    )
    .map_err(corrupt)?;
    Ok((gray, width as u32, height as u32))
}

/// The image in RGB at `scale`.
fn jpeg_rgb(
    d: &mut Decompressor,
    bytes: &[u8],
    header: &DecompressHeader,
    scale: ScalingFactor,
) -> Result<RgbImage, DecodeError> {
    d.set_scaling_factor(scale).map_err(corrupt)?;
    let scaled = header.scaled(scale);
    let (width, height) = (scaled.width, scaled.height);
    let mut pixels = vec![0u8; width * height * 3];
    d.decompress(
        bytes,
        turbojpeg::Image {
            pixels: pixels.as_mut_slice(),
            width,
            pitch: width * 3,
            height,
            format: PixelFormat::RGB,
        },
    )
    .map_err(corrupt)?;
    Ok(RgbImage::from_raw(width as u32, height as u32, pixels).expect("w×h×3 bytes"))
}

/// A PNG decoded under the size limits, its sides checked from the header first.
fn png_image(bytes: &[u8]) -> Result<DynamicImage, DecodeError> {
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    let png_error = |e: image::ImageError| match e {
        image::ImageError::Limits(e) => {
            DecodeError::Refused(format!("the image is too large to decode: {e}"))
        }
        other => DecodeError::Corrupt(other.to_string()),
    };
    let decoder = PngDecoder::with_limits(Cursor::new(bytes), limits).map_err(png_error)?;
    let (width, height) = decoder.dimensions();
    check_sides(u64::from(width), u64::from(height))?;
    DynamicImage::from_decoder(decoder).map_err(png_error)
}

/// A PNG's [`luma`] plane (gray PNGs as they are; 16 bits rounded to 8, as
/// [`DynamicImage::into_rgb8`] rounds them), and its width and height.
fn png_luma(bytes: &[u8]) -> Result<(Vec<u8>, u32, u32), DecodeError> {
    let image = png_image(bytes)?;
    let (width, height) = (image.width(), image.height());
    let gray = match image {
        DynamicImage::ImageLuma8(gray) => gray.into_raw(),
        // Gray with alpha or 16 bits: only the depth changes, no colours are mixed.
        gray @ (DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)) => gray.into_luma8().into_raw(),
        DynamicImage::ImageRgb8(rgb) => luma(&rgb),
        other => luma(&other.into_rgb8()),
    };
    Ok((gray, width, height))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::render::{generate, RenderOptions};
    use image::{GrayImage, ImageBuffer, Luma, Rgb, Rgba};

    /// The tiny layout's 40 views at 400×300, rendered once for all tests.
    fn views() -> &'static [RgbImage] {
        static VIEWS: std::sync::OnceLock<Vec<RgbImage>> = std::sync::OnceLock::new();
        VIEWS.get_or_init(|| {
            let scene =
                generate("tiny", &RenderOptions::default()).expect("the tiny layout renders");
            (0..scene.len()).map(|s| scene.view(s).clone()).collect()
        })
    }

    /// A baseline JPEG as the `image` crate writes it.
    fn jpeg(image: &RgbImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
            .encode_image(image)
            .unwrap();
        out.into_inner()
    }

    /// A JPEG as libjpeg-turbo writes it, as cameras do: 4:2:0, baseline or progressive.
    fn turbo_jpeg(image: &RgbImage, progressive: bool) -> Vec<u8> {
        turbo_jpeg_sampled(image, progressive, Subsamp::Sub2x2)
    }

    fn turbo_jpeg_sampled(image: &RgbImage, progressive: bool, subsamp: Subsamp) -> Vec<u8> {
        let mut compressor = turbojpeg::Compressor::new().unwrap();
        compressor.set_quality(90).unwrap();
        compressor.set_subsamp(subsamp).unwrap();
        compressor.set_progressive(progressive).unwrap();
        compressor
            .compress_to_vec(turbojpeg::Image {
                pixels: image.as_raw().as_slice(),
                width: image.width() as usize,
                pitch: image.width() as usize * 3,
                height: image.height() as usize,
                format: PixelFormat::RGB,
            })
            .unwrap()
    }

    fn png<P: image::PixelWithColorType<Subpixel = S>, S: image::Primitive + 'static>(
        image: &ImageBuffer<P, Vec<S>>,
    ) -> Vec<u8>
    where
        [S]: image::EncodableLayout,
    {
        let mut out = Cursor::new(Vec::new());
        image.write_to(&mut out, image::ImageFormat::Png).unwrap();
        out.into_inner()
    }

    /// Mean and max absolute difference of two frame sets, 0..255.
    fn difference(a: &[Vec<u8>], b: &[Vec<u8>]) -> (f64, u8) {
        let (mut sum, mut max, mut n) = (0u64, 0u8, 0u64);
        for (a, b) in a.iter().zip(b) {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                sum += u64::from(x.abs_diff(*y));
                max = max.max(x.abs_diff(*y));
                n += 1;
            }
        }
        (sum as f64 / n as f64, max)
    }

    /// The stated tolerance: a JPEG decoded scaled, luma only, is within a mean of 1 and a
    /// maximum of 16 gray levels (of 255) of the same JPEG decoded in full and preprocessed
    /// as a training view, at the paper's resolution and at a small one; and within the same of
    /// the exact training frames of the views it was encoded from.
    #[test]
    fn scaled_luma_jpeg_frames_are_within_the_tolerance_of_full_decodes() {
        let views = views();
        for resolution in [110, 40] {
            let exact: Vec<Vec<u8>> = views
                .iter()
                .map(|v| preprocess_view(v, resolution))
                .collect();
            for (encoder, files) in [
                ("image", views.iter().map(jpeg).collect::<Vec<_>>()),
                (
                    "libjpeg-turbo 4:2:0",
                    views.iter().map(|v| turbo_jpeg(v, false)).collect(),
                ),
            ] {
                let fast: Vec<Vec<u8>> = files
                    .iter()
                    .map(|f| decode_frame(f, resolution).unwrap())
                    .collect();
                let full: Vec<Vec<u8>> = files
                    .iter()
                    .map(|f| decode_frame_full(f, resolution).unwrap())
                    .collect();
                for (against, reference) in [("full decode", &full), ("exact frames", &exact)] {
                    let (mean, max) = difference(&fast, reference);
                    assert!(
                        mean <= 1.0 && max <= 16,
                        "{encoder} JPEGs at {resolution}: fast vs {against}: mean {mean:.3}, max {max}"
                    );
                }
            }
        }
    }

    #[test]
    fn colour_frames_are_the_training_frames_from_png_and_near_them_from_jpeg() {
        let views = &views()[..8];
        let exact: Vec<Vec<u8>> = views.iter().map(|v| preprocess_colour(v, 96)).collect();
        let from_png: Vec<Vec<u8>> = views
            .iter()
            .map(|v| decode_colour_frame(&png(v), 96).unwrap())
            .collect();
        assert_eq!(
            from_png, exact,
            "PNG is lossless: the very frames trained on"
        );
        let from_jpeg: Vec<Vec<u8>> = views
            .iter()
            .map(|v| {
                decode_to(
                    &turbo_jpeg(v, false),
                    FrameFormat {
                        resolution: 96,
                        colour: true,
                    },
                )
                .unwrap()
            })
            .collect();
        let (mean, max) = difference(&from_jpeg, &exact);
        assert!(
            mean <= 1.5 && max <= 24,
            "4:2:0 JPEGs in colour: mean {mean:.3}, max {max}"
        );
        assert_eq!(from_jpeg[0].len(), 3 * 96 * 96);
    }

    #[test]
    fn the_scale_is_the_smallest_power_of_two_keeping_the_resolution() {
        let header = |width, height| {
            let image = RgbImage::new(width, height);
            turbojpeg::read_header(&jpeg(&image)).unwrap()
        };
        let scale = |w, h, r| jpeg_scale(&header(w, h), r);
        assert_eq!(scale(400, 300, 110), ScalingFactor::ONE_HALF);
        assert_eq!(scale(400, 300, 40), ScalingFactor::ONE_QUARTER);
        assert_eq!(scale(1600, 1200, 110), ScalingFactor::ONE_EIGHTH);
        assert_eq!(scale(400, 300, 200), ScalingFactor::ONE);
        assert_eq!(
            scale(64, 48, 110),
            ScalingFactor::ONE,
            "small views are upsampled"
        );
    }

    /// A JPEG's Y plane is the luma training uses: decoding only it at full size gives
    /// what decoding colour and taking [`luma`] gives, to rounding (and where decoded colour
    /// clips).
    #[test]
    fn the_jpeg_luma_plane_is_the_luma_of_the_decoded_colour() {
        for view in views().iter().take(8) {
            let file = turbo_jpeg(view, false);
            let rgb = decode_rgb(&file).unwrap();
            let plane = with_decompressor(|d| {
                let header = jpeg_header(d, &file)?;
                jpeg_luma(d, &file, &header, ScalingFactor::ONE)
            })
            .unwrap();
            let (mean, max) = difference(&[plane.0], &[luma(&rgb)]);
            assert!(mean < 0.5 && max <= 3, "mean {mean:.3}, max {max}");
        }
    }

    /// PNG has no scaled decode: the fast path is the full decode, so it equals it exactly,
    /// in every layout a PNG may have.
    #[test]
    fn png_frames_equal_full_decodes_exactly_in_every_layout() {
        let view = &views()[3];
        let (w, h) = view.dimensions();
        let gray = GrayImage::from_fn(w, h, |x, y| Luma([luma(view)[(y * w + x) as usize]]));
        let rgba = ImageBuffer::from_fn(w, h, |x, y| {
            let p = view.get_pixel(x, y).0;
            Rgba([p[0], p[1], p[2], (x % 256) as u8])
        });
        let rgb16: ImageBuffer<Rgb<u16>, Vec<u16>> = ImageBuffer::from_fn(w, h, |x, y| {
            Rgb(view.get_pixel(x, y).0.map(|c| u16::from(c) * 257))
        });
        let gray16: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_fn(w, h, |x, y| {
            Luma([u16::from(gray.get_pixel(x, y).0[0]) * 257 + 100])
        });
        for (layout, file) in [
            ("rgb8", png(view)),
            ("gray8", png(&gray)),
            ("rgba8", png(&rgba)),
            ("rgb16", png(&rgb16)),
            ("gray16", png(&gray16)),
        ] {
            let fast = decode_frame(&file, 110).unwrap();
            assert_eq!(fast, decode_frame_full(&file, 110).unwrap(), "{layout}");
        }
        // 16-bit samples are rounded to 8: the same pixels in 16 bits give the same frame.
        assert_eq!(
            decode_frame(&png(&rgb16), 110).unwrap(),
            preprocess_view(view, 110)
        );
        // A gray view's luma is itself.
        assert_eq!(
            decode_frame(&png(&gray), 110).unwrap(),
            preprocess_view(view, 110)
        );
    }

    /// Progressive JPEG is valid JPEG: it holds the same quantised coefficients as the baseline
    /// file, so it decodes (scaled, luma only) to the same frame.
    #[test]
    fn progressive_jpegs_decode_to_the_baseline_frame() {
        for view in views().iter().take(4) {
            let baseline = turbo_jpeg(view, false);
            let progressive = turbo_jpeg(view, true);
            assert!(turbojpeg::read_header(&progressive).unwrap().is_progressive);
            assert_eq!(
                decode_frame(&progressive, 110).unwrap(),
                decode_frame(&baseline, 110).unwrap()
            );
        }
    }

    /// `bytes` with the 16-bit big-endian value at `offset` set to `value`.
    fn patched(bytes: &[u8], offset: usize, value: u16) -> Vec<u8> {
        let mut out = bytes.to_vec();
        out[offset..offset + 2].copy_from_slice(&value.to_be_bytes());
        out
    }

    /// Offset of the segment with marker `marker` (0xC0 for SOF0), walking the segments
    /// before the image data.
    fn marker(bytes: &[u8], marker: u8) -> usize {
        let mut at = 2;
        loop {
            assert_eq!(bytes[at], 0xFF, "a marker at {at}");
            if bytes[at + 1] == marker {
                return at;
            }
            at += 2 + usize::from(u16::from_be_bytes([bytes[at + 2], bytes[at + 3]]));
        }
    }

    /// A PNG with its header's width and height replaced, the chunk's CRC fixed.
    fn png_claiming(file: &[u8], width: u32, height: u32) -> Vec<u8> {
        let mut out = file.to_vec();
        out[16..20].copy_from_slice(&width.to_be_bytes());
        out[20..24].copy_from_slice(&height.to_be_bytes());
        let mut crc = flate2::Crc::new();
        crc.update(&out[12..29]);
        out[29..33].copy_from_slice(&crc.sum().to_be_bytes());
        out
    }

    #[test]
    fn bad_images_are_refused_with_a_reason_before_costly_decoding() {
        let view = &views()[0];
        let good_jpeg = turbo_jpeg(view, false);
        let good_png = png(view);
        let sof = marker(&good_jpeg, 0xC0);
        let cmyk = {
            let mut compressor = turbojpeg::Compressor::new().unwrap();
            let pixels = vec![128u8; 64 * 48 * 4];
            compressor
                .compress_to_vec(turbojpeg::Image {
                    pixels: pixels.as_slice(),
                    width: 64,
                    pitch: 64 * 4,
                    height: 48,
                    format: PixelFormat::CMYK,
                })
                .unwrap()
        };
        let mut twelve_bit = good_jpeg.clone();
        twelve_bit[sof + 4] = 12;
        let mut corrupt = good_jpeg.clone();
        let middle = corrupt.len() / 2;
        corrupt[middle..middle + 200].fill(0xFF);
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            (
                "not an image",
                b"GIF89a and more".to_vec(),
                "expected a PNG or JPEG",
            ),
            ("an empty body", Vec::new(), "expected a PNG or JPEG"),
            (
                "a truncated JPEG",
                good_jpeg[..good_jpeg.len() / 2].to_vec(),
                "does not decode",
            ),
            (
                "a JPEG cut inside its header",
                good_jpeg[..40].to_vec(),
                "does not decode",
            ),
            ("a corrupt JPEG", corrupt, "does not decode"),
            (
                "a zero-height JPEG",
                patched(&good_jpeg, sof + 5, 0),
                "does not decode",
            ),
            ("a zero-width JPEG", patched(&good_jpeg, sof + 7, 0), ""),
            (
                "a huge JPEG",
                patched(&patched(&good_jpeg, sof + 5, 60_000), sof + 7, 60_000),
                "at most 8192 pixels a side",
            ),
            ("a CMYK JPEG", cmyk, "CMYK"),
            ("a 12-bit JPEG", twelve_bit, "precision"),
            (
                "a truncated PNG",
                good_png[..good_png.len() / 2].to_vec(),
                "does not decode",
            ),
            ("a zero-sized PNG", png_claiming(&good_png, 0, 0), ""),
            (
                "a huge PNG",
                png_claiming(&good_png, 100_000, 100_000),
                "at most 8192 pixels a side",
            ),
        ];
        for (what, file, needle) in cases {
            let started = std::time::Instant::now();
            for decoded in [
                decode_frame(&file, 110).map(drop),
                decode_rgb(&file).map(drop),
            ] {
                let error = decoded.expect_err(what).to_string();
                assert!(
                    error.contains(needle),
                    "{what}: {error:?} does not say {needle:?}"
                );
            }
            assert!(
                started.elapsed() < std::time::Duration::from_millis(200),
                "{what} took {:?} to refuse",
                started.elapsed()
            );
            // A bad file leaves nothing behind in this thread's decoder for the next one.
            assert_eq!(
                decode_frame(&good_jpeg, 110).unwrap(),
                decode_frame(&turbo_jpeg(view, false), 110).unwrap(),
                "a good JPEG after {what}"
            );
        }
    }

    /// A progressive file whose coefficients would not fit the decode budget is refused from
    /// its header (a baseline file of the same size streams, so it is only bound by its sides).
    #[test]
    fn progressive_jpegs_too_large_to_buffer_are_refused_from_the_header() {
        let image = RgbImage::from_pixel(64, 48, Rgb([10, 200, 30]));
        let small = turbo_jpeg_sampled(&image, true, Subsamp::None);
        let sof = marker(&small, 0xC2);
        let huge = patched(&patched(&small, sof + 5, 8000), sof + 7, 8000);
        let started = std::time::Instant::now();
        let error = decode_frame(&huge, 110).unwrap_err().to_string();
        assert!(
            error.contains("progressive") && error.contains("MiB"),
            "{error}"
        );
        assert!(started.elapsed() < std::time::Duration::from_millis(50));
    }
}

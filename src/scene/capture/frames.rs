//! A capture's images: decoded (checked against their camera), scored for sharpness and
//! exposure, and warped to a cell's heading.

use fast_image_resize as fr;
use image::{GrayImage, RgbImage};
use nalgebra::{Matrix3, Vector3};

use super::{Camera, Files, Frame};
use crate::scene::SceneError;

/// Decodes a frame's image as RGB, refusing one whose size is not its camera's.
pub fn decode(source: &str, files: &Files, frame: &Frame) -> Result<RgbImage, SceneError> {
    let field = format!("{} ({})", frame.image, frame.label);
    let bytes = files.get(&frame.image).ok_or_else(|| {
        SceneError::invalid(
            source,
            &field,
            None,
            "the image is missing from the capture",
        )
    })?;
    let image = image::load_from_memory(bytes)
        .map_err(|e| SceneError::invalid(source, &field, None, format!("cannot decode: {e}")))?
        .to_rgb8();
    if image.dimensions() != (frame.camera.width, frame.camera.height) {
        return Err(SceneError::invalid(
            source,
            &field,
            None,
            format!(
                "the image is {}x{}, but its camera says {}x{}",
                image.width(),
                image.height(),
                frame.camera.width,
                frame.camera.height
            ),
        ));
    }
    Ok(image)
}

/// How a frame looks, for choosing between frames of one cell and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// Variance of the Laplacian of the grey image (at most 256 pixels wide) over the
    /// variance of the image: blur lowers it, exposure barely changes it.
    pub sharpness: f64,
    /// Mean grey level, 0..255.
    pub brightness: f64,
}

/// Resizes a grey image with `fast_image_resize` (a convolution, so downscaling averages).
fn resize_gray(gray: &GrayImage, width: u32, height: u32) -> GrayImage {
    let src = fr::images::ImageRef::new(
        gray.width(),
        gray.height(),
        gray.as_raw(),
        fr::PixelType::U8,
    )
    .expect("a grey image's buffer matches its size");
    let mut dst = fr::images::Image::new(width, height, fr::PixelType::U8);
    let options =
        fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
    fr::Resizer::new()
        .resize(&src, &mut dst, &options)
        .expect("same pixel type on both sides");
    GrayImage::from_raw(width, height, dst.into_vec()).expect("the resized buffer matches")
}

pub fn look(image: &RgbImage) -> Look {
    let gray = image::imageops::grayscale(image);
    let gray = if gray.width() > 256 {
        let height = (u64::from(gray.height()) * 256 / u64::from(gray.width())).max(1) as u32;
        resize_gray(&gray, 256, height)
    } else {
        gray
    };
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    let px = |x: usize, y: usize| f64::from(gray.as_raw()[y * w + x]);
    let (mut sum, mut sum2) = (0.0, 0.0);
    for &v in gray.as_raw() {
        let v = f64::from(v);
        sum += v;
        sum2 += v * v;
    }
    let n = (w * h) as f64;
    let mean = sum / n;
    let variance = (sum2 / n - mean * mean).max(0.0);
    let (mut l1, mut l2, mut count) = (0.0, 0.0, 0.0);
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let l = px(x - 1, y) + px(x + 1, y) + px(x, y - 1) + px(x, y + 1) - 4.0 * px(x, y);
            l1 += l;
            l2 += l * l;
            count += 1.0;
        }
    }
    let laplacian = if count > 0.0 {
        (l2 / count - (l1 / count).powi(2)).max(0.0)
    } else {
        0.0
    };
    Look {
        sharpness: laplacian / (variance + 1.0),
        brightness: mean,
    }
}

/// The camera a view is rendered into: a pinhole and its camera-to-world rotation (OpenCV
/// axes).
#[derive(Debug, Clone, Copy)]
pub struct ViewCamera {
    pub camera: Camera,
    pub rotation: Matrix3<f64>,
}

/// Where an output pixel (continuous coordinates) looks from in the source frame.
fn source_point(
    out: &ViewCamera,
    to_source: &Matrix3<f64>,
    source: &Camera,
    u: f64,
    v: f64,
) -> Option<[f64; 2]> {
    let ray = Vector3::new(
        (u - out.camera.cx) / out.camera.fx,
        (v - out.camera.cy) / out.camera.fy,
        1.0,
    );
    let d = to_source * ray;
    source.project([d.x, d.y, d.z])
}

/// Share of the view (sampled on a 16 × 12 lattice) that the frame covers.
pub fn coverage(source: &Camera, source_rotation: &Matrix3<f64>, out: &ViewCamera) -> f64 {
    let to_source = source_rotation.transpose() * out.rotation;
    let (w, h) = (f64::from(out.camera.width), f64::from(out.camera.height));
    let (w_src, h_src) = (f64::from(source.width), f64::from(source.height));
    let mut inside = 0;
    for j in 0..12 {
        for i in 0..16 {
            let (u, v) = ((i as f64 + 0.5) / 16.0 * w, (j as f64 + 0.5) / 12.0 * h);
            if let Some([x, y]) = source_point(out, &to_source, source, u, v) {
                if (0.0..=w_src).contains(&x) && (0.0..=h_src).contains(&y) {
                    inside += 1;
                }
            }
        }
    }
    f64::from(inside) / 192.0
}

/// Scales an RGB image with `fast_image_resize`.
fn resize_rgb(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    let src = fr::images::ImageRef::new(
        image.width(),
        image.height(),
        image.as_raw(),
        fr::PixelType::U8x3,
    )
    .expect("an RGB image's buffer matches its size");
    let mut dst = fr::images::Image::new(width, height, fr::PixelType::U8x3);
    let options =
        fr::ResizeOptions::new().resize_alg(fr::ResizeAlg::Convolution(fr::FilterType::Bilinear));
    fr::Resizer::new()
        .resize(&src, &mut dst, &options)
        .expect("same pixel type on both sides");
    RgbImage::from_raw(width, height, dst.into_vec()).expect("the resized buffer matches")
}

/// The frame as the view camera would have seen it from the same point: undistorted, turned
/// to the view's heading and tilt (a rotation-only homography, exact for a pure rotation),
/// cropped and resized. A frame much larger than the view is first scaled down so sampling
/// does not alias. Pixels of the view the frame does not cover repeat its nearest edge.
pub fn warp(
    image: &RgbImage,
    camera: &Camera,
    rotation: &Matrix3<f64>,
    out: &ViewCamera,
) -> RgbImage {
    let scale = (out.camera.fx / camera.fx).min(1.0);
    let (image, camera) = if scale < 0.7 {
        let width = ((f64::from(image.width()) * scale).round() as u32).max(1);
        let height = ((f64::from(image.height()) * scale).round() as u32).max(1);
        let s = f64::from(width) / f64::from(image.width());
        (
            std::borrow::Cow::Owned(resize_rgb(image, width, height)),
            camera.scaled(s, width, height),
        )
    } else {
        (std::borrow::Cow::Borrowed(image), *camera)
    };
    let to_source = rotation.transpose() * out.rotation;
    let (w, h) = (out.camera.width, out.camera.height);
    let mut view = RgbImage::new(w, h);
    let (sw, sh) = (image.width() as usize, image.height() as usize);
    let raw = image.as_raw();
    let texel = |x: usize, y: usize, c: usize| f64::from(raw[(y * sw + x) * 3 + c]);
    for (v, row) in view.rows_mut().enumerate() {
        for (u, pixel) in row.enumerate() {
            let Some([x, y]) =
                source_point(out, &to_source, &camera, u as f64 + 0.5, v as f64 + 0.5)
            else {
                continue;
            };
            // Pixel centres sit at +0.5; clamp to the frame's edge.
            let x = (x - 0.5).clamp(0.0, (sw - 1) as f64);
            let y = (y - 0.5).clamp(0.0, (sh - 1) as f64);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(sw - 1), (y0 + 1).min(sh - 1));
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            for c in 0..3 {
                let top = texel(x0, y0, c) * (1.0 - fx) + texel(x1, y0, c) * fx;
                let bottom = texel(x0, y1, c) * (1.0 - fx) + texel(x1, y1, c) * fx;
                pixel.0[c] = (top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    view
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = if (x / 4 + y / 4) % 2 == 0 { 230 } else { 20 };
            image::Rgb([v, v, v])
        })
    }

    #[test]
    fn the_identity_warp_keeps_the_image() {
        let image = checker(40, 30);
        let camera = Camera::with_fov(40, 30, 90.0);
        let out = ViewCamera {
            camera,
            rotation: Matrix3::identity(),
        };
        assert_eq!(warp(&image, &camera, &Matrix3::identity(), &out), image);
        assert_eq!(coverage(&camera, &Matrix3::identity(), &out), 1.0);
    }

    #[test]
    fn blur_lowers_sharpness_and_exposure_barely_moves_it() {
        let image = checker(64, 48);
        let sharp = look(&image).sharpness;
        let blurred = look(&image::imageops::blur(&image, 2.0)).sharpness;
        let darker = RgbImage::from_fn(64, 48, |x, y| {
            let p = image.get_pixel(x, y).0;
            image::Rgb(p.map(|v| (f64::from(v) * 0.7) as u8))
        });
        assert!(blurred < sharp * 0.5, "{blurred} vs {sharp}");
        assert!((look(&darker).sharpness / sharp - 1.0).abs() < 0.1);
    }
}

//! A capture's images: decoded (checked against their camera), scored for sharpness and
//! exposure, and warped to a cell's heading, alone or composed with the other frames of a
//! turn in place.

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

/// Points of the lattice (16 × 12 over the view) that coverage is sampled on.
pub const LATTICE: usize = 16 * 12;

/// Which points of the view's lattice the frame covers, row by row.
pub fn coverage_mask(
    source: &Camera,
    source_rotation: &Matrix3<f64>,
    out: &ViewCamera,
) -> [bool; LATTICE] {
    let to_source = source_rotation.transpose() * out.rotation;
    let (w, h) = (f64::from(out.camera.width), f64::from(out.camera.height));
    let mut mask = [false; LATTICE];
    for (k, inside) in mask.iter_mut().enumerate() {
        let (i, j) = (k % 16, k / 16);
        let (u, v) = ((i as f64 + 0.5) / 16.0 * w, (j as f64 + 0.5) / 12.0 * h);
        *inside = source_point(out, &to_source, source, u, v)
            .is_some_and(|[x, y]| inside_frame(source, x, y));
    }
    mask
}

/// Share of the view (sampled on the lattice) that the frame covers.
pub fn coverage(source: &Camera, source_rotation: &Matrix3<f64>, out: &ViewCamera) -> f64 {
    let mask = coverage_mask(source, source_rotation, out);
    mask.iter().filter(|&&m| m).count() as f64 / LATTICE as f64
}

fn inside_frame(camera: &Camera, x: f64, y: f64) -> bool {
    (0.0..=f64::from(camera.width)).contains(&x) && (0.0..=f64::from(camera.height)).contains(&y)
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
    let (image, camera) = fitted(image, camera, out);
    let to_source = rotation.transpose() * out.rotation;
    let mut view = RgbImage::new(out.camera.width, out.camera.height);
    for (v, row) in view.rows_mut().enumerate() {
        for (u, pixel) in row.enumerate() {
            let Some([x, y]) =
                source_point(out, &to_source, &camera, u as f64 + 0.5, v as f64 + 0.5)
            else {
                continue;
            };
            pixel.0 = sample(&image, x, y).map(to_u8);
        }
    }
    view
}

/// One frame of a composed view.
pub struct Part<'a> {
    pub image: &'a RgbImage,
    pub camera: &'a Camera,
    pub rotation: Matrix3<f64>,
}

/// A view composed from frames taken from one point (a turn in place), each turned to the
/// view by its rotation-only homography, as [`warp`] turns one. Where several frames cover a
/// pixel they are blended, each weighted by how far inside it the pixel falls, so that the
/// seams fade; a pixel none covers repeats the nearest edge of the first.
pub fn compose(parts: &[Part], out: &ViewCamera) -> RgbImage {
    let prepared: Vec<(std::borrow::Cow<RgbImage>, Camera, Matrix3<f64>)> = parts
        .iter()
        .map(|p| {
            let (image, camera) = fitted(p.image, p.camera, out);
            (image, camera, p.rotation.transpose() * out.rotation)
        })
        .collect();
    let mut view = RgbImage::new(out.camera.width, out.camera.height);
    for (v, row) in view.rows_mut().enumerate() {
        for (u, pixel) in row.enumerate() {
            let (u, v) = (u as f64 + 0.5, v as f64 + 0.5);
            let mut sum = [0.0; 3];
            let mut total = 0.0;
            let mut fallback = None;
            for (image, camera, to_source) in &prepared {
                let Some([x, y]) = source_point(out, to_source, camera, u, v) else {
                    continue;
                };
                let texel = sample(image, x, y);
                fallback.get_or_insert(texel);
                if inside_frame(camera, x, y) {
                    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
                    let weight = x.min(w - x).min(y).min(h - y) + 1e-3;
                    for c in 0..3 {
                        sum[c] += weight * texel[c];
                    }
                    total += weight;
                }
            }
            if total > 0.0 {
                pixel.0 = sum.map(|s| to_u8(s / total));
            } else if let Some(texel) = fallback {
                pixel.0 = texel.map(to_u8);
            }
        }
    }
    view
}

/// The frame at a size that samples the view without aliasing: scaled down first when it is
/// much finer than the view.
fn fitted<'a>(
    image: &'a RgbImage,
    camera: &Camera,
    out: &ViewCamera,
) -> (std::borrow::Cow<'a, RgbImage>, Camera) {
    let scale = (out.camera.fx / camera.fx).min(1.0);
    if scale < 0.7 {
        let width = ((f64::from(image.width()) * scale).round() as u32).max(1);
        let height = ((f64::from(image.height()) * scale).round() as u32).max(1);
        let s = f64::from(width) / f64::from(image.width());
        (
            std::borrow::Cow::Owned(resize_rgb(image, width, height)),
            camera.scaled(s, width, height),
        )
    } else {
        (std::borrow::Cow::Borrowed(image), *camera)
    }
}

/// The bilinear sample of the image at continuous coordinates (pixel centres at +0.5),
/// clamped to its edge.
fn sample(image: &RgbImage, x: f64, y: f64) -> [f64; 3] {
    let (sw, sh) = (image.width() as usize, image.height() as usize);
    let raw = image.as_raw();
    let texel = |x: usize, y: usize, c: usize| f64::from(raw[(y * sw + x) * 3 + c]);
    let x = (x - 0.5).clamp(0.0, (sw - 1) as f64);
    let y = (y - 0.5).clamp(0.0, (sh - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(sw - 1), (y0 + 1).min(sh - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    std::array::from_fn(|c| {
        let top = texel(x0, y0, c) * (1.0 - fx) + texel(x1, y0, c) * fx;
        let bottom = texel(x0, y1, c) * (1.0 - fx) + texel(x1, y1, c) * fx;
        top * (1.0 - fy) + bottom * fy
    })
}

fn to_u8(value: f64) -> u8 {
    value.round().clamp(0.0, 255.0) as u8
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

    /// A camera turned `degrees` to the right of +z (OpenCV axes: x right, y down, z forward).
    fn turned(degrees: f64) -> Matrix3<f64> {
        let (s, c) = degrees.to_radians().sin_cos();
        Matrix3::from_columns(&[
            Vector3::new(c, 0.0, -s),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(s, 0.0, c),
        ])
    }

    /// What a camera sees from the centre of a room whose walls are a smooth pattern of
    /// direction alone, as every frame of a turn in place sees it.
    fn seen(camera: &Camera, rotation: &Matrix3<f64>) -> RgbImage {
        RgbImage::from_fn(camera.width, camera.height, |u, v| {
            let ray = Vector3::new(
                (f64::from(u) + 0.5 - camera.cx) / camera.fx,
                (f64::from(v) + 0.5 - camera.cy) / camera.fy,
                1.0,
            );
            let d = rotation * ray;
            let yaw = d.x.atan2(d.z);
            let pitch = d.y.atan2(d.x.hypot(d.z));
            let grey = 128.0 + 90.0 * (3.0 * yaw).sin() * (2.0 * pitch).cos();
            image::Rgb([grey as u8, (255.0 - grey) as u8, 100])
        })
    }

    #[test]
    fn two_frames_of_a_turn_compose_the_view_neither_covers() {
        let camera = Camera::with_fov(64, 48, 90.0);
        let out = ViewCamera {
            camera,
            rotation: turned(0.0),
        };
        let (left, right) = (turned(-30.0), turned(30.0));
        let (a, b) = (seen(&camera, &left), seen(&camera, &right));
        for rotation in [&left, &right] {
            let alone = coverage(&camera, rotation, &out);
            assert!((0.5..0.85).contains(&alone), "{alone}");
        }
        let union = coverage_mask(&camera, &left, &out)
            .iter()
            .zip(coverage_mask(&camera, &right, &out))
            .filter(|(x, y)| **x || *y)
            .count();
        // Turned about the vertical, a frame sees less above and below the view's centre line,
        // so a sliver at the top and bottom stays uncovered.
        assert!(union as f64 >= 0.95 * LATTICE as f64, "{union}");
        let parts = [
            Part {
                image: &a,
                camera: &camera,
                rotation: left,
            },
            Part {
                image: &b,
                camera: &camera,
                rotation: right,
            },
        ];
        let composed = compose(&parts, &out);
        let truth = seen(&camera, &out.rotation);
        let difference = crate::scene::capture::compare::mean_difference(&composed, &truth);
        assert!(difference < 3.0, "{difference}");
        // Either frame alone, edge repeated, is far from it.
        let alone = crate::scene::capture::compare::mean_difference(
            &warp(&a, &camera, &left, &out),
            &truth,
        );
        assert!(alone > 4.0 * difference, "{alone} vs {difference}");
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

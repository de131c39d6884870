//! The capture's 3-D evidence as sightings (a camera centre and a point it saw), in the
//! capture's units: depth maps sampled on a lattice, and `points3D` with the frames of their
//! tracks.

use rayon::prelude::*;

use super::floor::{rotation, v3, V3};
use super::{Capture, Files, Frame};
use crate::scene::SceneError;

/// Depth samples per frame, about (along each side).
const SAMPLES: (u32, u32) = (48, 36);
/// Track entries of a point used as rays.
const RAYS_PER_POINT: usize = 3;
/// nerfstudio's depth maps: millimetres, read as units × 1000 (its `depth_unit_scale_factor`).
const DEPTH_UNITS_PER_VALUE: f64 = 1e-3;

pub fn sightings(
    source: &str,
    files: &Files,
    capture: &Capture,
) -> Result<Vec<(V3, V3)>, SceneError> {
    let mut out: Vec<(V3, V3)> = capture
        .frames
        .par_iter()
        .map(|frame| depth_sightings(source, files, frame))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect();
    for point in &capture.points {
        let p = v3(point.position);
        for &f in point.seen_by.iter().take(RAYS_PER_POINT) {
            if let Some(frame) = capture.frames.get(f) {
                out.push((v3(frame.centre), p));
            }
        }
    }
    Ok(out)
}

fn depth_sightings(
    source: &str,
    files: &Files,
    frame: &Frame,
) -> Result<Vec<(V3, V3)>, SceneError> {
    let Some(name) = &frame.depth else {
        return Ok(Vec::new());
    };
    let bad = |reason: String| {
        SceneError::invalid(source, format!("{name} ({})", frame.label), None, reason)
    };
    let bytes = files
        .get(name)
        .ok_or_else(|| bad("the depth map is missing".into()))?;
    let depth = image::load_from_memory(bytes)
        .map_err(|e| bad(format!("cannot decode the depth map: {e}")))?
        .to_luma16();
    let (w, h) = depth.dimensions();
    let (cw, ch) = (frame.camera.width, frame.camera.height);
    // A depth map may be smaller than its image (Record3D's is 256×192), with the same aspect.
    let s = f64::from(w) / f64::from(cw);
    if (f64::from(h) / f64::from(ch) - s).abs() > 0.02 {
        return Err(bad(format!(
            "the depth map is {w}x{h}, not the shape of its {cw}x{ch} image"
        )));
    }
    let camera = frame.camera.scaled(s, w, h);
    let r = rotation(frame);
    let centre = v3(frame.centre);
    let (step_x, step_y) = ((w / SAMPLES.0).max(1), (h / SAMPLES.1).max(1));
    let mut out = Vec::new();
    for y in (step_y / 2..h).step_by(step_y as usize) {
        for x in (step_x / 2..w).step_by(step_x as usize) {
            let value = depth.get_pixel(x, y).0[0];
            // 0 is no reading, and the largest value a reading past the map's range (a
            // renderer's far plane, clipped): neither is a point the camera saw.
            if value == 0 || value == u16::MAX {
                continue;
            }
            let z = f64::from(value) * DEPTH_UNITS_PER_VALUE;
            let ray = V3::new(
                (f64::from(x) + 0.5 - camera.cx) / camera.fx,
                (f64::from(y) + 0.5 - camera.cy) / camera.fy,
                1.0,
            );
            out.push((centre, centre + r * (ray * z)));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::camera::Camera;
    use super::*;

    /// A level camera at the origin looking along +Z, with a 4 × 2 depth map: one pixel at
    /// 2 m, one with no reading and the rest saturated.
    #[test]
    fn a_saturated_or_empty_depth_reading_is_no_point() {
        let mut map =
            image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(4, 2, image::Luma([u16::MAX]));
        map.put_pixel(0, 0, image::Luma([2000]));
        map.put_pixel(1, 0, image::Luma([0]));
        let mut png = Vec::new();
        map.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let files: Files = [("d.png".to_string(), png)].into_iter().collect();
        let frame = Frame {
            image: "f.png".into(),
            label: "f".into(),
            camera: Camera::with_fov(4, 2, 90.0),
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            centre: [0.0, 0.0, 0.0],
            depth: Some("d.png".into()),
        };
        let seen = depth_sightings("test", &files, &frame).unwrap();
        assert_eq!(seen.len(), 1, "{seen:?}");
        assert!((seen[0].1.z - 2.0).abs() < 1e-9, "{seen:?}");
    }
}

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
            if value == 0 {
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

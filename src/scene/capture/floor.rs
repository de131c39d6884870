//! Which way is up, where the floor is, and how many metres a unit is.
//!
//! Up comes from the cameras: a hand-held phone or a robot's camera is held level, so every
//! frame's right axis is horizontal and up is the direction most nearly perpendicular to all
//! of them (the smallest eigenvector of Σ r rᵀ), signed to agree with the frames' own up. Where
//! the capture has 3-D points, the floor is the lowest dense layer of them below the cameras,
//! and a plane fitted to it refines up.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::{Capture, Frame};

pub type V3 = Vector3<f64>;

pub fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// The frame's camera-to-world rotation.
pub fn rotation(frame: &Frame) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| frame.rotation[r][c])
}

/// Up, found from the cameras alone.
pub fn up_from_cameras(capture: &Capture) -> V3 {
    if let Some(up) = capture.known_up {
        return v3(up).normalize();
    }
    let mut scatter = Matrix3::zeros();
    let mut camera_up = V3::zeros();
    for frame in &capture.frames {
        let r = rotation(frame);
        let right = r.column(0).into_owned();
        scatter += right * right.transpose();
        // OpenCV's +Y points down the image.
        camera_up -= r.column(1).into_owned();
    }
    smallest_eigenvector(scatter, &camera_up)
}

/// The unit eigenvector of the symmetric `scatter`'s smallest eigenvalue (the direction the
/// scattered vectors vary least along), signed to agree with `toward`.
fn smallest_eigenvector(scatter: Matrix3<f64>, toward: &V3) -> V3 {
    let eigen = SymmetricEigen::new(scatter);
    let smallest = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let vector = eigen.eigenvectors.column(smallest).into_owned().normalize();
    if vector.dot(toward) < 0.0 {
        -vector
    } else {
        vector
    }
}

/// Height of a point along `up`.
pub fn height(p: &V3, up: &V3) -> f64 {
    p.dot(up)
}

/// The floor found in the points: its height along `up` (capture units) and the up direction
/// refined by a plane through it, or `None` when too few points lie below the cameras.
pub fn floor_from_points(points: &[V3], up: &V3, camera_heights: &[f64]) -> Option<(f64, V3)> {
    let lowest_camera = camera_heights.iter().copied().fold(f64::INFINITY, f64::min);
    let mut below: Vec<f64> = points
        .iter()
        .map(|p| height(p, up))
        .filter(|&h| h < lowest_camera)
        .collect();
    if below.len() < 30 {
        return None;
    }
    below.sort_by(f64::total_cmp);
    // The densest thin layer among the lowest points: a histogram over the span below the
    // cameras, in bins of a fortieth of the median camera's height above the lowest point.
    let span = median(camera_heights) - below[0];
    if span.is_nan() || span <= 0.0 {
        return None;
    }
    let bin = span / 40.0;
    // Counts of every layer a bin thick starting at a point in the lower half of the span.
    let layers: Vec<(usize, f64)> = below
        .iter()
        .enumerate()
        .take_while(|(_, &start)| start <= below[0] + span / 2.0)
        .map(|(i, &start)| (below[i..].partition_point(|&h| h < start + bin), start))
        .collect();
    let densest = layers.iter().map(|l| l.0).max().unwrap_or(0);
    // The floor is the lowest layer about as dense as the densest: a table top or a bed
    // seen from above can hold more points than the floor, but lies above it.
    let best = *layers.iter().find(|l| l.0 * 2 >= densest)?;
    let floor: Vec<f64> = below
        .iter()
        .copied()
        .filter(|&h| h >= best.1 && h < best.1 + bin)
        .collect();
    let floor_height = median(&floor);
    let layer: Vec<&V3> = points
        .iter()
        .filter(|p| (height(p, up) - floor_height).abs() < bin)
        .collect();
    Some((floor_height, refine_up(&layer, up)))
}

/// The normal of the plane through `layer` (least squares), when it agrees with `up` to 10°.
fn refine_up(layer: &[&V3], up: &V3) -> V3 {
    if layer.len() < 30 {
        return *up;
    }
    let mean = layer.iter().fold(V3::zeros(), |s, p| s + **p) / layer.len() as f64;
    let scatter = layer.iter().fold(Matrix3::zeros(), |s, p| {
        let d = **p - mean;
        s + d * d.transpose()
    });
    let normal = smallest_eigenvector(scatter, up);
    if normal.dot(up) > 10f64.to_radians().cos() {
        normal
    } else {
        *up
    }
}

pub fn median(values: &[f64]) -> f64 {
    quantile(values, 0.5)
}

/// The q-quantile (0..1) by the nearest rank; NaN for no values.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

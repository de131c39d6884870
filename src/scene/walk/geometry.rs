//! The walk's poses in the layouts' conventions.
//!
//! Scene coordinates are the renderer's: x to the right of the map, y up (floor at 0), z up
//! the map, a left-handed frame. The nerfstudio layout's world is ARKit-like and right-handed:
//! X = x, Y = y, Z = −z. The COLMAP layout's world is that one through a [`Similarity`].

use rand::Rng;
use serde::Serialize;

use crate::scene::capture::{Mat3, Vec3};
use crate::scene::render::CameraPose;

/// The camera's right, up and viewing directions in scene coordinates (x, y up, z), as the
/// renderer builds them.
pub fn camera_axes(pose: &CameraPose) -> [Vec3; 3] {
    let (sin_h, cos_h) = pose.yaw_degrees.to_radians().sin_cos();
    let (sin_p, cos_p) = pose.pitch_degrees.to_radians().sin_cos();
    let (sin_r, cos_r) = pose.roll_degrees.to_radians().sin_cos();
    let forward = [sin_h * cos_p, -sin_p, cos_h * cos_p];
    let right0 = [cos_h, 0.0, -sin_h];
    let up0 = [sin_h * sin_p, cos_p, cos_h * sin_p];
    let right = std::array::from_fn(|i| cos_r * right0[i] - sin_r * up0[i]);
    let up = std::array::from_fn(|i| sin_r * right0[i] + cos_r * up0[i]);
    [right, up, forward]
}

/// Scene coordinates to the nerfstudio layout's world.
pub fn to_nerfstudio(p: Vec3) -> Vec3 {
    [p[0], p[1], -p[2]]
}

/// The camera centre in scene coordinates.
pub fn centre(pose: &CameraPose) -> Vec3 {
    [pose.x, pose.height, pose.z]
}

/// nerfstudio's `transform_matrix`: camera-to-world in the OpenGL convention (columns: the
/// camera's +X right, +Y up, +Z backward; then the centre) in the nerfstudio world.
pub fn nerfstudio_camera_to_world(pose: &CameraPose) -> [[f64; 4]; 4] {
    let [right, up, forward] = camera_axes(pose).map(to_nerfstudio);
    let back = forward.map(|v| -v);
    let c = to_nerfstudio(centre(pose));
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        m[i] = [right[i], up[i], back[i], c[i]];
    }
    m[3] = [0.0, 0.0, 0.0, 1.0];
    m
}

/// Camera-to-world rotation in the OpenCV convention (columns: +X right, +Y down, +Z
/// forward) in the nerfstudio world.
pub fn opencv_camera_to_world(pose: &CameraPose) -> Mat3 {
    let [right, up, forward] = camera_axes(pose).map(to_nerfstudio);
    std::array::from_fn(|i| [right[i], -up[i], forward[i]])
}

/// COLMAP's gauge: `colmap = scale · rotation · nerfstudio + shift`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Similarity {
    /// Rows first.
    pub rotation: Mat3,
    pub shift: Vec3,
    pub scale: f64,
}

impl Similarity {
    /// A uniformly random rotation (Shoemake's quaternion), a shift within ±10 units on each
    /// axis and a scale log-uniform in [0.3, 3].
    pub fn draw(rng: &mut impl Rng) -> Similarity {
        let (u1, u2, u3): (f64, f64, f64) = (rng.gen(), rng.gen(), rng.gen());
        let tau = std::f64::consts::TAU;
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let (x, y, z, w) = (
            a * (tau * u2).sin(),
            a * (tau * u2).cos(),
            b * (tau * u3).sin(),
            b * (tau * u3).cos(),
        );
        let rotation = crate::scene::capture::colmap::quaternion_to_rotation(&[w, x, y, z]);
        let shift = std::array::from_fn(|_| rng.gen_range(-10.0..10.0));
        let scale = rng.gen_range(0.3f64.ln()..=3.0f64.ln()).exp();
        Similarity {
            rotation,
            shift,
            scale,
        }
    }

    pub fn rotate(&self, v: Vec3) -> Vec3 {
        std::array::from_fn(|i| (0..3).map(|j| self.rotation[i][j] * v[j]).sum())
    }

    /// A nerfstudio-world point in COLMAP's world.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        let r = self.rotate(p);
        std::array::from_fn(|i| self.scale * r[i] + self.shift[i])
    }
}

/// COLMAP's world-to-camera rotation (OpenCV convention) and translation of a pose.
pub fn colmap_world_to_camera(pose: &CameraPose, gauge: &Similarity) -> (Mat3, Vec3) {
    let c2w = opencv_camera_to_world(pose);
    // Columns of the COLMAP camera-to-world are the gauge's rotation of these.
    let cols: [Vec3; 3] = std::array::from_fn(|j| gauge.rotate([c2w[0][j], c2w[1][j], c2w[2][j]]));
    // World-to-camera is its transpose: the rows are those columns.
    let w2c: Mat3 = cols;
    let c = gauge.apply(to_nerfstudio(centre(pose)));
    let t = std::array::from_fn(|i| -(0..3).map(|j| w2c[i][j] * c[j]).sum::<f64>());
    (w2c, t)
}

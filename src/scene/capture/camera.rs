//! Pinhole cameras with the lens distortions the capture formats write.

/// Lens distortion, in the parameters of OpenCV and COLMAP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    None,
    /// COLMAP's SIMPLE_RADIAL (k2 = 0) and RADIAL: `r' = r (1 + k1 r² + k2 r⁴)`.
    Radial {
        k1: f64,
        k2: f64,
    },
    /// OpenCV's (nerfstudio's OPENCV, COLMAP's OPENCV and FULL_OPENCV without the rational
    /// terms): radial k1 k2 k3 and tangential p1 p2.
    OpenCv {
        k1: f64,
        k2: f64,
        k3: f64,
        p1: f64,
        p2: f64,
    },
    /// OpenCV's fisheye (nerfstudio's OPENCV_FISHEYE, COLMAP's OPENCV_FISHEYE): equidistant
    /// with k1..k4.
    Fisheye {
        k1: f64,
        k2: f64,
        k3: f64,
        k4: f64,
    },
}

/// Intrinsics of one image: pixel size, focal lengths and principal point in pixels (the
/// top-left pixel's centre at (0.5, 0.5), as COLMAP and nerfstudio have it), and distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

impl Camera {
    /// A distortion-free camera with this horizontal field of view, principal point centred.
    pub fn with_fov(width: u32, height: u32, horizontal_fov_degrees: f64) -> Camera {
        let fx = f64::from(width) / (2.0 * (horizontal_fov_degrees.to_radians() / 2.0).tan());
        Camera {
            width,
            height,
            fx,
            fy: fx,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            distortion: Distortion::None,
        }
    }

    /// Refuses intrinsics that contradict each other or cannot be a camera: an empty image, a
    /// focal length that is not positive and finite, a principal point outside the image,
    /// distortion coefficients that are not finite.
    pub fn check(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image size {}x{} is empty",
                self.width, self.height
            ));
        }
        for (name, f) in [("fx", self.fx), ("fy", self.fy)] {
            if !(f.is_finite() && f > 0.0) {
                return Err(format!("focal length {name} = {f} is not positive"));
            }
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let inside = |v: f64, side: f64| v.is_finite() && (0.0..=side).contains(&v);
        if !inside(self.cx, w) || !inside(self.cy, h) {
            return Err(format!(
                "principal point ({}, {}) lies outside the {}x{} image",
                self.cx, self.cy, self.width, self.height
            ));
        }
        let coefficients: Vec<f64> = match self.distortion {
            Distortion::None => vec![],
            Distortion::Radial { k1, k2 } => vec![k1, k2],
            Distortion::OpenCv { k1, k2, k3, p1, p2 } => vec![k1, k2, k3, p1, p2],
            Distortion::Fisheye { k1, k2, k3, k4 } => vec![k1, k2, k3, k4],
        };
        if coefficients.iter().any(|k| !k.is_finite()) {
            return Err(format!(
                "distortion coefficients {coefficients:?} are not all finite"
            ));
        }
        Ok(())
    }

    /// Horizontal field of view, degrees (of the pinhole, ignoring distortion).
    pub fn horizontal_fov_degrees(&self) -> f64 {
        (2.0 * (f64::from(self.width) / (2.0 * self.fx)).atan()).to_degrees()
    }

    /// The same camera for the image scaled by `s` (both sides).
    pub fn scaled(&self, s: f64, width: u32, height: u32) -> Camera {
        Camera {
            width,
            height,
            fx: self.fx * s,
            fy: self.fy * s,
            cx: self.cx * s,
            cy: self.cy * s,
            distortion: self.distortion,
        }
    }

    /// Pixel coordinates (continuous) of a direction in the camera's frame (OpenCV: +X right,
    /// +Y down, +Z forward); `None` behind the camera.
    pub fn project(&self, direction: [f64; 3]) -> Option<[f64; 2]> {
        let [x, y, z] = direction;
        if z <= 1e-9 {
            return None;
        }
        let (u, v) = self.distort(x / z, y / z);
        Some([self.fx * u + self.cx, self.fy * v + self.cy])
    }

    /// Distorted normalised coordinates of undistorted ones.
    pub fn distort(&self, u: f64, v: f64) -> (f64, f64) {
        match self.distortion {
            Distortion::None => (u, v),
            Distortion::Radial { k1, k2 } => {
                let r2 = u * u + v * v;
                let f = 1.0 + k1 * r2 + k2 * r2 * r2;
                (u * f, v * f)
            }
            Distortion::OpenCv { k1, k2, k3, p1, p2 } => {
                let r2 = u * u + v * v;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u),
                    v * radial + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * u * v,
                )
            }
            Distortion::Fisheye { k1, k2, k3, k4 } => {
                let r = (u * u + v * v).sqrt();
                if r < 1e-12 {
                    return (u, v);
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                let s = theta_d / r;
                (u * s, v * s)
            }
        }
    }
}

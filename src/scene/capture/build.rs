//! From a read capture to a grid scene: up and floor, scale, grid alignment, one warped frame
//! per (cell, heading), and the links between cells.

use serde::{Deserialize, Serialize};

use super::{Files, ReadOptions};
use crate::scene::{Scene, SceneError};

/// Which moves between neighbouring covered cells become transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Connect {
    /// Edges the walk crossed, and every other one the capture shows nothing in.
    #[default]
    Evidence,
    /// Only edges the walk crossed.
    Walked,
}

/// How a capture becomes a scene; every field has a default, so `{}` is a complete request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BuildOptions {
    /// The scene's name (default: the capture's folder or upload name).
    pub name: Option<String>,
    /// Cell size, metres.
    pub grid: f64,
    /// Metres per unit of the capture's coordinates; required for COLMAP unless
    /// `camera_height` and floor points give the scale.
    pub meters_per_unit: Option<f64>,
    /// The camera's height above the floor, metres: scales a capture whose floor is measured
    /// (points or depth), and places an odometry log's camera.
    pub camera_height: Option<f64>,
    /// Yaw of the grid's axes, degrees, instead of the fitted one.
    pub grid_yaw: Option<f64>,
    /// Origin (x, z) of the grid in metres, instead of the fitted one.
    pub grid_origin: Option<[f64; 2]>,
    /// Horizontal field of view of the scene's views, degrees (the robot's camera); default:
    /// the capture's, cropped so every view is covered.
    pub fov: Option<f64>,
    /// Downward tilt of the views, degrees; default: the capture's median.
    pub tilt: Option<f64>,
    /// Size of the scene's views, pixels.
    pub width: u32,
    pub height: u32,
    /// Largest distance of a chosen frame from its cell's centre, in cells.
    pub max_offset: f64,
    /// Largest heading error of a chosen frame, degrees.
    pub max_heading_error: f64,
    pub connect: Connect,
    /// Horizontal field of view of an odometry log's camera, degrees (when it has no
    /// `camera.json`).
    pub capture_fov: Option<f64>,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            name: None,
            grid: 0.5,
            meters_per_unit: None,
            camera_height: None,
            grid_yaw: None,
            grid_origin: None,
            fov: None,
            tilt: None,
            width: 400,
            height: 300,
            max_offset: 0.3,
            max_heading_error: 15.0,
            connect: Connect::Evidence,
            capture_fov: None,
        }
    }
}

impl BuildOptions {
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions {
            capture_fov_degrees: self.capture_fov,
            camera_height: self.camera_height,
        }
    }
}

/// A scene built from a capture, with the report of how (also inside the scene:
/// [`Scene::capture_report`]).
#[derive(Debug, Clone)]
pub struct Built {
    pub scene: Scene,
    pub report: super::report::CaptureReport,
}

/// Reads and builds. `progress` hears the fraction done (0 to 1) and what is being done.
pub fn build(
    source: &str,
    files: &Files,
    options: &BuildOptions,
    progress: &mut dyn FnMut(f64, &str),
) -> Result<Built, SceneError> {
    progress(0.0, "reading the capture");
    let _capture = super::read(source, files, &options.read_options())?;
    Err(SceneError::invalid(source, "capture", None, "building is being written"))
}

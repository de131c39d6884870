//! Scenes from walk-through captures: posed frames (a phone's nerfstudio `transforms.json`, a
//! COLMAP sparse model, a robot's odometry log) turned into a grid scene.
//!
//! Reading ([`read`]) gives a [`Capture`]: every frame's camera, its pose as camera-to-world in
//! one convention, and any 3-D evidence (depth maps, `points3D`). Building ([`build`]) finds
//! the floor and the grid in it, picks and warps one frame per state and links the cells. The
//! rules are in `docs/scene-format.md`, "Scenes from a capture".

mod build;
mod camera;
pub mod colmap;
mod common;
pub mod compare;
mod depth;
mod floor;
mod frames;
mod grid;
mod links;
pub mod map;
mod missing;
pub mod nerfstudio;
pub mod odometry;
pub mod report;
mod required;
mod select;

use std::collections::BTreeMap;

pub use build::{build, build_from, BuildOptions, Built, Connect};
pub use camera::{Camera, Distortion};
pub use missing::{CaptureOption, MissingOption};
pub use required::missing_options;

use super::SceneError;

/// Files of a capture by normalised, `/`-separated relative name, as an archive or a folder
/// holds them.
pub type Files = BTreeMap<String, Vec<u8>>;

/// A 3-vector in the capture's world frame (its units, its axes).
pub type Vec3 = [f64; 3];
/// A 3×3 matrix, rows first.
pub type Mat3 = [[f64; 3]; 3];

/// The three layouts a capture may come in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// nerfstudio's `transforms.json`.
    Nerfstudio,
    /// A COLMAP sparse model (`cameras`, `images`, `points3D`, text or binary).
    Colmap,
    /// A robot log `poses.csv`: `image,x,y,yaw_degrees`.
    Odometry,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::Nerfstudio => "nerfstudio",
            Layout::Colmap => "colmap",
            Layout::Odometry => "odometry",
        }
    }
}

/// One posed frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The image's name in [`Files`] (resolved against the layout's folder).
    pub image: String,
    /// The name the capture gave it (`file_path`, COLMAP's `NAME`, the CSV's `image`), for
    /// messages and the report.
    pub label: String,
    pub camera: Camera,
    /// Camera-to-world rotation in the OpenCV camera convention: its columns are the camera's
    /// +X (right), +Y (down) and +Z (viewing direction) in world coordinates.
    pub rotation: Mat3,
    /// The camera centre in world coordinates.
    pub centre: Vec3,
    /// A depth map in [`Files`] (nerfstudio's `depth_file_path`): z-depth along the viewing
    /// direction, 16-bit PNG in millimetres (scaled by the capture's units).
    pub depth: Option<String>,
}

/// A point of the capture's sparse reconstruction (COLMAP's `points3D`).
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    pub position: Vec3,
    /// Frames (indices into [`Capture::frames`]) that observed it.
    pub seen_by: Vec<usize>,
}

/// A capture as read: frames in capture order, in the file's own units and axes.
#[derive(Debug, Clone)]
pub struct Capture {
    pub layout: Layout,
    /// Names the capture in messages (the upload or folder, and the file read).
    pub source: String,
    pub frames: Vec<Frame>,
    pub points: Vec<Point>,
    /// Metres per unit the file itself implies (odometry: 1; nerfstudio: 1, ARKit is metric),
    /// `None` when the file says nothing (COLMAP).
    pub default_meters_per_unit: Option<f64>,
    /// The world's up direction when the layout fixes it (odometry: +z).
    pub known_up: Option<Vec3>,
    /// Camera height above the floor, in units, when the layout records it (odometry's
    /// `height` column or flag).
    pub camera_height: Option<f64>,
    /// What the reader chose that the user should know ("took sparse/1, the largest of 3").
    pub notes: Vec<String>,
}

/// Options of reading that the formats need from outside.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Horizontal field of view of the capture's camera, degrees: odometry logs carry no
    /// intrinsics (a `camera.json` beside `poses.csv` does).
    pub capture_fov_degrees: Option<f64>,
    /// Camera height above the floor in metres, for an odometry log without a `height` column.
    pub camera_height: Option<f64>,
}

/// Which layout `files` hold, and the folder (prefix ending in `/`, or empty) it sits in. A
/// native scene (`scene.json`) is none of them.
pub fn detect(files: &Files) -> Option<(Layout, String)> {
    let mut best: Option<(usize, Layout, String)> = None;
    for name in files.keys() {
        let (dir, base) = match name.rfind('/') {
            Some(i) => (&name[..=i], &name[i + 1..]),
            None => ("", name.as_str()),
        };
        let layout = match base {
            "transforms.json" => Layout::Nerfstudio,
            "poses.csv" => Layout::Odometry,
            "images.txt" | "images.bin" => Layout::Colmap,
            _ => continue,
        };
        // COLMAP's model sits in sparse/N/; the capture's root is above it.
        let root = if layout == Layout::Colmap {
            colmap::capture_root(dir)
        } else {
            dir.to_string()
        };
        let depth = root.matches('/').count();
        if best.as_ref().is_none_or(|(d, _, _)| depth < *d) {
            best = Some((depth, layout, root));
        }
    }
    best.map(|(_, layout, root)| (layout, root))
}

/// Most bytes of a capture folder read into memory.
pub const MAX_FOLDER_BYTES: u64 = 8 << 30;
/// Most files of a capture folder.
pub const MAX_FOLDER_FILES: usize = 100_000;

/// Reads a capture folder's files that a layout may use (images, depth maps, JSON, CSV and
/// COLMAP's text and binary files), by name relative to the folder.
pub fn files_from_dir(dir: &std::path::Path) -> Result<Files, SceneError> {
    let source = dir.display().to_string();
    let wanted = |name: &str| {
        let lower = name.to_ascii_lowercase();
        ["json", "csv", "txt", "bin", "png", "jpg", "jpeg"]
            .iter()
            .any(|ext| lower.ends_with(&format!(".{ext}")))
    };
    let mut files = Files::new();
    let mut total = 0u64;
    let mut pending = vec![dir.to_path_buf()];
    while let Some(folder) = pending.pop() {
        let entries = std::fs::read_dir(&folder).map_err(|e| SceneError::io(&source, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| SceneError::io(&source, e))?;
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| SceneError::io(&source, e))?;
            if kind.is_dir() {
                pending.push(path);
                continue;
            }
            let relative = path
                .strip_prefix(dir)
                .ok()
                .and_then(|p| p.to_str())
                .map(|p| p.replace(std::path::MAIN_SEPARATOR, "/"));
            let Some(relative) = relative.filter(|r| wanted(r)) else {
                continue;
            };
            let bytes =
                std::fs::read(&path).map_err(|e| SceneError::io(&path.display().to_string(), e))?;
            total += bytes.len() as u64;
            if total > MAX_FOLDER_BYTES || files.len() >= MAX_FOLDER_FILES {
                return Err(SceneError::TooLarge {
                    file: source,
                    what: format!("the capture folder (over {MAX_FOLDER_FILES} files or)"),
                    limit: MAX_FOLDER_BYTES,
                });
            }
            files.insert(relative, bytes);
        }
    }
    Ok(files)
}

/// Everything about a capture that can be known before its build: a layout is found, the
/// options it needs are given ([`missing_options`]) and ranged, and it reads (every row,
/// camera and image header), and its scale will be found (a COLMAP model given
/// `camera_height` needs points that show the floor). The layout it is in, or the first thing
/// wrong.
pub fn check_before_build(
    source: &str,
    files: &Files,
    options: &BuildOptions,
) -> Result<Layout, SceneError> {
    options
        .check()
        .map_err(|(field, reason)| SceneError::invalid(source, field, None, reason))?;
    let missing = missing_options(files, options);
    if !missing.is_empty() {
        return Err(SceneError::missing(source, missing));
    }
    let capture = read(source, files, &options.read_options())?;
    build::check_scale(source, files, &capture, options)?;
    Ok(capture.layout)
}

/// Reads a capture from its files.
pub fn read(source: &str, files: &Files, options: &ReadOptions) -> Result<Capture, SceneError> {
    let Some((layout, root)) = detect(files) else {
        return Err(SceneError::invalid(
            source,
            "capture",
            None,
            "no transforms.json, COLMAP model (sparse/…/images.txt or images.bin) or poses.csv found",
        ));
    };
    match layout {
        Layout::Nerfstudio => nerfstudio::read(source, files, &root),
        Layout::Colmap => colmap::read(source, files, &root),
        Layout::Odometry => odometry::read(source, files, &root, options),
    }
}

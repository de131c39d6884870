//! The build options a capture cannot be built without, told from its files alone, so that a
//! front end refuses it before any work: the upload's query parameters (`POST /scenes`) and
//! `hausr scene from-capture`'s flags name the same option each its own way.

use std::fmt;

use super::{detect, BuildOptions, Files, Layout};

/// A build option a capture may need from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureOption {
    CameraHeight,
    CaptureFov,
    MetersPerUnit,
}

impl CaptureOption {
    /// Its field of [`BuildOptions`], which is also the capture upload's query parameter and
    /// the key of a capture job's config.
    pub fn field(self) -> &'static str {
        match self {
            CaptureOption::CameraHeight => "camera_height",
            CaptureOption::CaptureFov => "capture_fov",
            CaptureOption::MetersPerUnit => "meters_per_unit",
        }
    }

    /// Its flag of `hausr scene from-capture`.
    pub fn flag(self) -> &'static str {
        match self {
            CaptureOption::CameraHeight => "--camera-height",
            CaptureOption::CaptureFov => "--capture-fov",
            CaptureOption::MetersPerUnit => "--meters-per-unit",
        }
    }

    /// What its value is, for messages.
    pub fn what(self) -> &'static str {
        match self {
            CaptureOption::CameraHeight => "the camera's height above the floor, metres",
            CaptureOption::CaptureFov => "the camera's horizontal field of view, degrees",
            CaptureOption::MetersPerUnit => "metres per unit of the capture's coordinates",
        }
    }
}

/// An option the capture needs and the options lack, and why it needs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MissingOption {
    pub option: CaptureOption,
    /// Why, in words that name no option ("poses.csv has no height column").
    pub why: String,
    /// Another option that would do instead, when one would.
    pub or: Option<(CaptureOption, &'static str)>,
}

impl MissingOption {
    /// The message with each option named by `name` (a query parameter, a flag).
    pub fn message(&self, name: impl Fn(CaptureOption) -> String) -> String {
        let mut text = format!(
            "{}: give {} ({})",
            self.why,
            name(self.option),
            self.option.what()
        );
        if let Some((other, condition)) = self.or {
            text.push_str(&format!(", or {} {condition}", name(other)));
        }
        text
    }
}

/// Named by their fields (the query parameters), as a job or the API says them.
impl fmt::Display for MissingOption {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message(|o| o.field().to_owned()))
    }
}

/// Every option the capture in `files` needs that `options` lack: an odometry log without a
/// `height` column needs `camera_height`, one without `camera.json` needs `capture_fov`, and
/// a COLMAP model (no units of its own) needs `meters_per_unit` unless `camera_height` gives
/// the scale. Whether a COLMAP model's points show the floor is only known to the build.
pub fn missing_options(files: &Files, options: &BuildOptions) -> Vec<MissingOption> {
    let Some((layout, root)) = detect(files) else {
        return Vec::new();
    };
    let mut missing = Vec::new();
    match layout {
        Layout::Odometry => {
            let header = files
                .get(&format!("{root}poses.csv"))
                .map(|bytes| String::from_utf8_lossy(bytes).into_owned())
                .and_then(|text| {
                    text.lines()
                        .find(|l| !l.trim().is_empty())
                        .map(str::to_owned)
                })
                .unwrap_or_default();
            let has_height = header.split(',').any(|name| name.trim() == "height");
            if !has_height && options.camera_height.is_none() {
                missing.push(no_height_column());
            }
            if !files.contains_key(&format!("{root}camera.json")) && options.capture_fov.is_none() {
                missing.push(no_intrinsics());
            }
        }
        Layout::Colmap => {
            if options.meters_per_unit.is_none() && options.camera_height.is_none() {
                missing.push(no_scale("a COLMAP model has no units of its own"));
            }
        }
        Layout::Nerfstudio => {}
    }
    missing
}

/// An odometry log with no `height` column and no height given.
pub fn no_height_column() -> MissingOption {
    MissingOption {
        option: CaptureOption::CameraHeight,
        why: "poses.csv has no height column".into(),
        or: None,
    }
}

/// An odometry log with no `camera.json` and no field of view given.
pub fn no_intrinsics() -> MissingOption {
    MissingOption {
        option: CaptureOption::CaptureFov,
        why: "poses.csv has no camera.json beside it (fl_x fl_y cx cy w h)".into(),
        or: None,
    }
}

/// A capture with no scale the build could find.
pub fn no_scale(why: impl Into<String>) -> MissingOption {
    MissingOption {
        option: CaptureOption::MetersPerUnit,
        why: why.into(),
        or: Some((
            CaptureOption::CameraHeight,
            "with a model whose points show the floor",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odometry(header: &str, camera: bool) -> Files {
        let mut files = Files::new();
        files.insert(
            "walk/poses.csv".into(),
            format!("{header}\na.png,0,0,0\n").into_bytes(),
        );
        if camera {
            files.insert("walk/camera.json".into(), b"{}".to_vec());
        }
        files
    }

    fn options_missing(files: &Files, options: &BuildOptions) -> Vec<CaptureOption> {
        missing_options(files, options)
            .into_iter()
            .map(|m| m.option)
            .collect()
    }

    #[test]
    fn an_odometry_log_needs_a_height_and_a_field_of_view_from_somewhere() {
        let none = BuildOptions::default();
        let bare = odometry("image,x,y,yaw_degrees", false);
        assert_eq!(
            options_missing(&bare, &none),
            [CaptureOption::CameraHeight, CaptureOption::CaptureFov]
        );
        let given = BuildOptions {
            camera_height: Some(1.0),
            capture_fov: Some(70.0),
            ..BuildOptions::default()
        };
        assert_eq!(options_missing(&bare, &given), []);
        let complete = odometry("image, x, y, yaw_degrees, height", true);
        assert_eq!(options_missing(&complete, &none), []);
    }

    #[test]
    fn a_colmap_model_needs_a_scale() {
        let mut files = Files::new();
        files.insert("sparse/0/images.txt".into(), Vec::new());
        assert_eq!(
            options_missing(&files, &BuildOptions::default()),
            [CaptureOption::MetersPerUnit]
        );
        let scaled = BuildOptions {
            meters_per_unit: Some(0.1),
            ..BuildOptions::default()
        };
        assert_eq!(options_missing(&files, &scaled), []);
    }

    #[test]
    fn each_front_end_names_the_option_its_own_way() {
        let missing = no_scale("no units");
        let as_field = missing.to_string();
        assert!(
            as_field.contains("give meters_per_unit") && as_field.contains("or camera_height"),
            "{as_field}"
        );
        let as_flag = missing.message(|o| o.flag().to_owned());
        assert!(
            as_flag.contains("--meters-per-unit") && as_flag.contains("--camera-height"),
            "{as_flag}"
        );
        assert!(!as_field.contains("--"), "{as_field}");
    }
}

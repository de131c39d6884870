//! A build option a capture lacks, and why: what a front end names (an upload's query
//! parameter, a flag of `hausr scene from-capture`) when it refuses a capture. Below the build
//! and the scene's errors, which both report them.

use std::fmt;

/// A build option a capture may need from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureOption {
    CameraHeight,
    CaptureFov,
    MetersPerUnit,
}

impl CaptureOption {
    /// Its field of [`BuildOptions`](super::BuildOptions), which is also the capture upload's
    /// query parameter and the key of a capture job's config.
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

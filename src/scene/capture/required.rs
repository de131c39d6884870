//! The build options a capture cannot be built without, told from its files alone, so that a
//! front end refuses it before any work: the upload's query parameters (`POST /scenes`) and
//! `hausr scene from-capture`'s flags name the same option each its own way.

use super::missing::{no_height_column, no_intrinsics, no_scale, MissingOption};
use super::{detect, BuildOptions, Files, Layout};

/// Every option the capture in `files` needs that `options` lack: an odometry log without a
/// `height` column needs `camera_height`, one without `camera.json` needs `capture_fov`, and
/// a COLMAP model (no units of its own) needs `meters_per_unit` unless `camera_height` gives
/// the scale. Whether a COLMAP model's points then show the floor is checked once it is read
/// ([`super::check_before_build`]).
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::capture::CaptureOption;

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
}

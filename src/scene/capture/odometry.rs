//! Robot odometry logs `poses.csv`: a header row naming the columns, then one row per image.
//!
//! Required columns `image,x,y,yaw_degrees`; optional `height` (metres above the floor),
//! `pitch_degrees` (downward tilt: positive looks down) and `roll_degrees` (about the viewing
//! direction, right-handed). World axes per ROS REP 103: metres, z up, yaw counter-clockwise
//! from +x. Intrinsics come from a `camera.json` beside `poses.csv` (nerfstudio's keys `fl_x
//! fl_y cx cy w h`, `camera_model`, `k1`…) or from [`ReadOptions::capture_fov_degrees`].

use std::collections::BTreeMap;

use serde_json::Value;

use super::common::{check_camera_and_image, from_columns, image_size, median, resolve};
use super::nerfstudio::{camera_of, Object};
use super::{Camera, Capture, Files, Frame, Layout, Mat3, ReadOptions};
use crate::scene::SceneError;

const REQUIRED: [&str; 4] = ["image", "x", "y", "yaw_degrees"];
const OPTIONAL: [&str; 3] = ["height", "pitch_degrees", "roll_degrees"];

/// The OpenCV camera-to-world rotation of a camera at this yaw (counter-clockwise from +x),
/// downward pitch and roll, all degrees, in a z-up world.
pub fn rotation_of(yaw_degrees: f64, pitch_degrees: f64, roll_degrees: f64) -> Mat3 {
    let (sy, cy) = yaw_degrees.to_radians().sin_cos();
    let (sp, cp) = pitch_degrees.to_radians().sin_cos();
    let (sr, cr) = roll_degrees.to_radians().sin_cos();
    let forward = [cy * cp, sy * cp, -sp];
    // Level right is forward × z (facing +x, the right-hand side is −y); down = forward × right.
    let right = [sy, -cy, 0.0];
    let down = [
        forward[1] * right[2] - forward[2] * right[1],
        forward[2] * right[0] - forward[0] * right[2],
        forward[0] * right[1] - forward[1] * right[0],
    ];
    let rolled_right = std::array::from_fn(|i| right[i] * cr + down[i] * sr);
    let rolled_down = std::array::from_fn(|i| down[i] * cr - right[i] * sr);
    from_columns(rolled_right, rolled_down, forward)
}

/// One parsed row.
struct Row {
    line: usize,
    image: String,
    values: BTreeMap<&'static str, f64>,
}

fn parse_rows(
    source: &str,
    file: &str,
    text: &str,
) -> Result<(Vec<Row>, Vec<&'static str>), SceneError> {
    let err = |at: String, reason: String| {
        SceneError::invalid(source, format!("{file}: {at}"), None, reason)
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let (header_line, header) = lines
        .next()
        .ok_or_else(|| err("header".into(), "the file is empty".into()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| names.iter().position(|n| *n == name);
    for name in REQUIRED {
        if column(name).is_none() {
            let reason = format!("no column {name:?} (the header must name image,x,y,yaw_degrees)");
            return Err(err(format!("line {header_line}"), reason));
        }
    }
    let present: Vec<&'static str> = OPTIONAL
        .into_iter()
        .filter(|n| column(n).is_some())
        .collect();
    let mut rows = Vec::new();
    for (line, text) in lines {
        let cells: Vec<&str> = text.split(',').map(str::trim).collect();
        if cells.len() != names.len() {
            let reason = format!("{} values, the header names {}", cells.len(), names.len());
            return Err(err(format!("line {line}"), reason));
        }
        let image = cells[column("image").unwrap()].to_string();
        let mut values = BTreeMap::new();
        for name in REQUIRED[1..].iter().chain(&present) {
            let cell = cells[column(name).unwrap()];
            let value = cell
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        format!("line {line} ({image}): {name}"),
                        format!("{cell:?} is not a finite number"),
                    )
                })?;
            values.insert(*name, value);
        }
        rows.push(Row {
            line,
            image,
            values,
        });
    }
    if rows.is_empty() {
        return Err(err("rows".into(), "no rows after the header".into()));
    }
    Ok((rows, present))
}

/// The log's camera for `image`: `camera.json`, else the field of view of the options.
fn camera_for(
    source: &str,
    files: &Files,
    root: &str,
    image: &str,
    options: &ReadOptions,
) -> Result<Camera, SceneError> {
    let file = format!("{root}camera.json");
    if let Some(bytes) = files.get(&file) {
        let value: Value = serde_json::from_slice(bytes).map_err(|e| {
            SceneError::invalid(source, &file, None, format!("not valid JSON: {e}"))
        })?;
        let meta = value
            .as_object()
            .ok_or_else(|| SceneError::invalid(source, &file, None, "not a JSON object"))?;
        return camera_of(meta, &Object::new(), files, image)
            .map_err(|(key, e)| SceneError::invalid(source, format!("{file}: {key}"), None, e));
    }
    let Some(fov) = options.capture_fov_degrees else {
        return Err(SceneError::missing(
            &format!("{source}: {root}poses.csv"),
            vec![super::missing::no_intrinsics()],
        ));
    };
    let fov_field = || format!("{root}poses.csv: capture field of view");
    if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
        let reason = format!("{fov} degrees is not between 0 and 180");
        return Err(SceneError::invalid(source, fov_field(), None, reason));
    }
    let (w, h) =
        image_size(files, image).map_err(|e| SceneError::invalid(source, fov_field(), None, e))?;
    Ok(Camera::with_fov(w, h, fov))
}

/// Reads `ROOT/poses.csv`.
pub fn read(
    source: &str,
    files: &Files,
    root: &str,
    options: &ReadOptions,
) -> Result<Capture, SceneError> {
    let file = format!("{root}poses.csv");
    let text = files
        .get(&file)
        .map(|b| String::from_utf8_lossy(b).into_owned())
        .ok_or_else(|| SceneError::invalid(source, &file, None, "missing"))?;
    let (rows, present) = parse_rows(source, &file, &text)?;
    if !present.contains(&"height") && options.camera_height.is_none() {
        return Err(SceneError::missing(
            &format!("{source}: {file}"),
            vec![super::missing::no_height_column()],
        ));
    }
    let first = resolve(root, &rows[0].image).unwrap_or_default();
    let camera = camera_for(source, files, root, &first, options)?;
    let mut frames: Vec<Frame> = Vec::new();
    let mut heights = Vec::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    for row in &rows {
        let at = |field: &str| format!("{file}: line {} ({}){field}", row.line, row.image);
        let err =
            |field: &str, reason: String| SceneError::invalid(source, at(field), None, reason);
        let image = resolve(root, &row.image).map_err(|e| err(": image", e))?;
        if let Some(first) = seen.insert(image.clone(), row.line) {
            return Err(err(": image", format!("the same image as line {first}")));
        }
        check_camera_and_image(files, &image, &camera).map_err(|e| err("", e))?;
        let value = |name: &str| row.values.get(name).copied();
        let height = value("height")
            .or(options.camera_height)
            .unwrap_or_default();
        if !(height.is_finite() && height > 0.0) {
            return Err(err(
                ": height",
                format!("{height} puts the camera on or below the floor"),
            ));
        }
        heights.push(height);
        let pitch = value("pitch_degrees").unwrap_or(0.0);
        let roll = value("roll_degrees").unwrap_or(0.0);
        frames.push(Frame {
            image,
            label: row.image.clone(),
            camera,
            rotation: rotation_of(value("yaw_degrees").unwrap(), pitch, roll),
            centre: [value("x").unwrap(), value("y").unwrap(), height],
            depth: None,
        });
    }
    Ok(Capture {
        layout: Layout::Odometry,
        source: source.to_string(),
        frames,
        points: Vec::new(),
        default_meters_per_unit: Some(1.0),
        known_up: Some([0.0, 0.0, 1.0]),
        camera_height: median(&heights),
        notes: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::common::tests::{close, png};
    use super::*;

    fn files_of(csv: &str, camera: Option<&str>) -> Files {
        let mut files = Files::new();
        files.insert("log/poses.csv".into(), csv.as_bytes().to_vec());
        if let Some(camera) = camera {
            files.insert("log/camera.json".into(), camera.as_bytes().to_vec());
        }
        for name in ["a.png", "b.png", "c.png"] {
            files.insert(format!("log/img/{name}"), png(8, 6));
        }
        files
    }

    const CAMERA: &str = r#"{"fl_x": 5, "fl_y": 5, "cx": 4, "cy": 3, "w": 8, "h": 6}"#;
    const CSV: &str = "image,x,y,yaw_degrees,height,pitch_degrees\n\
                       img/a.png,1,2,90,1.5,0\n\
                       img/b.png, 3 ,4,0,1.2,30\n\
                       \n\
                       img/c.png,0,0,180,1.0,0\n";

    fn refused(csv: &str, camera: Option<&str>, options: &ReadOptions) -> String {
        read("t", &files_of(csv, camera), "log/", options)
            .unwrap_err()
            .to_string()
    }

    fn column(r: &Mat3, j: usize) -> [f64; 3] {
        [r[0][j], r[1][j], r[2][j]]
    }

    #[test]
    fn rows_become_frames_in_a_z_up_world() {
        let files = files_of(CSV, Some(CAMERA));
        assert_eq!(
            super::super::detect(&files),
            Some((Layout::Odometry, "log/".into()))
        );
        let capture = read("t", &files, "log/", &ReadOptions::default()).unwrap();
        assert_eq!(capture.known_up, Some([0.0, 0.0, 1.0]));
        assert_eq!(capture.default_meters_per_unit, Some(1.0));
        assert_eq!(capture.camera_height, Some(1.2));
        let [a, b, c] = &capture.frames[..] else {
            panic!("three frames")
        };
        assert_eq!(a.image, "log/img/a.png");
        assert_eq!(a.centre, [1.0, 2.0, 1.5]);
        // Facing +y, the right-hand side is +x and down is −z.
        assert!(close(&column(&a.rotation, 2), &[0.0, 1.0, 0.0]));
        assert!(close(&column(&a.rotation, 0), &[1.0, 0.0, 0.0]));
        assert!(close(&column(&a.rotation, 1), &[0.0, 0.0, -1.0]));
        // Facing +x, tilted 30° down.
        let s = 0.5f64;
        let cs = 3f64.sqrt() / 2.0;
        assert!(close(&column(&b.rotation, 2), &[cs, 0.0, -s]));
        assert!(close(&column(&b.rotation, 0), &[0.0, -1.0, 0.0]));
        assert!(close(&column(&b.rotation, 1), &[-s, 0.0, -cs]));
        assert!(close(&column(&c.rotation, 0), &[0.0, 1.0, 0.0]));
        assert_eq!(b.camera.fx, 5.0);
    }

    #[test]
    fn roll_turns_right_towards_down() {
        let r = rotation_of(0.0, 0.0, 90.0);
        assert!(close(&column(&r, 0), &[0.0, 0.0, -1.0]));
        assert!(close(&column(&r, 1), &[0.0, 1.0, 0.0]));
        assert!(super::super::common::check_rotation(&rotation_of(37.0, 20.0, 5.0)).is_ok());
    }

    #[test]
    fn height_and_field_of_view_may_come_from_options() {
        let csv = "image,x,y,yaw_degrees\nimg/a.png,0,0,0\nimg/b.png,1,0,0\n";
        let e = refused(csv, None, &ReadOptions::default());
        assert!(e.contains("camera_height"), "{e}");
        let options = ReadOptions {
            camera_height: Some(0.8),
            ..Default::default()
        };
        let e = refused(csv, None, &options);
        assert!(
            e.contains("camera.json") && e.contains("capture_fov"),
            "{e}"
        );
        let options = ReadOptions {
            camera_height: Some(0.8),
            capture_fov_degrees: Some(90.0),
        };
        let capture = read("t", &files_of(csv, None), "log/", &options).unwrap();
        assert_eq!(capture.frames[1].centre, [1.0, 0.0, 0.8]);
        assert_eq!(capture.camera_height, Some(0.8));
        let camera = capture.frames[0].camera;
        assert_eq!((camera.width, camera.height), (8, 6));
        assert!((camera.fx - 4.0).abs() < 1e-9);
    }

    #[test]
    fn bad_rows_name_their_line() {
        let none = ReadOptions::default();
        let e = refused(
            "image,x,y,yaw_degrees,height\nimg/a.png,1,2,3\n",
            Some(CAMERA),
            &none,
        );
        assert!(
            e.contains("log/poses.csv: line 2: 4 values, the header names 5"),
            "{e}"
        );
        let e = refused(
            "image,x,y,yaw_degrees,height\nimg/a.png,1,2,ninety,1\n",
            Some(CAMERA),
            &none,
        );
        assert!(
            e.contains("line 2 (img/a.png): yaw_degrees: \"ninety\" is not a finite number"),
            "{e}"
        );
        let e = refused(
            "image,x,y,yaw_degrees,height\nimg/a.png,1,NaN,0,1\n",
            Some(CAMERA),
            &none,
        );
        assert!(e.contains("line 2 (img/a.png): y"), "{e}");
        let e = refused("image,x,yaw_degrees\nimg/a.png,1,0\n", Some(CAMERA), &none);
        assert!(e.contains("line 1: no column \"y\""), "{e}");
        let csv = "image,x,y,yaw_degrees,height\nimg/a.png,1,2,0,1\nimg/a.png,1,2,0,1\n";
        assert!(refused(csv, Some(CAMERA), &none)
            .contains("line 3 (img/a.png): image: the same image as line 2"));
        let csv = "image,x,y,yaw_degrees,height\nimg/a.png,1,2,0,1\nimg/d.png,1,2,0,1\n";
        assert!(refused(csv, Some(CAMERA), &none)
            .contains("line 3 (img/d.png): image log/img/d.png is not in the capture"));
        let csv = "image,x,y,yaw_degrees,height\nimg/a.png,1,2,0,-1\n";
        assert!(refused(csv, Some(CAMERA), &none)
            .contains("height: -1 puts the camera on or below the floor"));
    }

    #[test]
    fn a_camera_json_that_contradicts_the_images_is_refused() {
        let none = ReadOptions::default();
        let camera = r#"{"fl_x": 5, "fl_y": 5, "cx": 4, "cy": 3, "w": 9, "h": 6}"#;
        let e = refused(CSV, Some(camera), &none);
        assert!(
            e.contains("line 2 (img/a.png): image log/img/a.png is 8x6, its camera says 9x6"),
            "{e}"
        );
        let camera = r#"{"fl_x": 0, "cx": 4, "cy": 3, "w": 8, "h": 6}"#;
        let e = refused(CSV, Some(camera), &none);
        assert!(
            e.contains("log/camera.json: intrinsics: focal length fx = 0"),
            "{e}"
        );
    }
}

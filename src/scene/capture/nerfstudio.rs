//! nerfstudio's `transforms.json` (`ns-process-data`, Polycam, Record3D, Blender's synthetic
//! scenes).
//!
//! Intrinsics (`fl_x fl_y cx cy w h`, or Blender's `camera_angle_x`; `camera_model` with
//! `k1 k2 k3 k4 p1 p2`) sit at the top level, and any of them may be overridden per frame.
//! `frames[]` hold `file_path` (relative to the file's folder), `transform_matrix` (4×4
//! camera-to-world, OpenGL camera: +X right, +Y up, looking along −Z) and, where the tool had
//! depth, `depth_file_path`. Other keys are ignored. Frames come out in the natural order of
//! their `file_path`, as nerfstudio itself sorts them.

use std::collections::BTreeMap;

use serde_json::{Map, Value};

use super::common::{
    check_camera_and_image, check_rotation, from_columns, image_size, natural_cmp, resolve,
};
use super::{Camera, Capture, Distortion, Files, Frame, Layout, Mat3};
use crate::scene::SceneError;

pub(super) type Object = Map<String, Value>;

/// Reads `ROOT/transforms.json`.
pub fn read(source: &str, files: &Files, root: &str) -> Result<Capture, SceneError> {
    let file = format!("{root}transforms.json");
    let err = |field: &str, reason: String| {
        SceneError::invalid(source, format!("{file}: {field}"), None, reason)
    };
    let bytes = files
        .get(&file)
        .ok_or_else(|| err("file", "missing".into()))?;
    let meta: Value = serde_json::from_slice(bytes)
        .map_err(|e| SceneError::invalid(source, &file, None, format!("not valid JSON: {e}")))?;
    let meta = meta
        .as_object()
        .ok_or_else(|| err("top level", "not a JSON object".into()))?;
    let list = meta
        .get("frames")
        .and_then(Value::as_array)
        .ok_or_else(|| err("frames", "missing or not a list".into()))?;
    if list.is_empty() {
        return Err(err("frames", "the list is empty".into()));
    }
    let mut frames = Vec::new();
    let mut seen: BTreeMap<String, usize> = BTreeMap::new();
    for (index, value) in list.iter().enumerate() {
        let frame = read_frame(source, &file, files, root, meta, index, value)?;
        if let Some(first) = seen.insert(frame.image.clone(), index) {
            return Err(err(
                &format!("frames[{index}] ({})", frame.label),
                format!("the same image as frames[{first}]"),
            ));
        }
        frames.push(frame);
    }
    frames.sort_by(|a, b| natural_cmp(&a.image, &b.image));
    Ok(Capture {
        layout: Layout::Nerfstudio,
        source: source.to_string(),
        frames,
        points: Vec::new(),
        default_meters_per_unit: Some(1.0),
        known_up: None,
        camera_height: None,
        notes: Vec::new(),
    })
}

fn read_frame(
    source: &str,
    file: &str,
    files: &Files,
    root: &str,
    meta: &Object,
    index: usize,
    value: &Value,
) -> Result<Frame, SceneError> {
    let label = value
        .get("file_path")
        .and_then(Value::as_str)
        .unwrap_or("")
        .to_string();
    let at = |field: &str| format!("{file}: frames[{index}] ({label}): {field}");
    let err = |field: &str, reason: String| SceneError::invalid(source, at(field), None, reason);
    let frame = value
        .as_object()
        .ok_or_else(|| err("", "not a JSON object".into()))?;
    if label.is_empty() {
        return Err(err("file_path", "missing or not a string".into()));
    }
    let mut image = resolve(root, &label).map_err(|e| err("file_path", e))?;
    // Blender's synthetic scenes name their images without the extension.
    let png = format!("{image}.png");
    if !files.contains_key(&image)
        && !image.rsplit('/').next().unwrap_or("").contains('.')
        && files.contains_key(&png)
    {
        image = png;
    }
    image_size(files, &image).map_err(|e| err("file_path", e))?;
    let (rotation, centre) = frame
        .get("transform_matrix")
        .ok_or_else(|| "missing".to_string())
        .and_then(pose_of)
        .map_err(|e| err("transform_matrix", e))?;
    let camera = camera_of(meta, frame, files, &image).map_err(|(key, e)| err(key, e))?;
    check_camera_and_image(files, &image, &camera).map_err(|e| err("intrinsics", e))?;
    let depth = match frame.get("depth_file_path") {
        None | Some(Value::Null) => None,
        Some(Value::String(path)) => {
            let depth = resolve(root, path).map_err(|e| err("depth_file_path", e))?;
            if !files.contains_key(&depth) {
                return Err(err(
                    "depth_file_path",
                    format!("{depth} is not in the capture"),
                ));
            }
            Some(depth)
        }
        Some(_) => return Err(err("depth_file_path", "not a string".into())),
    };
    Ok(Frame {
        image,
        label,
        camera,
        rotation,
        centre,
        depth,
    })
}

/// OpenCV camera-to-world rotation and centre of an OpenGL `transform_matrix` (3 or 4 rows).
fn pose_of(value: &Value) -> Result<(Mat3, [f64; 3]), String> {
    let shape = "must be a 4×4 (or 3×4) list of rows of numbers";
    let rows = value.as_array().ok_or(shape)?;
    if rows.len() != 3 && rows.len() != 4 {
        return Err(format!("has {} rows; {shape}", rows.len()));
    }
    let mut m = [[0.0; 4]; 4];
    m[3] = [0.0, 0.0, 0.0, 1.0];
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().filter(|r| r.len() == 4).ok_or(shape)?;
        for (j, v) in row.iter().enumerate() {
            // serde_json reads NaN and Infinity nowhere; null is what writers make of them.
            m[i][j] = v
                .as_f64()
                .ok_or_else(|| format!("[{i}][{j}] is {v}, not a finite number"))?;
        }
    }
    let bottom = [0.0, 0.0, 0.0, 1.0];
    if m[3].iter().zip(bottom).any(|(a, b)| (a - b).abs() > 1e-6) {
        return Err(format!("last row {:?} is not (0, 0, 0, 1)", m[3]));
    }
    let gl: Mat3 = std::array::from_fn(|i| [m[i][0], m[i][1], m[i][2]]);
    check_rotation(&gl)?;
    let column = |j: usize, s: f64| std::array::from_fn(|i| s * gl[i][j]);
    let rotation = from_columns(column(0, 1.0), column(1, -1.0), column(2, -1.0));
    let centre = [m[0][3], m[1][3], m[2][3]];
    if centre.iter().any(|v| !v.is_finite()) {
        return Err(format!("translation {centre:?} is not finite"));
    }
    Ok((rotation, centre))
}

/// The frame's camera: its own intrinsic keys, else the file's (odometry's `camera.json` is
/// read with these keys too). Errors name the key.
pub(super) fn camera_of(
    meta: &Object,
    frame: &Object,
    files: &Files,
    image: &str,
) -> Result<Camera, (&'static str, String)> {
    let get = |key: &str| {
        frame
            .get(key)
            .or_else(|| meta.get(key))
            .filter(|v| !v.is_null())
    };
    let num = |key: &'static str| -> Result<Option<f64>, (&'static str, String)> {
        get(key)
            .map(|v| v.as_f64().ok_or((key, format!("{v} is not a number"))))
            .transpose()
    };
    let size = |key: &'static str| -> Result<Option<u32>, (&'static str, String)> {
        num(key)?
            .map(|v| {
                let ok = v.fract() == 0.0 && v >= 1.0 && v <= f64::from(u32::MAX);
                ok.then_some(v as u32)
                    .ok_or((key, format!("{v} is not a positive whole number of pixels")))
            })
            .transpose()
    };
    let (width, height) = match (size("w")?, size("h")?) {
        (Some(w), Some(h)) => (w, h),
        (None, None) => {
            image_size(files, image).map_err(|e| ("w", format!("no w and h given, and {e}")))?
        }
        _ => return Err(("w", "give both w and h, or neither".into())),
    };
    let fx = match (num("fl_x")?, num("camera_angle_x")?) {
        (Some(f), _) => f,
        (None, Some(angle)) => 0.5 * f64::from(width) / (0.5 * angle).tan(),
        (None, None) => {
            return Err((
                "fl_x",
                "no focal length: give fl_x (and fl_y) or camera_angle_x".into(),
            ))
        }
    };
    let fy = num("fl_y")?.unwrap_or(fx);
    let cx = num("cx")?.unwrap_or(f64::from(width) / 2.0);
    let cy = num("cy")?.unwrap_or(f64::from(height) / 2.0);
    let model = match get("camera_model") {
        None => "OPENCV",
        Some(v) => v
            .as_str()
            .ok_or(("camera_model", format!("{v} is not a string")))?,
    };
    let mut k = [0.0; 6];
    for (slot, key) in k.iter_mut().zip(["k1", "k2", "k3", "k4", "p1", "p2"]) {
        *slot = num(key)?.unwrap_or(0.0);
    }
    let distortion = distortion_of(model, k).map_err(|e| ("camera_model", e))?;
    let camera = Camera {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
    };
    camera.check().map_err(|e| ("intrinsics", e))?;
    Ok(camera)
}

fn distortion_of(model: &str, [k1, k2, k3, k4, p1, p2]: [f64; 6]) -> Result<Distortion, String> {
    let unused = |terms: &[(&str, f64)]| -> Result<(), String> {
        match terms.iter().find(|(_, v)| *v != 0.0) {
            Some((name, v)) => Err(format!("{model} has no term {name}, but {name} = {v}")),
            None => Ok(()),
        }
    };
    match model {
        "OPENCV" => {
            unused(&[("k4", k4)])?;
            Ok(if [k1, k2, k3, p1, p2].iter().all(|&v| v == 0.0) {
                Distortion::None
            } else {
                Distortion::OpenCv { k1, k2, k3, p1, p2 }
            })
        }
        "PINHOLE" | "SIMPLE_PINHOLE" => {
            unused(&[("k1", k1), ("k2", k2), ("k3", k3), ("k4", k4), ("p1", p1), ("p2", p2)])?;
            Ok(Distortion::None)
        }
        "OPENCV_FISHEYE" => {
            unused(&[("p1", p1), ("p2", p2)])?;
            Ok(Distortion::Fisheye { k1, k2, k3, k4 })
        }
        other => Err(format!(
            "camera model {other:?} is not supported (OPENCV, OPENCV_FISHEYE, PINHOLE, SIMPLE_PINHOLE are)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::super::common::tests::{close, png};
    use super::*;
    use serde_json::json;

    /// Looks along world −Y with +Z up (OpenGL columns: X = −x, Y = +z, Z = +y).
    fn looking_minus_y(t: [f64; 3]) -> Value {
        json!([
            [-1.0, 0.0, 0.0, t[0]],
            [0.0, 0.0, 1.0, t[1]],
            [0.0, 1.0, 0.0, t[2]],
            [0, 0, 0, 1]
        ])
    }

    fn meta() -> Value {
        json!({
            "fl_x": 5.0, "fl_y": 5.0, "cx": 4.0, "cy": 3.0, "w": 8, "h": 6,
            "camera_model": "OPENCV", "k1": 0.1,
            "applied_transform": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]],
            "ply_file_path": "sparse_pc.ply", "aabb_scale": 16,
            "frames": [
                {"file_path": "images/frame_10.png", "transform_matrix": looking_minus_y([0.0, 0.0, 0.0]),
                 "fl_x": 6.0, "w": 10, "cx": 5.0},
                {"file_path": "./images/frame_2.png", "transform_matrix": looking_minus_y([1.0, 2.0, 3.0]),
                 "depth_file_path": "depth/frame_2.png", "colmap_im_id": 4},
            ]
        })
    }

    fn files_of(meta: &Value) -> Files {
        let mut files = Files::new();
        files.insert(
            "cap/transforms.json".into(),
            serde_json::to_vec(meta).unwrap(),
        );
        files.insert("cap/images/frame_2.png".into(), png(8, 6));
        files.insert("cap/images/frame_10.png".into(), png(10, 6));
        files.insert("cap/depth/frame_2.png".into(), png(8, 6));
        files
    }

    fn refused(meta: &Value) -> String {
        read("t.zip", &files_of(meta), "cap/")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn frames_are_read_in_opencv_convention() {
        let files = files_of(&meta());
        assert_eq!(
            super::super::detect(&files),
            Some((Layout::Nerfstudio, "cap/".into()))
        );
        let capture = read("t.zip", &files, "cap/").unwrap();
        assert_eq!(capture.default_meters_per_unit, Some(1.0));
        assert_eq!(capture.known_up, None);
        let [first, second] = &capture.frames[..] else {
            panic!("two frames")
        };
        assert_eq!(first.image, "cap/images/frame_2.png");
        assert_eq!(first.label, "./images/frame_2.png");
        assert_eq!(first.depth.as_deref(), Some("cap/depth/frame_2.png"));
        assert!(close(&first.centre, &[1.0, 2.0, 3.0]));
        let column = |j: usize| {
            [
                first.rotation[0][j],
                first.rotation[1][j],
                first.rotation[2][j],
            ]
        };
        assert!(close(&column(0), &[-1.0, 0.0, 0.0]));
        assert!(close(&column(1), &[0.0, 0.0, -1.0]));
        assert!(close(&column(2), &[0.0, -1.0, 0.0]));
        let d = Distortion::OpenCv {
            k1: 0.1,
            k2: 0.0,
            k3: 0.0,
            p1: 0.0,
            p2: 0.0,
        };
        assert_eq!(
            first.camera,
            Camera {
                width: 8,
                height: 6,
                fx: 5.0,
                fy: 5.0,
                cx: 4.0,
                cy: 3.0,
                distortion: d
            }
        );
        // The per-frame override of fl_x, w and cx.
        assert_eq!(
            (second.camera.width, second.camera.fx, second.camera.cx),
            (10, 6.0, 5.0)
        );
        assert_eq!((second.camera.fy, second.camera.height), (5.0, 6));
    }

    #[test]
    fn blender_files_give_the_angle_and_no_extension() {
        let mut files = Files::new();
        let meta = json!({"camera_angle_x": std::f64::consts::FRAC_PI_2, "frames": [
            {"file_path": "./train/r_0", "transform_matrix": looking_minus_y([0.0, 0.0, 0.0])}]});
        files.insert("transforms.json".into(), serde_json::to_vec(&meta).unwrap());
        files.insert("train/r_0.png".into(), png(8, 6));
        let capture = read("t", &files, "").unwrap();
        let camera = capture.frames[0].camera;
        assert_eq!(capture.frames[0].image, "train/r_0.png");
        assert!((camera.fx - 4.0).abs() < 1e-9 && camera.cx == 4.0 && camera.cy == 3.0);
        assert_eq!(camera.distortion, Distortion::None);
    }

    #[test]
    fn fisheye_and_pinhole_models() {
        let mut m = meta();
        m["camera_model"] = json!("OPENCV_FISHEYE");
        m["k4"] = json!(0.01);
        let capture = read("t", &files_of(&m), "cap/").unwrap();
        let d = Distortion::Fisheye {
            k1: 0.1,
            k2: 0.0,
            k3: 0.0,
            k4: 0.01,
        };
        assert_eq!(capture.frames[0].camera.distortion, d);
        m["p1"] = json!(0.2);
        assert!(refused(&m).contains("OPENCV_FISHEYE has no term p1"));
        m["camera_model"] = json!("PINHOLE");
        assert!(refused(&m).contains("camera_model: PINHOLE has no term k1"));
        m["camera_model"] = json!("EQUIRECTANGULAR");
        assert!(refused(&m).contains("camera model \"EQUIRECTANGULAR\" is not supported"));
    }

    #[test]
    fn bad_poses_are_refused() {
        let at = "cap/transforms.json: frames[1] (./images/frame_2.png): transform_matrix";
        let mut m = meta();
        m["frames"][1]["transform_matrix"][0][0] = json!(-2.0);
        let e = refused(&m);
        assert!(
            e.contains(at) && e.contains("not a rotation (det 2.0000"),
            "{e}"
        );
        let mut m = meta();
        m["frames"][1]["transform_matrix"][1][2] = Value::Null;
        let e = refused(&m);
        assert!(
            e.contains(at) && e.contains("[1][2] is null, not a finite number"),
            "{e}"
        );
        let mut m = meta();
        m["frames"][1]["transform_matrix"] = json!([[1, 0, 0], [0, 1, 0]]);
        assert!(refused(&m).contains(at));
        let mut m = meta();
        m["frames"][1]["transform_matrix"][3] = json!([0, 0, 1, 1]);
        assert!(refused(&m).contains("is not (0, 0, 0, 1)"));
    }

    #[test]
    fn bad_intrinsics_and_files_are_refused() {
        let frame1 = "frames[1] (./images/frame_2.png)";
        let mut m = meta();
        m["frames"][1]["w"] = json!(9);
        let e = refused(&m);
        assert!(
            e.contains(&format!(
                "{frame1}: intrinsics: image cap/images/frame_2.png is 8x6, its camera says 9x6"
            )),
            "{e}"
        );
        let mut m = meta();
        m["fl_y"] = json!(-1.0);
        let frame0 = "frames[0] (images/frame_10.png)";
        assert!(refused(&m).contains(&format!(
            "{frame0}: intrinsics: focal length fy = -1 is not positive"
        )));
        let mut m = meta();
        m["cy"] = json!(60.0);
        assert!(refused(&m).contains("principal point (5, 60) lies outside the 10x6 image"));
        let mut m = meta();
        m["k2"] = json!("big");
        assert!(refused(&m).contains(": k2: \"big\" is not a number"));
        let mut m = meta();
        m["frames"][1]["depth_file_path"] = json!("depth/nope.png");
        assert!(refused(&m).contains(&format!(
            "{frame1}: depth_file_path: cap/depth/nope.png is not in the capture"
        )));
        let mut m = meta();
        m["frames"][1]["file_path"] = json!("images/frame_3.png");
        assert!(refused(&m).contains("frames[1] (images/frame_3.png): file_path: image cap/images/frame_3.png is not in the capture"));
        let mut m = meta();
        m["frames"][0]["file_path"] = json!("./images//frame_2.png");
        m["frames"][0]["w"] = json!(8);
        m["frames"][0]["cx"] = json!(4.0);
        assert!(refused(&m).contains(&format!("{frame1}: the same image as frames[0]")));
        let mut m = meta();
        m["frames"] = json!([]);
        assert!(refused(&m).contains("frames: the list is empty"));
    }
}

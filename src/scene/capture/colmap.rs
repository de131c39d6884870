//! COLMAP sparse models: `cameras`, `images` and `points3D`, as text (`.txt`) or binary
//! (`.bin`), read into a [`Capture`] and written from a [`Model`] (the synthetic walk and the
//! tests write them).
//!
//! The formats are COLMAP's own (`doc/format.rst`, `scripts/python/read_write_model.py`):
//! binary files are little-endian, each starting with a `u64` count; camera and image ids are
//! 32-bit, point ids 64-bit; an image's rotation is a world-to-camera Hamilton quaternion
//! `QW QX QY QZ` and its translation `T`, so the camera centre is −Rᵀt.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Display;
use std::str::FromStr;

use super::common::{
    check_camera_and_image, check_rotation, mul_vec, natural_cmp, resolve, transpose,
};
use super::{Camera, Capture, Distortion, Files, Frame, Layout, Mat3, Point};
use crate::scene::SceneError;

/// A COLMAP model as its files hold it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Model {
    pub cameras: Vec<ModelCamera>,
    pub images: Vec<ModelImage>,
    pub points: Vec<ModelPoint>,
}

/// One line of `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS…`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCamera {
    pub id: u32,
    /// COLMAP's model name (`SIMPLE_RADIAL`, `PINHOLE`, …).
    pub model: String,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

/// One image of `images.txt` (its two lines).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelImage {
    pub id: u32,
    /// World-to-camera rotation, Hamilton quaternion `w x y z`.
    pub qvec: [f64; 4],
    /// World-to-camera translation.
    pub tvec: [f64; 3],
    pub camera_id: u32,
    pub name: String,
    /// Keypoints `(x, y)` and the 3-D point each observes (−1: none).
    pub points2d: Vec<([f64; 2], i64)>,
}

/// One line of `points3D.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPoint {
    pub id: u64,
    pub xyz: [f64; 3],
    pub rgb: [u8; 3],
    pub error: f64,
    /// Observations `(image id, index into that image's points2d)`.
    pub track: Vec<(u32, u32)>,
}

/// COLMAP's camera models: name, binary id, number of parameters.
const MODELS: [(&str, i32, usize); 12] = [
    ("SIMPLE_PINHOLE", 0, 3),
    ("PINHOLE", 1, 4),
    ("SIMPLE_RADIAL", 2, 4),
    ("RADIAL", 3, 5),
    ("OPENCV", 4, 8),
    ("OPENCV_FISHEYE", 5, 8),
    ("FULL_OPENCV", 6, 12),
    ("FOV", 7, 5),
    ("SIMPLE_RADIAL_FISHEYE", 8, 4),
    ("RADIAL_FISHEYE", 9, 5),
    ("THIN_PRISM_FISHEYE", 10, 12),
    ("RAD_TAN_THIN_PRISM_FISHEYE", 11, 16),
];

fn model_by_name(name: &str) -> Option<(&'static str, i32, usize)> {
    MODELS.iter().copied().find(|m| m.0 == name)
}

fn model_by_id(id: i32) -> Option<(&'static str, i32, usize)> {
    MODELS.iter().copied().find(|m| m.1 == id)
}

/// The world-to-camera quaternion (`w x y z`, `w ≥ 0`) of a rotation matrix (rows first).
pub fn rotation_to_quaternion(r: &Mat3) -> [f64; 4] {
    let trace = r[0][0] + r[1][1] + r[2][2];
    let q = if trace > 0.0 {
        let s = 2.0 * (trace + 1.0).sqrt();
        [
            s / 4.0,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt();
        [
            (r[2][1] - r[1][2]) / s,
            s / 4.0,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt();
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            s / 4.0,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt();
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            s / 4.0,
        ]
    };
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / norm)
}

/// The rotation matrix (rows first) of a unit Hamilton quaternion `w x y z`.
pub fn quaternion_to_rotation(q: &[f64; 4]) -> Mat3 {
    let [w, x, y, z] = *q;
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
        .to_rotation_matrix();
    std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]))
}

fn join(values: impl IntoIterator<Item = String>) -> String {
    values.into_iter().collect::<Vec<_>>().join(" ")
}

/// The model as COLMAP's text files: `cameras.txt`, `images.txt`, `points3D.txt`. Numbers are
/// written in their shortest exact form, so reading them back gives the same model.
pub fn write_text(model: &Model) -> Vec<(String, Vec<u8>)> {
    let mut cameras = String::from(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    );
    cameras += &format!("# Number of cameras: {}\n", model.cameras.len());
    for c in &model.cameras {
        let params = join(c.params.iter().map(|p| p.to_string()));
        cameras += &format!("{} {} {} {} {params}\n", c.id, c.model, c.width, c.height);
    }
    let mut images = String::from(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    images += &format!("# Number of images: {}\n", model.images.len());
    for i in &model.images {
        let pose = join(i.qvec.iter().chain(&i.tvec).map(|v| v.to_string()));
        images += &format!("{} {pose} {} {}\n", i.id, i.camera_id, i.name);
        let points = join(
            i.points2d
                .iter()
                .map(|([x, y], id)| format!("{x} {y} {id}")),
        );
        images += &points;
        images += "\n";
    }
    let mut points = String::from(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    points += &format!("# Number of points: {}\n", model.points.len());
    for p in &model.points {
        let [x, y, z] = p.xyz;
        let [r, g, b] = p.rgb;
        let track = join(p.track.iter().map(|(i, k)| format!("{i} {k}")));
        points += &format!("{} {x} {y} {z} {r} {g} {b} {} {track}\n", p.id, p.error);
    }
    vec![
        ("cameras.txt".into(), cameras.into_bytes()),
        ("images.txt".into(), images.into_bytes()),
        ("points3D.txt".into(), points.into_bytes()),
    ]
}

/// The model as COLMAP's binary files: `cameras.bin`, `images.bin`, `points3D.bin`.
///
/// Panics on a camera model name COLMAP does not have (the writers name them as constants).
pub fn write_binary(model: &Model) -> Vec<(String, Vec<u8>)> {
    let mut cameras = (model.cameras.len() as u64).to_le_bytes().to_vec();
    for c in &model.cameras {
        let (_, id, _) = model_by_name(&c.model)
            .unwrap_or_else(|| panic!("{:?} is not a COLMAP camera model", c.model));
        cameras.extend(c.id.to_le_bytes());
        cameras.extend(id.to_le_bytes());
        cameras.extend(c.width.to_le_bytes());
        cameras.extend(c.height.to_le_bytes());
        c.params
            .iter()
            .for_each(|p| cameras.extend(p.to_le_bytes()));
    }
    let mut images = (model.images.len() as u64).to_le_bytes().to_vec();
    for i in &model.images {
        images.extend(i.id.to_le_bytes());
        i.qvec
            .iter()
            .chain(&i.tvec)
            .for_each(|v| images.extend(v.to_le_bytes()));
        images.extend(i.camera_id.to_le_bytes());
        images.extend(i.name.as_bytes());
        images.push(0);
        images.extend((i.points2d.len() as u64).to_le_bytes());
        for ([x, y], id) in &i.points2d {
            images.extend(x.to_le_bytes());
            images.extend(y.to_le_bytes());
            images.extend(id.to_le_bytes());
        }
    }
    let mut points = (model.points.len() as u64).to_le_bytes().to_vec();
    for p in &model.points {
        points.extend(p.id.to_le_bytes());
        p.xyz.iter().for_each(|v| points.extend(v.to_le_bytes()));
        points.extend(p.rgb);
        points.extend(p.error.to_le_bytes());
        points.extend((p.track.len() as u64).to_le_bytes());
        for (image, index) in &p.track {
            points.extend(image.to_le_bytes());
            points.extend(index.to_le_bytes());
        }
    }
    vec![
        ("cameras.bin".into(), cameras),
        ("images.bin".into(), images),
        ("points3D.bin".into(), points),
    ]
}

/// The capture's root for a model in `dir` (`x/sparse/0/` → `x/`, `x/sparse/` → `x/`; a model
/// anywhere else is its own root).
pub fn capture_root(dir: &str) -> String {
    let trimmed = dir.strip_suffix('/').unwrap_or(dir);
    let (parent, last) = match trimmed.rfind('/') {
        Some(i) => (&trimmed[..=i], &trimmed[i + 1..]),
        None => ("", trimmed),
    };
    if last == "sparse" {
        return parent.to_string();
    }
    if !last.is_empty() && last.bytes().all(|b| b.is_ascii_digit()) {
        let p = parent.strip_suffix('/').unwrap_or(parent);
        let (grand, name) = match p.rfind('/') {
            Some(i) => (&p[..=i], &p[i + 1..]),
            None => ("", p),
        };
        if name == "sparse" {
            return grand.to_string();
        }
    }
    dir.to_string()
}

/// Where in which file: builds the messages of one model file.
struct Place<'a> {
    source: &'a str,
    file: String,
}

impl Place<'_> {
    fn err(&self, at: impl Display, reason: impl Into<String>) -> SceneError {
        SceneError::invalid(self.source, format!("{}: {at}", self.file), None, reason)
    }
}

fn number<T: FromStr>(token: Option<&str>, what: &str) -> Result<T, String> {
    let token = token.ok_or_else(|| format!("{what} is missing"))?;
    token
        .parse()
        .map_err(|_| format!("{what} {token:?} is not a number of the right kind"))
}

/// Lines that hold data (not comments, not blank), with their 1-based numbers.
fn data_lines(place: &Place, bytes: &[u8]) -> Result<Vec<(usize, String)>, SceneError> {
    let text =
        std::str::from_utf8(bytes).map_err(|e| place.err("text", format!("not UTF-8: {e}")))?;
    Ok(text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim().to_string()))
        .filter(|(_, l)| !l.starts_with('#'))
        .collect())
}

fn parse_camera_line(line: &str) -> Result<ModelCamera, String> {
    let mut t = line.split_whitespace();
    let id = number(t.next(), "CAMERA_ID")?;
    let model = t.next().ok_or("MODEL is missing")?.to_string();
    let width = number(t.next(), "WIDTH")?;
    let height = number(t.next(), "HEIGHT")?;
    let params = t
        .map(|p| number(Some(p), "a parameter"))
        .collect::<Result<Vec<f64>, _>>()?;
    Ok(ModelCamera {
        id,
        model,
        width,
        height,
        params,
    })
}

fn parse_image_lines(header: &str, points: &str) -> Result<ModelImage, String> {
    let mut t = header.split_whitespace();
    let id = number(t.next(), "IMAGE_ID")?;
    let mut pose = [0.0; 7];
    for (v, what) in pose
        .iter_mut()
        .zip(["QW", "QX", "QY", "QZ", "TX", "TY", "TZ"])
    {
        *v = number(t.next(), what)?;
    }
    let camera_id = number(t.next(), "CAMERA_ID")?;
    let name = t.collect::<Vec<_>>().join(" ");
    if name.is_empty() {
        return Err("NAME is missing".into());
    }
    let tokens: Vec<&str> = points.split_whitespace().collect();
    if tokens.len() % 3 != 0 {
        return Err(format!(
            "the points line has {} values, not triples (X, Y, POINT3D_ID)",
            tokens.len()
        ));
    }
    let points2d = tokens
        .chunks(3)
        .map(|c| {
            let x = number(Some(c[0]), "X")?;
            let y = number(Some(c[1]), "Y")?;
            Ok(([x, y], number(Some(c[2]), "POINT3D_ID")?))
        })
        .collect::<Result<_, String>>()?;
    let [qw, qx, qy, qz, tx, ty, tz] = pose;
    Ok(ModelImage {
        id,
        qvec: [qw, qx, qy, qz],
        tvec: [tx, ty, tz],
        camera_id,
        name,
        points2d,
    })
}

fn parse_point_line(line: &str) -> Result<ModelPoint, String> {
    let mut t = line.split_whitespace();
    let id = number(t.next(), "POINT3D_ID")?;
    let xyz = [
        number(t.next(), "X")?,
        number(t.next(), "Y")?,
        number(t.next(), "Z")?,
    ];
    let rgb = [
        number(t.next(), "R")?,
        number(t.next(), "G")?,
        number(t.next(), "B")?,
    ];
    let error = number(t.next(), "ERROR")?;
    let rest: Vec<&str> = t.collect();
    if rest.len() % 2 != 0 {
        return Err("the track is not pairs (IMAGE_ID, POINT2D_IDX)".into());
    }
    let track = rest
        .chunks(2)
        .map(|c| {
            Ok((
                number(Some(c[0]), "IMAGE_ID")?,
                number(Some(c[1]), "POINT2D_IDX")?,
            ))
        })
        .collect::<Result<_, String>>()?;
    Ok(ModelPoint {
        id,
        xyz,
        rgb,
        error,
        track,
    })
}

/// The text model in `dir` (`points3D.txt` may be absent).
fn read_text_model(source: &str, files: &Files, dir: &str) -> Result<Model, SceneError> {
    let mut model = Model::default();
    let place = |name: &str| Place {
        source,
        file: format!("{dir}{name}"),
    };
    let (cameras, images, points) = (
        place("cameras.txt"),
        place("images.txt"),
        place("points3D.txt"),
    );
    let bytes = files
        .get(&cameras.file)
        .ok_or_else(|| cameras.err("file", "missing beside images.txt"))?;
    for (n, line) in data_lines(&cameras, bytes)? {
        if !line.is_empty() {
            model
                .cameras
                .push(parse_camera_line(&line).map_err(|e| cameras.err(format!("line {n}"), e))?);
        }
    }
    let lines = data_lines(&images, &files[&images.file])?;
    let mut i = 0;
    while i < lines.len() {
        let (n, header) = &lines[i];
        if header.is_empty() {
            i += 1;
            continue;
        }
        let points_line = lines.get(i + 1).map(|(_, l)| l.as_str()).unwrap_or("");
        let image = parse_image_lines(header, points_line)
            .map_err(|e| images.err(format!("line {n}"), e))?;
        model.images.push(image);
        i += 2;
    }
    if let Some(bytes) = files.get(&points.file) {
        for (n, line) in data_lines(&points, bytes)? {
            if !line.is_empty() {
                model
                    .points
                    .push(parse_point_line(&line).map_err(|e| points.err(format!("line {n}"), e))?);
            }
        }
    }
    Ok(model)
}

/// A little-endian reader of one binary model file.
struct Bin<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Bin<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| format!("the file ends at byte {} (truncated)", self.data.len()))?;
        let bytes = &self.data[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn name(&mut self) -> Result<String, String> {
        let rest = &self.data[self.pos..];
        let len = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or("a NAME has no terminating NUL")?;
        let name = std::str::from_utf8(&rest[..len]).map_err(|_| "a NAME is not UTF-8")?;
        self.pos += len + 1;
        Ok(name.to_string())
    }
}

fn binary_cameras(bin: &mut Bin) -> Result<Vec<ModelCamera>, String> {
    let count = bin.u64()?;
    let mut cameras = Vec::new();
    for k in 0..count {
        let id = bin.u32()?;
        let model_id = bin.u32()? as i32;
        let (model, _, n) = model_by_id(model_id).ok_or_else(|| {
            format!("camera {k}: model id {model_id} is not a COLMAP camera model")
        })?;
        let (width, height) = (bin.u64()?, bin.u64()?);
        let params = (0..n).map(|_| bin.f64()).collect::<Result<_, _>>()?;
        cameras.push(ModelCamera {
            id,
            model: model.into(),
            width,
            height,
            params,
        });
    }
    Ok(cameras)
}

fn binary_images(bin: &mut Bin) -> Result<Vec<ModelImage>, String> {
    let count = bin.u64()?;
    let mut images = Vec::new();
    for _ in 0..count {
        let id = bin.u32()?;
        let qvec = [bin.f64()?, bin.f64()?, bin.f64()?, bin.f64()?];
        let tvec = [bin.f64()?, bin.f64()?, bin.f64()?];
        let camera_id = bin.u32()?;
        let name = bin.name()?;
        let n = bin.u64()?;
        let mut points2d = Vec::new();
        for _ in 0..n {
            let xy = [bin.f64()?, bin.f64()?];
            points2d.push((xy, bin.u64()? as i64));
        }
        images.push(ModelImage {
            id,
            qvec,
            tvec,
            camera_id,
            name,
            points2d,
        });
    }
    Ok(images)
}

fn binary_points(bin: &mut Bin) -> Result<Vec<ModelPoint>, String> {
    let count = bin.u64()?;
    let mut points = Vec::new();
    for _ in 0..count {
        let id = bin.u64()?;
        let xyz = [bin.f64()?, bin.f64()?, bin.f64()?];
        let rgb: [u8; 3] = bin.take(3)?.try_into().unwrap();
        let error = bin.f64()?;
        let n = bin.u64()?;
        let mut track = Vec::new();
        for _ in 0..n {
            track.push((bin.u32()?, bin.u32()?));
        }
        points.push(ModelPoint {
            id,
            xyz,
            rgb,
            error,
            track,
        });
    }
    Ok(points)
}

/// The binary model in `dir` (`points3D.bin` may be absent).
fn read_binary_model(source: &str, files: &Files, dir: &str) -> Result<Model, SceneError> {
    fn parse<T>(
        source: &str,
        files: &Files,
        file: String,
        required: bool,
        f: fn(&mut Bin) -> Result<Vec<T>, String>,
    ) -> Result<Vec<T>, SceneError> {
        let place = Place { source, file };
        let Some(data) = files.get(&place.file) else {
            return match required {
                true => Err(place.err("file", "missing beside images.bin")),
                false => Ok(Vec::new()),
            };
        };
        let mut bin = Bin { data, pos: 0 };
        let items = f(&mut bin).map_err(|e| place.err(format!("byte {}", bin.pos), e))?;
        if bin.pos != data.len() {
            let extra = data.len() - bin.pos;
            return Err(place.err(
                format!("byte {}", bin.pos),
                format!("{extra} bytes after the last record"),
            ));
        }
        Ok(items)
    }
    Ok(Model {
        cameras: parse(
            source,
            files,
            format!("{dir}cameras.bin"),
            true,
            binary_cameras,
        )?,
        images: parse(
            source,
            files,
            format!("{dir}images.bin"),
            true,
            binary_images,
        )?,
        points: parse(
            source,
            files,
            format!("{dir}points3D.bin"),
            false,
            binary_points,
        )?,
    })
}

/// Our camera of a COLMAP one; models with terms we cannot represent are refused by name.
fn camera_of(c: &ModelCamera) -> Result<Camera, String> {
    let Some((name, _, n)) = model_by_name(&c.model) else {
        return Err(format!("{:?} is not a COLMAP camera model", c.model));
    };
    if c.params.len() != n {
        return Err(format!(
            "{name} has {n} parameters, this camera {}",
            c.params.len()
        ));
    }
    let p = &c.params;
    let (fx, fy, cx, cy, distortion) = match name {
        "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], Distortion::None),
        "PINHOLE" => (p[0], p[1], p[2], p[3], Distortion::None),
        "SIMPLE_RADIAL" => (
            p[0],
            p[0],
            p[1],
            p[2],
            Distortion::Radial { k1: p[3], k2: 0.0 },
        ),
        "RADIAL" => (
            p[0],
            p[0],
            p[1],
            p[2],
            Distortion::Radial { k1: p[3], k2: p[4] },
        ),
        "OPENCV" => {
            let d = Distortion::OpenCv {
                k1: p[4],
                k2: p[5],
                k3: 0.0,
                p1: p[6],
                p2: p[7],
            };
            (p[0], p[1], p[2], p[3], d)
        }
        "OPENCV_FISHEYE" => {
            let d = Distortion::Fisheye {
                k1: p[4],
                k2: p[5],
                k3: p[6],
                k4: p[7],
            };
            (p[0], p[1], p[2], p[3], d)
        }
        "FULL_OPENCV" if p[9..12].iter().all(|&k| k == 0.0) => {
            let d = Distortion::OpenCv {
                k1: p[4],
                k2: p[5],
                k3: p[8],
                p1: p[6],
                p2: p[7],
            };
            (p[0], p[1], p[2], p[3], d)
        }
        "FULL_OPENCV" => {
            return Err(format!(
                "FULL_OPENCV with rational terms k4 k5 k6 = {:?} is not supported (only zero)",
                &p[9..12]
            ))
        }
        other => {
            return Err(format!(
                "camera model {other} is not supported (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, \
                 RADIAL, OPENCV, OPENCV_FISHEYE and FULL_OPENCV without k4 k5 k6 are)"
            ))
        }
    };
    let size =
        |v: u64, what: &str| u32::try_from(v).map_err(|_| format!("{what} {v} is too large"));
    let camera = Camera {
        width: size(c.width, "WIDTH")?,
        height: size(c.height, "HEIGHT")?,
        fx,
        fy,
        cx,
        cy,
        distortion,
    };
    camera.check()?;
    Ok(camera)
}

/// Model folders whose capture root is `root`, in natural order, each with whether it is read
/// as binary (a folder holding both is read as binary).
fn model_dirs(files: &Files, root: &str) -> Vec<(String, bool)> {
    let mut dirs: BTreeMap<String, bool> = BTreeMap::new();
    for name in files.keys() {
        let (dir, base) = match name.rfind('/') {
            Some(i) => (&name[..=i], &name[i + 1..]),
            None => ("", name.as_str()),
        };
        if matches!(base, "images.txt" | "images.bin") && capture_root(dir) == root {
            *dirs.entry(dir.to_string()).or_default() |= base == "images.bin";
        }
    }
    let mut dirs: Vec<_> = dirs.into_iter().collect();
    dirs.sort_by(|a, b| natural_cmp(&a.0, &b.0));
    dirs
}

/// Reads the COLMAP model of the capture rooted at `root` (images in `ROOT/images/`); of
/// several (`sparse/0`, `sparse/1`, …) the one with the most registered images.
pub fn read(source: &str, files: &Files, root: &str) -> Result<Capture, SceneError> {
    let dirs = model_dirs(files, root);
    let mut models = Vec::new();
    for (dir, binary) in dirs {
        let model = match binary {
            true => read_binary_model(source, files, &dir)?,
            false => read_text_model(source, files, &dir)?,
        };
        models.push((dir, binary, model));
    }
    let Some(best) = models
        .iter()
        .enumerate()
        .max_by(|a, b| {
            a.1 .2
                .images
                .len()
                .cmp(&b.1 .2.images.len())
                .then(b.0.cmp(&a.0))
        })
        .map(|(i, _)| i)
    else {
        return Err(SceneError::invalid(
            source,
            format!("{root}sparse"),
            None,
            "no COLMAP model found",
        ));
    };
    let (dir, binary, model) = &models[best];
    let shown = dir.strip_prefix(root).unwrap_or(dir).trim_end_matches('/');
    let shown = if shown.is_empty() {
        "the capture's folder"
    } else {
        shown
    };
    let mut notes = Vec::new();
    if models.len() > 1 {
        notes.push(format!(
            "took {shown}: {} images, the largest of {} models",
            model.images.len(),
            models.len()
        ));
    }
    if *binary && files.contains_key(&format!("{dir}images.txt")) {
        notes.push(format!(
            "read the binary model in {shown}; the text files beside it were ignored"
        ));
    }
    let mut capture = to_capture(source, files, root, dir, *binary, model)?;
    capture.notes = notes;
    Ok(capture)
}

fn to_capture(
    source: &str,
    files: &Files,
    root: &str,
    dir: &str,
    binary: bool,
    model: &Model,
) -> Result<Capture, SceneError> {
    let ext = if binary { "bin" } else { "txt" };
    let place = |name: &str| Place {
        source,
        file: format!("{dir}{name}.{ext}"),
    };
    let (camera_place, image_place, point_place) =
        (place("cameras"), place("images"), place("points3D"));
    let mut cameras = BTreeMap::new();
    for c in &model.cameras {
        let at = format!("camera {}", c.id);
        let camera = camera_of(c).map_err(|e| camera_place.err(&at, e))?;
        if cameras.insert(c.id, camera).is_some() {
            return Err(camera_place.err(&at, "the camera id appears twice"));
        }
    }
    let mut order: Vec<&ModelImage> = model.images.iter().collect();
    order.sort_by(|a, b| natural_cmp(&a.name, &b.name));
    let mut frame_of_id = BTreeMap::new();
    let mut names = BTreeSet::new();
    let mut frames = Vec::new();
    for image in order {
        let at = format!("image {} ({})", image.id, image.name);
        if frame_of_id.insert(image.id, frames.len()).is_some() {
            return Err(image_place.err(&at, "the image id appears twice"));
        }
        if !names.insert(image.name.as_str()) {
            return Err(image_place.err(&at, "the image name appears twice"));
        }
        frames.push(frame_of(&image_place, files, root, image, &cameras, ext)?);
    }
    let mut points = Vec::new();
    for p in &model.points {
        let at = format!("point {}", p.id);
        if p.xyz.iter().any(|v| !v.is_finite()) {
            return Err(point_place.err(&at, format!("position {:?} is not finite", p.xyz)));
        }
        let mut seen_by = BTreeSet::new();
        for (image, _) in &p.track {
            let frame = frame_of_id.get(image).ok_or_else(|| {
                point_place.err(
                    &at,
                    format!("its track names image {image}, which is not in images.{ext}"),
                )
            })?;
            seen_by.insert(*frame);
        }
        points.push(Point {
            position: p.xyz,
            seen_by: seen_by.into_iter().collect(),
        });
    }
    Ok(Capture {
        layout: Layout::Colmap,
        source: source.to_string(),
        frames,
        points,
        default_meters_per_unit: None,
        known_up: None,
        camera_height: None,
        notes: Vec::new(),
    })
}

fn frame_of(
    place: &Place,
    files: &Files,
    root: &str,
    image: &ModelImage,
    cameras: &BTreeMap<u32, Camera>,
    ext: &str,
) -> Result<Frame, SceneError> {
    let at = format!("image {} ({})", image.id, image.name);
    let camera = cameras.get(&image.camera_id).ok_or_else(|| {
        place.err(
            &at,
            format!("camera {} is not in cameras.{ext}", image.camera_id),
        )
    })?;
    let q = image.qvec;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        let reason = format!("quaternion {q:?} is not a unit quaternion (norm {norm:.4})");
        return Err(place.err(format!("{at}: QW QX QY QZ"), reason));
    }
    if image.tvec.iter().any(|v| !v.is_finite()) {
        return Err(place.err(
            format!("{at}: TX TY TZ"),
            format!("{:?} is not finite", image.tvec),
        ));
    }
    let rotation = transpose(&quaternion_to_rotation(&q.map(|v| v / norm)));
    check_rotation(&rotation).map_err(|e| place.err(format!("{at}: QW QX QY QZ"), e))?;
    let centre = mul_vec(&rotation, &image.tvec).map(|v| -v);
    let path = resolve(&format!("{root}images/"), &image.name).map_err(|e| place.err(&at, e))?;
    check_camera_and_image(files, &path, camera).map_err(|e| place.err(&at, e))?;
    Ok(Frame {
        image: path,
        label: image.name.clone(),
        camera: *camera,
        rotation,
        centre,
        depth: None,
    })
}

#[cfg(test)]
mod tests {
    use super::super::common::tests::{close, png};
    use super::super::common::{from_columns, mul_vec};
    use super::*;

    /// Camera looking along world +x, right = −y, down = −z.
    const LOOK_X: Mat3 = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];

    fn image(id: u32, name: &str, c2w: Mat3, centre: [f64; 3]) -> ModelImage {
        let w2c = transpose(&c2w);
        let t = mul_vec(&w2c, &centre).map(|v| -v);
        ModelImage {
            id,
            qvec: rotation_to_quaternion(&w2c),
            tvec: t,
            camera_id: 1,
            name: name.into(),
            points2d: vec![([1.5, 2.5], 7), ([3.0, 1.0], -1)],
        }
    }

    fn model() -> Model {
        let turned = from_columns([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]);
        Model {
            cameras: vec![ModelCamera {
                id: 1,
                model: "SIMPLE_RADIAL".into(),
                width: 8,
                height: 6,
                params: vec![5.0, 4.0, 3.0, 0.01],
            }],
            images: vec![
                image(5, "frame_10.png", LOOK_X, [1.0, 2.0, 3.0]),
                image(3, "frame_9.png", turned, [0.5, 0.0, -1.0]),
                image(9, "frame_2.png", LOOK_X, [0.0, 0.0, 0.0]),
            ],
            points: vec![ModelPoint {
                id: 7,
                xyz: [4.0, 2.0, 1.0],
                rgb: [10, 20, 30],
                error: 0.5,
                track: vec![(5, 0), (9, 0)],
            }],
        }
    }

    fn files_of(model: &Model, dir: &str, binary: bool) -> Files {
        let mut files = Files::new();
        let written = if binary {
            write_binary(model)
        } else {
            write_text(model)
        };
        for (name, bytes) in written {
            files.insert(format!("{dir}{name}"), bytes);
        }
        for i in &model.images {
            files.insert(format!("cap/images/{}", i.name), png(8, 6));
        }
        files
    }

    fn refused(model: &Model, binary: bool) -> String {
        let files = files_of(model, "cap/sparse/0/", binary);
        read("t.zip", &files, "cap/").unwrap_err().to_string()
    }

    #[test]
    fn text_and_binary_read_the_same_capture() {
        let model = model();
        let text = read("t.zip", &files_of(&model, "cap/sparse/0/", false), "cap/").unwrap();
        let binary = read("t.zip", &files_of(&model, "cap/sparse/0/", true), "cap/").unwrap();
        assert_eq!(text.frames, binary.frames);
        assert_eq!(text.points, binary.points);
        let labels: Vec<_> = text.frames.iter().map(|f| f.label.as_str()).collect();
        assert_eq!(labels, ["frame_2.png", "frame_9.png", "frame_10.png"]);
        let f = &text.frames[2];
        assert_eq!(f.image, "cap/images/frame_10.png");
        assert!(close(&f.centre, &[1.0, 2.0, 3.0]), "{:?}", f.centre);
        let column = |j: usize| [f.rotation[0][j], f.rotation[1][j], f.rotation[2][j]];
        assert!(close(&column(2), &[1.0, 0.0, 0.0]));
        assert!(close(&column(0), &[0.0, -1.0, 0.0]));
        assert_eq!(
            f.camera.distortion,
            Distortion::Radial { k1: 0.01, k2: 0.0 }
        );
        assert_eq!((f.camera.fx, f.camera.cx, f.camera.cy), (5.0, 4.0, 3.0));
        assert_eq!(text.points[0].seen_by, vec![0, 2]);
        assert_eq!(text.default_meters_per_unit, None);
        assert!(text.notes.is_empty());
    }

    #[test]
    fn the_text_writer_round_trips_exactly() {
        let model = model();
        let files = files_of(&model, "m/", false);
        let read_back = read_text_model("t", &files, "m/").unwrap();
        assert_eq!(read_back, model);
        let files = files_of(&model, "m/", true);
        assert_eq!(read_binary_model("t", &files, "m/").unwrap(), model);
    }

    #[test]
    fn quaternions_round_trip() {
        let rotations = [
            LOOK_X,
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
            quaternion_to_rotation(&[0.3, -0.5, 0.7, 0.2].map(|v| v / 0.9327379053088815)),
        ];
        for r in rotations {
            let q = rotation_to_quaternion(&r);
            assert!(q[0] >= 0.0);
            let back = quaternion_to_rotation(&q);
            assert!(
                close(back.as_flattened(), r.as_flattened()),
                "{r:?} → {q:?} → {back:?}"
            );
        }
    }

    #[test]
    fn capture_roots() {
        assert_eq!(capture_root("x/sparse/0/"), "x/");
        assert_eq!(capture_root("x/sparse/12/"), "x/");
        assert_eq!(capture_root("sparse/0/"), "");
        assert_eq!(capture_root("x/sparse/"), "x/");
        assert_eq!(capture_root("x/model/"), "x/model/");
        assert_eq!(capture_root(""), "");
    }

    #[test]
    fn of_several_models_the_largest_is_taken() {
        let big = model();
        let mut small = model();
        small.images.truncate(1);
        small.points.clear();
        let mut files = files_of(&small, "cap/sparse/0/", true);
        files.extend(files_of(&big, "cap/sparse/1/", false));
        assert_eq!(
            super::super::detect(&files),
            Some((Layout::Colmap, "cap/".into()))
        );
        let capture = read("t.zip", &files, "cap/").unwrap();
        assert_eq!(capture.frames.len(), 3);
        assert_eq!(
            capture.notes,
            ["took sparse/1: 3 images, the largest of 2 models"]
        );
    }

    #[test]
    fn points_may_be_absent() {
        let mut files = files_of(&model(), "cap/", true);
        files.remove("cap/points3D.bin");
        let capture = read("t.zip", &files, "cap/").unwrap();
        assert!(capture.points.is_empty());
        assert_eq!(capture.frames.len(), 3);
    }

    #[test]
    fn unknown_cameras_and_models_are_refused() {
        let mut m = model();
        m.images[1].camera_id = 4;
        let e = refused(&m, false);
        assert!(
            e.contains("images.txt: image 3 (frame_9.png): camera 4 is not in cameras.txt"),
            "{e}"
        );
        for (name, params) in [("FOV", 5), ("THIN_PRISM_FISHEYE", 12)] {
            let mut m = model();
            m.cameras[0].model = name.into();
            m.cameras[0].params = vec![5.0, 5.0, 4.0, 3.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            m.cameras[0].params.truncate(params);
            for binary in [false, true] {
                let e = refused(&m, binary);
                assert!(
                    e.contains(&format!("camera 1: camera model {name} is not supported")),
                    "{e}"
                );
            }
        }
        let mut m = model();
        m.cameras[0].model = "FULL_OPENCV".into();
        m.cameras[0].params = vec![5.0, 5.0, 4.0, 3.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0];
        assert!(refused(&m, true).contains("rational terms"));
        m.cameras[0].params[9] = 0.0;
        let files = files_of(&m, "cap/sparse/0/", true);
        let capture = read("t", &files, "cap/").unwrap();
        let d = Distortion::OpenCv {
            k1: 0.1,
            k2: 0.0,
            k3: 0.0,
            p1: 0.0,
            p2: 0.0,
        };
        assert_eq!(capture.frames[0].camera.distortion, d);
    }

    #[test]
    fn bad_intrinsics_are_refused() {
        let mut m = model();
        m.cameras[0].params = vec![-5.0, 4.0, 3.0, 0.0];
        assert!(refused(&m, false)
            .contains("cameras.txt: camera 1: focal length fx = -5 is not positive"));
        m.cameras[0].params = vec![5.0, 40.0, 3.0, 0.0];
        assert!(refused(&m, false).contains("principal point (40, 3) lies outside the 8x6 image"));
        m.cameras[0].params = vec![5.0, 4.0, 3.0];
        assert!(refused(&m, false).contains("SIMPLE_RADIAL has 4 parameters, this camera 3"));
        m.cameras[0].params = vec![5.0, 4.0, 3.0, f64::NAN];
        assert!(refused(&m, true).contains("not all finite"));
        let mut m = model();
        m.cameras[0].width = 9;
        let e = refused(&m, true);
        assert!(
            e.contains(
                "image 9 (frame_2.png): image cap/images/frame_2.png is 8x6, its camera says 9x6"
            ),
            "{e}"
        );
    }

    #[test]
    fn bad_images_and_poses_are_refused() {
        let mut files = files_of(&model(), "cap/sparse/0/", false);
        files.remove("cap/images/frame_9.png");
        let e = read("t", &files, "cap/").unwrap_err().to_string();
        assert!(
            e.contains("image 3 (frame_9.png): image cap/images/frame_9.png is not in the capture"),
            "{e}"
        );
        files.insert("cap/images/frame_9.png".into(), b"garbage".to_vec());
        let e = read("t", &files, "cap/").unwrap_err().to_string();
        assert!(e.contains("frame_9.png is unreadable"), "{e}");
        let mut m = model();
        m.images[0].qvec = [0.5, 0.0, 0.0, 0.0];
        assert!(refused(&m, true).contains("image 5 (frame_10.png): QW QX QY QZ: quaternion"));
        let mut m = model();
        m.images[0].tvec[1] = f64::INFINITY;
        assert!(refused(&m, true).contains("image 5 (frame_10.png): TX TY TZ"));
        let mut m = model();
        m.images[0].name = "frame_9.png".into();
        assert!(refused(&m, false).contains("the image name appears twice"));
        let mut m = model();
        m.points[0].track.push((77, 0));
        assert!(refused(&m, false).contains("points3D.txt: point 7: its track names image 77"));
    }

    #[test]
    fn malformed_files_name_the_line_or_byte() {
        let mut files = files_of(&model(), "cap/sparse/0/", false);
        let text = String::from_utf8(files["cap/sparse/0/images.txt"].clone()).unwrap();
        let text = text.replacen(" 1 frame_10.png", " x frame_10.png", 1);
        files.insert("cap/sparse/0/images.txt".into(), text.into_bytes());
        let e = read("t", &files, "cap/").unwrap_err().to_string();
        assert!(e.contains("images.txt: line 5: CAMERA_ID \"x\""), "{e}");
        let mut files = files_of(&model(), "cap/sparse/0/", true);
        files
            .get_mut("cap/sparse/0/images.bin")
            .unwrap()
            .truncate(50);
        let e = read("t", &files, "cap/").unwrap_err().to_string();
        assert!(
            e.contains("images.bin: byte") && e.contains("truncated"),
            "{e}"
        );
        files.remove("cap/sparse/0/cameras.bin");
        let e = read("t", &files, "cap/").unwrap_err().to_string();
        assert!(e.contains("cameras.bin: file: missing"), "{e}");
    }
}

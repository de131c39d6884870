//! Rendering a walk and writing it in the capture layouts.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use rand::Rng;
use serde::Serialize;
use serde_json::json;
use thiserror::Error;

use super::geometry::{
    camera_axes, centre, colmap_world_to_camera, nerfstudio_camera_to_world,
    opencv_camera_to_world, to_nerfstudio, Similarity,
};
use super::{plan_walk, stream, Walk, WalkFrame, WalkOptions};
use crate::scene::capture::colmap::{self, Model, ModelCamera, ModelImage, ModelPoint};
use crate::scene::capture::{Camera, Files, Vec3};
use crate::scene::render::{CameraPose, Plan, RenderError, Renderer, EYE, PITCH_DEGREES};
use crate::scene::GRID_SIZE;

/// Points of COLMAP's `points3D` sampled from each frame's depth.
pub const POINTS_PER_FRAME: usize = 200;
const GAUGE_STREAM: u64 = 2;
const FRAME_STREAMS: u64 = 1 << 32;

#[derive(Debug, Error)]
pub enum WalkError {
    #[error(transparent)]
    Render(#[from] RenderError),

    #[error("{path}: {reason}")]
    Io { path: String, reason: String },
}

fn io_error(path: &Path, error: impl std::fmt::Display) -> WalkError {
    WalkError::Io {
        path: path.display().to_string(),
        reason: error.to_string(),
    }
}

/// Which layouts to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WalkFormats {
    pub nerfstudio: bool,
    pub colmap: bool,
    pub odometry: bool,
    /// COLMAP's model as `.bin` instead of `.txt`.
    pub colmap_binary: bool,
}

impl WalkFormats {
    pub const ALL: WalkFormats = WalkFormats {
        nerfstudio: true,
        colmap: true,
        odometry: true,
        colmap_binary: false,
    };

    fn names(&self) -> Vec<&'static str> {
        [
            (self.nerfstudio, "nerfstudio"),
            (self.colmap, "colmap"),
            (self.odometry, "odometry"),
        ]
        .into_iter()
        .filter_map(|(on, name)| on.then_some(name))
        .collect()
    }
}

/// COLMAP's gauge as `walk.json` records it.
#[derive(Debug, Clone, Serialize)]
pub struct Gauge {
    #[serde(flatten)]
    pub similarity: Similarity,
    /// What a user passes as `--meters-per-unit`: 1 / scale.
    pub meters_per_unit: f64,
    pub maps: &'static str,
}

/// The ground truth of a written walk: `walk.json`.
#[derive(Debug, Clone, Serialize)]
pub struct WalkSummary {
    pub layout: String,
    pub seed: u64,
    pub palette_seed: u64,
    pub width: u32,
    pub height: u32,
    pub fov_degrees: f32,
    pub yaw_step_degrees: f64,
    pub grid_size: f32,
    pub eye_height: f32,
    pub pitch_degrees: f32,
    pub plan: String,
    pub formats: Vec<&'static str>,
    pub nerfstudio_world: &'static str,
    pub colmap: Gauge,
    pub visited: Vec<(usize, usize)>,
    pub skipped: Vec<(usize, usize)>,
    pub walked: Vec<[(usize, usize); 2]>,
    pub frames: usize,
    /// Every frame's kind, cell, rendered and recorded pose, exposure gain and blur.
    pub truth: Vec<WalkFrame>,
}

/// Where rendered files go: concurrently, by relative `/`-separated name.
trait Sink: Sync {
    fn put(&self, name: &str, bytes: Vec<u8>) -> Result<(), WalkError>;
}

impl Sink for Mutex<Files> {
    fn put(&self, name: &str, bytes: Vec<u8>) -> Result<(), WalkError> {
        self.lock()
            .expect("files lock")
            .insert(name.to_string(), bytes);
        Ok(())
    }
}

struct DirSink(PathBuf);

impl Sink for DirSink {
    fn put(&self, name: &str, bytes: Vec<u8>) -> Result<(), WalkError> {
        let path = self.0.join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| io_error(parent, e))?;
        }
        std::fs::write(&path, bytes).map_err(|e| io_error(&path, e))
    }
}

/// Renders a walk of `plan` into files in memory (names as in the written folder).
pub fn render(
    layout: &str,
    plan: &Plan,
    options: &WalkOptions,
    formats: WalkFormats,
) -> Result<(Files, WalkSummary), WalkError> {
    let sink = Mutex::new(Files::new());
    let summary = render_into(layout, plan, options, formats, &sink)?;
    Ok((sink.into_inner().expect("files lock"), summary))
}

/// Renders a walk of `plan` and writes it into the folder `dir` (which must not exist or be
/// empty): into a temporary folder beside it, renamed into place once complete.
pub fn write(
    dir: &Path,
    layout: &str,
    plan: &Plan,
    options: &WalkOptions,
    formats: WalkFormats,
) -> Result<WalkSummary, WalkError> {
    if let Ok(mut entries) = std::fs::read_dir(dir) {
        if entries.next().is_some() {
            return Err(io_error(
                dir,
                "exists and is not empty; remove it or name another",
            ));
        }
    }
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| io_error(&parent, e))?;
    let temp = tempfile::Builder::new()
        .prefix(".walk-")
        .tempdir_in(&parent)
        .map_err(|e| io_error(&parent, e))?;
    let summary = render_into(layout, plan, options, formats, &DirSink(temp.path().into()))?;
    let kept = temp.keep();
    std::fs::rename(&kept, dir).map_err(|e| {
        let _ = std::fs::remove_dir_all(&kept);
        io_error(dir, e)
    })?;
    Ok(summary)
}

fn render_into(
    layout: &str,
    plan: &Plan,
    options: &WalkOptions,
    formats: WalkFormats,
    sink: &dyn Sink,
) -> Result<WalkSummary, WalkError> {
    let renderer = Renderer::new(plan, &options.render)?;
    let walk = plan_walk(plan, options.seed, options.yaw_step_degrees);
    let similarity = Similarity::draw(&mut stream(options.seed, GAUGE_STREAM));
    let camera = Camera::with_fov(
        options.render.width,
        options.render.height,
        f64::from(options.render.fov_degrees),
    );
    let job = FrameJob {
        renderer: &renderer,
        walk: &walk,
        seed: options.seed,
        camera,
        formats,
        sink,
    };
    let samples = job.run_all()?;
    if formats.nerfstudio {
        sink.put(
            "nerfstudio/transforms.json",
            nerfstudio_json(&walk, &camera),
        )?;
    }
    if formats.colmap {
        let model = colmap_model(&walk, &camera, &similarity, samples);
        let files = if formats.colmap_binary {
            colmap::write_binary(&model)
        } else {
            colmap::write_text(&model)
        };
        for (name, bytes) in files {
            sink.put(&format!("colmap/sparse/0/{name}"), bytes)?;
        }
    }
    if formats.odometry {
        sink.put("odometry/poses.csv", odometry_csv(&walk))?;
        sink.put("odometry/camera.json", camera_json(&camera))?;
    }
    let summary = WalkSummary {
        layout: layout.to_string(),
        seed: options.seed,
        palette_seed: options.render.seed,
        width: options.render.width,
        height: options.render.height,
        fov_degrees: options.render.fov_degrees,
        yaw_step_degrees: options.yaw_step_degrees,
        grid_size: GRID_SIZE,
        eye_height: EYE,
        pitch_degrees: PITCH_DEGREES,
        plan: plan.to_string(),
        formats: formats.names(),
        nerfstudio_world: "X = scene x, Y = up (floor at 0), Z = -scene z; metres",
        colmap: Gauge {
            similarity,
            meters_per_unit: 1.0 / similarity.scale,
            maps: "colmap = scale * rotation * nerfstudio_world + shift",
        },
        visited: walk.visited.clone(),
        skipped: walk.skipped.clone(),
        walked: walk.walked.clone(),
        frames: walk.frames.len(),
        truth: walk.frames.clone(),
    };
    let text = serde_json::to_vec_pretty(&summary).expect("walk.json serialises");
    sink.put("walk.json", text)?;
    Ok(summary)
}

/// Frame `i`'s image name.
pub fn frame_name(i: usize) -> String {
    format!("frame_{i:05}.png")
}

/// A point seen in a frame, for COLMAP: position in the nerfstudio world, colour, pixel.
struct Sample {
    position: Vec3,
    rgb: [u8; 3],
    pixel: [f64; 2],
}

struct FrameJob<'a> {
    renderer: &'a Renderer,
    walk: &'a Walk,
    seed: u64,
    camera: Camera,
    formats: WalkFormats,
    sink: &'a dyn Sink,
}

impl FrameJob<'_> {
    /// Renders and writes every frame on all cores, handing frames out one at a time; returns
    /// each frame's COLMAP samples, in frame order.
    fn run_all(&self) -> Result<Vec<Vec<Sample>>, WalkError> {
        let count = self.walk.frames.len();
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(count)
            .max(1);
        let next = AtomicUsize::new(0);
        let failed = std::sync::atomic::AtomicBool::new(false);
        let done: Vec<Result<(usize, Vec<Sample>), WalkError>> = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    scope.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            if i >= count || failed.load(Ordering::Relaxed) {
                                break out;
                            }
                            let result = self.frame(i).map(|s| (i, s));
                            failed.fetch_or(result.is_err(), Ordering::Relaxed);
                            out.push(result);
                        }
                    })
                })
                .collect();
            workers
                .into_iter()
                .flat_map(|w| w.join().expect("walk render worker panicked"))
                .collect()
        });
        let mut samples: Vec<(usize, Vec<Sample>)> = done.into_iter().collect::<Result<_, _>>()?;
        samples.sort_by_key(|(i, _)| *i);
        Ok(samples.into_iter().map(|(_, s)| s).collect())
    }

    /// Renders frame `i` for the layouts asked for and writes its images.
    fn frame(&self, i: usize) -> Result<Vec<Sample>, WalkError> {
        let frame = &self.walk.frames[i];
        let name = frame_name(i);
        let mut samples = Vec::new();
        if self.formats.nerfstudio || self.formats.colmap {
            let (image, depth) = self.renderer.view_at(&frame.rendered);
            if self.formats.colmap {
                samples = self.sample(i, &frame.rendered, &image, &depth);
            }
            let png = encode_rgb(&degrade(image, frame));
            if self.formats.nerfstudio {
                self.sink
                    .put(&format!("nerfstudio/images/{name}"), png.clone())?;
                self.sink.put(
                    &format!("nerfstudio/depth/{name}"),
                    encode_depth(&depth, &self.camera),
                )?;
            }
            if self.formats.colmap {
                self.sink.put(&format!("colmap/images/{name}"), png)?;
            }
        }
        if self.formats.odometry {
            let (rendered, _) = frame.robot();
            let (image, _) = self.renderer.view_at(&rendered);
            let png = encode_rgb(&degrade(image, frame));
            self.sink.put(&format!("odometry/images/{name}"), png)?;
        }
        Ok(samples)
    }

    /// Points on the surfaces frame `i` sees, from its depth, with their pixels; the pixels
    /// are exact for the rendered pose, a little off for the recorded one the model holds.
    fn sample(
        &self,
        i: usize,
        rendered: &CameraPose,
        image: &RgbImage,
        depth: &[f32],
    ) -> Vec<Sample> {
        let mut rng = stream(self.seed, FRAME_STREAMS + i as u64);
        let (w, h) = (image.width(), image.height());
        let [right, up, forward] = camera_axes(rendered);
        let eye = centre(rendered);
        let cam = &self.camera;
        let mut out = Vec::with_capacity(POINTS_PER_FRAME);
        for _ in 0..POINTS_PER_FRAME * 2 {
            if out.len() == POINTS_PER_FRAME {
                break;
            }
            let (u, v) = (rng.gen_range(0..w), rng.gen_range(0..h));
            let t = f64::from(depth[(v * w + u) as usize]);
            if t <= 0.0 {
                continue;
            }
            let pixel = [f64::from(u) + 0.5, f64::from(v) + 0.5];
            let sx = (pixel[0] - cam.cx) / cam.fx;
            let sy = -(pixel[1] - cam.cy) / cam.fy;
            let p: Vec3 =
                std::array::from_fn(|k| eye[k] + t * (forward[k] + up[k] * sy + right[k] * sx));
            out.push(Sample {
                position: to_nerfstudio(p),
                rgb: image.get_pixel(u, v).0,
                pixel,
            });
        }
        out
    }
}

/// The frame's exposure change and motion blur.
fn degrade(mut image: RgbImage, frame: &WalkFrame) -> RgbImage {
    if let Some(gain) = frame.gain {
        for v in image.iter_mut() {
            *v = (f64::from(*v) * gain).round().clamp(0.0, 255.0) as u8;
        }
    }
    if let Some(length) = frame.blur {
        image = blur_horizontal(&image, length);
    }
    image
}

/// A horizontal box blur over `length` pixels (edges clamped).
pub fn blur_horizontal(image: &RgbImage, length: u32) -> RgbImage {
    let (w, h) = image.dimensions();
    let length = length.max(1) as i64;
    let before = (length - 1) / 2;
    let mut out = RgbImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let mut sum = [0u32; 3];
            for k in 0..length {
                let sx = (i64::from(x) - before + k).clamp(0, i64::from(w) - 1) as u32;
                let p = image.get_pixel(sx, y).0;
                for c in 0..3 {
                    sum[c] += u32::from(p[c]);
                }
            }
            let n = length as u32;
            out.put_pixel(x, y, image::Rgb(sum.map(|s| ((s + n / 2) / n) as u8)));
        }
    }
    out
}

fn encode_rgb(image: &RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            ExtendedColorType::Rgb8,
        )
        .expect("PNG encoding to memory");
    out
}

/// z-depth as a 16-bit greyscale PNG in millimetres (0 = none).
pub fn encode_depth(depth: &[f32], camera: &Camera) -> Vec<u8> {
    let bytes: Vec<u8> = depth
        .iter()
        .flat_map(|&d| ((f64::from(d) * 1000.0).round().clamp(0.0, 65535.0) as u16).to_ne_bytes())
        .collect();
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(&bytes, camera.width, camera.height, ExtendedColorType::L16)
        .expect("PNG encoding to memory");
    out
}

fn intrinsics(camera: &Camera) -> serde_json::Map<String, serde_json::Value> {
    let value = json!({
        "fl_x": camera.fx,
        "fl_y": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "w": camera.width,
        "h": camera.height,
    });
    match value {
        serde_json::Value::Object(map) => map,
        _ => unreachable!(),
    }
}

fn camera_json(camera: &Camera) -> Vec<u8> {
    serde_json::to_vec_pretty(&intrinsics(camera)).expect("camera.json serialises")
}

fn nerfstudio_json(walk: &Walk, camera: &Camera) -> Vec<u8> {
    let mut doc = intrinsics(camera);
    doc.insert("camera_model".into(), json!("OPENCV"));
    for k in ["k1", "k2", "p1", "p2"] {
        doc.insert(k.into(), json!(0.0));
    }
    let frames: Vec<_> = walk
        .frames
        .iter()
        .enumerate()
        .map(|(i, frame)| {
            json!({
                "file_path": format!("images/{}", frame_name(i)),
                "depth_file_path": format!("depth/{}", frame_name(i)),
                "transform_matrix": nerfstudio_camera_to_world(&frame.recorded),
            })
        })
        .collect();
    doc.insert("frames".into(), json!(frames));
    serde_json::to_vec_pretty(&doc).expect("transforms.json serialises")
}

/// An angle in (−180, 180].
fn wrap_degrees(a: f64) -> f64 {
    let a = a.rem_euclid(360.0);
    if a > 180.0 {
        a - 360.0
    } else {
        a
    }
}

fn odometry_csv(walk: &Walk) -> Vec<u8> {
    let mut out = String::from("image,x,y,yaw_degrees,height,pitch_degrees\n");
    for (i, frame) in walk.frames.iter().enumerate() {
        let (_, recorded) = frame.robot();
        out.push_str(&format!(
            "images/{},{:.6},{:.6},{:.4},{:.6},{:.4}\n",
            frame_name(i),
            recorded.x,
            recorded.z,
            wrap_degrees(90.0 - recorded.yaw_degrees),
            recorded.height,
            recorded.pitch_degrees,
        ));
    }
    out.into_bytes()
}

/// The COLMAP model: one SIMPLE_RADIAL camera, the recorded poses and the depth samples in
/// the gauge, each point seen by its own frame.
fn colmap_model(
    walk: &Walk,
    camera: &Camera,
    gauge: &Similarity,
    samples: Vec<Vec<Sample>>,
) -> Model {
    let cameras = vec![ModelCamera {
        id: 1,
        model: "SIMPLE_RADIAL".into(),
        width: u64::from(camera.width),
        height: u64::from(camera.height),
        params: vec![camera.fx, camera.cx, camera.cy, 0.0],
    }];
    let mut images = Vec::with_capacity(walk.frames.len());
    let mut points = Vec::new();
    for (i, (frame, samples)) in walk.frames.iter().zip(samples).enumerate() {
        let image_id = i as u32 + 1;
        let (w2c, tvec) = colmap_world_to_camera(&frame.recorded, gauge);
        let c2w = opencv_camera_to_world(&frame.recorded);
        let eye = to_nerfstudio(centre(&frame.recorded));
        let mut points2d = Vec::with_capacity(samples.len());
        for (k, sample) in samples.into_iter().enumerate() {
            let id = points.len() as u64 + 1;
            points2d.push((sample.pixel, id as i64));
            // Reprojection error against the recorded pose, as a bundle adjuster would see it.
            let rel: Vec3 = std::array::from_fn(|a| sample.position[a] - eye[a]);
            let local: Vec3 = std::array::from_fn(|a| (0..3).map(|b| c2w[b][a] * rel[b]).sum());
            let error = camera.project(local).map_or(0.0, |[u, v]| {
                ((u - sample.pixel[0]).powi(2) + (v - sample.pixel[1]).powi(2)).sqrt()
            });
            points.push(ModelPoint {
                id,
                xyz: gauge.apply(sample.position),
                rgb: sample.rgb,
                error,
                track: vec![(image_id, k as u32)],
            });
        }
        images.push(ModelImage {
            id: image_id,
            qvec: colmap::rotation_to_quaternion(&w2c),
            tvec,
            camera_id: 1,
            name: frame_name(i),
            points2d,
        });
    }
    Model {
        cameras,
        images,
        points,
    }
}

//! From a read capture to a grid scene: up and floor, scale, grid alignment, one view per
//! (cell, heading) warped from the frame that covers it or composed from the frames of the
//! turn in place that cover it together, and the links between cells.

use std::collections::{BTreeMap, BTreeSet, HashSet};

use image::RgbImage;
use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::floor::{self, v3, V3};
use super::frames::{self, Look, ViewCamera};
use super::grid::{self, Grid};
use super::links::{self, Evidence2d, Sighting};
use super::report::CaptureReport;
use super::report::{ChosenView, DroppedCell, EdgeCounts, Evidence, Link, UnusedFrame};
use super::select::{self, Placed};
use super::{depth, Camera, Capture, Files, ReadOptions};
use crate::scene::{Pose, Scene, SceneCamera, SceneError, ViewFit, HEADINGS};

/// Which moves between neighbouring covered cells become transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Connect {
    /// Edges the walk crossed, and those whose space depth or points show free.
    #[default]
    Free,
    /// As `free`, and also every edge the capture shows nothing in, wall or no wall: for a
    /// capture without depth whose walk left out moves the room has.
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
    /// the capture's median frame's, narrowed when the views' aspect is wider than the
    /// frames'.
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
    /// Most views a state keeps: its best and the nearest of its slot's other candidate
    /// frames (1: the best alone).
    pub max_views: usize,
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
            connect: Connect::Free,
            max_views: 4,
            capture_fov: None,
        }
    }
}

impl BuildOptions {
    /// The first option out of its range, as (field, why), if any.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let o = self;
        let out_of = |field: &'static str, value: f64, range: &str| {
            Err((field, format!("{value} is out of range ({range})")))
        };
        let grid = crate::scene::GRID_SIZE_RANGE;
        if !(o.grid.is_finite() && grid.contains(&o.grid)) {
            return out_of(
                "grid",
                o.grid,
                &format!("{} to {} metres", grid.start(), grid.end()),
            );
        }
        if let Some(v) = o.meters_per_unit.filter(|v| !(v.is_finite() && *v > 0.0)) {
            return out_of("meters_per_unit", v, "above 0");
        }
        if let Some(v) = o.camera_height.filter(|v| !(*v > 0.0 && *v <= 10.0)) {
            return out_of("camera_height", v, "above 0, at most 10 metres");
        }
        for (field, value) in [("fov", o.fov), ("capture_fov", o.capture_fov)] {
            if let Some(v) = value.filter(|v| !(*v >= 10.0 && *v <= 170.0)) {
                return out_of(field, v, "10 to 170 degrees");
            }
        }
        if let Some(v) = o.tilt.filter(|v| !(-60.0..=60.0).contains(v)) {
            return out_of("tilt", v, "-60 to 60 degrees");
        }
        if let Some(v) = o.grid_yaw.filter(|v| !(-360.0..=360.0).contains(v)) {
            return out_of("grid_yaw", v, "-360 to 360 degrees");
        }
        if let Some([x, z]) = o
            .grid_origin
            .filter(|[x, z]| !(x.is_finite() && z.is_finite()))
        {
            return Err(("grid_origin", format!("({x}, {z}) is not finite")));
        }
        if !(o.max_offset > 0.0 && o.max_offset <= 0.5) {
            return out_of("max_offset", o.max_offset, "above 0, at most 0.5 cells");
        }
        if !(o.max_heading_error > 0.0 && o.max_heading_error <= 45.0) {
            return out_of(
                "max_heading_error",
                o.max_heading_error,
                "above 0, at most 45 degrees",
            );
        }
        if !(1..=MAX_VIEWS).contains(&o.max_views) {
            return out_of("max_views", o.max_views as f64, "1 to 16 views a state");
        }
        for (field, side) in [("width", o.width), ("height", o.height)] {
            if side == 0 || side > 4096 {
                return out_of(field, f64::from(side), "1 to 4096 pixels");
            }
        }
        if o.name.as_deref().is_some_and(|n| n.trim().is_empty()) {
            return Err(("name", "must not be empty".into()));
        }
        Ok(())
    }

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
    pub report: CaptureReport,
}

/// The capture in metres, on its floor, with the grid laid.
struct Placement {
    grid: Grid,
    meters_per_unit: f64,
    scale_from: &'static str,
    up_from: &'static str,
    camera_height: Option<f64>,
    /// Per frame: continuous cell coordinates, heading (grid degrees), pitch (degrees down).
    at: Vec<[f64; 2]>,
    headings: Vec<f64>,
    pitches: Vec<f64>,
    sightings: Vec<Sighting>,
}

/// Reads and builds. `progress` hears the fraction done (0 to 1) and what is being done.
pub fn build(
    source: &str,
    files: &Files,
    options: &BuildOptions,
    progress: &mut dyn FnMut(f64, &str),
) -> Result<Built, SceneError> {
    check_options(source, options)?;
    progress(0.0, "reading the capture");
    let capture = super::read(source, files, &options.read_options())?;
    build_from(source, files, &capture, options, progress)
}

/// Builds from a capture already read; its images are in `files`.
pub fn build_from(
    source: &str,
    files: &Files,
    capture: &Capture,
    options: &BuildOptions,
    progress: &mut dyn FnMut(f64, &str),
) -> Result<Built, SceneError> {
    check_options(source, options)?;
    if capture.frames.is_empty() {
        return Err(SceneError::invalid(
            source,
            "capture",
            None,
            "the capture has no frames",
        ));
    }
    progress(0.05, "finding the floor and the grid");
    let placement = place(source, files, capture, options)?;
    let tilt = options
        .tilt
        .unwrap_or_else(|| floor::median(&placement.pitches));
    let looks = looks(source, files, capture, progress)?;
    progress(0.5, "choosing a frame per cell and heading");
    let limits = select::Limits {
        max_offset: options.max_offset,
        max_heading_error: options.max_heading_error,
        max_views: options.max_views,
    };
    let choice = choose_field_of_view(capture, options, &placement, tilt, &looks, &limits);
    let (views, chosen, cells) = (choice.views, choice.chosen, choice.cells);
    if cells.kept.len() < 2 {
        return Err(SceneError::invalid(
            source,
            "capture",
            None,
            format!(
                "the capture covers {} cell(s) with all four headings ({} cells seen in all); a scene needs at least 2: turn in place through a full circle at points about a cell ({} m) apart",
                cells.kept.len(),
                cells.kept.len() + cells.dropped.len(),
                options.grid
            ),
        ));
    }
    let states = number_states(&cells.kept);
    progress(0.55, "warping the chosen frames");
    let (images, more) = warp_chosen(source, files, capture, &chosen, &states, &views)?;
    let fits = view_fits(&chosen, &states, &looks, options.grid);
    progress(0.95, "linking the cells");
    let links = link_cells(&placement, &cells.kept, options.connect);
    let scene = assemble(source, options, &placement, &views, states, images, &links)?
        .with_more_views(source, more, Some(fits))?;
    let mut report = report(
        capture, options, &placement, &views, &chosen, &cells, &scene, &links,
    );
    report.notes.extend(choice.note);
    let json = serde_json::to_value(&report)
        .map_err(|e| SceneError::invalid(source, "capture", None, format!("report: {e}")))?;
    progress(1.0, "done");
    Ok(Built {
        scene: scene.with_capture_report(json),
        report,
    })
}

fn check_options(source: &str, o: &BuildOptions) -> Result<(), SceneError> {
    o.check()
        .map_err(|(field, reason)| SceneError::invalid(source, field, None, reason))
}

/// The depth sightings (camera centre, point seen, in capture units) on the grid, heights
/// above its floor; none when the floor is unknown.
fn grid_sightings(grid: &Grid, raw: &[(V3, V3)], meters_per_unit: f64) -> Vec<Sighting> {
    let up = grid.up;
    match grid.floor {
        Some(floor) => raw
            .iter()
            .map(|(c, p)| {
                let (c, p) = (c * meters_per_unit, p * meters_per_unit);
                Sighting {
                    camera: grid.cell_coordinates(grid.planar(&c)),
                    camera_height: c.dot(&up) - floor,
                    point: grid.cell_coordinates(grid.planar(&p)),
                    point_height: p.dot(&up) - floor,
                }
            })
            .collect(),
        None => Vec::new(),
    }
}

/// The up axis, where it came from, the floor's height along it and the cameras' median
/// height, from the capture's points and depth (the sightings, kept for the grid).
struct Floor {
    up: V3,
    up_from: &'static str,
    height: Option<f64>,
    median_camera: f64,
    raw: Vec<(V3, V3)>,
}

fn find_floor(source: &str, files: &Files, capture: &Capture) -> Result<Floor, SceneError> {
    let raw = depth::sightings(source, files, capture)?;
    let mut up = floor::up_from_cameras(capture);
    let mut up_from = if capture.known_up.is_some() {
        "the layout (z up)"
    } else {
        "the cameras' level right axes"
    };
    let centres: Vec<V3> = capture.frames.iter().map(|f| v3(f.centre)).collect();
    let heights = |up: &V3| {
        centres
            .iter()
            .map(|c| floor::height(c, up))
            .collect::<Vec<_>>()
    };
    let points: Vec<V3> = raw.iter().map(|(_, p)| *p).collect();
    let mut height = None;
    if let Some((h, refined)) = floor::floor_from_points(&points, &up, &heights(&up)) {
        if capture.known_up.is_none() {
            up = refined;
            up_from = "the cameras, refined by the floor's points";
        }
        // Measured again along the refined up.
        height = floor::floor_from_points(&points, &up, &heights(&up))
            .map(|(h2, _)| h2)
            .or(Some(h));
    }
    let median_camera = floor::median(&heights(&up));
    if height.is_none() {
        if let Some(h) = capture.camera_height {
            height = Some(median_camera - h);
        }
    }
    Ok(Floor {
        up,
        up_from,
        height,
        median_camera,
        raw,
    })
}

/// The build's own refusal when it would find no scale for the capture (a COLMAP model given
/// `camera_height` whose points show no floor), told before any frame is decoded.
pub fn check_scale(
    source: &str,
    files: &Files,
    capture: &Capture,
    options: &BuildOptions,
) -> Result<(), SceneError> {
    if options.meters_per_unit.is_some() || capture.default_meters_per_unit.is_some() {
        return Ok(());
    }
    let floor = find_floor(source, files, capture)?;
    scale(source, capture, options, floor.height, floor.median_camera).map(|_| ())
}

/// Up, floor, scale and the grid, and every frame's place on it.
fn place(
    source: &str,
    files: &Files,
    capture: &Capture,
    options: &BuildOptions,
) -> Result<Placement, SceneError> {
    let Floor {
        up,
        up_from,
        height: floor_height,
        median_camera,
        raw,
    } = find_floor(source, files, capture)?;
    let centres: Vec<V3> = capture.frames.iter().map(|f| v3(f.centre)).collect();
    let (meters_per_unit, scale_from) =
        scale(source, capture, options, floor_height, median_camera)?;
    let camera_height = floor_height
        .map(|f| (median_camera - f) * meters_per_unit)
        .or(options.camera_height);
    let centres: Vec<V3> = centres.iter().map(|c| c * meters_per_unit).collect();
    let (ref_x, ref_z) = grid::reference_axes(&up);
    let forwards: Vec<V3> = capture
        .frames
        .iter()
        .map(|f| floor::rotation(f).column(2).into_owned())
        .collect();
    let reference = |p: &V3| [p.dot(&ref_x), p.dot(&ref_z)];
    let positions: Vec<[f64; 2]> = centres.iter().map(reference).collect();
    let ref_headings: Vec<f64> = forwards
        .iter()
        .map(|d| d.dot(&ref_x).atan2(d.dot(&ref_z)))
        .collect();
    let (yaw, origin) = grid::fit(
        &positions,
        &ref_headings,
        options.grid,
        options.grid_yaw.map(f64::to_radians),
        options.grid_origin,
    );
    let grid = Grid {
        up,
        ref_x,
        ref_z,
        yaw,
        origin,
        cell: options.grid,
        floor: floor_height.map(|f| f * meters_per_unit),
    };
    let at = centres
        .iter()
        .map(|c| grid.cell_coordinates(grid.planar(c)))
        .collect();
    let headings = forwards.iter().map(|d| grid.heading_degrees(d)).collect();
    let pitches = forwards
        .iter()
        .map(|d| (-d.dot(&up)).clamp(-1.0, 1.0).asin().to_degrees())
        .collect();
    let sightings = grid_sightings(&grid, &raw, meters_per_unit);
    Ok(Placement {
        grid,
        meters_per_unit,
        scale_from,
        up_from,
        camera_height,
        at,
        headings,
        pitches,
        sightings,
    })
}

/// Metres per unit, and where that came from.
fn scale(
    source: &str,
    capture: &Capture,
    options: &BuildOptions,
    floor_height: Option<f64>,
    median_camera: f64,
) -> Result<(f64, &'static str), SceneError> {
    if let Some(m) = options.meters_per_unit {
        return Ok((m, "given"));
    }
    if let (Some(h), Some(floor), None) =
        (options.camera_height, floor_height, capture.camera_height)
    {
        let units = median_camera - floor;
        if units > 0.0 {
            return Ok((h / units, "the camera's height over the measured floor"));
        }
    }
    if let Some(m) = capture.default_meters_per_unit {
        return Ok((m, "the layout's units (metres)"));
    }
    let why = format!(
        "a {} model has no scale{}",
        capture.layout.name(),
        if floor_height.is_none() {
            " and its points show no floor"
        } else {
            ""
        }
    );
    Err(SceneError::missing(
        source,
        vec![super::missing::no_scale(why)],
    ))
}

/// The views' pinhole: the options' size, and their field of view or else the capture's (its
/// median frame's, narrowed so that the view's height fits in the frame's).
fn view_camera_model(capture: &Capture, options: &BuildOptions) -> Camera {
    let fov = options.fov.unwrap_or_else(|| {
        let horizontal: Vec<f64> = capture
            .frames
            .iter()
            .map(|f| f.camera.horizontal_fov_degrees())
            .collect();
        let vertical: Vec<f64> = capture
            .frames
            .iter()
            .map(|f| (2.0 * (f64::from(f.camera.height) / (2.0 * f.camera.fy)).atan()).to_degrees())
            .collect();
        let aspect = f64::from(options.width) / f64::from(options.height);
        let fits = (2.0 * ((floor::median(&vertical).to_radians() / 2.0).tan() * aspect).atan())
            .to_degrees();
        floor::median(&horizontal).min(fits)
    });
    Camera::with_fov(options.width, options.height, fov)
}

/// Fields of view tried when none is given, as fractions of the capture's own.
const FOV_CROPS: [f64; 5] = [1.0, 0.9, 0.8, 0.7, 0.6];
/// A narrower crop is taken only for more than this share more cells: a cell in twenty is
/// worth less than the room that narrower views lose.
const FOV_CROP_GAIN: f64 = 0.05;

/// The views, their frames and the cells they complete, at the field of view chosen.
struct FieldOfView<'a> {
    views: Views<'a>,
    chosen: Chosen,
    cells: Cells,
    /// Said when the default was narrowed.
    note: Option<String>,
}

/// With `fov` given, its views; otherwise the crop of the capture's field of view
/// ([`FOV_CROPS`]) that keeps the most cells, the widest of those within [`FOV_CROP_GAIN`] of
/// the most: frames tilted, rolled or far apart in a turn cover a narrower view whole.
fn choose_field_of_view<'a>(
    capture: &Capture,
    options: &BuildOptions,
    placement: &'a Placement,
    tilt: f64,
    looks: &[Look],
    limits: &select::Limits,
) -> FieldOfView<'a> {
    let widest = view_camera_model(capture, options);
    let crops: &[f64] = if options.fov.is_some() {
        &[1.0]
    } else {
        &FOV_CROPS
    };
    let tried: Vec<FieldOfView> = crops
        .iter()
        .map(|&crop| {
            let fov = widest.horizontal_fov_degrees() * crop;
            let views = Views {
                grid: &placement.grid,
                camera: Camera::with_fov(widest.width, widest.height, fov),
                tilt,
            };
            let chosen = choose_frames(capture, placement, &views, looks, limits);
            let cells = complete_cells(&chosen.slots);
            FieldOfView {
                views,
                chosen,
                cells,
                note: None,
            }
        })
        .collect();
    let most = tried.iter().map(|t| t.cells.kept.len()).max().unwrap_or(0);
    let enough = most as f64 / (1.0 + FOV_CROP_GAIN);
    let mut best = tried
        .into_iter()
        .find(|t| t.cells.kept.len() as f64 >= enough)
        .expect("at least one field of view is tried");
    let chosen_fov = best.views.camera.horizontal_fov_degrees();
    if chosen_fov < widest.horizontal_fov_degrees() - 1e-6 {
        best.note = Some(format!(
            "field of view narrowed from the capture's {:.0}° to {:.0}°, which keeps the most cells ({}): its frames cover a narrower view whole; give fov to choose",
            widest.horizontal_fov_degrees(),
            chosen_fov,
            best.cells.kept.len()
        ));
    }
    best
}

/// The views to render: the grid, the pinhole and the tilt.
struct Views<'a> {
    grid: &'a Grid,
    camera: Camera,
    tilt: f64,
}

impl Views<'_> {
    /// The view camera of a grid heading (index 0..4).
    fn at(&self, heading: usize) -> ViewCamera {
        let up = self.grid.up;
        let level = self.grid.direction(HEADINGS[heading] as f64);
        let (s, c) = self.tilt.to_radians().sin_cos();
        let forward = level * c - up * s;
        let right = level.cross(&up).normalize();
        let down = forward.cross(&right);
        ViewCamera {
            camera: self.camera,
            rotation: Matrix3::from_columns(&[right, down, forward]),
        }
    }
}

/// Every frame's look, decoding each image once, on every core.
fn looks(
    source: &str,
    files: &Files,
    capture: &Capture,
    progress: &mut dyn FnMut(f64, &str),
) -> Result<Vec<Look>, SceneError> {
    let mut looks = Vec::with_capacity(capture.frames.len());
    let total = capture.frames.len();
    for chunk in capture.frames.chunks(32) {
        let part: Vec<Look> = chunk
            .par_iter()
            .map(|frame| frames::decode(source, files, frame).map(|image| frames::look(&image)))
            .collect::<Result<_, _>>()?;
        looks.extend(part);
        progress(
            0.05 + 0.45 * looks.len() as f64 / total as f64,
            &format!("scoring frames: {} of {total}", looks.len()),
        );
    }
    Ok(looks)
}

type Slot = ((i64, i64), usize);

/// Most views a state may keep ([`BuildOptions::max_views`]).
const MAX_VIEWS: usize = 16;

/// What choosing found.
struct Chosen {
    placed: Vec<Placed>,
    /// The frames of each (cell, heading) that has a view: one, or the parts of a composed
    /// view, the widest first.
    slots: BTreeMap<Slot, Vec<usize>>,
    /// The slot's other candidates kept as its other views, nearest in pose first.
    more: BTreeMap<Slot, Vec<usize>>,
    /// Why each frame that is not a slot's is unused.
    unused: BTreeMap<usize, String>,
}

fn choose_frames(
    capture: &Capture,
    placement: &Placement,
    views: &Views,
    looks: &[Look],
    limits: &select::Limits,
) -> Chosen {
    let targets: Vec<ViewCamera> = (0..4).map(|h| views.at(h)).collect();
    let placed: Vec<Placed> = capture
        .frames
        .iter()
        .enumerate()
        .map(|(i, frame)| {
            let at = placement.at[i];
            let cell = (at[0].round() as i64, at[1].round() as i64);
            let offset = ((at[0] - cell.0 as f64).powi(2) + (at[1] - cell.1 as f64).powi(2)).sqrt();
            let heading = ((placement.headings[i] / 90.0).round() as usize) % 4;
            let error =
                (placement.headings[i] - 90.0 * heading as f64 + 180.0).rem_euclid(360.0) - 180.0;
            Placed {
                cell,
                offset,
                heading,
                heading_error: error.abs(),
                coverage: frames::coverage(
                    &frame.camera,
                    &floor::rotation(frame),
                    &targets[heading],
                ),
            }
        })
        .collect();
    let mut unused = BTreeMap::new();
    let mut candidates: BTreeMap<Slot, Vec<usize>> = BTreeMap::new();
    for (i, p) in placed.iter().enumerate() {
        match select::refusal(p, limits) {
            Some(reason) => {
                unused.insert(i, reason);
            }
            None => candidates.entry((p.cell, p.heading)).or_default().push(i),
        }
    }
    let labels: Vec<String> = capture.frames.iter().map(|f| f.label.clone()).collect();
    let jumps = select::exposure_jumps(looks);
    let mut slots = BTreeMap::new();
    let mut more = BTreeMap::new();
    for (slot, choice) in select::choose(&candidates, &placed, looks, &jumps, &labels, limits) {
        slots.insert(slot, vec![choice.chosen]);
        let mut others: Vec<usize> = choice.passed_over.iter().map(|(f, _)| *f).collect();
        others.sort_by(|&a, &b| {
            select::cost(&placed[a], limits).total_cmp(&select::cost(&placed[b], limits))
        });
        others.truncate(limits.max_views - 1);
        unused.extend(
            choice
                .passed_over
                .into_iter()
                .filter(|(f, _)| !others.contains(f)),
        );
        if !others.is_empty() {
            more.insert(slot, others);
        }
    }
    let turns = turn_frames(&placed, &placement.headings, looks, &jumps, limits);
    let composed = compose_slots(capture, &turns, &slots, &targets, &placed);
    for frame in composed.values().flatten() {
        unused.remove(frame);
    }
    slots.extend(composed);
    Chosen {
        placed,
        slots,
        more,
        unused,
    }
}

/// Most frames a composed view is made of.
const MAX_PARTS: usize = 4;
/// Least share of the view a frame must add to a composed view.
const MIN_PART: f64 = 0.05;

/// The frames of each cell's turn in place that a composed view may use: those at the cell
/// within the offset limit, at any heading, each marked whether it is preferred: not an
/// exposure jump, nor blurred against the sharpest of the cell's frames within 45° of its
/// heading (sharpness compares views of the same things only).
fn turn_frames(
    placed: &[Placed],
    headings: &[f64],
    looks: &[Look],
    jumps: &[bool],
    limits: &select::Limits,
) -> BTreeMap<(i64, i64), Vec<(usize, bool)>> {
    let mut at_cell: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, p) in placed.iter().enumerate() {
        if p.offset <= limits.max_offset {
            at_cell.entry(p.cell).or_default().push(i);
        }
    }
    let apart = |a: usize, b: usize| ((headings[a] - headings[b] + 540.0) % 360.0 - 180.0).abs();
    at_cell
        .into_iter()
        .map(|(cell, frames)| {
            let marked = frames
                .iter()
                .map(|&f| {
                    let sharpest = frames
                        .iter()
                        .filter(|&&g| apart(f, g) <= 45.0)
                        .map(|&g| looks[g].sharpness)
                        .fold(0.0, f64::max);
                    (
                        f,
                        !jumps[f] && looks[f].sharpness >= select::BLUR_SHARE * sharpest,
                    )
                })
                .collect();
            (cell, marked)
        })
        .collect()
}

/// For each (cell, heading) that no single frame covers: the frames of its turn in place
/// ([`turn_frames`]) that together cover at least [`select::MIN_COVERAGE`] of the view, each
/// adding at least [`MIN_PART`], the widest first; of the preferred frames alone where they
/// suffice.
fn compose_slots(
    capture: &Capture,
    turns: &BTreeMap<(i64, i64), Vec<(usize, bool)>>,
    slots: &BTreeMap<Slot, Vec<usize>>,
    targets: &[ViewCamera],
    placed: &[Placed],
) -> BTreeMap<Slot, Vec<usize>> {
    let mut composed = BTreeMap::new();
    for (&cell, frames) in turns {
        for (heading, target) in targets.iter().enumerate() {
            if slots.contains_key(&(cell, heading)) {
                continue;
            }
            let masks: Vec<(usize, bool, [bool; frames::LATTICE])> = frames
                .iter()
                .map(|&(f, preferred)| {
                    let frame = &capture.frames[f];
                    let mask =
                        frames::coverage_mask(&frame.camera, &floor::rotation(frame), target);
                    (f, preferred, mask)
                })
                .collect();
            let preferred: Vec<_> = masks.iter().filter(|m| m.1).map(|m| (m.0, m.2)).collect();
            let all: Vec<_> = masks.iter().map(|m| (m.0, m.2)).collect();
            if let Some(parts) = cover(&preferred, placed).or_else(|| cover(&all, placed)) {
                composed.insert((cell, heading), parts);
            }
        }
    }
    composed
}

/// Greedily, the frames whose masks cover [`select::MIN_COVERAGE`] of the lattice together:
/// each time the one that adds the most (the nearest the cell's centre on a tie).
fn cover(masks: &[(usize, [bool; frames::LATTICE])], placed: &[Placed]) -> Option<Vec<usize>> {
    let mut union = [false; frames::LATTICE];
    let mut parts: Vec<usize> = Vec::new();
    let share = |n: usize| n as f64 / frames::LATTICE as f64;
    while parts.len() < MAX_PARTS {
        let gain = |mask: &[bool; frames::LATTICE]| {
            mask.iter().zip(&union).filter(|(m, u)| **m && !**u).count()
        };
        let (frame, mask) =
            masks
                .iter()
                .filter(|(f, _)| !parts.contains(f))
                .max_by(|(a, ma), (b, mb)| {
                    gain(ma)
                        .cmp(&gain(mb))
                        .then(placed[*b].offset.total_cmp(&placed[*a].offset))
                        .then(b.cmp(a))
                })?;
        if share(gain(mask)) < MIN_PART {
            return None;
        }
        for (u, m) in union.iter_mut().zip(mask) {
            *u |= *m;
        }
        parts.push(*frame);
        if share(union.iter().filter(|&&u| u).count()) >= select::MIN_COVERAGE {
            return Some(parts);
        }
    }
    None
}

/// Cells with a frame for every heading, and those missing some.
struct Cells {
    kept: Vec<(i64, i64)>,
    dropped: Vec<DroppedCell>,
}

fn complete_cells(slots: &BTreeMap<Slot, Vec<usize>>) -> Cells {
    let mut seen: BTreeMap<(i64, i64), [bool; 4]> = BTreeMap::new();
    for &(cell, heading) in slots.keys() {
        seen.entry(cell).or_default()[heading] = true;
    }
    let mut kept = Vec::new();
    let mut dropped = Vec::new();
    for (cell, headings) in seen {
        if headings.iter().all(|&h| h) {
            kept.push(cell);
        } else {
            dropped.push(DroppedCell {
                cell: [cell.0, cell.1],
                missing: (0..4)
                    .filter(|&h| !headings[h])
                    .map(|h| HEADINGS[h])
                    .collect(),
            });
        }
    }
    // Reading order of a map, as the renderer numbers states: rows from the top (largest z),
    // each from the left.
    kept.sort_by_key(|&(i, j)| (-j, i));
    Cells { kept, dropped }
}

/// State of each kept (cell, heading): cell by cell, headings 0, 90, 180, 270.
fn number_states(kept: &[(i64, i64)]) -> BTreeMap<Slot, usize> {
    kept.iter()
        .enumerate()
        .flat_map(|(c, &cell)| (0..4).map(move |h| ((cell, h), c * 4 + h)))
        .collect()
}

/// Each state's views, warped to its heading: `(best, others)`, state by state.
fn warp_chosen(
    source: &str,
    files: &Files,
    capture: &Capture,
    chosen: &Chosen,
    states: &BTreeMap<Slot, usize>,
    views: &Views,
) -> Result<(Vec<RgbImage>, Vec<Vec<RgbImage>>), SceneError> {
    let mut order: Vec<(usize, Slot)> =
        states.iter().map(|(&slot, &state)| (state, slot)).collect();
    order.sort_unstable();
    // One job per view: (state, parts, heading); a state's best view first.
    let mut jobs: Vec<(usize, &[usize], usize)> = Vec::new();
    for &(state, slot) in &order {
        jobs.push((state, chosen.slots[&slot].as_slice(), slot.1));
        for frame in chosen.more.get(&slot).into_iter().flatten() {
            jobs.push((state, std::slice::from_ref(frame), slot.1));
        }
    }
    let images: Vec<RgbImage> = jobs
        .par_iter()
        .map(|&(_, parts, heading)| warp_view(source, files, capture, parts, &views.at(heading)))
        .collect::<Result<_, _>>()?;
    let mut best = Vec::with_capacity(order.len());
    let mut more: Vec<Vec<RgbImage>> = vec![Vec::new(); order.len()];
    let mut last = None;
    for ((state, _, _), image) in jobs.iter().zip(images) {
        if last == Some(*state) {
            more[*state].push(image);
        } else {
            best.push(image);
            last = Some(*state);
        }
    }
    Ok((best, more))
}

/// One view: a frame turned to the heading, or the parts of a composed view blended.
fn warp_view(
    source: &str,
    files: &Files,
    capture: &Capture,
    parts: &[usize],
    out: &ViewCamera,
) -> Result<RgbImage, SceneError> {
    if let [one] = parts {
        let frame = &capture.frames[*one];
        let image = frames::decode(source, files, frame)?;
        return Ok(frames::warp(
            &image,
            &frame.camera,
            &floor::rotation(frame),
            out,
        ));
    }
    let images = parts
        .iter()
        .map(|&f| frames::decode(source, files, &capture.frames[f]))
        .collect::<Result<Vec<_>, _>>()?;
    let parts: Vec<frames::Part> = parts
        .iter()
        .zip(&images)
        .map(|(&f, image)| frames::Part {
            image,
            camera: &capture.frames[f].camera,
            rotation: floor::rotation(&capture.frames[f]),
        })
        .collect();
    Ok(frames::compose(&parts, out))
}

/// Each state's views' fits, in [`warp_chosen`]'s order.
fn view_fits(
    chosen: &Chosen,
    states: &BTreeMap<Slot, usize>,
    looks: &[Look],
    grid: f64,
) -> Vec<Vec<ViewFit>> {
    let fit = |parts: &[usize]| {
        let widest = &chosen.placed[parts[0]];
        ViewFit {
            offset_m: (widest.offset * grid) as f32,
            heading_error_degrees: widest.heading_error as f32,
            sharpness: parts
                .iter()
                .map(|&f| looks[f].sharpness)
                .fold(f64::INFINITY, f64::min) as f32,
            frames: parts.len() as u32,
        }
    };
    let mut fits = vec![Vec::new(); states.len()];
    for (slot, &state) in states {
        fits[state].push(fit(&chosen.slots[slot]));
        for &frame in chosen.more.get(slot).into_iter().flatten() {
            fits[state].push(fit(&[frame]));
        }
    }
    fits
}

/// Every pair of neighbouring kept cells with what the capture says between them.
fn link_cells(placement: &Placement, kept: &[(i64, i64)], connect: Connect) -> Vec<Link> {
    let walked = links::walked(&placement.at);
    let band = (0.08, placement.camera_height.map_or(1.5, |h| h + 0.2));
    let evidence = Evidence2d::from_sightings(&placement.sightings, band);
    let cells: BTreeSet<(i64, i64)> = kept.iter().copied().collect();
    let mut out = Vec::new();
    for &(i, j) in &cells {
        for other in [(i + 1, j), (i, j + 1)] {
            if !cells.contains(&other) {
                continue;
            }
            let e = links::edge((i, j), other);
            let evidence = if walked.contains(&e) {
                Evidence::Walked
            } else {
                evidence.between(e)
            };
            let linked = match evidence {
                Evidence::Walked => true,
                Evidence::Blocked => false,
                Evidence::SeenClear => connect != Connect::Walked,
                Evidence::NoEvidence => connect == Connect::Evidence,
            };
            out.push(Link {
                from: [e.0 .0, e.0 .1],
                to: [e.1 .0, e.1 .1],
                evidence,
                linked,
            });
        }
    }
    out
}

/// (Δi, Δj) of a forward move at each heading: 0 faces +z, 90 faces +x.
const FORWARD: [(i64, i64); 4] = [(0, 1), (1, 0), (0, -1), (-1, 0)];

#[allow(clippy::too_many_arguments)]
fn assemble(
    source: &str,
    options: &BuildOptions,
    placement: &Placement,
    views: &Views,
    states: BTreeMap<Slot, usize>,
    images: Vec<RgbImage>,
    links: &[Link],
) -> Result<Scene, SceneError> {
    let linked: HashSet<links::Edge> = links
        .iter()
        .filter(|l| l.linked)
        .map(|l| links::edge((l.from[0], l.from[1]), (l.to[0], l.to[1])))
        .collect();
    let mut by_state: Vec<Slot> = vec![((0, 0), 0); states.len()];
    for (&slot, &state) in &states {
        by_state[state] = slot;
    }
    let g = options.grid;
    let mut poses = Vec::with_capacity(by_state.len());
    let mut next = Vec::with_capacity(by_state.len());
    for &((i, j), h) in &by_state {
        poses.push(Pose {
            x: (i as f64 * g) as f32,
            z: (j as f64 * g) as f32,
            heading: HEADINGS[h],
        });
        let (di, dj) = FORWARD[h];
        let step = |to: (i64, i64)| {
            linked
                .contains(&links::edge((i, j), to))
                .then(|| states.get(&(to, h)).map(|&s| s as u32))
                .flatten()
        };
        let turn = |h2: usize| states.get(&((i, j), h2)).map(|&s| s as u32);
        next.push([
            step((i + di, j + dj)),
            step((i - di, j - dj)),
            turn((h + 3) % 4),
            turn((h + 1) % 4),
        ]);
    }
    let name = options.name.clone().unwrap_or_else(|| default_name(source));
    let camera = SceneCamera {
        fov_degrees: views.camera.horizontal_fov_degrees() as f32,
        height_m: placement.camera_height.map(|h| h as f32),
        tilt_degrees: views.tilt as f32,
    };
    Scene::on_grid(source, name, poses, next, images, g as f32)?.with_camera(source, camera)
}

/// A scene name from the capture's file or folder name.
fn default_name(source: &str) -> String {
    let base = source
        .trim_end_matches('/')
        .rsplit('/')
        .next()
        .unwrap_or(source);
    let base = [".tar.gz", ".tgz", ".zip"]
        .iter()
        .find_map(|ext| base.strip_suffix(ext))
        .unwrap_or(base);
    if base.trim().is_empty() {
        "capture".into()
    } else {
        base.to_string()
    }
}

/// Unused frames counted by the kind of their reason (the words before its first ':' or '(').
fn count_by_reason(unused: &BTreeMap<usize, String>) -> Vec<(String, usize)> {
    let mut by_reason: BTreeMap<String, usize> = BTreeMap::new();
    for reason in unused.values() {
        let kind = reason.split([':', '(']).next().unwrap_or(reason).trim();
        *by_reason.entry(kind.to_string()).or_default() += 1;
    }
    by_reason.into_iter().collect()
}

/// Neighbouring pairs counted by evidence, and how many are linked.
fn count_edges(links: &[Link]) -> EdgeCounts {
    let mut edges = EdgeCounts::default();
    for link in links {
        match link.evidence {
            Evidence::Walked => edges.walked += 1,
            Evidence::SeenClear => edges.seen_clear += 1,
            Evidence::NoEvidence => edges.no_evidence += 1,
            Evidence::Blocked => edges.blocked += 1,
        }
        edges.linked += usize::from(link.linked);
    }
    edges
}

/// Each frame of a slot whose cell was dropped, with that reason.
fn mark_dropped(chosen: &Chosen, used: &BTreeSet<usize>, unused: &mut BTreeMap<usize, String>) {
    for (slot, parts) in &chosen.slots {
        let more = chosen.more.get(slot).into_iter().flatten();
        for &frame in parts.iter().chain(more).filter(|f| !used.contains(f)) {
            unused.insert(
                frame,
                format!(
                    "cell dropped: its cell ({}, {}) lacks a heading, so it is no state",
                    slot.0 .0, slot.0 .1
                ),
            );
        }
    }
}

/// Extent of the walk (all frames), metres along the grid's x and z.
fn walk_extent(placement: &Placement, grid: f64) -> [f64; 2] {
    let span = |axis: usize| {
        let (lo, hi) = placement
            .at
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| {
                (lo.min(a[axis]), hi.max(a[axis]))
            });
        (hi - lo) * grid
    };
    [span(0), span(1)]
}

#[allow(clippy::too_many_arguments)]
fn report(
    capture: &Capture,
    options: &BuildOptions,
    placement: &Placement,
    views: &Views,
    chosen: &Chosen,
    cells: &Cells,
    scene: &Scene,
    links: &[Link],
) -> CaptureReport {
    let mut unused = chosen.unused.clone();
    let kept: BTreeSet<(i64, i64)> = cells.kept.iter().copied().collect();
    let mut chosen_views = Vec::new();
    let states = number_states(&cells.kept);
    let mut errors = (Vec::new(), Vec::new());
    let mut used = BTreeSet::new();
    let mut composed_from = BTreeSet::new();
    for (slot, parts) in &chosen.slots {
        if !kept.contains(&slot.0) {
            continue;
        }
        let frame = parts[0];
        let p = &chosen.placed[frame];
        errors.0.push(p.offset * options.grid);
        errors.1.push(p.heading_error);
        used.extend(parts.iter().copied());
        used.extend(chosen.more.get(slot).into_iter().flatten().copied());
        if parts.len() > 1 {
            composed_from.extend(parts.iter().copied());
        }
        chosen_views.push(ChosenView {
            state: states[slot],
            frame: capture.frames[frame].label.clone(),
            at: placement.at[frame],
            composed_of: match parts.len() {
                1 => Vec::new(),
                _ => parts
                    .iter()
                    .map(|&f| capture.frames[f].label.clone())
                    .collect(),
            },
        });
    }
    mark_dropped(chosen, &used, &mut unused);
    chosen_views.sort_by_key(|c| c.state);
    let by_reason = count_by_reason(&unused);
    let g = &placement.grid;
    CaptureReport {
        layout: capture.layout.name().into(),
        notes: capture.notes.clone(),
        frames_read: capture.frames.len(),
        frames_used: used.len(),
        composed_views: chosen_views
            .iter()
            .filter(|c| !c.composed_of.is_empty())
            .count(),
        composed_from: composed_from.len(),
        other_views: scene.total_views() - scene.len(),
        states_with_one_view: (0..scene.len())
            .filter(|&s| scene.view_count(s) == 1)
            .count(),
        unused: unused
            .into_iter()
            .map(|(f, reason)| UnusedFrame {
                frame: capture.frames[f].label.clone(),
                reason,
            })
            .collect(),
        unused_by_reason: by_reason,
        grid: options.grid,
        meters_per_unit: placement.meters_per_unit,
        scale_from: placement.scale_from.into(),
        up: [g.up.x, g.up.y, g.up.z],
        up_from: placement.up_from.into(),
        camera_height: placement.camera_height,
        grid_yaw: g.yaw.to_degrees(),
        grid_origin: g.origin,
        fov: views.camera.horizontal_fov_degrees(),
        tilt: views.tilt,
        extent: walk_extent(placement, options.grid),
        cells: cells.kept.len(),
        states: scene.len(),
        dropped_cells: cells.dropped.clone(),
        position_error: [floor::median(&errors.0), floor::quantile(&errors.0, 0.95)],
        heading_error: [floor::median(&errors.1), floor::quantile(&errors.1, 0.95)],
        edges: count_edges(links),
        unreachable_pairs: scene.distances().unreachable_pairs(),
        chosen: chosen_views,
        links: links.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::capture::{Frame, Layout};
    use crate::scene::render::{Plan, RenderOptions, Renderer};

    /// A capture of the exact grid of a rendered plan: one frame per state, at its pose, in a
    /// z-up world (x = the scene's x, y = its z).
    /// Every view of the plan as a frame at its exact pose; `roll` (degrees) turns each
    /// recorded camera about its axis (the images stay level: for coverage alone).
    fn exact_capture(plan: &Plan, options: &RenderOptions, roll: f64) -> (Capture, Files) {
        let renderer = Renderer::new(plan, options).unwrap();
        let camera = Camera::with_fov(
            options.width,
            options.height,
            f64::from(options.fov_degrees),
        );
        let up = V3::z();
        let (mut frames, mut files) = (Vec::new(), Files::new());
        for (c, r) in plan.free_cells() {
            let (x, z) = plan.position(c, r);
            for heading in HEADINGS {
                let name = format!("images/{c}-{r}-{heading}.png");
                let view = renderer.view(c, r, heading);
                let mut png = Vec::new();
                view.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                    .unwrap();
                files.insert(name.clone(), png);
                let (sh, ch) = f64::from(heading).to_radians().sin_cos();
                let level = V3::new(sh, ch, 0.0);
                let (sp, cp) = 6f64.to_radians().sin_cos();
                let forward = level * cp - up * sp;
                let (sr, cr) = roll.to_radians().sin_cos();
                let level_right = level.cross(&up);
                let right = level_right * cr + forward.cross(&level_right) * sr;
                let down = forward.cross(&right);
                let m = Matrix3::from_columns(&[right, down, forward]);
                frames.push(Frame {
                    image: name.clone(),
                    label: name,
                    camera,
                    rotation: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])),
                    centre: [f64::from(x), f64::from(z), 1.1],
                    depth: None,
                });
            }
        }
        let capture = Capture {
            layout: Layout::Odometry,
            source: "exact".into(),
            frames,
            points: Vec::new(),
            default_meters_per_unit: Some(1.0),
            known_up: Some([0.0, 0.0, 1.0]),
            camera_height: Some(1.1),
            notes: Vec::new(),
        };
        (capture, files)
    }

    #[test]
    fn the_exact_grid_of_a_rendered_room_builds_back_into_that_room() {
        let plan = Plan::builtin("tiny").unwrap();
        let options = RenderOptions {
            width: 48,
            height: 36,
            ..RenderOptions::default()
        };
        let exact = crate::scene::render::render_scene(&plan, "tiny", &options).unwrap();
        let (capture, files) = exact_capture(&plan, &options, 0.0);
        // No depth and a "walk" in reading order: the room's moves are linked on no evidence.
        let build_options = BuildOptions {
            width: 48,
            height: 36,
            connect: Connect::Evidence,
            ..BuildOptions::default()
        };
        let built = build_from("exact", &files, &capture, &build_options, &mut |_, _| {}).unwrap();
        let scene = &built.scene;
        assert_eq!(scene.len(), exact.len(), "{}", built.report);
        assert_eq!(scene.poses(), exact.poses());
        assert_eq!(scene.transitions(), exact.transitions(), "{}", built.report);
        for state in 0..scene.len() {
            let (a, b) = (scene.view(state), exact.view(state));
            let diff: f64 = a
                .as_raw()
                .iter()
                .zip(b.as_raw())
                .map(|(x, y)| f64::from(x.abs_diff(*y)))
                .sum::<f64>()
                / a.as_raw().len() as f64;
            assert!(diff < 1.0, "state {state}: mean difference {diff}");
        }
        assert!(built.report.grid_yaw.abs() < 0.1, "{}", built.report);
        assert_eq!(built.report.unused.len(), 0);
        let camera = scene.camera().unwrap();
        assert!(
            (camera.fov_degrees - 90.0).abs() < 1e-3 && (camera.tilt_degrees - 6.0).abs() < 1e-3
        );
    }

    #[test]
    fn frames_rolled_out_of_the_view_narrow_the_field_of_view_until_it_keeps_the_cells() {
        let plan = Plan::builtin("tiny").unwrap();
        let options = RenderOptions {
            width: 48,
            height: 36,
            ..RenderOptions::default()
        };
        let (capture, files) = exact_capture(&plan, &options, 30.0);
        let build = |fov: Option<f64>| {
            let options = BuildOptions {
                width: 48,
                height: 36,
                fov,
                connect: Connect::Evidence,
                ..BuildOptions::default()
            };
            build_from("rolled", &files, &capture, &options, &mut |_, _| {})
        };
        // At the frames' own 90°, a frame rolled 30° covers under 85 % of a level view.
        match build(Some(90.0)) {
            Ok(built) => panic!("built at 90°:\n{}", built.report),
            Err(e) => assert!(e.to_string().contains("covers 0 cell(s)"), "{e}"),
        }
        let built = build(None).unwrap();
        assert_eq!(built.scene.len(), 40, "{}", built.report);
        assert!(built.report.fov < 90.0 - 1.0, "{}", built.report);
        let note = built.report.notes.iter().find(|n| n.contains("narrowed"));
        assert!(
            note.is_some_and(|n| n.contains("(10)")),
            "{:?}",
            built.report.notes
        );
    }
}

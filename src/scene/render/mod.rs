//! The built-in scene renderer: makes a [`Scene`] from an ASCII floor plan without external
//! assets, so hausr can train and be tried out of the box.
//!
//! A plan ([`Plan`], see [`plan`] for the format and coordinates) gives the free cells; every
//! free cell × heading {0, 90, 180, 270} is a state, numbered cell by cell in reading order,
//! the four headings of a cell consecutive. Moves go one cell along (forward) or against
//! (backward) the heading when the target is free, and are blocked otherwise; turns always
//! succeed. Views come from a ray caster (`raycast`) with procedural, seed-dependent textures
//! (`textures`). Everything is a pure function of the plan and the options, with no clock and
//! no hash-map order involved: the same seed gives the same pixels on every run and thread
//! count (bit-for-bit across platforms only as far as their `sin`/`exp` agree).
//!
//! Besides the built-in plans, [`rooms`] draws plans of random rooms from a seed (the layout
//! `random`), so that one seed names one room, its plan and its pixels.

mod plan;
mod raycast;
pub mod rooms;
mod textures;

use std::sync::atomic::{AtomicUsize, Ordering};

use image::RgbImage;
use thiserror::Error;

pub use plan::{Cell, Plan, PlanError, LEGEND, MAX_FREE, MAX_SIDE};
pub use raycast::{EYE, PITCH_DEGREES};

use rooms::{random_plan, RANDOM_LAYOUT};

use crate::scene::{Pose, Scene, SceneCamera, HEADINGS};

/// The layout `generate` and the CLI use when none is named.
pub const DEFAULT_LAYOUT: &str = "bathroom";

/// Largest view side, in pixels.
pub const MAX_VIEW_SIDE: u32 = 4096;
/// Most bytes of views one scene may hold, so a large plan at a large size fails up front
/// instead of exhausting memory halfway.
pub const MAX_VIEW_BYTES: u64 = 4 << 30;

/// How views are rendered.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    pub width: u32,
    pub height: u32,
    /// Chooses palette, textures and lighting; the same seed gives identical pixels.
    pub seed: u64,
    /// Horizontal field of view.
    pub fov_degrees: f32,
}

impl Default for RenderOptions {
    /// 400×300 (the paper's view size, width × height), seed 0, 90° horizontal field of view.
    fn default() -> Self {
        RenderOptions {
            width: 400,
            height: 300,
            seed: 0,
            fov_degrees: 90.0,
        }
    }
}

#[derive(Debug, Error)]
pub enum RenderError {
    #[error("unknown layout {name:?}; known layouts: {known}")]
    UnknownLayout { name: String, known: String },

    #[error("invalid floor plan: {0}")]
    Plan(#[from] PlanError),

    #[error("invalid render options: {0}")]
    Options(String),

    #[error("the rendered scene is invalid: {0}")]
    Scene(String),
}

/// A plan prepared for rendering; [`Renderer::view`] draws single views (previews, debugging)
/// without rendering a whole scene.
#[derive(Debug, Clone)]
pub struct Renderer {
    world: raycast::World,
    plan: Plan,
    options: RenderOptions,
}

impl Renderer {
    pub fn new(plan: &Plan, options: &RenderOptions) -> Result<Renderer, RenderError> {
        check_options(options)?;
        Ok(Renderer {
            world: raycast::World::new(plan, options.seed),
            plan: plan.clone(),
            options: options.clone(),
        })
    }

    /// The view from a plan cell (column, row) facing `heading` degrees (0 = up the map,
    /// 90 = right; any angle works). Any cell may be asked for; from inside a wall or off the
    /// plan the view is blank fog.
    pub fn view(&self, column: usize, row: usize, heading: u16) -> RgbImage {
        let row = row.min(self.plan.height().saturating_sub(1));
        self.world.view(
            column,
            row,
            heading % 360,
            self.options.width,
            self.options.height,
            self.options.fov_degrees,
        )
    }

    /// The view from any camera pose, and its z-depth in metres (distance along the viewing
    /// axis, row by row, 0 where the ray hit nothing). At a cell centre with a whole heading,
    /// [`EYE`], [`PITCH_DEGREES`] and roll 0 ([`CameraPose::of_view`]) the pixels are exactly
    /// those of [`Renderer::view`]. From inside a wall or off the plan the view is fog.
    pub fn view_at(&self, pose: &CameraPose) -> (RgbImage, Vec<f32>) {
        self.world.view_at(
            pose,
            self.options.width,
            self.options.height,
            self.options.fov_degrees,
        )
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn options(&self) -> &RenderOptions {
        &self.options
    }
}

/// A camera anywhere in a plan, for [`Renderer::view_at`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraPose {
    /// Pose coordinates in metres (see [`plan`]): a cell's centre is [`Plan::position`].
    pub x: f64,
    pub z: f64,
    /// Height of the eye above the floor, metres.
    pub height: f64,
    /// Heading, degrees clockwise from +z (up the map) toward +x, as [`Pose::heading`] but
    /// any angle.
    pub yaw_degrees: f64,
    /// Downward tilt, degrees (down positive).
    pub pitch_degrees: f64,
    /// Roll about the viewing axis, degrees: positive turns the camera clockwise as seen from
    /// behind it (its right side drops).
    pub roll_degrees: f64,
}

impl CameraPose {
    /// The pose [`Renderer::view`] renders from: a cell's centre, a heading, the renderer's
    /// eye height and pitch, no roll.
    pub fn of_view(plan: &Plan, column: usize, row: usize, heading: f64) -> CameraPose {
        let (x, z) = plan.position(column, row);
        CameraPose {
            x: f64::from(x),
            z: f64::from(z),
            height: f64::from(EYE),
            yaw_degrees: heading,
            pitch_degrees: f64::from(PITCH_DEGREES),
            roll_degrees: 0.0,
        }
    }
}

fn check_options(options: &RenderOptions) -> Result<(), RenderError> {
    let RenderOptions {
        width,
        height,
        fov_degrees,
        ..
    } = *options;
    if width == 0 || height == 0 || width > MAX_VIEW_SIDE || height > MAX_VIEW_SIDE {
        return Err(RenderError::Options(format!(
            "view size {width}x{height}; each side must be 1 to {MAX_VIEW_SIDE} pixels"
        )));
    }
    if !(fov_degrees.is_finite() && (10.0..=170.0).contains(&fov_degrees)) {
        return Err(RenderError::Options(format!(
            "field of view {fov_degrees} degrees; it must be between 10 and 170"
        )));
    }
    Ok(())
}

/// (column, row) step of a forward move for each heading of [`HEADINGS`].
fn forward_step(heading: u16) -> (i64, i64) {
    match heading {
        0 => (0, -1),
        90 => (1, 0),
        180 => (0, 1),
        _ => (-1, 0),
    }
}

/// Renders every state of a plan into a scene called `name`.
pub fn render_scene(
    plan: &Plan,
    name: &str,
    options: &RenderOptions,
) -> Result<Scene, RenderError> {
    check_options(options)?;
    let free = plan.free_cells();
    let states = free.len() * HEADINGS.len();
    let bytes = states as u64 * u64::from(options.width) * u64::from(options.height) * 3;
    if bytes > MAX_VIEW_BYTES {
        return Err(RenderError::Options(format!(
            "{states} views of {}x{} need {bytes} bytes, over the limit of {MAX_VIEW_BYTES}; use a smaller plan or view size",
            options.width, options.height
        )));
    }
    let mut cell_index = vec![None; plan.width() * plan.height()];
    for (i, &(c, r)) in free.iter().enumerate() {
        cell_index[r * plan.width() + c] = Some(i);
    }
    let lookup = |c: i64, r: i64| -> Option<usize> {
        if plan.cell(c, r).is_free() {
            cell_index[r as usize * plan.width() + c as usize]
        } else {
            None
        }
    };
    let mut poses = Vec::with_capacity(states);
    let mut next = Vec::with_capacity(states);
    for (i, &(c, r)) in free.iter().enumerate() {
        let (x, z) = plan.position(c, r);
        for (h, &heading) in HEADINGS.iter().enumerate() {
            poses.push(Pose { x, z, heading });
            let (dc, dr) = forward_step(heading);
            let state = |cell: usize, h: usize| Some((cell * HEADINGS.len() + h) as u32);
            let (c, r) = (c as i64, r as i64);
            let forward = lookup(c + dc, r + dr).and_then(|cell| state(cell, h));
            let backward = lookup(c - dc, r - dr).and_then(|cell| state(cell, h));
            let left = state(i, (h + 3) % 4);
            let right = state(i, (h + 1) % 4);
            next.push([forward, backward, left, right]);
        }
    }
    let renderer = Renderer::new(plan, options)?;
    let views = render_all(&renderer, &poses, &free);
    let source = format!("render:{name}");
    Scene::new(&source, name, poses, next, views)
        .and_then(|scene| scene.with_camera(&source, camera(options)))
        .map_err(|e| RenderError::Scene(e.to_string()))
}

/// The camera the renderer's views are taken with.
pub fn camera(options: &RenderOptions) -> SceneCamera {
    SceneCamera {
        fov_degrees: options.fov_degrees,
        height_m: Some(raycast::EYE),
        tilt_degrees: raycast::PITCH_DEGREES,
    }
}

/// Renders the views of all states on every available core; states are handed out one at a
/// time so threads finish together, and each view is a pure function of its state, so the
/// split does not change a pixel.
fn render_all(renderer: &Renderer, poses: &[Pose], free: &[(usize, usize)]) -> Vec<RgbImage> {
    let count = poses.len();
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(count)
        .max(1);
    let next = AtomicUsize::new(0);
    let render = |state: usize| {
        let (c, r) = free[state / HEADINGS.len()];
        renderer.view(c, r, poses[state].heading)
    };
    let mut done: Vec<(usize, RgbImage)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let state = next.fetch_add(1, Ordering::Relaxed);
                        if state >= count {
                            break out;
                        }
                        out.push((state, render(state)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("render worker panicked"))
            .collect()
    });
    done.sort_by_key(|(state, _)| *state);
    done.into_iter().map(|(_, view)| view).collect()
}

/// Renders a built-in layout by name (see [`Plan::builtin_names`]), or, for
/// [`RANDOM_LAYOUT`], a random room drawn from the options' seed with the default size.
pub fn generate(layout: &str, options: &RenderOptions) -> Result<Scene, RenderError> {
    if layout == RANDOM_LAYOUT {
        return generate_random(rooms::DEFAULT_FREE_CELLS, options);
    }
    let plan = Plan::builtin(layout).ok_or_else(|| RenderError::UnknownLayout {
        name: layout.to_string(),
        known: layout_names().join(", "),
    })?;
    render_scene(&plan, layout, options)
}

/// Every layout [`generate`] knows: the built-ins, then `random`.
pub fn layout_names() -> Vec<&'static str> {
    let mut names = Plan::builtin_names().to_vec();
    names.push(RANDOM_LAYOUT);
    names
}

/// Renders a random room with a free-cell count in `free_cells`, its plan drawn from the
/// options' seed (which also picks its palette), as a scene named `random-SEED`.
pub fn generate_random(
    free_cells: std::ops::RangeInclusive<usize>,
    options: &RenderOptions,
) -> Result<Scene, RenderError> {
    check_options(options)?;
    let plan = random_plan(options.seed, free_cells)?;
    render_scene(&plan, &format!("random-{}", options.seed), options)
}

//! Captures of a generated room, as a person with a phone (or a robot) would walk it: the
//! test and demo input of "scenes from a walk-through capture", with a known exact grid.
//!
//! [`plan_walk`] draws the walk: a depth-first walk over the plan's free cells that moves only
//! along its tree (so many neighbouring pairs are never walked between) and leaves a few cells
//! out entirely; at each visited cell a slow full turn in place, a frame every few degrees;
//! between cells two or three frames while walking; some frames with another exposure or
//! motion blur; and the pose a tracker would record, a little off the true one. [`render`]
//! renders it and writes it in the three capture layouts (nerfstudio, COLMAP, odometry) with
//! a `walk.json` of ground truth. Everything is a pure function of the plan, the options and
//! the seed.

mod geometry;
mod render;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

pub use geometry::{camera_axes, colmap_world_to_camera, nerfstudio_camera_to_world, Similarity};
pub use render::{render, write, WalkError, WalkFormats, WalkSummary};

use crate::scene::render::{CameraPose, Plan, RenderOptions, EYE, PITCH_DEGREES};

/// Fraction of free cells the walk leaves out.
pub const SKIP_FRACTION: f64 = 0.05;
/// Standard deviation of where the person stands from a cell's centre, metres.
pub const STAND_SIGMA: f64 = 0.04;
/// Half-ranges of the camera's height (metres), pitch and roll (degrees) about the renderer's.
pub const HEIGHT_JITTER: f64 = 0.02;
pub const PITCH_JITTER: f64 = 2.0;
pub const ROLL_JITTER: f64 = 1.5;
/// Tracking noise of the recorded poses: position (metres) and angles (degrees), σ.
pub const TRACK_SIGMA_M: f64 = 0.01;
pub const TRACK_SIGMA_DEGREES: f64 = 0.5;
/// Fractions of frames with another exposure and with motion blur.
pub const GAIN_FRACTION: f64 = 0.10;
pub const BLUR_FRACTION: f64 = 0.08;

/// How a walk is drawn and rendered.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkOptions {
    /// View size, field of view and the room's palette seed.
    pub render: RenderOptions,
    /// Draws the walk, its noise and the COLMAP gauge.
    pub seed: u64,
    /// Degrees turned between frames of a turn in place.
    pub yaw_step_degrees: f64,
}

impl Default for WalkOptions {
    fn default() -> Self {
        WalkOptions {
            render: RenderOptions::default(),
            seed: 0,
            yaw_step_degrees: 10.0,
        }
    }
}

/// What a frame was taken doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameKind {
    /// Turning in place at `cell`.
    Turn,
    /// Walking from `cell` to `to`.
    Walk,
}

/// One frame of a walk, with its truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WalkFrame {
    pub kind: FrameKind,
    /// (column, row) of the cell turned in or walked from.
    pub cell: (usize, usize),
    /// The cell walked to.
    pub to: Option<(usize, usize)>,
    /// The pose rendered from.
    pub rendered: CameraPose,
    /// The pose the tracker recorded (what the capture files hold).
    pub recorded: CameraPose,
    /// Exposure gain applied to the pixels, when changed.
    pub gain: Option<f64>,
    /// Length of the horizontal motion blur, pixels, when blurred.
    pub blur: Option<u32>,
}

impl WalkFrame {
    /// The robot's version of this frame (the odometry layout): no roll and the renderer's
    /// pitch exactly, rendered and recorded.
    pub fn robot(&self) -> (CameraPose, CameraPose) {
        let level = |pose: &CameraPose| CameraPose {
            pitch_degrees: f64::from(PITCH_DEGREES),
            roll_degrees: 0.0,
            ..*pose
        };
        (level(&self.rendered), level(&self.recorded))
    }
}

/// A drawn walk.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Walk {
    pub frames: Vec<WalkFrame>,
    /// Cells turned in, in visiting order.
    pub visited: Vec<(usize, usize)>,
    /// Free cells with no frame: the ones left out (and any the walk cannot reach).
    pub skipped: Vec<(usize, usize)>,
    /// Neighbouring cells walked between (the depth-first tree), each pair once.
    pub walked: Vec<[(usize, usize); 2]>,
}

/// A standard normal deviate (Box–Muller).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A generator for one purpose of a seed: the streams keep the walk, the gauge and the
/// per-frame draws apart.
pub(crate) fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7761_6c6b_u64);
    rng.set_stream(stream);
    rng
}

const WALK_STREAM: u64 = 1;

fn neighbours(plan: &Plan, (c, r): (usize, usize)) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(4);
    for (dc, dr) in [(0i64, -1i64), (1, 0), (0, 1), (-1, 0)] {
        let (nc, nr) = (c as i64 + dc, r as i64 + dr);
        if plan.cell(nc, nr).is_free() {
            out.push((nc as usize, nr as usize));
        }
    }
    out
}

/// Whether `cells` (a subset of the free cells, flagged per plan cell) are all connected.
fn connected(plan: &Plan, keep: &[bool], start: (usize, usize)) -> bool {
    let w = plan.width();
    let total = keep.iter().filter(|k| **k).count();
    let mut seen = vec![false; keep.len()];
    let mut stack = vec![start];
    seen[start.1 * w + start.0] = true;
    let mut count = 0;
    while let Some(cell) = stack.pop() {
        count += 1;
        for n in neighbours(plan, cell) {
            let i = n.1 * w + n.0;
            if keep[i] && !seen[i] {
                seen[i] = true;
                stack.push(n);
            }
        }
    }
    count == total
}

/// Draws the cells left out (about [`SKIP_FRACTION`], at least one from 8 free cells up),
/// each only where the rest stays connected; returns the per-cell "kept" flags.
fn draw_skipped(plan: &Plan, free: &[(usize, usize)], rng: &mut ChaCha8Rng) -> Vec<bool> {
    let w = plan.width();
    let mut keep = vec![false; w * plan.height()];
    for &(c, r) in free {
        keep[r * w + c] = true;
    }
    let want = if free.len() < 8 {
        0
    } else {
        ((free.len() as f64 * SKIP_FRACTION).round() as usize).max(1)
    };
    let mut candidates = free.to_vec();
    candidates.shuffle(rng);
    let mut skipped = 0;
    for (c, r) in candidates {
        if skipped == want {
            break;
        }
        keep[r * w + c] = false;
        let other = free.iter().copied().find(|&(oc, or)| keep[or * w + oc]);
        if other.is_some_and(|o| connected(plan, &keep, o)) {
            skipped += 1;
        } else {
            keep[r * w + c] = true;
        }
    }
    keep
}

/// A pose near `base`, with the hand's jitter of height, pitch and roll.
fn hand_pose(x: f64, z: f64, yaw: f64, rng: &mut ChaCha8Rng) -> CameraPose {
    CameraPose {
        x,
        z,
        height: f64::from(EYE) + rng.gen_range(-HEIGHT_JITTER..=HEIGHT_JITTER),
        yaw_degrees: yaw,
        pitch_degrees: f64::from(PITCH_DEGREES) + rng.gen_range(-PITCH_JITTER..=PITCH_JITTER),
        roll_degrees: rng.gen_range(-ROLL_JITTER..=ROLL_JITTER),
    }
}

/// What a tracker records for a rendered pose.
fn tracked(pose: &CameraPose, rng: &mut ChaCha8Rng) -> CameraPose {
    CameraPose {
        x: pose.x + TRACK_SIGMA_M * gauss(rng),
        z: pose.z + TRACK_SIGMA_M * gauss(rng),
        height: pose.height + TRACK_SIGMA_M * gauss(rng),
        yaw_degrees: pose.yaw_degrees + TRACK_SIGMA_DEGREES * gauss(rng),
        pitch_degrees: pose.pitch_degrees + TRACK_SIGMA_DEGREES * gauss(rng),
        roll_degrees: pose.roll_degrees + TRACK_SIGMA_DEGREES * gauss(rng),
    }
}

/// Builds frames one by one, drawing each one's noise, exposure and blur.
struct Recorder {
    rng: ChaCha8Rng,
    frames: Vec<WalkFrame>,
}

impl Recorder {
    fn push(
        &mut self,
        kind: FrameKind,
        cell: (usize, usize),
        to: Option<(usize, usize)>,
        rendered: CameraPose,
    ) {
        let rng = &mut self.rng;
        let recorded = tracked(&rendered, rng);
        let gain = rng
            .gen_bool(GAIN_FRACTION)
            .then(|| rng.gen_range(0.75..=1.3));
        let blur = rng.gen_bool(BLUR_FRACTION).then(|| rng.gen_range(5..=9));
        self.frames.push(WalkFrame {
            kind,
            cell,
            to,
            rendered,
            recorded,
            gain,
            blur,
        });
    }

    /// A slow full turn in place at `spot`, starting from `yaw`.
    fn turn(&mut self, cell: (usize, usize), spot: (f64, f64), yaw: f64, step: f64) {
        let count = (360.0 / step - 1e-9).ceil().max(1.0) as usize;
        let sense = if self.rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        for k in 0..count {
            let jitter = 0.15 * step * gauss(&mut self.rng);
            let yaw = yaw + sense * (k as f64 * step + jitter);
            let x = spot.0 + 0.005 * gauss(&mut self.rng);
            let z = spot.1 + 0.005 * gauss(&mut self.rng);
            let pose = hand_pose(x, z, yaw, &mut self.rng);
            self.push(FrameKind::Turn, cell, None, pose);
        }
    }

    /// Two or three frames walking from one spot to the next; returns the walking heading.
    fn walk(
        &mut self,
        from: ((usize, usize), (f64, f64)),
        to: ((usize, usize), (f64, f64)),
    ) -> f64 {
        let ((a, (ax, az)), (b, (bx, bz))) = (from, to);
        let heading = (bx - ax).atan2(bz - az).to_degrees();
        let count = self.rng.gen_range(2..=3);
        for k in 1..=count {
            let f = k as f64 / (count + 1) as f64;
            let x = ax + (bx - ax) * f + 0.01 * gauss(&mut self.rng);
            let z = az + (bz - az) * f + 0.01 * gauss(&mut self.rng);
            let yaw = heading + 3.0 * gauss(&mut self.rng);
            let pose = hand_pose(x, z, yaw, &mut self.rng);
            self.push(FrameKind::Walk, a, Some(b), pose);
        }
        heading
    }
}

/// Draws the walk of a plan (see the module's documentation); `yaw_step_degrees` is clamped
/// to 1..=90.
pub fn plan_walk(plan: &Plan, seed: u64, yaw_step_degrees: f64) -> Walk {
    let step = if yaw_step_degrees.is_finite() {
        yaw_step_degrees.clamp(1.0, 90.0)
    } else {
        10.0
    };
    let mut rng = stream(seed, WALK_STREAM);
    let free = plan.free_cells();
    let w = plan.width();
    let keep = draw_skipped(plan, &free, &mut rng);
    let kept: Vec<(usize, usize)> = free
        .iter()
        .copied()
        .filter(|&(c, r)| keep[r * w + c])
        .collect();
    let spots: Vec<(f64, f64)> = (0..w * plan.height())
        .map(|i| {
            let (x, z) = plan.position(i % w, (i / w).min(plan.height() - 1));
            let dx = STAND_SIGMA * gauss(&mut rng);
            let dz = STAND_SIGMA * gauss(&mut rng);
            (f64::from(x) + dx, f64::from(z) + dz)
        })
        .collect();
    let spot = |(c, r): (usize, usize)| ((c, r), spots[r * w + c]);
    let start = kept[rng.gen_range(0..kept.len())];
    let mut recorder = Recorder {
        rng,
        frames: Vec::new(),
    };
    let mut visited_flag = vec![false; keep.len()];
    let mut visited = vec![start];
    let mut walked = Vec::new();
    visited_flag[start.1 * w + start.0] = true;
    let start_yaw = recorder.rng.gen_range(0.0..360.0);
    recorder.turn(start, spots[start.1 * w + start.0], start_yaw, step);
    let mut path = vec![start];
    while let Some(&here) = path.last() {
        let mut next: Vec<(usize, usize)> = neighbours(plan, here)
            .into_iter()
            .filter(|&(c, r)| keep[r * w + c] && !visited_flag[r * w + c])
            .collect();
        next.shuffle(&mut recorder.rng);
        if let Some(&to) = next.first() {
            let heading = recorder.walk(spot(here), spot(to));
            visited_flag[to.1 * w + to.0] = true;
            visited.push(to);
            walked.push([here, to]);
            recorder.turn(to, spots[to.1 * w + to.0], heading, step);
            path.push(to);
        } else {
            path.pop();
            // Walk back to the parent, unless everything has been seen.
            if let Some(&parent) = path.last() {
                if visited.len() < kept.len() {
                    recorder.walk(spot(here), spot(parent));
                }
            }
        }
    }
    let skipped = free
        .iter()
        .copied()
        .filter(|&(c, r)| !visited_flag[r * w + c])
        .collect();
    Walk {
        frames: recorder.frames,
        visited,
        skipped,
        walked,
    }
}

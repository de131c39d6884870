//! `hausr bench capture`: a room captured as a person with a phone would walk it, built into
//! a scene, learned there and walked on the room's exact grid. For each method: trained from
//! scratch on the captured scene (a job with no settings) and read on the exact grid, beside
//! the same run trained on the exact grid itself; and fine-tuned into the captured scene from
//! a checkpoint trained over other rooms, read on the exact grid at marks in CPU-minutes.
//! Goals are given as the exact room's views, matched to the captured states as `/goals`
//! matches an uploaded photograph.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::domain::DEFAULT_RESOLUTION;
use crate::env::goal_match::{GoalViews, MAX_TURN_PHOTOS};
use crate::scene::capture::{self, compare, BuildOptions, Files};
use crate::scene::render::{self, RenderOptions};
use crate::scene::walk::{self, WalkFormats, WalkOptions};
use crate::scene::{Action, Scene};
use crate::train::Room;

/// A capture layout to walk and build.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CaptureLayout {
    Nerfstudio,
    Colmap,
    Odometry,
}

impl CaptureLayout {
    pub fn name(self) -> &'static str {
        match self {
            CaptureLayout::Nerfstudio => "nerfstudio",
            CaptureLayout::Colmap => "colmap",
            CaptureLayout::Odometry => "odometry",
        }
    }

    fn formats(self) -> WalkFormats {
        WalkFormats {
            nerfstudio: self == CaptureLayout::Nerfstudio,
            colmap: self == CaptureLayout::Colmap,
            odometry: self == CaptureLayout::Odometry,
            colmap_binary: false,
        }
    }
}

/// One build of a walk: how long it took and how it compares with the exact grid.
#[derive(Debug, Clone, Serialize)]
pub struct BuildRow {
    pub layout: String,
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub render_seconds: f64,
    pub build_seconds: f64,
    pub states: usize,
    /// Views of all states (the best and the other candidates kept).
    pub views: usize,
    pub exact_states: usize,
    pub comparison: compare::Comparison,
    /// Every exact view the capture has a state for, matched as a goal photo is (the one rule,
    /// at the server's resolution): how many named their own state, and how many were refused
    /// as too near two states.
    pub goal_photos: usize,
    pub goals_matched_own: usize,
    pub goals_ambiguous: usize,
    /// The same photos at [`DARKER`] their brightness, as another exposure takes them: how
    /// many named their own state.
    pub goals_matched_own_darker: usize,
    /// Every such exact view sent as a goal photographed as a turn ([`TURNS`] photos).
    pub turns: Vec<TurnMatches>,
}

/// Goal photos sent as a turn of `photos`: how many named their own state, how many were
/// refused as too near two states, and how many named another state.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TurnMatches {
    pub photos: usize,
    pub own: usize,
    pub refused: usize,
    pub wrong: usize,
}

/// The turns of goal photos the build table matches beside one photo.
pub const TURNS: [usize; 2] = [2, MAX_TURN_PHOTOS];

/// The photos of exact state `state` taken as a goal's turn: its view, then the view after
/// each right turn.
pub fn turn_photos(exact: &Scene, state: usize, photos: usize) -> Vec<image::RgbImage> {
    std::iter::successors(Some(state), |&s| Some(exact.step(s, Action::TurnRight)))
        .take(photos)
        .map(|s| exact.view(s).clone())
        .collect()
}

/// The brightness of the goal photos taken at another exposure.
pub const DARKER: f32 = 0.8;

/// A room, walked and built.
pub struct CapturedRoom {
    pub exact: Arc<Scene>,
    pub captured: Arc<Scene>,
    pub row: BuildRow,
}

/// Renders the random room `seed` and a walk of it in `layout`, and builds the walk, keeping
/// up to `max_views` views a state.
pub fn capture_room(
    seed: u64,
    cells: std::ops::RangeInclusive<usize>,
    layout: CaptureLayout,
    size: (u32, u32),
    yaw_step: f64,
    max_views: usize,
) -> anyhow::Result<CapturedRoom> {
    let options = RenderOptions {
        seed,
        width: size.0,
        height: size.1,
        ..RenderOptions::default()
    };
    let plan = render::rooms::random_plan(seed, cells)?;
    let exact = Arc::new(render::render_scene(
        &plan,
        &format!("random-{seed}"),
        &options,
    )?);
    let started = Instant::now();
    let (files, summary) = walk::render(
        render::rooms::RANDOM_LAYOUT,
        &plan,
        &WalkOptions {
            render: options,
            seed,
            yaw_step_degrees: yaw_step,
        },
        layout.formats(),
    )?;
    let render_seconds = started.elapsed().as_secs_f64();
    let prefix = format!("{}/", layout.name());
    let files: Files = files
        .into_iter()
        .filter_map(|(name, bytes)| name.strip_prefix(&prefix).map(|n| (n.to_string(), bytes)))
        .collect();
    let build_options = BuildOptions {
        name: Some(format!("captured-{seed}")),
        width: size.0,
        height: size.1,
        meters_per_unit: (layout == CaptureLayout::Colmap)
            .then_some(summary.colmap.meters_per_unit),
        max_views,
        ..BuildOptions::default()
    };
    let walked = Walked {
        layout: layout.name(),
        frames: summary.frames,
        render_seconds,
    };
    built_room(exact, &files, &build_options, walked)
}

/// A capture someone else made (`walk`, a folder `hausr scene from-capture` reads) and the
/// exact grid of its room (`exact`, a scene of the same camera), built at the exact grid's
/// view size as a job with no settings builds it, keeping up to `max_views` views a state.
pub fn load_room(
    walk: &std::path::Path,
    exact: &std::path::Path,
    max_views: usize,
) -> anyhow::Result<CapturedRoom> {
    let exact = Arc::new(Scene::load(exact)?);
    let files = capture::files_from_dir(walk)?;
    let (width, height) = exact.view_size();
    let build_options = BuildOptions {
        name: Some(format!("captured-{}", exact.name())),
        width,
        height,
        max_views,
        ..BuildOptions::default()
    };
    let walked = Walked {
        layout: "walk",
        frames: files.keys().filter(|name| is_image(name)).count(),
        render_seconds: 0.0,
    };
    built_room(exact, &files, &build_options, walked)
}

fn is_image(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    [".jpg", ".jpeg", ".png"].iter().any(|e| lower.ends_with(e)) && !lower.contains("depth")
}

/// Where a capture's frames came from, for its build's row.
struct Walked {
    layout: &'static str,
    frames: usize,
    render_seconds: f64,
}

/// Builds `files`, compares the scene with `exact` and matches every exact view as a goal.
fn built_room(
    exact: Arc<Scene>,
    files: &Files,
    build_options: &BuildOptions,
    walked: Walked,
) -> anyhow::Result<CapturedRoom> {
    let started = Instant::now();
    let name = build_options.name.clone().unwrap_or_default();
    let built = capture::build(&name, files, build_options, &mut |_, _| {})?;
    let build_seconds = started.elapsed().as_secs_f64();
    let comparison = compare::compare(&built.scene, &exact);
    let [goal_photos, goals_matched_own, goals_ambiguous, goals_matched_own_darker] =
        match_every_view(&built.scene, &exact, &comparison);
    let turns = TURNS
        .iter()
        .map(|&photos| match_every_turn(&built.scene, &exact, &comparison, photos))
        .collect();
    let row = BuildRow {
        layout: walked.layout.into(),
        width: build_options.width,
        height: build_options.height,
        frames: walked.frames,
        render_seconds: walked.render_seconds,
        build_seconds,
        states: built.scene.len(),
        views: built.scene.total_views(),
        exact_states: exact.len(),
        comparison,
        goal_photos,
        goals_matched_own,
        goals_ambiguous,
        goals_matched_own_darker,
        turns,
    };
    Ok(CapturedRoom {
        exact,
        captured: Arc::new(built.scene),
        row,
    })
}

/// Each exact view that has a captured counterpart, matched against the captured scene as a
/// goal photo is: [views, matched to their own state, refused as ambiguous, matched to their
/// own state at [`DARKER`] the brightness].
fn match_every_view(
    captured: &Scene,
    exact: &Scene,
    comparison: &compare::Comparison,
) -> [usize; 4] {
    let views = GoalViews::new(captured, DEFAULT_RESOLUTION);
    let own = |m: &crate::env::goal_match::GoalMatch, state: usize| {
        usize::from(m.best.state == state && !m.ambiguous())
    };
    let mut counts = [0; 4];
    for (state, counterpart) in comparison.to_exact.iter().enumerate() {
        let Some(e) = *counterpart else { continue };
        let m = views.match_image(exact.view(e));
        let mut darker = exact.view(e).clone();
        for v in darker.iter_mut() {
            *v = (f32::from(*v) * DARKER).round() as u8;
        }
        counts[0] += 1;
        counts[1] += own(&m, state);
        counts[2] += usize::from(m.ambiguous());
        counts[3] += own(&views.match_image(&darker), state);
    }
    counts
}

/// Each exact view that has a captured counterpart, sent with the views after its right turns
/// as a goal's turn of `photos`, matched against the captured scene.
fn match_every_turn(
    captured: &Scene,
    exact: &Scene,
    comparison: &compare::Comparison,
    photos: usize,
) -> TurnMatches {
    let views = GoalViews::new(captured, DEFAULT_RESOLUTION);
    let mut counts = TurnMatches {
        photos,
        own: 0,
        refused: 0,
        wrong: 0,
    };
    for (state, counterpart) in comparison.to_exact.iter().enumerate() {
        let Some(e) = *counterpart else { continue };
        let m = views.match_turn(&turn_photos(exact, e, photos));
        if m.ambiguous() {
            counts.refused += 1;
        } else if m.best.state == state {
            counts.own += 1;
        } else {
            counts.wrong += 1;
        }
    }
    counts
}

/// Goals of the exact room (spread over those the capture has and whose photo the rule does
/// not refuse), and the captured states that their views match by the one goal-matching rule,
/// as a photographed goal is matched.
pub struct MatchedGoals {
    pub exact_trained: Vec<usize>,
    pub exact_unseen: Vec<usize>,
    pub captured_trained: Vec<usize>,
    pub captured_unseen: Vec<usize>,
    /// Goals whose match is the captured state at the same cell and heading.
    pub correct: usize,
}

pub fn match_goals(
    room: &CapturedRoom,
    trained: usize,
    unseen: usize,
    photos: usize,
) -> MatchedGoals {
    let to_exact = &room.row.comparison.to_exact;
    let views = GoalViews::new(&room.captured, DEFAULT_RESOLUTION);
    let matched = |e: usize| views.match_turn(&turn_photos(&room.exact, e, photos));
    // A photo the rule refuses as two places is one a user would take again: not a goal.
    let uncovered: Vec<usize> = (0..room.exact.len())
        .filter(|&e| !to_exact.contains(&Some(e)) || matched(e).ambiguous())
        .collect();
    let exact_trained = super::learn::spread_goals(&room.exact, trained, &uncovered);
    let mut skip = uncovered.clone();
    skip.extend(&exact_trained);
    let exact_unseen = super::learn::spread_goals(&room.exact, unseen, &skip);
    let states =
        |goals: &[usize]| -> Vec<usize> { goals.iter().map(|&g| matched(g).best.state).collect() };
    let (captured_trained, captured_unseen) = (states(&exact_trained), states(&exact_unseen));
    let correct = exact_trained
        .iter()
        .chain(&exact_unseen)
        .zip(captured_trained.iter().chain(&captured_unseen))
        .filter(|(e, c)| to_exact[**c] == Some(**e))
        .count();
    MatchedGoals {
        exact_trained,
        exact_unseen,
        captured_trained,
        captured_unseen,
        correct,
    }
}

/// The captured room as the room trained in, and the exact room as where it is read.
pub fn rooms(room: &CapturedRoom, goals: &MatchedGoals) -> (Room, Room) {
    let captured = Room {
        held_out_goals: goals.captured_unseen.clone(),
        ..Room::new(
            "captured",
            room.captured.clone(),
            goals.captured_trained.clone(),
        )
    };
    let exact = Room {
        held_out_goals: goals.exact_unseen.clone(),
        ..Room::new("exact", room.exact.clone(), goals.exact_trained.clone())
    };
    (captured, exact)
}

pub fn build_header() -> String {
    "layout      size      frames  render s  build s  ms/frame | states (exact) matched  views/state | transitions equal  extra  missing | view diff median  p95 | nearest own | goal photos own  refused  wrong  own at 0.8× | turn of 2 own  wrong | turn of 4 own  wrong".into()
}

pub fn format_build_row(r: &BuildRow) -> String {
    let c = &r.comparison;
    format!(
        "{:<10} {:>4}×{:<4} {:>6}  {:>8.1}  {:>7.2}  {:>8.2} | {:>6} ({:>5}) {:>7}  {:>11.2} | {:>8}/{:<8} {:>5}  {:>7} | {:>16.1} {:>4.1} | {:>10.0}% | {:>14.1}%  {:>7}  {:>5}  {:>10.1}%{}",
        r.layout,
        r.width,
        r.height,
        r.frames,
        r.render_seconds,
        r.build_seconds,
        r.build_seconds * 1e3 / r.frames.max(1) as f64,
        r.states,
        r.exact_states,
        c.matched,
        r.views as f64 / r.states.max(1) as f64,
        c.transitions_equal,
        c.transitions,
        c.extra_moves,
        c.missing_moves,
        c.view_difference[0],
        c.view_difference[1],
        c.views_nearest_own * 100.0,
        r.goals_matched_own as f64 * 100.0 / r.goal_photos.max(1) as f64,
        r.goals_ambiguous,
        r.goal_photos - r.goals_matched_own - r.goals_ambiguous,
        r.goals_matched_own_darker as f64 * 100.0 / r.goal_photos.max(1) as f64,
        r.turns
            .iter()
            .map(|t| format!(
                " | {:>12.1}%  {:>5}",
                t.own as f64 * 100.0 / r.goal_photos.max(1) as f64,
                t.wrong
            ))
            .collect::<String>()
    )
}

/// "Arrived" as a job trained on the capture fits it, read over the exact grid's (state, goal)
/// pairs: each trained goal's exact view against every exact view, as evaluation on the exact
/// grid calls it.
#[derive(Debug, Clone, Serialize)]
pub struct ArrivalOnExact {
    pub max_distance: f64,
    /// On the pairs it was fitted on.
    pub fitted_precision: Option<f64>,
    pub fitted_recall: Option<f64>,
    /// Of the exact states called arrived for a goal, the share that is the goal (the mean
    /// over the goals); the share of goals whose own view is called.
    pub pair_precision: f64,
    pub pair_recall: f64,
}

pub fn arrival_on_exact(
    room: &CapturedRoom,
    goals: &MatchedGoals,
    resolution: u32,
    preprocessing: u32,
) -> Option<ArrivalOnExact> {
    use crate::env::{arrival, SceneFrames};
    let captured = SceneFrames::at_version(&room.captured, resolution, preprocessing);
    let calibration = arrival::calibrate(
        &room.captured,
        &captured,
        preprocessing,
        &goals.captured_trained,
    )?;
    let exact = SceneFrames::at_version(&room.exact, resolution, preprocessing);
    // Per goal (as evaluation's `pair_precision` is): the states called, and whether it is one.
    let per_goal: Vec<(usize, bool)> = (goals.exact_trained.iter())
        .map(|&goal| {
            let called = (0..exact.state_count()).filter(|&state| {
                calibration.arrived(arrival::frame_distance(
                    exact.frame(state),
                    exact.frame(goal),
                ))
            });
            let called: Vec<usize> = called.collect();
            (called.len(), called.contains(&goal))
        })
        .collect();
    let precisions: Vec<f64> = (per_goal.iter().filter(|g| g.0 > 0))
        .map(|&(called, own)| f64::from(u8::from(own)) / called as f64)
        .collect();
    Some(ArrivalOnExact {
        max_distance: calibration.max_distance,
        fitted_precision: calibration.precision,
        fitted_recall: calibration.recall,
        pair_precision: precisions.iter().sum::<f64>() / precisions.len().max(1) as f64,
        pair_recall: per_goal.iter().filter(|g| g.1).count() as f64 / per_goal.len().max(1) as f64,
    })
}

//! `POST /act`: one step of a trained policy for a robot. The body names the model
//! (`checkpoint`, or `scene` for its newest trained checkpoint), the last four views and the
//! goal; the answer is π over the four actions, the chosen action and V.
//!
//! Two ways to send the views:
//! - `frames`: four base64 PNG/JPEG images of any size, oldest first. Each is decoded straight
//!   to the training preprocessing's frame on a blocking thread: a JPEG's luma plane only,
//!   scaled in the DCT domain, then resized as training views are ([`crate::env::decode`]).
//! - `frames_raw` (or `frames` as one string): one base64 block of `4×R×R` bytes, the four
//!   frames already preprocessed to 8-bit grayscale at the model's resolution `R`, row-major,
//!   oldest first. The fast path: it only costs a base64 decode on the request path.
//!
//! A multi-room checkpoint has a branch per room beside a scene-independent one: `scene` (a
//! scene id) picks the branch of that room, or the scene-independent one for a room it never
//! saw; without it, the request goes through the checkpoint's only room or the
//! scene-independent branch. A one-room checkpoint serves only its own room. With `scene` and
//! no `checkpoint`, the newest trained checkpoint that knows the scene answers.
//!
//! The goal is a goal id (`"goal": "<uuid>"` or `{"goal_id": …}`), a state of the checkpoint's
//! scene (`{"state": 26}`), or an image (`"goal": "<base64>"` or `{"image": …}`). Its siamese
//! embedding is cached per model, so after the first request a goal costs nothing.
//!
//! `checkpoint` is a checkpoint id or an alias (`PUT /aliases/{name}`); the answer says which
//! checkpoint answered and why that one (`chosen_by`).
//!
//! Episodes ([`crate::infer::episodes`]): `"episode": "new"` on a full request starts one and
//! the answer carries its id; each later step sends `{"episode": id, "frame": …}` (or
//! `frame_raw`, one `R×R` frame) and nothing else. An episode this server does not know (idle
//! too long, or started on another replica or before a restart) is `404`: start it again.
//!
//! The first-frame rule: a robot that has only one frame so far sends it as `frame` (or
//! `frame_raw`): it stands for all four, as training fills the window with the start view.
//!
//! An image goal is matched against the checkpoint's rooms (the request's room, when it names
//! one) by the one goal-matching rule, once per image and room; the answer says the match
//! (`goal_match`). A goal the rule names no place for is answered with a `warnings` entry, or
//! refused (`422`) when the request sets `"strict_goal": true`.
//!
//! Every answer says whether the robot has arrived (`arrived`, with `arrival`: the probability,
//! the threshold and the checkpoint's calibration it comes from).
//!
//! Everything is checked before the model sees it; every refusal is a problem document naming
//! the field at fault.

use std::sync::Arc;

use axum::extract::State;
use axum::routing::post;
use axum::Json;
use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use rand::distributions::{Distribution, WeightedIndex};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::error::{decode_failed, join_error};
use super::extract::ApiJson;
use super::images::decode_frame;
use super::{ApiError, AppState, Routes};
use crate::domain::RoomRoute;
use crate::env::preprocess_view;
use crate::infer::episodes::Episode;
use crate::infer::goal_check::{GoalCheck, GoalRefusal};
use crate::infer::{Goal, GoalKey, InferError, LoadedModel, Served};

mod planner;
use crate::nets::STACK;
use crate::scene::Action;
use crate::store::{Id, StoreError};

pub fn router() -> Routes {
    Routes::new().route("/act", post(act))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActRequest {
    #[serde(default)]
    pub checkpoint: Option<String>,
    /// The room the robot is in (a scene id): picks the branch, and the scene goal states and
    /// goal ids are of. Alone, it also picks the checkpoint (the scene's newest trained one).
    #[serde(default)]
    pub scene: Option<String>,
    /// Four base64 images, or one base64 block of raw frames.
    #[serde(default)]
    pub frames: Option<Value>,
    #[serde(default)]
    pub frames_raw: Option<String>,
    /// One view: the newest of an episode's step, or a robot's first (standing for all four).
    #[serde(default)]
    pub frame: Option<String>,
    /// One preprocessed frame, `R×R` bytes, base64.
    #[serde(default)]
    pub frame_raw: Option<String>,
    /// `"new"` starts an episode; an episode id makes this a step of it.
    #[serde(default)]
    pub episode: Option<String>,
    #[serde(default)]
    pub goal: Option<Value>,
    /// Sample the action from π instead of taking the most probable one.
    #[serde(default)]
    pub sample: bool,
    /// Refuse (`422`) an image goal that the goal-matching rule names no place of the
    /// checkpoint's rooms for, instead of answering with a warning.
    #[serde(default)]
    pub strict_goal: bool,
    /// On an episode's step: the action the robot took since the last answer, when it was not
    /// the one answered (a planner's belief follows it; a network ignores it).
    #[serde(default)]
    pub taken: Option<String>,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct ActResponse {
    /// π over `move_forward`, `move_backward`, `turn_left`, `turn_right`.
    pub probabilities: [f32; 4],
    pub action: String,
    /// The critic's value (`null` for a planner, which has none).
    pub value: Option<f32>,
    /// Whether the robot is at its goal: `arrival.probability ≥ arrival.threshold`.
    pub arrived: bool,
    pub arrival: ArrivalAnswer,
    /// The checkpoint that answered (the one chosen when the request named a scene or alias).
    pub checkpoint: Id,
    /// Why that checkpoint: `checkpoint` (named by id), `alias '<name>'`, or the scene rule.
    pub chosen_by: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alias: Option<String>,
    /// The episode this step belongs to (when the request started or continued one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode: Option<Id>,
    /// The room asked for, when the request named one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<Id>,
    /// Whether the checkpoint was trained in that room (else it answered zero-shot, through
    /// its scene-independent branch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene_known: Option<bool>,
    /// Where an image goal is, by the goal-matching rule (on a window request or an
    /// episode's start; its steps keep the goal they started with).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_match: Option<GoalMatchAnswer>,
    /// What the robot should know that did not stop the answer: an image goal that names
    /// no place (sent with `strict_goal`, it is refused instead).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// A planner's belief: where it believes the robot is, and how sure it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub localisation: Option<LocalisationAnswer>,
}

/// Where a planner believes the robot is.
#[derive(Debug, Serialize, Deserialize)]
pub struct LocalisationAnswer {
    /// The most likely state of the planner's scene, and the belief it holds (0–1).
    pub state: usize,
    pub confidence: f32,
    /// The belief in the goal's state, and the goal's state.
    pub goal_belief: f32,
    pub goal_state: usize,
    /// The newest frame's distance to its nearest state's views (0–255, normalised frames).
    pub nearest_distance: f32,
    /// Whether the frame matched no state (another room, a covered lens): the belief was
    /// left as it was.
    pub far: bool,
    /// Whether the action was chosen to tell likely states apart rather than to approach.
    pub exploring: bool,
}

/// The state an image goal matched, in which room, and how clearly.
#[derive(Debug, Serialize, Deserialize)]
pub struct GoalMatchAnswer {
    /// `matched`, `ambiguous` (two states fit about as well), `no_match` (no room has a view
    /// near enough) or `unchecked` (no room of the checkpoint is stored).
    pub verdict: String,
    #[serde(default)]
    pub scene: Option<Id>,
    #[serde(default)]
    pub state: Option<usize>,
    /// Mean absolute difference (0–255, brightness and contrast normalised) of the goal and
    /// the state's nearest view.
    #[serde(default)]
    pub distance: Option<f32>,
    /// The largest distance that still matches in that room.
    pub max_distance: f32,
    /// The nearest other state of the room.
    #[serde(default)]
    pub runner_up: Option<RunnerUpAnswer>,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct RunnerUpAnswer {
    pub state: usize,
    pub distance: f32,
}

/// The arrival signal of an answer and the calibration it comes from.
#[derive(Debug, Serialize, Deserialize)]
pub struct ArrivalAnswer {
    pub probability: f64,
    pub threshold: f64,
    /// Mean absolute difference (0–255) between the newest frame and the goal's.
    pub distance: f64,
    /// `arrived` iff `distance ≤ max_distance` (where the probability is the threshold).
    pub max_distance: f64,
    /// What the signal is computed from (`frame-distance`).
    pub signal: String,
    /// Whether the checkpoint carries its own calibration, fitted on its trained goals when it
    /// was written; `false`: written before arrival was calibrated, served with the fallback.
    pub calibrated: bool,
    /// `false` when no threshold reached precision 0.95 on the views it was fitted on, so that
    /// `arrived` is the most precise call those views allowed and a robot should confirm it;
    /// absent for checkpoints fitted before this was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reached_target_precision: Option<bool>,
}

impl From<InferError> for ApiError {
    fn from(error: InferError) -> ApiError {
        match error {
            InferError::Unknown(detail) | InferError::Invalid(detail) => {
                ApiError::Unprocessable(detail)
            }
            InferError::Busy {
                detail,
                retry_after,
            } => ApiError::Unavailable {
                detail,
                retry_after: Some(retry_after),
            },
            InferError::Internal(detail) => ApiError::Internal(detail),
        }
    }
}

/// The views as sent.
enum Frames {
    Images(Vec<String>),
    Raw(String),
    /// One view standing for all four (the first-frame rule).
    OneImage(String),
    OneRaw(String),
}

/// The goal as sent.
enum GoalSpec {
    Id(Id),
    State(u32),
    Image(String),
}

async fn act(
    State(state): State<AppState>,
    ApiJson(request): ApiJson<ActRequest>,
) -> Result<Json<ActResponse>, ApiError> {
    match request.episode.as_deref() {
        None | Some("new") if request.taken.is_some() => Err(unprocessable(
            "\"taken\" says what the robot did since an episode's last answer: send it on a step of an episode (\"episode\": its id), not on a request that starts one",
        )),
        None | Some("new") => start(state, request).await,
        Some(text) => {
            let id = text.parse::<Id>().map_err(|_| {
                unprocessable(format!(
                    "\"episode\": '{text}' is neither \"new\" (to start an episode) nor an episode id (a UUID)"
                ))
            })?;
            step(state, id, request).await
        }
    }
}

/// A request that names its model, goal and window (and may start an episode).
async fn start(state: AppState, request: ActRequest) -> Result<Json<ActResponse>, ApiError> {
    let frames = parse_frames(
        request.frames,
        request.frames_raw,
        request.frame,
        request.frame_raw,
    )?;
    let goal = parse_goal(request.goal)?;
    let scene = request
        .scene
        .as_deref()
        .map(|text| body_id("scene", text))
        .transpose()?;
    let (checkpoint, chosen_by, alias) =
        choose_checkpoint(&state, request.checkpoint, scene).await?;
    let model = match state.inference.served(checkpoint).await? {
        Served::Model(model) => model,
        Served::Planner(planner) => {
            // A planner walks only the scene it maps: a scene named is its own (checked there).
            let chosen = Chosen::starting(checkpoint, chosen_by, alias, scene, scene.map(|_| true));
            let start = planner::Start {
                frames,
                goal,
                new_episode: request.episode.as_deref() == Some("new"),
                strict_goal: request.strict_goal,
            };
            return planner::start(&state, planner, start, chosen).await;
        }
    };
    let resolution = model.resolution();
    let room = match scene {
        Some(scene) => Some(room_route(&state, &model, scene).await?),
        None => None,
    };
    let route = room.as_ref().map_or(0, |r| r.route);
    // The scene goal states and goal ids are of.
    let goal_scene = scene.or(model.scene);

    // The goal first: it is cached after the first request, and a bad one should not cost
    // four image decodes.
    let (goal_key, goal) = resolve_goal(&state, &model, goal_scene, scene.is_some(), goal).await?;
    let goal_check = match &goal_key {
        GoalKey::Image(image) => Some(check_image_goal(&state, &model, scene, image).await?),
        _ => None,
    };
    let warnings = match goal_check.as_ref().and_then(GoalCheck::explain) {
        Some(refusal) if request.strict_goal => {
            return Err(unprocessable(format!("\"strict_goal\": {refusal}")))
        }
        Some(refusal) => vec![refusal],
        None => Vec::new(),
    };
    let goal_frame: Arc<[u8]> = match &goal {
        Goal::Cached(cached) => cached.frame.clone(),
        Goal::Frame { frame, .. } => frame.as_slice().into(),
    };
    let frame_len = (resolution as usize).pow(2);
    let pixels = window_pixels(&state, frames, resolution).await?;
    let window: Vec<Arc<[u8]>> = pixels.chunks_exact(frame_len).map(Arc::from).collect();
    let answer = model.act(pixels, goal, route).await?;
    let episode = match request.episode.as_deref() {
        Some("new") => Some(
            state.inference.episodes().start(Episode::new(
                checkpoint,
                chosen_by.clone(),
                alias.clone(),
                scene,
                room.as_ref().map(|r| r.known),
                route,
                goal_key,
                goal_frame,
                window
                    .try_into()
                    .map_err(|_| ApiError::Internal("a window of the wrong length".into()))?,
            )),
        ),
        _ => None,
    };
    let mut answer = respond(
        &model,
        answer,
        request.sample,
        Chosen {
            checkpoint,
            chosen_by,
            alias,
            scene,
            scene_known: room.as_ref().map(|r| r.known),
            episode,
        },
    )?;
    answer.0.goal_match = goal_check.as_ref().map(goal_match_answer);
    answer.0.warnings = warnings;
    Ok(answer)
}

/// The four frames of a window request (one view repeated for a first frame), `4×R×R`. The raw
/// path is decoded here: a base64 decode of ~50 kB is tens of microseconds, less than a hop to
/// the blocking pool. Images are decoded on blocking threads.
async fn window_pixels(
    state: &AppState,
    frames: Frames,
    resolution: u32,
) -> Result<Vec<u8>, ApiError> {
    Ok(match frames {
        Frames::Raw(text) => {
            let pixels = decode_base64("frames_raw", &text)?;
            check_raw_len(&pixels, resolution)?;
            pixels
        }
        Frames::Images(images) => image_frames(state, images, resolution).await?,
        Frames::OneRaw(text) => one_raw("frame_raw", &text, resolution)?.repeat(STACK as usize),
        Frames::OneImage(text) => one_image(state, text, resolution)
            .await?
            .repeat(STACK as usize),
    })
}

/// The checkpoint a request names (by id or alias) or its room's newest, why it was chosen,
/// and the alias that named it.
async fn choose_checkpoint(
    state: &AppState,
    checkpoint: Option<String>,
    scene: Option<Id>,
) -> Result<(Id, String, Option<String>), ApiError> {
    Ok(match (checkpoint, scene) {
        (Some(text), _) => match text.parse::<Id>() {
            Ok(id) => (id, "checkpoint".to_owned(), None),
            Err(_) => {
                let id = state.inference.resolve_alias(&text).await?;
                (id, format!("alias '{text}'"), Some(text))
            }
        },
        (None, Some(scene)) => (
            state.inference.newest_for_scene(scene).await?,
            format!("scene: the newest checkpoint holding a policy trained in scene {scene} (finished ones first); name \"checkpoint\" or an alias to pin one"),
            None,
        ),
        (None, None) => {
            return Err(unprocessable(
                "\"checkpoint\" (a checkpoint id or an alias) or \"scene\" (a scene id, for its newest trained checkpoint) is required",
            ))
        }
    })
}

/// Matches an image goal in the request's room, or else in every room of the checkpoint.
async fn check_image_goal(
    state: &AppState,
    model: &LoadedModel,
    scene: Option<Id>,
    image: &Arc<str>,
) -> Result<GoalCheck, ApiError> {
    let rooms: Vec<Id> = match scene {
        Some(scene) => vec![scene],
        None if model.meta.scenes.is_empty() => model.scene.into_iter().collect(),
        None => model
            .meta
            .scenes
            .iter()
            .filter_map(|room| room.key.parse().ok())
            .collect(),
    };
    let bytes = || decode_base64("goal", image).map_err(|e| InferError::Invalid(e.to_string()));
    let max_distance = state.settings.goal_match_max_distance;
    Ok(state
        .inference
        .check_image_goal(&rooms, image, bytes, max_distance)
        .await?)
}

fn goal_match_answer(check: &GoalCheck) -> GoalMatchAnswer {
    let verdict = match check.refusal {
        None => "matched",
        Some(GoalRefusal::Ambiguous) => "ambiguous",
        Some(GoalRefusal::NoRoomHasIt) => "no_match",
        Some(GoalRefusal::NoRoomStored) => "unchecked",
    };
    let matched = check.matched.as_ref();
    GoalMatchAnswer {
        verdict: verdict.to_owned(),
        scene: matched.map(|(scene, _)| *scene),
        state: matched.map(|(_, m)| m.best.state),
        distance: matched.map(|(_, m)| m.best.distance),
        max_distance: check.max_distance,
        runner_up: matched
            .and_then(|(_, m)| m.runner_up)
            .map(|r| RunnerUpAnswer {
                state: r.state,
                distance: r.distance,
            }),
    }
}

/// A step of an episode: its newest frame only.
async fn step(state: AppState, id: Id, request: ActRequest) -> Result<Json<ActResponse>, ApiError> {
    let named: Vec<&str> = [
        ("checkpoint", request.checkpoint.is_some()),
        ("scene", request.scene.is_some()),
        ("goal", request.goal.is_some()),
        ("frames", request.frames.is_some()),
        ("frames_raw", request.frames_raw.is_some()),
        ("strict_goal", request.strict_goal),
    ]
    .into_iter()
    .filter_map(|(field, given)| given.then_some(field))
    .collect();
    if !named.is_empty() {
        return Err(unprocessable(format!(
            "a step of episode {id} sends only \"frame\" or \"frame_raw\" (its checkpoint, room and goal were named when it started, its window is kept here); got {}",
            named.join(", ")
        )));
    }
    if let Some(name) = &request.taken {
        planner::parse_action(name)?;
    }
    let Some(mut episode) = state.inference.episodes().get(id) else {
        return Err(ApiError::NotFound(format!(
            "episode {id} is unknown to this server: it was idle over {} s, was pushed out by newer episodes, or was started on another replica or before a restart; start it again with its four latest frames and \"episode\": \"new\"",
            state.inference.episodes().idle().as_secs()
        )));
    };
    let model = match state.inference.served(episode.checkpoint).await? {
        Served::Model(model) => model,
        Served::Planner(planner) => {
            let frame = planner::Step {
                frame: request.frame,
                frame_raw: request.frame_raw,
                taken: request.taken,
            };
            return planner::step(&state, planner, id, episode, frame).await;
        }
    };
    let resolution = model.resolution();
    let frame: Arc<[u8]> = step_frame(&state, id, request.frame, request.frame_raw, resolution)
        .await?
        .into();
    if frame.len() != (resolution as usize).pow(2) {
        return Err(unprocessable(format!(
            "the frame has {} pixels; episode {id}'s checkpoint takes {resolution}×{resolution}",
            frame.len()
        )));
    }
    episode.push(frame);
    let goal = match model.cached_goal(&episode.goal) {
        Some(cached) => Goal::Cached(cached),
        None => Goal::Frame {
            key: episode.goal.clone(),
            frame: episode.goal_frame.to_vec(),
        },
    };
    let answer = model.act(episode.window(), goal, episode.route).await?;
    let chosen = Chosen::of_episode(id, &episode);
    state.inference.episodes().update(id, episode);
    respond(&model, answer, request.sample, chosen)
}

/// A step's newest view at `resolution`: `"frame"` (a base64 PNG/JPEG) or `"frame_raw"`.
async fn step_frame(
    state: &AppState,
    id: Id,
    frame: Option<String>,
    frame_raw: Option<String>,
    resolution: u32,
) -> Result<Vec<u8>, ApiError> {
    match (frame, frame_raw) {
        (Some(_), Some(_)) => Err(unprocessable("give \"frame\" or \"frame_raw\", not both")),
        (Some(text), None) => one_image(state, text, resolution).await,
        (None, Some(text)) => one_raw("frame_raw", &text, resolution),
        (None, None) => Err(unprocessable(format!(
            "a step of episode {id} needs its newest view: \"frame\" (a base64 PNG/JPEG) or \"frame_raw\" (base64 of {resolution}×{resolution} grayscale bytes)"
        ))),
    }
}

/// Which checkpoint answered, and for what.
struct Chosen {
    checkpoint: Id,
    chosen_by: String,
    alias: Option<String>,
    scene: Option<Id>,
    scene_known: Option<bool>,
    episode: Option<Id>,
}

impl Chosen {
    /// A request's choice before any episode is started.
    fn starting(
        checkpoint: Id,
        chosen_by: String,
        alias: Option<String>,
        scene: Option<Id>,
        scene_known: Option<bool>,
    ) -> Chosen {
        Chosen {
            checkpoint,
            chosen_by,
            alias,
            scene,
            scene_known,
            episode: None,
        }
    }

    /// A step's choice: the one its episode started with.
    fn of_episode(id: Id, episode: &Episode) -> Chosen {
        Chosen {
            checkpoint: episode.checkpoint,
            chosen_by: episode.chosen_by.clone(),
            alias: episode.alias.clone(),
            scene: episode.scene,
            scene_known: episode.scene_known,
            episode: Some(id),
        }
    }
}

fn respond(
    model: &LoadedModel,
    answer: crate::infer::Answer,
    sample: bool,
    chosen: Chosen,
) -> Result<Json<ActResponse>, ApiError> {
    let output = answer.output;
    let probabilities = output.probabilities;
    let checkpoint = chosen.checkpoint;
    if probabilities.iter().any(|p| !p.is_finite()) {
        return Err(ApiError::Internal(format!(
            "checkpoint {checkpoint} produced non-finite probabilities {probabilities:?}"
        )));
    }
    let index = if sample {
        WeightedIndex::new(probabilities)
            .map_err(|e| ApiError::Internal(format!("cannot sample from {probabilities:?}: {e}")))?
            .sample(&mut rand::thread_rng())
    } else {
        argmax(&probabilities)
    };
    let arrival = answer.arrival;
    Ok(Json(ActResponse {
        probabilities,
        action: Action::ALL[index].name().to_owned(),
        value: Some(output.value),
        arrived: arrival.arrived,
        arrival: ArrivalAnswer {
            probability: arrival.probability,
            threshold: model.arrival.threshold,
            distance: arrival.distance,
            max_distance: model.arrival.max_distance,
            signal: model.arrival.signal.clone(),
            calibrated: model.meta.arrival.is_some(),
            reached_target_precision: model.arrival.reached_target_precision,
        },
        checkpoint,
        chosen_by: chosen.chosen_by,
        alias: chosen.alias,
        episode: chosen.episode,
        scene: chosen.scene,
        scene_known: chosen.scene_known,
        goal_match: None,
        warnings: Vec::new(),
        localisation: None,
    }))
}

/// One raw frame, `R×R` bytes.
fn one_raw(field: &str, text: &str, resolution: u32) -> Result<Vec<u8>, ApiError> {
    let pixels = decode_base64(field, text)?;
    let frame = (resolution as usize).pow(2);
    if pixels.len() != frame {
        return Err(unprocessable(format!(
            "{field} holds {} bytes; this checkpoint takes one frame of {resolution}×{resolution} 8-bit grayscale, {frame} bytes",
            pixels.len()
        )));
    }
    Ok(pixels)
}

/// One image, through the frame cache.
async fn one_image(state: &AppState, text: String, resolution: u32) -> Result<Vec<u8>, ApiError> {
    let cache = state.inference.frames();
    let key = cache.key(resolution, &text);
    if let Some(frame) = cache.get(&key) {
        return Ok(frame.to_vec());
    }
    let frame: Arc<[u8]> = state
        .inference
        .decode(move || image_frame("frame", &text, resolution))
        .await
        .map_err(decode_failed)??
        .into();
    cache.insert(key, frame.clone());
    Ok(frame.to_vec())
}

/// The branch a request in room `scene` acts through. A room the checkpoint never saw goes
/// through its scene-independent branch; a checkpoint of one room has none, and serves only
/// that room.
async fn room_route(
    state: &AppState,
    model: &LoadedModel,
    scene: Id,
) -> Result<RoomRoute, ApiError> {
    let meta = &model.meta;
    let key = scene.to_string();
    let route = RoomRoute::of(meta, Some(&key));
    let own = meta.scenes.is_empty() && model.scene == Some(scene);
    let unknown_here = if meta.scenes.is_empty() {
        !own
    } else {
        !route.known && !meta.has_room_branches()
    };
    if unknown_here {
        let known: Vec<String> = if meta.scenes.is_empty() {
            model
                .scene
                .iter()
                .map(|s| format!("{s} ('{}')", meta.scene_name))
                .collect()
        } else {
            meta.scenes
                .iter()
                .map(|r| format!("{} ('{}')", r.key, r.name))
                .collect()
        };
        return Err(unprocessable(format!(
            "\"scene\": checkpoint {} was trained in one room and has no scene-independent branch for scene {scene}; the scenes it knows: {}",
            model.id,
            if known.is_empty() {
                "none recorded (its scene has been deleted)".to_owned()
            } else {
                known.join(", ")
            }
        )));
    }
    if !route.known {
        // Zero-shot: the room must exist for its goals to mean anything.
        state.store.scene(scene).await.map_err(|e| match e {
            StoreError::NotFound { .. } => {
                unprocessable(format!("\"scene\": scene {scene} does not exist"))
            }
            other => other.into(),
        })?;
    }
    Ok(if own {
        RoomRoute {
            route: 0,
            known: true,
            room: Some(0),
        }
    } else {
        route
    })
}

/// The first index of the largest probability (ties go to the lower action index, as
/// `argmax` in evaluation does).
pub fn argmax(probabilities: &[f32; 4]) -> usize {
    let mut best = 0;
    for (i, p) in probabilities.iter().enumerate() {
        if *p > probabilities[best] {
            best = i;
        }
    }
    best
}

fn unprocessable(detail: impl Into<String>) -> ApiError {
    ApiError::Unprocessable(detail.into())
}

fn body_id(field: &str, text: &str) -> Result<Id, ApiError> {
    text.parse().map_err(|_| {
        unprocessable(format!(
            "\"{field}\": '{text}' is not an id (expected a UUID)"
        ))
    })
}

fn parse_frames(
    frames: Option<Value>,
    raw: Option<String>,
    frame: Option<String>,
    frame_raw: Option<String>,
) -> Result<Frames, ApiError> {
    let given = [
        frames.is_some(),
        raw.is_some(),
        frame.is_some(),
        frame_raw.is_some(),
    ];
    if given.iter().filter(|g| **g).count() > 1 {
        return Err(unprocessable(
            "give \"frames\" or \"frames_raw\" (or one view alone as \"frame\" or \"frame_raw\"), not both",
        ));
    }
    if let Some(frame) = frame {
        return Ok(Frames::OneImage(frame));
    }
    if let Some(frame) = frame_raw {
        return Ok(Frames::OneRaw(frame));
    }
    match (frames, raw) {
        (Some(_), Some(_)) => Err(unprocessable("give \"frames\" or \"frames_raw\", not both")),
        (None, Some(raw)) => Ok(Frames::Raw(raw)),
        (Some(Value::String(raw)), None) => Ok(Frames::Raw(raw)),
        (Some(Value::Array(items)), None) => {
            if items.len() != STACK as usize {
                return Err(unprocessable(format!(
                    "\"frames\" must hold {STACK} images (the last four views, oldest first), got {}",
                    items.len()
                )));
            }
            items
                .into_iter()
                .enumerate()
                .map(|(index, item)| match item {
                    Value::String(text) => Ok(text),
                    other => Err(unprocessable(format!(
                        "frames[{index}] must be a base64 PNG or JPEG string, got {}",
                        json_kind(&other)
                    ))),
                })
                .collect::<Result<Vec<_>, _>>()
                .map(Frames::Images)
        }
        (Some(other), None) => Err(unprocessable(format!(
            "\"frames\" must be an array of {STACK} base64 images or one base64 string of raw frames, got {}",
            json_kind(&other)
        ))),
        (None, None) => Err(unprocessable(
            "the views are required: \"frames\" (4 base64 PNG/JPEG images, oldest first), \"frames_raw\" (base64 of 4×R×R grayscale bytes), or a first view alone as \"frame\" or \"frame_raw\"",
        )),
    }
}

fn parse_goal(goal: Option<Value>) -> Result<GoalSpec, ApiError> {
    let from_text = |text: String| match text.parse::<Id>() {
        Ok(id) => GoalSpec::Id(id),
        Err(_) => GoalSpec::Image(text),
    };
    match goal {
        None => Err(unprocessable(
            "\"goal\" is required: a goal id, {\"goal_id\": …}, {\"state\": n} or a base64 PNG/JPEG image",
        )),
        Some(Value::String(text)) => Ok(from_text(text)),
        Some(Value::Object(mut fields)) if fields.len() == 1 => {
            let (key, value) = fields.iter_mut().next().map(|(k, v)| (k.clone(), v.take())).expect("one field");
            match (key.as_str(), value) {
                ("goal_id", Value::String(text)) => body_id("goal.goal_id", &text).map(GoalSpec::Id),
                ("image", Value::String(text)) => Ok(GoalSpec::Image(text)),
                ("state", Value::Number(n)) => n
                    .as_u64()
                    .and_then(|n| u32::try_from(n).ok())
                    .map(GoalSpec::State)
                    .ok_or_else(|| unprocessable(format!("goal.state must be a state number, got {n}"))),
                (key @ ("goal_id" | "image" | "state"), other) => Err(unprocessable(format!(
                    "goal.{key} has the wrong type ({})",
                    json_kind(&other)
                ))),
                (other, _) => Err(unprocessable(format!(
                    "unknown goal field '{other}': expected goal_id, state or image"
                ))),
            }
        }
        Some(other) => Err(unprocessable(format!(
            "\"goal\" must be a goal id, a base64 image, or an object with one of goal_id, state, image; got {}",
            json_kind(&other)
        ))),
    }
}

fn json_kind(value: &Value) -> &'static str {
    match value {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Base64 (standard alphabet, padded), optionally as a `data:` URL as browsers make them.
fn decode_base64(field: &str, text: &str) -> Result<Vec<u8>, ApiError> {
    let payload = match text.strip_prefix("data:") {
        Some(rest) => rest.split_once(";base64,").map_or(text, |(_, data)| data),
        None => text,
    };
    // SIMD decoding: the 64 KB of a raw-frames request decode 5× faster than with `base64`,
    // which a server answering thousands of requests a second feels. Its errors say nothing
    // of where, so a failure is decoded again by `base64` for a message that does.
    base64_simd::STANDARD
        .decode_to_vec(payload)
        .or_else(|_| BASE64.decode(payload))
        .map_err(|e| unprocessable(format!("{field} is not valid base64: {e}")))
}

fn check_raw_len(pixels: &[u8], resolution: u32) -> Result<(), ApiError> {
    let frame = (resolution as usize).pow(2);
    if pixels.len() != STACK as usize * frame {
        return Err(unprocessable(format!(
            "frames_raw holds {} bytes; this checkpoint takes {STACK} frames of {resolution}×{resolution} 8-bit grayscale, {} bytes",
            pixels.len(),
            STACK as usize * frame
        )));
    }
    Ok(())
}

/// A base64 image → the training preprocessing at `resolution`. Blocking.
fn image_frame(field: &str, text: &str, resolution: u32) -> Result<Vec<u8>, ApiError> {
    let bytes = decode_base64(field, text)?;
    if bytes.is_empty() {
        return Err(unprocessable(format!(
            "{field} is empty: expected a PNG or JPEG image"
        )));
    }
    decode_frame(&bytes, resolution).map_err(|e| match e {
        ApiError::UnsupportedMediaType(detail) | ApiError::Unprocessable(detail) => {
            unprocessable(format!("{field}: {detail}"))
        }
        other => other,
    })
}

/// The four views preprocessed, oldest first. Views sent before come from the frame cache (a
/// hit costs one keyed hash of the text); the others are decoded side by side on the decoding
/// threads, so a lone robot's new views use every core.
async fn image_frames(
    state: &AppState,
    images: Vec<String>,
    resolution: u32,
) -> Result<Vec<u8>, ApiError> {
    let cache = state.inference.frames();
    let mut frames: Vec<Option<Arc<[u8]>>> = Vec::with_capacity(images.len());
    let mut pending = Vec::new();
    for (index, text) in images.into_iter().enumerate() {
        let key = cache.key(resolution, &text);
        match cache.get(&key) {
            Some(frame) => frames.push(Some(frame)),
            None => {
                frames.push(None);
                let decode = state
                    .inference
                    .decode(move || image_frame(&format!("frames[{index}]"), &text, resolution));
                pending.push(async move { (index, key, decode.await) });
            }
        }
    }
    // Side by side; every decode is awaited, so a bad frame leaves no work running unseen, and
    // the lowest-numbered bad frame is the one reported.
    for (index, key, decoded) in futures::future::join_all(pending).await {
        let frame: Arc<[u8]> = decoded.map_err(decode_failed)??.into();
        cache.insert(key, frame.clone());
        frames[index] = Some(frame);
    }
    let mut pixels = Vec::with_capacity(STACK as usize * (resolution as usize).pow(2));
    for frame in frames.into_iter().flatten() {
        pixels.extend_from_slice(&frame);
    }
    Ok(pixels)
}

/// The goal as the model takes it: cached features, or a frame to embed.
async fn resolve_goal(
    state: &AppState,
    model: &Arc<LoadedModel>,
    scene: Option<Id>,
    asked_scene: bool,
    goal: GoalSpec,
) -> Result<(GoalKey, Goal), ApiError> {
    let key = match &goal {
        GoalSpec::Id(id) => GoalKey::Id(*id),
        GoalSpec::State(s) => match scene {
            Some(scene) => GoalKey::State(scene, *s),
            None => {
                return Err(unprocessable(format!(
                    "checkpoint {}'s scene has been deleted, so a goal state names nothing; send the goal as an image",
                    model.id
                )))
            }
        },
        GoalSpec::Image(text) => GoalKey::Image(text.as_str().into()),
    };
    if let Some(cached) = model.cached_goal(&key) {
        return Ok((key, Goal::Cached(cached)));
    }
    let resolution = model.resolution();
    let frame = match goal {
        GoalSpec::Image(text) => state
            .inference
            .decode(move || image_frame("goal", &text, resolution))
            .await
            .map_err(decode_failed)??,
        GoalSpec::Id(id) => {
            let goal = state.store.goal(id).await.map_err(|e| match e {
                StoreError::NotFound { .. } => unprocessable(format!("goal {id} does not exist")),
                other => other.into(),
            })?;
            // Without a scene, a goal of any room the checkpoint trained in.
            let in_room = scene == Some(goal.scene)
                || (!asked_scene && model.meta.room(&goal.scene.to_string()).is_some());
            if asked_scene && !in_room {
                return Err(unprocessable(format!(
                    "goal {id} is a goal of scene {}, but the request is in scene {}",
                    goal.scene,
                    scene.map_or_else(String::new, |s| s.to_string())
                )));
            }
            if !in_room {
                return Err(unprocessable(match model.scene {
                    Some(scene) => format!(
                        "goal {id} is a goal of scene {}, but checkpoint {} was trained on scene {scene}",
                        goal.scene, model.id
                    ),
                    None => format!(
                        "checkpoint {}'s scene has been deleted, so goal ids cannot be checked against it; send the goal as an image",
                        model.id
                    ),
                }));
            }
            scene_frame(state, model, goal.scene, goal.state).await?
        }
        GoalSpec::State(goal_state) => {
            let scene = scene.ok_or_else(|| {
                unprocessable(format!(
                    "checkpoint {}'s scene has been deleted, so a goal state names nothing; send the goal as an image",
                    model.id
                ))
            })?;
            scene_frame(state, model, scene, goal_state).await?
        }
    };
    Ok((key.clone(), Goal::Frame { key, frame }))
}

/// A state's view of a stored scene, preprocessed as in training.
async fn scene_frame(
    state: &AppState,
    model: &LoadedModel,
    scene: Id,
    goal_state: u32,
) -> Result<Vec<u8>, ApiError> {
    state.store.scene(scene).await.map_err(|e| match e {
        StoreError::NotFound { .. } => unprocessable(format!(
            "scene {scene} of checkpoint {} has been deleted",
            model.id
        )),
        other => other.into(),
    })?;
    let loaded = state.scenes.get(scene).await?;
    let states = loaded.scene.len();
    if goal_state as usize >= states {
        return Err(unprocessable(format!(
            "goal state {goal_state} is not in scene {scene} (states 0..{})",
            states - 1
        )));
    }
    let resolution = model.resolution();
    tokio::task::spawn_blocking(move || {
        preprocess_view(loaded.scene.view(goal_state as usize), resolution)
    })
    .await
    .map_err(join_error)
}

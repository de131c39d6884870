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
//! This route checks the body's shape and answers; the request is resolved and answered in
//! [`crate::infer::act`]. Everything is checked before the model sees it; every refusal is a
//! problem document naming the field at fault.

use axum::extract::State;
use axum::routing::post;
use axum::Json;
use serde::Deserialize;
use serde_json::Value;

use super::extract::ApiJson;
use super::{ApiError, AppState, Routes};
use crate::infer::act::{self, ActResponse, Frames, GoalSpec, Start, Step};
use crate::nets::STACK;
use crate::scene::Action;
use crate::store::Id;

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

async fn act(
    State(state): State<AppState>,
    ApiJson(request): ApiJson<ActRequest>,
) -> Result<Json<ActResponse>, ApiError> {
    let answer = match request.episode.as_deref() {
        None | Some("new") if request.taken.is_some() => return Err(unprocessable(
            "\"taken\" says what the robot did since an episode's last answer: send it on a step of an episode (\"episode\": its id), not on a request that starts one",
        )),
        None | Some("new") => {
            let max_distance = state.settings.goal_match_max_distance;
            act::start(&state.inference, max_distance, start_request(request)?).await?
        }
        Some(text) => {
            let id = text.parse::<Id>().map_err(|_| {
                unprocessable(format!(
                    "\"episode\": '{text}' is neither \"new\" (to start an episode) nor an episode id (a UUID)"
                ))
            })?;
            act::step(&state.inference, step_request(id, request)?).await?
        }
    };
    Ok(Json(answer))
}

/// A request that names its model, goal and window (and may start an episode), its fields'
/// shapes checked.
fn start_request(request: ActRequest) -> Result<Start, ApiError> {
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
    Ok(Start {
        checkpoint: request.checkpoint,
        scene,
        frames,
        goal,
        new_episode: request.episode.as_deref() == Some("new"),
        strict_goal: request.strict_goal,
        sample: request.sample,
    })
}

/// A step of episode `id`: its newest frame only (and what the robot took, if not the answer).
fn step_request(id: Id, request: ActRequest) -> Result<Step, ApiError> {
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
    Ok(Step {
        episode: id,
        frame: request.frame,
        frame_raw: request.frame_raw,
        taken: request.taken.as_deref().map(parse_action).transpose()?,
        sample: request.sample,
    })
}

/// An action's name as `/act` answers it.
fn parse_action(name: &str) -> Result<Action, ApiError> {
    Action::from_name(name).ok_or_else(|| {
        unprocessable(format!(
            "\"taken\": '{name}' is not an action (move_forward, move_backward, turn_left or turn_right)"
        ))
    })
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

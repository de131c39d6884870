//! `/scenes/{id}/goals`: register a goal by state number (`{"state": 26}`) or by image (a raw
//! PNG/JPEG body or a multipart file, or a turn of up to four multipart files, each taken after
//! a right turn in place), matched to the scene's views; list them.

use axum::extract::{FromRequest, Path, Request, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Json;
use serde::{Deserialize, Serialize};

use super::error::join_error;
use super::extract::{is_content_type, parse_id, ApiJson, Uploads};
use super::images::{decode_images, encode_png, match_goal};
use super::{ApiError, AppState, Routes};
use crate::env::goal_match::{max_distance_in, MAX_TURN_PHOTOS};
use crate::scene::Pose;
use crate::store::goals::{GoalRecord, GoalSource, NewGoal};

pub fn router() -> Routes {
    Routes::new().route("/scenes/{id}/goals", get(list_goals).post(add_goal))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StateGoal {
    state: u32,
}

/// A goal with where it is; registered from an image, the answer also names the runner-up
/// (the nearest other state) and its distance.
#[derive(Serialize)]
struct GoalView {
    #[serde(flatten)]
    goal: GoalRecord,
    pose: Pose,
    #[serde(skip_serializing_if = "Option::is_none")]
    runner_up: Option<RunnerUp>,
    /// The photos it was matched from (1, or a turn of up to four).
    #[serde(skip_serializing_if = "Option::is_none")]
    photos: Option<usize>,
}

#[derive(Serialize)]
struct RunnerUp {
    state: usize,
    distance: f32,
}

#[derive(Serialize)]
struct GoalList {
    goals: Vec<GoalView>,
}

/// What a goal request carries.
enum GoalBody {
    State(u32),
    /// One photo, or a turn of them.
    Images(Vec<axum::body::Bytes>),
}

async fn read_goal_body(request: Request) -> Result<GoalBody, ApiError> {
    if is_content_type(request.headers(), "application/json") {
        let ApiJson(StateGoal { state }) = ApiJson::from_request(request, &()).await?;
        return Ok(GoalBody::State(state));
    }
    let Uploads(files) = Uploads::from_request(request, &()).await?;
    if files.len() > MAX_TURN_PHOTOS {
        return Err(ApiError::Unprocessable(format!(
            "{} images: a goal is one photo, or a turn of at most {MAX_TURN_PHOTOS} (each after a right turn in place)",
            files.len()
        )));
    }
    Ok(GoalBody::Images(files))
}

async fn add_goal(
    State(state): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Response, ApiError> {
    let scene_id = parse_id("scene", &id)?;
    let record = state.store.scene(scene_id).await?;
    let (mut runner_up, mut photos) = (None, None);
    let new_goal = match read_goal_body(request).await? {
        GoalBody::State(goal_state) => {
            if goal_state >= record.states {
                return Err(ApiError::Unprocessable(format!(
                    "state {goal_state} is not in scene {scene_id} (states are 0..{})",
                    record.states - 1
                )));
            }
            NewGoal {
                scene: scene_id,
                state: goal_state,
                source: GoalSource::State,
                match_distance: None,
                image_png: None,
            }
        }
        GoalBody::Images(files) => {
            photos = Some(files.len());
            let loaded = state.scenes.get(scene_id).await?;
            let max_distance =
                max_distance_in(&loaded.scene, state.settings.goal_match_max_distance);
            let (matched, png) = tokio::task::spawn_blocking(move || {
                let images = decode_images(&files)?;
                let matched = match_goal(&loaded, &images, max_distance)?;
                Ok::<_, ApiError>((matched, encode_png(&images[0])?))
            })
            .await
            .map_err(join_error)??;
            runner_up = matched.runner_up.map(|r| RunnerUp {
                state: r.state,
                distance: r.distance,
            });
            NewGoal {
                scene: scene_id,
                state: matched.best.state as u32,
                source: GoalSource::Image,
                match_distance: Some(f64::from(matched.best.distance)),
                image_png: Some(png),
            }
        }
    };
    let (goal, created) = state.store.add_goal(new_goal).await?;
    let view = GoalView {
        runner_up,
        photos,
        ..goal_view(&state, goal).await?
    };
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let location = format!("/scenes/{scene_id}/goals");
    Ok((status, [(header::LOCATION, location)], Json(view)).into_response())
}

async fn list_goals(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<GoalList>, ApiError> {
    let scene_id = parse_id("scene", &id)?;
    state.store.scene(scene_id).await?;
    let mut goals = Vec::new();
    for goal in state.store.goals(scene_id).await? {
        goals.push(goal_view(&state, goal).await?);
    }
    Ok(Json(GoalList { goals }))
}

async fn goal_view(state: &AppState, goal: GoalRecord) -> Result<GoalView, ApiError> {
    let loaded = state.scenes.get(goal.scene).await?;
    let pose = loaded.scene.pose(goal.state as usize);
    Ok(GoalView {
        goal,
        pose,
        runner_up: None,
        photos: None,
    })
}

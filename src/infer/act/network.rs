//! `/act` answered by a network: the room's branch, the goal as the model takes it, the window
//! of frames, the model's answer, and episodes of it started and stepped.

use std::sync::Arc;

use super::answer::{goal_match_answer, respond, ActResponse, Chosen};
use super::error::{refused, ActError};
use super::frames::{step_frame, window_pixels};
use super::goal;
use super::request::{Start, Step};
use crate::domain::RoomRoute;
use crate::infer::episodes::Episode;
use crate::infer::goal_check::GoalCheck;
use crate::infer::{Goal, GoalKey, InferenceService, LoadedModel};
use crate::store::{Id, StoreError};

/// A request's answer from `model`, which `chosen` says why answers (and may start an
/// episode of it).
pub(super) async fn start(
    service: &InferenceService,
    max_distance: f32,
    model: Arc<LoadedModel>,
    request: Start,
    mut chosen: Chosen,
) -> Result<ActResponse, ActError> {
    let format = model.format();
    let scene = request.scene;
    let room = match scene {
        Some(scene) => Some(room_route(service, &model, scene).await?),
        None => None,
    };
    let route = room.as_ref().map_or(0, |r| r.route);
    chosen.scene_known = room.as_ref().map(|r| r.known);
    // The scene goal states and goal ids are of.
    let goal_scene = scene.or(model.scene);

    // The goal first: it is cached after the first request, and a bad one should not cost
    // four image decodes.
    let (goal_key, goal) =
        goal::resolve(service, &model, goal_scene, scene.is_some(), request.goal).await?;
    let goal_check = match &goal_key {
        GoalKey::Image(image) => {
            Some(goal::check_image(service, max_distance, &model, scene, image).await?)
        }
        _ => None,
    };
    let warnings = match goal_check.as_ref().and_then(GoalCheck::explain) {
        Some(refusal) if request.strict_goal => {
            return Err(refused(format!("\"strict_goal\": {refusal}")))
        }
        Some(refusal) => vec![refusal],
        None => Vec::new(),
    };
    let goal_frame: Arc<[u8]> = match &goal {
        Goal::Cached(cached) => cached.frame.clone(),
        Goal::Frame { frame, .. } => frame.as_slice().into(),
    };
    let pixels = window_pixels(service, request.frames, format).await?;
    let window: Vec<Arc<[u8]>> = pixels.chunks_exact(format.bytes()).map(Arc::from).collect();
    let answer = model.act(pixels, goal, route).await?;
    if request.new_episode {
        let episode = Episode::new(
            chosen.checkpoint,
            chosen.chosen_by.clone(),
            chosen.alias.clone(),
            chosen.scene,
            chosen.scene_known,
            route,
            goal_key,
            goal_frame,
            window
                .try_into()
                .map_err(|_| ActError::Internal("a window of the wrong length".into()))?,
        );
        chosen.episode = Some(service.episodes().start(episode));
    }
    let mut answer = respond(&model, answer, request.sample, chosen)?;
    answer.goal_match = goal_check.as_ref().map(goal_match_answer);
    answer.warnings = warnings;
    Ok(answer)
}

/// A step of `episode`, which `model` answers: its newest frame pushed onto the window.
pub(super) async fn step(
    service: &InferenceService,
    model: Arc<LoadedModel>,
    mut episode: Episode,
    request: Step,
) -> Result<ActResponse, ActError> {
    let id = request.episode;
    let format = model.format();
    let frame: Arc<[u8]> = step_frame(service, id, request.frame, request.frame_raw, format)
        .await?
        .into();
    if frame.len() != format.bytes() {
        return Err(refused(format!(
            "the frame has {} bytes; episode {id}'s checkpoint takes one of {}",
            frame.len(),
            format.describe()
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
    service.episodes().update(id, episode);
    respond(&model, answer, request.sample, chosen)
}

/// The branch a request in room `scene` acts through. A room the checkpoint never saw goes
/// through its scene-independent branch; a checkpoint of one room has none, and serves only
/// that room.
async fn room_route(
    service: &InferenceService,
    model: &LoadedModel,
    scene: Id,
) -> Result<RoomRoute, ActError> {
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
        return Err(refused(format!(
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
        service.store().scene(scene).await.map_err(|e| match e {
            StoreError::NotFound { .. } => {
                refused(format!("\"scene\": scene {scene} does not exist"))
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

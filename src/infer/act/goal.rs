//! A network's goal resolved: a goal id, a state of the request's (or the checkpoint's) room, or
//! an image, as the model takes it (cached features, or a frame to embed), and where an image
//! goal is by the goal-matching rule.

use std::sync::Arc;

use super::error::{decode_failed, join_error, refused, ActError};
use super::frames::{decode_base64, image_frame};
use super::request::GoalSpec;
use crate::env::{preprocess_colour, preprocess_view};
use crate::infer::goal_check::GoalCheck;
use crate::infer::{Goal, GoalKey, InferError, InferenceService, LoadedModel};
use crate::store::{Id, StoreError};

/// The goal as the model takes it: cached features, or a frame to embed. `scene` is the room
/// goal states and goal ids are of; `asked_scene`, whether the request named it.
pub(super) async fn resolve(
    service: &InferenceService,
    model: &Arc<LoadedModel>,
    scene: Option<Id>,
    asked_scene: bool,
    goal: GoalSpec,
) -> Result<(GoalKey, Goal), ActError> {
    let key = match &goal {
        GoalSpec::Id(id) => GoalKey::Id(*id),
        GoalSpec::State(s) => match scene {
            Some(scene) => GoalKey::State(scene, *s),
            None => return Err(no_scene(model)),
        },
        GoalSpec::Image(text) => GoalKey::Image(text.as_str().into()),
    };
    if let Some(cached) = model.cached_goal(&key) {
        return Ok((key, Goal::Cached(cached)));
    }
    let format = model.format();
    let frame = match goal {
        GoalSpec::Image(text) => service
            .decode(move || image_frame("goal", &text, format))
            .await
            .map_err(decode_failed)??,
        GoalSpec::Id(id) => goal_id_frame(service, model, scene, asked_scene, id).await?,
        GoalSpec::State(goal_state) => {
            let scene = scene.ok_or_else(|| no_scene(model))?;
            scene_frame(service, model, scene, goal_state).await?
        }
    };
    Ok((key.clone(), Goal::Frame { key, frame }))
}

/// A goal state of a checkpoint whose scene is gone.
fn no_scene(model: &LoadedModel) -> ActError {
    refused(format!(
        "checkpoint {}'s scene has been deleted, so a goal state names nothing; send the goal as an image",
        model.id
    ))
}

/// The view of stored goal `id`, which must be a goal of the request's room (or, without one,
/// of a room the checkpoint trained in).
async fn goal_id_frame(
    service: &InferenceService,
    model: &LoadedModel,
    scene: Option<Id>,
    asked_scene: bool,
    id: Id,
) -> Result<Vec<u8>, ActError> {
    let goal = service.store().goal(id).await.map_err(|e| match e {
        StoreError::NotFound { .. } => refused(format!("goal {id} does not exist")),
        other => other.into(),
    })?;
    // Without a scene, a goal of any room the checkpoint trained in.
    let in_room = scene == Some(goal.scene)
        || (!asked_scene && model.meta.room(&goal.scene.to_string()).is_some());
    if asked_scene && !in_room {
        return Err(refused(format!(
            "goal {id} is a goal of scene {}, but the request is in scene {}",
            goal.scene,
            scene.map_or_else(String::new, |s| s.to_string())
        )));
    }
    if !in_room {
        return Err(refused(match model.scene {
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
    scene_frame(service, model, goal.scene, goal.state).await
}

/// A state's view of a stored scene, preprocessed as in training.
async fn scene_frame(
    service: &InferenceService,
    model: &LoadedModel,
    scene: Id,
    goal_state: u32,
) -> Result<Vec<u8>, ActError> {
    service.store().scene(scene).await.map_err(|e| match e {
        StoreError::NotFound { .. } => refused(format!(
            "scene {scene} of checkpoint {} has been deleted",
            model.id
        )),
        other => other.into(),
    })?;
    let loaded = service.scenes().get(scene).await?;
    let states = loaded.scene.len();
    if goal_state as usize >= states {
        return Err(refused(format!(
            "goal state {goal_state} is not in scene {scene} (states 0..{})",
            states - 1
        )));
    }
    let format = model.format();
    tokio::task::spawn_blocking(move || {
        let view = loaded.scene.view(goal_state as usize);
        if format.colour {
            preprocess_colour(view, format.resolution)
        } else {
            preprocess_view(view, format.resolution)
        }
    })
    .await
    .map_err(join_error)
}

/// Matches an image goal in the request's room, or else in every room of the checkpoint.
pub(super) async fn check_image(
    service: &InferenceService,
    max_distance: f32,
    model: &LoadedModel,
    scene: Option<Id>,
    image: &Arc<str>,
) -> Result<GoalCheck, ActError> {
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
    Ok(service
        .check_image_goal(&rooms, image, bytes, max_distance)
        .await?)
}

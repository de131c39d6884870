//! `/act` for planner checkpoints: the same request and answer as a network's, with the goal
//! taken to a state of the planner's scene and the answer's `localisation` saying where the
//! planner believes the robot is. A window request localises from its frames alone; an
//! episode carries the belief from step to step.

use std::sync::Arc;

use axum::Json;

use super::{
    decode_base64, image_frame, one_image, one_raw, unprocessable, ActResponse, ArrivalAnswer,
    Chosen, Frames, GoalMatchAnswer, GoalSpec, LocalisationAnswer,
};
use crate::api::error::ApiError;
use crate::api::AppState;
use crate::infer::episodes::Episode;
use crate::infer::planner::LoadedPlanner;
use crate::infer::{GoalKey, InferError};
use crate::nets::STACK;
use crate::planner::Decision;
use crate::scene::Action;
use crate::store::{Id, StoreError};

/// What a request that starts with a planner sent.
pub(super) struct Start {
    pub frames: Frames,
    pub goal: GoalSpec,
    pub new_episode: bool,
    pub strict_goal: bool,
}

/// What a step of a planner's episode sent.
pub(super) struct Step {
    pub frame: Option<String>,
    pub frame_raw: Option<String>,
    pub taken: Option<String>,
}

pub(super) async fn start(
    state: &AppState,
    planner: Arc<LoadedPlanner>,
    request: Start,
    mut chosen: Chosen,
) -> Result<Json<ActResponse>, ApiError> {
    if let Some(scene) = chosen.scene.filter(|s| *s != planner.scene) {
        return Err(unprocessable(format!(
            "\"scene\": planner checkpoint {} walks the scene it maps, {} ('{}'), not scene {scene}",
            planner.id, planner.scene, planner.file.scene_name
        )));
    }
    let (goal, goal_match, warnings) =
        goal_state(state, &planner, request.goal, request.strict_goal).await?;
    let resolution = planner.resolution();
    let frames: Vec<Vec<u8>> = match request.frames {
        Frames::Raw(text) => {
            let pixels = decode_base64("frames_raw", &text)?;
            super::check_raw_len(&pixels, resolution)?;
            pixels
                .chunks_exact((resolution as usize).pow(2))
                .map(<[u8]>::to_vec)
                .collect()
        }
        Frames::Images(images) => {
            let pixels = super::image_frames(state, images, resolution).await?;
            pixels
                .chunks_exact((resolution as usize).pow(2))
                .map(<[u8]>::to_vec)
                .collect()
        }
        Frames::OneRaw(text) => vec![one_raw("frame_raw", &text, resolution)?],
        Frames::OneImage(text) => vec![one_image(state, text, resolution).await?],
    };
    let views: Vec<&[u8]> = frames.iter().map(Vec::as_slice).collect();
    let (navigation, decision) = planner.map.localise_window(&views, goal);
    if request.new_episode {
        let newest: Arc<[u8]> = frames.last().expect("a frame").as_slice().into();
        let window: [Arc<[u8]>; STACK as usize] = std::array::from_fn(|_| newest.clone());
        let mut episode = Episode::new(
            chosen.checkpoint,
            chosen.chosen_by.clone(),
            chosen.alias.clone(),
            chosen.scene,
            chosen.scene_known,
            0,
            GoalKey::State(planner.scene, goal as u32),
            Arc::from(&[][..]),
            window,
        );
        episode.navigation = Some(navigation);
        chosen.episode = Some(state.inference.episodes().start(episode));
    }
    let mut answer = respond(&planner, &decision, goal, chosen);
    answer.goal_match = goal_match;
    answer.warnings = warnings;
    Ok(Json(answer))
}

pub(super) async fn step(
    state: &AppState,
    planner: Arc<LoadedPlanner>,
    id: Id,
    mut episode: Episode,
    request: Step,
) -> Result<Json<ActResponse>, ApiError> {
    let resolution = planner.resolution();
    let taken = request.taken.as_deref().map(parse_action).transpose()?;
    let frame = super::step_frame(state, id, request.frame, request.frame_raw, resolution).await?;
    let mut navigation = episode
        .navigation
        .take()
        .ok_or_else(|| ApiError::Internal(format!("episode {id} has no planner belief")))?;
    let decision = planner.map.step(&mut navigation, &frame, taken);
    let goal = navigation.goal;
    episode.navigation = Some(navigation);
    episode.push(frame.into());
    let chosen = Chosen::of_episode(id, &episode);
    state.inference.episodes().update(id, episode);
    Ok(Json(respond(&planner, &decision, goal, chosen)))
}

/// An action's name as `/act` answers it.
pub(super) fn parse_action(name: &str) -> Result<Action, ApiError> {
    Action::from_name(name).ok_or_else(|| {
        unprocessable(format!(
            "\"taken\": '{name}' is not an action (move_forward, move_backward, turn_left or turn_right)"
        ))
    })
}

/// The goal as a state of the planner's scene, with an image goal's match and warnings.
async fn goal_state(
    state: &AppState,
    planner: &LoadedPlanner,
    goal: GoalSpec,
    strict: bool,
) -> Result<(usize, Option<GoalMatchAnswer>, Vec<String>), ApiError> {
    let states = planner.map.states();
    let in_scene = |s: usize| {
        if s < states {
            Ok(s)
        } else {
            Err(unprocessable(format!(
                "goal state {s} is not in scene {} (states 0..{})",
                planner.scene,
                states - 1
            )))
        }
    };
    match goal {
        GoalSpec::State(s) => Ok((in_scene(s as usize)?, None, Vec::new())),
        GoalSpec::Id(id) => {
            let goal = state.store.goal(id).await.map_err(|e| match e {
                StoreError::NotFound { .. } => unprocessable(format!("goal {id} does not exist")),
                other => other.into(),
            })?;
            if goal.scene != planner.scene {
                return Err(unprocessable(format!(
                    "goal {id} is a goal of scene {}, but planner checkpoint {} maps scene {}",
                    goal.scene, planner.id, planner.scene
                )));
            }
            Ok((in_scene(goal.state as usize)?, None, Vec::new()))
        }
        GoalSpec::Image(text) => {
            let image: Arc<str> = text.as_str().into();
            let bytes =
                || decode_base64("goal", &text).map_err(|e| InferError::Invalid(e.to_string()));
            // Decoding errors name the field before the match is tried.
            let resolution = planner.resolution();
            let check_text = text.clone();
            state
                .inference
                .decode(move || image_frame("goal", &check_text, resolution))
                .await
                .map_err(super::decode_failed)??;
            let max_distance = state.settings.goal_match_max_distance;
            let check = state
                .inference
                .check_image_goal(&[planner.scene], &image, bytes, max_distance)
                .await?;
            let answer = super::goal_match_answer(&check);
            let warnings = match check.explain() {
                Some(refusal) if strict => {
                    return Err(unprocessable(format!("\"strict_goal\": {refusal}")))
                }
                Some(refusal) => vec![refusal],
                None => Vec::new(),
            };
            let (_, matched) = check.matched.ok_or_else(|| {
                unprocessable(format!(
                    "the goal image cannot be matched: scene {} of planner checkpoint {} is not stored",
                    planner.scene, planner.id
                ))
            })?;
            Ok((matched.best.state, Some(answer), warnings))
        }
    }
}

/// The answer to a planner's decision: all probability on its action, no value.
fn respond(
    planner: &LoadedPlanner,
    decision: &Decision,
    goal: usize,
    chosen: Chosen,
) -> ActResponse {
    let mut probabilities = [0.0; 4];
    probabilities[decision.action.index()] = 1.0;
    let arrival = planner.arrival_of(decision);
    let calibration = planner.arrival();
    let mut warnings = Vec::new();
    if decision.far {
        warnings.push(format!(
            "the frame is {:.1} grey levels from every view of the scene (more than {:.1}), or holds no picture: it looks like no place of the room (another room, a covered lens?), so the planner kept its belief",
            decision.nearest_distance,
            planner.file.settings.planner_far_distance
        ));
    }
    ActResponse {
        probabilities,
        action: decision.action.name().to_owned(),
        value: None,
        arrived: arrival.arrived,
        arrival: ArrivalAnswer {
            probability: arrival.probability,
            threshold: calibration.threshold,
            distance: arrival.distance,
            max_distance: calibration.max_distance,
            signal: calibration.signal.clone(),
            calibrated: true,
            reached_target_precision: calibration.reached_target_precision,
        },
        checkpoint: chosen.checkpoint,
        chosen_by: chosen.chosen_by,
        alias: chosen.alias,
        episode: chosen.episode,
        scene: chosen.scene,
        scene_known: chosen.scene_known,
        goal_match: None,
        warnings,
        localisation: Some(LocalisationAnswer {
            state: decision.state,
            confidence: decision.confidence,
            goal_belief: decision.goal_belief,
            goal_state: goal,
            nearest_distance: decision.nearest_distance,
            far: decision.far,
            exploring: decision.exploring,
        }),
    }
}

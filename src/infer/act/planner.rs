//! `/act` for planner checkpoints: the same request and answer as a network's, with the goal
//! taken to a state of the planner's scene and the answer's `localisation` saying where the
//! planner believes the robot is. A window request localises from its frames alone; an
//! episode carries the belief from step to step.

use std::sync::Arc;

use super::answer::{
    goal_match_answer, ActResponse, ArrivalAnswer, Chosen, GoalMatchAnswer, LocalisationAnswer,
};
use super::error::{decode_failed, refused, ActError};
use super::frames::{
    check_raw_len, decode_base64, image_frame, image_frames, one_image, one_raw, step_frame,
};
use super::request::{Frames, GoalSpec, Start, Step};
use crate::domain::FrameFormat;
use crate::infer::episodes::Episode;
use crate::infer::planner::LoadedPlanner;
use crate::infer::{GoalKey, InferError, InferenceService};
use crate::nets::STACK;
use crate::planner::Decision;
use crate::store::StoreError;

/// A request's answer from `planner`, which `chosen` says why answers (and may start an
/// episode of it).
pub(super) async fn start(
    service: &InferenceService,
    max_distance: f32,
    planner: Arc<LoadedPlanner>,
    request: Start,
    mut chosen: Chosen,
) -> Result<ActResponse, ActError> {
    if let Some(scene) = chosen.scene.filter(|s| *s != planner.scene) {
        return Err(refused(format!(
            "\"scene\": planner checkpoint {} walks the scene it maps, {} ('{}'), not scene {scene}",
            planner.id, planner.scene, planner.file.scene_name
        )));
    }
    let (goal, goal_match, warnings) = goal_state(
        service,
        max_distance,
        &planner,
        request.goal,
        request.strict_goal,
    )
    .await?;
    let format = FrameFormat::grey(planner.resolution());
    let frames: Vec<Vec<u8>> = match request.frames {
        Frames::Raw(text) => {
            let pixels = decode_base64("frames_raw", &text)?;
            check_raw_len(&pixels, format)?;
            pixels
                .chunks_exact(format.bytes())
                .map(<[u8]>::to_vec)
                .collect()
        }
        Frames::Images(images) => {
            let pixels = image_frames(service, images, format).await?;
            pixels
                .chunks_exact(format.bytes())
                .map(<[u8]>::to_vec)
                .collect()
        }
        Frames::OneRaw(text) => vec![one_raw("frame_raw", &text, format)?],
        Frames::OneImage(text) => vec![one_image(service, text, format).await?],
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
        chosen.episode = Some(service.episodes().start(episode));
    }
    let mut answer = respond(&planner, &decision, goal, chosen);
    answer.goal_match = goal_match;
    answer.warnings = warnings;
    Ok(answer)
}

/// A step of `episode`, which `planner` walks: its belief carried from the last step.
pub(super) async fn step(
    service: &InferenceService,
    planner: Arc<LoadedPlanner>,
    mut episode: Episode,
    request: Step,
) -> Result<ActResponse, ActError> {
    let id = request.episode;
    let format = FrameFormat::grey(planner.resolution());
    let frame = step_frame(service, id, request.frame, request.frame_raw, format).await?;
    let mut navigation = episode
        .navigation
        .take()
        .ok_or_else(|| ActError::Internal(format!("episode {id} has no planner belief")))?;
    let decision = planner.map.step(&mut navigation, &frame, request.taken);
    let goal = navigation.goal;
    episode.navigation = Some(navigation);
    episode.push(frame.into());
    let chosen = Chosen::of_episode(id, &episode);
    service.episodes().update(id, episode);
    Ok(respond(&planner, &decision, goal, chosen))
}

/// The goal as a state of the planner's scene, with an image goal's match and warnings.
async fn goal_state(
    service: &InferenceService,
    max_distance: f32,
    planner: &LoadedPlanner,
    goal: GoalSpec,
    strict: bool,
) -> Result<(usize, Option<GoalMatchAnswer>, Vec<String>), ActError> {
    let states = planner.map.states();
    let in_scene = |s: usize| {
        if s < states {
            Ok(s)
        } else {
            Err(refused(format!(
                "goal state {s} is not in scene {} (states 0..{})",
                planner.scene,
                states - 1
            )))
        }
    };
    match goal {
        GoalSpec::State(s) => Ok((in_scene(s as usize)?, None, Vec::new())),
        GoalSpec::Id(id) => {
            let goal = service.store().goal(id).await.map_err(|e| match e {
                StoreError::NotFound { .. } => refused(format!("goal {id} does not exist")),
                other => other.into(),
            })?;
            if goal.scene != planner.scene {
                return Err(refused(format!(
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
            let format = FrameFormat::grey(planner.resolution());
            let check_text = text.clone();
            service
                .decode(move || image_frame("goal", &check_text, format))
                .await
                .map_err(decode_failed)??;
            let check = service
                .check_image_goal(&[planner.scene], &image, bytes, max_distance)
                .await?;
            let answer = goal_match_answer(&check);
            let warnings = match check.explain() {
                Some(refusal) if strict => {
                    return Err(refused(format!("\"strict_goal\": {refusal}")))
                }
                Some(refusal) => vec![refusal],
                None => Vec::new(),
            };
            let (_, matched) = check.matched.ok_or_else(|| {
                refused(format!(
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
    let answer = ActResponse::of(
        chosen,
        probabilities,
        decision.action,
        None,
        arrival.arrived,
        ArrivalAnswer {
            probability: arrival.probability,
            threshold: calibration.threshold,
            distance: arrival.distance,
            max_distance: calibration.max_distance,
            signal: calibration.signal.clone(),
            calibrated: true,
            reached_target_precision: calibration.reached_target_precision,
        },
    );
    ActResponse {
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
        ..answer
    }
}

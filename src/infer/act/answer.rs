//! What `/act` answers: π, the action, V, the arrival signal, which checkpoint answered and
//! why, the room, where an image goal is and, from a planner, where it believes the robot is.

use rand::distributions::{Distribution, WeightedIndex};
use serde::{Deserialize, Serialize};

use super::error::ActError;
use crate::infer::episodes::Episode;
use crate::infer::goal_check::{GoalCheck, GoalRefusal};
use crate::infer::{Answer, LoadedModel};
use crate::scene::Action;
use crate::store::Id;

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

/// Which checkpoint answered, and for what.
pub(super) struct Chosen {
    pub checkpoint: Id,
    pub chosen_by: String,
    pub alias: Option<String>,
    pub scene: Option<Id>,
    pub scene_known: Option<bool>,
    pub episode: Option<Id>,
}

impl Chosen {
    /// A request's choice before any episode is started.
    pub(super) fn starting(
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
    pub(super) fn of_episode(id: Id, episode: &Episode) -> Chosen {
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

/// The answer to a network's output: the action taken (or sampled) from π, and the arrival
/// signal by the checkpoint's calibration.
pub(super) fn respond(
    model: &LoadedModel,
    answer: Answer,
    sample: bool,
    chosen: Chosen,
) -> Result<ActResponse, ActError> {
    let output = answer.output;
    let probabilities = output.probabilities;
    let checkpoint = chosen.checkpoint;
    if probabilities.iter().any(|p| !p.is_finite()) {
        return Err(ActError::Internal(format!(
            "checkpoint {checkpoint} produced non-finite probabilities {probabilities:?}"
        )));
    }
    let index = if sample {
        WeightedIndex::new(probabilities)
            .map_err(|e| ActError::Internal(format!("cannot sample from {probabilities:?}: {e}")))?
            .sample(&mut rand::thread_rng())
    } else {
        argmax(&probabilities)
    };
    let arrival = answer.arrival;
    Ok(ActResponse::of(
        chosen,
        probabilities,
        Action::ALL[index],
        Some(output.value),
        arrival.arrived,
        ArrivalAnswer {
            probability: arrival.probability,
            threshold: model.arrival.threshold,
            distance: arrival.distance,
            max_distance: model.arrival.max_distance,
            signal: model.arrival.signal.clone(),
            calibrated: model.meta.arrival.is_some(),
            reached_target_precision: model.arrival.reached_target_precision,
        },
    ))
}

impl ActResponse {
    /// The answer of `chosen`'s checkpoint, with no goal match, warnings or belief yet.
    pub(super) fn of(
        chosen: Chosen,
        probabilities: [f32; 4],
        action: Action,
        value: Option<f32>,
        arrived: bool,
        arrival: ArrivalAnswer,
    ) -> ActResponse {
        ActResponse {
            probabilities,
            action: action.name().to_owned(),
            value,
            arrived,
            arrival,
            checkpoint: chosen.checkpoint,
            chosen_by: chosen.chosen_by,
            alias: chosen.alias,
            episode: chosen.episode,
            scene: chosen.scene,
            scene_known: chosen.scene_known,
            goal_match: None,
            warnings: Vec::new(),
            localisation: None,
        }
    }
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

/// Where an image goal is, as the answer says it.
pub(super) fn goal_match_answer(check: &GoalCheck) -> GoalMatchAnswer {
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

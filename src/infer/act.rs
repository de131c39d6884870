//! `/act` served: a request resolved to the checkpoint that answers it (by id, by alias, or the
//! newest of its room), to what serves that checkpoint (a network on its inference thread, or a
//! planner's map), to its room's branch, its goal and its window of frames, and answered; and
//! the episodes it starts, stepped one frame at a time. The HTTP route (`api/act.rs`) checks
//! the body's shape into a [`Start`] or a [`Step`], calls [`start`] or [`step`], and answers the
//! [`ActResponse`] or the [`ActError`]'s status; the contract is described there.
//!
//! Everything is checked before the model sees it, and every refusal names the field at fault.

mod answer;
mod choose;
mod error;
mod frames;
mod goal;
mod network;
mod planner;
mod request;

pub use answer::{
    argmax, ActResponse, ArrivalAnswer, GoalMatchAnswer, LocalisationAnswer, RunnerUpAnswer,
};
pub use error::ActError;
pub use request::{Frames, GoalSpec, Start, Step};

use super::{InferenceService, Served};

/// Answers a request that names its model, goal and window (and may start an episode). Image
/// goals are matched to a place no farther than `goal_match_max_distance`.
pub async fn start(
    service: &InferenceService,
    goal_match_max_distance: f32,
    mut request: Start,
) -> Result<ActResponse, ActError> {
    let scene = request.scene;
    let (checkpoint, chosen_by, alias) =
        choose::checkpoint(service, request.checkpoint.take(), scene).await?;
    match service.served(checkpoint).await? {
        Served::Model(model) => {
            let chosen = answer::Chosen::starting(checkpoint, chosen_by, alias, scene, None);
            network::start(service, goal_match_max_distance, model, request, chosen).await
        }
        Served::Planner(planner) => {
            // A planner walks only the scene it maps: a scene named is its own (checked there).
            let known = scene.map(|_| true);
            let chosen = answer::Chosen::starting(checkpoint, chosen_by, alias, scene, known);
            planner::start(service, goal_match_max_distance, planner, request, chosen).await
        }
    }
}

/// Answers a step of an episode this server started: its newest view only.
pub async fn step(service: &InferenceService, request: Step) -> Result<ActResponse, ActError> {
    let id = request.episode;
    let Some(episode) = service.episodes().get(id) else {
        return Err(ActError::UnknownEpisode(format!(
            "episode {id} is unknown to this server: it was idle over {} s, was pushed out by newer episodes, or was started on another replica or before a restart; start it again with its four latest frames and \"episode\": \"new\"",
            service.episodes().idle().as_secs()
        )));
    };
    match service.served(episode.checkpoint).await? {
        Served::Model(model) => network::step(service, model, episode, request).await,
        Served::Planner(planner) => planner::step(service, planner, episode, request).await,
    }
}

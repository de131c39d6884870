//! The learning jobs of HAUSR (Siriwardhana et al., Algorithms 1 and 2): [`pretrain`] the state
//! representation and reward networks, [`train`] the actor-critic with the hybrid advantage
//! (also as the λ = 0, ψ-free [`baseline`](crate::domain::Method::Baseline) and as fine-tuning from a
//! checkpoint), and [`evaluate`] a checkpoint per goal beside a random policy.
//!
//! Every job takes a [`Progress`] sink, which the CLI draws as a progress bar and the service
//! writes to SQLite and Server-Sent Events, and which can ask the job to stop.

pub mod adapt;
mod aid;
mod aids;
mod augment;
pub mod checkpoint;
mod distill;
mod episodes;
mod evaluate;
mod goals;
mod group;
mod imitation;
mod learners;
mod optimizers;
pub(crate) mod phases;
mod phi_cache;
mod plan;
pub mod planner_job;
pub mod pose;
mod ppo;
mod pretrain;
mod progress;
pub mod rmsprop;
pub mod rollout;
mod rooms;
mod run;
mod shaping;
mod stats;
pub mod trainer;

pub use evaluate::{
    evaluate, evaluate_as, evaluate_checkpoint, evaluate_in, evaluate_model, evaluate_planner,
    random_policy_evaluation, EpisodeFigures, EvaluationReport, EvaluationSummary, GoalEvaluation,
    PlannerWalk,
};
pub use pretrain::{pretrain, pretrain_rooms};
pub use progress::{NoProgress, Progress, RecordingProgress, Window};
pub use rooms::Room;
pub use run::{train, train_rooms};

/// Why a job stopped early without failing.
#[derive(Debug, thiserror::Error)]
#[error("stopped on request after {steps} steps")]
pub struct Stopped {
    pub steps: u64,
}

//! What a job runs: [`JobRunner`] turns a prepared [`JobSpec`] into a checkpoint or an
//! evaluation report. [`LibraryRunner`] calls the training library; tests substitute runners
//! that fail, panic or wait for a cancel without training anything.
//!
//! A runner is called on a blocking thread of its own (libtorch tensors are not `Sync`, and a
//! training step blocks for a long time).

use std::path::PathBuf;
use std::sync::Arc;

use crate::domain::{CheckpointMeta, JobConfig, JobKind, Method};
use crate::scene::Scene;
use crate::store::Id;
use crate::train::{self, Progress};

/// Everything a job needs, resolved from its row.
#[derive(Clone)]
pub struct JobSpec {
    pub id: Id,
    pub kind: JobKind,
    /// The first room's scene and goals.
    pub scene: Arc<Scene>,
    pub goals: Vec<usize>,
    /// Every room of the job, the first one first; keys are scene ids.
    pub rooms: Vec<train::Room>,
    /// For a finetune, the rooms its checkpoint trained in that the job does not name (it keeps
    /// training them on their old goals).
    pub rehearsal: Vec<train::Room>,
    pub config: JobConfig,
    /// Directory of the checkpoint it starts from.
    pub init: Option<PathBuf>,
    /// Directory it writes its checkpoint into (and resumes from when it holds an unfinished
    /// one); `None` for evaluations.
    pub out: Option<PathBuf>,
}

impl std::fmt::Debug for JobSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rooms = |rooms: &[train::Room]| {
            rooms
                .iter()
                .map(|r| format!("{} ({} goals)", r.key, r.goals.len()))
                .collect::<Vec<_>>()
        };
        f.debug_struct("JobSpec")
            .field("id", &self.id)
            .field("kind", &self.kind)
            .field("scene", &self.scene)
            .field("goals", &self.goals)
            .field("rooms", &rooms(&self.rooms))
            .field("rehearsal", &rooms(&self.rehearsal))
            .field("config", &self.config)
            .field("init", &self.init)
            .field("out", &self.out)
            .finish()
    }
}

/// What a job produced.
#[derive(Debug, Clone)]
pub enum JobOutput {
    /// The checkpoint now complete in [`JobSpec::out`].
    Checkpoint(Box<CheckpointMeta>),
    /// An evaluation report, as JSON.
    Evaluation(serde_json::Value),
}

pub trait JobRunner: Send + Sync + 'static {
    /// Runs the job to its end. Stopping on `progress.should_stop()` returns an error holding
    /// [`train::Stopped`].
    fn run(&self, spec: &JobSpec, progress: &mut dyn Progress) -> anyhow::Result<JobOutput>;
}

/// Runs jobs with hausr's training library.
#[derive(Debug, Clone, Copy, Default)]
pub struct LibraryRunner;

impl JobRunner for LibraryRunner {
    fn run(&self, spec: &JobSpec, progress: &mut dyn Progress) -> anyhow::Result<JobOutput> {
        let out = || {
            spec.out.as_deref().ok_or_else(|| {
                anyhow::anyhow!("a {} job needs an output directory", spec.kind.name())
            })
        };
        let init = spec.init.as_deref();
        let method = match spec.kind {
            JobKind::Pretrain => {
                return train::pretrain_rooms(&spec.rooms, &spec.config, out()?, progress)
                    .map(|meta| JobOutput::Checkpoint(Box::new(meta)));
            }
            JobKind::Train | JobKind::Finetune => Method::Hausr,
            JobKind::Baseline => Method::Baseline,
            JobKind::Capture => {
                anyhow::bail!("a capture job is built by its worker, not by a job runner")
            }
            JobKind::Planner => {
                return train::planner_job::write_planner(
                    &spec.rooms,
                    &spec.config,
                    out()?,
                    progress,
                )
                .map(|meta| JobOutput::Checkpoint(Box::new(meta)));
            }
            JobKind::Evaluate => {
                let checkpoint =
                    init.ok_or_else(|| anyhow::anyhow!("an evaluate job needs a checkpoint"))?;
                let room = spec
                    .rooms
                    .first()
                    .ok_or_else(|| anyhow::anyhow!("an evaluate job needs a room"))?;
                let report = train::evaluate_checkpoint(
                    Some(&room.key),
                    &room.scene,
                    &room.goals,
                    checkpoint,
                    &spec.config,
                    progress,
                )?;
                return Ok(JobOutput::Evaluation(serde_json::to_value(report)?));
            }
        };
        train::train_rooms(
            &spec.rooms,
            &spec.rehearsal,
            method,
            &spec.config,
            init,
            out()?,
            progress,
        )
        .map(|meta| JobOutput::Checkpoint(Box::new(meta)))
    }
}

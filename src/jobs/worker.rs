//! Workers: each claims the oldest queued job, runs it on a blocking thread, and records what
//! happens. While a job runs, its worker heartbeats the row (and picks up cancel requests made
//! elsewhere), and a recorder writes each progress report to SQLite and the event stream as it
//! comes, so the job thread never waits on the database.
//!
//! How a job ends: its output is registered (checkpoint row or evaluation) in the same
//! transaction that marks it `succeeded`; an error or a panic marks it `failed` with the
//! message; a stop on cancel marks it `cancelled` and registers the checkpoint it wrote on the
//! way out; a stop on shutdown puts it back in the queue. So does an object store that fails a
//! checkpoint's publish (or a job's start): the job resumes from its last published checkpoint,
//! and its worker claims nothing until the store answers again.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch, Semaphore};
use tokio::task::JoinHandle;

use super::runner::{JobOutput, JobRunner, JobSpec};
use super::tensorboard::{self, RunWriter};
use super::{JobEvent, JobQueue, StopFlag, StopReason};
use crate::domain::{DeviceChoice, JobConfig, JobKind, ProgressReport};
use crate::scene_cache::SceneCache;
use crate::store::checkpoints::{NewCheckpoint, NewEvaluation};
use crate::store::jobs::{JobEnd, JobRecord};
use crate::store::{Id, Store, StoreError};
use crate::train::checkpoint::Checkpoint;
use crate::train::EvaluationReport;
use crate::train::{Progress, Room, Stopped};

#[derive(Debug, Clone)]
pub struct WorkerSettings {
    /// How often a running job's row is touched (and checked for a cancel request).
    pub heartbeat: Duration,
    /// How often an idle worker looks for work it was not woken for (jobs queued by another
    /// process sharing the database).
    pub idle_poll: Duration,
    /// Cores the pool's jobs share: a job waits until the cores it uses (its `threads`) are
    /// free, so jobs running at once never ask for more than this.
    pub cores: usize,
    /// A running job whose heartbeat is older than this is taken to have lost its worker and
    /// goes back to the queue. A worker that cannot renew its lease for half of it stops the
    /// job itself, so the two runs never overlap while clocks agree to within the other half.
    pub lease: Duration,
    /// The job kinds this worker takes; empty: every kind.
    pub kinds: Vec<JobKind>,
    /// TensorBoard log directory: a run per training job ([`super::tensorboard`]); `None`
    /// writes none.
    pub tensorboard_dir: Option<PathBuf>,
}

impl Default for WorkerSettings {
    fn default() -> Self {
        WorkerSettings {
            heartbeat: Duration::from_secs(2),
            idle_poll: Duration::from_secs(5),
            cores: crate::device::available_cores(),
            lease: Duration::from_secs(30),
            kinds: Vec::new(),
            tensorboard_dir: None,
        }
    }
}

/// Longest wait between claims while the database is failing.
const MAX_BACKOFF: Duration = Duration::from_secs(30);

/// One worker. [`Worker::try_execute_next`] runs a single job, which is how tests step the
/// queue; [`WorkerPool`] loops it.
#[derive(Clone)]
pub struct Worker {
    name: String,
    queue: JobQueue,
    scenes: SceneCache,
    runner: Arc<dyn JobRunner>,
    settings: WorkerSettings,
    /// One permit per core, shared by the workers cloned from this one.
    cores: Arc<Semaphore>,
    /// The object store failed this process's last try; until it answers again, no job is
    /// claimed (none could fetch its inputs or publish its checkpoints).
    objects_down: Arc<AtomicBool>,
}

impl Worker {
    pub fn new(
        name: impl Into<String>,
        queue: JobQueue,
        scenes: SceneCache,
        runner: Arc<dyn JobRunner>,
        settings: WorkerSettings,
    ) -> Worker {
        Worker {
            name: name.into(),
            queue,
            scenes,
            runner,
            cores: Arc::new(Semaphore::new(settings.cores.max(1))),
            objects_down: Arc::default(),
            settings,
        }
    }

    fn store(&self) -> &Store {
        self.queue.store()
    }

    /// Claims the oldest queued job and runs it to its end; `None` when the queue is empty (or
    /// the object store, having failed, does not answer yet).
    /// Errors are the database's: a job's own failure is its row's `failed` status.
    pub async fn try_execute_next(&self) -> Result<Option<JobRecord>, StoreError> {
        // Jobs would disturb a start-up measurement of the presets' speeds, and it of them.
        self.queue.rates().wait_ready().await;
        // Any worker may return a dead worker's job to the queue; the statement is guarded, so
        // several doing it at once requeue it once.
        for id in self
            .store()
            .requeue_expired_leases(self.settings.lease)
            .await?
        {
            tracing::warn!(job = %id, lease = ?self.settings.lease, "a job's lease ran out; it is back in the queue");
        }
        if !self.objects_answer().await {
            return Ok(None);
        }
        // A job is claimed only while a core is free, and runs once all of its cores are.
        let free = self
            .cores
            .clone()
            .acquire_owned()
            .await
            .expect("never closed");
        let Some(job) = self
            .store()
            .claim_next_job(&self.name, &self.settings.kinds)
            .await?
        else {
            return Ok(None);
        };
        tracing::info!(job = %job.id, kind = job.kind.name(), attempt = job.attempts, worker = %self.name, "job started");
        self.queue.events().publish(JobEvent::status(&job));
        let stop = self.queue.register(job.id);
        if job.cancel_requested {
            stop.request(StopReason::Cancel);
        }
        let end = if job.kind == JobKind::Capture {
            // One core, held by the build thread until it ends.
            self.run_capture(&job, stop.clone(), free).await
        } else {
            match self.prepare(&job).await {
                Ok(spec) => {
                    // Released before waiting for them all, so two workers each holding one
                    // core never wait on each other; the semaphore serves waiters in order.
                    drop(free);
                    self.run(&job, spec, stop.clone()).await
                }
                Err(Hitch::Fatal(reason)) => JobEnd::Failed { error: reason },
                Err(Hitch::ObjectStore(reason)) => self.object_store_failed(&job, &reason),
            }
        };
        self.queue.unregister(job.id);
        let built = match &end {
            JobEnd::Captured { scene, .. } => Some(scene.id),
            _ => None,
        };
        if stop.reason() == Some(StopReason::LeaseLost) {
            tracing::warn!(job = %job.id, worker = %self.name, "stopped a job whose lease was lost; its next claimant resumes it");
            self.discard_capture(built).await;
            return Ok(Some(job));
        }
        let ended = match self.store().end_job(job.id, job.attempts, end).await {
            Ok(ended) => ended,
            Err(StoreError::Conflict(reason)) => {
                tracing::warn!(job = %job.id, worker = %self.name, %reason, "could not record a job's end");
                self.discard_capture(built).await;
                return Ok(Some(job));
            }
            Err(e) => {
                self.discard_capture(built).await;
                return Err(e);
            }
        };
        // A capture job's upload lives until the job ends.
        if ended.kind == JobKind::Capture && ended.status.is_terminal() {
            self.store().remove_capture_upload(ended.id).await;
        }
        match &ended.error {
            Some(error) => {
                tracing::warn!(job = %ended.id, status = ended.status.name(), %error, "job ended")
            }
            None => tracing::info!(job = %ended.id, status = ended.status.name(), "job ended"),
        }
        self.queue.events().publish(JobEvent::status(&ended));
        Ok(Some(ended))
    }

    /// Whether jobs may be claimed as far as the object store goes: it did not fail last, or
    /// answers again now.
    async fn objects_answer(&self) -> bool {
        if !self.objects_down.load(Ordering::SeqCst) {
            return true;
        }
        let Some(objects) = self.store().objects() else {
            return true;
        };
        if !objects.answers().await {
            return false;
        }
        if self.objects_down.swap(false, Ordering::SeqCst) {
            tracing::info!(worker = %self.name, object_store = objects.url(), "the object store answers again; claiming jobs");
        }
        true
    }

    /// A job that could not go on for the object store: back to the queue, from its last
    /// published checkpoint, and no claims until the store answers.
    fn object_store_failed(&self, job: &JobRecord, reason: &str) -> JobEnd {
        self.objects_down.store(true, Ordering::SeqCst);
        tracing::warn!(job = %job.id, worker = %self.name, %reason, "the object store is failing; the job goes back to the queue, to resume from its last published checkpoint");
        JobEnd::Requeued
    }

    /// The pool's cores a job takes: its `threads` on a CPU (all of them when unset), one for a
    /// job whose networks run on a GPU.
    fn cores_of(&self, config: &JobConfig) -> usize {
        let on_gpu = config.run.device != DeviceChoice::Cpu && tch::Cuda::is_available();
        let cores = if on_gpu { 1 } else { config.cores() };
        cores.clamp(1, self.settings.cores.max(1))
    }

    /// Resolves the row into what the runner needs; an error is the job's failure reason, or
    /// the object store's, which the job waits out in the queue.
    async fn prepare(&self, job: &JobRecord) -> Result<JobSpec, Hitch> {
        let config: JobConfig = serde_json::from_value(job.config.clone())
            .map_err(|e| format!("the stored job config does not parse: {e}"))?;
        let scene = job.scene.ok_or("the job's scene has been deleted")?;
        let loaded = self
            .scenes
            .get(scene)
            .await
            .map_err(|e| Hitch::of(e, format!("loading scene {scene}")))?;
        let mut rooms = Vec::with_capacity(job.scenes.len());
        for room in &job.scenes {
            let scene = if room.scene == scene {
                loaded.scene.clone()
            } else {
                self.scenes
                    .get(room.scene)
                    .await
                    .map_err(|e| Hitch::of(e, format!("loading scene {}", room.scene)))?
                    .scene
                    .clone()
            };
            rooms.push(Room {
                key: room.scene.to_string(),
                scene,
                goals: room.goals.clone(),
                held_out_goals: room.held_out_goals.clone(),
            });
        }
        if rooms.is_empty() {
            rooms.push(Room::new(
                scene.to_string(),
                loaded.scene.clone(),
                job.goals.clone(),
            ));
        }
        // The checkpoint's rooms a finetune does not name, which it keeps training (the
        // trainer takes their goals from the checkpoint and says which one it misses).
        let mut rehearsal = Vec::new();
        if let (JobKind::Finetune, Some(c)) = (job.kind, job.checkpoint) {
            let record = self
                .store()
                .checkpoint(c)
                .await
                .map_err(|e| format!("reading checkpoint {c}: {e}"))?;
            for known in &record.scenes {
                if rooms.iter().any(|r| r.key == known.key) {
                    continue;
                }
                let Ok(id) = known.key.parse::<Id>() else {
                    continue;
                };
                if let Ok(loaded) = self.scenes.get(id).await {
                    rehearsal.push(Room::new(
                        known.key.clone(),
                        loaded.scene.clone(),
                        known.goals.clone(),
                    ));
                }
            }
        }
        // With an object store, both come from it: another machine may have written them.
        let init = match job.checkpoint {
            Some(c) => Some(
                self.store()
                    .checkpoint_path(c)
                    .await
                    .map_err(|e| Hitch::of(e, format!("fetching checkpoint {c}")))?,
            ),
            None => None,
        };
        let out = match job.output_checkpoint {
            Some(c) => Some(
                self.store()
                    .job_checkpoint_path(c)
                    .await
                    .map_err(|e| Hitch::of(e, format!("fetching the job's own checkpoint {c}")))?,
            ),
            None => None,
        };
        Ok(JobSpec {
            id: job.id,
            kind: job.kind,
            scene: loaded.scene.clone(),
            goals: job.goals.clone(),
            rooms,
            rehearsal,
            config,
            init,
            out,
        })
    }

    /// Runs the job on a blocking thread beside its heartbeat and its recorder.
    async fn run(&self, job: &JobRecord, spec: JobSpec, stop: Arc<StopFlag>) -> JobEnd {
        let board = self.open_run(job, &spec);
        let (reports, recorder) =
            self.spawn_recorder(job, job.output_checkpoint, stop.clone(), board);
        // Renewed until the end is known, the last checkpoint's publication included.
        let _heartbeat = AbortOnDrop(self.spawn_heartbeat(job.id, job.attempts, stop.clone()));
        // The lease is kept while the job waits for its cores.
        let cores = self.cores_of(&spec.config) as u32;
        let _cores = self.cores.acquire_many(cores).await.expect("never closed");
        let runner = self.runner.clone();
        let thread_stop = stop.clone();
        let goals = spec.rooms.iter().map(|r| r.goals.len()).sum::<usize>();
        let (kind, config, goals) = (spec.kind, spec.config.clone(), goals.max(spec.goals.len()));
        let started = std::time::Instant::now();
        let store = self.store().clone();
        let out = spec.out.clone();
        let outcome = tokio::task::spawn_blocking(move || {
            let mut progress = JobProgress {
                reports,
                stop: thread_stop,
                store,
            };
            let result = runner.run(&spec, &mut progress);
            // A stopped job's last checkpoint is read here, off the async threads.
            let left = match &result {
                Err(e) if e.downcast_ref::<Stopped>().is_some() => {
                    spec.out.as_deref().map(Checkpoint::open_if_present)
                }
                _ => None,
            };
            (result, left)
        })
        .await;
        // The recorder ends when the job thread's sender is gone; waiting for it keeps the
        // series complete (and the last checkpoint published) before the end is recorded.
        let published = recorder
            .await
            .unwrap_or(Publication::Failed("the progress recorder panicked".into()));
        let (result, left) = match outcome {
            Ok(done) => done,
            Err(join) => {
                let reason = panic_message(join);
                return JobEnd::Failed {
                    error: format!("the job panicked: {reason}"),
                };
            }
        };
        // A first attempt that ran to its end took as long as a job like it will.
        if result.is_ok() && job.attempts == 1 {
            self.queue
                .rates()
                .observe(kind, &config, goals, started.elapsed());
        }
        // Only an end that registers a checkpoint needs it published; a requeued job resumes
        // from whatever was.
        let registers = matches!(&result, Ok(JobOutput::Checkpoint(_)))
            || (stop.reason() == Some(StopReason::Cancel) && matches!(&left, Some(Ok(Some(_)))));
        if registers {
            match self.publish_final(job, out.as_deref(), published).await {
                Ok(()) => {}
                Err(Hitch::Fatal(error)) => return JobEnd::Failed { error },
                Err(Hitch::ObjectStore(error)) => return self.object_store_failed(job, &error),
            }
        }
        match result {
            Ok(JobOutput::Checkpoint(meta)) => JobEnd::Succeeded {
                checkpoint: job
                    .output_checkpoint
                    .map(|id| self.new_checkpoint(job, id, *meta)),
                evaluation: None,
            },
            Ok(JobOutput::Evaluation(report)) => {
                if let Some(checkpoint) = job.checkpoint {
                    self.add_evaluation_to_run(checkpoint, &report).await;
                }
                evaluation_end(job, report)
            }
            Err(error) if error.downcast_ref::<Stopped>().is_some() => match stop.reason() {
                Some(StopReason::Cancel) => JobEnd::Cancelled {
                    checkpoint: self.checkpoint_left(job, left),
                },
                Some(StopReason::Shutdown | StopReason::LeaseLost) => JobEnd::Requeued,
                Some(StopReason::Unpublished) => {
                    self.object_store_failed(job, "a checkpoint could not be published")
                }
                None => JobEnd::Failed {
                    error: format!("the job stopped unasked: {error:#}"),
                },
            },
            Err(error) => JobEnd::Failed {
                error: format!("{error:#}"),
            },
        }
    }

    /// Makes sure the checkpoint the job's end registers is the published one: a job that
    /// wrote its checkpoint without saying so is published now; one whose last publish failed
    /// fails, since other machines could not read what its row would name, unless it was the
    /// object store that failed: then the job waits it out in the queue.
    async fn publish_final(
        &self,
        job: &JobRecord,
        out: Option<&Path>,
        published: Publication,
    ) -> Result<(), Hitch> {
        let (Some(id), Some(out)) = (job.output_checkpoint, out) else {
            return Ok(());
        };
        let Some(objects) = self.store().objects() else {
            return Ok(());
        };
        match published {
            Publication::Published => Ok(()),
            Publication::Failed(error) => Err(Hitch::Fatal(format!(
                "checkpoint {id} could not be published to the object store {}: {error}",
                objects.url()
            ))),
            Publication::Unreachable(error) => Err(Hitch::ObjectStore(error)),
            Publication::None => {
                let store = self.store().clone();
                let dir = out.to_path_buf();
                let staged = tokio::task::spawn_blocking(move || store.stage_checkpoint(&dir))
                    .await
                    .map_err(|e| Hitch::Fatal(format!("staging checkpoint {id} panicked: {e}")))?
                    .map_err(|e| Hitch::of(e, format!("staging checkpoint {id}")))?;
                match staged {
                    Some(staged) => self
                        .store()
                        .publish_checkpoint(id, &staged)
                        .await
                        .map_err(|e| Hitch::of(e, format!("publishing checkpoint {id}"))),
                    None => Ok(()),
                }
            }
        }
    }

    fn new_checkpoint(
        &self,
        job: &JobRecord,
        id: Id,
        meta: crate::domain::CheckpointMeta,
    ) -> NewCheckpoint {
        NewCheckpoint {
            id,
            job: job.id,
            scene: job.scene,
            parent: job.checkpoint,
            meta,
        }
    }

    /// The checkpoint a stopped job wrote on its way out, if it holds one.
    fn checkpoint_left(
        &self,
        job: &JobRecord,
        left: Option<anyhow::Result<Option<Checkpoint>>>,
    ) -> Option<NewCheckpoint> {
        let id = job.output_checkpoint?;
        match left? {
            Ok(Some(checkpoint)) => Some(self.new_checkpoint(job, id, checkpoint.meta)),
            Ok(None) => None,
            Err(e) => {
                tracing::warn!(job = %job.id, error = %format!("{e:#}"), "a stopped job left an unreadable checkpoint");
                None
            }
        }
    }

    /// The job's TensorBoard run, with its config written when the run is new (a resumed job
    /// appends to the run it started); `None` without a log directory, for jobs that do not
    /// train, or when it cannot be written (the job runs anyway).
    fn open_run(&self, job: &JobRecord, spec: &JobSpec) -> Option<RunWriter> {
        let logdir = self.settings.tensorboard_dir.as_ref()?;
        if matches!(job.kind, JobKind::Capture | JobKind::Evaluate) {
            return None;
        }
        let found = tensorboard::find_run(logdir, job.id);
        let dir = found.clone().unwrap_or_else(|| {
            logdir.join(tensorboard::run_path(
                spec.scene.name(),
                &job.created_at,
                job.kind,
                job.id,
            ))
        });
        let opened = RunWriter::open(&dir).and_then(|mut writer| {
            if found.is_none() {
                writer.config(&job.config)?;
            }
            Ok(writer)
        });
        match opened {
            Ok(writer) => Some(writer),
            Err(e) => {
                tracing::warn!(job = %job.id, dir = %dir.display(), error = %e, "could not write the job's TensorBoard run");
                None
            }
        }
    }

    /// Adds an evaluation's per-goal figures to the run of the job that wrote the checkpoint,
    /// at the checkpoint's step (made now if that job wrote none).
    async fn add_evaluation_to_run(&self, checkpoint: Id, report: &serde_json::Value) {
        let Some(logdir) = self.settings.tensorboard_dir.clone() else {
            return;
        };
        let Ok(record) = self.store().checkpoint(checkpoint).await else {
            return;
        };
        let Some(owner) = record.job else {
            return;
        };
        let dir = match tensorboard::find_run(&logdir, owner) {
            Some(dir) => dir,
            None => {
                let Ok(owner_job) = self.store().job(owner).await else {
                    return;
                };
                let mut name = record.scenes.first().map(|s| s.name.clone());
                if name.is_none() {
                    if let Some(scene) = record.scene {
                        name = self.store().scene(scene).await.ok().map(|s| s.name);
                    }
                }
                logdir.join(tensorboard::run_path(
                    name.as_deref().unwrap_or("scene"),
                    &owner_job.created_at,
                    owner_job.kind,
                    owner,
                ))
            }
        };
        let report: EvaluationReport = match serde_json::from_value(report.clone()) {
            Ok(report) => report,
            Err(e) => {
                tracing::warn!(%checkpoint, error = %e, "an evaluation report that does not parse is not added to the TensorBoard run");
                return;
            }
        };
        // Tagged by room (its name) unless it is the one room the checkpoint was trained in.
        let room = match report.room.as_deref() {
            Some(key)
                if record.scenes.len() > 1
                    || record.scene.map(|s| s.to_string()).as_deref() != Some(key) =>
            {
                match record.scenes.iter().find(|s| s.key == key) {
                    Some(known) => Some(known.name.clone()),
                    None => match key.parse::<Id>() {
                        Ok(id) => self.store().scene(id).await.ok().map(|s| s.name),
                        Err(_) => None,
                    }
                    .or_else(|| Some(key.to_string())),
                }
            }
            _ => None,
        };
        let written = RunWriter::open(&dir)
            .and_then(|mut writer| writer.evaluation(record.steps, room.as_deref(), &report))
            .map_err(|e| e.to_string());
        if let Err(error) = written {
            tracing::warn!(%checkpoint, dir = %dir.display(), %error, "could not add an evaluation to the TensorBoard run");
        }
    }

    /// Writes progress to the database, the event stream and the job's TensorBoard run in
    /// arrival order. With an object store, a written checkpoint is published before its step
    /// is recorded, so the step a requeued job resumes from is one every machine can fetch.
    fn spawn_recorder(
        &self,
        record: &JobRecord,
        output: Option<Id>,
        stop: Arc<StopFlag>,
        mut board: Option<RunWriter>,
    ) -> (
        mpsc::UnboundedSender<ProgressEvent>,
        JoinHandle<Publication>,
    ) {
        let (job, attempt, kind) = (record.id, record.attempts, record.kind);
        let (sender, mut receiver) = mpsc::unbounded_channel();
        let queue = self.queue.clone();
        let handle = tokio::spawn(async move {
            let mut publication = Publication::None;
            while let Some(event) = receiver.recv().await {
                // A run that lost its lease writes nothing more: the job's next claimant owns
                // its row, and every write would first wait out a database that may be gone,
                // keeping this worker (and the lease's expiry) waiting with it.
                let lease_lost = stop.reason() == Some(StopReason::LeaseLost);
                if lease_lost {
                    if let ProgressEvent::CheckpointWritten {
                        staged: Ok(Some(staged)),
                        ..
                    } = &event
                    {
                        let _ = crate::store::files::remove_path(staged);
                    }
                    continue;
                }
                let (written, event) = match event {
                    ProgressEvent::Report(report) => {
                        if let Some(writer) = &mut board {
                            if let Err(e) = writer.report(kind, &report) {
                                tracing::warn!(%job, dir = %writer.dir().display(), error = %e, "could not write to the TensorBoard run; no more will be written");
                                board = None;
                            }
                        }
                        (
                            queue.store().record_progress(job, attempt, &report).await,
                            JobEvent::progress(job, &report),
                        )
                    }
                    ProgressEvent::CheckpointWritten { step, staged } => {
                        // After a publish the object store failed, the job is stopping, to
                        // resume from the last published checkpoint: later ones wait for
                        // nothing but the store's retries.
                        if stop.reason() == Some(StopReason::Unpublished) {
                            if let Ok(Some(staged)) = &staged {
                                let _ = crate::store::files::remove_path(staged);
                            }
                            continue;
                        }
                        let published = match (staged, output) {
                            (Ok(None), _) => Ok(()),
                            (Ok(Some(staged)), Some(id)) => {
                                match queue.store().publish_checkpoint(id, &staged).await {
                                    Ok(()) => Ok(()),
                                    Err(StoreError::Objects(error)) => {
                                        tracing::warn!(%job, step, %error, "could not publish a checkpoint; the job stops, to resume from the last one published");
                                        stop.request(StopReason::Unpublished);
                                        publication = Publication::Unreachable(error);
                                        continue;
                                    }
                                    Err(e) => Err(e.to_string()),
                                }
                            }
                            (Ok(Some(staged)), None) => {
                                let _ = crate::store::files::remove_path(&staged);
                                Ok(())
                            }
                            (Err(e), _) => Err(e),
                        };
                        match published {
                            Ok(()) => {
                                if queue.store().objects().is_some() {
                                    publication = Publication::Published;
                                }
                            }
                            Err(error) => {
                                tracing::error!(%job, step, %error, "could not publish a checkpoint; its step is not recorded");
                                publication = Publication::Failed(error);
                                continue;
                            }
                        }
                        (
                            queue
                                .store()
                                .record_checkpoint_written(job, attempt, step)
                                .await,
                            JobEvent::Checkpoint { job, step },
                        )
                    }
                };
                if let Err(e) = written {
                    tracing::error!(%job, error = %e, "could not record a job's progress");
                }
                queue.events().publish(event);
            }
            publication
        });
        (sender, handle)
    }

    /// Renews the job's lease while it runs, and stops the job on a cancel requested through
    /// the database, on a lease the database says is gone, or when the lease could not be
    /// renewed for half its length (it may run out before the database is back).
    fn spawn_heartbeat(&self, job: Id, attempt: u32, stop: Arc<StopFlag>) -> JoinHandle<()> {
        let store = self.store().clone();
        let period = self.settings.heartbeat;
        let fence = self.settings.lease / 2;
        tokio::spawn(async move {
            let mut ticks = tokio::time::interval(period);
            ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let mut renewed = tokio::time::Instant::now();
            loop {
                ticks.tick().await;
                match tokio::time::timeout(fence, store.heartbeat(job, attempt)).await {
                    Ok(Ok(Some(cancel))) => {
                        renewed = tokio::time::Instant::now();
                        if cancel {
                            stop.request(StopReason::Cancel);
                        }
                    }
                    Ok(Ok(None)) => {
                        tracing::warn!(%job, attempt, "the job's lease is gone; stopping it");
                        stop.request(StopReason::LeaseLost);
                    }
                    Ok(Err(e)) => tracing::warn!(%job, error = %e, "heartbeat failed"),
                    Err(_) => tracing::warn!(%job, "heartbeat timed out"),
                }
                if renewed.elapsed() >= fence {
                    tracing::warn!(%job, ?fence, "could not renew the job's lease; stopping it");
                    stop.request(StopReason::LeaseLost);
                }
            }
        })
    }
}

mod capture;

/// Aborts the task when dropped, on every way out of the function holding it.
struct AbortOnDrop(JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

fn panic_message(join: tokio::task::JoinError) -> String {
    if !join.is_panic() {
        return join.to_string();
    }
    let payload = join.into_panic();
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

enum ProgressEvent {
    Report(ProgressReport),
    /// `staged`: the snapshot to publish (`None` without an object store), or why none could
    /// be taken.
    CheckpointWritten {
        step: u64,
        staged: Result<Option<PathBuf>, String>,
    },
}

/// What became of the run's last checkpoint in the object store.
enum Publication {
    /// Nothing was written, or there is no object store.
    None,
    Published,
    Failed(String),
    /// The object store failed the last publish.
    Unreachable(String),
}

/// Why a job could not start or end as it should.
enum Hitch {
    /// The job's own fault: it fails with this reason.
    Fatal(String),
    /// The object store's: the job goes back to the queue.
    ObjectStore(String),
}

impl Hitch {
    fn of(error: StoreError, doing: String) -> Hitch {
        match error {
            StoreError::Objects(_) => Hitch::ObjectStore(format!("{doing}: {error}")),
            error => Hitch::Fatal(format!("{doing}: {error}")),
        }
    }
}

impl From<String> for Hitch {
    fn from(reason: String) -> Hitch {
        Hitch::Fatal(reason)
    }
}

impl From<&str> for Hitch {
    fn from(reason: &str) -> Hitch {
        Hitch::Fatal(reason.to_owned())
    }
}

/// The job thread's [`Progress`]: hands reports to the recorder without blocking, and reads
/// the stop flag.
struct JobProgress {
    reports: mpsc::UnboundedSender<ProgressEvent>,
    stop: Arc<StopFlag>,
    /// Snapshots a written checkpoint for publishing.
    store: Store,
}

impl Progress for JobProgress {
    fn report(&mut self, report: &ProgressReport) {
        let _ = self.reports.send(ProgressEvent::Report(report.clone()));
    }

    fn should_stop(&mut self) -> bool {
        self.stop.is_requested()
    }

    fn checkpoint_written(&mut self, path: &Path, step: u64) {
        // Taken before the trainer goes on, since its next checkpoint overwrites this one.
        let staged = self.store.stage_checkpoint(path).map_err(|e| e.to_string());
        let _ = self
            .reports
            .send(ProgressEvent::CheckpointWritten { step, staged });
    }
}

/// `count` workers looping [`Worker::try_execute_next`] until shut down.
pub struct WorkerPool {
    queue: JobQueue,
    shutdown: watch::Sender<bool>,
    handles: Vec<JoinHandle<()>>,
}

impl WorkerPool {
    pub fn start(count: usize, worker: Worker) -> WorkerPool {
        let (shutdown, _) = watch::channel(false);
        let queue = worker.queue.clone();
        let handles = (0..count)
            .map(|index| {
                let mut worker = worker.clone();
                worker.name = format!("{}-{index}", worker.name);
                let shutdown = shutdown.subscribe();
                tokio::spawn(async move { worker.work(shutdown).await })
            })
            .collect();
        WorkerPool {
            queue,
            shutdown,
            handles,
        }
    }

    /// Stops the workers: running jobs are asked to stop (they write a checkpoint and go back
    /// to the queue) and given `grace` to do so. A job still running after that stays
    /// `running` in the database and is requeued at the next start-up.
    pub async fn shutdown(self, grace: Duration) {
        let _ = self.shutdown.send(true);
        self.queue.stop_all_for_shutdown();
        let all = futures::future::join_all(self.handles);
        if tokio::time::timeout(grace, all).await.is_err() {
            tracing::warn!(
                ?grace,
                "jobs did not stop within the grace period; they resume at the next start-up"
            );
        }
    }
}

impl Worker {
    async fn work(self, mut shutdown: watch::Receiver<bool>) {
        let mut backoff = Duration::ZERO;
        loop {
            if *shutdown.borrow() {
                return;
            }
            // Armed before looking, so a job queued while we look still wakes us.
            let woken = self.queue.wake.clone();
            let notified = woken.notified();
            tokio::pin!(notified);
            notified.as_mut().enable();
            let wait = match self.try_execute_next().await {
                Ok(Some(_)) => {
                    backoff = Duration::ZERO;
                    continue;
                }
                Ok(None) => {
                    backoff = Duration::ZERO;
                    self.settings.idle_poll
                }
                Err(e) => {
                    // The database is failing: no claims until it answers again, doubling
                    // the wait each time.
                    backoff = (backoff * 2).clamp(Duration::from_secs(1), MAX_BACKOFF);
                    tracing::error!(worker = %self.name, error = %e, retry_in = ?backoff, "could not take a job");
                    backoff
                }
            };
            tokio::select! {
                _ = &mut notified, if backoff.is_zero() => {}
                _ = tokio::time::sleep(wait) => {}
                _ = shutdown.changed() => {}
            }
        }
    }
}

/// The end of an evaluation job: its report, attached to the checkpoint it evaluated.
fn evaluation_end(job: &JobRecord, mut report: serde_json::Value) -> JobEnd {
    match job.checkpoint {
        Some(checkpoint) => {
            // The library names the checkpoint by its path; the service by its id.
            if let Some(fields) = report.as_object_mut() {
                fields.insert("checkpoint".into(), serde_json::json!(checkpoint));
            }
            JobEnd::Succeeded {
                checkpoint: None,
                evaluation: Some(NewEvaluation {
                    checkpoint,
                    job: job.id,
                    report,
                }),
            }
        }
        None => JobEnd::Failed {
            error: "an evaluation finished without a checkpoint to attach it to".into(),
        },
    }
}

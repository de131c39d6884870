//! Job rows: the queue, each job's progress, and its metric series.
//!
//! A job goes `queued` → `running` → `succeeded` | `failed` | `cancelled`; a running job whose
//! process died (or that was stopped by a shutdown) goes back to `queued` and resumes from its
//! last checkpoint. Every transition is one statement guarded by the status it leaves, so two
//! workers (or a worker and a cancel request) cannot both win it.

use serde::{Deserialize, Serialize};
use sqlx::any::AnyRow;
use sqlx::{AnyConnection, FromRow, Row};

use super::checkpoints::{insert_checkpoint, insert_evaluation, NewCheckpoint, NewEvaluation};
use super::scenes::{insert_scene_row, SavedScene, SceneSource};
use super::{json_column, now, parsed_column, Id, Store, StoreError};
use crate::domain::JobKind;
use crate::domain::ProgressReport;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    pub fn name(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(name: &str) -> Option<JobStatus> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Whether the job will not change any more.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// One room of a job: a scene and what the job does there (state numbers of that scene).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRoom {
    pub scene: Id,
    /// The scene's name when the job was queued.
    #[serde(default)]
    pub name: String,
    pub goals: Vec<usize>,
    /// States never drawn there as auxiliary goals.
    #[serde(default)]
    pub held_out_goals: Vec<usize>,
}

/// A job as stored.
#[derive(Debug, Clone, Serialize)]
pub struct JobRecord {
    pub id: Id,
    pub kind: JobKind,
    pub status: JobStatus,
    /// `None` once the scene has been deleted (finished jobs only).
    pub scene: Option<Id>,
    /// Goal states (of its first room).
    pub goals: Vec<usize>,
    /// Its rooms, first the one `scene` and `goals` name (jobs queued before rooms: that one).
    pub scenes: Vec<JobRoom>,
    /// The checkpoint it starts from.
    pub checkpoint: Option<Id>,
    /// The checkpoint it writes (its id is fixed at submission; the row appears when the job
    /// ends holding one).
    pub output_checkpoint: Option<Id>,
    /// The preset its settings started from.
    pub preset: Option<String>,
    /// The full job configuration: its preset's values with the job's overrides.
    pub config: serde_json::Value,
    /// Seconds it was expected to take when it was queued, from the measured speed of jobs
    /// like it on that server (`None`: none had been measured).
    pub expected_seconds: Option<f64>,
    pub step: u64,
    pub total_steps: u64,
    /// 0..=1.
    pub progress: f64,
    pub frames_per_second: Option<f64>,
    /// The latest report's metrics.
    pub metrics: Option<serde_json::Value>,
    /// Step of the newest checkpoint written: where the job resumes after a restart.
    pub checkpoint_step: Option<u64>,
    pub error: Option<String>,
    pub cancel_requested: bool,
    /// Times a worker has started it (more than one after restarts).
    pub attempts: u32,
    pub worker: Option<String>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub heartbeat_at: Option<String>,
    pub finished_at: Option<String>,
    /// The scene a capture job built and stored (once it succeeded; `None` once deleted).
    pub output_scene: Option<Id>,
    /// A capture job's report (`capture::CaptureReport`), once it succeeded.
    pub result: Option<serde_json::Value>,
}

fn decode_error(e: StoreError) -> sqlx::Error {
    sqlx::Error::Decode(e.into())
}

impl FromRow<'_, AnyRow> for JobRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let kind: String = row.try_get("kind")?;
        let status: String = row.try_get("status")?;
        let goals: String = row.try_get("goals")?;
        let config: String = row.try_get("config")?;
        let metrics: Option<String> = row.try_get("metrics")?;
        let result: Option<String> = row.try_get("result")?;
        let config: serde_json::Value = json_column("config", &config).map_err(decode_error)?;
        let rooms: Option<String> = row.try_get("rooms")?;
        let scene: Option<Id> = row.try_get("scene_id")?;
        let goals: Vec<usize> = json_column("goals", &goals).map_err(decode_error)?;
        let scenes = match rooms {
            Some(rooms) => json_column("rooms", &rooms).map_err(decode_error)?,
            None => scene
                .map(|scene| JobRoom {
                    scene,
                    name: String::new(),
                    goals: goals.clone(),
                    held_out_goals: Vec::new(),
                })
                .into_iter()
                .collect(),
        };
        Ok(JobRecord {
            preset: config
                .get("preset")
                .and_then(|p| p.as_str())
                .map(str::to_owned),
            id: row.try_get("id")?,
            kind: parsed_column("kind", &kind, JobKind::parse).map_err(decode_error)?,
            status: parsed_column("status", &status, JobStatus::parse).map_err(decode_error)?,
            scene,
            goals,
            scenes,
            checkpoint: row.try_get("input_checkpoint_id")?,
            output_checkpoint: row.try_get("output_checkpoint_id")?,
            config,
            expected_seconds: row.try_get("expected_seconds")?,
            step: row.try_get::<i64, _>("step")? as u64,
            total_steps: row.try_get::<i64, _>("total_steps")? as u64,
            progress: row.try_get("progress")?,
            frames_per_second: row.try_get("frames_per_second")?,
            metrics: metrics
                .map(|m| json_column("metrics", &m))
                .transpose()
                .map_err(decode_error)?,
            checkpoint_step: row
                .try_get::<Option<i64>, _>("checkpoint_step")?
                .map(|s| s as u64),
            error: row.try_get("error")?,
            cancel_requested: super::flag_column(row, "cancel_requested")?,
            attempts: super::int_column(row, "attempts")?,
            worker: row.try_get("worker")?,
            created_at: row.try_get("created_at")?,
            started_at: row.try_get("started_at")?,
            heartbeat_at: row.try_get("heartbeat_at")?,
            finished_at: row.try_get("finished_at")?,
            output_scene: row.try_get("output_scene_id")?,
            result: result
                .map(|r| json_column("result", &r))
                .transpose()
                .map_err(decode_error)?,
        })
    }
}

/// A validated job to queue.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub kind: JobKind,
    /// Its first room's scene and goals.
    pub scene: Id,
    pub goals: Vec<usize>,
    /// Its rooms, `scene` and `goals` first (empty: that one room alone).
    pub rooms: Vec<JobRoom>,
    pub checkpoint: Option<Id>,
    pub config: crate::domain::JobConfig,
    /// Seconds it should take on the server that queued it, when that server knows.
    pub expected_seconds: Option<f64>,
}

impl NewJob {
    /// Goals over all its rooms (its first room's alone when it lists none): what a job's
    /// budget counts, the same count its worker records the job's rate with.
    pub fn goal_count(&self) -> usize {
        if self.rooms.is_empty() {
            self.goals.len()
        } else {
            self.rooms.iter().map(|r| r.goals.len()).sum()
        }
    }
}

/// One point of a job's metric series.
#[derive(Debug, Clone, Serialize)]
pub struct MetricPoint {
    pub step: u64,
    pub total_steps: u64,
    pub frames_per_second: f64,
    pub metrics: serde_json::Value,
    pub recorded_at: String,
}

impl FromRow<'_, AnyRow> for MetricPoint {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let metrics: String = row.try_get("metrics")?;
        Ok(MetricPoint {
            step: row.try_get::<i64, _>("step")? as u64,
            total_steps: row.try_get::<i64, _>("total_steps")? as u64,
            frames_per_second: row.try_get("frames_per_second")?,
            metrics: json_column("metrics", &metrics).map_err(decode_error)?,
            recorded_at: row.try_get("recorded_at")?,
        })
    }
}

/// Filters of a job listing.
#[derive(Debug, Clone, Default)]
pub struct JobFilter {
    pub status: Option<JobStatus>,
    pub kind: Option<JobKind>,
    pub scene: Option<Id>,
    pub limit: u32,
}

/// How a running job ended.
#[derive(Debug)]
pub enum JobEnd {
    Succeeded {
        checkpoint: Option<NewCheckpoint>,
        evaluation: Option<NewEvaluation>,
    },
    /// A capture job built its scene: the archive is saved (not yet registered), its row is
    /// added in the transaction that ends the job.
    Captured {
        scene: SavedScene,
        report: serde_json::Value,
    },
    /// Failed or panicked. A checkpoint it wrote before failing stays in its directory,
    /// unregistered: it is not a result.
    Failed { error: String },
    /// Stopped on a cancel request, keeping the checkpoint it wrote when it stopped.
    Cancelled { checkpoint: Option<NewCheckpoint> },
    /// Stopped by a shutdown: back in the queue, to resume from its checkpoint.
    Requeued,
}

/// What a cancel request did.
#[derive(Debug)]
pub enum CancelOutcome {
    /// The job was queued and is now cancelled.
    Cancelled(JobRecord),
    /// The job is running and has been asked to stop.
    Stopping(JobRecord),
    /// The job had already ended.
    AlreadyEnded(JobRecord),
}

impl Store {
    /// Queues a job; the output checkpoint's id is fixed now, so a restarted job finds the
    /// directory it was writing.
    pub async fn insert_job(&self, job: NewJob) -> Result<JobRecord, StoreError> {
        let output = job.kind.writes_checkpoint().then(Id::new);
        let config = serde_json::to_string(&job.config).map_err(StoreError::corrupt)?;
        let goals = serde_json::to_string(&job.goals).map_err(StoreError::corrupt)?;
        let rooms = if job.rooms.is_empty() {
            vec![JobRoom {
                scene: job.scene,
                name: String::new(),
                goals: job.goals.clone(),
                held_out_goals: Vec::new(),
            }]
        } else {
            job.rooms.clone()
        };
        let rooms = serde_json::to_string(&rooms).map_err(StoreError::corrupt)?;
        let total_steps = if job.kind == JobKind::Evaluate {
            0
        } else {
            job.config.run.steps
        };
        let inserted = sqlx::query_as(
            "INSERT INTO jobs (id, kind, status, scene_id, goals, input_checkpoint_id,
                               output_checkpoint_id, config, total_steps, expected_seconds, created_at, rooms)
             VALUES ($1, $2, 'queued', $3, $4, $5, $6, $7, $8, $9, $10, $11)
             RETURNING *",
        )
        .bind(Id::new())
        .bind(job.kind.name())
        .bind(job.scene)
        .bind(goals)
        .bind(job.checkpoint)
        .bind(output)
        .bind(config)
        .bind(total_steps as i64)
        .bind(job.expected_seconds.filter(|s| s.is_finite()))
        .bind(now())
        .bind(rooms)
        .fetch_one(self.pool())
        .await;
        inserted.map_err(|e| {
            if super::goals::is_foreign_key_violation(&e) {
                StoreError::Conflict(
                    "the job's scene or checkpoint was deleted while it was being queued".into(),
                )
            } else {
                e.into()
            }
        })
    }

    /// Jobs queued or running, in every process sharing the store.
    pub async fn active_job_count(&self) -> Result<u64, StoreError> {
        let count: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status IN ('queued', 'running')")
                .fetch_one(self.pool())
                .await?;
        Ok(count as u64)
    }

    pub async fn job(&self, id: Id) -> Result<JobRecord, StoreError> {
        sqlx::query_as("SELECT * FROM jobs WHERE id = $1")
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::not_found("job", id))
    }

    /// Jobs matching `filter`, newest first.
    pub async fn jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT * FROM jobs
             WHERE ($1 IS NULL OR status = $1) AND ($2 IS NULL OR kind = $2)
               AND ($3 IS NULL OR scene_id = $3 OR rooms LIKE $5)
             ORDER BY seq DESC LIMIT $4",
        )
        .bind(filter.status.map(JobStatus::name))
        .bind(filter.kind.map(JobKind::name))
        .bind(filter.scene)
        .bind(i64::from(filter.limit))
        .bind(filter.scene.map(|s| format!("%\"scene\":\"{s}\"%")))
        .fetch_all(self.pool())
        .await?)
    }

    /// Jobs per status (all statuses, zeros included).
    pub async fn job_counts(&self) -> Result<Vec<(JobStatus, u64)>, StoreError> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(self.pool())
                .await?;
        Ok(JobStatus::ALL
            .into_iter()
            .map(|status| {
                let count = rows
                    .iter()
                    .find(|(name, _)| name == status.name())
                    .map_or(0, |(_, n)| *n);
                (status, count as u64)
            })
            .collect())
    }

    /// Marks the oldest queued job of one of `kinds` (any kind when empty) running for
    /// `worker` and returns it, in one statement. On SQLite a write statement holds the
    /// database's write lock from its first read; on PostgreSQL the subquery's `FOR UPDATE SKIP
    /// LOCKED` locks the row it picks and passes over rows another claim has locked, and the
    /// outer `status = 'queued'` is re-checked on the locked row. Either way concurrent claims
    /// never return the same job. The returned `attempts` is the claim's lease: every later
    /// write of this run names it, so a run whose lease was taken over cannot write any more.
    pub async fn claim_next_job(
        &self,
        worker: &str,
        kinds: &[JobKind],
    ) -> Result<Option<JobRecord>, StoreError> {
        let lock = match self.backend() {
            super::Backend::Sqlite => "",
            super::Backend::Postgres => "FOR UPDATE SKIP LOCKED",
        };
        let kinds: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
        Ok(sqlx::query_as(&format!(
            "UPDATE jobs
             SET status = 'running', worker = $1, attempts = attempts + 1,
                 started_at = COALESCE(started_at, $2), heartbeat_at = $2
             WHERE seq = (SELECT seq FROM jobs
                          WHERE status = 'queued'
                            AND ($3 = '' OR (',' || $3 || ',') LIKE ('%,' || kind || ',%'))
                          ORDER BY seq LIMIT 1 {lock})
               AND status = 'queued'
             RETURNING *"
        ))
        .bind(worker)
        .bind(now())
        .bind(kinds.join(","))
        .fetch_optional(self.pool())
        .await?)
    }

    /// Renews the lease of the job's run `attempt`: `Some(cancel requested)` while it holds
    /// it, `None` once the job is no longer this run's (requeued after the lease ran out, or
    /// ended).
    pub async fn heartbeat(&self, id: Id, attempt: u32) -> Result<Option<bool>, StoreError> {
        let row: Option<(i64,)> = sqlx::query_as(
            "UPDATE jobs SET heartbeat_at = $1 WHERE id = $2 AND status = 'running' AND attempts = $3
             RETURNING cancel_requested",
        )
        .bind(now())
        .bind(id)
        .bind(i64::from(attempt))
        .fetch_optional(self.pool())
        .await?;
        Ok(row.map(|(cancel,)| cancel != 0))
    }

    /// Stores a progress report of run `attempt`: the job's latest figures and one point of
    /// its series (nothing when the run has lost its lease).
    pub async fn record_progress(
        &self,
        id: Id,
        attempt: u32,
        report: &ProgressReport,
    ) -> Result<(), StoreError> {
        let metrics = serde_json::to_string(&report.metrics).map_err(StoreError::corrupt)?;
        let recorded_at = now();
        let mut tx = self.begin_write().await?;
        let updated = sqlx::query(
            "UPDATE jobs SET step = $1, total_steps = $2, progress = $3, frames_per_second = $4, metrics = $5,
                             heartbeat_at = $6
             WHERE id = $7 AND status = 'running' AND attempts = $8",
        )
        .bind(report.step as i64)
        .bind(report.total as i64)
        .bind(report.fraction())
        .bind(finite_or_zero(report.frames_per_second))
        .bind(&metrics)
        .bind(&recorded_at)
        .bind(id)
        .bind(i64::from(attempt))
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if updated == 0 {
            return Err(lease_lost(id));
        }
        sqlx::query(
            "INSERT INTO job_metrics (job_id, step, total_steps, frames_per_second, metrics, recorded_at)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(id)
        .bind(report.step as i64)
        .bind(report.total as i64)
        .bind(finite_or_zero(report.frames_per_second))
        .bind(&metrics)
        .bind(&recorded_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Records that run `attempt` has a checkpoint at `step` durably written.
    pub async fn record_checkpoint_written(
        &self,
        id: Id,
        attempt: u32,
        step: u64,
    ) -> Result<(), StoreError> {
        let updated = sqlx::query(
            "UPDATE jobs SET checkpoint_step = $1 WHERE id = $2 AND status = 'running' AND attempts = $3",
        )
        .bind(step as i64)
        .bind(id)
        .bind(i64::from(attempt))
        .execute(self.pool())
        .await?
        .rows_affected();
        if updated == 0 {
            return Err(lease_lost(id));
        }
        Ok(())
    }

    /// The job's metric series, oldest first.
    pub async fn job_metrics(&self, id: Id) -> Result<Vec<MetricPoint>, StoreError> {
        Ok(
            sqlx::query_as("SELECT * FROM job_metrics WHERE job_id = $1 ORDER BY seq")
                .bind(id)
                .fetch_all(self.pool())
                .await?,
        )
    }

    /// Ends run `attempt` of a running job, registering what it produced, in one transaction.
    /// A run that no longer holds the job (its lease ran out and another took it) gets
    /// `Conflict` and changes nothing.
    pub async fn end_job(
        &self,
        id: Id,
        attempt: u32,
        end: JobEnd,
    ) -> Result<JobRecord, StoreError> {
        let mut tx = self.begin_write().await?;
        let finished_at = now();
        let (status, error, checkpoint, evaluation) = match end {
            JobEnd::Captured { scene, report } => {
                return self.end_capture(tx, id, attempt, scene, report).await;
            }
            JobEnd::Succeeded {
                checkpoint,
                evaluation,
            } => (JobStatus::Succeeded, None, checkpoint, evaluation),
            JobEnd::Failed { error } => (JobStatus::Failed, Some(error), None, None),
            JobEnd::Cancelled { checkpoint } => (JobStatus::Cancelled, None, checkpoint, None),
            JobEnd::Requeued => {
                let requeued = requeue(&mut tx, Requeue::Run { id, attempt }).await?;
                tx.commit().await?;
                return if requeued.is_empty() {
                    Err(lease_lost(id))
                } else {
                    self.job(id).await
                };
            }
        };
        if let Some(checkpoint) = &checkpoint {
            insert_checkpoint(&mut tx, checkpoint).await?;
        }
        if let Some(evaluation) = &evaluation {
            insert_evaluation(&mut tx, evaluation).await?;
        }
        // A successful job is complete whatever its last report said.
        let record: Option<JobRecord> = sqlx::query_as(
            "UPDATE jobs
             SET status = $1, error = $2, finished_at = $3, worker = NULL,
                 progress = CASE WHEN $1 = 'succeeded' THEN 1.0 ELSE progress END,
                 step = COALESCE($4, step), checkpoint_step = COALESCE($4, checkpoint_step)
             WHERE id = $5 AND status = 'running' AND attempts = $6
             RETURNING *",
        )
        .bind(status.name())
        .bind(error)
        .bind(finished_at)
        .bind(checkpoint.as_ref().map(|c| c.meta.steps as i64))
        .bind(id)
        .bind(i64::from(attempt))
        .fetch_optional(&mut *tx)
        .await?;
        let record = record.ok_or_else(|| lease_lost(id))?;
        tx.commit().await?;
        Ok(record)
    }

    /// Ends a capture job `succeeded`: registers the scene it saved and records it and the
    /// report on the job, in one transaction.
    async fn end_capture(
        &self,
        mut tx: sqlx::Transaction<'static, sqlx::Any>,
        id: Id,
        attempt: u32,
        scene: SavedScene,
        report: serde_json::Value,
    ) -> Result<JobRecord, StoreError> {
        let report = serde_json::to_string(&report).map_err(StoreError::corrupt)?;
        insert_scene_row(&mut tx, &scene, SceneSource::Capture).await?;
        let record: Option<JobRecord> = sqlx::query_as(
            "UPDATE jobs
             SET status = 'succeeded', error = NULL, finished_at = $1, worker = NULL,
                 progress = 1.0, step = total_steps, output_scene_id = $2, result = $3
             WHERE id = $4 AND status = 'running' AND attempts = $5
             RETURNING *",
        )
        .bind(now())
        .bind(scene.id)
        .bind(report)
        .bind(id)
        .bind(i64::from(attempt))
        .fetch_optional(&mut *tx)
        .await?;
        let record = record.ok_or_else(|| lease_lost(id))?;
        tx.commit().await?;
        Ok(record)
    }

    /// Queues a capture job under `id` (its upload is already kept under that id) with its
    /// build options as its config. Its progress counts in thousandths.
    pub async fn insert_capture_job(
        &self,
        id: Id,
        options: &serde_json::Value,
    ) -> Result<JobRecord, StoreError> {
        let config = serde_json::to_string(options).map_err(StoreError::corrupt)?;
        Ok(sqlx::query_as(
            "INSERT INTO jobs (id, kind, status, goals, config, total_steps, created_at)
             VALUES ($1, 'capture', 'queued', '[]', $2, $3, $4)
             RETURNING *",
        )
        .bind(id)
        .bind(config)
        .bind(CAPTURE_STEPS as i64)
        .bind(now())
        .fetch_one(self.pool())
        .await?)
    }

    /// Records how far run `attempt` of a capture job is (`fraction`, 0..=1) and what it is
    /// doing (the job's `metrics` become `{"message": …}`); no metric series.
    pub async fn record_capture_progress(
        &self,
        id: Id,
        attempt: u32,
        fraction: f64,
        message: &str,
    ) -> Result<(), StoreError> {
        let fraction = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let metrics = serde_json::json!({ "message": message }).to_string();
        let updated = sqlx::query(
            "UPDATE jobs SET step = $1, progress = $2, metrics = $3, heartbeat_at = $4
             WHERE id = $5 AND status = 'running' AND attempts = $6",
        )
        .bind((fraction * CAPTURE_STEPS as f64).round() as i64)
        .bind(fraction)
        .bind(metrics)
        .bind(now())
        .bind(id)
        .bind(i64::from(attempt))
        .execute(self.pool())
        .await?
        .rows_affected();
        if updated == 0 {
            return Err(lease_lost(id));
        }
        Ok(())
    }

    /// Cancels a queued job at once, or asks a running one to stop.
    pub async fn request_cancel(&self, id: Id) -> Result<CancelOutcome, StoreError> {
        let cancelled: Option<JobRecord> = sqlx::query_as(
            "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = $1
             WHERE id = $2 AND status = 'queued'
             RETURNING *",
        )
        .bind(now())
        .bind(id)
        .fetch_optional(self.pool())
        .await?;
        if let Some(job) = cancelled {
            return Ok(CancelOutcome::Cancelled(job));
        }
        let stopping: Option<JobRecord> = sqlx::query_as(
            "UPDATE jobs SET cancel_requested = 1 WHERE id = $1 AND status = 'running' RETURNING *",
        )
        .bind(id)
        .fetch_optional(self.pool())
        .await?;
        if let Some(job) = stopping {
            return Ok(CancelOutcome::Stopping(job));
        }
        let job = self.job(id).await?;
        // Between the two statements the job may have been claimed; one more try settles it.
        if job.status == JobStatus::Running {
            return Box::pin(self.request_cancel(id)).await;
        }
        Ok(CancelOutcome::AlreadyEnded(job))
    }

    /// Puts every job left `running` back in the queue (they were running in a process that
    /// died: the caller holds the data dir's lock, so no other process runs jobs). Returns how
    /// many.
    pub async fn requeue_interrupted_jobs(&self) -> Result<u64, StoreError> {
        let mut tx = self.begin_write().await?;
        let requeued = requeue(&mut tx, Requeue::All).await?;
        tx.commit().await?;
        Ok(requeued.len() as u64)
    }

    /// Puts back in the queue every running job whose lease has not been renewed for `lease`:
    /// its worker died, hangs, or lost the database. It resumes from its newest checkpoint on
    /// whichever worker claims it next; the old run's writes are refused from now on (they name
    /// a stale attempt). Returns the jobs requeued.
    pub async fn requeue_expired_leases(
        &self,
        lease: std::time::Duration,
    ) -> Result<Vec<Id>, StoreError> {
        let cutoff =
            chrono::Utc::now() - chrono::Duration::from_std(lease).map_err(StoreError::corrupt)?;
        let cutoff = cutoff.to_rfc3339_opts(chrono::SecondsFormat::Millis, true);
        let mut tx = self.begin_write().await?;
        let requeued = requeue(&mut tx, Requeue::HeartbeatBefore(cutoff)).await?;
        tx.commit().await?;
        Ok(requeued)
    }
}

/// The steps a capture job's progress counts (thousandths).
pub const CAPTURE_STEPS: u64 = 1000;

fn lease_lost(id: Id) -> StoreError {
    StoreError::Conflict(format!(
        "job {id} is not running under this lease (it ended, or its lease ran out and it was requeued)"
    ))
}

/// Which running jobs [`requeue`] returns to the queue.
enum Requeue {
    /// Every one (start-up of the only process).
    All,
    /// One run of one job (it stopped for a shutdown).
    Run { id: Id, attempt: u32 },
    /// Those whose last heartbeat is older than this timestamp (expired leases).
    HeartbeatBefore(String),
}

/// Returns running jobs to the queue. The job restarts from its newest checkpoint, so its
/// figures and series are wound back to that step: what it reported beyond it will be redone.
/// The update picks the jobs (and its row locks settle a race with a heartbeat); the series of
/// exactly those jobs is then trimmed in the same transaction.
async fn requeue(connection: &mut AnyConnection, scope: Requeue) -> Result<Vec<Id>, StoreError> {
    let (id, attempt, cutoff) = match scope {
        Requeue::All => (None, None, None),
        Requeue::Run { id, attempt } => (Some(id), Some(i64::from(attempt)), None),
        Requeue::HeartbeatBefore(cutoff) => (None, None, Some(cutoff)),
    };
    let requeued: Vec<(Id,)> = sqlx::query_as(
        "UPDATE jobs
         SET status = 'queued', worker = NULL, heartbeat_at = NULL,
             step = COALESCE(checkpoint_step, 0),
             progress = CASE WHEN total_steps <= 0 THEN 0
                             WHEN COALESCE(checkpoint_step, 0) >= total_steps THEN 1.0
                             ELSE CAST(COALESCE(checkpoint_step, 0) AS DOUBLE PRECISION) / total_steps
                        END
         WHERE status = 'running' AND ($1 IS NULL OR id = $1) AND ($2 IS NULL OR attempts = $2)
           AND ($3 IS NULL OR heartbeat_at IS NULL OR heartbeat_at < $3)
         RETURNING id",
    )
    .bind(id)
    .bind(attempt)
    .bind(cutoff)
    .fetch_all(&mut *connection)
    .await?;
    for (job,) in &requeued {
        sqlx::query(
            "DELETE FROM job_metrics
             WHERE job_id = $1
               AND step > COALESCE((SELECT checkpoint_step FROM jobs WHERE id = $1), 0)",
        )
        .bind(*job)
        .execute(&mut *connection)
        .await?;
    }
    Ok(requeued.into_iter().map(|(id,)| id).collect())
}

/// SQLite stores NaN as NULL, which the NOT NULL columns refuse.
fn finite_or_zero(value: f64) -> f64 {
    if value.is_finite() {
        value
    } else {
        0.0
    }
}

//! Checkpoint rows (with their lineage: the checkpoint each was initialised from) and the
//! evaluations of each. The checkpoint files are the directory `checkpoints/<id>/`; the row
//! repeats what listings need from its `meta.json`.

use serde::Serialize;
use sqlx::any::AnyRow;
use sqlx::{AnyConnection, FromRow, Row};

use super::{json_column, now, parsed_column, Id, Store, StoreError};
use crate::domain::{CheckpointMeta, JobKind, Method, SceneRecord};

#[derive(Debug, Clone, Serialize)]
pub struct CheckpointRecord {
    pub id: Id,
    /// The job that wrote it.
    pub job: Option<Id>,
    pub scene: Option<Id>,
    /// The checkpoint it was initialised from.
    pub parent: Option<Id>,
    pub kind: JobKind,
    pub method: Option<Method>,
    pub resolution: u32,
    /// The preset its job's settings started from (a job that starts from it and names no
    /// preset continues with it).
    pub preset: Option<String>,
    pub goals: Vec<usize>,
    /// The rooms it was trained in, in its state order (`key` is the scene id; empty for a
    /// checkpoint of one room that did not record it, the one `scene` names).
    pub scenes: Vec<SceneRecord>,
    pub steps: u64,
    pub total_steps: u64,
    /// Whether the job ran its whole budget (a cancelled job's checkpoint is unfinished).
    pub finished: bool,
    pub metrics: serde_json::Value,
    pub created_at: String,
}

fn decode_error(e: StoreError) -> sqlx::Error {
    sqlx::Error::Decode(e.into())
}

fn method_name(method: Method) -> &'static str {
    method.name()
}

fn parse_method(name: &str) -> Option<Method> {
    Method::ALL.into_iter().find(|m| m.name() == name)
}

impl FromRow<'_, AnyRow> for CheckpointRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let kind: String = row.try_get("kind")?;
        let method: Option<String> = row.try_get("method")?;
        let goals: String = row.try_get("goals")?;
        let metrics: String = row.try_get("metrics")?;
        let scenes: Option<String> = row.try_get("scenes")?;
        Ok(CheckpointRecord {
            scenes: scenes
                .map(|s| json_column("scenes", &s))
                .transpose()
                .map_err(decode_error)?
                .unwrap_or_default(),
            id: row.try_get("id")?,
            job: row.try_get("job_id")?,
            scene: row.try_get("scene_id")?,
            parent: row.try_get("parent_id")?,
            kind: parsed_column("kind", &kind, JobKind::parse).map_err(decode_error)?,
            method: method
                .map(|m| parsed_column("method", &m, parse_method))
                .transpose()
                .map_err(decode_error)?,
            resolution: super::int_column(row, "resolution")?,
            preset: row.try_get("preset")?,
            goals: json_column("goals", &goals).map_err(decode_error)?,
            steps: row.try_get::<i64, _>("steps")? as u64,
            total_steps: row.try_get::<i64, _>("total_steps")? as u64,
            finished: super::flag_column(row, "finished")?,
            metrics: json_column("metrics", &metrics).map_err(decode_error)?,
            created_at: row.try_get("created_at")?,
        })
    }
}

/// A checkpoint directory to register.
#[derive(Debug, Clone)]
pub struct NewCheckpoint {
    pub id: Id,
    pub job: Id,
    pub scene: Option<Id>,
    pub parent: Option<Id>,
    pub meta: CheckpointMeta,
}

#[derive(Debug, Clone, Serialize)]
pub struct EvaluationRecord {
    pub id: Id,
    pub checkpoint: Id,
    pub job: Option<Id>,
    /// The evaluation report (per-goal table and the random policy's figures).
    pub report: serde_json::Value,
    pub created_at: String,
}

impl FromRow<'_, AnyRow> for EvaluationRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let report: String = row.try_get("report")?;
        Ok(EvaluationRecord {
            id: row.try_get("id")?,
            checkpoint: row.try_get("checkpoint_id")?,
            job: row.try_get("job_id")?,
            report: json_column("report", &report).map_err(decode_error)?,
            created_at: row.try_get("created_at")?,
        })
    }
}

#[derive(Debug, Clone)]
pub struct NewEvaluation {
    pub checkpoint: Id,
    pub job: Id,
    pub report: serde_json::Value,
}

/// Filters of a checkpoint listing.
#[derive(Debug, Clone, Default)]
pub struct CheckpointFilter {
    pub scene: Option<Id>,
    pub kind: Option<JobKind>,
    pub limit: u32,
}

/// A `LIKE` pattern matching a `scenes` column that lists room `scene`.
fn room_pattern(scene: Id) -> String {
    format!("%\"key\":\"{scene}\"%")
}

/// Inserts a checkpoint row inside the caller's transaction (the job's end).
pub(crate) async fn insert_checkpoint(
    connection: &mut AnyConnection,
    checkpoint: &NewCheckpoint,
) -> Result<(), StoreError> {
    let meta = &checkpoint.meta;
    sqlx::query(
        "INSERT INTO checkpoints (id, job_id, scene_id, parent_id, kind, method, resolution, goals, steps,
                                  total_steps, finished, metrics, created_at, preset, scenes)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15)",
    )
    .bind(checkpoint.id)
    .bind(checkpoint.job)
    .bind(checkpoint.scene)
    .bind(checkpoint.parent)
    .bind(meta.kind.name())
    .bind(meta.method.map(method_name))
    .bind(i64::from(meta.resolution))
    .bind(serde_json::to_string(&meta.goals).map_err(StoreError::corrupt)?)
    .bind(meta.steps as i64)
    .bind(meta.total_steps as i64)
    .bind(i64::from(meta.is_finished()))
    .bind(serde_json::to_string(&meta.metrics).map_err(StoreError::corrupt)?)
    .bind(now())
    .bind(meta.config.preset.map(|p| p.name()))
    .bind(serde_json::to_string(&meta.scenes).map_err(StoreError::corrupt)?)
    .execute(connection)
    .await?;
    Ok(())
}

/// Inserts an evaluation row inside the caller's transaction (the job's end).
pub(crate) async fn insert_evaluation(
    connection: &mut AnyConnection,
    evaluation: &NewEvaluation,
) -> Result<(), StoreError> {
    sqlx::query("INSERT INTO evaluations (id, checkpoint_id, job_id, report, created_at) VALUES ($1, $2, $3, $4, $5)")
        .bind(Id::new())
        .bind(evaluation.checkpoint)
        .bind(evaluation.job)
        .bind(serde_json::to_string(&evaluation.report).map_err(StoreError::corrupt)?)
        .bind(now())
        .execute(connection)
        .await?;
    Ok(())
}

impl Store {
    pub async fn checkpoint(&self, id: Id) -> Result<CheckpointRecord, StoreError> {
        sqlx::query_as("SELECT * FROM checkpoints WHERE id = $1")
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::not_found("checkpoint", id))
    }

    /// Checkpoints matching `filter`, newest first.
    pub async fn checkpoints(
        &self,
        filter: &CheckpointFilter,
    ) -> Result<Vec<CheckpointRecord>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT * FROM checkpoints
             WHERE ($1 IS NULL OR scene_id = $1 OR scenes LIKE $4) AND ($2 IS NULL OR kind = $2)
             ORDER BY seq DESC LIMIT $3",
        )
        .bind(filter.scene)
        .bind(filter.kind.map(JobKind::name))
        .bind(i64::from(filter.limit))
        .bind(filter.scene.map(room_pattern))
        .fetch_all(self.pool())
        .await?)
    }

    /// The checkpoint's ancestors, parent first.
    pub async fn checkpoint_ancestors(&self, id: Id) -> Result<Vec<CheckpointRecord>, StoreError> {
        // Lineage is acyclic by construction (a parent exists before its child); the depth
        // bound only guards against a hand-edited database.
        Ok(sqlx::query_as(
            "WITH RECURSIVE ancestry (id, depth) AS (
                 SELECT parent_id, 1 FROM checkpoints WHERE id = $1 AND parent_id IS NOT NULL
                 UNION ALL
                 SELECT c.parent_id, a.depth + 1 FROM checkpoints c JOIN ancestry a ON c.id = a.id
                 WHERE c.parent_id IS NOT NULL AND a.depth < 256
             )
             SELECT c.* FROM ancestry a JOIN checkpoints c ON c.id = a.id ORDER BY a.depth",
        )
        .bind(id)
        .fetch_all(self.pool())
        .await?)
    }

    /// Checkpoints initialised from this one, oldest first.
    pub async fn checkpoint_children(&self, id: Id) -> Result<Vec<CheckpointRecord>, StoreError> {
        Ok(
            sqlx::query_as("SELECT * FROM checkpoints WHERE parent_id = $1 ORDER BY seq")
                .bind(id)
                .fetch_all(self.pool())
                .await?,
        )
    }

    /// The newest checkpoint trained in `scene` (its first room or another) holding a policy
    /// (not a pretrain one), finished ones first: what "the scene's model" means to `/act`.
    pub async fn newest_policy_checkpoint(
        &self,
        scene: Id,
    ) -> Result<Option<CheckpointRecord>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT * FROM checkpoints WHERE (scene_id = $1 OR scenes LIKE $2) AND kind != 'pretrain'
             ORDER BY finished DESC, seq DESC LIMIT 1",
        )
        .bind(scene)
        .bind(room_pattern(scene))
        .fetch_optional(self.pool())
        .await?)
    }

    /// Every evaluation of a checkpoint, newest first (a checkpoint of several rooms is
    /// evaluated in each separately).
    pub async fn evaluations(&self, checkpoint: Id) -> Result<Vec<EvaluationRecord>, StoreError> {
        Ok(
            sqlx::query_as("SELECT * FROM evaluations WHERE checkpoint_id = $1 ORDER BY seq DESC")
                .bind(checkpoint)
                .fetch_all(self.pool())
                .await?,
        )
    }

    /// The newest evaluation of a checkpoint.
    pub async fn latest_evaluation(
        &self,
        checkpoint: Id,
    ) -> Result<Option<EvaluationRecord>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT * FROM evaluations WHERE checkpoint_id = $1 ORDER BY seq DESC LIMIT 1",
        )
        .bind(checkpoint)
        .fetch_optional(self.pool())
        .await?)
    }
}

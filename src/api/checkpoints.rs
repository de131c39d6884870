//! `/checkpoints`: list, describe (metadata and lineage), download weights, read the latest
//! evaluation or all of them.

use axum::extract::{Path, Request, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Json;
use serde::{Deserialize, Serialize};
use tower::ServiceExt;
use tower_http::services::ServeFile;

use super::error::join_error;
use super::extract::{parse_id, ApiQuery};
use super::{ApiError, AppState, Routes};
use crate::spec::{CheckpointMeta, JobKind};
use crate::store::checkpoints::{CheckpointFilter, CheckpointRecord, EvaluationRecord};
use crate::store::Id;
use crate::train::checkpoint::WEIGHTS_FILE;
use crate::train::Checkpoint;

const DEFAULT_LIMIT: u32 = 100;
const MAX_LIMIT: u32 = 1000;

pub fn router() -> Routes {
    Routes::new()
        .route("/checkpoints", get(list_checkpoints))
        .route("/checkpoints/{id}", get(get_checkpoint))
        .route("/checkpoints/{id}/weights", get(checkpoint_weights))
        .route("/checkpoints/{id}/evaluation", get(checkpoint_evaluation))
        .route("/checkpoints/{id}/evaluations", get(checkpoint_evaluations))
        .route(
            "/checkpoints/{id}/evaluations.csv",
            get(checkpoint_evaluations_csv),
        )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckpointQuery {
    scene: Option<String>,
    kind: Option<String>,
    limit: Option<u32>,
}

#[derive(Serialize)]
struct CheckpointList {
    checkpoints: Vec<CheckpointRecord>,
}

async fn list_checkpoints(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<CheckpointQuery>,
) -> Result<Json<CheckpointList>, ApiError> {
    let scene = query
        .scene
        .map(|s| {
            s.parse::<Id>()
                .map_err(|_| ApiError::BadRequest(format!("scene '{s}' is not an id (a UUID)")))
        })
        .transpose()?;
    let kind = query
        .kind
        .map(|k| {
            JobKind::parse(&k)
                .filter(|k| k.writes_checkpoint())
                .ok_or_else(|| {
                    ApiError::BadRequest(format!(
                        "unknown kind '{k}'; expected pretrain, train, baseline or finetune"
                    ))
                })
        })
        .transpose()?;
    let filter = CheckpointFilter {
        scene,
        kind,
        limit: query.limit.unwrap_or(DEFAULT_LIMIT).clamp(1, MAX_LIMIT),
    };
    Ok(Json(CheckpointList {
        checkpoints: state.store.checkpoints(&filter).await?,
    }))
}

/// A checkpoint with its full metadata and its place in the lineage.
#[derive(Serialize)]
struct CheckpointDetail {
    #[serde(flatten)]
    checkpoint: CheckpointRecord,
    meta: CheckpointMeta,
    /// Parent first, then its parent, up to a checkpoint trained from scratch.
    ancestors: Vec<LineageEntry>,
    /// Checkpoints initialised from this one.
    children: Vec<LineageEntry>,
}

#[derive(Serialize)]
struct LineageEntry {
    id: Id,
    kind: JobKind,
    steps: u64,
    created_at: String,
}

impl From<CheckpointRecord> for LineageEntry {
    fn from(record: CheckpointRecord) -> LineageEntry {
        LineageEntry {
            id: record.id,
            kind: record.kind,
            steps: record.steps,
            created_at: record.created_at,
        }
    }
}

async fn get_checkpoint(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<CheckpointDetail>, ApiError> {
    let id = parse_id("checkpoint", &id)?;
    let checkpoint = state.store.checkpoint(id).await?;
    let dir = state.store.checkpoint_path(id).await?;
    let opened = tokio::task::spawn_blocking(move || Checkpoint::open(&dir))
        .await
        .map_err(join_error)?
        .map_err(|e| {
            ApiError::internal(format!(
                "checkpoint {id} is registered but unreadable: {e:#}"
            ))
        })?;
    let ancestors = state.store.checkpoint_ancestors(id).await?;
    let children = state.store.checkpoint_children(id).await?;
    Ok(Json(CheckpointDetail {
        checkpoint,
        meta: opened.meta,
        ancestors: ancestors.into_iter().map(LineageEntry::from).collect(),
        children: children.into_iter().map(LineageEntry::from).collect(),
    }))
}

/// The `weights.safetensors` file (range requests supported).
async fn checkpoint_weights(
    State(state): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Response, ApiError> {
    let id = parse_id("checkpoint", &id)?;
    state.store.checkpoint(id).await?;
    let path = state.store.checkpoint_path(id).await?.join(WEIGHTS_FILE);
    let mut response = ServeFile::new_with_mime(
        &path,
        &"application/octet-stream".parse().expect("valid mime"),
    )
    .oneshot(request)
    .await
    .map_err(ApiError::internal)?
    .into_response();
    if response.status().is_success() {
        let disposition = format!("attachment; filename=\"{id}.safetensors\"");
        if let Ok(value) = HeaderValue::from_str(&disposition) {
            response
                .headers_mut()
                .insert(header::CONTENT_DISPOSITION, value);
        }
    } else if response.status() == axum::http::StatusCode::NOT_FOUND {
        return Err(ApiError::internal(format!(
            "checkpoint {id} is registered but its weights file is missing"
        )));
    }
    Ok(response)
}

async fn checkpoint_evaluation(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<EvaluationRecord>, ApiError> {
    let id = parse_id("checkpoint", &id)?;
    state.store.checkpoint(id).await?;
    state
        .store
        .latest_evaluation(id)
        .await?
        .map(Json)
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "checkpoint {id} has not been evaluated yet (queue an evaluate job)"
            ))
        })
}

#[derive(Serialize)]
struct EvaluationList {
    evaluations: Vec<EvaluationRecord>,
}

/// Every evaluation of the checkpoint, newest first: one per room for a checkpoint evaluated in
/// several (an empty list when none ran yet).
async fn checkpoint_evaluations(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<EvaluationList>, ApiError> {
    let id = parse_id("checkpoint", &id)?;
    state.store.checkpoint(id).await?;
    Ok(Json(EvaluationList {
        evaluations: state.store.evaluations(id).await?,
    }))
}

/// Every evaluation's per-goal table as CSV (`jobs::export::evaluations_csv`).
async fn checkpoint_evaluations_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("checkpoint", &id)?;
    state.store.checkpoint(id).await?;
    let evaluations = state.store.evaluations(id).await?;
    let csv = crate::jobs::export::evaluations_csv(&evaluations)
        .map_err(|e| ApiError::Internal(format!("writing the evaluations CSV: {e}")))?;
    Ok(super::jobs::download(
        "text/csv; charset=utf-8",
        &format!("checkpoint-{id}-evaluations.csv"),
        csv,
    ))
}

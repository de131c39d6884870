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
use crate::domain::{preprocessing_description, CheckpointMeta, JobKind};
use crate::scene::{Action, Motion};
use crate::store::checkpoints::{CheckpointFilter, CheckpointRecord, EvaluationRecord};
use crate::store::Id;
use crate::train::checkpoint::Checkpoint;
use crate::train::checkpoint::{PLANNER_FILE, WEIGHTS_FILE};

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
    /// What frames the model expects, per room.
    camera_contract: CameraContract,
    /// What each action does to the robot, per room.
    moves: Moves,
}

/// What an answer's action asks of the robot: docs/serving.md, "The robot's moves".
#[derive(Serialize)]
struct Moves {
    /// How headings and yaws are counted.
    frame: &'static str,
    /// What happens when the way is blocked.
    blocked: &'static str,
    rooms: Vec<RoomMoves>,
}

#[derive(Serialize)]
struct RoomMoves {
    scene: String,
    name: String,
    /// Metres between neighbouring cells of the room's scene; null (and no actions) for a
    /// scene no longer stored.
    grid_size: Option<f32>,
    /// The four actions in `/act`'s order (`probabilities` is indexed so).
    actions: Vec<Motion>,
}

const FRAME: &str = "forward is the robot's heading; a scene's heading counts clockwise seen from above (0 faces +z, 90 faces +x), so turn_right adds 90 degrees; yaw_change_rad is the same turn in REP 103 (counter-clockwise, radians), so turn_left is +pi/2";
const BLOCKED: &str = "a move the room does not allow (a wall, the edge of the walked area) leaves the robot where it was, facing the same way: do not move, and ask again";

/// The frames a checkpoint's model expects: what a robot's camera and its preprocessing must
/// reproduce (docs/serving.md, "The camera contract").
#[derive(Serialize)]
struct CameraContract {
    /// Frames are `resolution × resolution` 8-bit gray.
    resolution: u32,
    preprocessing_version: u32,
    /// What `frames_raw` must reproduce from a camera frame.
    preprocessing: String,
    window: &'static str,
    first_frame: &'static str,
    /// The camera of each room it was trained in: the views it learned from were taken so.
    rooms: Vec<RoomCamera>,
}

#[derive(Serialize)]
struct RoomCamera {
    scene: String,
    name: String,
    /// Horizontal field of view (degrees), camera height (metres; null when the capture could
    /// not tell) and downward tilt (degrees) from the room's scene; null for a scene that
    /// records no camera or is no longer stored.
    camera: Option<crate::scene::SceneCamera>,
    /// The size of the room's views, before the squash to `resolution²`.
    view_width: Option<u32>,
    view_height: Option<u32>,
}

const WINDOW: &str = "the last four views, oldest first (frames, frames_raw), or, in an /act episode, the newest one (frame, frame_raw)";
const FIRST_FRAME: &str = "before a robot has four views, it sends its first view alone as frame or frame_raw: that view fills the whole window, as training fills it with the start view at every episode's start";

/// The camera contract and the moves of each room the checkpoint was trained in.
async fn room_contracts(
    state: &AppState,
    record: &CheckpointRecord,
    meta: &CheckpointMeta,
) -> (CameraContract, Moves) {
    let mut rooms: Vec<(String, String)> = meta
        .scenes
        .iter()
        .map(|room| (room.key.clone(), room.name.clone()))
        .collect();
    if rooms.is_empty() {
        if let Some(scene) = record.scene {
            rooms.push((scene.to_string(), meta.scene_name.clone()));
        }
    }
    let mut cameras = Vec::with_capacity(rooms.len());
    let mut moves = Vec::with_capacity(rooms.len());
    for (key, name) in rooms {
        let loaded = match key.parse::<Id>() {
            Ok(id) => state.scenes.get(id).await.ok(),
            Err(_) => None,
        };
        let grid_size = loaded.as_ref().map(|l| l.scene.grid_size());
        moves.push(RoomMoves {
            scene: key.clone(),
            name: name.clone(),
            grid_size,
            actions: grid_size
                .map(|grid| Action::ALL.iter().map(|a| a.motion(grid)).collect())
                .unwrap_or_default(),
        });
        let (camera, size) = match &loaded {
            Some(loaded) if !loaded.scene.is_empty() => (
                loaded.scene.camera(),
                Some(loaded.scene.view(0).dimensions()),
            ),
            _ => (None, None),
        };
        cameras.push(RoomCamera {
            scene: key,
            name,
            camera,
            view_width: size.map(|s| s.0),
            view_height: size.map(|s| s.1),
        });
    }
    let contract = CameraContract {
        resolution: meta.resolution,
        preprocessing_version: meta.provenance.preprocessing,
        preprocessing: preprocessing_description(meta.provenance.preprocessing),
        window: WINDOW,
        first_frame: FIRST_FRAME,
        rooms: cameras,
    };
    let moves = Moves {
        frame: FRAME,
        blocked: BLOCKED,
        rooms: moves,
    };
    (contract, moves)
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
    // An alias names the checkpoint here too.
    let id = match id.parse::<Id>() {
        Ok(id) => id,
        Err(_) => {
            state
                .store
                .resolve_checkpoint(&id)
                .await
                .map_err(|_| {
                    ApiError::NotFound(format!(
                        "no checkpoint with id '{id}' (ids are UUIDs), and no alias of that name"
                    ))
                })?
                .0
        }
    };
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
    let (camera_contract, moves) = room_contracts(&state, &checkpoint, &opened.meta).await;
    Ok(Json(CheckpointDetail {
        camera_contract,
        moves,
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
    let record = state.store.checkpoint(id).await?;
    // A planner holds no weights: it serves its map's file (the scene it maps, its settings).
    let (file, mime, extension) = if record.method == Some(crate::domain::Method::Planner) {
        (PLANNER_FILE, "application/json", "planner.json")
    } else {
        (WEIGHTS_FILE, "application/octet-stream", "safetensors")
    };
    let path = state.store.checkpoint_path(id).await?.join(file);
    let mut response = ServeFile::new_with_mime(&path, &mime.parse().expect("valid mime"))
        .oneshot(request)
        .await
        .map_err(ApiError::internal)?
        .into_response();
    if response.status().is_success() {
        let disposition = format!("attachment; filename=\"{id}.{extension}\"");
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

//! `/scenes`: upload (any supported format, stored as a native zip), list, describe, view a
//! state, delete.

use std::sync::Arc;

use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Json;
use serde::Serialize;

use super::error::{join_error, scene_upload_error};
use super::extract::{parse_id, Upload};
use super::images::encode_png;
use super::{ApiError, AppState, Routes};
use crate::scene::archive::Limits;
use crate::scene::{Scene, SceneFormat};
use crate::store::scenes::{SceneRecord, SceneSource};

pub fn router() -> Routes {
    Routes::new()
        .route("/scenes", get(list_scenes).post(upload_scene))
        .route("/scenes/{id}", get(get_scene).delete(delete_scene))
        .route("/scenes/{id}/states/{state}/view", get(state_view))
}

#[derive(Serialize)]
struct SceneList {
    scenes: Vec<SceneRecord>,
}

async fn upload_scene(State(state): State<AppState>, upload: Upload) -> Result<Response, ApiError> {
    let source_name = upload.filename.clone().unwrap_or_else(|| "upload".into());
    let limits = Limits {
        max_input_bytes: state.settings.max_upload_bytes,
        ..Limits::default()
    };
    let bytes = upload.bytes;
    let format = SceneFormat::sniff(&bytes);
    let scene =
        tokio::task::spawn_blocking(move || Scene::from_bytes(&source_name, &bytes, &limits))
            .await
            .map_err(join_error)?
            .map_err(scene_upload_error)?;
    let Some(format) = format else {
        return Err(ApiError::internal(
            "a scene parsed from bytes of no known format",
        ));
    };
    let scene = Arc::new(scene);
    let record = state
        .store
        .add_scene(scene.clone(), SceneSource::from(format))
        .await?;
    state.scenes.insert(record.id, scene);
    tracing::info!(scene = %record.id, name = %record.name, states = record.states, "scene added");
    let location = format!("/scenes/{}", record.id);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(record),
    )
        .into_response())
}

async fn list_scenes(State(state): State<AppState>) -> Result<Json<SceneList>, ApiError> {
    Ok(Json(SceneList {
        scenes: state.store.scenes().await?,
    }))
}

/// One scene with every state's pose, so a client can draw the grid and caption views.
#[derive(Serialize)]
struct SceneDetail {
    #[serde(flatten)]
    record: SceneRecord,
    poses: Vec<crate::scene::Pose>,
}

async fn get_scene(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SceneDetail>, ApiError> {
    let id = parse_id("scene", &id)?;
    let record = state.store.scene(id).await?;
    let loaded = state.scenes.get(id).await?;
    Ok(Json(SceneDetail {
        record,
        poses: loaded.scene.poses().to_vec(),
    }))
}

async fn delete_scene(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let id = parse_id("scene", &id)?;
    state.store.delete_scene(id).await?;
    state.scenes.evict(id);
    tracing::info!(scene = %id, "scene deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// The state's view as PNG, as stored (before preprocessing).
async fn state_view(
    State(state): State<AppState>,
    Path((id, state_text)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let id = parse_id("scene", &id)?;
    let record = state.store.scene(id).await?;
    let view = state_text
        .parse::<u32>()
        .ok()
        .filter(|&s| s < record.states)
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "scene {id} has no state '{state_text}' (states are 0..{})",
                record.states - 1
            ))
        })?;
    let loaded = state.scenes.get(id).await?;
    let png = tokio::task::spawn_blocking(move || encode_png(loaded.scene.view(view as usize)))
        .await
        .map_err(join_error)??;
    // A stored scene never changes, so its views may be cached (privately: they may be behind
    // a token).
    Ok((
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "private, max-age=86400, immutable"),
        ],
        png,
    )
        .into_response())
}

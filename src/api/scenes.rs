//! `/scenes`: upload (any supported format, stored as a native zip; a capture becomes a
//! `capture` job), list, describe, view a state, the map of a captured scene, delete.

use std::sync::Arc;

use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Json;
use serde::Serialize;

use super::captures::{self, LOOKED_FOR};
use super::error::{join_error, scene_upload_error};
use super::extract::{parse_id, ApiQuery, Upload};
use super::images::encode_png;
use super::{ApiError, AppState, Routes};
use crate::scene::archive::{self, Limits};
use crate::scene::{capture, Scene, SceneCamera, SceneFormat};
use crate::store::scenes::{SceneRecord, SceneSource};

pub fn router() -> Routes {
    Routes::new()
        .route("/scenes", get(list_scenes).post(upload_scene))
        .route("/scenes/{id}", get(get_scene).delete(delete_scene))
        .route("/scenes/{id}/states/{state}/view", get(state_view))
        .route("/scenes/{id}/map.png", get(scene_map))
}

#[derive(Serialize)]
struct SceneList {
    scenes: Vec<SceneRecord>,
}

/// A native scene (HDF5, or an archive holding `scene.json`) is stored: `201`. An archive
/// holding a capture is kept and queued as a `capture` job built with the query's options:
/// `202`. An archive holding neither is `400`.
async fn upload_scene(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<Vec<(String, String)>>,
    upload: Upload,
) -> Result<Response, ApiError> {
    let options = captures::options_from_query(&query)?;
    let source_name = upload.filename.clone().unwrap_or_else(|| "upload".into());
    let limits = Limits {
        max_input_bytes: state.settings.max_upload_bytes,
        ..Limits::default()
    };
    let bytes = upload.bytes;
    let format = SceneFormat::sniff(&bytes);
    if matches!(format, Some(SceneFormat::Zip | SceneFormat::TarGz)) {
        let (name, archived, read_limits) = (source_name.clone(), bytes.clone(), limits.clone());
        let files = tokio::task::spawn_blocking(move || {
            archive::read_files(&name, &archived, &read_limits)
        })
        .await
        .map_err(join_error)?
        .map_err(scene_upload_error)?;
        if !archive::holds_manifest(&files) {
            if capture::detect(&files).is_none() {
                return Err(ApiError::Unprocessable(format!(
                    "{source_name}: holds neither {LOOKED_FOR}"
                )));
            }
            let filename = upload.filename.as_deref();
            return captures::queue_capture(&state, files, options, filename, bytes).await;
        }
    }
    // The request is well formed; what it uploaded takes no build options.
    if !query.is_empty() {
        return Err(ApiError::Unprocessable(format!(
            "query parameters ({}) are build options of a capture upload; {source_name} is a native scene",
            query.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>().join(", ")
        )));
    }
    add_native_scene(&state, source_name, bytes, format, limits).await
}

async fn add_native_scene(
    state: &AppState,
    source_name: String,
    bytes: axum::body::Bytes,
    format: Option<SceneFormat>,
    limits: Limits,
) -> Result<Response, ApiError> {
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
    /// Metres between neighbouring cells.
    grid_size: f32,
    /// The camera the views were taken with, when the scene records it.
    camera: Option<SceneCamera>,
    /// How the scene was built from a capture (its report), when it was.
    capture: Option<serde_json::Value>,
    /// How many views each state has (its best, and a capture's other frames of it), indexed
    /// by state, and all of them together.
    view_counts: Vec<usize>,
    total_views: usize,
}

async fn get_scene(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SceneDetail>, ApiError> {
    let id = parse_id("scene", &id)?;
    let record = state.store.scene(id).await?;
    let loaded = state.scenes.get(id).await?;
    let scene = &loaded.scene;
    Ok(Json(SceneDetail {
        record,
        poses: scene.poses().to_vec(),
        grid_size: scene.grid_size(),
        camera: scene.camera(),
        capture: scene.capture_report().cloned(),
        view_counts: (0..scene.len()).map(|s| scene.view_count(s)).collect(),
        total_views: scene.total_views(),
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

/// A top-down map of the scene as PNG: its cells, moves and (for a captured scene) where the
/// capture's frames were.
async fn scene_map(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("scene", &id)?;
    state.store.scene(id).await?;
    let loaded = state.scenes.get(id).await?;
    let png = tokio::task::spawn_blocking(move || capture::map::map_png(&loaded.scene))
        .await
        .map_err(join_error)?
        .map_err(|e| ApiError::internal(format!("drawing the map of scene {id}: {e}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "private, max-age=86400, immutable"),
        ],
        png,
    )
        .into_response())
}

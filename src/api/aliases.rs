//! `/aliases`: names pinned to checkpoints. `PUT /aliases/{name}` with `{"checkpoint": id}`
//! creates the alias (201) or moves it (200); `/act` and jobs accept the name wherever they take
//! a checkpoint id, so a robot pins `prod` and the operator moves it.

use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::get;
use axum::Json;
use serde::{Deserialize, Serialize};

use super::extract::ApiJson;
use super::{ApiError, AppState, Routes};
use crate::store::aliases::{check_alias_name, AliasRecord};
use crate::store::StoreError;

pub fn router() -> Routes {
    Routes::new().route("/aliases", get(list_aliases)).route(
        "/aliases/{name}",
        get(get_alias).put(put_alias).delete(delete_alias),
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PutAlias {
    /// A checkpoint id, or another alias (the new alias then points where that one does now).
    checkpoint: String,
}

#[derive(Serialize)]
struct AliasList {
    aliases: Vec<AliasRecord>,
}

async fn list_aliases(State(state): State<AppState>) -> Result<Json<AliasList>, ApiError> {
    Ok(Json(AliasList {
        aliases: state.store.aliases().await?,
    }))
}

fn missing(name: &str) -> ApiError {
    ApiError::NotFound(format!("no alias named '{name}'"))
}

async fn get_alias(
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<Json<AliasRecord>, ApiError> {
    state
        .store
        .alias(&name)
        .await
        .map(Json)
        .map_err(|e| match e {
            StoreError::NotFound { .. } => missing(&name),
            other => other.into(),
        })
}

async fn put_alias(
    State(state): State<AppState>,
    Path(name): Path<String>,
    ApiJson(body): ApiJson<PutAlias>,
) -> Result<(StatusCode, Json<AliasRecord>), ApiError> {
    check_alias_name(&name).map_err(ApiError::Unprocessable)?;
    let (checkpoint, _) = state
        .store
        .resolve_checkpoint(&body.checkpoint)
        .await
        .map_err(|e| match e {
            StoreError::NotFound { .. } => ApiError::Unprocessable(format!(
                "\"checkpoint\": '{}' is neither a checkpoint id (a UUID) nor an alias",
                body.checkpoint
            )),
            other => other.into(),
        })?;
    let (record, created) =
        state
            .store
            .put_alias(&name, checkpoint)
            .await
            .map_err(|e| match e {
                StoreError::NotFound { .. } => ApiError::Unprocessable(format!(
                    "\"checkpoint\": checkpoint {checkpoint} does not exist"
                )),
                other => other.into(),
            })?;
    state.inference.forget_alias(&name);
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((status, Json(record)))
}

async fn delete_alias(
    State(state): State<AppState>,
    Path(name): Path<String>,
) -> Result<StatusCode, ApiError> {
    state.store.delete_alias(&name).await.map_err(|e| match e {
        StoreError::NotFound { .. } => missing(&name),
        other => other.into(),
    })?;
    state.inference.forget_alias(&name);
    Ok(StatusCode::NO_CONTENT)
}

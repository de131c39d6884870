//! `/healthz`: whether the server can do its work (the database answers). Open even when a
//! token is configured, for load balancers and orchestrators.

use axum::extract::State;
use axum::routing::get;
use axum::Json;
use serde::Serialize;

use super::{ApiError, AppState, Routes};

pub fn router() -> Routes {
    Routes::new().route("/healthz", get(health))
}

#[derive(Serialize)]
struct Health {
    status: &'static str,
    version: &'static str,
    database: &'static str,
    workers: usize,
    running_jobs: usize,
}

async fn health(State(state): State<AppState>) -> Result<Json<Health>, ApiError> {
    state
        .store
        .ping()
        .await
        .map_err(|e| ApiError::Unavailable {
            detail: format!("the database does not answer: {e}"),
            retry_after: Some(5),
        })?;
    Ok(Json(Health {
        status: "ok",
        version: env!("CARGO_PKG_VERSION"),
        database: "ok",
        workers: state.settings.workers,
        running_jobs: state.jobs.running_count(),
    }))
}

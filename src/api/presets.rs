//! `/presets`: the named starting points of a job's settings, each with its settings per job
//! kind and the time such a job takes on this server.

use axum::extract::State;
use axum::routing::get;
use axum::Json;
use serde::Serialize;
use serde_json::Map;

use super::{ApiError, AppState, Routes};
use crate::domain::{JobConfig, JobKind, Preset};
use crate::jobs::rates::RateBook;
use crate::jobs::submit;

pub fn router() -> Routes {
    Routes::new().route("/presets", get(list_presets))
}

#[derive(Serialize)]
struct PresetList {
    /// The preset of a job that names none and starts from no checkpoint, on this server.
    default: Preset,
    /// False while the server measures the presets' speeds (just after start-up).
    measured: bool,
    presets: Vec<PresetInfo>,
}

#[derive(Serialize)]
struct PresetInfo {
    name: Preset,
    summary: &'static str,
    default: bool,
    /// By job kind: the settings a job of that kind gets, and how long it would take here.
    jobs: Map<String, serde_json::Value>,
}

#[derive(Serialize)]
struct PresetJob {
    config: JobConfig,
    /// Seconds a job of this kind with these settings takes here, queued now (`None` where
    /// no such job has been measured on this server; always for evaluate, which depends on
    /// its goals).
    expected_seconds: Option<f64>,
}

async fn list_presets(State(state): State<AppState>) -> Result<Json<PresetList>, ApiError> {
    let default = state.settings.submit.preset_for(&Map::new(), false);
    let rates: &RateBook = state.jobs.rates();
    let active = state.store.active_job_count().await?;
    let mut presets = Vec::new();
    for preset in Preset::ALL {
        let mut jobs = Map::new();
        for kind in JobKind::ALL {
            let asked = serde_json::json!({ "preset": preset.name() });
            let config =
                submit::job_config(kind, Some(asked), None, &state.settings.submit, false)?;
            let expected_seconds = if kind == JobKind::Evaluate {
                None
            } else {
                let load = state.jobs.load_beside(&config, active);
                rates.estimate(kind, &config, 1, load)
            };
            let job = PresetJob {
                config,
                expected_seconds,
            };
            jobs.insert(
                kind.name().into(),
                serde_json::to_value(job).map_err(|e| ApiError::Internal(e.to_string()))?,
            );
        }
        presets.push(PresetInfo {
            name: preset,
            summary: preset.summary(),
            default: preset == default,
            jobs,
        });
    }
    Ok(Json(PresetList {
        default,
        measured: rates.is_ready(),
        presets,
    }))
}

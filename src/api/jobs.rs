//! `/jobs`: submit (validated up front), list, inspect, follow (metric series and a live
//! Server-Sent Events stream), cancel.

use std::convert::Infallible;
use std::time::Duration;

use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Json;
use futures::Stream;
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast::error::RecvError;
use tokio::sync::{broadcast, watch};

use super::extract::{parse_id, ApiJson, ApiQuery};
use super::{ApiError, AppState, Routes};
use crate::domain::JobKind;
use crate::jobs::submit::{self, JobRequest};
use crate::jobs::{export, JobEvent};
use crate::store::jobs::{CancelOutcome, JobFilter, JobRecord, JobStatus, MetricPoint};
use crate::store::{Id, Store};

const DEFAULT_LIMIT: u32 = 100;
const MAX_LIMIT: u32 = 1000;

pub fn router() -> Routes {
    Routes::new()
        .route("/jobs", get(list_jobs).post(submit_job))
        .route("/jobs/{id}", get(get_job))
        .route("/jobs/{id}/metrics", get(job_metrics))
        .route("/jobs/{id}/metrics.csv", get(job_metrics_csv))
        .route("/jobs/{id}/config", get(job_config))
        .route("/jobs/{id}/tensorboard", get(job_tensorboard))
        .route("/jobs/{id}/events", get(job_events))
        .route("/jobs/{id}/cancel", post(cancel_job))
}

async fn submit_job(
    State(state): State<AppState>,
    ApiJson(request): ApiJson<JobRequest>,
) -> Result<Response, ApiError> {
    let job = submit::prepare(request, &state.store, &state.settings.submit).await?;
    let record = state.jobs.submit(job).await?;
    tracing::info!(job = %record.id, kind = record.kind.name(), "job queued");
    let location = format!("/jobs/{}", record.id);
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(record),
    )
        .into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JobQuery {
    status: Option<String>,
    kind: Option<String>,
    scene: Option<String>,
    limit: Option<u32>,
}

#[derive(Serialize)]
struct JobList {
    jobs: Vec<JobRecord>,
}

async fn list_jobs(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<JobQuery>,
) -> Result<Json<JobList>, ApiError> {
    let status = query
        .status
        .map(|s| {
            JobStatus::parse(&s).ok_or_else(|| {
                let known: Vec<_> = JobStatus::ALL.iter().map(|s| s.name()).collect();
                ApiError::BadRequest(format!(
                    "unknown status '{s}'; expected one of {}",
                    known.join(", ")
                ))
            })
        })
        .transpose()?;
    let kind = query
        .kind
        .map(|k| {
            JobKind::parse(&k).ok_or_else(|| {
                let known: Vec<_> = JobKind::EVERY.iter().map(|k| k.name()).collect();
                ApiError::BadRequest(format!(
                    "unknown kind '{k}'; expected one of {}",
                    known.join(", ")
                ))
            })
        })
        .transpose()?;
    let scene = query
        .scene
        .map(|s| {
            s.parse::<Id>()
                .map_err(|_| ApiError::BadRequest(format!("scene '{s}' is not an id (a UUID)")))
        })
        .transpose()?;
    let filter = JobFilter {
        status,
        kind,
        scene,
        limit: query.limit.unwrap_or(DEFAULT_LIMIT).clamp(1, MAX_LIMIT),
    };
    Ok(Json(JobList {
        jobs: state.store.jobs(&filter).await?,
    }))
}

/// Longest `?wait=` on `GET /jobs/{id}`, in seconds.
pub const MAX_WAIT_SECONDS: u64 = 60;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JobWait {
    wait: Option<u64>,
}

/// The job; with `?wait=SECONDS`, once it has ended or when the time is up, whichever is
/// first (held a second short of the request timeout, so the answer is the job, not a timeout).
async fn get_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<JobWait>,
) -> Result<Json<JobRecord>, ApiError> {
    let id = parse_id("job", &id)?;
    let wait = match query.wait {
        Some(seconds) if seconds > MAX_WAIT_SECONDS => {
            return Err(ApiError::BadRequest(format!(
                "wait={seconds}: at most {MAX_WAIT_SECONDS} seconds"
            )))
        }
        Some(seconds) => Duration::from_secs(seconds).min(
            state
                .settings
                .request_timeout
                .saturating_sub(Duration::from_secs(1)),
        ),
        None => Duration::ZERO,
    };
    // Subscribed before reading the row, so an end between the two is not missed.
    let mut receiver = state.jobs.events().subscribe();
    let job = state.store.job(id).await?;
    if job.status.is_terminal() || wait.is_zero() {
        return Ok(Json(job));
    }
    let deadline = tokio::time::Instant::now() + wait;
    let mut shutdown = state.shutdown.clone();
    // The row is read again now and then too, in case an event went missing on the way.
    let mut recheck = tokio::time::interval(Duration::from_secs(5));
    recheck.tick().await;
    loop {
        tokio::select! {
            received = receiver.recv() => match received {
                Ok(event) if event.job() == id && event.is_final() => break,
                Ok(_) => continue,
                Err(RecvError::Lagged(_)) => {}
                Err(RecvError::Closed) => break,
            },
            _ = recheck.tick() => {}
            _ = tokio::time::sleep_until(deadline) => break,
            changed = shutdown.changed() => {
                if changed.is_err() || *shutdown.borrow() {
                    break;
                }
            }
        }
        if state.store.job(id).await?.status.is_terminal() {
            break;
        }
    }
    Ok(Json(state.store.job(id).await?))
}

#[derive(Serialize)]
struct MetricSeries {
    job: Id,
    points: Vec<MetricPoint>,
}

async fn job_metrics(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<MetricSeries>, ApiError> {
    let id = parse_id("job", &id)?;
    state.store.job(id).await?;
    Ok(Json(MetricSeries {
        job: id,
        points: state.store.job_metrics(id).await?,
    }))
}

/// The metric series as CSV, one row per progress report (`jobs::export::metrics_csv`).
async fn job_metrics_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("job", &id)?;
    state.store.job(id).await?;
    let points = state.store.job_metrics(id).await?;
    let csv = export::metrics_csv(&points)
        .map_err(|e| ApiError::Internal(format!("writing the metrics CSV: {e}")))?;
    Ok(download(
        "text/csv; charset=utf-8",
        &format!("job-{id}-metrics.csv"),
        csv,
    ))
}

/// The job's resolved configuration, every key with its preset, as a file that `--config
/// FILE` and a job's `config` take, so the run can be repeated exactly.
async fn job_config(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("job", &id)?;
    let job = state.store.job(id).await?;
    if job.kind == JobKind::Capture {
        return Err(ApiError::Conflict(format!(
            "job {id} is a capture build: its options are POST /scenes's query parameters, not a job config"
        )));
    }
    let body = serde_json::to_vec_pretty(&job.config)
        .map_err(|e| ApiError::Internal(format!("writing the config: {e}")))?;
    Ok(download(
        "application/json",
        &format!("job-{id}-config.json"),
        body,
    ))
}

/// The job's TensorBoard run as a tar, its entries named from the log directory down
/// (`SCENE/RUN/events.out.tfevents…`): unpacked in a log directory, it adds the run.
async fn job_tensorboard(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("job", &id)?;
    let job = state.store.job(id).await?;
    let logdir = state.settings.tensorboard_dir.clone();
    let no_run = || {
        ApiError::NotFound(format!(
            "job {id} ({}, {}) has no TensorBoard run on this server: capture and evaluate jobs write none of their own (an evaluation goes to its checkpoint's run), a job writes its run once it starts, and a job run by another machine's worker is in that machine's log directory",
            job.kind.name(),
            job.status.name()
        ))
    };
    let logdir = logdir.ok_or_else(no_run)?;
    let tar = tokio::task::spawn_blocking(move || {
        crate::jobs::tensorboard::find_run(&logdir, id)
            .map(|run| crate::jobs::tensorboard::run_tar(&logdir, &run))
    })
    .await
    .map_err(|e| ApiError::Internal(format!("packing the TensorBoard run: {e}")))?
    .ok_or_else(no_run)?
    .map_err(|e| ApiError::Internal(format!("packing the TensorBoard run: {e}")))?;
    Ok(download(
        "application/x-tar",
        &format!("job-{id}-tensorboard.tar"),
        tar,
    ))
}

/// A body served as a file to save, named.
pub(super) fn download(content_type: &'static str, filename: &str, body: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{filename}\""),
            ),
        ],
        body,
    )
        .into_response()
}

/// `200` with the job when it is now cancelled, `202` when a running job has been asked to
/// stop, `409` when it had already ended.
async fn cancel_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id("job", &id)?;
    match state.jobs.cancel(id).await? {
        CancelOutcome::Cancelled(job) => Ok((StatusCode::OK, Json(job)).into_response()),
        CancelOutcome::Stopping(job) => Ok((StatusCode::ACCEPTED, Json(job)).into_response()),
        CancelOutcome::AlreadyEnded(job) => Err(ApiError::Conflict(format!(
            "job {id} has already ended ({})",
            job.status.name()
        ))),
    }
}

/// The job's events: first its current row (`status`), then `progress`, `checkpoint` and
/// `status` events as they happen; the stream ends after the job's final status.
async fn job_events(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = parse_id("job", &id)?;
    // Subscribed before reading the row, so nothing between the two is missed.
    let receiver = state.jobs.events().subscribe();
    let job = state.store.job(id).await?;
    let follower = EventFollower {
        job: id,
        store: state.store.clone(),
        receiver,
        shutdown: state.shutdown.clone(),
        next: Some(JobEvent::status(&job)),
        ended: false,
    };
    let stream = futures::stream::unfold(follower, |mut follower| async move {
        let event = follower.next_event().await?;
        Some((Ok(sse_event(&event)), follower))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

fn sse_event(event: &JobEvent) -> Event {
    Event::default()
        .event(event.name())
        .json_data(event)
        .unwrap_or_else(|_| Event::default().event("error").data("unserialisable event"))
}

struct EventFollower {
    job: Id,
    store: Store,
    receiver: broadcast::Receiver<JobEvent>,
    shutdown: watch::Receiver<bool>,
    next: Option<JobEvent>,
    ended: bool,
}

impl EventFollower {
    /// The next event of this job; `None` ends the stream (job ended, server shutting down).
    async fn next_event(&mut self) -> Option<JobEvent> {
        if self.ended || *self.shutdown.borrow() {
            return None;
        }
        if let Some(event) = self.next.take() {
            self.ended = event.is_final();
            return Some(event);
        }
        loop {
            tokio::select! {
                received = self.receiver.recv() => match received {
                    Ok(event) if event.job() == self.job => {
                        self.ended = event.is_final();
                        return Some(event);
                    }
                    Ok(_) => continue,
                    // Missed events: the row says where the job is now.
                    Err(RecvError::Lagged(_)) => {
                        let job = self.store.job(self.job).await.ok()?;
                        let event = JobEvent::status(&job);
                        self.ended = event.is_final();
                        return Some(event);
                    }
                    Err(RecvError::Closed) => return None,
                },
                changed = self.shutdown.changed() => {
                    if changed.is_err() || *self.shutdown.borrow() {
                        return None;
                    }
                }
            }
        }
    }
}

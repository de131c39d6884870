//! Job events across processes sharing a PostgreSQL database, through `LISTEN`/`NOTIFY`: every
//! process sends its own events on one channel and broadcasts the others' to its SSE streams,
//! so a job running on any worker shows on every API server's stream and page. A queued job's
//! event also wakes idle workers everywhere, instead of their waiting for the next poll.
//!
//! Notifications are delivered after their transaction commits, in commit order, to listeners
//! connected at the time; a listener that reconnects misses what was sent meanwhile. That is
//! the events' promise already (a slow SSE subscriber misses events too): the rows are the
//! record, and a stream starts from them. A status event carries only the job's id (a
//! notification holds at most 8000 bytes, and a job row with its config can be larger): the
//! listener reads the row.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use sqlx::postgres::PgListener;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::{JobEvent, JobQueue};
use crate::store::jobs::JobStatus;
use crate::store::{Id, Store};

/// The `NOTIFY` channel.
pub const CHANNEL: &str = "hausr_job_events";

/// What one notification carries.
#[derive(Debug, Serialize, Deserialize)]
struct Wire {
    /// The sending process, so it skips its own events.
    origin: Id,
    job: Id,
    #[serde(flatten)]
    event: WireEvent,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "lowercase")]
enum WireEvent {
    Status {
        status: String,
    },
    Progress {
        step: u64,
        total_steps: u64,
        progress: f64,
        frames_per_second: f64,
        metrics: serde_json::Value,
    },
    Checkpoint {
        step: u64,
    },
}

impl Wire {
    fn new(origin: Id, event: &JobEvent) -> Wire {
        let (job, event) = match event {
            JobEvent::Status { job } => (
                job.id,
                WireEvent::Status {
                    status: job.status.name().to_owned(),
                },
            ),
            JobEvent::Progress {
                job,
                step,
                total_steps,
                progress,
                frames_per_second,
                metrics,
            } => (
                *job,
                WireEvent::Progress {
                    step: *step,
                    total_steps: *total_steps,
                    progress: *progress,
                    frames_per_second: *frames_per_second,
                    metrics: metrics.clone(),
                },
            ),
            JobEvent::Checkpoint { job, step } => (*job, WireEvent::Checkpoint { step: *step }),
        };
        Wire { origin, job, event }
    }
}

/// Sends this process's events to the others and broadcasts theirs here, until the runtime
/// ends. `url` is the database's (the listener holds a connection of its own).
pub fn start(store: Store, queue: JobQueue, url: String) -> Vec<JoinHandle<()>> {
    let origin = Id::new();
    let (sender, mut outgoing) = mpsc::unbounded_channel::<JobEvent>();
    queue.events().relay_to(sender);
    let pool = store.pool().clone();
    // One task sends in publication order.
    let notifier = tokio::spawn(async move {
        while let Some(event) = outgoing.recv().await {
            let payload = match serde_json::to_string(&Wire::new(origin, &event)) {
                Ok(payload) => payload,
                Err(e) => {
                    tracing::warn!(error = %e, "could not encode a job event");
                    continue;
                }
            };
            let sent = sqlx::query("SELECT pg_notify($1, $2)")
                .bind(CHANNEL)
                .bind(payload)
                .execute(&pool)
                .await;
            if let Err(e) = sent {
                tracing::warn!(error = %e, "could not send a job event to other processes");
            }
        }
    });
    let listener = tokio::spawn(async move {
        loop {
            if let Err(e) = listen(&store, &queue, &url, origin).await {
                tracing::warn!(error = %e, "job events from other processes interrupted; reconnecting");
            }
            tokio::time::sleep(Duration::from_secs(1)).await;
        }
    });
    vec![notifier, listener]
}

async fn listen(store: &Store, queue: &JobQueue, url: &str, origin: Id) -> Result<(), sqlx::Error> {
    let mut listener = PgListener::connect(url).await?;
    listener.listen(CHANNEL).await?;
    loop {
        let notification = listener.recv().await?;
        let wire: Wire = match serde_json::from_str(notification.payload()) {
            Ok(wire) => wire,
            Err(e) => {
                tracing::warn!(error = %e, "an unreadable job event from another process");
                continue;
            }
        };
        if wire.origin == origin {
            continue;
        }
        let event = match wire.event {
            WireEvent::Status { status } => {
                if status == JobStatus::Queued.name() {
                    queue.wake_workers();
                }
                match store.job(wire.job).await {
                    Ok(job) => JobEvent::status(&job),
                    Err(e) => {
                        tracing::warn!(job = %wire.job, error = %e, "could not read a job another process changed");
                        continue;
                    }
                }
            }
            WireEvent::Progress {
                step,
                total_steps,
                progress,
                frames_per_second,
                metrics,
            } => JobEvent::Progress {
                job: wire.job,
                step,
                total_steps,
                progress,
                frames_per_second,
                metrics,
            },
            WireEvent::Checkpoint { step } => JobEvent::Checkpoint {
                job: wire.job,
                step,
            },
        };
        queue.events().publish_relayed(event);
    }
}

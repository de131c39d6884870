//! What happens to jobs, as it happens: status changes, progress reports and checkpoints,
//! broadcast to every subscriber (the Server-Sent Events streams). A subscriber that falls too
//! far behind misses events, never slows a job: the database keeps the full record.
//!
//! With a shared database the events of jobs running in other processes arrive through
//! [`super::relay`]: events published here are also handed to the relay (when one is set),
//! and events the relay brings in are broadcast without being handed back.

use std::sync::{Arc, OnceLock};

use serde::Serialize;
use tokio::sync::{broadcast, mpsc};

use crate::domain::ProgressReport;
use crate::store::jobs::JobRecord;
use crate::store::Id;

/// Events a slow subscriber may lag behind before it starts missing some.
const CAPACITY: usize = 1024;

#[derive(Debug, Clone, Serialize)]
#[serde(tag = "event", rename_all = "lowercase")]
pub enum JobEvent {
    /// The job's row after a status change (queued, running, and each end).
    Status { job: Box<JobRecord> },
    Progress {
        job: Id,
        step: u64,
        total_steps: u64,
        progress: f64,
        frames_per_second: f64,
        metrics: serde_json::Value,
    },
    /// A checkpoint at `step` is durably written.
    Checkpoint { job: Id, step: u64 },
}

impl JobEvent {
    pub fn status(job: &JobRecord) -> JobEvent {
        JobEvent::Status {
            job: Box::new(job.clone()),
        }
    }

    pub fn progress(job: Id, report: &ProgressReport) -> JobEvent {
        JobEvent::Progress {
            job,
            step: report.step,
            total_steps: report.total,
            progress: report.fraction(),
            frames_per_second: report.frames_per_second,
            metrics: serde_json::to_value(&report.metrics).unwrap_or_default(),
        }
    }

    pub fn job(&self) -> Id {
        match self {
            JobEvent::Status { job } => job.id,
            JobEvent::Progress { job, .. } | JobEvent::Checkpoint { job, .. } => *job,
        }
    }

    /// The SSE event name.
    pub fn name(&self) -> &'static str {
        match self {
            JobEvent::Status { .. } => "status",
            JobEvent::Progress { .. } => "progress",
            JobEvent::Checkpoint { .. } => "checkpoint",
        }
    }

    /// Whether this is the job's last event (a status that will not change).
    pub fn is_final(&self) -> bool {
        matches!(self, JobEvent::Status { job } if job.status.is_terminal())
    }
}

/// The broadcast channel. Cheap to clone.
#[derive(Debug, Clone)]
pub struct JobEvents {
    sender: broadcast::Sender<JobEvent>,
    /// Where this process's own events also go, to reach other processes.
    relay: Arc<OnceLock<mpsc::UnboundedSender<JobEvent>>>,
}

impl Default for JobEvents {
    fn default() -> Self {
        JobEvents {
            sender: broadcast::channel(CAPACITY).0,
            relay: Arc::default(),
        }
    }
}

impl JobEvents {
    /// Broadcasts an event of this process (and hands it to the relay, if any).
    pub fn publish(&self, event: JobEvent) {
        if let Some(relay) = self.relay.get() {
            let _ = relay.send(event.clone());
        }
        // No subscribers is normal.
        let _ = self.sender.send(event);
    }

    /// Broadcasts an event another process published.
    pub fn publish_relayed(&self, event: JobEvent) {
        let _ = self.sender.send(event);
    }

    /// Sends this process's events to `relay` too, from now on (set once).
    pub fn relay_to(&self, relay: mpsc::UnboundedSender<JobEvent>) {
        let _ = self.relay.set(relay);
    }

    pub fn subscribe(&self) -> broadcast::Receiver<JobEvent> {
        self.sender.subscribe()
    }
}

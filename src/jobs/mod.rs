//! The job system: a queue in SQLite ([`crate::store::jobs`]), a pool of workers that claim
//! and run jobs ([`worker`]), what they run ([`runner`]), how requests become jobs
//! ([`submit`]) and the live event stream ([`events`]).
//!
//! [`JobQueue`] is the handle the API holds: it queues jobs (waking an idle worker), cancels
//! them (reaching a running job through its stop flag within one training update, without
//! waiting for a heartbeat) and hands out event subscriptions.

mod events;
pub mod export;
mod fresh_model;
pub mod rates;
pub mod relay;
mod runner;
pub mod submit;
pub mod tensorboard;
mod worker;

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};

use tokio::sync::Notify;

pub use events::{JobEvent, JobEvents};
pub use fresh_model::{sharpen_policy, FreshModelRunner};
pub use runner::{JobOutput, JobRunner, JobSpec, LibraryRunner};
pub use worker::{Worker, WorkerPool, WorkerSettings};

use rates::{Load, RateBook};

use crate::domain::JobConfig;
use crate::store::jobs::{CancelOutcome, JobRecord, NewJob};
use crate::store::{Id, Store, StoreError};

/// Why a running job is asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// A user cancelled it: it ends `cancelled`, keeping its checkpoint.
    Cancel,
    /// The server is shutting down: it goes back to the queue and resumes after the restart.
    Shutdown,
    /// This run no longer holds the job's lease (the database said so, or could not be
    /// reached for long enough that the lease may have run out): it stops without recording
    /// anything, and whoever claims the job next resumes it.
    LeaseLost,
    /// One of its checkpoints could not be published to the object store: it goes back to
    /// the queue, wound back to the last one that was, and its worker claims nothing until
    /// the store answers again. Training on would be work no other machine could resume from.
    Unpublished,
}

/// A running job's stop request, read by its `Progress::should_stop` between updates.
#[derive(Debug, Default)]
pub struct StopFlag(AtomicU8);

impl StopFlag {
    const RUN: u8 = 0;
    const CANCEL: u8 = 1;
    const SHUTDOWN: u8 = 2;
    const LEASE_LOST: u8 = 3;
    const UNPUBLISHED: u8 = 4;

    /// Asks the job to stop. A lost lease outranks everything (the run may not write any
    /// more); a cancel outranks a shutdown or a failed publish: a job cancelled during a
    /// shutdown must not come back after the restart.
    pub fn request(&self, reason: StopReason) {
        match reason {
            StopReason::LeaseLost => self.0.store(Self::LEASE_LOST, Ordering::SeqCst),
            StopReason::Cancel => {
                let _ = self
                    .0
                    .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |now| {
                        (now != Self::LEASE_LOST).then_some(Self::CANCEL)
                    });
            }
            StopReason::Shutdown | StopReason::Unpublished => {
                let to = match reason {
                    StopReason::Shutdown => Self::SHUTDOWN,
                    _ => Self::UNPUBLISHED,
                };
                let _ = self
                    .0
                    .compare_exchange(Self::RUN, to, Ordering::SeqCst, Ordering::SeqCst);
            }
        }
    }

    pub fn reason(&self) -> Option<StopReason> {
        match self.0.load(Ordering::SeqCst) {
            Self::CANCEL => Some(StopReason::Cancel),
            Self::SHUTDOWN => Some(StopReason::Shutdown),
            Self::LEASE_LOST => Some(StopReason::LeaseLost),
            Self::UNPUBLISHED => Some(StopReason::Unpublished),
            _ => None,
        }
    }

    pub fn is_requested(&self) -> bool {
        self.0.load(Ordering::SeqCst) != Self::RUN
    }
}

/// The API's handle on the job system. Cheap to clone.
#[derive(Debug, Clone)]
pub struct JobQueue {
    store: Store,
    events: JobEvents,
    wake: Arc<Notify>,
    running: Arc<Mutex<HashMap<Id, Arc<StopFlag>>>>,
    shutting_down: Arc<AtomicBool>,
    rates: Arc<RateBook>,
    /// Jobs this process's pool runs at once, and the cores they share: whether a queued job
    /// will run beside others.
    capacity: (usize, usize),
}

impl JobQueue {
    /// A queue whose estimates know no rates yet (see [`JobQueue::with_rates`]).
    pub fn new(store: Store) -> JobQueue {
        JobQueue::with_rates(store, Arc::new(RateBook::new(false)), (1, 1))
    }

    /// A queue that estimates jobs' durations from `rates`, for a pool of `capacity.0` jobs
    /// at once sharing `capacity.1` cores.
    pub fn with_rates(store: Store, rates: Arc<RateBook>, capacity: (usize, usize)) -> JobQueue {
        JobQueue {
            store,
            events: JobEvents::default(),
            wake: Arc::new(Notify::new()),
            running: Arc::default(),
            shutting_down: Arc::default(),
            rates,
            capacity,
        }
    }

    pub fn rates(&self) -> &Arc<RateBook> {
        &self.rates
    }

    /// Whether a job of `config` will run beside others when `active` jobs are queued or
    /// running: whether the pool can run it with company and has some.
    pub fn load_beside(&self, config: &JobConfig, active: u64) -> Load {
        let (jobs_at_once, cores) = self.capacity;
        let room = jobs_at_once.min(cores / self.rates.cores_of(config));
        if room > 1 && active > 0 {
            Load::Shared
        } else {
            Load::Alone
        }
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    pub fn events(&self) -> &JobEvents {
        &self.events
    }

    /// Queues a validated job, with the time it should take here, and wakes an idle worker.
    pub async fn submit(&self, mut job: NewJob) -> Result<JobRecord, StoreError> {
        let active = self.store.active_job_count().await?;
        let load = self.load_beside(&job.config, active);
        job.expected_seconds = self
            .rates
            .estimate_when_ready(job.kind, &job.config, job.goal_count(), load)
            .await;
        let record = self.store.insert_job(job).await?;
        self.events.publish(JobEvent::status(&record));
        self.wake.notify_waiters();
        Ok(record)
    }

    /// Queues a capture job whose upload is already kept under `id`
    /// ([`Store::put_capture_upload`]), with its build options as its config, and wakes an
    /// idle worker.
    pub async fn submit_capture(
        &self,
        id: Id,
        options: &serde_json::Value,
    ) -> Result<JobRecord, StoreError> {
        let record = self.store.insert_capture_job(id, options).await?;
        self.events.publish(JobEvent::status(&record));
        self.wake.notify_waiters();
        Ok(record)
    }

    /// Cancels a queued job, or asks a running one to stop.
    pub async fn cancel(&self, id: Id) -> Result<CancelOutcome, StoreError> {
        let outcome = self.store.request_cancel(id).await?;
        match &outcome {
            CancelOutcome::Cancelled(job) => {
                // No worker will run it: its upload goes now.
                if job.kind == crate::domain::JobKind::Capture {
                    self.store.remove_capture_upload(job.id).await;
                }
                self.events.publish(JobEvent::status(job))
            }
            CancelOutcome::Stopping(_) => {
                // A job running in this process stops at its next update; one claimed but not
                // yet registered learns of it from its first heartbeat.
                if let Some(flag) = self.running.lock().expect("running jobs lock").get(&id) {
                    flag.request(StopReason::Cancel);
                }
            }
            CancelOutcome::AlreadyEnded(_) => {}
        }
        Ok(outcome)
    }

    /// Asks every running job to stop for a shutdown, and every job claimed from now on too.
    pub fn stop_all_for_shutdown(&self) {
        self.shutting_down.store(true, Ordering::SeqCst);
        for flag in self.running.lock().expect("running jobs lock").values() {
            flag.request(StopReason::Shutdown);
        }
    }

    /// Wakes idle workers of this process (a job was queued, here or elsewhere).
    pub fn wake_workers(&self) {
        self.wake.notify_waiters();
    }

    /// Registers a job a worker has just claimed, returning its stop flag.
    fn register(&self, id: Id) -> Arc<StopFlag> {
        let flag = Arc::new(StopFlag::default());
        self.running
            .lock()
            .expect("running jobs lock")
            .insert(id, flag.clone());
        // After the insert, so a shutdown that began meanwhile cannot be missed.
        if self.shutting_down.load(Ordering::SeqCst) {
            flag.request(StopReason::Shutdown);
        }
        flag
    }

    fn unregister(&self, id: Id) {
        self.running.lock().expect("running jobs lock").remove(&id);
    }

    /// Jobs running in this process.
    pub fn running_count(&self) -> usize {
        self.running.lock().expect("running jobs lock").len()
    }
}

#[cfg(test)]
mod tests;

//! Capture jobs: a worker fetches the upload, builds the scene on a blocking thread (reporting
//! its progress into the job's row), and saves it; the job's end registers it. A cancel or a
//! shutdown stops waiting for the build at once: its result is dropped when the thread ends,
//! and nothing is stored.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, OwnedSemaphorePermit};

use super::{panic_message, AbortOnDrop, Worker};
use crate::jobs::{JobEvent, StopFlag, StopReason};
use crate::scene::archive::{self, Limits};
use crate::scene::capture::{self, BuildOptions, Built};
use crate::scene::SceneError;
use crate::store::jobs::{JobEnd, JobRecord, CAPTURE_STEPS};
use crate::store::Id;

/// How often a waiting worker looks at the job's stop flag.
const STOP_POLL: Duration = Duration::from_millis(100);

/// The smallest step of progress worth a write (besides a new message).
const PROGRESS_STEP: f64 = 0.01;

impl Worker {
    /// Runs capture job `job` holding one core (`core`, released when the build thread ends).
    pub(super) async fn run_capture(
        &self,
        job: &JobRecord,
        stop: Arc<StopFlag>,
        core: OwnedSemaphorePermit,
    ) -> JobEnd {
        let options: BuildOptions = match serde_json::from_value(job.config.clone()) {
            Ok(options) => options,
            Err(e) => return failed(format!("the stored capture options do not parse: {e}")),
        };
        let path = match self.store().capture_upload_path(job.id).await {
            Ok(path) => path,
            Err(e) => return failed(format!("fetching the capture upload: {e}")),
        };
        let _heartbeat = AbortOnDrop(self.spawn_heartbeat(job.id, job.attempts, stop.clone()));
        let (reports, recorder) = self.spawn_capture_recorder(job.id, job.attempts, stop.clone());
        let _recorder = AbortOnDrop(recorder);
        let source = options
            .name
            .clone()
            .unwrap_or_else(|| "capture upload".into());
        let build = tokio::task::spawn_blocking(move || {
            let _core = core;
            let bytes = std::fs::read(&path).map_err(|e| SceneError::io(&source, e))?;
            let limits = Limits {
                max_input_bytes: bytes.len() as u64,
                ..Limits::default()
            };
            let files = archive::read_files(&source, &bytes, &limits)?;
            drop(bytes);
            let mut last: Option<(f64, String)> = None;
            let mut progress = |fraction: f64, message: &str| {
                let worth = last.as_ref().is_none_or(|(done, said)| {
                    said != message || fraction - done >= PROGRESS_STEP || fraction >= 1.0
                });
                if worth {
                    last = Some((fraction, message.to_owned()));
                    let _ = reports.send((fraction, message.to_owned()));
                }
            };
            capture::build(&source, &files, &options, &mut progress)
        });
        tokio::pin!(build);
        let outcome = loop {
            tokio::select! {
                done = &mut build => break Some(done),
                _ = tokio::time::sleep(STOP_POLL) => {
                    if stop.is_requested() {
                        break None;
                    }
                }
            }
        };
        if let Some(reason) = stop.reason() {
            return stopped(reason);
        }
        match outcome {
            None => failed("the capture build stopped unasked".into()),
            Some(Err(join)) => failed(format!(
                "the capture build panicked: {}",
                panic_message(join)
            )),
            Some(Ok(Err(error))) => failed(error.to_string()),
            Some(Ok(Ok(built))) => self.save_built(built).await,
        }
    }

    /// Saves a built scene's archive for the job's end to register.
    async fn save_built(&self, built: Built) -> JobEnd {
        let report = match serde_json::to_value(&built.report) {
            Ok(report) => report,
            Err(e) => return failed(format!("the capture report does not serialise: {e}")),
        };
        match self.store().save_scene_file(Arc::new(built.scene)).await {
            Ok(scene) => JobEnd::Captured { scene, report },
            Err(e) => failed(format!("storing the built scene: {e}")),
        }
    }

    /// Removes the archive of a scene a capture job saved but could not register.
    pub(super) async fn discard_capture(&self, scene: Option<Id>) {
        if let Some(scene) = scene {
            self.store().discard_scene_file(scene).await;
        }
    }

    /// Writes the build's progress (fraction, message) to the job's row and the event stream.
    fn spawn_capture_recorder(
        &self,
        job: Id,
        attempt: u32,
        stop: Arc<StopFlag>,
    ) -> (
        mpsc::UnboundedSender<(f64, String)>,
        tokio::task::JoinHandle<()>,
    ) {
        let (sender, mut receiver) = mpsc::unbounded_channel::<(f64, String)>();
        let queue = self.queue.clone();
        let handle = tokio::spawn(async move {
            while let Some((fraction, message)) = receiver.recv().await {
                if stop.reason() == Some(StopReason::LeaseLost) {
                    continue;
                }
                let store = queue.store();
                if let Err(e) = store
                    .record_capture_progress(job, attempt, fraction, &message)
                    .await
                {
                    tracing::error!(%job, error = %e, "could not record a capture job's progress");
                    continue;
                }
                let fraction = fraction.clamp(0.0, 1.0);
                queue.events().publish(JobEvent::Progress {
                    job,
                    step: (fraction * CAPTURE_STEPS as f64).round() as u64,
                    total_steps: CAPTURE_STEPS,
                    progress: fraction,
                    frames_per_second: 0.0,
                    metrics: serde_json::json!({ "message": message }),
                });
            }
        });
        (sender, handle)
    }
}

fn failed(error: String) -> JobEnd {
    JobEnd::Failed { error }
}

/// How a capture job stopped before its scene was stored ends: nothing is kept.
fn stopped(reason: StopReason) -> JobEnd {
    match reason {
        StopReason::Cancel => JobEnd::Cancelled { checkpoint: None },
        StopReason::Shutdown | StopReason::LeaseLost | StopReason::Unpublished => JobEnd::Requeued,
    }
}

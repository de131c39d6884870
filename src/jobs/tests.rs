//! The job system's execution paths with runners that train nothing: claiming order, how each
//! kind of end is recorded, cancellation (direct and through the database), shutdown and crash
//! recovery.

use std::sync::Arc;
use std::time::{Duration, Instant};

use image::RgbImage;

use super::*;
use crate::domain::{CheckpointMeta, JobConfig, JobKind, ProgressReport};
use crate::scene::{Pose, Scene};
use crate::scene_cache::SceneCache;
use crate::store::jobs::{JobStatus, NewJob};
use crate::train::checkpoint::{write_meta, WEIGHTS_FILE};
use crate::train::{Progress, Stopped};

#[derive(Clone, Copy)]
enum Behaviour {
    Succeed,
    Fail,
    Panic,
    /// Reports progress until asked to stop, then writes a checkpoint and stops.
    RunUntilStopped,
}

struct FakeRunner(Behaviour);

fn write_fake_checkpoint(spec: &JobSpec, steps: u64) -> CheckpointMeta {
    let out = spec.out.as_ref().expect("an output directory");
    std::fs::create_dir_all(out).unwrap();
    std::fs::write(out.join(WEIGHTS_FILE), b"not really safetensors").unwrap();
    let meta = CheckpointMeta {
        version: CheckpointMeta::VERSION,
        kind: spec.kind,
        method: None,
        net: spec.config.net.clone(),
        resolution: spec.config.run.resolution,
        scene_name: spec.scene.name().into(),
        scene_states: spec.scene.len(),
        goals: spec.goals.clone(),
        steps,
        updates: steps / 10,
        total_steps: spec.config.run.steps,
        metrics: [("value_loss".to_string(), 0.5)].into(),
        parent: None,
        config: spec.config.clone(),
        created_at: crate::domain::now_rfc3339(),
        held_out_goals: None,
        scenes: Vec::new(),
        provenance: Default::default(),
        arrival: None,
    };
    write_meta(out, &meta).unwrap();
    meta
}

impl JobRunner for FakeRunner {
    fn run(&self, spec: &JobSpec, progress: &mut dyn Progress) -> anyhow::Result<JobOutput> {
        let report = |progress: &mut dyn Progress, step| {
            progress.report(&ProgressReport {
                step,
                total: spec.config.run.steps,
                frames_per_second: 100.0,
                metrics: [
                    ("entropy".to_string(), 1.0),
                    ("value_loss".to_string(), f64::NAN),
                ]
                .into(),
            })
        };
        match self.0 {
            Behaviour::Succeed if spec.kind == JobKind::Evaluate => Ok(JobOutput::Evaluation(
                serde_json::json!({"checkpoint": "/some/path", "goals": []}),
            )),
            Behaviour::Succeed => {
                report(progress, spec.config.run.steps / 2);
                let meta = write_fake_checkpoint(spec, spec.config.run.steps);
                progress.checkpoint_written(spec.out.as_deref().unwrap(), spec.config.run.steps);
                report(progress, spec.config.run.steps);
                Ok(JobOutput::Checkpoint(Box::new(meta)))
            }
            Behaviour::Fail => anyhow::bail!("the scene is haunted"),
            Behaviour::Panic => panic!("a tensor had the wrong shape"),
            Behaviour::RunUntilStopped => {
                let mut step = 0;
                loop {
                    step += 10;
                    report(progress, step);
                    if step == 20 {
                        write_fake_checkpoint(spec, step);
                        progress.checkpoint_written(spec.out.as_deref().unwrap(), step);
                    }
                    if progress.should_stop() {
                        write_fake_checkpoint(spec, step);
                        progress.checkpoint_written(spec.out.as_deref().unwrap(), step);
                        return Err(Stopped { steps: step }.into());
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        }
    }
}

/// Succeeds after a while, counting how many of its jobs ran at once.
#[derive(Default)]
struct OverlapRunner {
    running: std::sync::atomic::AtomicUsize,
    most: std::sync::atomic::AtomicUsize,
}

impl JobRunner for Arc<OverlapRunner> {
    fn run(&self, spec: &JobSpec, _progress: &mut dyn Progress) -> anyhow::Result<JobOutput> {
        use std::sync::atomic::Ordering::SeqCst;
        let now = self.running.fetch_add(1, SeqCst) + 1;
        self.most.fetch_max(now, SeqCst);
        std::thread::sleep(Duration::from_millis(300));
        self.running.fetch_sub(1, SeqCst);
        Ok(JobOutput::Checkpoint(Box::new(write_fake_checkpoint(
            spec,
            spec.config.run.steps,
        ))))
    }
}

struct Harness {
    _dir: tempfile::TempDir,
    store: Store,
    queue: JobQueue,
    scenes: SceneCache,
    scene: Id,
}

impl Harness {
    async fn new() -> Harness {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).await.unwrap();
        let poses = vec![
            Pose {
                x: 0.0,
                z: 0.0,
                heading: 0,
            },
            Pose {
                x: 0.0,
                z: 0.0,
                heading: 90,
            },
        ];
        let next = vec![
            [None, None, Some(1), Some(1)],
            [None, None, Some(0), Some(0)],
        ];
        let views = (0..2)
            .map(|s| RgbImage::from_pixel(8, 6, image::Rgb([s * 100, 50, 50])))
            .collect();
        let scene = Arc::new(Scene::new("test", "two-states", poses, next, views).unwrap());
        let scene = store
            .add_scene(scene, crate::store::scenes::SceneSource::Generated)
            .await
            .unwrap()
            .id;
        let queue = JobQueue::new(store.clone());
        let scenes = SceneCache::new(store.dir().clone(), 2);
        Harness {
            _dir: dir,
            store,
            queue,
            scenes,
            scene,
        }
    }

    fn worker(&self, behaviour: Behaviour) -> Worker {
        let settings = WorkerSettings {
            heartbeat: Duration::from_millis(50),
            idle_poll: Duration::from_millis(50),
            cores: 2,
            ..WorkerSettings::default()
        };
        Worker::new(
            "test",
            self.queue.clone(),
            self.scenes.clone(),
            Arc::new(FakeRunner(behaviour)),
            settings,
        )
    }

    async fn submit(&self, kind: JobKind, checkpoint: Option<Id>) -> JobRecord {
        let job = NewJob {
            kind,
            scene: self.scene,
            goals: vec![1],
            rooms: Vec::new(),
            checkpoint,
            config: JobConfig {
                run: crate::domain::RunConfig {
                    steps: 100,
                    ..crate::domain::RunConfig::default()
                },
                ..JobConfig::default()
            },
            expected_seconds: None,
        };
        self.queue.submit(job).await.unwrap()
    }

    async fn wait_for(&self, id: Id, done: impl Fn(&JobRecord) -> bool) -> JobRecord {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let job = self.store.job(id).await.unwrap();
            if done(&job) {
                return job;
            }
            assert!(
                Instant::now() < deadline,
                "job {id} never got there: {job:?}"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_run_oldest_first_and_register_checkpoints_with_their_lineage() {
    let h = Harness::new().await;
    let worker = h.worker(Behaviour::Succeed);
    assert!(
        worker.try_execute_next().await.unwrap().is_none(),
        "an empty queue"
    );
    let first = h.submit(JobKind::Pretrain, None).await;
    let second = h.submit(JobKind::Pretrain, None).await;

    let done = worker.try_execute_next().await.unwrap().unwrap();
    assert_eq!(done.id, first.id, "the oldest job first");
    assert_eq!(
        (done.status, done.progress, done.attempts),
        (JobStatus::Succeeded, 1.0, 1)
    );
    assert_eq!(done.checkpoint_step, Some(100));
    let series = h.store.job_metrics(first.id).await.unwrap();
    assert_eq!(
        series.iter().map(|p| p.step).collect::<Vec<_>>(),
        vec![50, 100]
    );
    assert_eq!(
        series[0].metrics["value_loss"],
        serde_json::Value::Null,
        "NaN is stored as null"
    );
    let pretrained = first.output_checkpoint.unwrap();
    let checkpoint = h.store.checkpoint(pretrained).await.unwrap();
    assert_eq!(
        (checkpoint.kind, checkpoint.finished, checkpoint.job),
        (JobKind::Pretrain, true, Some(first.id))
    );
    assert_eq!(
        worker.try_execute_next().await.unwrap().unwrap().id,
        second.id
    );

    let trained = h.submit(JobKind::Train, Some(pretrained)).await;
    worker.try_execute_next().await.unwrap().unwrap();
    let trained_checkpoint = trained.output_checkpoint.unwrap();
    let ancestors = h
        .store
        .checkpoint_ancestors(trained_checkpoint)
        .await
        .unwrap();
    assert_eq!(
        ancestors.iter().map(|c| c.id).collect::<Vec<_>>(),
        vec![pretrained]
    );
    let children = h.store.checkpoint_children(pretrained).await.unwrap();
    assert_eq!(
        children.iter().map(|c| c.id).collect::<Vec<_>>(),
        vec![trained_checkpoint]
    );

    let evaluation = h.submit(JobKind::Evaluate, Some(trained_checkpoint)).await;
    assert_eq!(
        evaluation.output_checkpoint, None,
        "evaluations write no checkpoint"
    );
    let done = worker.try_execute_next().await.unwrap().unwrap();
    assert_eq!(done.status, JobStatus::Succeeded);
    let stored = h
        .store
        .latest_evaluation(trained_checkpoint)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(stored.job, Some(evaluation.id));
    assert_eq!(
        stored.report["checkpoint"],
        serde_json::json!(trained_checkpoint),
        "named by id, not path"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_or_panicking_job_ends_failed_with_its_error() {
    let h = Harness::new().await;
    let failed = h.submit(JobKind::Pretrain, None).await;
    let done = h
        .worker(Behaviour::Fail)
        .try_execute_next()
        .await
        .unwrap()
        .unwrap();
    assert_eq!((done.id, done.status), (failed.id, JobStatus::Failed));
    assert_eq!(done.error.as_deref(), Some("the scene is haunted"));

    let panicked = h.submit(JobKind::Pretrain, None).await;
    let done = h
        .worker(Behaviour::Panic)
        .try_execute_next()
        .await
        .unwrap()
        .unwrap();
    assert_eq!((done.id, done.status), (panicked.id, JobStatus::Failed));
    let error = done.error.unwrap();
    assert!(
        error.contains("panicked") && error.contains("wrong shape"),
        "{error}"
    );
    assert!(
        h.store
            .checkpoints(&Default::default())
            .await
            .unwrap()
            .is_empty(),
        "failures register nothing"
    );

    // The worker is still usable after a panic.
    h.submit(JobKind::Pretrain, None).await;
    let done = h
        .worker(Behaviour::Succeed)
        .try_execute_next()
        .await
        .unwrap()
        .unwrap();
    assert_eq!(done.status, JobStatus::Succeeded);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_stops_a_running_job_within_seconds_and_keeps_its_checkpoint() {
    let h = Harness::new().await;
    let job = h.submit(JobKind::Train, None).await;
    let worker = h.worker(Behaviour::RunUntilStopped);
    let running = tokio::spawn(async move { worker.try_execute_next().await });
    h.wait_for(job.id, |j| j.status == JobStatus::Running && j.step > 0)
        .await;

    let mut events = h.queue.events().subscribe();
    let asked = Instant::now();
    assert!(matches!(
        h.queue.cancel(job.id).await.unwrap(),
        crate::store::jobs::CancelOutcome::Stopping(_)
    ));
    let done = tokio::time::timeout(Duration::from_secs(5), running)
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .unwrap();
    assert!(
        asked.elapsed() < Duration::from_secs(2),
        "stopped in {:?}",
        asked.elapsed()
    );
    assert_eq!(done.status, JobStatus::Cancelled);
    let checkpoint = h
        .store
        .checkpoint(job.output_checkpoint.unwrap())
        .await
        .unwrap();
    assert!(
        !checkpoint.finished && checkpoint.steps > 0,
        "{checkpoint:?}"
    );
    assert_eq!(done.checkpoint_step, Some(checkpoint.steps));
    // The stream saw it end.
    let mut final_status = None;
    while let Ok(event) = events.try_recv() {
        if event.is_final() {
            final_status = Some(event);
        }
    }
    assert!(
        matches!(final_status, Some(JobEvent::Status { job }) if job.status == JobStatus::Cancelled)
    );
    assert!(matches!(
        h.queue.cancel(job.id).await.unwrap(),
        crate::store::jobs::CancelOutcome::AlreadyEnded(_)
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancel_recorded_in_the_database_reaches_the_job_through_its_heartbeat() {
    let h = Harness::new().await;
    let job = h.submit(JobKind::Train, None).await;
    let worker = h.worker(Behaviour::RunUntilStopped);
    let running = tokio::spawn(async move { worker.try_execute_next().await });
    h.wait_for(job.id, |j| j.status == JobStatus::Running).await;
    // As another process sharing the database would: the row only, no stop flag.
    h.store.request_cancel(job.id).await.unwrap();
    let done = tokio::time::timeout(Duration::from_secs(5), running)
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(done.status, JobStatus::Cancelled);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_whose_lease_was_taken_over_stops_and_records_nothing() {
    let h = Harness::new().await;
    let job = h.submit(JobKind::Train, None).await;
    let worker = h.worker(Behaviour::RunUntilStopped);
    let running = tokio::spawn(async move { worker.try_execute_next().await });
    h.wait_for(job.id, |j| j.checkpoint_step.is_some()).await;
    // As if this worker had gone quiet past its lease: another process requeues the job and
    // claims it (attempt 2) while the first run still runs.
    // (A heartbeat stamped in this very millisecond is not yet expired: try again.)
    let mut requeued = Vec::new();
    for _ in 0..100 {
        requeued = h
            .store
            .requeue_expired_leases(Duration::ZERO)
            .await
            .unwrap();
        if !requeued.is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    assert_eq!(requeued, vec![job.id]);
    let second = h.store.claim_next_job("other", &[]).await.unwrap().unwrap();
    assert_eq!(second.attempts, 2);
    // The first run's next heartbeat finds its lease gone: it stops, and its end is not
    // recorded over the second run's row.
    let stopped = tokio::time::timeout(Duration::from_secs(5), running)
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(stopped.attempts, 1);
    let row = h.store.job(job.id).await.unwrap();
    assert_eq!(
        (row.status, row.attempts, row.worker.as_deref()),
        (JobStatus::Running, 2, Some("other"))
    );
    assert_eq!(h.queue.running_count(), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_requeues_running_jobs_and_start_up_requeues_orphans() {
    let mut h = Harness::new().await;
    let job = h.submit(JobKind::Train, None).await;
    let pool = WorkerPool::start(1, h.worker(Behaviour::RunUntilStopped));
    h.wait_for(job.id, |j| j.checkpoint_step.is_some()).await;
    pool.shutdown(Duration::from_secs(5)).await;
    let requeued = h.store.job(job.id).await.unwrap();
    assert_eq!((requeued.status, requeued.attempts), (JobStatus::Queued, 1));
    assert_eq!(
        requeued.step,
        requeued.checkpoint_step.unwrap(),
        "wound back to its checkpoint"
    );
    assert!(
        h.store
            .checkpoints(&Default::default())
            .await
            .unwrap()
            .is_empty(),
        "not a result yet"
    );

    // A shut-down queue stops whatever is claimed from it; a restarted server has a new one.
    h.queue = JobQueue::new(h.store.clone());

    // A process that dies leaves the job running; the next start-up requeues it and trims the
    // series back to the last checkpoint.
    let claimed = h
        .store
        .claim_next_job("doomed", &[])
        .await
        .unwrap()
        .unwrap();
    assert_eq!((claimed.id, claimed.attempts), (job.id, 2));
    let checkpoint_step = claimed.checkpoint_step.unwrap();
    for step in [checkpoint_step + 10, checkpoint_step + 20] {
        let report = ProgressReport {
            step,
            total: 100,
            frames_per_second: 1.0,
            metrics: Default::default(),
        };
        h.store
            .record_progress(job.id, claimed.attempts, &report)
            .await
            .unwrap();
    }
    assert_eq!(h.store.requeue_interrupted_jobs().await.unwrap(), 1);
    let orphan = h.store.job(job.id).await.unwrap();
    assert_eq!(
        (orphan.status, orphan.step),
        (JobStatus::Queued, checkpoint_step)
    );
    let series = h.store.job_metrics(job.id).await.unwrap();
    assert!(
        series.iter().all(|p| p.step <= checkpoint_step),
        "{series:?}"
    );

    // It resumes and can still be cancelled.
    let worker = h.worker(Behaviour::RunUntilStopped);
    let running = tokio::spawn(async move { worker.try_execute_next().await });
    h.wait_for(job.id, |j| j.status == JobStatus::Running).await;
    h.queue.cancel(job.id).await.unwrap();
    let done = tokio::time::timeout(Duration::from_secs(5), running)
        .await
        .unwrap()
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!((done.status, done.attempts), (JobStatus::Cancelled, 3));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queued_job_is_cancelled_at_once_and_never_runs() {
    let h = Harness::new().await;
    let job = h.submit(JobKind::Pretrain, None).await;
    assert!(matches!(
        h.queue.cancel(job.id).await.unwrap(),
        crate::store::jobs::CancelOutcome::Cancelled(_)
    ));
    assert!(h
        .worker(Behaviour::Succeed)
        .try_execute_next()
        .await
        .unwrap()
        .is_none());
    assert_eq!(
        h.store.job(job.id).await.unwrap().status,
        JobStatus::Cancelled
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_running_at_once_never_ask_for_more_cores_than_the_pool_has() {
    for (threads, expected) in [(2, 1), (1, 2)] {
        let h = Harness::new().await;
        let runner = Arc::new(OverlapRunner::default());
        let settings = WorkerSettings {
            heartbeat: Duration::from_millis(50),
            idle_poll: Duration::from_millis(20),
            cores: 2,
            ..WorkerSettings::default()
        };
        let worker = Worker::new(
            "cores",
            h.queue.clone(),
            h.scenes.clone(),
            Arc::new(runner.clone()),
            settings,
        );
        let pool = WorkerPool::start(2, worker);
        let mut ids = Vec::new();
        for _ in 0..2 {
            let mut config = JobConfig::default();
            config.run.steps = 100;
            config.run.threads = Some(threads);
            config.run.device = crate::domain::DeviceChoice::Cpu;
            let job = NewJob {
                kind: JobKind::Pretrain,
                scene: h.scene,
                goals: vec![1],
                rooms: Vec::new(),
                checkpoint: None,
                config,
                expected_seconds: None,
            };
            ids.push(h.queue.submit(job).await.unwrap().id);
        }
        for id in ids {
            let job = h.wait_for(id, |j| j.status.is_terminal()).await;
            assert_eq!(job.status, JobStatus::Succeeded, "{job:?}");
        }
        pool.shutdown(Duration::from_secs(5)).await;
        let most = runner.most.load(std::sync::atomic::Ordering::SeqCst);
        assert_eq!(
            most, expected,
            "jobs of {threads} cores each on a 2-core pool"
        );
    }
}

#[tokio::test]
async fn the_estimate_at_submission_counts_every_rooms_goals() {
    let h = Harness::new().await;
    let rates = Arc::new(RateBook::new(false));
    let config = JobConfig::default();
    // One goal's episodes took ten seconds, so each goal's take ten.
    rates.observe(JobKind::Evaluate, &config, 1, Duration::from_secs(10));
    let queue = JobQueue::with_rates(h.store.clone(), rates, (1, 1));
    let room = |goals: Vec<usize>| crate::store::jobs::JobRoom {
        scene: h.scene,
        name: "two-states".into(),
        goals,
        held_out_goals: Vec::new(),
    };
    let job = NewJob {
        kind: JobKind::Evaluate,
        scene: h.scene,
        goals: vec![1],
        rooms: vec![room(vec![1]), room(vec![0, 1])],
        checkpoint: None,
        config,
        expected_seconds: None,
    };
    assert_eq!(job.goal_count(), 3);
    let record = queue.submit(job).await.unwrap();
    let expected = record.expected_seconds.expect("a rate was observed");
    assert!(
        (expected - 30.0).abs() < 1e-9,
        "three goals over two rooms at ten seconds each, not the first room's one: {expected}"
    );
}

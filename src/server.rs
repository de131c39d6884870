//! `hausr serve` and `hausr worker`: the store, the worker pool and the HTTP API, by role.
//!
//! By default one process over one data dir does everything. Start-up takes the data dir's
//! lock (one server per data dir), opens the SQLite database, requeues jobs a dead process left
//! `running` (they resume from their checkpoints), removes files no row owns, and registers a
//! generated demo scene when there are no scenes, so a new user has something to try at once.
//!
//! With a PostgreSQL database (`database_url`) many processes share the store: API servers
//! (`workers: 0`), workers (role [`Role::Worker`]: jobs, `/healthz` and `/metrics` only) and
//! processes doing both. None of them takes the data dir's lock or requeues `running` jobs at
//! start-up (another process may be running them): a job whose worker died goes back to the
//! queue when its lease runs out. Nor do they sweep files at start-up, since another process
//! may be between writing a file and committing its row. Job events travel between them
//! through [`crate::jobs::relay`].
//!
//! Shutdown stops accepting requests, ends event streams, and asks running jobs to checkpoint
//! and go back to the queue.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::api::metrics::HttpMetrics;
use crate::api::{self, ApiSettings, AppState};
use crate::domain::Preset;
use crate::infer::{InferenceService, InferenceSettings};
use crate::jobs::rates::RateBook;
use crate::jobs::submit::SubmitDefaults;
use crate::jobs::{JobQueue, JobRunner, LibraryRunner, Worker, WorkerPool, WorkerSettings};
use crate::scene::render::{self, RenderOptions};
use crate::scene_cache::SceneCache;
use crate::store::files::{DataDir, DataDirLock};
use crate::store::objects::Objects;
use crate::store::scenes::SceneSource;
use crate::store::{Backend, Store};

/// What a process does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `hausr serve`: the API and `/act`, and jobs when `workers` > 0.
    Serve,
    /// `hausr worker`: jobs only (with `/healthz` and `/metrics`).
    Worker,
}

#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub role: Role,
    /// `postgres://…` for a store shared by many processes; `None`: SQLite in the data dir.
    pub database_url: Option<String>,
    /// `s3://bucket/prefix` or `file:///path`: where scenes, goal images and checkpoints are
    /// shared between machines; `None`: the data dir holds them.
    pub object_store: Option<String>,
    /// Where to listen; port 0 picks a free port ([`RunningServer::addr`] tells which).
    pub addr: SocketAddr,
    /// Holds the database and every stored file.
    pub data_dir: PathBuf,
    /// Jobs run at once.
    pub workers: usize,
    /// Cores per job, over its preset's (`None`: the preset's). With several workers, or
    /// `/act` sharing the machine, fewer per job lets jobs run side by side.
    pub job_threads: Option<usize>,
    /// The preset of jobs that name none (`None`: the one that fits their device).
    pub preset: Option<Preset>,
    /// Measure the presets' speeds at start-up, so that jobs are queued with the time they
    /// will take (a few seconds of every core; off in tests that do not look at it).
    pub calibrate: bool,
    /// When set, every route but `/healthz` needs `Authorization: Bearer <token>`.
    pub api_token: Option<String>,
    /// Largest request body.
    pub max_upload_bytes: u64,
    pub request_timeout: Duration,
    /// Largest mean difference (0..255) at which a goal image still matches a view.
    pub goal_match_max_distance: f32,
    /// The web page's files, served at `/` (a missing directory serves nothing).
    pub static_dir: Option<PathBuf>,
    /// Generate and register the demo scene when the data dir has no scenes.
    pub demo_scene: bool,
    /// Scenes kept decoded in memory.
    pub scene_cache_size: usize,
    pub worker_settings: WorkerSettings,
    /// How long a shutdown waits for running jobs to checkpoint and stop.
    pub shutdown_grace: Duration,
    /// How `/act` serves models (queue, batch, libtorch threads, device).
    pub act: InferenceSettings,
}

impl Default for ServeConfig {
    fn default() -> Self {
        let api = ApiSettings::default();
        ServeConfig {
            role: Role::Serve,
            database_url: None,
            object_store: None,
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("data"),
            workers: 1,
            job_threads: None,
            preset: None,
            calibrate: false,
            api_token: None,
            max_upload_bytes: api.max_upload_bytes,
            request_timeout: api.request_timeout,
            goal_match_max_distance: api.goal_match_max_distance,
            static_dir: Some(PathBuf::from("static")),
            demo_scene: true,
            scene_cache_size: 4,
            worker_settings: WorkerSettings::default(),
            shutdown_grace: Duration::from_secs(30),
            act: InferenceSettings::default(),
        }
    }
}

/// A started server. Dropping it leaves the server running until the runtime ends; call
/// [`RunningServer::shutdown`] to stop it cleanly.
pub struct RunningServer {
    addr: SocketAddr,
    stop: watch::Sender<bool>,
    task: JoinHandle<anyhow::Result<()>>,
}

impl RunningServer {
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://<addr>`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops the server and waits until it has stopped (jobs checkpointed and requeued,
    /// database closed, data dir unlocked).
    pub async fn shutdown(self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        self.task.await.context("the server task panicked")?
    }

    /// Waits until the server stops by itself (it only does on an error).
    pub async fn wait(self) -> anyhow::Result<()> {
        self.task.await.context("the server task panicked")?
    }
}

/// Tokio worker threads for the HTTP side: `requested`, or else the cores left once a busy
/// `/act` inference thread has its own (at least one). Jobs and image decoding run on the
/// blocking pool, which this does not limit. More workers than free cores slow the inference
/// thread they share cores with, and with it every answer (measured in docs/serving.md).
pub fn http_worker_threads(requested: Option<usize>, act: &InferenceSettings) -> usize {
    let cores = crate::device::available_cores();
    workers_beside(cores, requested, act.cpu_cores_busy(cores))
}

fn workers_beside(cores: usize, requested: Option<usize>, inference_cores: usize) -> usize {
    requested
        .filter(|&n| n > 0)
        .unwrap_or_else(|| cores.saturating_sub(inference_cores).max(1))
}

/// The multi-threaded runtime `hausr serve` (and `hausr bench act`) run the server on.
pub fn runtime(worker_threads: usize) -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(worker_threads.max(1))
        .enable_all()
        .build()
}

/// Runs the server until Ctrl-C or SIGTERM.
pub async fn serve(config: ServeConfig) -> anyhow::Result<()> {
    let RunningServer {
        addr,
        stop,
        mut task,
    } = start(config).await?;
    // A plain line whatever the log filter and format, so a script or test that asked for
    // port 0 can read which port it got.
    println!("hausr listening on http://{addr}");
    tracing::info!(url = %format!("http://{addr}"), "hausr is serving");
    tokio::select! {
        () = shutdown_signal() => {
            tracing::info!("shutting down");
            let _ = stop.send(true);
            task.await.context("the server task panicked")?
        }
        ended = &mut task => ended.context("the server task panicked")?,
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = terminate => {}
    }
}

/// Starts the server with the training library running jobs.
pub async fn start(config: ServeConfig) -> anyhow::Result<RunningServer> {
    start_with_runner(config, Arc::new(LibraryRunner)).await
}

/// Starts the server with another [`JobRunner`]: what runs each claimed job (the library's
/// training in [`start`]).
pub async fn start_with_runner(
    mut config: ServeConfig,
    runner: Arc<dyn JobRunner>,
) -> anyhow::Result<RunningServer> {
    // Every training job gets a TensorBoard run, in the data dir unless named elsewhere.
    config
        .worker_settings
        .tensorboard_dir
        .get_or_insert_with(|| config.data_dir.join("tensorboard"));
    let database_url = config.database_url.clone().filter(|u| !u.is_empty());
    let (store, lock) = open_store(&config, database_url.as_deref()).await?;
    if store.backend() == Backend::Sqlite {
        recover_from_last_run(&store).await?;
    }
    let scenes = SceneCache::for_store(&store, config.scene_cache_size);
    if config.role == Role::Serve && config.demo_scene && store.scene_count().await? == 0 {
        register_demo_scene(&store, &scenes).await?;
    }

    let cuda_available = tch::Cuda::is_available();
    let rates = Arc::new(RateBook::new(cuda_available));
    let cores = config.worker_settings.cores;
    let queue = JobQueue::with_rates(store.clone(), rates.clone(), (config.workers, cores));
    if config.calibrate && config.workers > 0 {
        calibrate_presets(rates, cuda_available, config.workers, cores);
    }
    // Named by process, so a job's row says which process of many is running it.
    let worker = Worker::new(
        format!("worker-{}", std::process::id()),
        queue.clone(),
        scenes.clone(),
        runner,
        config.worker_settings.clone(),
    );
    let pool = WorkerPool::start(config.workers, worker);
    let relay = match &database_url {
        Some(url) => crate::jobs::relay::start(store.clone(), queue.clone(), url.clone()),
        None => Vec::new(),
    };
    let role = role_name(&config);
    tracing::info!(
        role,
        database = store.backend().name(),
        object_store = store.objects().map(|o| o.url()),
        workers = config.workers,
        kinds = ?config.worker_settings.kinds,
        "starting"
    );

    let (stop, stopped) = watch::channel(false);
    let inference = Arc::new(InferenceService::new(
        store.clone(),
        scenes.clone(),
        config.act.clone(),
    )?);
    let state = AppState {
        store: store.clone(),
        scenes,
        jobs: queue,
        http_metrics: Arc::new(HttpMetrics::default()),
        settings: Arc::new(api_settings(&config, role, cuda_available)),
        shutdown: stopped.clone(),
        inference,
    };
    let listener = TcpListener::bind(config.addr)
        .await
        .with_context(|| format!("binding {}", config.addr))?;
    let addr = listener.local_addr()?;
    let grace = config.shutdown_grace;
    let task = tokio::spawn(async move {
        let _lock = lock;
        let mut stopped_http = stopped.clone();
        let served = axum::serve(listener, api::app(state))
            .with_graceful_shutdown(async move {
                let _ = stopped_http.wait_for(|stopped| *stopped).await;
            })
            .await;
        pool.shutdown(grace).await;
        for task in relay {
            task.abort();
        }
        store.close().await;
        served.context("serving HTTP")
    });
    Ok(RunningServer { addr, stop, task })
}

/// The store: SQLite in the data dir, under the data dir's lock (held while the server runs),
/// or the shared PostgreSQL database at `database_url`; with the object store when one is given.
async fn open_store(
    config: &ServeConfig,
    database_url: Option<&str>,
) -> anyhow::Result<(Store, Option<DataDirLock>)> {
    let (store, lock) = match database_url {
        None => {
            let dir = DataDir::create(&config.data_dir)
                .with_context(|| format!("preparing the data dir {}", config.data_dir.display()))?;
            let lock = dir.lock()?;
            let store = Store::open(&config.data_dir).await.with_context(|| {
                format!(
                    "opening the SQLite database in {}",
                    config.data_dir.display()
                )
            })?;
            (store, Some(lock))
        }
        Some(url) => (Store::connect(Some(url), &config.data_dir).await?, None),
    };
    let store = match config.object_store.as_deref().filter(|u| !u.is_empty()) {
        Some(url) => store.with_objects(Objects::connect(url).await?),
        None => store,
    };
    Ok((store, lock))
}

/// A single process's store after the last one stopped: jobs it left `running` go back to the
/// queue, and files no row owns are removed.
async fn recover_from_last_run(store: &Store) -> anyhow::Result<()> {
    let requeued = store.requeue_interrupted_jobs().await?;
    if requeued > 0 {
        tracing::info!(
            requeued,
            "jobs interrupted by the last shutdown are back in the queue"
        );
    }
    let swept = store.sweep_orphan_files().await?;
    if swept > 0 {
        tracing::info!(swept, "removed files no row owned");
    }
    Ok(())
}

/// Measures the presets' speeds on a blocking thread, so that jobs are queued with the time
/// they will take once it is done.
fn calibrate_presets(rates: Arc<RateBook>, cuda_available: bool, workers: usize, cores: usize) {
    let presets = crate::jobs::rates::presets_to_measure(cuda_available);
    rates.begin_calibration();
    tokio::task::spawn_blocking(move || {
        if let Err(e) = crate::jobs::rates::calibrate(&rates, &presets, workers, cores) {
            tracing::warn!(error = %format!("{e:#}"), "could not measure the presets' speeds; jobs are queued without an expected time until one like them has run");
        }
    });
}

/// What the process is, as `/metrics` and the logs say it.
fn role_name(config: &ServeConfig) -> &'static str {
    match (config.role, config.workers) {
        (Role::Worker, _) => "worker",
        (Role::Serve, 0) => "api",
        (Role::Serve, _) => "serve",
    }
}

fn api_settings(config: &ServeConfig, role: &'static str, cuda_available: bool) -> ApiSettings {
    ApiSettings {
        api_token: config.api_token.clone().filter(|t| !t.is_empty()),
        max_upload_bytes: config.max_upload_bytes,
        request_timeout: config.request_timeout,
        goal_match_max_distance: config.goal_match_max_distance,
        static_dir: config.static_dir.clone(),
        tensorboard_dir: config.worker_settings.tensorboard_dir.clone(),
        submit: SubmitDefaults {
            job_threads: config.job_threads,
            preset: config.preset,
            cuda_available,
        },
        workers: config.workers,
        role,
        jobs_only: config.role == Role::Worker,
    }
}

/// Renders the default layout and registers it.
async fn register_demo_scene(store: &Store, scenes: &SceneCache) -> anyhow::Result<()> {
    let layout = render::DEFAULT_LAYOUT;
    let scene =
        tokio::task::spawn_blocking(move || render::generate(layout, &RenderOptions::default()))
            .await?
            .with_context(|| format!("rendering the demo scene '{layout}'"))?;
    let scene = Arc::new(scene);
    let record = store
        .add_scene(scene.clone(), SceneSource::Generated)
        .await?;
    scenes.insert(record.id, scene);
    tracing::info!(scene = %record.id, layout, states = record.states, "registered the demo scene");
    Ok(())
}

#[cfg(test)]
mod worker_tests {
    use super::workers_beside;

    #[test]
    fn http_workers_leave_the_inference_thread_its_cores() {
        assert_eq!(workers_beside(2, None, 1), 1);
        assert_eq!(workers_beside(16, None, 1), 15);
        assert_eq!(workers_beside(16, None, 4), 12);
        // Never none, even when /act may use every core.
        assert_eq!(workers_beside(2, None, 2), 1);
        assert_eq!(workers_beside(1, None, 1), 1);
        // A GPU model leaves every core to HTTP.
        assert_eq!(workers_beside(8, None, 0), 8);
        // An explicit count wins; 0 means "choose".
        assert_eq!(workers_beside(2, Some(3), 1), 3);
        assert_eq!(workers_beside(2, Some(0), 1), 1);
    }
}

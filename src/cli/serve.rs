//! `hausr serve` (the service) and `hausr worker` (jobs only, for a shared PostgreSQL store).
//! Every flag has an environment-variable equivalent.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::builder::BoolishValueParser;
use clap::Args;

use crate::domain::{DeviceChoice, JobKind, Preset};
use crate::infer::{InferenceSettings, PrecisionChoice};
use crate::jobs::WorkerSettings;
use crate::server::{self, Role, ServeConfig};

#[derive(Args)]
pub struct ServeArgs {
    /// Where to listen. Port 0 picks a free port; the first line on stdout,
    /// `hausr listening on http://ADDR`, tells which.
    #[arg(long, env = "HAUSR_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Holds the SQLite database, scenes, goal images and checkpoints.
    #[arg(long, env = "HAUSR_DATA_DIR", default_value = "data")]
    pub data_dir: PathBuf,
    /// Jobs run at once (default: one per core on a CPU, one on a GPU, so one-core jobs run
    /// side by side); 0 serves the API and /act only (jobs run in `hausr worker` processes
    /// sharing the database).
    #[arg(long, env = "HAUSR_WORKERS")]
    pub workers: Option<usize>,
    /// Settings of jobs that name no preset: cpu, paper, quick or capture (default: paper
    /// where jobs run on a GPU, cpu elsewhere, capture in a captured room on a CPU).
    #[arg(long, env = "HAUSR_PRESET")]
    pub preset: Option<Preset>,
    /// Do not measure the presets' speeds at start-up (jobs are then queued without an
    /// expected time until one like them has run).
    #[arg(long, env = "HAUSR_NO_CALIBRATE", value_parser = BoolishValueParser::new())]
    pub no_calibrate: bool,
    #[command(flatten)]
    pub cluster: ClusterArgs,
    /// Cores per job, for jobs that leave `threads` unset (default: the preset's). Jobs run
    /// at once never ask for more cores than the machine has.
    #[arg(long, env = "HAUSR_JOB_THREADS")]
    pub job_threads: Option<usize>,
    /// Tokio worker threads answering HTTP; 0 = the cores /act's inference thread leaves
    /// (at least one). Jobs run on threads of their own either way.
    #[arg(long, env = "HAUSR_HTTP_WORKERS", default_value_t = 0)]
    pub http_workers: usize,
    #[command(flatten)]
    pub act: InferenceArgs,
    /// When set, every route but /healthz needs `Authorization: Bearer <token>`.
    #[arg(long, env = "HAUSR_API_TOKEN", hide_env_values = true)]
    pub api_token: Option<String>,
    /// Largest request body in MiB.
    #[arg(long, env = "HAUSR_MAX_UPLOAD_MIB", default_value_t = 512)]
    pub max_upload_mib: u64,
    /// Request timeout in seconds (streams excepted).
    #[arg(long, env = "HAUSR_REQUEST_TIMEOUT_S", default_value_t = 120)]
    pub request_timeout_s: u64,
    /// The web page's directory.
    #[arg(long, env = "HAUSR_STATIC_DIR", default_value = "static")]
    pub static_dir: PathBuf,
    /// Do not generate the demo scene in an empty data dir.
    #[arg(long, env = "HAUSR_NO_DEMO", value_parser = BoolishValueParser::new())]
    pub no_demo: bool,
}

/// The store and queue flags `hausr serve` and `hausr worker` share.
#[derive(Debug, Clone, Args)]
pub struct ClusterArgs {
    /// PostgreSQL database shared by API servers and workers on any machine,
    /// `postgres://USER:PASSWORD@HOST:PORT/DATABASE`; unset: SQLite in the data dir.
    #[arg(long, env = "DATABASE_URL", hide_env_values = true)]
    pub database_url: Option<String>,
    /// Object store for scenes, goal images and checkpoints shared between machines:
    /// `s3://BUCKET/PREFIX` (credentials and endpoint from AWS_ACCESS_KEY_ID,
    /// AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ENDPOINT_URL, AWS_ALLOW_HTTP) or `file:///PATH`;
    /// the data dir is then a local cache. Unset: the data dir holds everything.
    #[arg(long, env = "HAUSR_OBJECT_STORE")]
    pub object_store: Option<String>,
    /// TensorBoard log directory: one run per training job, `SCENE/CREATED-KIND-JOB`, with
    /// its metrics per step and its config (default: the data dir's `tensorboard`).
    #[arg(long, env = "HAUSR_TENSORBOARD_DIR")]
    pub tensorboard_dir: Option<PathBuf>,
    /// Job kinds this process's workers take, comma-separated (e.g. train,finetune);
    /// default: every kind.
    #[arg(long, env = "HAUSR_KINDS", value_delimiter = ',', value_parser = parse_kind)]
    pub kinds: Vec<JobKind>,
    /// Seconds a running job's lease lasts without a heartbeat; a job whose worker went quiet
    /// that long goes back to the queue and resumes from its last checkpoint elsewhere.
    #[arg(long, env = "HAUSR_LEASE_S", default_value_t = 30.0)]
    pub lease_s: f64,
    /// Seconds between a running job's heartbeats (lease renewals).
    #[arg(long, env = "HAUSR_HEARTBEAT_S", default_value_t = 2.0)]
    pub heartbeat_s: f64,
    /// Seconds an idle worker waits before looking at the queue again when nothing woke it.
    #[arg(long, env = "HAUSR_IDLE_POLL_S", default_value_t = 5.0)]
    pub idle_poll_s: f64,
}

fn parse_kind(name: &str) -> Result<JobKind, String> {
    JobKind::parse(name.trim()).ok_or_else(|| {
        format!("unknown job kind '{name}' (pretrain, train, baseline, finetune or evaluate)")
    })
}

fn seconds(name: &str, value: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(value)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| anyhow::anyhow!("--{name} must be a positive number of seconds"))
}

impl ClusterArgs {
    fn worker_settings(&self) -> anyhow::Result<WorkerSettings> {
        let settings = WorkerSettings {
            heartbeat: seconds("heartbeat-s", self.heartbeat_s)?,
            idle_poll: seconds("idle-poll-s", self.idle_poll_s)?,
            lease: seconds("lease-s", self.lease_s)?,
            kinds: self.kinds.clone(),
            tensorboard_dir: self.tensorboard_dir.clone(),
            ..WorkerSettings::default()
        };
        // A worker stops its job after half a lease without renewal; it needs a few
        // heartbeats within that half to ride out one slow round trip.
        anyhow::ensure!(
            settings.lease >= settings.heartbeat * 4,
            "--lease-s must be at least four heartbeats (--heartbeat-s)"
        );
        Ok(settings)
    }
}

/// `hausr worker`: runs jobs from a shared queue.
#[derive(Args)]
pub struct WorkerArgs {
    /// Where `/healthz` and `/metrics` listen. Port 0 (the default) picks a free port; the
    /// first line on stdout, `hausr listening on http://ADDR`, tells which.
    #[arg(long, env = "HAUSR_WORKER_ADDR", default_value = "127.0.0.1:0")]
    pub addr: SocketAddr,
    /// Holds scenes, goal images and checkpoints (shared with the API servers).
    #[arg(long, env = "HAUSR_DATA_DIR", default_value = "data")]
    pub data_dir: PathBuf,
    /// Jobs run at once (default: one per core on a CPU, one on a GPU).
    #[arg(long, env = "HAUSR_WORKERS")]
    pub workers: Option<usize>,
    /// libtorch threads per job (default: the preset's).
    #[arg(long, env = "HAUSR_JOB_THREADS")]
    pub job_threads: Option<usize>,
    #[command(flatten)]
    pub cluster: ClusterArgs,
}

pub fn run_worker(args: WorkerArgs) -> anyhow::Result<()> {
    let workers = args.workers.unwrap_or_else(default_workers);
    anyhow::ensure!(workers > 0, "a worker runs at least one job at once");
    let config = ServeConfig {
        role: Role::Worker,
        database_url: args.cluster.database_url.clone(),
        object_store: args.cluster.object_store.clone(),
        addr: args.addr,
        data_dir: args.data_dir,
        workers,
        job_threads: args.job_threads,
        static_dir: None,
        demo_scene: false,
        worker_settings: args.cluster.worker_settings()?,
        ..ServeConfig::default()
    };
    init_logging();
    server::runtime(2)?.block_on(server::serve(config))
}

/// Jobs run at once by default: one per core on a CPU (the `cpu` preset's jobs take one core
/// each), one on a GPU.
fn default_workers() -> usize {
    if tch::Cuda::is_available() {
        1
    } else {
        crate::device::available_cores()
    }
}

fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "hausr=info,tower_http=warn".into()),
        )
        .init();
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = ServeConfig {
        role: Role::Serve,
        database_url: args.cluster.database_url.clone(),
        object_store: args.cluster.object_store.clone(),
        worker_settings: args.cluster.worker_settings()?,
        addr: args.addr,
        data_dir: args.data_dir,
        workers: args.workers.unwrap_or_else(default_workers),
        job_threads: args.job_threads,
        preset: args.preset,
        calibrate: !args.no_calibrate,
        api_token: args.api_token.filter(|t| !t.is_empty()),
        max_upload_bytes: args.max_upload_mib << 20,
        request_timeout: Duration::from_secs(args.request_timeout_s),
        static_dir: Some(args.static_dir),
        demo_scene: !args.no_demo,
        act: args.act.settings(),
        ..ServeConfig::default()
    };
    init_logging();
    let http_workers = server::http_worker_threads(Some(args.http_workers), &config.act);
    tracing::info!(http_workers, "starting the runtime");
    server::runtime(http_workers)?.block_on(server::serve(config))
}

/// The server's `/act` flags, for `hausr serve` to flatten into its arguments.
#[derive(Debug, Clone, Args)]
pub struct InferenceArgs {
    /// libtorch intra-op threads per loaded model's inference thread; 0 = libtorch's default
    /// (one per core). Training workers use the same cores: on a small machine give each a share.
    #[arg(long, env = "HAUSR_ACT_THREADS", default_value_t = 1)]
    pub act_threads: usize,
    /// Requests waiting per model before /act answers 503 with Retry-After.
    #[arg(long, env = "HAUSR_ACT_QUEUE", default_value_t = 256)]
    pub act_queue: usize,
    /// Most /act requests batched into one forward.
    #[arg(long, env = "HAUSR_ACT_MAX_BATCH", default_value_t = 64)]
    pub act_max_batch: usize,
    /// Where /act models run: cpu, cuda or auto.
    #[arg(long, env = "HAUSR_ACT_DEVICE", default_value = "auto")]
    pub act_device: DeviceChoice,
    /// Models kept loaded for /act.
    #[arg(long, env = "HAUSR_ACT_MODELS", default_value_t = 4)]
    pub act_models: usize,
    /// Precision of the /act forward: auto (bf16 on CPUs with AVX-512 BF16 or AMX, where it
    /// is ~4× faster, f32 elsewhere), f32 (the trained policy exactly) or bf16 (π to ~3 digits).
    #[arg(long, env = "HAUSR_ACT_PRECISION", default_value = "auto")]
    pub act_precision: PrecisionChoice,
    /// Threads decoding /act's PNG/JPEG frames (0: one per core).
    #[arg(long, env = "HAUSR_ACT_DECODE_THREADS", default_value_t = 0)]
    pub act_decode_threads: usize,
}

impl InferenceArgs {
    pub fn settings(&self) -> InferenceSettings {
        InferenceSettings {
            queue_capacity: self.act_queue.max(1),
            max_batch: self.act_max_batch.max(1),
            threads: (self.act_threads > 0).then_some(self.act_threads),
            device: self.act_device,
            max_models: self.act_models.max(1),
            precision: self.act_precision,
            decode_threads: (self.act_decode_threads > 0).then_some(self.act_decode_threads),
            ..InferenceSettings::default()
        }
    }
}

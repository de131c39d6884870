//! `hausr serve`: the service. Every flag has an environment-variable equivalent.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use crate::infer::{InferenceSettings, PrecisionChoice};
use crate::server::{self, ServeConfig};
use crate::spec::DeviceChoice;

#[derive(Args)]
pub struct ServeArgs {
    /// Where to listen. Port 0 picks a free port; the first line on stdout,
    /// `hausr listening on http://ADDR`, tells which.
    #[arg(long, env = "HAUSR_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Holds the SQLite database, scenes, goal images and checkpoints.
    #[arg(long, env = "HAUSR_DATA_DIR", default_value = "data")]
    pub data_dir: PathBuf,
    /// Jobs run at once.
    #[arg(long, env = "HAUSR_WORKERS", default_value_t = 1)]
    pub workers: usize,
    /// Cores per job, for jobs that leave `threads` unset (default: all cores). Jobs run at
    /// once never ask for more cores than the machine has.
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
    #[arg(long, env = "HAUSR_NO_DEMO")]
    pub no_demo: bool,
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let config = ServeConfig {
        addr: args.addr,
        data_dir: args.data_dir,
        workers: args.workers,
        job_threads: args.job_threads,
        api_token: args.api_token.filter(|t| !t.is_empty()),
        max_upload_bytes: args.max_upload_mib << 20,
        request_timeout: Duration::from_secs(args.request_timeout_s),
        static_dir: Some(args.static_dir),
        demo_scene: !args.no_demo,
        act: args.act.settings(),
        ..ServeConfig::default()
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "hausr=info,tower_http=warn".into()),
        )
        .init();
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
    /// PNG/JPEG frames decoded at once for /act (0: the cores the inference thread leaves, at
    /// least one).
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

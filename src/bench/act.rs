//! `hausr bench act`: `/act` latency and throughput over real HTTP, beside the raw batched
//! forward of the same model in the same run.
//!
//! The real server starts in-process on port 0 with a temporary data dir. Its checkpoint comes
//! from a real `train` job whose runner ([`FreshModelRunner`](crate::jobs::FreshModelRunner)) writes a freshly initialised
//! model instead of training one: latency does not depend on the weights, and the bench should
//! take seconds, not a training run. Closed-loop clients (1, 8, 64 at once) then call `/act`
//! with a cached goal id and each [`Workload`]: raw frames; four never-seen 300×400 JPEGs; and
//! JPEGs and PNGs as a moving robot sends them (one new view per step). It also reports what
//! decoding a view costs on one thread, how far the fast decode ([`decode::decode_frame`]) is
//! from decoding in full, and what that does to π ([`DecodeReport`]). The raw forward is
//! [`crate::infer::policy`], exactly the inference thread's per-batch work, timed at the same
//! batch sizes on a thread with the same libtorch thread count.
//!
//! Clients, server and model share the machine's cores, as a robot fleet on the same host
//! would; other processes on the machine skew every figure.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use serde::Serialize;
use serde_json::{json, Value};

use super::agreement::{agreement, policies, Agreement};
use super::over_http::{ok_json, run_job, upload_scene};
use crate::domain::DeviceChoice;
use crate::env::{decode, preprocess_view};
use axum::body::Bytes;

use crate::infer::{self, InferenceSettings, ModelFrames, Precision, PrecisionChoice};
use crate::jobs::{sharpen_policy, FreshModelRunner};
use crate::nets::HausrModel;
use crate::robot::percentile;
use crate::scene::render::{self, RenderOptions};
use crate::scene::Scene;
use crate::server::{self, ServeConfig};
use crate::train::checkpoint::Checkpoint;

/// What [`provision`] registered: the goal the clients name and the checkpoint they call.
#[derive(Debug, Clone)]
struct Provisioned {
    goal: String,
    checkpoint: String,
}

/// Uploads `scene`, registers `goal_state` as a goal and runs a `train` job with `config`
/// (the job config's overrides) on a server whose runner is a [`FreshModelRunner`]; waits for
/// the checkpoint.
async fn provision(
    http: &reqwest::Client,
    url: &str,
    scene: &Scene,
    goal_state: usize,
    config: Value,
) -> anyhow::Result<Provisioned> {
    let scene_id = upload_scene(http, url, scene).await?;
    let goal: Value = ok_json(
        http.post(format!("{url}/scenes/{scene_id}/goals"))
            .json(&json!({ "state": goal_state }))
            .send()
            .await?,
    )
    .await?;
    let goal = goal["id"]
        .as_str()
        .context("the goal answered no id")?
        .to_string();
    let request =
        json!({"kind": "train", "scene": scene_id, "goals": [goal_state], "config": config});
    let checkpoint = run_job(http, url, &request).await?;
    Ok(Provisioned { goal, checkpoint })
}

#[derive(Debug, Clone)]
pub struct ActBenchConfig {
    pub layout: String,
    pub resolution: u32,
    /// libtorch threads of the inference thread (and of the raw forward timing).
    pub threads: Option<usize>,
    pub max_batch: usize,
    pub clients: Vec<usize>,
    /// Measured seconds per point (after a short warm-up).
    pub seconds: f64,
    pub device: DeviceChoice,
    pub precision: PrecisionChoice,
    /// Tokio worker threads (`None`: as `hausr serve` chooses, [`server::http_worker_threads`]).
    /// The clients run on them too.
    pub http_workers: Option<usize>,
    /// Threads decoding the server's images (`None`: as `hausr serve` chooses,
    /// [`InferenceSettings::decoders`]).
    pub decode_threads: Option<usize>,
    /// The served network's `net.fusion`.
    pub fusion: crate::domain::Fusion,
}

impl ActBenchConfig {
    /// `/act`'s settings in the benchmark's server.
    fn inference(&self) -> InferenceSettings {
        InferenceSettings {
            threads: self.threads,
            max_batch: self.max_batch,
            device: self.device,
            precision: self.precision,
            decode_threads: self.decode_threads,
            ..InferenceSettings::default()
        }
    }
}

impl Default for ActBenchConfig {
    fn default() -> Self {
        ActBenchConfig {
            layout: "tiny".into(),
            resolution: crate::domain::DEFAULT_RESOLUTION,
            threads: Some(1),
            max_batch: 64,
            clients: vec![1, 8, 64],
            seconds: 3.0,
            device: DeviceChoice::Cpu,
            precision: PrecisionChoice::Auto,
            http_workers: None,
            decode_threads: None,
            fusion: crate::domain::Fusion::Concat,
        }
    }
}

/// What the clients send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Workload {
    /// `frames_raw` and a cached goal id: the fast path the targets are for.
    Raw,
    /// Four 300×400 JPEGs never sent before (each made unique by a JPEG comment, so no cache
    /// helps): every request decodes and preprocesses four images.
    JpegCold,
    /// Four 300×400 JPEGs as a moving robot sends them: the three previous views and one new
    /// one, so each request decodes one image.
    JpegSliding,
    /// As `JpegSliding`, with PNGs (made unique by a `tEXt` chunk).
    PngSliding,
    /// An `/act` episode of raw frames: each step sends one `R×R` frame (`frame_raw`) and the
    /// episode id; the server keeps the window. Compare with `Raw`.
    RawEpisode,
    /// An episode of JPEGs: each step sends the one new view. Compare with `JpegSliding`.
    JpegEpisode,
}

impl Workload {
    pub fn name(self) -> &'static str {
        match self {
            Workload::Raw => "raw",
            Workload::JpegCold => "jpeg-cold",
            Workload::JpegSliding => "jpeg-sliding",
            Workload::PngSliding => "png-sliding",
            Workload::RawEpisode => "raw-episode",
            Workload::JpegEpisode => "jpeg-episode",
        }
    }
}

/// One measured point.
#[derive(Debug, Clone, Serialize)]
pub struct ActBenchRow {
    pub workload: Workload,
    pub clients: usize,
    pub requests: usize,
    /// Requests refused with 503 (queue full) or failed otherwise.
    pub errors: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub requests_per_second: f64,
    /// Mean requests per forward pass on the server during the point.
    pub mean_batch: f64,
    /// Raw forward throughput at batch `min(clients, max_batch)`, timed just before the point.
    pub raw_forward_per_second: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ActBenchReport {
    pub threads: i32,
    pub cores: usize,
    /// Tokio worker threads of the server (and the clients).
    pub http_workers: usize,
    /// The server's threads decoding images.
    pub decode_threads: usize,
    pub precision: String,
    /// The 1-minute load average before and after the points (other processes' share of the
    /// cores shows up here).
    pub load_average: (Option<f64>, Option<f64>),
    /// Raw batched forward: (batch, samples/s, ms per batch).
    pub forward: Vec<(usize, f64, f64)>,
    pub rows: Vec<ActBenchRow>,
    /// How far the served precision's policy is from f32's (absent when serving f32).
    pub agreement: Option<Agreement>,
    /// What decoding a view costs, and how far the fast decode is from the full one.
    pub decoding: DecodeReport,
}

/// Decoding the scene's views as image files, on one thread: cost per view, and the frames and
/// π of the fast decode ([`decode::decode_frame`]) against decoding in full and then
/// preprocessing ([`decode::decode_frame_full`]) and against the exact training frames.
#[derive(Debug, Clone, Serialize)]
pub struct DecodeReport {
    pub views: usize,
    pub width: u32,
    pub height: u32,
    /// Mean bytes of one view's file.
    pub jpeg_bytes: usize,
    pub png_bytes: usize,
    /// Milliseconds per view, file → frame.
    pub jpeg_fast_ms: f64,
    pub jpeg_full_ms: f64,
    pub png_ms: f64,
    /// The JPEG decoder's scale for these views at the model's resolution.
    pub jpeg_scale: String,
    /// Absolute differences in the 0–255 gray frame, over every pixel of every view.
    pub jpeg_vs_full: PixelDifference,
    pub jpeg_vs_exact: PixelDifference,
    pub full_vs_exact: PixelDifference,
    pub png_vs_full: PixelDifference,
    /// f32 π on fast-decoded JPEG frames against π on the exact frames, every (state, goal).
    pub policy_vs_exact: Agreement,
    /// The same against π on fully decoded JPEG frames.
    pub policy_vs_full: Agreement,
    /// As `policy_vs_exact` with the policy sharpened ×[`SHARPENED`] (goal state 0), so that π
    /// depends on the frames.
    pub sharpened_vs_exact: Agreement,
    /// The sharpened policy on fully decoded JPEG frames against the exact frames: what the
    /// JPEG's own loss does, for comparison.
    pub sharpened_full_vs_exact: Agreement,
}

/// How much [`DecodeReport::sharpened_vs_exact`] sharpens the policy: as the HTTP tests do.
pub const SHARPENED: f64 = 50.0;

#[derive(Debug, Clone, Copy, Serialize)]
pub struct PixelDifference {
    pub mean: f64,
    pub max: u8,
}

impl PixelDifference {
    fn between(a: &[Vec<u8>], b: &[Vec<u8>]) -> PixelDifference {
        let (mut sum, mut max, mut count) = (0u64, 0u8, 0u64);
        for (a, b) in a.iter().zip(b) {
            for (x, y) in a.iter().zip(b) {
                let d = x.abs_diff(*y);
                sum += u64::from(d);
                max = max.max(d);
                count += 1;
            }
        }
        PixelDifference {
            mean: sum as f64 / count.max(1) as f64,
            max,
        }
    }
}

impl ActBenchReport {
    pub fn table(&self) -> String {
        let mut out = format!(
            "raw batched forward of the same model (infer::policy, {}, {} libtorch threads, {} cores):\n  batch  samples/s  ms/batch\n",
            self.precision, self.threads, self.cores
        );
        for (batch, rate, ms) in &self.forward {
            out += &format!("  {batch:>5}  {rate:>9.0}  {ms:>8.2}\n");
        }
        let best = self.forward.iter().map(|f| f.1).fold(0.0, f64::max);
        out += &format!("\n/act over HTTP (tokio workers: {}, shared with the closed-loop clients in the same process; decoding threads: {}; cached goal id):\n", self.http_workers, self.decode_threads);
        out += "workload      clients  requests  errors  p50 ms  p99 ms    req/s  batch  raw fwd/s@batch  % of it  % of best raw\n";
        for row in &self.rows {
            out += &format!(
                "{:<12}  {:>7}  {:>8}  {:>6}  {:>6.2}  {:>6.2}  {:>7.0}  {:>5.1}  {:>15.0}  {:>5.0} %  {:>11.0} %\n",
                row.workload.name(),
                row.clients,
                row.requests,
                row.errors,
                row.p50_ms,
                row.p99_ms,
                row.requests_per_second,
                row.mean_batch,
                row.raw_forward_per_second,
                100.0 * row.requests_per_second / row.raw_forward_per_second.max(1e-9),
                100.0 * row.requests_per_second / best.max(1e-9)
            );
        }
        if let Some(a) = &self.agreement {
            out += &format!(
                "{} against f32 on {} (state, goal) pairs: max |Δπ| {:.2e}, mean |Δπ| {:.2e}, same greedy action {:.1} %\n",
                self.precision,
                a.pairs,
                a.max_abs_difference,
                a.mean_abs_difference,
                100.0 * a.greedy_agreement
            );
        }
        let d = &self.decoding;
        out += &format!(
            "\ndecoding the scene's {} views at {}×{} into frames, one thread, ms per view: JPEG {:.3} (luma at {}, then resized; {} B), JPEG in full then preprocessed {:.3}, PNG {:.3} ({} B; no scaled decode: inflated in full, then luma and resized)\n",
            d.views, d.width, d.height, d.jpeg_fast_ms, d.jpeg_scale, d.jpeg_bytes, d.jpeg_full_ms, d.png_ms, d.png_bytes
        );
        let diff = |p: &PixelDifference| format!("mean {:.3}, max {}", p.mean, p.max);
        out += &format!(
            "fast JPEG frame vs full decode then resize (0-255 gray): {}; vs the exact frames: {} (full decode vs exact: {}); PNG vs full: {}\n",
            diff(&d.jpeg_vs_full),
            diff(&d.jpeg_vs_exact),
            diff(&d.full_vs_exact),
            diff(&d.png_vs_full)
        );
        let sharpened = format!("the exact frames, policy sharpened ×{SHARPENED}");
        for (what, a) in [
            ("the exact frames", &d.policy_vs_exact),
            ("fully decoded JPEG frames", &d.policy_vs_full),
            (sharpened.as_str(), &d.sharpened_vs_exact),
        ] {
            out += &format!(
                "f32 π on fast-decoded JPEG frames against {what}, {} (state, goal) pairs: max |Δπ| {:.2e}, mean |Δπ| {:.2e}, same greedy action {:.1} %\n",
                a.pairs,
                a.max_abs_difference,
                a.mean_abs_difference,
                100.0 * a.greedy_agreement
            );
        }
        let a = &d.sharpened_full_vs_exact;
        out += &format!(
            "(for comparison, the sharpened policy on fully decoded JPEG frames against the exact frames: max |Δπ| {:.2e}, mean |Δπ| {:.2e}, same greedy action {:.1} %)\n",
            a.max_abs_difference,
            a.mean_abs_difference,
            100.0 * a.greedy_agreement
        );
        let show = |l: Option<f64>| l.map_or("?".into(), |l| format!("{l:.2}"));
        out += &format!(
            "1-min load average before/after: {} / {} on {} cores (above ~1 means other processes competed)\n",
            show(self.load_average.0),
            show(self.load_average.1),
            self.cores
        );
        out += "targets, raw frames: p50 <= 3 ms at 1 client, p99 <= 25 ms at 64 clients, >= 60 % of raw batched throughput\n";
        out += "targets, camera frames at 64 clients: jpeg-sliding >= 2500 req/s and p99 <= 40 ms, jpeg-cold >= 1000 req/s; 1 client with JPEGs p50 <= 3 ms; max |Δπ| vs the exact frames < 0.01\n";
        // What the decoding alone allows if it had every core and a request cost nothing else.
        let decodes = self.cores as f64 * 1e3 / self.decoding.jpeg_fast_ms.max(1e-9);
        out += &format!(
            "bound from decoding alone on {} cores (no HTTP, model or clients): jpeg-sliding {:.0} req/s (one new view a request), jpeg-cold {:.0} req/s (four)\n",
            self.cores,
            decodes,
            decodes / 4.0
        );
        out
    }
}

/// Runs the whole benchmark (builds its own runtime).
pub fn run(config: &ActBenchConfig) -> anyhow::Result<ActBenchReport> {
    let http_workers = server::http_worker_threads(config.http_workers, &config.inference());
    server::runtime(http_workers)?.block_on(run_async(config, http_workers))
}

/// What every request body is made from.
struct Bodies {
    checkpoint: String,
    goal: String,
    raw: Bytes,
    /// One raw frame, base64 (an episode's step).
    raw_frame: String,
    /// The four views as JPEG.
    jpegs: Vec<Vec<u8>>,
    /// The four views as PNG.
    pngs: Vec<Vec<u8>>,
    /// Makes every image sent unique across all clients.
    serial: AtomicU64,
}

impl Bodies {
    /// `jpeg` with a JPEG comment holding a fresh serial: other bytes, the same pixels.
    fn unique_jpeg(&self, view: usize) -> String {
        let jpeg = &self.jpegs[view % self.jpegs.len()];
        let serial = self.serial.fetch_add(1, Ordering::Relaxed);
        let mut bytes = Vec::with_capacity(jpeg.len() + 12);
        bytes.extend_from_slice(&jpeg[..2]); // SOI
        bytes.extend_from_slice(&[0xFF, 0xFE, 0x00, 0x0A]); // COM, length 10
        bytes.extend_from_slice(&serial.to_be_bytes());
        bytes.extend_from_slice(&jpeg[2..]);
        BASE64.encode(bytes)
    }

    /// `png` with a `tEXt` chunk holding a fresh serial after its header: other bytes, the
    /// same pixels.
    fn unique_png(&self, view: usize) -> String {
        let png = &self.pngs[view % self.pngs.len()];
        let serial = self.serial.fetch_add(1, Ordering::Relaxed);
        let mut chunk = b"tEXtn\0".to_vec();
        chunk.extend_from_slice(&serial.to_be_bytes());
        let mut crc = flate2::Crc::new();
        crc.update(&chunk);
        // Signature (8 bytes) and IHDR (25) come first.
        let mut bytes = Vec::with_capacity(png.len() + chunk.len() + 8);
        bytes.extend_from_slice(&png[..33]);
        bytes.extend_from_slice(&((chunk.len() - 4) as u32).to_be_bytes());
        bytes.extend_from_slice(&chunk);
        bytes.extend_from_slice(&crc.sum().to_be_bytes());
        bytes.extend_from_slice(&png[33..]);
        BASE64.encode(bytes)
    }

    /// A body with these base64 `frames`, written out directly: base64 and ids need no JSON
    /// escaping, and serde_json would scan every byte of the ~150 kB on the cores the server
    /// under test uses.
    fn image_body(&self, frames: &[String]) -> Bytes {
        let mut body = Vec::with_capacity(frames.iter().map(|f| f.len() + 3).sum::<usize>() + 160);
        body.extend_from_slice(b"{\"checkpoint\":\"");
        body.extend_from_slice(self.checkpoint.as_bytes());
        body.extend_from_slice(b"\",\"frames\":[");
        for (i, frame) in frames.iter().enumerate() {
            if i > 0 {
                body.push(b',');
            }
            body.push(b'"');
            body.extend_from_slice(frame.as_bytes());
            body.push(b'"');
        }
        body.extend_from_slice(b"],\"goal\":{\"goal_id\":\"");
        body.extend_from_slice(self.goal.as_bytes());
        body.extend_from_slice(b"\"}}");
        Bytes::from(body)
    }

    /// The body of a step of `episode` carrying one view (`field` is `frame` or `frame_raw`).
    fn step_body(episode: &str, field: &str, frame: &str) -> Bytes {
        let mut body = Vec::with_capacity(frame.len() + 96);
        body.extend_from_slice(b"{\"episode\":\"");
        body.extend_from_slice(episode.as_bytes());
        body.extend_from_slice(b"\",\"");
        body.extend_from_slice(field.as_bytes());
        body.extend_from_slice(b"\":\"");
        body.extend_from_slice(frame.as_bytes());
        body.extend_from_slice(b"\"}");
        Bytes::from(body)
    }

    /// `body` (a JSON object) starting an episode.
    fn starting(body: &[u8]) -> Bytes {
        let mut out = b"{\"episode\":\"new\",".to_vec();
        out.extend_from_slice(&body[1..]);
        Bytes::from(out)
    }
}

/// One client's state between requests.
struct ClientFrames {
    window: std::collections::VecDeque<String>,
    next_view: usize,
    /// The client's episode, once its first answer named it.
    episode: Option<String>,
}

impl ClientFrames {
    fn next_body(&mut self, workload: Workload, bodies: &Bodies) -> Bytes {
        match workload {
            Workload::Raw => bodies.raw.clone(),
            Workload::JpegCold => {
                let frames: Vec<String> = (0..4).map(|i| bodies.unique_jpeg(i)).collect();
                bodies.image_body(&frames)
            }
            Workload::JpegSliding | Workload::PngSliding => {
                while self.window.len() < 4 {
                    self.window.push_back(if workload == Workload::PngSliding {
                        bodies.unique_png(self.next_view)
                    } else {
                        bodies.unique_jpeg(self.next_view)
                    });
                    self.next_view += 1;
                }
                let body = bodies.image_body(self.window.make_contiguous());
                self.window.pop_front();
                body
            }
            Workload::RawEpisode => match &self.episode {
                None => Bodies::starting(&bodies.raw),
                Some(id) => Bodies::step_body(id, "frame_raw", &bodies.raw_frame),
            },
            Workload::JpegEpisode => match &self.episode {
                None => {
                    let frames: Vec<String> = (0..4)
                        .map(|i| bodies.unique_jpeg(self.next_view + i))
                        .collect();
                    self.next_view += 4;
                    Bodies::starting(&bodies.image_body(&frames))
                }
                Some(id) => {
                    let frame = bodies.unique_jpeg(self.next_view);
                    self.next_view += 1;
                    Bodies::step_body(id, "frame", &frame)
                }
            },
        }
    }

    fn episodic(workload: Workload) -> bool {
        matches!(workload, Workload::RawEpisode | Workload::JpegEpisode)
    }
}

async fn run_async(config: &ActBenchConfig, http_workers: usize) -> anyhow::Result<ActBenchReport> {
    let scene_config = config.clone();
    let scene = tokio::task::spawn_blocking(move || {
        render::generate(&scene_config.layout, &RenderOptions::default())
    })
    .await??;
    let scene = Arc::new(scene);
    let data = tempfile::tempdir()?;
    let serve = ServeConfig {
        addr: "127.0.0.1:0".parse()?,
        data_dir: data.path().to_path_buf(),
        workers: 1,
        demo_scene: false,
        static_dir: None,
        act: config.inference(),
        ..ServeConfig::default()
    };
    let running = server::start_with_runner(serve, Arc::new(FreshModelRunner::default())).await?;
    let url = running.url();
    let http = reqwest::Client::new();
    let goal_state = 0;
    let provisioned = provision(
        &http,
        &url,
        &scene,
        goal_state,
        json!({"steps": 1, "resolution": config.resolution, "device": "cpu", "net": {"fusion": config.fusion}}),
    )
    .await?;

    // Four views (oldest first) that are not the goal.
    let states: Vec<usize> = (1..=4).map(|i| i % scene.len()).collect();
    let raw: Vec<u8> = states
        .iter()
        .flat_map(|&s| preprocess_view(scene.view(s), config.resolution))
        .collect();
    let bodies = Arc::new(Bodies::new(&provisioned, &scene, &states, &raw)?);

    let load_before = load_average();
    let dir = data
        .path()
        .join("checkpoints")
        .join(&provisioned.checkpoint);
    let raw_forward = RawForward {
        dir: dir.clone(),
        raw,
        threads: config.threads,
        precision: config.precision,
        device: config.device,
    };
    let mut batches: Vec<usize> = config
        .clients
        .iter()
        .map(|&c| c.clamp(1, config.max_batch))
        .collect();
    batches.sort_unstable();
    batches.dedup();
    let forward = raw_forward.time(batches, config.seconds).await?;
    let rows = measure_workloads(config, &http, &url, &bodies, &raw_forward).await?;
    running.shutdown().await?;
    let agreement = served_precision_agreement(config, &dir, &scene).await?;
    let decoding = {
        let (dir, scene) = (dir.clone(), scene.clone());
        let resolution = config.resolution;
        tokio::task::spawn_blocking(move || decode_report(&dir, &scene, resolution)).await??
    };
    Ok(ActBenchReport {
        agreement,
        decoding,
        threads: config
            .threads
            .map_or_else(tch::get_num_threads, |t| t as i32),
        cores: crate::device::available_cores(),
        http_workers,
        decode_threads: config
            .inference()
            .decoders(crate::device::available_cores()),
        load_average: (load_before, load_average()),
        precision: config
            .precision
            .resolve(config.device.resolve()?)
            .name()
            .to_string(),
        forward,
        rows,
    })
}

impl Bodies {
    /// The bodies of requests for `provisioned`'s checkpoint and goal with the views of
    /// `states` (oldest first), `raw` being them preprocessed.
    fn new(
        provisioned: &Provisioned,
        scene: &Scene,
        states: &[usize],
        raw: &[u8],
    ) -> anyhow::Result<Bodies> {
        let raw_body = serde_json::to_vec(&json!({
            "checkpoint": provisioned.checkpoint,
            "frames_raw": BASE64.encode(raw),
            "goal": {"goal_id": provisioned.goal},
        }))?;
        let mut jpegs = Vec::new();
        let mut pngs = Vec::new();
        for &s in states {
            jpegs.push(jpeg(scene.view(s))?);
            pngs.push(crate::robot::encode_png(scene.view(s))?);
        }
        Ok(Bodies {
            checkpoint: provisioned.checkpoint.clone(),
            goal: provisioned.goal.clone(),
            raw: Bytes::from(raw_body),
            raw_frame: BASE64.encode(&raw[raw.len() - raw.len() / states.len()..]),
            jpegs,
            pngs,
            serial: AtomicU64::new(0),
        })
    }
}

/// The served checkpoint's batched forward on raw frames, timed apart from the server.
struct RawForward {
    dir: std::path::PathBuf,
    raw: Vec<u8>,
    threads: Option<usize>,
    precision: PrecisionChoice,
    device: DeviceChoice,
}

impl RawForward {
    /// (batch, samples/s, ms per batch) at each of `batches`, each timed for `seconds`.
    async fn time(
        &self,
        batches: Vec<usize>,
        seconds: f64,
    ) -> anyhow::Result<Vec<(usize, f64, f64)>> {
        let (dir, raw) = (self.dir.clone(), self.raw.clone());
        let (threads, precision, device) = (self.threads, self.precision, self.device);
        let device = device.resolve()?;
        let precision = precision.resolve(device);
        tokio::task::spawn_blocking(move || {
            time_forward(&dir, threads, precision, device, &batches, &raw, seconds)
        })
        .await?
    }
}

/// One row per workload and client count: the closed-loop clients' latency and throughput,
/// the server's mean batch, and the raw forward at that batch timed right before.
async fn measure_workloads(
    config: &ActBenchConfig,
    http: &reqwest::Client,
    url: &str,
    bodies: &Arc<Bodies>,
    raw_forward: &RawForward,
) -> anyhow::Result<Vec<ActBenchRow>> {
    let mut rows = Vec::new();
    for workload in [
        Workload::Raw,
        Workload::RawEpisode,
        Workload::JpegCold,
        Workload::JpegSliding,
        Workload::JpegEpisode,
        Workload::PngSliding,
    ] {
        for &clients in &config.clients {
            let batch = clients.clamp(1, config.max_batch);
            // Timed again right before the point: other processes' load drifts within a run,
            // and the ratio should compare like with like.
            let raw_rate = raw_forward
                .time(vec![batch], (config.seconds / 3.0).max(0.5))
                .await?[0]
                .1;
            let before = batch_counters(http, url).await?;
            let point = load(http, url, bodies, workload, clients, config.seconds).await?;
            let after = batch_counters(http, url).await?;
            rows.push(ActBenchRow {
                workload,
                clients,
                requests: point.latencies.len(),
                errors: point.errors,
                p50_ms: percentile(&point.latencies, 0.5),
                p99_ms: percentile(&point.latencies, 0.99),
                requests_per_second: point.latencies.len() as f64 / point.seconds,
                mean_batch: (after.1 - before.1) / (after.0 - before.0).max(1.0),
                raw_forward_per_second: raw_rate,
            });
        }
    }
    Ok(rows)
}

/// How far the served precision's policy is from f32's (`None` when it serves f32).
async fn served_precision_agreement(
    config: &ActBenchConfig,
    dir: &std::path::Path,
    scene: &Arc<Scene>,
) -> anyhow::Result<Option<Agreement>> {
    let served = config.precision.resolve(config.device.resolve()?);
    if served == Precision::F32 {
        return Ok(None);
    }
    let (dir, scene, device) = (dir.to_path_buf(), scene.clone(), config.device.resolve()?);
    Ok(Some(
        tokio::task::spawn_blocking(move || precision_agreement(&dir, served, device, &scene))
            .await??,
    ))
}

/// The server's (forward passes, requests in them) so far, from `/metrics`.
async fn batch_counters(http: &reqwest::Client, url: &str) -> anyhow::Result<(f64, f64)> {
    let text = http
        .get(format!("{url}/metrics"))
        .send()
        .await?
        .text()
        .await?;
    let sum = |name: &str| {
        text.lines()
            .filter(|l| l.starts_with(&format!("{name}{{")))
            .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
            .sum::<f64>()
    };
    Ok((
        sum("hausr_act_batches_total"),
        sum("hausr_act_batched_requests_total"),
    ))
}

struct Point {
    /// Sorted, in ms.
    latencies: Vec<f64>,
    errors: usize,
    seconds: f64,
}

/// `clients` closed-loop clients posting `workload` for `seconds` after a warm-up.
async fn load(
    http: &reqwest::Client,
    url: &str,
    bodies: &Arc<Bodies>,
    workload: Workload,
    clients: usize,
    seconds: f64,
) -> anyhow::Result<Point> {
    let warm_up = Duration::from_secs_f64((seconds * 0.2).clamp(0.2, 1.0));
    let started = Instant::now();
    let measure_from = started + warm_up;
    let until = measure_from + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::with_capacity(clients);
    for client in 0..clients {
        let http = http.clone();
        let bodies = bodies.clone();
        let endpoint = format!("{url}/act");
        tasks.push(tokio::spawn(async move {
            let mut frames = ClientFrames {
                window: Default::default(),
                next_view: client,
                episode: None,
            };
            let mut latencies = Vec::new();
            let mut errors = 0usize;
            loop {
                let body = frames.next_body(workload, &bodies);
                let sent = Instant::now();
                if sent >= until {
                    break;
                }
                let response = http
                    .post(&endpoint)
                    .header(reqwest::header::CONTENT_TYPE, "application/json")
                    .body(body)
                    .send()
                    .await;
                let ok = match response {
                    Ok(r) => {
                        let ok = r.status().is_success();
                        match r.bytes().await {
                            Ok(body)
                                if ok
                                    && ClientFrames::episodic(workload)
                                    && frames.episode.is_none() =>
                            {
                                // The episode's first answer names it; its steps send one view.
                                frames.episode = serde_json::from_slice::<Value>(&body)
                                    .ok()
                                    .and_then(|v| v["episode"].as_str().map(str::to_owned));
                                frames.episode.is_some()
                            }
                            Ok(_) => ok,
                            Err(_) => false,
                        }
                    }
                    Err(_) => false,
                };
                if sent >= measure_from {
                    if ok {
                        latencies.push(sent.elapsed().as_secs_f64() * 1e3);
                    } else {
                        errors += 1;
                    }
                }
            }
            (latencies, errors, Instant::now())
        }));
    }
    let mut latencies = Vec::new();
    let mut errors = 0;
    let mut last = measure_from;
    for task in tasks {
        let (l, e, ended) = task.await?;
        latencies.extend(l);
        errors += e;
        last = last.max(ended);
    }
    latencies.sort_by(f64::total_cmp);
    Ok(Point {
        latencies,
        errors,
        seconds: (last - measure_from).as_secs_f64().max(1e-9),
    })
}

pub(crate) fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// π in `precision` against π in f32 for every state (its view and the next three's as the
/// four frames) with every state as the goal.
fn precision_agreement(
    dir: &std::path::Path,
    precision: Precision,
    device: tch::Device,
    scene: &Scene,
) -> anyhow::Result<Agreement> {
    Ok(crate::bench::precision::run(dir, scene, precision, device)?.all_goals)
}

/// [`DecodeReport`] for the scene's views, encoded as the clients encode them.
fn decode_report(
    dir: &std::path::Path,
    scene: &Scene,
    resolution: u32,
) -> anyhow::Result<DecodeReport> {
    let n = scene.len();
    let jpegs: Vec<Vec<u8>> = (0..n)
        .map(|s| jpeg(scene.view(s)))
        .collect::<anyhow::Result<_>>()?;
    let pngs: Vec<Vec<u8>> = (0..n)
        .map(|s| crate::robot::encode_png(scene.view(s)))
        .collect::<anyhow::Result<_>>()?;
    let exact: Vec<Vec<u8>> = (0..n)
        .map(|s| preprocess_view(scene.view(s), resolution))
        .collect();
    // Each decoder over all views, repeated until 0.5 s have passed: ms per view.
    let timed = |files: &[Vec<u8>],
                 decoder: fn(&[u8], u32) -> Result<Vec<u8>, decode::DecodeError>| {
        let mut frames = Vec::new();
        for file in files {
            frames.push(decoder(file, resolution)?);
        }
        let started = Instant::now();
        let mut decoded = 0usize;
        while started.elapsed() < Duration::from_millis(500) {
            for file in files {
                std::hint::black_box(decoder(file, resolution)?);
            }
            decoded += files.len();
        }
        let ms = 1e3 * started.elapsed().as_secs_f64() / decoded.max(1) as f64;
        Ok::<_, decode::DecodeError>((frames, ms))
    };
    let (fast, jpeg_fast_ms) = timed(&jpegs, decode::decode_frame)?;
    let (full, jpeg_full_ms) = timed(&jpegs, decode::decode_frame_full)?;
    let (png_fast, png_ms) = timed(&pngs, decode::decode_frame)?;
    let png_full: Vec<Vec<u8>> = pngs
        .iter()
        .map(|p| decode::decode_frame_full(p, resolution))
        .collect::<Result<_, _>>()?;
    let header = turbojpeg::read_header(&jpegs[0])?;
    let scale = decode::jpeg_scale(&header, resolution);
    let checkpoint = Checkpoint::open(dir)?;
    let model = checkpoint.load_model(tch::Device::Cpu, Precision::F32.kind())?;
    let on =
        |model: &HausrModel, frames: &[Vec<u8>]| policies(model, Precision::F32, frames, &exact);
    let on_exact = on(&model, &exact)?;
    let on_full = on(&model, &full)?;
    let on_fast = on(&model, &fast)?;
    // A fresh network's policy is nearly uniform whatever it sees; sharpened as the HTTP tests
    // sharpen theirs, π hangs on the input, and so shows what the decode's differences do.
    let sharp = checkpoint.load_model(tch::Device::Cpu, Precision::F32.kind())?;
    sharpen_policy(&sharp, scene, 0, SHARPENED)?;
    let sharp_exact = on(&sharp, &exact)?;
    let sharp_fast = on(&sharp, &fast)?;
    let sharp_full = on(&sharp, &full)?;
    let mean_len =
        |files: &[Vec<u8>]| files.iter().map(Vec::len).sum::<usize>() / files.len().max(1);
    Ok(DecodeReport {
        views: n,
        width: scene.view(0).width(),
        height: scene.view(0).height(),
        jpeg_bytes: mean_len(&jpegs),
        png_bytes: mean_len(&pngs),
        jpeg_fast_ms,
        jpeg_full_ms,
        png_ms,
        jpeg_scale: format!(
            "{}/{} ({}×{})",
            scale.num(),
            scale.denom(),
            scale.scale(header.width),
            scale.scale(header.height)
        ),
        jpeg_vs_full: PixelDifference::between(&fast, &full),
        jpeg_vs_exact: PixelDifference::between(&fast, &exact),
        full_vs_exact: PixelDifference::between(&full, &exact),
        png_vs_full: PixelDifference::between(&png_fast, &png_full),
        policy_vs_exact: agreement(&on_exact, &on_fast),
        policy_vs_full: agreement(&on_full, &on_fast),
        sharpened_vs_exact: agreement(&sharp_exact, &sharp_fast),
        sharpened_full_vs_exact: agreement(&sharp_exact, &sharp_full),
    })
}

/// Raw forward throughput per batch size: (batch, samples/s, ms per batch).
fn time_forward(
    dir: &std::path::Path,
    threads: Option<usize>,
    precision: Precision,
    device: tch::Device,
    batches: &[usize],
    frames: &[u8],
    seconds: f64,
) -> anyhow::Result<Vec<(usize, f64, f64)>> {
    if let Some(threads) = threads {
        tch::set_num_threads(threads.max(1) as i32);
    }
    let checkpoint = Checkpoint::open(dir)?;
    let model = checkpoint.load_model(device, precision.kind())?;
    let _no_grad = tch::no_grad_guard();
    let r = checkpoint.meta.resolution as usize;
    let goal =
        infer::embed_goals(&model, precision, &frames[..r * r]).map_err(anyhow::Error::msg)?;
    let mut out = Vec::new();
    for &batch in batches {
        // Requests arrive prepared (`InferenceService::act` prepares them before queueing).
        let prepared: Vec<ModelFrames> = (0..batch)
            .map(|_| ModelFrames::prepare(frames, r as u32, precision))
            .collect();
        let pixels: Vec<&ModelFrames> = prepared.iter().collect();
        let goals: Vec<f32> = goal
            .iter()
            .copied()
            .cycle()
            .take(goal.len() * batch)
            .collect();
        let per_point = Duration::from_secs_f64(seconds.clamp(0.2, 3.0));
        for _ in 0..3 {
            infer::policy(&model, &pixels, &goals).map_err(anyhow::Error::msg)?;
        }
        let started = Instant::now();
        let mut iterations = 0usize;
        while started.elapsed() < per_point {
            infer::policy(&model, &pixels, &goals).map_err(anyhow::Error::msg)?;
            iterations += 1;
        }
        let elapsed = started.elapsed().as_secs_f64();
        out.push((
            batch,
            (iterations * batch) as f64 / elapsed,
            1e3 * elapsed / iterations as f64,
        ));
    }
    Ok(out)
}

fn jpeg(image: &image::RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90).encode_image(image)?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bodies() -> Bodies {
        let view =
            image::RgbImage::from_fn(40, 30, |x, y| image::Rgb([x as u8 * 6, y as u8 * 8, 90]));
        Bodies {
            checkpoint: "c0ffee00-0000-4000-8000-000000000001".into(),
            goal: "c0ffee00-0000-4000-8000-000000000002".into(),
            raw: Bytes::new(),
            raw_frame: String::new(),
            jpegs: vec![jpeg(&view).unwrap()],
            pngs: vec![crate::robot::encode_png(&view).unwrap()],
            serial: AtomicU64::new(0),
        }
    }

    /// The hand-written body is the JSON serde_json would write.
    #[test]
    fn image_bodies_are_the_json_of_their_frames() {
        let bodies = bodies();
        let frames = vec![bodies.unique_jpeg(0), bodies.unique_png(0)];
        let body: Value = serde_json::from_slice(&bodies.image_body(&frames)).unwrap();
        assert_eq!(
            body,
            json!({"checkpoint": bodies.checkpoint, "frames": frames, "goal": {"goal_id": bodies.goal}})
        );
    }

    /// Unique JPEGs and PNGs differ in bytes, not in pixels.
    #[test]
    fn unique_images_have_other_bytes_and_the_same_frame() {
        let bodies = bodies();
        for unique in [Bodies::unique_jpeg, Bodies::unique_png] {
            let (a, b) = (unique(&bodies, 0), unique(&bodies, 0));
            assert_ne!(a, b);
            let frame =
                |text: &str| decode::decode_frame(&BASE64.decode(text).unwrap(), 16).unwrap();
            assert_eq!(frame(&a), frame(&b));
        }
        assert_eq!(
            decode::decode_frame(&BASE64.decode(bodies.unique_png(0)).unwrap(), 16).unwrap(),
            decode::decode_frame(&bodies.pngs[0], 16).unwrap()
        );
    }
}

//! `hausr bench act-encoder`: `/act` for a checkpoint behind the pretrained encoder
//! (`net.encoder` `efficientnet-lite0`) over real HTTP, beside a checkpoint of the paper's tower
//! at the same resolution in the same server and run, and beside the encoder's own forward
//! timed in this process (the bound). Each client walks one episode: a window of four frames,
//! then one frame a step. Every frame sent is one the server has never seen (a serial is
//! stamped into its pixels), so every step runs the encoder once, as a moving robot's does.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use serde::Serialize;
use serde_json::{json, Value};

use super::act::load_average;
use super::over_http::{ok_json, run_job, upload_scene};
use crate::domain::ENCODER_RESOLUTION;
use crate::env::preprocess_colour;
use crate::infer::{InferenceSettings, PrecisionChoice};
use crate::jobs::FreshModelRunner;
use crate::nets::encoder::PretrainedEncoder;
use crate::robot::percentile;
use crate::scene::render::{self, RenderOptions};
use crate::server::{self, ServeConfig};

#[derive(Debug, Clone)]
pub struct EncoderActConfig {
    pub clients: Vec<usize>,
    pub seconds: f64,
    pub precision: PrecisionChoice,
}

/// What the clients send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sent {
    /// `frame_raw`: 96×96 RGB for the encoder, 96×96 grey for the tower.
    Raw,
    /// `frame`: a 400×300 JPEG the server decodes (in colour for the encoder).
    Jpeg,
}

#[derive(Debug, Clone, Serialize)]
pub struct EncoderActRow {
    /// `efficientnet-lite0` or `tower`.
    pub encoder: &'static str,
    pub sent: Sent,
    pub clients: usize,
    pub requests: usize,
    pub errors: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub requests_per_second: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct EncoderActReport {
    pub cores: usize,
    /// The encoder's forward in this process, one libtorch thread: (frames, ms per forward).
    pub encoder_forward: Vec<(usize, f64)>,
    pub load_average: (Option<f64>, Option<f64>),
    pub rows: Vec<EncoderActRow>,
}

impl EncoderActReport {
    pub fn table(&self) -> String {
        let mut out = format!(
            "the encoder's forward in this process (one libtorch thread, f32, {} cores):\n  frames  ms/forward  ms/frame\n",
            self.cores
        );
        for (frames, ms) in &self.encoder_forward {
            out += &format!("  {frames:>6}  {ms:>10.2}  {:>8.2}\n", ms / *frames as f64);
        }
        out += "\n/act episodes over HTTP, one never-seen frame a step (96 px; the tower's checkpoint in the same server):\n";
        out += "encoder             sent  clients  requests  errors  p50 ms  p99 ms    req/s\n";
        for row in &self.rows {
            out += &format!(
                "{:<18}  {:<4}  {:>7}  {:>8}  {:>6}  {:>6.2}  {:>6.2}  {:>7.0}\n",
                row.encoder,
                match row.sent {
                    Sent::Raw => "raw",
                    Sent::Jpeg => "jpeg",
                },
                row.clients,
                row.requests,
                row.errors,
                row.p50_ms,
                row.p99_ms,
                row.requests_per_second
            );
        }
        let show = |l: Option<f64>| l.map_or("?".into(), |l| format!("{l:.2}"));
        out += &format!(
            "1-min load average before/after: {} / {} on {} cores\ntarget: /act with the pretrained encoder p50 <= 10 ms for one client\n",
            show(self.load_average.0),
            show(self.load_average.1),
            self.cores
        );
        out
    }
}

pub fn run(config: &EncoderActConfig) -> anyhow::Result<EncoderActReport> {
    let encoder_forward = time_encoder()?;
    let settings = InferenceSettings {
        precision: config.precision,
        ..InferenceSettings::default()
    };
    let workers = server::http_worker_threads(None, &settings);
    server::runtime(workers)?.block_on(run_async(config, settings, encoder_forward))
}

/// ms per forward of the encoder at 1, 4 and 16 frames, the median of repeats.
fn time_encoder() -> anyhow::Result<Vec<(usize, f64)>> {
    tch::set_num_threads(1);
    let encoder = PretrainedEncoder::open()?;
    let r = i64::from(ENCODER_RESOLUTION);
    let mut out = Vec::new();
    for frames in [1usize, 4, 16] {
        let pixels = tch::Tensor::full(
            [frames as i64, 3, r, r],
            100,
            (tch::Kind::Uint8, tch::Device::Cpu),
        );
        let mut times = Vec::new();
        for repeat in 0..13 {
            let started = Instant::now();
            drop(std::hint::black_box(encoder.features(&pixels)?));
            if repeat >= 3 {
                times.push(started.elapsed().as_secs_f64() * 1e3);
            }
        }
        times.sort_by(f64::total_cmp);
        out.push((frames, percentile(&times, 0.5)));
    }
    Ok(out)
}

/// A served checkpoint and the frames its clients send.
struct Served {
    encoder: &'static str,
    checkpoint: String,
    goal: String,
    colour: bool,
}

async fn run_async(
    config: &EncoderActConfig,
    settings: InferenceSettings,
    encoder_forward: Vec<(usize, f64)>,
) -> anyhow::Result<EncoderActReport> {
    let scene = Arc::new(
        tokio::task::spawn_blocking(|| render::generate("tiny", &RenderOptions::default()))
            .await??,
    );
    let data = tempfile::tempdir()?;
    let serve = ServeConfig {
        addr: "127.0.0.1:0".parse()?,
        data_dir: data.path().to_path_buf(),
        workers: 1,
        demo_scene: false,
        static_dir: None,
        act: settings,
        ..ServeConfig::default()
    };
    let running = server::start_with_runner(serve, Arc::new(FreshModelRunner::default())).await?;
    let url = running.url();
    let http = reqwest::Client::new();
    let scene_id = upload_scene(&http, &url, &scene).await?;
    let goal: Value = ok_json(
        http.post(format!("{url}/scenes/{scene_id}/goals"))
            .json(&json!({"state": 0}))
            .send()
            .await?,
    )
    .await?;
    let goal = goal["id"].as_str().unwrap_or_default().to_string();
    let mut served = Vec::new();
    for (encoder, config) in [
        (
            "efficientnet-lite0",
            json!({"steps": 1, "resolution": ENCODER_RESOLUTION, "preprocessing": 4, "net": {"encoder": "efficientnet-lite0"}}),
        ),
        (
            "tower",
            json!({"steps": 1, "resolution": ENCODER_RESOLUTION}),
        ),
    ] {
        let request = json!({"kind": "train", "scene": scene_id, "goals": [0], "config": config});
        served.push(Served {
            encoder,
            checkpoint: run_job(&http, &url, &request).await?,
            goal: goal.clone(),
            colour: encoder != "tower",
        });
    }
    let frames = Arc::new(Frames::new(&scene, config)?);
    let load_before = load_average();
    let mut rows = Vec::new();
    for model in &served {
        for &clients in &config.clients {
            rows.push(
                measure(
                    &http,
                    &url,
                    model,
                    &frames,
                    Sent::Raw,
                    clients,
                    config.seconds,
                )
                .await?,
            );
        }
        rows.push(measure(&http, &url, model, &frames, Sent::Jpeg, 1, config.seconds).await?);
    }
    running.shutdown().await?;
    Ok(EncoderActReport {
        cores: crate::device::available_cores(),
        encoder_forward,
        load_average: (load_before, load_average()),
        rows,
    })
}

/// Frames that the server has never seen: raw ones stamped with a serial as they are sent,
/// JPEGs stamped and encoded beforehand (enough for one client's point).
struct Frames {
    colour: Vec<u8>,
    grey: Vec<u8>,
    jpegs: Vec<String>,
    serial: AtomicU64,
}

impl Frames {
    fn new(scene: &crate::scene::Scene, config: &EncoderActConfig) -> anyhow::Result<Frames> {
        let view = scene.view(5);
        let planes = preprocess_colour(view, ENCODER_RESOLUTION);
        let n = planes.len() / 3;
        let colour = (0..n)
            .flat_map(|i| [planes[i], planes[n + i], planes[2 * n + i]])
            .collect();
        let grey = crate::env::preprocess_view(view, ENCODER_RESOLUTION);
        // One client answers in a few ms: 400 a second is more than it can ask for.
        let count = (config.seconds * 400.0).ceil() as usize + 8;
        let mut jpegs = Vec::with_capacity(count);
        for serial in 0..count {
            let mut stamped = view.clone();
            // An 8×8 block per bit of the serial survives the resize to 96 px.
            for bit in 0..12 {
                let on = (serial >> bit) & 1 == 1;
                for y in 0..8 {
                    for x in 0..8 {
                        let value = if on { 255 } else { 0 };
                        stamped.put_pixel(bit * 8 + x, y, image::Rgb([value, value, value]));
                    }
                }
            }
            let mut out = std::io::Cursor::new(Vec::new());
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
                .encode_image(&stamped)?;
            jpegs.push(BASE64.encode(out.into_inner()));
        }
        Ok(Frames {
            colour,
            grey,
            jpegs,
            serial: AtomicU64::new(0),
        })
    }

    /// A raw frame no request has carried: its first eight bytes are a fresh serial.
    fn raw(&self, colour: bool) -> Vec<u8> {
        let mut frame = if colour {
            self.colour.clone()
        } else {
            self.grey.clone()
        };
        let serial = self.serial.fetch_add(1, Ordering::Relaxed);
        frame[..8].copy_from_slice(&serial.to_le_bytes());
        frame
    }

    /// The body of a first request (`step` none) or of a step of `episode`.
    fn body(&self, model: &Served, sent: Sent, episode: Option<&str>, next: &mut usize) -> Value {
        let mut one = || match sent {
            Sent::Raw => ("frame_raw", BASE64.encode(self.raw(model.colour))),
            Sent::Jpeg => {
                *next += 1;
                ("frame", self.jpegs[*next % self.jpegs.len()].clone())
            }
        };
        match episode {
            Some(id) => {
                let (field, frame) = one();
                json!({"episode": id, field: frame})
            }
            None => {
                let window: Vec<(&str, String)> = (0..4).map(|_| one()).collect();
                let mut body = json!({"episode": "new", "checkpoint": model.checkpoint, "goal": {"goal_id": model.goal}});
                match sent {
                    Sent::Raw => {
                        let raw: Vec<u8> = window
                            .iter()
                            .flat_map(|(_, f)| BASE64.decode(f).unwrap_or_default())
                            .collect();
                        body["frames_raw"] = json!(BASE64.encode(raw));
                    }
                    Sent::Jpeg => {
                        body["frames"] =
                            json!(window.into_iter().map(|(_, f)| f).collect::<Vec<_>>());
                    }
                }
                body
            }
        }
    }
}

/// `clients` robots stepping their episodes for `seconds` after a short warm-up.
async fn measure(
    http: &reqwest::Client,
    url: &str,
    model: &Served,
    frames: &Arc<Frames>,
    sent: Sent,
    clients: usize,
    seconds: f64,
) -> anyhow::Result<EncoderActRow> {
    let measure_from = Instant::now() + Duration::from_secs_f64((seconds * 0.2).clamp(0.2, 1.0));
    let until = measure_from + Duration::from_secs_f64(seconds);
    let model = Arc::new(Served {
        encoder: model.encoder,
        checkpoint: model.checkpoint.clone(),
        goal: model.goal.clone(),
        colour: model.colour,
    });
    let tasks: Vec<_> = (0..clients)
        .map(|client| {
            let (http, endpoint) = (http.clone(), format!("{url}/act"));
            let (model, frames) = (model.clone(), frames.clone());
            tokio::spawn(async move {
                let (mut latencies, mut errors) = (Vec::new(), 0usize);
                let mut episode: Option<String> = None;
                let mut next = client * 997;
                loop {
                    let body = frames.body(&model, sent, episode.as_deref(), &mut next);
                    let started = Instant::now();
                    if started >= until {
                        break;
                    }
                    let answer = match http.post(&endpoint).json(&body).send().await {
                        Ok(r) if r.status().is_success() => r.json::<Value>().await.ok(),
                        _ => None,
                    };
                    let ok = answer.is_some();
                    if episode.is_none() {
                        episode = answer.and_then(|a| a["episode"].as_str().map(str::to_owned));
                    }
                    if started >= measure_from {
                        if ok {
                            latencies.push(started.elapsed().as_secs_f64() * 1e3);
                        } else {
                            errors += 1;
                        }
                    }
                }
                (latencies, errors)
            })
        })
        .collect();
    let (mut latencies, mut errors) = (Vec::new(), 0);
    for task in tasks {
        let (l, e) = task.await?;
        latencies.extend(l);
        errors += e;
    }
    latencies.sort_by(f64::total_cmp);
    Ok(EncoderActRow {
        encoder: model.encoder,
        sent,
        clients,
        requests: latencies.len(),
        errors,
        p50_ms: percentile(&latencies, 0.5),
        p99_ms: percentile(&latencies, 0.99),
        requests_per_second: latencies.len() as f64 / seconds,
    })
}

//! `hausr bench act-planner`: `/act` with a planner checkpoint over real HTTP, for a random
//! room of `--cells` free cells. Each client walks episodes the way a robot does (a first
//! request with `"episode": "new"`, then one raw frame a step, moving as answered, until
//! `arrived` or the step limit), so every step is a real belief update. Beside it, the
//! planner's own step on the same map and frames, timed in this process in the same run: the
//! bound the server's answer is compared with.

use std::sync::Arc;
use std::time::{Duration, Instant};

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use serde::Serialize;
use serde_json::{json, Value};

use super::act::load_average;
use super::over_http::{run_job, upload_scene};
use crate::domain::PlannerConfig;
use crate::env::preprocess_view;
use crate::jobs::FreshModelRunner;
use crate::planner::Map;
use crate::robot::percentile;
use crate::scene::render::{self, RenderOptions};
use crate::scene::{Action, Scene};
use crate::server::{self, ServeConfig};

#[derive(Debug, Clone)]
pub struct PlannerActConfig {
    pub cells: usize,
    pub seed: u64,
    pub resolution: u32,
    pub clients: Vec<usize>,
    pub seconds: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct PlannerActRow {
    pub clients: usize,
    pub requests: usize,
    pub errors: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub requests_per_second: f64,
    /// Episodes that ended on `arrived` at their goal, of those that ended.
    pub arrived_at_goal: usize,
    pub episodes_ended: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct PlannerActReport {
    pub states: usize,
    pub cores: usize,
    /// The planner's step in this process: p50 ms (one thread).
    pub in_process_step_ms: f64,
    pub load_average: (Option<f64>, Option<f64>),
    pub rows: Vec<PlannerActRow>,
}

pub fn run(config: &PlannerActConfig) -> anyhow::Result<PlannerActReport> {
    let workers = crate::device::available_cores().max(1);
    server::runtime(workers)?.block_on(run_async(config))
}

async fn run_async(config: &PlannerActConfig) -> anyhow::Result<PlannerActReport> {
    let options = RenderOptions {
        seed: config.seed,
        ..RenderOptions::default()
    };
    let cells = config.cells;
    let scene = Arc::new(
        tokio::task::spawn_blocking(move || render::generate_random(cells..=cells, &options))
            .await??,
    );
    let data = tempfile::tempdir()?;
    let serve = ServeConfig {
        addr: "127.0.0.1:0".parse()?,
        data_dir: data.path().to_path_buf(),
        workers: 1,
        demo_scene: false,
        static_dir: None,
        ..ServeConfig::default()
    };
    let running = server::start_with_runner(serve, Arc::new(FreshModelRunner::default())).await?;
    let url = running.url();
    let http = reqwest::Client::new();
    let goal = scene.len() / 2;
    let checkpoint = provision(&http, &url, &scene, goal, config.resolution).await?;
    let frames: Arc<Vec<String>> = Arc::new(
        scene
            .views()
            .map(|v| BASE64.encode(preprocess_view(v, config.resolution)))
            .collect(),
    );
    let in_process_step_ms = time_in_process(&scene, config.resolution, goal);
    let load_before = load_average();
    let mut rows = Vec::new();
    for &clients in &config.clients {
        rows.push(
            measure(
                &http,
                &url,
                &checkpoint,
                &scene,
                &frames,
                goal,
                clients,
                config.seconds,
            )
            .await?,
        );
    }
    running.shutdown().await?;
    Ok(PlannerActReport {
        states: scene.len(),
        cores: crate::device::available_cores(),
        in_process_step_ms,
        load_average: (load_before, load_average()),
        rows,
    })
}

/// Uploads `scene` and runs a planner job towards `goal`; the checkpoint's id.
async fn provision(
    http: &reqwest::Client,
    url: &str,
    scene: &Scene,
    goal: usize,
    resolution: u32,
) -> anyhow::Result<String> {
    let scene_id = upload_scene(http, url, scene).await?;
    let request = json!({"kind": "planner", "scene": scene_id, "goals": [goal], "config": {"resolution": resolution}});
    run_job(http, url, &request).await
}

/// p50 of the planner's step on this thread, over episodes on the scene's own frames.
fn time_in_process(scene: &Scene, resolution: u32, goal: usize) -> f64 {
    let map = Map::new(scene, resolution, &PlannerConfig::default());
    let frames: Vec<Vec<u8>> = scene
        .views()
        .map(|v| preprocess_view(v, resolution))
        .collect();
    let mut times = Vec::new();
    for start in (0..scene.len()).step_by(7) {
        let mut nav = map.start(goal);
        let mut state = start;
        for _ in 0..60 {
            let started = Instant::now();
            let decision = map.step(&mut nav, &frames[state], None);
            times.push(started.elapsed().as_secs_f64() * 1e3);
            if state == goal {
                break;
            }
            state = scene.step(state, decision.action);
        }
    }
    times.sort_by(f64::total_cmp);
    percentile(&times, 0.5)
}

/// `clients` robots walking episodes for `seconds`.
#[allow(clippy::too_many_arguments)]
async fn measure(
    http: &reqwest::Client,
    url: &str,
    checkpoint: &str,
    scene: &Arc<Scene>,
    frames: &Arc<Vec<String>>,
    goal: usize,
    clients: usize,
    seconds: f64,
) -> anyhow::Result<PlannerActRow> {
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let tasks: Vec<_> = (0..clients)
        .map(|c| {
            let (http, url, checkpoint) = (http.clone(), url.to_owned(), checkpoint.to_owned());
            let (scene, frames) = (scene.clone(), frames.clone());
            tokio::spawn(async move {
                let mut latencies = Vec::new();
                let (mut errors, mut ended, mut at_goal) = (0, 0, 0);
                let mut start = (c * 37) % scene.len();
                while Instant::now() < until {
                    let mut state = start;
                    let mut body = json!({"checkpoint": checkpoint, "frame_raw": frames[state], "goal": {"state": goal}, "episode": "new"});
                    for _ in 0..200 {
                        let sent = Instant::now();
                        let answer: Value = match http.post(format!("{url}/act")).json(&body).send().await {
                            Ok(r) if r.status().is_success() => r.json().await.unwrap_or(Value::Null),
                            _ => {
                                errors += 1;
                                break;
                            }
                        };
                        latencies.push(sent.elapsed().as_secs_f64() * 1e3);
                        if answer["arrived"].as_bool() == Some(true) {
                            ended += 1;
                            at_goal += usize::from(state == goal);
                            break;
                        }
                        let Some(action) = answer["action"].as_str().and_then(Action::from_name) else {
                            errors += 1;
                            break;
                        };
                        state = scene.step(state, action);
                        body = json!({"episode": answer["episode"], "frame_raw": frames[state]});
                        if Instant::now() >= until {
                            break;
                        }
                    }
                    start = (start + 13) % scene.len();
                }
                (latencies, errors, ended, at_goal)
            })
        })
        .collect();
    let started = Instant::now();
    let mut latencies = Vec::new();
    let (mut errors, mut ended, mut at_goal) = (0, 0, 0);
    for task in tasks {
        let (l, e, n, g) = task.await?;
        latencies.extend(l);
        errors += e;
        ended += n;
        at_goal += g;
    }
    let elapsed = started.elapsed().as_secs_f64().max(seconds);
    latencies.sort_by(f64::total_cmp);
    Ok(PlannerActRow {
        clients,
        requests: latencies.len(),
        errors,
        p50_ms: percentile(&latencies, 0.5),
        p99_ms: percentile(&latencies, 0.99),
        requests_per_second: latencies.len() as f64 / elapsed,
        arrived_at_goal: at_goal,
        episodes_ended: ended,
    })
}

impl PlannerActReport {
    pub fn table(&self) -> String {
        let mut out = format!(
            "planner /act over HTTP: {} states, {} cores, load {:?} → {:?}; the planner's step in this process: p50 {:.3} ms\n",
            self.states, self.cores, self.load_average.0, self.load_average.1, self.in_process_step_ms
        );
        out.push_str("clients  requests  errors  p50 ms  p99 ms   req/s | episodes ended on arrived, at the goal\n");
        for r in &self.rows {
            out.push_str(&format!(
                "{:>7}  {:>8}  {:>6}  {:>6.2}  {:>6.2}  {:>6.0} | {} of {}\n",
                r.clients,
                r.requests,
                r.errors,
                r.p50_ms,
                r.p99_ms,
                r.requests_per_second,
                r.arrived_at_goal,
                r.episodes_ended
            ));
        }
        out
    }
}

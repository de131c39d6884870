//! A robot in the loop (`hausr robot`): walks a scene's graph like evaluation does, but asks
//! a running server's `POST /act` what to do at every step, and reports success, path length,
//! SPL and the round-trip latency of each step. Each walk is an `/act` episode, as a real
//! robot's should be: the first request sends the start view and the goal, each step only its
//! new view (a PNG, or with `raw` a preprocessed frame). An episode the server no longer knows
//! (a restart, another replica) is started again with the last four views; `resend_window`
//! sends the four views on every step instead.
//!
//! It stops as a real robot must: when `/act` answers `arrived`. An episode succeeds under that
//! protocol (`stopped_at_goal`) only if the robot stops at the goal; arriving at the goal state
//! ends the walk (the environment's episode is over there), so a robot that reaches the goal
//! without `arrived` fails under the protocol, however close it was. `success` is today's
//! measure, reaching the goal state, as evaluation counts it.
//!
//! Starts are drawn exactly as [`crate::train::evaluate`] draws them for one goal (same seed
//! mixing, same RNG), so a greedy robot run and a greedy in-process evaluation of the same
//! checkpoint walk the same episodes and must agree: that is the check that the served policy
//! is the trained one.

use std::collections::HashMap;
use std::io::Cursor;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::env::{preprocess_view, EnvConfig, NavEnv};
use crate::scene::{Action, Scene};

/// How the robot names its goal to the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalAs {
    /// The goal state's view as a PNG: what a robot holding a picture of its target sends.
    Image,
    /// `{"state": n}` of the checkpoint's scene.
    State,
}

#[derive(Debug, Clone)]
pub struct RobotConfig {
    /// The server's base URL.
    pub server: String,
    pub token: Option<String>,
    /// The checkpoint to ask; `None`: the newest trained checkpoint of the server's copy of the
    /// scene (found by name and state count unless `server_scene` names it).
    pub checkpoint: Option<String>,
    pub server_scene: Option<String>,
    pub goal: usize,
    pub goal_as: GoalAs,
    pub episodes: usize,
    pub max_steps: u32,
    /// Let the server sample actions from π instead of taking the most probable.
    pub sample: bool,
    /// Send preprocessed frames (`frames_raw`) instead of PNG views.
    pub raw: bool,
    pub seed: u64,
    pub timeout: Duration,
    /// Stop the episode when `/act` answers `arrived` (as a real robot does).
    pub stop_on_arrived: bool,
    /// Send the last four views on every step instead of keeping an `/act` episode.
    pub resend_window: bool,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            server: "http://127.0.0.1:8080".into(),
            token: None,
            checkpoint: None,
            server_scene: None,
            goal: 0,
            goal_as: GoalAs::Image,
            episodes: 10,
            max_steps: EnvConfig::EVALUATION_MAX_STEPS,
            sample: false,
            raw: false,
            seed: 0,
            timeout: Duration::from_secs(30),
            stop_on_arrived: true,
            resend_window: false,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeOutcome {
    pub start: usize,
    pub success: bool,
    pub length: u32,
    pub shortest: u32,
    /// The state the episode ended in: where a cycling policy ends up after the step limit
    /// depends on every action it took, so it fingerprints the whole walk.
    pub end: usize,
    /// Whether the robot stopped on `arrived` at the goal (the robot's protocol).
    pub stopped_at_goal: bool,
    /// Whether it stopped on `arrived` somewhere else.
    pub stopped_elsewhere: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct RobotReport {
    pub checkpoint: String,
    pub goal: usize,
    pub episodes: usize,
    pub success_rate: f64,
    /// Mean steps per episode; failures count with the step limit.
    pub mean_length: f64,
    /// Mean of length ÷ shortest path over successful episodes.
    pub length_ratio: Option<f64>,
    pub spl: f64,
    /// Share of episodes that stopped on `arrived` at the goal: success under a real robot's
    /// protocol.
    pub stopped_success_rate: f64,
    /// Share of episodes that stopped on `arrived` away from the goal.
    pub stopped_elsewhere_rate: f64,
    /// `/act` calls timed (the warm-up call that loads the model is not among them).
    pub steps: usize,
    /// Of those, the calls that sent one new view as a step of an `/act` episode; the others
    /// sent the last four views.
    pub episode_steps: usize,
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
    pub latency_ms_mean: f64,
    pub latency_ms_max: f64,
    pub outcomes: Vec<EpisodeOutcome>,
}

impl RobotReport {
    pub fn summary(&self) -> String {
        format!(
            "checkpoint {}, goal {}: {} episodes, success {:.2} (stopped on arrived at the goal {:.2}, elsewhere {:.2}), mean length {:.1}, len/shortest {}, SPL {:.3}\n\
             /act round trip over {} steps ({} of them one new view in an episode): p50 {:.2} ms, p99 {:.2} ms, mean {:.2} ms, max {:.2} ms",
            self.checkpoint,
            self.goal,
            self.episodes,
            self.success_rate,
            self.stopped_success_rate,
            self.stopped_elsewhere_rate,
            self.mean_length,
            self.length_ratio.map_or("-".into(), |r| format!("{r:.2}")),
            self.spl,
            self.steps,
            self.episode_steps,
            self.latency_ms_p50,
            self.latency_ms_p99,
            self.latency_ms_mean,
            self.latency_ms_max
        )
    }
}

/// The `q` quantile (0..=1) of `sorted` by nearest rank; 0 for no samples.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The start states `evaluate` draws for one goal with this seed.
pub fn evaluation_starts(
    scene: &Arc<Scene>,
    goal: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<Vec<usize>> {
    let env = NavEnv::new(scene.clone(), goal, EnvConfig::evaluation())?;
    let starts = env.start_states();
    // Must stay the mixing and draw order of `train::evaluate::draw_episodes`.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_e7a1);
    Ok((0..episodes)
        .map(|_| starts[rng.gen_range(0..starts.len())] as usize)
        .collect())
}

#[derive(Serialize)]
struct ActBody<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    checkpoint: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    scene: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    frames: Option<[&'a str; 4]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    frames_raw: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    frame: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    frame_raw: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    episode: Option<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    goal: Option<&'a Value>,
    sample: bool,
}

#[derive(Deserialize)]
struct ActAnswer {
    action: String,
    checkpoint: String,
    arrived: bool,
    #[serde(default)]
    episode: Option<String>,
}

struct Client {
    http: reqwest::blocking::Client,
    server: String,
    token: Option<String>,
}

impl Client {
    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::blocking::RequestBuilder {
        let builder = self.http.request(method, format!("{}{path}", self.server));
        match &self.token {
            Some(token) => builder.bearer_auth(token),
            None => builder,
        }
    }

    fn get_json(&self, path: &str) -> anyhow::Result<Value> {
        let response = self
            .request(reqwest::Method::GET, path)
            .send()
            .with_context(|| format!("GET {path}"))?;
        read_json(response, path)
    }

    fn act(&self, body: Vec<u8>) -> anyhow::Result<ActAnswer> {
        self.act_unless_unknown_episode(body)?
            .context("/act answered 404 to a request that names no episode")
    }

    /// `None` when the server answers 404: the step's episode is unknown to it.
    fn act_unless_unknown_episode(&self, body: Vec<u8>) -> anyhow::Result<Option<ActAnswer>> {
        let response = self
            .request(reqwest::Method::POST, "/act")
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .body(body)
            .send()
            .context("POST /act")?;
        if response.status() == reqwest::StatusCode::NOT_FOUND {
            return Ok(None);
        }
        let answer = serde_json::from_value(read_json(response, "/act")?)
            .context("an /act answer of an unexpected shape")?;
        Ok(Some(answer))
    }
}

fn read_json(response: reqwest::blocking::Response, path: &str) -> anyhow::Result<Value> {
    let status = response.status();
    let body: Value = response
        .json()
        .with_context(|| format!("{path}: the answer is not JSON"))?;
    if !status.is_success() {
        let detail = body
            .get("detail")
            .and_then(Value::as_str)
            .unwrap_or("(no detail)");
        bail!("{path} answered {status}: {detail}");
    }
    Ok(body)
}

/// The frames the robot sends, encoded once per state it visits.
struct Views {
    scene: Arc<Scene>,
    raw_resolution: Option<u32>,
    png: HashMap<usize, String>,
    raw: HashMap<usize, Vec<u8>>,
}

impl Views {
    fn png(&mut self, state: usize) -> anyhow::Result<&str> {
        if !self.png.contains_key(&state) {
            let encoded = BASE64.encode(encode_png(self.scene.view(state))?);
            self.png.insert(state, encoded);
        }
        Ok(&self.png[&state])
    }

    fn raw(&mut self, state: usize, resolution: u32) -> &[u8] {
        let scene = &self.scene;
        self.raw
            .entry(state)
            .or_insert_with(|| preprocess_view(scene.view(state), resolution))
    }

    /// The body of one `/act` call.
    fn body(
        &mut self,
        target: &Target,
        send: Send<'_>,
        goal: &Value,
        sample: bool,
    ) -> anyhow::Result<Vec<u8>> {
        let (checkpoint, scene) = match target {
            Target::Checkpoint(id) => (Some(id.as_str()), None),
            Target::Scene(id) => (None, Some(id.as_str())),
        };
        let mut body = ActBody {
            checkpoint,
            scene,
            frames: None,
            frames_raw: None,
            frame: None,
            frame_raw: None,
            episode: None,
            goal: Some(goal),
            sample,
        };
        let (raw, frames);
        match (send, self.raw_resolution) {
            (Send::Step { episode, state }, resolution) => {
                body = ActBody {
                    checkpoint: None,
                    scene: None,
                    goal: None,
                    episode: Some(episode),
                    ..body
                };
                match resolution {
                    Some(resolution) => {
                        raw = BASE64.encode(self.raw(state as usize, resolution));
                        body.frame_raw = Some(&raw);
                    }
                    None => body.frame = Some(self.png(state as usize)?),
                }
                return Ok(serde_json::to_vec(&body)?);
            }
            (
                Send::Window {
                    states,
                    new_episode,
                },
                Some(resolution),
            ) => {
                let mut pixels = Vec::new();
                for &state in states {
                    pixels.extend_from_slice(self.raw(state as usize, resolution));
                }
                raw = BASE64.encode(&pixels);
                body.frames_raw = Some(&raw);
                body.episode = new_episode.then_some("new");
            }
            (
                Send::Window {
                    states,
                    new_episode,
                },
                None,
            ) => {
                for &state in states {
                    self.png(state as usize)?;
                }
                frames = states.map(|s| self.png[&(s as usize)].as_str());
                body.frames = Some(frames);
                body.episode = new_episode.then_some("new");
            }
        }
        Ok(serde_json::to_vec(&body)?)
    }
}

/// What one `/act` call sends.
#[derive(Clone, Copy)]
enum Send<'s> {
    /// The last four views (oldest first), starting an episode if `new_episode`.
    Window {
        states: &'s [u32; 4],
        new_episode: bool,
    },
    /// The newest view, as a step of the server's `episode`.
    Step { episode: &'s str, state: u32 },
}

/// One walk's conversation with `/act`: the episode the server keeps for it, if any.
struct Walk<'c> {
    client: &'c Client,
    target: &'c Target,
    goal: &'c Value,
    sample: bool,
    resend_window: bool,
    episode: Option<String>,
    latencies: &'c mut Vec<f64>,
    episode_steps: &'c mut usize,
}

impl Walk<'_> {
    /// Walks one episode from `start` until the goal, the step limit, or (if
    /// `stop_on_arrived`) the first `arrived`.
    fn walk(
        &mut self,
        views: &mut Views,
        env: &mut NavEnv,
        start: usize,
        stop_on_arrived: bool,
    ) -> anyhow::Result<EpisodeOutcome> {
        env.reset_to(start);
        let shortest = views.scene.distance(start, env.goal()).unwrap_or(0);
        let mut steps = 0;
        loop {
            let answer = self.act(views, env.stack())?;
            if stop_on_arrived && answer.arrived {
                // Stopped short of (or away from) the goal: today's success says no too.
                return Ok(EpisodeOutcome {
                    start,
                    success: false,
                    length: steps,
                    shortest,
                    end: env.state(),
                    stopped_at_goal: false,
                    stopped_elsewhere: true,
                });
            }
            let action = Action::from_name(&answer.action).with_context(|| {
                format!("the server answered an unknown action '{}'", answer.action)
            })?;
            let step = env.step(action);
            steps = step.steps;
            if step.done {
                // At the goal, the robot asks once more: does it know it has arrived?
                let stopped_at_goal =
                    step.reached_goal && stop_on_arrived && self.act(views, env.stack())?.arrived;
                return Ok(EpisodeOutcome {
                    start,
                    success: step.reached_goal,
                    length: step.steps,
                    shortest,
                    end: env.state(),
                    stopped_at_goal,
                    stopped_elsewhere: false,
                });
            }
        }
    }

    /// Asks for the action at the window `stack` (oldest first), whose newest view is new.
    fn act(&mut self, views: &mut Views, stack: &[u32; 4]) -> anyhow::Result<ActAnswer> {
        let sent = Instant::now();
        let answer = match &self.episode {
            Some(episode) => {
                let send = Send::Step {
                    episode,
                    state: stack[3],
                };
                let body = views.body(self.target, send, self.goal, self.sample)?;
                let answer = self.client.act_unless_unknown_episode(body)?;
                *self.episode_steps += usize::from(answer.is_some());
                answer
            }
            None => None,
        };
        let answer = match answer {
            Some(answer) => answer,
            None => {
                let send = Send::Window {
                    states: stack,
                    new_episode: !self.resend_window,
                };
                let body = views.body(self.target, send, self.goal, self.sample)?;
                let answer = self.client.act(body)?;
                self.episode = answer.episode.clone().filter(|_| !self.resend_window);
                answer
            }
        };
        self.latencies.push(sent.elapsed().as_secs_f64() * 1e3);
        Ok(answer)
    }
}

enum Target {
    Checkpoint(String),
    Scene(String),
}

pub fn encode_png(image: &image::RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

/// Runs the robot's episodes against the server. Blocking (it uses reqwest's blocking client:
/// call it from a plain thread, not from inside an async runtime).
pub fn run(scene: Arc<Scene>, config: &RobotConfig) -> anyhow::Result<RobotReport> {
    if config.episodes == 0 || config.max_steps == 0 {
        bail!("episodes and max_steps must be positive");
    }
    let client = Client {
        http: reqwest::blocking::Client::builder()
            .timeout(config.timeout)
            .build()?,
        server: config.server.trim_end_matches('/').to_string(),
        token: config.token.clone(),
    };
    let starts = evaluation_starts(&scene, config.goal, config.episodes, config.seed)?;
    let goal = match config.goal_as {
        GoalAs::Image => {
            serde_json::json!({ "image": BASE64.encode(encode_png(scene.view(config.goal))?) })
        }
        GoalAs::State => serde_json::json!({ "state": config.goal }),
    };
    let mut views = Views {
        scene: scene.clone(),
        raw_resolution: None,
        png: HashMap::new(),
        raw: HashMap::new(),
    };
    let target = match (&config.checkpoint, &config.server_scene) {
        (Some(id), _) => Target::Checkpoint(id.clone()),
        (None, Some(id)) => Target::Scene(id.clone()),
        (None, None) => Target::Scene(find_server_scene(&client, &scene)?),
    };
    // The warm-up call loads the model and caches the goal; it also pins the checkpoint, so a
    // checkpoint finished mid-run does not change the policy under the robot's feet.
    let first = [starts[0] as u32; 4];
    let window = Send::Window {
        states: &first,
        new_episode: false,
    };
    let warm = client.act(views.body(&target, window, &goal, config.sample)?)?;
    let target = Target::Checkpoint(warm.checkpoint.clone());
    if config.raw {
        let detail = client.get_json(&format!("/checkpoints/{}", warm.checkpoint))?;
        let resolution = detail["resolution"]
            .as_u64()
            .context("the checkpoint's description has no resolution")?;
        views.raw_resolution = Some(resolution as u32);
    }

    let env_config = EnvConfig {
        max_steps: config.max_steps,
        ..EnvConfig::evaluation()
    };
    let mut env = NavEnv::new(scene.clone(), config.goal, env_config)?;
    let mut latencies = Vec::new();
    let mut episode_steps = 0;
    let mut outcomes = Vec::with_capacity(starts.len());
    for &start in &starts {
        let mut walk = Walk {
            client: &client,
            target: &target,
            goal: &goal,
            sample: config.sample,
            resend_window: config.resend_window,
            episode: None,
            latencies: &mut latencies,
            episode_steps: &mut episode_steps,
        };
        outcomes.push(walk.walk(&mut views, &mut env, start, config.stop_on_arrived)?);
    }
    Ok(report(
        warm.checkpoint,
        config.goal,
        outcomes,
        latencies,
        episode_steps,
    ))
}

/// The server's copy of `scene`: the newest stored scene with the same name and state count.
fn find_server_scene(client: &Client, scene: &Scene) -> anyhow::Result<String> {
    let listed = client.get_json("/scenes")?;
    let matching: Vec<&Value> = listed["scenes"]
        .as_array()
        .context("GET /scenes answered no scene list")?
        .iter()
        .filter(|s| {
            s["name"].as_str() == Some(scene.name())
                && s["states"].as_u64() == Some(scene.len() as u64)
        })
        .collect();
    match matching.last().and_then(|s| s["id"].as_str()) {
        Some(id) => Ok(id.to_string()),
        None => bail!(
            "the server has no scene named '{}' with {} states; upload it, or give --checkpoint or --server-scene",
            scene.name(),
            scene.len()
        ),
    }
}

fn report(
    checkpoint: String,
    goal: usize,
    outcomes: Vec<EpisodeOutcome>,
    mut latencies: Vec<f64>,
    episode_steps: usize,
) -> RobotReport {
    let figures = crate::train::EpisodeFigures::of(
        outcomes.iter().map(|o| (o.success, o.length, o.shortest)),
    );
    latencies.sort_by(f64::total_cmp);
    let share = |f: fn(&EpisodeOutcome) -> bool| {
        outcomes.iter().filter(|o| f(o)).count() as f64 / outcomes.len().max(1) as f64
    };
    RobotReport {
        stopped_success_rate: share(|o| o.stopped_at_goal),
        stopped_elsewhere_rate: share(|o| o.stopped_elsewhere),
        checkpoint,
        goal,
        episodes: outcomes.len(),
        success_rate: figures.success_rate,
        mean_length: figures.mean_length,
        length_ratio: figures.length_ratio,
        spl: figures.spl,
        steps: latencies.len(),
        episode_steps,
        latency_ms_p50: percentile(&latencies, 0.5),
        latency_ms_p99: percentile(&latencies, 0.99),
        latency_ms_mean: latencies.iter().sum::<f64>() / latencies.len().max(1) as f64,
        latency_ms_max: latencies.last().copied().unwrap_or(0.0),
        outcomes,
    }
}

//! `hausr robot`: play a robot against a running server's `/act` (see [`crate::robot`]).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, ValueEnum};

use crate::robot::{self as library, GoalAs, RobotConfig};
use crate::scene::render::{self, RenderOptions};
use crate::scene::Scene;

#[derive(Args)]
pub struct RobotArgs {
    /// The server's base URL.
    #[arg(long, env = "HAUSR_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// The scene file to walk (.zip, .tar.gz or .h5); the server must hold a copy.
    #[arg(long, conflicts_with = "layout")]
    pub scene: Option<PathBuf>,
    /// A built-in layout rendered at the default options (what `hausr serve` registers as its
    /// demo scene); the default when no --scene is given.
    #[arg(long)]
    pub layout: Option<String>,
    /// The goal state.
    #[arg(long)]
    pub goal: usize,
    /// How the goal is sent: its view as an image, or its state number.
    #[arg(long, value_enum, default_value_t = GoalArg::Image)]
    pub goal_as: GoalArg,
    /// Checkpoint id to ask (default: the newest trained checkpoint of the server's copy of
    /// the scene).
    #[arg(long)]
    pub checkpoint: Option<String>,
    /// The server's id of the scene, when name and state count do not single it out.
    #[arg(long)]
    pub server_scene: Option<String>,
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    #[arg(long, default_value_t = 500)]
    pub max_steps: u32,
    /// Sample actions from π (as evaluation does by default) instead of the most probable.
    #[arg(long)]
    pub sample: bool,
    /// Send preprocessed frames (frames_raw) instead of PNG views.
    #[arg(long)]
    pub raw: bool,
    /// Walk on when /act answers `arrived` (by default the robot stops there, as a real one
    /// must; the episode then succeeds only if it stopped at the goal).
    #[arg(long)]
    pub ignore_arrived: bool,
    /// Send the last four views on every step instead of one new view per step of an /act
    /// episode.
    #[arg(long)]
    pub resend_window: bool,
    /// Seeds the start states (the same draw as `hausr evaluate --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, env = "HAUSR_API_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Per-request timeout, in seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum GoalArg {
    Image,
    State,
}

pub fn run(args: RobotArgs) -> anyhow::Result<()> {
    let scene = match (&args.scene, &args.layout) {
        (Some(path), _) => {
            Scene::load(path).with_context(|| format!("loading {}", path.display()))?
        }
        (None, layout) => render::generate(
            layout.as_deref().unwrap_or(render::DEFAULT_LAYOUT),
            &RenderOptions::default(),
        )?,
    };
    let config = RobotConfig {
        server: args.server,
        token: args.token.filter(|t| !t.is_empty()),
        checkpoint: args.checkpoint,
        server_scene: args.server_scene,
        goal: args.goal,
        goal_as: match args.goal_as {
            GoalArg::Image => GoalAs::Image,
            GoalArg::State => GoalAs::State,
        },
        episodes: args.episodes,
        max_steps: args.max_steps,
        sample: args.sample,
        raw: args.raw,
        seed: args.seed,
        timeout: Duration::from_secs_f64(args.timeout.max(0.001)),
        stop_on_arrived: !args.ignore_arrived,
        resend_window: args.resend_window,
    };
    let report = library::run(Arc::new(scene), &config)?;
    println!("{}", report.summary());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

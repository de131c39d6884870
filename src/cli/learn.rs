//! `hausr pretrain|train|baseline|finetune|evaluate`: flags become a [`JobConfig`], progress
//! becomes a progress bar and, with `--metrics-out`, JSON lines.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::bench::job_flags::JobFlags;
use crate::domain::{
    CheckpointMeta, DeviceChoice, JobConfig, JobKind, Method, Preset, ProgressReport,
};
use crate::jobs::tensorboard::{self, RunWriter};
use crate::scene::render::{self, RenderOptions};
use crate::scene::Scene;
use crate::train::{self, Progress};

#[derive(Args, Debug)]
pub struct LearnArgs {
    /// Scene file (HDF5, .zip or .tar.gz).
    #[arg(long, conflicts_with = "layout")]
    pub scene: Option<PathBuf>,
    /// Render a built-in layout instead of reading a scene file (seed 0, 400×300).
    #[arg(long)]
    pub layout: Option<String>,
    /// Settings to start from: cpu, paper, quick or capture (default: paper on a GPU, cpu elsewhere);
    /// the other flags override them.
    #[arg(long)]
    pub preset: Option<Preset>,
    /// Goal states, comma-separated (for evaluate: defaults to the checkpoint's goals).
    #[arg(long, value_delimiter = ',')]
    pub goals: Vec<usize>,
    /// Environment-step budget (pretrain: transitions to collect).
    #[arg(long)]
    pub steps: Option<u64>,
    #[arg(long)]
    pub agents: Option<usize>,
    #[arg(long)]
    pub resolution: Option<u32>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// cpu, cuda or auto.
    #[arg(long)]
    pub device: Option<String>,
    /// Checkpoint directory written.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Checkpoint to start from (train/baseline: a pretrain checkpoint; finetune, evaluate: a
    /// trained one).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Evaluation episodes per goal.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Episode step limit.
    #[arg(long)]
    pub max_steps: Option<u32>,
    /// Evaluate with the most probable action instead of sampling.
    #[arg(long)]
    pub greedy: bool,
    /// Print the evaluation table as JSON.
    #[arg(long)]
    pub json: bool,
    /// Append every progress report as a JSON line to this file.
    #[arg(long)]
    pub metrics_out: Option<PathBuf>,
    /// Write a TensorBoard run here, `SCENE/STARTED-KIND-ID`: the config as text, every
    /// progress report's metrics per step, an evaluation's per-goal figures.
    #[arg(long)]
    pub tensorboard_dir: Option<PathBuf>,
    /// A JSON file of config keys (see docs/training.md); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Any config key, as key=value (value parsed as JSON, else taken as a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl LearnArgs {
    /// The configuration of a job of `kind` these flags describe: the preset (named, else the
    /// checkpoint's, else the device's) with the flags over it, on the networks of the
    /// checkpoint it starts from.
    pub fn job_config(
        &self,
        kind: JobKind,
        checkpoint: Option<&CheckpointMeta>,
    ) -> anyhow::Result<JobConfig> {
        let mut value = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                serde_json::from_str(&text)
                    .with_context(|| format!("{}: not JSON", path.display()))?
            }
            None => serde_json::json!({}),
        };
        let object = value
            .as_object_mut()
            .context("--config must hold a JSON object")?;
        let mut put = |key: &str, v: serde_json::Value| {
            object.insert(key.to_string(), v);
        };
        if let Some(preset) = self.preset {
            put("preset", preset.name().into());
        }
        if let Some(v) = self.steps {
            put("steps", v.into());
        }
        if let Some(v) = self.agents {
            put("agents", v.into());
        }
        if let Some(v) = self.resolution {
            put("resolution", v.into());
        }
        if let Some(v) = self.seed {
            put("seed", v.into());
        }
        if let Some(v) = &self.device {
            put("device", v.clone().into());
        }
        if let Some(v) = self.episodes {
            put("episodes", v.into());
        }
        if let Some(v) = self.max_steps {
            put("max_steps", v.into());
        }
        if self.greedy {
            put("greedy", true.into());
        }
        for pair in &self.overrides {
            let (key, raw) = pair
                .split_once('=')
                .with_context(|| format!("--set {pair}: expected KEY=VALUE"))?;
            let parsed = serde_json::from_str(raw)
                .unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
            if let Some(field) = key.strip_prefix("net.") {
                let net = object.entry("net").or_insert_with(|| serde_json::json!({}));
                net.as_object_mut()
                    .context("net must be an object")?
                    .insert(field.to_string(), parsed);
            } else {
                object.insert(key.to_string(), parsed);
            }
        }
        let device = object
            .get("device")
            .and_then(|d| d.as_str())
            .and_then(|d| d.parse::<DeviceChoice>().ok())
            .unwrap_or_default();
        let default = Preset::for_device(device, tch::Cuda::is_available());
        JobConfig::for_job_on(kind, object, default, checkpoint).map_err(anyhow::Error::msg)
    }

    pub fn load_scene(&self) -> anyhow::Result<Arc<Scene>> {
        if self.scene.is_none() && self.layout.is_none() {
            bail!("give --scene FILE or --layout NAME");
        }
        self.load_scene_or(render::DEFAULT_LAYOUT)
    }

    /// The scene of `--scene` or `--layout`, else the built-in `layout`.
    pub fn load_scene_or(&self, layout: &str) -> anyhow::Result<Arc<Scene>> {
        let scene = match (&self.scene, &self.layout) {
            (Some(path), _) => Scene::load(path)?,
            (None, Some(layout)) => render::generate(layout, &RenderOptions::default())?,
            (None, None) => render::generate(layout, &RenderOptions::default())?,
        };
        Ok(Arc::new(scene))
    }

    /// Runs `run` with what these flags set for a benchmark's jobs ([`JobFlags`]).
    pub fn with_job_flags<T>(
        &self,
        run: impl FnOnce(&JobFlags) -> anyhow::Result<T>,
    ) -> anyhow::Result<T> {
        let config = |kind| self.job_config(kind, None);
        run(&JobFlags {
            config: &config,
            episodes: self.episodes,
            goals: &self.goals,
        })
    }
}

pub fn run(kind: JobKind, args: LearnArgs) -> anyhow::Result<()> {
    let checkpoint = match &args.checkpoint {
        Some(path) => Some(train::checkpoint::Checkpoint::open(path)?.meta),
        None => None,
    };
    let config = args.job_config(kind, checkpoint.as_ref())?;
    let scene = args.load_scene()?;
    let mut goals = args.goals.clone();
    if goals.is_empty() && kind == JobKind::Evaluate {
        if let Some(path) = &args.checkpoint {
            goals = train::checkpoint::Checkpoint::open(path)?.meta.goals;
        }
    }
    if goals.is_empty() {
        bail!("give the goal states with --goals, e.g. --goals 26,37,43");
    }
    if let Some(bad) = goals.iter().find(|&&g| g >= scene.len()) {
        bail!(
            "goal {bad} is not a state of scene '{}' (states 0..{})",
            scene.name(),
            scene.len()
        );
    }
    let mut progress = CliProgress::new(kind, args.metrics_out.as_deref())?;
    if let Some(logdir) = &args.tensorboard_dir {
        let started = crate::domain::now_rfc3339();
        let run = logdir.join(tensorboard::run_path(
            scene.name(),
            &started,
            kind,
            crate::store::Id::new(),
        ));
        let mut writer = RunWriter::open(&run)
            .with_context(|| format!("writing a TensorBoard run in {}", run.display()))?;
        writer.config(&serde_json::to_value(&config)?)?;
        eprintln!("TensorBoard run: {}", run.display());
        progress.board = Some((kind, writer));
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("checkpoints/{}", kind.name())));
    match kind {
        JobKind::Pretrain => {
            let meta = train::pretrain(&scene, &goals, &config, &out, &mut progress)?;
            progress.finish();
            println!("pretrained checkpoint written to {}", out.display());
            println!("{}", serde_json::to_string_pretty(&meta.metrics)?);
        }
        JobKind::Train | JobKind::Baseline | JobKind::Finetune => {
            let method = if kind == JobKind::Baseline {
                Method::Baseline
            } else {
                Method::Hausr
            };
            if kind == JobKind::Finetune && args.checkpoint.is_none() {
                bail!("finetune needs --checkpoint (the trained checkpoint to continue from)");
            }
            let meta = train::train(
                &scene,
                &goals,
                method,
                &config,
                args.checkpoint.as_deref(),
                &out,
                &mut progress,
            )?;
            progress.finish();
            println!(
                "checkpoint written to {} after {} steps",
                out.display(),
                meta.steps
            );
        }
        JobKind::Evaluate => evaluate(&args, &scene, &goals, &config, &mut progress)?,
        JobKind::Planner => {
            let key = scene.name().to_owned();
            let room = train::Room::new(key, scene.clone(), goals.clone());
            let meta = train::planner_job::write_planner(&[room], &config, &out, &mut progress)?;
            progress.finish();
            println!("planner checkpoint written to {}", out.display());
            println!("{}", serde_json::to_string_pretty(&meta.arrival)?);
        }
        JobKind::Capture => {
            bail!("a capture job builds a scene (POST /scenes); it is not a learning command")
        }
    }
    Ok(())
}

/// `hausr evaluate`: the checkpoint's report, printed as a table or JSON, and added to its
/// TensorBoard run when there is one.
fn evaluate(
    args: &LearnArgs,
    scene: &std::sync::Arc<crate::scene::Scene>,
    goals: &[usize],
    config: &crate::domain::JobConfig,
    progress: &mut CliProgress,
) -> anyhow::Result<()> {
    let checkpoint = args
        .checkpoint
        .as_deref()
        .context("evaluate needs --checkpoint")?;
    let report = train::evaluate_checkpoint(None, scene, goals, checkpoint, config, progress)?;
    progress.finish();
    if let Some((_, writer)) = &mut progress.board {
        let step = train::checkpoint::Checkpoint::open(checkpoint)?.meta.steps;
        writer.evaluation(step, report.room.as_deref(), &report)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

/// A progress bar, and JSON lines when asked.
struct CliProgress {
    bar: ProgressBar,
    metrics_out: Option<std::io::BufWriter<std::fs::File>>,
    board: Option<(JobKind, RunWriter)>,
}

impl CliProgress {
    fn new(kind: JobKind, metrics_out: Option<&Path>) -> anyhow::Result<CliProgress> {
        let bar = ProgressBar::new(1);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} ({eta}) {msg}",
            )
            .expect("valid template"),
        );
        bar.set_prefix(kind.name());
        let metrics_out = metrics_out
            .map(|p| {
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .with_context(|| format!("opening {}", p.display()))
            })
            .transpose()?
            .map(std::io::BufWriter::new);
        Ok(CliProgress {
            bar,
            metrics_out,
            board: None,
        })
    }

    fn finish(&mut self) {
        self.bar.finish();
        if let Some(out) = &mut self.metrics_out {
            let _ = out.flush();
        }
    }
}

impl Progress for CliProgress {
    fn report(&mut self, report: &ProgressReport) {
        self.bar.set_length(report.total);
        self.bar.set_position(report.step);
        let m = &report.metrics;
        let show = |k: &str| m.get(k).map(|v| format!("{k}={v:.3} ")).unwrap_or_default();
        self.bar.set_message(format!(
            "{:.0} fps {}{}{}{}{}",
            report.frames_per_second,
            show("success_rate"),
            show("episode_length"),
            show("entropy"),
            show("value_loss"),
            show("autoencoder_loss"),
        ));
        if let Some(out) = &mut self.metrics_out {
            if let Ok(line) = serde_json::to_string(report) {
                // Flushed per line so the file can be followed while the job runs.
                let _ = writeln!(out, "{line}").and_then(|()| out.flush());
            }
        }
        if let Some((kind, writer)) = &mut self.board {
            if let Err(e) = writer.report(*kind, report) {
                self.bar
                    .println(format!("TensorBoard run not written further: {e}"));
                self.board = None;
            }
        }
    }
}

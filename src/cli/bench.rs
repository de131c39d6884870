//! `hausr bench learn|train`: benchmarks that print tables.

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, Subcommand};

use crate::bench::learn::{self, LearnBench};
use crate::bench::train_speed;
use crate::scene::render::{self, RenderOptions};
use crate::train::{self, Method, NoProgress};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Learning in CPU-minutes: trained and unseen goals, HAUSR vs baseline vs random.
    Learn(LearnBenchArgs),
    /// Training frames/s of the paper-sized configuration against the compute bound.
    Train(TrainBenchArgs),
    /// /act latency and requests/s at 1, 8 and 64 clients beside the raw batched forward.
    Act(ActBenchArgs),
}

#[derive(Args)]
pub struct LearnBenchArgs {
    #[arg(long, default_value = render::DEFAULT_LAYOUT)]
    pub layout: String,
    /// Training wall-clock budget per method, in minutes.
    #[arg(long, default_value_t = 20.0)]
    pub minutes: f64,
    #[arg(long, default_value_t = 5)]
    pub trained: usize,
    #[arg(long, default_value_t = 20)]
    pub unseen: usize,
    /// Evaluations per method, evenly spaced in frames.
    #[arg(long, default_value_t = 5)]
    pub evaluations: u64,
    /// Frames a run is expected to reach within the budget (spaces the evaluations).
    #[arg(long, default_value_t = 2_000_000)]
    pub expected_frames: u64,
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Methods to train, in order (`hausr`, `baseline`).
    #[arg(long, value_delimiter = ',', default_value = "hausr,baseline")]
    pub methods: Vec<Method>,
    /// Random-policy transitions collected for pretraining.
    #[arg(long, default_value_t = 40_000)]
    pub pretrain_steps: u64,
    /// Write the rows as JSON here too.
    #[arg(long)]
    pub json_out: Option<PathBuf>,
    #[arg(long, default_value = "target/bench-learn")]
    pub work_dir: PathBuf,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

#[derive(Args)]
pub struct TrainBenchArgs {
    #[arg(long, default_value = render::DEFAULT_LAYOUT)]
    pub layout: String,
    /// Updates to time (after one untimed warm-up update).
    #[arg(long, default_value_t = 8)]
    pub updates: u64,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Learn(args) => run_learn(args),
        BenchCommand::Train(args) => run_train(args),
        BenchCommand::Act(args) => run_act(args),
    }
}

fn run_learn(args: LearnBenchArgs) -> anyhow::Result<()> {
    let scene = Arc::new(render::generate(&args.layout, &RenderOptions::default())?);
    let trained = if args.learn.goals.is_empty() {
        learn::spread_goals(&scene, args.trained, &[])
    } else {
        args.learn.goals.clone()
    };
    let unseen = learn::spread_goals(&scene, args.unseen, &trained);
    let mut config = args.learn.job_config()?;
    // Unseen goals must stay unseen: never drawn as auxiliary goals either.
    for &goal in &unseen {
        if !config.held_out_goals.contains(&goal) {
            config.held_out_goals.push(goal);
        }
    }
    let mut eval_config = config.clone();
    eval_config.episodes = args.episodes;
    eval_config.greedy = false;
    println!(
        "scene {} ({} states); trained goals {:?}; unseen goals {:?} (held out); {} min per method; resolution {}, {} agents, auxiliary goals {}",
        scene.name(),
        scene.len(),
        trained,
        unseen,
        args.minutes,
        config.resolution,
        config.agents,
        config.auxiliary_goals
    );
    std::fs::create_dir_all(&args.work_dir)?;
    let pretrained = args.work_dir.join("pretrain");
    let started = std::time::Instant::now();
    let mut pretrain_config = config.clone();
    pretrain_config.steps = args.pretrain_steps;
    train::pretrain(
        &scene,
        &trained,
        &pretrain_config,
        &pretrained,
        &mut NoProgress,
    )?;
    println!(
        "pretraining: {:.1} min",
        started.elapsed().as_secs_f64() / 60.0
    );
    let mut run_config = config.clone();
    run_config.steps = args.expected_frames;
    let bench = LearnBench {
        scene: scene.clone(),
        trained_goals: trained,
        unseen_goals: unseen,
        config: run_config,
        eval_config,
        minutes: args.minutes,
        evaluations: args.evaluations,
        work_dir: args.work_dir.clone(),
    };
    let mut rows = Vec::new();
    for &method in &args.methods {
        rows.extend(bench.run(method, &pretrained)?);
    }
    println!("{}", learn::header());
    for row in &rows {
        println!("{}", learn::format_row(row));
    }
    if let Some(path) = &args.json_out {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}

fn run_train(args: TrainBenchArgs) -> anyhow::Result<()> {
    let scene = Arc::new(render::generate(&args.layout, &RenderOptions::default())?);
    let goals = if args.learn.goals.is_empty() {
        learn::spread_goals(&scene, 5, &[])
    } else {
        args.learn.goals.clone()
    };
    let config = args.learn.job_config()?;
    let speed = train_speed::measure(&scene, &goals, &config, args.updates)?;
    let bound = speed.frames_per_second_bound(config.epochs);
    println!(
        "config: resolution {}, {} agents, t_max {}, epochs {}, net {:?}, threads {}",
        config.resolution,
        config.agents,
        config.t_max,
        config.epochs,
        config.net,
        tch::get_num_threads()
    );
    println!(
        "actor-critic forward+backward  {:>9.0} samples/s (batch {}, the update's minibatch)",
        speed.bound_samples_per_second,
        config.agents * config.t_max
            / if config.epochs > 1 {
                config.minibatches.max(1)
            } else {
                1
            }
    );
    println!(
        "actor-critic forward (acting)  {:>9.0} samples/s (batch {})",
        speed.acting_samples_per_second, config.agents
    );
    println!("compute bound for training     {:>9.0} frames/s", bound);
    println!(
        "hausr training                 {:>9.0} frames/s  ({:.0} % of the bound)",
        speed.training_frames_per_second,
        100.0 * speed.training_frames_per_second / bound
    );
    println!(
        "goals per update               {:>9} (trained and auxiliary; the bound embeds as many per minibatch)",
        speed.goals_per_update
    );
    println!("compare: .venv/bin/python bench/train_step.py --resolution {} --agents {} --t-max {} --epochs {} --goals {}", config.resolution, config.agents, config.t_max, config.epochs, speed.goals_per_update);
    Ok(())
}

#[derive(Args)]
pub struct ActBenchArgs {
    #[arg(long, default_value = "tiny")]
    pub layout: String,
    #[arg(long, default_value_t = crate::env::DEFAULT_RESOLUTION)]
    pub resolution: u32,
    /// libtorch threads of the inference thread, as `hausr serve --act-threads` (0: libtorch's
    /// default, one per core).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    #[arg(long, default_value_t = 64)]
    pub max_batch: usize,
    /// Concurrent clients per point.
    #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
    pub clients: Vec<usize>,
    /// Measured seconds per point.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    #[arg(long, default_value = "cpu")]
    pub device: crate::device::DeviceChoice,
    /// auto (as `hausr serve`: bf16 where the CPU has native bfloat16), f32 or bf16.
    #[arg(long, value_enum, default_value_t = crate::infer::PrecisionChoice::Auto)]
    pub precision: crate::infer::PrecisionChoice,
    /// Tokio worker threads of the server and its clients, as `hausr serve --http-workers`
    /// (0: the cores the inference thread leaves, at least one).
    #[arg(long, default_value_t = 0)]
    pub http_workers: usize,
    /// Images the server decodes at once, as `hausr serve --act-decode-threads` (0: the cores
    /// the inference thread leaves, at least one).
    #[arg(long, default_value_t = 0)]
    pub decode_threads: usize,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn run_act(args: ActBenchArgs) -> anyhow::Result<()> {
    let config = crate::bench::act::ActBenchConfig {
        layout: args.layout,
        resolution: args.resolution,
        threads: (args.threads > 0).then_some(args.threads),
        max_batch: args.max_batch,
        clients: args.clients,
        seconds: args.seconds,
        device: args.device,
        precision: args.precision,
        http_workers: Some(args.http_workers),
        decode_threads: (args.decode_threads > 0).then_some(args.decode_threads),
    };
    let report = crate::bench::act::run(&config)?;
    print!("{}", report.table());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}

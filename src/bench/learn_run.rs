//! `hausr bench learn` from its flags to its table: the goals (trained ones spread over the
//! scene unless given, unseen ones held out of every run), the one shared pretraining, the
//! methods × seeds runs side by side ([`LearnBench`]), and their rows printed.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::job_flags::JobFlags;
use super::learn::{self, LearnBench};
use super::report::write_json;
use crate::domain::{JobConfig, JobKind, Method};
use crate::scene::Scene;
use crate::train::{self, NoProgress};

/// What `hausr bench learn` was asked.
pub struct LearnRun {
    pub scene: Arc<Scene>,
    /// Trained goals spread over the scene when `--goals` gives none, and unseen ones.
    pub trained: usize,
    pub unseen: usize,
    /// Training wall-clock budget per method, in minutes.
    pub minutes: f64,
    pub evaluations: u64,
    pub expected_frames: Option<u64>,
    pub methods: Vec<Method>,
    pub seeds: Vec<u64>,
    pub parallel: Option<usize>,
    pub pretrain_steps: Option<u64>,
    pub json_out: Option<PathBuf>,
    pub work_dir: PathBuf,
}

/// Runs `hausr bench learn` and prints its rows and summary.
pub fn run(args: &LearnRun, flags: &JobFlags) -> anyhow::Result<()> {
    let scene = &args.scene;
    let trained = if flags.goals.is_empty() {
        learn::spread_goals(scene, args.trained, &[])
    } else {
        flags.goals.to_vec()
    };
    let unseen = learn::spread_goals(scene, args.unseen, &trained);
    let mut config = flags.config(JobKind::Train)?;
    let pretrain_steps = flags.pretrain_steps(args.pretrain_steps)?;
    let expected_frames = args.expected_frames.unwrap_or(config.run.steps);
    // Unseen goals must stay unseen: never drawn as auxiliary goals either.
    for &goal in &unseen {
        if !config.goals.held_out_goals.contains(&goal) {
            config.goals.held_out_goals.push(goal);
        }
    }
    let eval_config = flags.evaluation(&config);
    println!(
        "preset {}; scene {} ({} states); trained goals {:?}; unseen goals {:?} (held out); {} min or {expected_frames} frames per method; resolution {}, {} agents, auxiliary goals {}",
        config.preset.map_or("none", |p| p.name()),
        scene.name(),
        scene.len(),
        trained,
        unseen,
        args.minutes,
        config.run.resolution,
        config.run.agents,
        config.goals.auxiliary_goals
    );
    std::fs::create_dir_all(&args.work_dir)?;
    let pretrained = args.work_dir.join("pretrain");
    pretrain_for_learn(scene, &trained, &config, pretrain_steps, &pretrained)?;
    let mut run_config = config.clone();
    run_config.run.steps = expected_frames;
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
    run_all(args, &bench, &pretrained)
}

/// Every method once per seed, `--parallel` at a time, from the shared pretraining; the rows
/// printed and written to `--json-out`.
fn run_all(args: &LearnRun, bench: &LearnBench, pretrained: &Path) -> anyhow::Result<()> {
    let seeds = if args.seeds.is_empty() {
        vec![bench.config.run.seed]
    } else {
        args.seeds.clone()
    };
    let runs: Vec<(Method, u64)> = args
        .methods
        .iter()
        .flat_map(|&m| seeds.iter().map(move |&s| (m, s)))
        .collect();
    let cores = crate::device::available_cores();
    let parallel = args
        .parallel
        .unwrap_or(cores / bench.config.cores().max(1))
        .max(1);
    println!(
        "{} runs ({} methods × {} seeds), {parallel} at a time on {cores} cores",
        runs.len(),
        args.methods.len(),
        seeds.len()
    );
    let started = std::time::Instant::now();
    let rows = bench.run_all(&runs, parallel, pretrained)?;
    println!(
        "all runs: {:.1} min of wall clock",
        started.elapsed().as_secs_f64() / 60.0
    );
    println!("{}", learn::header());
    for row in &rows {
        println!("{}", learn::format_row(row));
    }
    println!();
    print!("{}", learn::summary(&rows));
    write_json(args.json_out.as_deref(), &rows)
}

/// The pretraining every method and seed of `bench learn` starts from, timed.
fn pretrain_for_learn(
    scene: &Arc<Scene>,
    trained: &[usize],
    config: &JobConfig,
    steps: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let mut pretrain_config = config.clone();
    pretrain_config.run.steps = steps;
    train::pretrain(scene, trained, &pretrain_config, out, &mut NoProgress)?;
    println!(
        "pretraining: {:.1} min",
        started.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

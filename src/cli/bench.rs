//! `hausr bench learn|train`: benchmarks that print tables.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::bench::learn::{self, LearnBench};
use crate::bench::train_speed;
use crate::domain::{JobConfig, JobKind, Method};
use crate::scene::render;
use crate::scene::Scene;
use crate::train::{self, NoProgress};

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Learning in CPU-minutes: trained and unseen goals, HAUSR vs baseline vs random.
    Learn(LearnBenchArgs),
    /// Training frames/s on 1 and N cores against the compute bound, the exchange-free
    /// ceiling of N learners (and PyTorch's, with `--pytorch`).
    Train(TrainBenchArgs),
    /// /act latency and requests/s at 1, 8 and 64 clients beside the raw batched forward.
    Act(ActBenchArgs),
    /// /act with a planner checkpoint: clients walking episodes over real HTTP, beside the
    /// planner's step in the same process.
    ActPlanner(ActPlannerArgs),
    /// A checkpoint's policy in bf16 against f32 on every (state, goal) pair of a scene.
    Precision(super::bench_precision::PrecisionBenchArgs),
    /// Carrying what was learned into a new room: trained over K generated rooms, then a new
    /// one zero-shot, fine-tuned and from scratch, at marks in CPU-minutes.
    Transfer(TransferBenchArgs),
    /// A room walked with a simulated phone, built into a scene, learned there and walked on
    /// the room's exact grid, beside training on the exact grid; `--build-only` times builds.
    Capture(super::bench_capture::CaptureBenchArgs),
}

/// The rooms are `hausr scene generate --layout random` rooms: K seeds from `first_room_seed`
/// to train on, the next `--test-rooms` seeds the test rooms (the first of them the new room,
/// unless `--new-room` gives one),
/// the next `--validation-rooms` the validation rooms, the next `--pretrain-rooms` the rooms
/// only the pretraining sees: no room is in two sets. `--test-room-seed` pins the test and
/// validation rooms, so that runs with different K are measured on the same rooms.
#[derive(Args)]
pub struct TransferBenchArgs {
    /// Rooms to train on (K).
    #[arg(long, default_value_t = 4)]
    pub rooms: usize,
    /// Rooms never trained on where the house is measured zero-shot (mean and spread); the
    /// first is the new room the fine-tune and the from-scratch run learn.
    #[arg(long, default_value_t = 1)]
    pub test_rooms: usize,
    /// Rooms never trained on, apart from the test rooms, to choose configurations on.
    #[arg(long, default_value_t = 0)]
    pub validation_rooms: usize,
    /// Generated rooms whose views and moves the state representation is pretrained on besides
    /// the K rooms' (rendered at 160×120, which the 48 px frames do not resolve further).
    #[arg(long, default_value_t = 0)]
    pub pretrain_rooms: usize,
    /// Random-walk transitions collected for the pretraining (default: the preset's).
    #[arg(long)]
    pub pretrain_steps: Option<u64>,
    /// Frames of the training over the K rooms (default: the preset's budget scaled to
    /// `--house-minutes`); the minutes still stop it.
    #[arg(long)]
    pub house_frames: Option<u64>,
    /// Frame augmentation as SHIFT,BRIGHTNESS,CONTRAST: the config keys `augment_shift`,
    /// `augment_brightness` and `augment_contrast` of every training phase.
    #[arg(long, value_delimiter = ',')]
    pub augment: Vec<f64>,
    /// Leave out the fine-tune in the new room.
    #[arg(long)]
    pub skip_finetune: bool,
    #[arg(long, default_value_t = 0)]
    pub first_room_seed: u64,
    /// Seed of the first test room, the validation rooms following (default: just after the K
    /// rooms). The K rooms and the pretrain rooms then skip these seeds.
    #[arg(long)]
    pub test_room_seed: Option<u64>,
    /// The new room (zero-shot, fine-tune, from scratch) from a scene file (HDF5, .zip or
    /// .tar.gz: a Zhu et al. dump, a captured room) instead of the first test room.
    #[arg(long)]
    pub new_room: Option<PathBuf>,
    /// Free cells of each generated room, as MIN..MAX.
    #[arg(long, default_value = "30..60", value_parser = render::rooms::parse_free_cells)]
    pub cells: std::ops::RangeInclusive<usize>,
    /// Goals per room.
    #[arg(long, default_value_t = 5)]
    pub goals_per_room: usize,
    /// Held-out goals of the new room, never trained on.
    #[arg(long, default_value_t = 20)]
    pub held_out: usize,
    /// Training budget over the K rooms, in minutes.
    #[arg(long, default_value_t = 20.0)]
    pub house_minutes: f64,
    /// Training minutes at which the new room is evaluated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5,10")]
    pub marks: Vec<f64>,
    #[arg(long, value_delimiter = ',', default_value = "hausr,baseline")]
    pub methods: Vec<Method>,
    /// Write the rows as JSON here too.
    #[arg(long)]
    pub json_out: Option<PathBuf>,
    #[arg(long, default_value = "target/bench-transfer")]
    pub work_dir: PathBuf,
    /// Start from the K-room checkpoints an earlier run left (`<DIR>/<method>/house`, made with
    /// the same room flags) instead of training over the rooms again; their rows are not printed.
    #[arg(long)]
    pub house_from: Option<PathBuf>,
    /// Leave out the from-scratch run in the new room.
    #[arg(long)]
    pub skip_scratch: bool,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

/// The scene comes from `--scene FILE` or `--layout NAME` (default: the bathroom).
#[derive(Args)]
pub struct LearnBenchArgs {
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
    /// Frames a run is expected to reach within the budget (spaces the evaluations and
    /// anneals the learning rate; default: the preset's training budget, or `--steps`).
    #[arg(long)]
    pub expected_frames: Option<u64>,
    /// Methods to train (`hausr`, `baseline`), side by side.
    #[arg(long, value_delimiter = ',', default_value = "hausr,baseline")]
    pub methods: Vec<Method>,
    /// Training seeds, comma-separated: every method trains once per seed, from the one shared
    /// pretrained checkpoint (default: the config's seed).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Runs at once (default: the cores over each run's `threads`, at least one).
    #[arg(long)]
    pub parallel: Option<usize>,
    /// Random-policy transitions collected for pretraining (default: the preset's).
    #[arg(long)]
    pub pretrain_steps: Option<u64>,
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
    /// Updates to time (after one untimed warm-up update).
    #[arg(long, default_value_t = 8)]
    pub updates: u64,
    /// Core counts to measure in this run, comma-separated (default: `--set threads=N`'s N,
    /// or 1 and every core).
    #[arg(long, value_delimiter = ',')]
    pub cores: Vec<usize>,
    /// Also time `src/bench/python/train_step.py`, the same step in PyTorch, on as many
    /// threads (needs the project's `.venv`).
    #[arg(long)]
    pub pytorch: bool,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Learn(args) => run_learn(args),
        BenchCommand::Train(args) => run_train(args),
        BenchCommand::Act(args) => run_act(args),
        BenchCommand::ActPlanner(args) => run_act_planner(args),
        BenchCommand::Precision(args) => super::bench_precision::run(args),
        BenchCommand::Transfer(args) => run_transfer(args),
        BenchCommand::Capture(args) => super::bench_capture::run(args),
    }
}

/// The seeds of `bench transfer`'s rooms: the K trained rooms, the test rooms (at least one),
/// the validation rooms and the pretrain-only rooms, no seed in two sets. The test and
/// validation rooms are consecutive from `test_seed` (default: just after the K rooms); the K
/// rooms count up from `first` around them, the pretrain rooms after every other seed.
fn transfer_seeds(args: &TransferBenchArgs) -> [Vec<u64>; 4] {
    let first = args.first_room_seed;
    let test_seed = args.test_room_seed.unwrap_or(first + args.rooms as u64);
    let tests = args.test_rooms.max(1) as u64;
    let held = test_seed..test_seed + tests + args.validation_rooms as u64;
    let trained: Vec<u64> = (first..)
        .filter(|seed| !held.contains(seed))
        .take(args.rooms)
        .collect();
    let after = trained
        .iter()
        .copied()
        .chain(held.clone())
        .max()
        .map_or(first, |s| s + 1);
    [
        trained,
        (held.start..held.start + tests).collect(),
        (held.start + tests..held.end).collect(),
        (after..after + args.pretrain_rooms as u64).collect(),
    ]
}

/// `bench transfer`'s rooms (`transfer_seeds`), and the new room: the first test room, or the
/// scene of `--new-room`.
fn transfer_rooms(
    args: &TransferBenchArgs,
) -> anyhow::Result<([Vec<train::Room>; 4], train::Room)> {
    use crate::bench::transfer;
    let cells = args.cells.clone();
    let with_goals = |key: String, scene: Arc<Scene>| {
        let (goals, held_out) = transfer::room_goals(&scene, args.goals_per_room, args.held_out);
        train::Room {
            held_out_goals: held_out,
            ..train::Room::new(key, scene, goals)
        }
    };
    let rendered = |seed: u64, width: u32, height: u32| -> anyhow::Result<train::Room> {
        let options = render::RenderOptions {
            seed,
            width,
            height,
            ..Default::default()
        };
        let scene = Arc::new(render::generate_random(cells.clone(), &options)?);
        Ok(with_goals(format!("random-{seed}"), scene))
    };
    let [trained, tests, validation, pretrain] = transfer_seeds(args);
    let rooms = |seeds: Vec<u64>, width: u32, height: u32| {
        seeds
            .into_iter()
            .map(|seed| rendered(seed, width, height))
            .collect::<anyhow::Result<Vec<_>>>()
    };
    let sets = [
        rooms(trained, 400, 300)?,
        rooms(tests, 400, 300)?,
        rooms(validation, 400, 300)?,
        rooms(pretrain, 160, 120)?,
    ];
    let new_room = match &args.new_room {
        Some(path) => {
            let scene =
                Scene::load(path).with_context(|| format!("--new-room {}", path.display()))?;
            with_goals(scene.name().to_string(), Arc::new(scene))
        }
        None => sets[1][0].clone(),
    };
    Ok((sets, new_room))
}

/// `--augment SHIFT,BRIGHTNESS,CONTRAST` into the config's augmentation keys, checked.
fn with_augmentation(config: &mut JobConfig, augment: &[f64]) -> anyhow::Result<()> {
    match augment[..] {
        [] => {}
        [shift, brightness, contrast] => {
            if shift < 0.0 || shift.fract() != 0.0 {
                anyhow::bail!("--augment's shift is whole pixels, got {shift}");
            }
            config.aids.augment_shift = shift as u32;
            config.aids.augment_brightness = brightness;
            config.aids.augment_contrast = contrast;
            config.validate().map_err(anyhow::Error::msg)?;
        }
        _ => anyhow::bail!("--augment takes SHIFT,BRIGHTNESS,CONTRAST (three numbers)"),
    }
    Ok(())
}

fn run_transfer(args: TransferBenchArgs) -> anyhow::Result<()> {
    use crate::bench::transfer::{self, TransferBench};
    if args.learn.scene.is_some() || args.learn.layout.is_some() {
        anyhow::bail!("bench transfer renders its rooms; give a scene file as --new-room FILE");
    }
    let ([rooms, test_rooms, validation_rooms, pretrain_rooms], new_room) = transfer_rooms(&args)?;
    let mut config = args.learn.job_config(JobKind::Train, None)?;
    with_augmentation(&mut config, &args.augment)?;
    let pretrain_steps = match args.pretrain_steps {
        Some(steps) => steps,
        None => args.learn.job_config(JobKind::Pretrain, None)?.run.steps,
    };
    let mut eval_config = config.clone();
    // Evaluation episodes per goal: `--episodes`, else 100.
    eval_config.evaluation.episodes = args.learn.episodes.unwrap_or(100);
    eval_config.evaluation.greedy = false;
    let last_mark = args.marks.iter().copied().fold(0.0, f64::max);
    // A preset's training budget is its ~20 minutes' frames; runs here are sized to theirs.
    let frames_in = |minutes: f64| (config.run.steps as f64 * minutes / 20.0).max(1.0) as u64;
    println!(
        "preset {}; rooms {} ({} states), new room {} ({} states), {} goals each, {} held out in the new room; {} min over the rooms, marks {:?} min; {} test rooms, {} validation rooms, {} pretrain rooms ({} transitions)",
        config.preset.map_or("none", |p| p.name()),
        rooms.iter().map(|r| r.key.as_str()).collect::<Vec<_>>().join(", "),
        rooms.iter().map(|r| r.scene.len().to_string()).collect::<Vec<_>>().join("+"),
        new_room.key,
        new_room.scene.len(),
        args.goals_per_room,
        new_room.held_out_goals.len(),
        args.house_minutes,
        args.marks,
        test_rooms.len(),
        validation_rooms.len(),
        pretrain_rooms.len(),
        pretrain_steps,
    );
    let bench = TransferBench {
        // The rooms trained on keep no held-out goals: what is measured there is their goals.
        rooms: rooms
            .into_iter()
            .map(|r| train::Room {
                held_out_goals: Vec::new(),
                ..r
            })
            .collect(),
        new_room,
        test_rooms,
        validation_rooms,
        pretrain_rooms,
        config: config.clone(),
        eval_config,
        pretrain_steps,
        house_minutes: args.house_minutes,
        house_frames: args
            .house_frames
            .unwrap_or_else(|| frames_in(args.house_minutes)),
        marks: args.marks.clone(),
        room_frames: frames_in(last_mark),
        work_dir: args.work_dir.clone(),
        house_from: args.house_from.clone(),
        skip_scratch: args.skip_scratch,
        skip_finetune: args.skip_finetune,
        skip_house: false,
        read_in: None,
    };
    let mut rows = Vec::new();
    for &method in &args.methods {
        rows.extend(bench.run(method)?);
    }
    println!("{}", transfer::header());
    for row in &rows {
        println!("{}", transfer::format_row(row));
    }
    if let Some(path) = &args.json_out {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}

fn run_learn(args: LearnBenchArgs) -> anyhow::Result<()> {
    let scene = args.learn.load_scene_or(render::DEFAULT_LAYOUT)?;
    let trained = if args.learn.goals.is_empty() {
        learn::spread_goals(&scene, args.trained, &[])
    } else {
        args.learn.goals.clone()
    };
    let unseen = learn::spread_goals(&scene, args.unseen, &trained);
    let mut config = args.learn.job_config(JobKind::Train, None)?;
    let pretrain_steps = match args.pretrain_steps {
        Some(steps) => steps,
        None => args.learn.job_config(JobKind::Pretrain, None)?.run.steps,
    };
    let expected_frames = args.expected_frames.unwrap_or(config.run.steps);
    // Unseen goals must stay unseen: never drawn as auxiliary goals either.
    for &goal in &unseen {
        if !config.goals.held_out_goals.contains(&goal) {
            config.goals.held_out_goals.push(goal);
        }
    }
    let mut eval_config = config.clone();
    // Evaluation episodes per goal: `--episodes`, else 100.
    eval_config.evaluation.episodes = args.learn.episodes.unwrap_or(100);
    eval_config.evaluation.greedy = false;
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
    pretrain_for_learn(&scene, &trained, &config, pretrain_steps, &pretrained)?;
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
    let rows = bench.run_all(&runs, parallel, &pretrained)?;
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
    if let Some(path) = &args.json_out {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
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

fn run_train(args: TrainBenchArgs) -> anyhow::Result<()> {
    let scene = args.learn.load_scene_or(render::DEFAULT_LAYOUT)?;
    let goals = if args.learn.goals.is_empty() {
        learn::spread_goals(&scene, 5, &[])
    } else {
        args.learn.goals.clone()
    };
    let config = args.learn.job_config(JobKind::Train, None)?;
    let mut cores = args.cores.clone();
    if cores.is_empty() {
        let threads_given = args
            .learn
            .overrides
            .iter()
            .any(|o| o.starts_with("threads="));
        cores = match config.run.threads {
            Some(threads) if threads_given => vec![threads],
            _ => vec![1, crate::device::available_cores()],
        };
        cores.dedup();
    }
    let (update, run) = (&config.update, &config.run);
    println!(
        "config: resolution {}, {} agents, t_max {}, epochs {} × {} minibatches, net {:?}",
        run.resolution, run.agents, update.t_max, update.epochs, update.minibatches, config.net
    );
    let mut rows = Vec::new();
    let mut phase_rows = Vec::new();
    for &n in &cores {
        let mut config = config.clone();
        config.run.threads = Some(n);
        let speed = train_speed::measure(&scene, &goals, &config, args.updates)?;
        let bound = speed.frames_per_second_bound(update.epochs);
        println!("--- {} core(s), {} learner(s)", n, speed.cores);
        println!(
            "actor-critic forward+backward  {:>9.0} samples/s ({} one-thread loops at a learner's minibatch)",
            speed.bound_samples_per_second, speed.cores
        );
        println!(
            "actor-critic forward (acting)  {:>9.0} samples/s (a learner's agents)",
            speed.acting_samples_per_second
        );
        println!("compute bound for training     {bound:>9.0} frames/s");
        println!(
            "hausr training                 {:>9.0} frames/s  ({:.0} % of the bound) on {n} core(s)",
            speed.training_frames_per_second,
            100.0 * speed.training_frames_per_second / bound
        );
        println!(
            "goals per update               {:>9} per learner (trained and auxiliary; the bound embeds as many per minibatch)",
            speed.goals_per_update
        );
        if let Some(ceiling) = speed.ceiling_frames_per_second {
            println!(
                "ceiling, exchange free          {ceiling:>9.0} frames/s  ({n} × the slowest of {n} one-core jobs of {} agents at once)",
                run.agents.div_ceil(speed.cores)
            );
        }
        let pytorch = if args.pytorch {
            let frames = pytorch_frames_per_second(&config, n, speed.goals_per_update)?;
            println!("pytorch training step          {frames:>9.0} frames/s on {n} thread(s)");
            Some(frames)
        } else {
            None
        };
        phase_rows.push((n, speed.phases.clone()));
        let ceiling = speed.ceiling_frames_per_second;
        rows.push((n, speed.training_frames_per_second, ceiling, bound, pytorch));
    }
    let one = rows.iter().find(|row| row.0 == 1).map(|row| row.1);
    println!("\n| cores | hausr frames/s | × 1 core | ceiling × 1 core | bound frames/s | share of bound | PyTorch frames/s | × PyTorch |");
    println!("|---|---|---|---|---|---|---|---|");
    for (n, frames, ceiling, bound, pytorch) in rows {
        let cell = |v: Option<f64>, digits: usize| {
            v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
        };
        let per_one_core = |v: Option<f64>| cell(v.zip(one).map(|(v, one)| v / one), 2);
        println!(
            "| {n} | {frames:.0} | {} | {} | {bound:.0} | {:.0} % | {} | {} |",
            per_one_core(Some(frames)),
            per_one_core(ceiling),
            100.0 * frames / bound,
            cell(pytorch, 0),
            cell(pytorch.map(|p| frames / p), 2),
        );
    }
    print_phases(&phase_rows);
    Ok(())
}

/// Where a learner's time per update goes, per core count: what does not shrink with more
/// cores is what keeps them from scaling.
fn print_phases(rows: &[(usize, Vec<(String, f64)>)]) {
    let Some((_, first)) = rows.first() else {
        return;
    };
    let names: Vec<&str> = first
        .iter()
        .map(|(k, _)| k.trim_start_matches("ms_"))
        .collect();
    println!("\nms per update, each learner (the learners' mean):");
    println!("| cores | {} | total |", names.join(" | "));
    println!("|---|{}---|", "---|".repeat(names.len()));
    for (n, phases) in rows {
        let cells: Vec<String> = phases.iter().map(|(_, ms)| format!("{ms:.0}")).collect();
        let total: f64 = phases.iter().map(|(_, ms)| ms).sum();
        println!("| {n} | {} | {total:.0} |", cells.join(" | "));
    }
}

/// Runs `src/bench/python/train_step.py` on `threads` threads with the job's sizes; its frames/s.
fn pytorch_frames_per_second(
    config: &crate::domain::JobConfig,
    threads: usize,
    goals: usize,
) -> anyhow::Result<f64> {
    let (run, update, net) = (&config.run, &config.update, &config.net);
    let channels = net.channels.map(|c| c.to_string()).join(",");
    let output = std::process::Command::new(".venv/bin/python")
        .arg("src/bench/python/train_step.py")
        .args(["--resolution", &run.resolution.to_string()])
        .args(["--agents", &run.agents.to_string()])
        .args(["--t-max", &update.t_max.to_string()])
        .args(["--epochs", &update.epochs.to_string()])
        .args(["--minibatches", &update.minibatches.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--goals", &goals.max(1).to_string()])
        .args(["--channels", &channels])
        .args(["--feature-dim", &net.feature_dim.to_string()])
        .args(["--fusion-dim", &net.fusion_dim.to_string()])
        .args(["--hidden-dim", &net.hidden_dim.to_string()])
        .args(["--updates", "8"])
        .output()
        .map_err(|e| {
            anyhow::anyhow!("running .venv/bin/python src/bench/python/train_step.py: {e}")
        })?;
    let text = String::from_utf8_lossy(&output.stdout);
    text.lines()
        .find_map(|line| line.strip_prefix("pytorch training step:"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| {
            anyhow::anyhow!(
                "src/bench/python/train_step.py printed no frames/s: {}",
                String::from_utf8_lossy(&output.stderr)
            )
        })
}

#[derive(Args)]
pub struct ActBenchArgs {
    #[arg(long, default_value = "tiny")]
    pub layout: String,
    #[arg(long, default_value_t = crate::domain::DEFAULT_RESOLUTION)]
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
    pub device: crate::domain::DeviceChoice,
    /// auto (as `hausr serve`: bf16 where the CPU has native bfloat16), f32 or bf16.
    #[arg(long, default_value = "auto")]
    pub precision: crate::infer::PrecisionChoice,
    /// Tokio worker threads of the server and its clients, as `hausr serve --http-workers`
    /// (0: the cores the inference thread leaves, at least one).
    #[arg(long, default_value_t = 0)]
    pub http_workers: usize,
    /// Threads decoding the server's images, as `hausr serve --act-decode-threads` (0: one per
    /// core).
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

#[derive(Args)]
pub struct ActPlannerArgs {
    /// Free cells of the random room (four states each: 75 is 300 states).
    #[arg(long, default_value_t = 75)]
    pub cells: usize,
    #[arg(long, default_value_t = 3)]
    pub seed: u64,
    #[arg(long, default_value_t = crate::domain::DEFAULT_RESOLUTION)]
    pub resolution: u32,
    #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
    pub clients: Vec<usize>,
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn run_act_planner(args: ActPlannerArgs) -> anyhow::Result<()> {
    let report = crate::bench::act_planner::run(&crate::bench::act_planner::PlannerActConfig {
        cells: args.cells,
        seed: args.seed,
        resolution: args.resolution,
        clients: args.clients,
        seconds: args.seconds,
    })?;
    print!("{}", report.table());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        transfer: TransferBenchArgs,
    }

    fn seeds(flags: &str) -> [Vec<u64>; 4] {
        let argv = std::iter::once("transfer").chain(flags.split_whitespace());
        transfer_seeds(&Cli::parse_from(argv).transfer)
    }

    #[test]
    fn transfer_rooms_follow_one_another_by_default() {
        let [trained, tests, validation, pretrain] =
            seeds("--rooms 4 --test-rooms 8 --validation-rooms 2 --pretrain-rooms 3");
        assert_eq!(trained, vec![0, 1, 2, 3]);
        assert_eq!(tests, (4..12).collect::<Vec<_>>());
        assert_eq!(validation, vec![12, 13]);
        assert_eq!(pretrain, vec![14, 15, 16]);
    }

    #[test]
    fn a_pinned_test_seed_keeps_the_test_rooms_whatever_k_and_no_seed_is_in_two_sets() {
        let four = seeds("--rooms 4 --test-rooms 8 --validation-rooms 2 --test-room-seed 4");
        let [trained, tests, validation, pretrain] = seeds(
            "--rooms 16 --test-rooms 8 --validation-rooms 2 --test-room-seed 4 --pretrain-rooms 2",
        );
        assert_eq!((&tests, &validation), (&four[1], &four[2]));
        let expected: Vec<u64> = (0..4).chain(14..26).collect();
        assert_eq!(trained, expected);
        assert_eq!(pretrain, vec![26, 27]);
        let mut all: Vec<u64> = [trained, tests, validation, pretrain].concat();
        let count = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), count);
    }
}

//! `hausr bench capture`: the round trip from a walk-through capture to a robot on the exact
//! grid (see [`crate::bench::capture`]).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::bench::capture::{self, CaptureLayout};
use crate::bench::transfer::{self, TransferBench};
use crate::domain::{JobKind, Method};
use crate::scene::render;
use crate::train;

#[derive(Clone, Copy, ValueEnum)]
pub enum LayoutArg {
    Nerfstudio,
    Colmap,
    Odometry,
}

impl From<LayoutArg> for CaptureLayout {
    fn from(l: LayoutArg) -> CaptureLayout {
        match l {
            LayoutArg::Nerfstudio => CaptureLayout::Nerfstudio,
            LayoutArg::Colmap => CaptureLayout::Colmap,
            LayoutArg::Odometry => CaptureLayout::Odometry,
        }
    }
}

/// The room is `hausr scene generate --layout random --seed SEED`; the rooms of the house
/// checkpoint the fine-tune starts from are the seeds after `--first-house-seed`.
#[derive(Args)]
pub struct CaptureBenchArgs {
    /// The room's seed (10: 192 states); `--seed` is the training seed, as elsewhere.
    #[arg(long, default_value_t = 10)]
    pub room_seed: u64,
    #[arg(long, default_value = "30..60", value_parser = render::rooms::parse_free_cells)]
    pub cells: std::ops::RangeInclusive<usize>,
    /// The capture's layout (`--layout` is a scene layout, as elsewhere).
    #[arg(long, value_enum, default_value = "nerfstudio")]
    pub capture_layout: LayoutArg,
    /// Views of the exact room, of the walk's frames and of the captured scene.
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Degrees turned between a turn's frames.
    #[arg(long, default_value_t = 10.0)]
    pub yaw_step: f64,
    /// Only build: a row per layout, size (`--sizes`) and yaw step (`--yaw-steps`), no learning.
    #[arg(long)]
    pub build_only: bool,
    #[arg(long, value_delimiter = ',', default_value = "400x300,200x150")]
    pub sizes: Vec<String>,
    #[arg(long, value_delimiter = ',', default_value = "30,10")]
    pub yaw_steps: Vec<f64>,
    /// Goals trained on (`--goals` lists goal states, as elsewhere).
    #[arg(long, default_value_t = 5)]
    pub goal_count: usize,
    #[arg(long, default_value_t = 20)]
    pub unseen: usize,
    /// Each goal given as a turn of this many photos (1 to 4): its exact view, then the view
    /// after each right turn, as `POST /scenes/{id}/goals` takes a turn.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=4))]
    pub goal_photos: u8,
    /// Rooms of the house checkpoint.
    #[arg(long, default_value_t = 4)]
    pub house_rooms: usize,
    #[arg(long, default_value_t = 100)]
    pub first_house_seed: u64,
    #[arg(long, default_value_t = 12.0)]
    pub house_minutes: f64,
    /// Training minutes at which the fine-tune is read; the last is its budget.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5")]
    pub marks: Vec<f64>,
    /// Training minutes (pretraining counted) at which the runs from scratch are read; the
    /// last is their budget.
    #[arg(long, value_delimiter = ',', default_value = "3,6,12")]
    pub scratch_marks: Vec<f64>,
    #[arg(long, value_delimiter = ',', default_value = "hausr,baseline")]
    pub methods: Vec<Method>,
    /// Start from the house checkpoints an earlier run left (`<DIR>/capture/<method>/house`).
    #[arg(long)]
    pub house_from: Option<PathBuf>,
    /// Leave out the fine-tune: only the runs from scratch (without `--house-from`, no house
    /// is trained and they have no zero-shot row).
    #[arg(long)]
    pub skip_finetune: bool,
    /// Most views a captured state keeps (1: its best alone, as before scene format 3).
    #[arg(long, default_value_t = 4)]
    pub max_views: usize,
    /// Leave out the run trained on the exact grid.
    #[arg(long)]
    pub skip_exact: bool,
    #[arg(long, default_value = "target/bench-capture")]
    pub work_dir: PathBuf,
    #[arg(long)]
    pub json_out: Option<PathBuf>,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| anyhow::anyhow!("size {text:?}: expected WxH"))?;
    Ok((w.trim().parse()?, h.trim().parse()?))
}

pub fn run(args: CaptureBenchArgs) -> anyhow::Result<()> {
    if args.build_only {
        return build_table(&args);
    }
    let room = capture::capture_room(
        args.room_seed,
        args.cells.clone(),
        args.capture_layout.into(),
        (args.width, args.height),
        args.yaw_step,
        args.max_views,
    )?;
    println!("{}", capture::build_header());
    println!("{}", capture::format_build_row(&room.row));
    let config = args.learn.job_config(JobKind::Train, None)?;
    let goals = capture::match_goals(
        &room,
        args.goal_count,
        args.unseen,
        usize::from(args.goal_photos),
    );
    println!(
        "goals: exact {:?} (+ {} unseen) matched by image to captured {:?}; {} of {} matched to the state at the same cell and heading",
        goals.exact_trained,
        goals.exact_unseen.len(),
        goals.captured_trained,
        goals.correct,
        goals.exact_trained.len() + goals.exact_unseen.len()
    );
    if args.methods.contains(&Method::Planner) {
        planner_table(&args, &room, &goals, &config)?;
        if args.methods.iter().all(|m| !m.learns()) {
            return Ok(());
        }
    }
    let (captured, exact) = capture::rooms(&room, &goals);
    let house = if args.skip_finetune && args.house_from.is_none() {
        Vec::new()
    } else {
        house_rooms(&args)?
    };
    let pretrain_steps = args.learn.job_config(JobKind::Pretrain, None)?.run.steps;
    let mut eval_config = config.clone();
    eval_config.evaluation.episodes = args.learn.episodes.unwrap_or(100);
    eval_config.evaluation.greedy = false;
    let last = |marks: &[f64]| marks.iter().copied().fold(0.0, f64::max);
    let frames_in = |minutes: f64| (config.run.steps as f64 * minutes / 20.0).max(1.0) as u64;
    let finetune_dir = args.work_dir.join("capture-finetune");
    let house_from = args.house_from.as_ref().map(|d| d.join("capture-finetune"));
    let finetune = TransferBench {
        rooms: house,
        new_room: captured.clone(),
        test_rooms: Vec::new(),
        validation_rooms: Vec::new(),
        pretrain_rooms: Vec::new(),
        config: config.clone(),
        eval_config,
        pretrain_steps,
        house_minutes: args.house_minutes,
        house_frames: frames_in(args.house_minutes),
        marks: args.marks.clone(),
        room_frames: frames_in(last(&args.marks)),
        work_dir: finetune_dir.clone(),
        house_from: house_from.clone(),
        skip_scratch: true,
        skip_finetune: false,
        skip_house: false,
        read_in: Some(exact.clone()),
    };
    // The runs from scratch read the house only for their zero-shot row.
    let scratch = |new_room: train::Room, dir: &str, read_in: Option<train::Room>| TransferBench {
        new_room,
        marks: args.scratch_marks.clone(),
        room_frames: frames_in(last(&args.scratch_marks)),
        work_dir: args.work_dir.join(dir),
        house_from: Some(house_from.clone().unwrap_or(finetune_dir.clone())),
        skip_scratch: false,
        skip_finetune: true,
        // With no house to start from, the runs from scratch go without their zero-shot row.
        skip_house: args.skip_finetune && args.house_from.is_none(),
        read_in,
        ..finetune.clone()
    };
    let mut runs = vec![(
        "capture",
        scratch(captured, "capture-scratch", Some(exact.clone())),
    )];
    if !args.skip_exact {
        runs.push(("exact", scratch(exact, "exact-scratch", None)));
    }
    if !args.skip_finetune {
        runs.insert(0, ("capture", finetune.clone()));
    }
    run_benches(&args, &runs, &room.row)
}

/// The planner's rows, printed and written beside `--json-out` as `.planner.json`.
fn planner_table(
    args: &CaptureBenchArgs,
    room: &capture::CapturedRoom,
    goals: &capture::MatchedGoals,
    config: &crate::domain::JobConfig,
) -> anyhow::Result<()> {
    let rows = crate::bench::planner::planner_rows(room, goals, config)?;
    println!("{}", crate::bench::planner::header());
    for row in &rows {
        println!("{}", crate::bench::planner::format_row(row));
    }
    if let Some(path) = &args.json_out {
        let path = path.with_extension("planner.json");
        std::fs::write(&path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}

/// Every bench for every method: the rows read on the exact grid printed, and written with the
/// build's row to `--json-out`.
fn run_benches(
    args: &CaptureBenchArgs,
    runs: &[(&str, TransferBench)],
    build: &capture::BuildRow,
) -> anyhow::Result<()> {
    let mut rows = Vec::new();
    for &method in args.methods.iter().filter(|m| m.learns()) {
        for (trained_on, bench) in runs {
            for mut row in bench.run(method)? {
                row.phase = format!("{trained_on}: {}", row.phase);
                rows.push(row);
            }
        }
    }
    println!("read on the exact grid:");
    println!("{}", transfer::header());
    for row in &rows {
        println!("{}", transfer::format_row(row));
    }
    if let Some(path) = &args.json_out {
        let out = serde_json::json!({ "build": build, "rows": rows });
        std::fs::write(path, serde_json::to_string_pretty(&out)?)?;
    }
    Ok(())
}

/// The generated rooms the fine-tuned runs first train over.
fn house_rooms(args: &CaptureBenchArgs) -> anyhow::Result<Vec<train::Room>> {
    (0..args.house_rooms as u64)
        .map(|k| {
            let seed = args.first_house_seed + k;
            let options = render::RenderOptions {
                seed,
                width: args.width,
                height: args.height,
                ..Default::default()
            };
            let scene = std::sync::Arc::new(render::generate_random(args.cells.clone(), &options)?);
            let (goals, _) = transfer::room_goals(&scene, args.goal_count, 0);
            Ok(train::Room::new(format!("random-{seed}"), scene, goals))
        })
        .collect()
}

fn build_table(args: &CaptureBenchArgs) -> anyhow::Result<()> {
    println!("{}", capture::build_header());
    let mut rows = Vec::new();
    for size in &args.sizes {
        let size = parse_size(size)?;
        for &step in &args.yaw_steps {
            for layout in [
                CaptureLayout::Nerfstudio,
                CaptureLayout::Colmap,
                CaptureLayout::Odometry,
            ] {
                let room = capture::capture_room(
                    args.room_seed,
                    args.cells.clone(),
                    layout,
                    size,
                    step,
                    args.max_views,
                )?;
                println!("{}", capture::format_build_row(&room.row));
                rows.push(room.row);
            }
        }
    }
    if let Some(path) = &args.json_out {
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}

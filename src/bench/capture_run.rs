//! `hausr bench capture` from its flags to its tables: the room captured and built (or, with
//! `build_only`, a build per layout, size and yaw step), its goals matched by image, the
//! planner's rows, and every learning method fine-tuned into the captured room and trained
//! there and on the exact grid from scratch, read on the exact grid ([`capture`] measures).

use std::path::PathBuf;

use super::capture::{self, CaptureLayout};
use super::job_flags::JobFlags;
use super::planner;
use super::transfer::{self, TransferBench};
use crate::domain::{JobConfig, JobKind, Method};
use crate::scene::render;
use crate::train;

/// What `hausr bench capture` was asked.
pub struct CaptureRun {
    /// The room's seed (`hausr scene generate --layout random --seed SEED`).
    pub room_seed: u64,
    pub cells: std::ops::RangeInclusive<usize>,
    pub capture_layout: CaptureLayout,
    /// Views of the exact room, of the walk's frames and of the captured scene.
    pub width: u32,
    pub height: u32,
    /// Degrees turned between a turn's frames.
    pub yaw_step: f64,
    /// Only build: a row per layout, size (`sizes`, as `WxH`) and yaw step (`yaw_steps`).
    pub build_only: bool,
    pub sizes: Vec<String>,
    pub yaw_steps: Vec<f64>,
    /// Goals trained on, and unseen ones.
    pub goal_count: usize,
    pub unseen: usize,
    /// Each goal given as a turn of this many photos (1 to 4).
    pub goal_photos: u8,
    /// Rooms of the house checkpoint, the seeds from `first_house_seed`.
    pub house_rooms: usize,
    pub first_house_seed: u64,
    pub house_minutes: f64,
    /// Training minutes at which the fine-tune is read; the last is its budget.
    pub marks: Vec<f64>,
    /// Training minutes (pretraining counted) at which the runs from scratch are read.
    pub scratch_marks: Vec<f64>,
    pub methods: Vec<Method>,
    /// The house checkpoints an earlier run left (`<DIR>/capture/<method>/house`).
    pub house_from: Option<PathBuf>,
    pub skip_finetune: bool,
    /// Most views a captured state keeps.
    pub max_views: usize,
    pub skip_exact: bool,
    pub work_dir: PathBuf,
    pub json_out: Option<PathBuf>,
    /// A capture made elsewhere and its room's exact grid, in place of the rendered room.
    pub walk: Option<(PathBuf, PathBuf)>,
}

/// `WxH` of `--sizes`.
fn parse_size(text: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = text
        .split_once('x')
        .ok_or_else(|| anyhow::anyhow!("size {text:?}: expected WxH"))?;
    Ok((w.trim().parse()?, h.trim().parse()?))
}

/// Runs `hausr bench capture` (or, with `build_only`, its table of builds) and prints it.
pub fn run(args: &CaptureRun, flags: &JobFlags) -> anyhow::Result<()> {
    if args.build_only && args.walk.is_none() {
        return build_table(args);
    }
    let room = captured_room(args)?;
    println!("{}", capture::build_header());
    println!("{}", capture::format_build_row(&room.row));
    if args.build_only {
        return Ok(());
    }
    let config = flags.config(JobKind::Train)?;
    let goals = capture::match_goals(
        &room,
        args.goal_count,
        args.unseen,
        usize::from(args.goal_photos),
    );
    print_goals(&room, &goals, &config);
    if args.methods.contains(&Method::Planner) {
        planner_table(args, &room, &goals, &config)?;
        if args.methods.iter().all(|m| !m.learns()) {
            return Ok(());
        }
    }
    let (captured, exact) = capture::rooms(&room, &goals);
    let house = if args.skip_finetune && args.house_from.is_none() {
        Vec::new()
    } else {
        house_rooms(args)?
    };
    let pretrain_steps = flags.config(JobKind::Pretrain)?.run.steps;
    let eval_config = flags.evaluation(&config);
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
    run_benches(args, &runs, &room.row)
}

/// The room the walk captured (`--walk`), or a rendered room and its simulated walk.
fn captured_room(args: &CaptureRun) -> anyhow::Result<capture::CapturedRoom> {
    match &args.walk {
        Some((walk, exact)) => capture::load_room(walk, exact, args.max_views),
        None => capture::capture_room(
            args.room_seed,
            args.cells.clone(),
            args.capture_layout,
            (args.width, args.height),
            args.yaw_step,
            args.max_views,
        ),
    }
}

/// The goals' line (exact states, the captured states their photos matched) and the arrival
/// calibration a job on the capture fits, read over the exact grid's (state, goal) pairs.
fn print_goals(room: &capture::CapturedRoom, goals: &capture::MatchedGoals, config: &JobConfig) {
    println!(
        "goals: exact {:?} (+ {} unseen) matched by image to captured {:?}; {} of {} matched to the state at the same cell and heading",
        goals.exact_trained,
        goals.exact_unseen.len(),
        goals.captured_trained,
        goals.correct,
        goals.exact_trained.len() + goals.exact_unseen.len()
    );
    let (resolution, preprocessing) = (config.run.resolution, config.run.preprocessing);
    if let Some(a) = capture::arrival_on_exact(room, goals, resolution, preprocessing) {
        println!(
            "arrived fitted on the capture (preprocessing {preprocessing}, {resolution} px): max distance {:.2}, precision {:.3} / recall {:.3} on its pairs; over the exact grid's (state, goal) pairs precision {:.3} / recall {:.3}",
            a.max_distance,
            a.fitted_precision.unwrap_or(f64::NAN),
            a.fitted_recall.unwrap_or(f64::NAN),
            a.pair_precision,
            a.pair_recall
        );
    }
}

/// The planner's rows, printed and written beside `--json-out` as `.planner.json`.
fn planner_table(
    args: &CaptureRun,
    room: &capture::CapturedRoom,
    goals: &capture::MatchedGoals,
    config: &JobConfig,
) -> anyhow::Result<()> {
    let rows = planner::planner_rows(room, goals, config)?;
    println!("{}", planner::header());
    for row in &rows {
        println!("{}", planner::format_row(row));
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
    args: &CaptureRun,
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
fn house_rooms(args: &CaptureRun) -> anyhow::Result<Vec<train::Room>> {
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

/// A row per layout, size and yaw step: the builds alone, no learning.
fn build_table(args: &CaptureRun) -> anyhow::Result<()> {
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

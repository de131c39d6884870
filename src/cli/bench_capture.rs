//! `hausr bench capture`'s flags: the round trip from a walk-through capture to a robot on the
//! exact grid ([`crate::bench::capture_run`] runs it).

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::bench::capture::CaptureLayout;
use crate::bench::capture_run::{self, CaptureRun};
use crate::domain::Method;
use crate::scene::render;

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
    /// A capture folder made elsewhere (`scripts/miniworld_capture.py --out`), in place of the
    /// rendered room; `--exact` is its room's exact grid, a scene of the same camera.
    #[arg(long, requires = "exact")]
    pub walk: Option<PathBuf>,
    #[arg(long, requires = "walk")]
    pub exact: Option<PathBuf>,
    #[command(flatten)]
    pub learn: super::learn::LearnArgs,
}

pub fn run(args: CaptureBenchArgs) -> anyhow::Result<()> {
    let run = CaptureRun {
        room_seed: args.room_seed,
        cells: args.cells,
        capture_layout: args.capture_layout.into(),
        width: args.width,
        height: args.height,
        yaw_step: args.yaw_step,
        build_only: args.build_only,
        sizes: args.sizes,
        yaw_steps: args.yaw_steps,
        goal_count: args.goal_count,
        unseen: args.unseen,
        goal_photos: args.goal_photos,
        house_rooms: args.house_rooms,
        first_house_seed: args.first_house_seed,
        house_minutes: args.house_minutes,
        marks: args.marks,
        scratch_marks: args.scratch_marks,
        methods: args.methods,
        house_from: args.house_from,
        skip_finetune: args.skip_finetune,
        max_views: args.max_views,
        skip_exact: args.skip_exact,
        work_dir: args.work_dir,
        json_out: args.json_out,
        walk: args.walk.zip(args.exact),
    };
    args.learn
        .with_job_flags(|flags| capture_run::run(&run, flags))
}

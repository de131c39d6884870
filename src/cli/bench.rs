//! `hausr bench …`: the benchmarks' flags, and a dispatch to [`crate::bench`], which runs
//! them and prints their tables.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::bench::learn_run::{self, LearnRun};
use crate::bench::train_table::{self, TrainRun};
use crate::bench::transfer_rooms::TransferRooms;
use crate::bench::transfer_run::{self, TransferRun};
use crate::bench::{act, act_encoder, act_planner, report};
use crate::domain::Method;
use crate::scene::render;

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
    /// /act with a checkpoint behind the pretrained encoder: episodes of never-seen frames
    /// over real HTTP, beside the tower's checkpoint and the encoder's own forward.
    ActEncoder(ActEncoderArgs),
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
        BenchCommand::ActEncoder(args) => run_act_encoder(args),
        BenchCommand::Precision(args) => super::bench_precision::run(args),
        BenchCommand::Transfer(args) => run_transfer(args),
        BenchCommand::Capture(args) => super::bench_capture::run(args),
    }
}

fn run_learn(args: LearnBenchArgs) -> anyhow::Result<()> {
    let run = LearnRun {
        scene: args.learn.load_scene_or(render::DEFAULT_LAYOUT)?,
        trained: args.trained,
        unseen: args.unseen,
        minutes: args.minutes,
        evaluations: args.evaluations,
        expected_frames: args.expected_frames,
        methods: args.methods,
        seeds: args.seeds,
        parallel: args.parallel,
        pretrain_steps: args.pretrain_steps,
        json_out: args.json_out,
        work_dir: args.work_dir,
    };
    args.learn
        .with_job_flags(|flags| learn_run::run(&run, flags))
}

fn run_train(args: TrainBenchArgs) -> anyhow::Result<()> {
    let run = TrainRun {
        scene: args.learn.load_scene_or(render::DEFAULT_LAYOUT)?,
        updates: args.updates,
        cores: args.cores,
        threads_set: args
            .learn
            .overrides
            .iter()
            .any(|o| o.starts_with("threads=")),
        pytorch: args.pytorch,
    };
    args.learn
        .with_job_flags(|flags| train_table::run(&run, flags))
}

/// The room flags of `bench transfer`.
fn transfer_rooms(args: &TransferBenchArgs) -> TransferRooms {
    TransferRooms {
        rooms: args.rooms,
        test_rooms: args.test_rooms,
        validation_rooms: args.validation_rooms,
        pretrain_rooms: args.pretrain_rooms,
        first_room_seed: args.first_room_seed,
        test_room_seed: args.test_room_seed,
        new_room: args.new_room.clone(),
        cells: args.cells.clone(),
        goals_per_room: args.goals_per_room,
        held_out: args.held_out,
    }
}

fn run_transfer(args: TransferBenchArgs) -> anyhow::Result<()> {
    if args.learn.scene.is_some() || args.learn.layout.is_some() {
        anyhow::bail!("bench transfer renders its rooms; give a scene file as --new-room FILE");
    }
    let run = TransferRun {
        rooms: transfer_rooms(&args),
        pretrain_steps: args.pretrain_steps,
        house_frames: args.house_frames,
        augment: args.augment,
        skip_finetune: args.skip_finetune,
        house_minutes: args.house_minutes,
        marks: args.marks,
        methods: args.methods,
        json_out: args.json_out,
        work_dir: args.work_dir,
        house_from: args.house_from,
        skip_scratch: args.skip_scratch,
    };
    args.learn
        .with_job_flags(|flags| transfer_run::run(&run, flags))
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
    /// How the served network joins state and goal (`net.fusion`): early fusion caches no goal
    /// embedding, so its every forward runs the tower on the goal too.
    #[arg(long, default_value = "concat", value_parser = parse_fusion)]
    pub fusion: crate::domain::Fusion,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn parse_fusion(text: &str) -> Result<crate::domain::Fusion, String> {
    serde_json::from_value(serde_json::Value::from(text))
        .map_err(|_| format!("'{text}' is not a fusion: concat, interaction or early"))
}

fn run_act(args: ActBenchArgs) -> anyhow::Result<()> {
    let config = act::ActBenchConfig {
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
        fusion: args.fusion,
    };
    let report = act::run(&config)?;
    report::print(&report.table(), &report, args.json.as_deref())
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
    let report = act_planner::run(&act_planner::PlannerActConfig {
        cells: args.cells,
        seed: args.seed,
        resolution: args.resolution,
        clients: args.clients,
        seconds: args.seconds,
    })?;
    report::print(&report.table(), &report, args.json.as_deref())
}

#[derive(Args)]
pub struct ActEncoderArgs {
    #[arg(long, value_delimiter = ',', default_value = "1,8,64")]
    pub clients: Vec<usize>,
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// The served policy's precision, as `hausr serve --act-precision` (the encoder runs in f32).
    #[arg(long, default_value = "auto")]
    pub precision: crate::infer::PrecisionChoice,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn run_act_encoder(args: ActEncoderArgs) -> anyhow::Result<()> {
    let report = act_encoder::run(&act_encoder::EncoderActConfig {
        clients: args.clients,
        seconds: args.seconds,
        precision: args.precision,
    })?;
    report::print(&report.table(), &report, args.json.as_deref())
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
        transfer_rooms(&Cli::parse_from(argv).transfer).seeds()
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

//! `hausr bench transfer` from its flags to its table: the rooms ([`TransferRooms`]), the
//! configs with `--augment`, the runs of every method ([`TransferBench`]) and their rows printed.

use std::path::PathBuf;

use super::job_flags::JobFlags;
use super::report::write_json;
use super::transfer::{self, TransferBench};
use super::transfer_rooms::TransferRooms;
use crate::domain::{JobConfig, JobKind, Method};
use crate::train;

/// What `hausr bench transfer` was asked, beside its rooms.
pub struct TransferRun {
    pub rooms: TransferRooms,
    pub pretrain_steps: Option<u64>,
    /// Frames of the training over the K rooms (default: scaled to `house_minutes`).
    pub house_frames: Option<u64>,
    /// Frame augmentation as SHIFT,BRIGHTNESS,CONTRAST (empty: none).
    pub augment: Vec<f64>,
    pub skip_finetune: bool,
    pub house_minutes: f64,
    /// Training minutes at which the new room is evaluated.
    pub marks: Vec<f64>,
    pub methods: Vec<Method>,
    pub json_out: Option<PathBuf>,
    pub work_dir: PathBuf,
    pub house_from: Option<PathBuf>,
    pub skip_scratch: bool,
}

/// Runs `hausr bench transfer` and prints its rows.
pub fn run(args: &TransferRun, flags: &JobFlags) -> anyhow::Result<()> {
    let ([rooms, test_rooms, validation_rooms, pretrain_rooms], new_room) = args.rooms.build()?;
    let mut config = flags.config(JobKind::Train)?;
    with_augmentation(&mut config, &args.augment)?;
    let pretrain_steps = flags.pretrain_steps(args.pretrain_steps)?;
    let eval_config = flags.evaluation(&config);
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
        args.rooms.goals_per_room,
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
    write_json(args.json_out.as_deref(), &rows)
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

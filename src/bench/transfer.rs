//! `hausr bench transfer`: does what was learned in some rooms carry into a new one? For each
//! method: pretrain and train over K generated rooms; evaluate in a room never trained on
//! (zero-shot, through the scene-independent branch); fine-tune into it and evaluate at marks
//! in training minutes (the adaptation pass counted); train the same room from scratch
//! (pretrain counted) and evaluate at the same marks; and measure the old rooms before and
//! after the fine-tune. A random walk's figures on the same starts stand beside every row.
//! With several test rooms (the new room the first of them) and validation rooms, the house is
//! also evaluated zero-shot in each, and a row gives their mean and spread; with pretrain
//! rooms, the state representation is pretrained over them as well as over the K rooms.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::learn::spread_goals;
use crate::domain::{JobConfig, Method, ProgressReport};
use crate::scene::Scene;
use crate::train::EvaluationSummary;
use crate::train::{self, EvaluationReport, Progress, Room};

/// One row of the transfer table.
#[derive(Debug, Clone, Serialize)]
pub struct TransferRow {
    pub method: String,
    /// `zero-shot`, `finetune`, `scratch`, `old rooms before` or `old rooms after`.
    pub phase: String,
    pub minutes: f64,
    pub frames: u64,
    pub trained_success: f64,
    pub trained_spl: f64,
    pub unseen_success: f64,
    pub unseen_spl: f64,
    pub random_trained_spl: f64,
    pub random_unseen_spl: f64,
    /// Rooms the figures are the mean over (1 but for the zero-shot rows of a room set).
    pub rooms: usize,
    /// Standard deviation over those rooms of the goals' and the held-out goals' SPL.
    pub trained_spl_spread: f64,
    pub unseen_spl_spread: f64,
    /// The trained goals under the robot's protocol (a row read in one room).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotFigures>,
}

/// Trained goals' episodes stopped at the first `arrived`, as a robot stops: the share that
/// stopped at the goal, and `arrived`'s precision and recall over the states visited.
#[derive(Debug, Clone, Serialize)]
pub struct RobotFigures {
    pub success: f64,
    pub arrival_precision: Option<f64>,
    pub arrival_recall: Option<f64>,
    /// `arrived` over the room's (state, goal) pairs, each state's view against the goal's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_precision: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_recall: Option<f64>,
}

impl RobotFigures {
    fn of(summary: &EvaluationSummary) -> Option<RobotFigures> {
        Some(RobotFigures {
            success: summary.stopped_success_rate?,
            arrival_precision: summary.arrival_precision,
            arrival_recall: summary.arrival_recall,
            pair_precision: summary.pair_precision,
            pair_recall: summary.pair_recall,
        })
    }
}

#[derive(Clone)]
pub struct TransferBench {
    /// The rooms trained on, each with its goals.
    pub rooms: Vec<Room>,
    /// The new room: its goals to fine-tune on and its held-out goals.
    pub new_room: Room,
    /// Rooms never trained on where the house is measured zero-shot, the new room first
    /// unless it came from a file (empty: the new room alone).
    pub test_rooms: Vec<Room>,
    /// Rooms never trained on where configurations are compared, apart from the test rooms.
    pub validation_rooms: Vec<Room>,
    /// Rooms whose views and moves only the pretraining sees, besides the K rooms'.
    pub pretrain_rooms: Vec<Room>,
    pub config: JobConfig,
    pub eval_config: JobConfig,
    pub pretrain_steps: u64,
    /// Training budget over the K rooms, in minutes.
    pub house_minutes: f64,
    /// Frames the house training is expected to reach (spaces checkpoints, anneals).
    pub house_frames: u64,
    /// Minutes at which the fine-tune and the from-scratch run are evaluated.
    pub marks: Vec<f64>,
    /// Frames a run in the new room is expected to reach by the last mark.
    pub room_frames: u64,
    pub work_dir: PathBuf,
    /// A work directory whose `<method>/house` checkpoints the run starts from, instead of
    /// training over the rooms.
    pub house_from: Option<PathBuf>,
    pub skip_scratch: bool,
    pub skip_finetune: bool,
    /// No house at all: neither trained nor read, so no zero-shot rows and no fine-tune.
    pub skip_house: bool,
    /// Where the new room's figures are read, when not in the room trained on: the exact
    /// grid of a room whose training scene was built from a capture (the same cells and
    /// headings, so the same state numbers matter only through `goals`).
    pub read_in: Option<Room>,
}

impl TransferBench {
    /// Runs every phase for one method and returns its rows.
    pub fn run(&self, method: Method) -> anyhow::Result<Vec<TransferRow>> {
        let name = format!("{method:?}").to_lowercase();
        let dir = self.work_dir.join(&name);
        let mut rows = Vec::new();
        let mut pretrain_config = self.config.clone();
        pretrain_config.run.steps = self.pretrain_steps;
        let house = match (&self.house_from, self.skip_house) {
            (_, true) => {
                let _ = std::fs::remove_dir_all(&dir);
                None
            }
            (Some(from), false) => {
                for phase in ["finetune", "scratch-pretrain", "scratch"] {
                    let _ = std::fs::remove_dir_all(dir.join(phase));
                }
                Some(self.trained_house(&from.join(&name).join("house"))?)
            }
            (None, false) => {
                let _ = std::fs::remove_dir_all(&dir);
                let house = dir.join("house");
                rows.push(self.train_house(method, &name, &dir, &pretrain_config)?);
                Some(house)
            }
        };

        // 2. The new room, zero-shot, then fine-tuned.
        if let Some(house) = &house {
            let zero = self.evaluate_new(house)?;
            rows.push(row(&name, "zero-shot", 0.0, 0, &zero));
            for (phase, set) in [
                ("zero-shot test", &self.test_rooms),
                ("zero-shot valid", &self.validation_rooms),
            ] {
                if set.len() > 1 || (phase == "zero-shot valid" && !set.is_empty()) {
                    rows.push(self.zero_shot_rooms(&name, phase, set, house)?);
                }
            }
            if !self.skip_finetune {
                self.finetune(method, &name, &dir, house, &mut rows)?;
            }
        }
        if self.skip_scratch {
            return Ok(rows);
        }
        self.scratch(method, &name, &dir, &pretrain_config, &mut rows)?;
        Ok(rows)
    }

    /// Phase 2: fine-tuned from the house into the new room, evaluated at the marks; the old
    /// rooms after.
    fn finetune(
        &self,
        method: Method,
        name: &str,
        dir: &Path,
        house: &Path,
        rows: &mut Vec<TransferRow>,
    ) -> anyhow::Result<()> {
        let finetuned = dir.join("finetune");
        let config = self.room_config();
        let mut sink = Budget::new(self.last_mark(), &self.marks, Duration::ZERO);
        let finetune = train::train_rooms(
            std::slice::from_ref(&self.new_room),
            &self.rooms,
            method,
            &config,
            Some(house),
            &finetuned,
            &mut sink.with(self, name, "finetune"),
        );
        run_budgeted(finetune, &finetuned, &mut sink)?;
        sink.finish(self, name, "finetune", &finetuned);
        rows.append(&mut sink.rows);
        rows.push(self.old_rooms(name, "old rooms after", &finetuned, &sink)?);
        Ok(())
    }

    /// Phase 3: the new room from scratch, pretrain (counted) and train, evaluated at the marks.
    fn scratch(
        &self,
        method: Method,
        name: &str,
        dir: &Path,
        pretrain_config: &JobConfig,
        rows: &mut Vec<TransferRow>,
    ) -> anyhow::Result<()> {
        let started = Instant::now();
        let scratch_pretrain = dir.join("scratch-pretrain");
        train::pretrain_rooms(
            std::slice::from_ref(&self.new_room),
            pretrain_config,
            &scratch_pretrain,
            &mut train::NoProgress,
        )?;
        let scratch = dir.join("scratch");
        let mut sink = Budget::new(self.last_mark(), &self.marks, started.elapsed());
        let trained = train::train_rooms(
            std::slice::from_ref(&self.new_room),
            &[],
            method,
            &self.room_config(),
            Some(&scratch_pretrain),
            &scratch,
            &mut sink.with(self, name, "scratch"),
        );
        run_budgeted(trained, &scratch, &mut sink)?;
        sink.finish(self, name, "scratch", &scratch);
        rows.append(&mut sink.rows);
        Ok(())
    }

    /// A run in the new room: its frames, a checkpoint every fortieth of them (the marks are
    /// read at the first checkpoint past each).
    fn room_config(&self) -> JobConfig {
        let mut config = self.config.clone();
        config.run.steps = self.room_frames;
        config.run.checkpoint_every = (self.room_frames / 40).max(1);
        config
    }

    /// 1. The K rooms: pretrain, then train for the budget; the row of their trained goals.
    fn train_house(
        &self,
        method: Method,
        name: &str,
        dir: &Path,
        pretrain_config: &JobConfig,
    ) -> anyhow::Result<TransferRow> {
        let started = Instant::now();
        let mut pretrain_rooms = self.rooms.clone();
        pretrain_rooms.extend(self.pretrain_rooms.iter().cloned());
        if !self.pretrain_rooms.is_empty() {
            let states: usize = pretrain_rooms.iter().map(|r| r.scene.len()).sum();
            eprintln!(
                "{name}: pretraining over {} rooms ({states} states)",
                pretrain_rooms.len()
            );
        }
        train::pretrain_rooms(
            &pretrain_rooms,
            pretrain_config,
            &dir.join("house-pretrain"),
            &mut train::NoProgress,
        )?;
        let mut house_config = self.config.clone();
        house_config.run.steps = self.house_frames;
        house_config.run.checkpoint_every = self.house_frames;
        let house = dir.join("house");
        let mut sink = Budget::new(self.house_minutes, &[], started.elapsed());
        run_budgeted(
            train::train_rooms(
                &self.rooms,
                &[],
                method,
                &house_config,
                Some(&dir.join("house-pretrain")),
                &house,
                &mut sink,
            ),
            &house,
            &mut sink,
        )?;
        eprintln!(
            "{name}: {} rooms trained, {} frames in {:.1} min",
            self.rooms.len(),
            sink.frames,
            sink.minutes()
        );
        self.old_rooms(name, "old rooms before", &house, &sink)
    }

    /// The K-room checkpoint of an earlier run, checked against the rooms.
    fn trained_house(&self, house: &Path) -> anyhow::Result<PathBuf> {
        let checkpoint = train::checkpoint::Checkpoint::open(house)?;
        let keys: Vec<&str> = checkpoint
            .meta
            .scenes
            .iter()
            .map(|r| r.key.as_str())
            .collect();
        let wanted: Vec<&str> = self.rooms.iter().map(|r| r.key.as_str()).collect();
        // A house stopped by its budget is a finished house here.
        if keys != wanted {
            anyhow::bail!(
                "{} is not a checkpoint of rooms {wanted:?} (it has {keys:?})",
                house.display()
            );
        }
        Ok(house.to_path_buf())
    }

    fn last_mark(&self) -> f64 {
        self.marks.iter().copied().fold(0.0, f64::max)
    }

    /// The new room's goals and held-out goals, evaluated with `checkpoint` in that room.
    fn evaluate_new(&self, checkpoint: &Path) -> anyhow::Result<EvaluationReport> {
        match &self.read_in {
            // Through the new room's branch, in the room its figures are read in.
            Some(room) => {
                let mut goals = room.goals.clone();
                goals.extend(&room.held_out_goals);
                let report = train::evaluate_as(
                    &self.new_room.key,
                    &room.scene,
                    &goals,
                    &room.goals,
                    checkpoint,
                    &self.eval_config,
                    &mut train::NoProgress,
                )?;
                for g in report.goals.iter().filter(|g| g.trained) {
                    eprintln!(
                        "  goal {} read in {}: success {:.3}, SPL {:.3}, robot's protocol {}",
                        g.goal,
                        room.key,
                        g.success_rate,
                        g.spl,
                        g.stopped_success_rate
                            .map_or("-".to_string(), |s| format!("{s:.3}"))
                    );
                }
                Ok(split_by(report, room))
            }
            None => self.evaluate_room(&self.new_room, checkpoint),
        }
    }

    /// `room`'s goals and held-out goals, evaluated with `checkpoint` through its branch for
    /// the room (the scene-independent one for a room it never saw).
    fn evaluate_room(&self, room: &Room, checkpoint: &Path) -> anyhow::Result<EvaluationReport> {
        let mut goals = room.goals.clone();
        goals.extend(&room.held_out_goals);
        let report = train::evaluate_in(
            Some(&room.key),
            &room.scene,
            &goals,
            checkpoint,
            &self.eval_config,
            &mut train::NoProgress,
        )?;
        Ok(split_by(report, room))
    }

    /// The house zero-shot in each room of `set`: the mean over the rooms, and the spread.
    fn zero_shot_rooms(
        &self,
        method: &str,
        phase: &str,
        set: &[Room],
        checkpoint: &Path,
    ) -> anyhow::Result<TransferRow> {
        let mut rows = Vec::new();
        for room in set {
            let report = self.evaluate_room(room, checkpoint)?;
            let r = row(method, phase, 0.0, 0, &report);
            eprintln!(
                "  {method} {phase}: room {} ({} states) SPL {:.3} / held out {:.3}; random {:.3} / {:.3}",
                room.key,
                room.scene.len(),
                r.trained_spl,
                r.unseen_spl,
                r.random_trained_spl,
                r.random_unseen_spl
            );
            rows.push(r);
        }
        let mean = |f: fn(&TransferRow) -> f64| rows.iter().map(f).sum::<f64>() / rows.len() as f64;
        let spread = |f: fn(&TransferRow) -> f64| {
            let m = mean(f);
            (rows.iter().map(|r| (f(r) - m).powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
        };
        Ok(TransferRow {
            method: method.to_string(),
            phase: phase.to_string(),
            minutes: 0.0,
            frames: 0,
            trained_success: mean(|r| r.trained_success),
            trained_spl: mean(|r| r.trained_spl),
            unseen_success: mean(|r| r.unseen_success),
            unseen_spl: mean(|r| r.unseen_spl),
            random_trained_spl: mean(|r| r.random_trained_spl),
            random_unseen_spl: mean(|r| r.random_unseen_spl),
            rooms: rows.len(),
            trained_spl_spread: spread(|r| r.trained_spl),
            unseen_spl_spread: spread(|r| r.unseen_spl),
            robot: None,
        })
    }

    /// Trained-goal figures over the K rooms, each through its own branch.
    fn old_rooms(
        &self,
        method: &str,
        phase: &str,
        checkpoint: &Path,
        sink: &Budget,
    ) -> anyhow::Result<TransferRow> {
        let mut reports = Vec::new();
        for room in &self.rooms {
            let report = train::evaluate_in(
                Some(&room.key),
                &room.scene,
                &room.goals,
                checkpoint,
                &self.eval_config,
                &mut train::NoProgress,
            )?;
            eprintln!(
                "  {method} {phase}: room {} trained SPL {:.3}",
                room.key,
                report.trained_mean.as_ref().map_or(0.0, |s| s.spl)
            );
            reports.push(report);
        }
        let mean = |f: &dyn Fn(&EvaluationReport) -> f64| {
            reports.iter().map(f).sum::<f64>() / reports.len().max(1) as f64
        };
        let spl = |s: &Option<EvaluationSummary>| s.as_ref().map_or(0.0, |s| s.spl);
        let success = |s: &Option<EvaluationSummary>| s.as_ref().map_or(0.0, |s| s.success_rate);
        Ok(TransferRow {
            method: method.to_string(),
            phase: phase.to_string(),
            minutes: sink.minutes(),
            frames: sink.frames,
            trained_success: mean(&|r| success(&r.trained_mean)),
            trained_spl: mean(&|r| spl(&r.trained_mean)),
            unseen_success: f64::NAN,
            unseen_spl: f64::NAN,
            random_trained_spl: mean(&|r| spl(&r.random_trained_mean)),
            random_unseen_spl: f64::NAN,
            rooms: reports.len(),
            trained_spl_spread: f64::NAN,
            unseen_spl_spread: f64::NAN,
            robot: None,
        })
    }
}

/// A report in a room never trained on, its goals split as a fine-tune there would train them.
fn split_by(mut report: EvaluationReport, room: &Room) -> EvaluationReport {
    for rows in [&mut report.goals, &mut report.random] {
        for goal in rows.iter_mut() {
            goal.trained = room.goals.contains(&goal.goal);
        }
    }
    resummarize(report)
}

/// The means of a report whose goals were re-marked trained or unseen.
fn resummarize(mut report: EvaluationReport) -> EvaluationReport {
    let split = |rows: &[train::GoalEvaluation], trained: bool| {
        EvaluationSummary::of(
            &rows
                .iter()
                .filter(|r| r.trained == trained)
                .collect::<Vec<_>>(),
        )
    };
    report.trained_mean = split(&report.goals, true);
    report.unseen_mean = split(&report.goals, false);
    report.random_trained_mean = split(&report.random, true);
    report.random_unseen_mean = split(&report.random, false);
    report
}

fn row(method: &str, phase: &str, minutes: f64, frames: u64, r: &EvaluationReport) -> TransferRow {
    let spl = |s: &Option<EvaluationSummary>| s.as_ref().map_or(0.0, |s| s.spl);
    let success = |s: &Option<EvaluationSummary>| s.as_ref().map_or(0.0, |s| s.success_rate);
    TransferRow {
        method: method.to_string(),
        phase: phase.to_string(),
        minutes,
        frames,
        trained_success: success(&r.trained_mean),
        trained_spl: spl(&r.trained_mean),
        unseen_success: success(&r.unseen_mean),
        unseen_spl: spl(&r.unseen_mean),
        random_trained_spl: spl(&r.random_trained_mean),
        random_unseen_spl: spl(&r.random_unseen_mean),
        rooms: 1,
        trained_spl_spread: 0.0,
        unseen_spl_spread: 0.0,
        robot: r.trained_mean.as_ref().and_then(RobotFigures::of),
    }
}

/// A run stopped by its budget is a finished run here.
fn run_budgeted(
    result: anyhow::Result<crate::domain::CheckpointMeta>,
    out: &Path,
    sink: &mut Budget,
) -> anyhow::Result<()> {
    match result {
        Ok(meta) => {
            sink.frames = meta.steps;
            Ok(())
        }
        Err(e) if e.downcast_ref::<train::Stopped>().is_some() => {
            if let Some(c) = train::checkpoint::Checkpoint::open_if_present(out)? {
                sink.frames = c.meta.steps;
            }
            Ok(())
        }
        Err(e) => Err(e),
    }
}

/// Stops a run at its budget of training minutes (evaluations excluded) and evaluates it at
/// the first checkpoint past each mark.
struct Budget {
    budget: Duration,
    marks: Vec<f64>,
    training_time: Duration,
    resumed_at: Instant,
    frames: u64,
    rows: Vec<TransferRow>,
}

impl Budget {
    /// `spent` is time the run has already cost (a pretrain counted in its minutes).
    fn new(minutes: f64, marks: &[f64], spent: Duration) -> Budget {
        Budget {
            budget: Duration::from_secs_f64(minutes * 60.0),
            marks: marks.to_vec(),
            training_time: spent,
            resumed_at: Instant::now(),
            frames: 0,
            rows: Vec::new(),
        }
    }

    fn minutes(&self) -> f64 {
        self.training_time.as_secs_f64() / 60.0
    }

    /// Evaluates the run's last checkpoint if it ended on its frames before the last mark.
    fn finish(&mut self, bench: &TransferBench, method: &str, phase: &str, out: &Path) {
        if self.marks.is_empty() {
            return;
        }
        self.training_time += self.resumed_at.elapsed();
        self.marks.clear();
        match bench.evaluate_new(out) {
            Ok(report) => {
                let row = row(method, phase, self.minutes(), self.frames, &report);
                eprintln!("{}", format_row(&row));
                self.rows.push(row);
            }
            Err(e) => eprintln!("evaluation of {} failed: {e:#}", out.display()),
        }
        self.resumed_at = Instant::now();
    }

    fn with<'a>(
        &'a mut self,
        bench: &'a TransferBench,
        method: &'a str,
        phase: &'a str,
    ) -> Marked<'a> {
        Marked {
            budget: self,
            bench,
            method,
            phase,
        }
    }
}

impl Progress for Budget {
    fn report(&mut self, report: &ProgressReport) {
        self.frames = report.step;
    }

    fn should_stop(&mut self) -> bool {
        self.training_time + self.resumed_at.elapsed() >= self.budget
    }

    fn checkpoint_written(&mut self, _path: &Path, step: u64) {
        self.frames = step;
        self.training_time += self.resumed_at.elapsed();
        self.resumed_at = Instant::now();
    }
}

/// A [`Budget`] that evaluates in the new room at its marks.
struct Marked<'a> {
    budget: &'a mut Budget,
    bench: &'a TransferBench,
    method: &'a str,
    phase: &'a str,
}

impl Progress for Marked<'_> {
    fn report(&mut self, report: &ProgressReport) {
        self.budget.report(report);
    }

    fn should_stop(&mut self) -> bool {
        self.budget.should_stop()
    }

    fn checkpoint_written(&mut self, path: &Path, step: u64) {
        let budget = &mut *self.budget;
        budget.training_time += budget.resumed_at.elapsed();
        budget.frames = step;
        let minutes = budget.minutes();
        // The run's last checkpoint is written when the budget, the last mark, is spent.
        let last = budget.marks.len() == 1 && budget.should_stop();
        if last || budget.marks.first().is_some_and(|&m| minutes >= m) {
            budget.marks.retain(|&m| m > minutes);
            if last {
                budget.marks.clear();
            }
            match self.bench.evaluate_new(path) {
                Ok(report) => {
                    let row = row(self.method, self.phase, minutes, step, &report);
                    eprintln!("{}", format_row(&row));
                    budget.rows.push(row);
                }
                Err(e) => eprintln!("evaluation at {step} frames failed: {e:#}"),
            }
        }
        budget.resumed_at = Instant::now();
    }
}

/// `count` goals of a room spread over it, and `held_out` more never trained on.
pub fn room_goals(scene: &Arc<Scene>, count: usize, held_out: usize) -> (Vec<usize>, Vec<usize>) {
    let goals = spread_goals(scene, count, &[]);
    let unseen = spread_goals(scene, held_out, &goals);
    (goals, unseen)
}

pub fn header() -> String {
    "method   phase              min   frames | new room trained: success   SPL | held out: success   SPL | random: trained SPL  held-out SPL".into()
}

pub fn format_row(row: &TransferRow) -> String {
    let figure = |v: f64| {
        if v.is_nan() {
            "    -".to_string()
        } else {
            format!("{v:>5.3}")
        }
    };
    let robot = match &row.robot {
        Some(r) => format!(
            " | robot: success {}, arrival precision {}, recall {}; over (state, goal) pairs {} / {}",
            figure(r.success),
            r.arrival_precision.map_or("    -".into(), figure),
            r.arrival_recall.map_or("    -".into(), figure),
            r.pair_precision.map_or("    -".into(), figure),
            r.pair_recall.map_or("    -".into(), figure),
        ),
        None => String::new(),
    };
    let spread = if row.rooms > 1 && row.unseen_spl_spread.is_finite() {
        format!(
            " | over {} rooms, spread (sd) of SPL {:.3} / held out {:.3}",
            row.rooms, row.trained_spl_spread, row.unseen_spl_spread
        )
    } else {
        String::new()
    };
    format!(
        "{:<8} {:<16} {:>5.1} {:>8} |                    {}  {} |           {}  {} |              {}         {}{spread}{robot}",
        row.method,
        row.phase,
        row.minutes,
        row.frames,
        figure(row.trained_success),
        figure(row.trained_spl),
        figure(row.unseen_success),
        figure(row.unseen_spl),
        figure(row.random_trained_spl),
        figure(row.random_unseen_spl),
    )
}

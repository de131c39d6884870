//! `hausr bench learn`: does the agent learn in CPU-minutes, and reach goals it never trained
//! on? Pretrains, then trains HAUSR and the λ = 0 baseline on the same scene and goals for the
//! same wall-clock budget, evaluating at intervals on the trained goals and on unseen goals, with
//! a uniformly random policy's figures on the same starts beside every row.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::scene::Scene;
use crate::spec::{JobConfig, Method, ProgressReport};
use crate::train::{self, Progress};

/// One row of the learning table.
#[derive(Debug, Clone, Serialize)]
pub struct LearningRow {
    pub method: String,
    pub frames: u64,
    /// Training wall-clock minutes (evaluation time excluded).
    pub minutes: f64,
    pub trained_success: f64,
    pub trained_spl: f64,
    pub trained_length_ratio: Option<f64>,
    pub unseen_success: f64,
    pub unseen_spl: f64,
    pub unseen_length_ratio: Option<f64>,
    pub random_trained_success: f64,
    pub random_trained_spl: f64,
    pub random_unseen_success: f64,
    pub random_unseen_spl: f64,
}

pub struct LearnBench {
    pub scene: Arc<Scene>,
    pub trained_goals: Vec<usize>,
    pub unseen_goals: Vec<usize>,
    pub config: JobConfig,
    pub eval_config: JobConfig,
    pub minutes: f64,
    /// Evaluations per run (evenly spaced in frames).
    pub evaluations: u64,
    pub work_dir: PathBuf,
}

/// Picks `count` goals spread over the scene: greedy farthest-point selection on shortest-path
/// distance, so training goals are well separated.
pub fn spread_goals(scene: &Scene, count: usize, exclude: &[usize]) -> Vec<usize> {
    let candidates: Vec<usize> = (0..scene.len())
        .filter(|&g| !exclude.contains(&g) && scene.start_states(g).len() + 1 == scene.len())
        .collect();
    let mut chosen: Vec<usize> = Vec::new();
    if let Some(&first) = candidates.first() {
        chosen.push(first);
    }
    while chosen.len() < count.min(candidates.len()) {
        let next = candidates
            .iter()
            .copied()
            .filter(|c| !chosen.contains(c))
            .max_by_key(|&c| {
                chosen
                    .iter()
                    .chain(exclude)
                    .map(|&g| {
                        scene
                            .distance(c, g)
                            .unwrap_or(0)
                            .min(scene.distance(g, c).unwrap_or(0))
                    })
                    .min()
                    .unwrap_or(0)
            })
            .expect("a candidate is left");
        chosen.push(next);
    }
    chosen
}

impl LearnBench {
    /// Runs one method for the budget and returns its rows.
    pub fn run(
        &self,
        method: Method,
        pretrained: &std::path::Path,
    ) -> anyhow::Result<Vec<LearningRow>> {
        let out = self.work_dir.join(match method {
            Method::Hausr => "hausr",
            Method::Baseline => "baseline",
        });
        let _ = std::fs::remove_dir_all(&out);
        let mut all_goals = self.trained_goals.clone();
        all_goals.extend(&self.unseen_goals);
        let mut config = self.config.clone();
        // `steps` is the frames expected within the time budget: it spaces the evaluations and
        // sets the learning-rate annealing; the budget itself stops the run.
        config.run.checkpoint_every = (config.run.steps / self.evaluations).max(1);
        let mut sink = BudgetProgress {
            bench: self,
            method,
            goals: all_goals,
            budget: Duration::from_secs_f64(self.minutes * 60.0),
            training_time: Duration::ZERO,
            resumed_at: Instant::now(),
            rows: Vec::new(),
            last_frames: 0,
        };
        let init = (method == Method::Hausr || method == Method::Baseline).then_some(pretrained);
        match train::train(
            &self.scene,
            &self.trained_goals,
            method,
            &config,
            init,
            &out,
            &mut sink,
        ) {
            Ok(_) => {}
            Err(e) if e.downcast_ref::<train::Stopped>().is_some() => {}
            Err(e) => return Err(e),
        }
        Ok(sink.rows)
    }
}

struct BudgetProgress<'a> {
    bench: &'a LearnBench,
    method: Method,
    goals: Vec<usize>,
    budget: Duration,
    training_time: Duration,
    resumed_at: Instant,
    rows: Vec<LearningRow>,
    last_frames: u64,
}

impl Progress for BudgetProgress<'_> {
    fn report(&mut self, report: &ProgressReport) {
        self.last_frames = report.step;
        let metric = |name: &str| report.metrics.get(name).copied().unwrap_or(0.0);
        let pose = report
            .metrics
            .get("pose_loss")
            .map(|loss| format!(", pose loss {loss:.4}"))
            .unwrap_or_default();
        eprintln!(
            "  {:?} {} frames, {:.0} fps, success {:.2}, auxiliary success {:.2}, entropy {:.3}, |ÂV| {:.3}, |Âψ| {:.3}{pose}",
            self.method,
            report.step,
            report.frames_per_second,
            metric("success_rate"),
            metric("auxiliary_success_rate"),
            metric("entropy"),
            metric("value_advantage_abs"),
            metric("psi_advantage_abs"),
        );
    }

    fn should_stop(&mut self) -> bool {
        self.training_time + self.resumed_at.elapsed() >= self.budget
    }

    fn checkpoint_written(&mut self, path: &std::path::Path, step: u64) {
        self.training_time += self.resumed_at.elapsed();
        match train::evaluate(
            &self.bench.scene,
            &self.goals,
            path,
            &self.bench.eval_config,
            &mut train::NoProgress,
        ) {
            Ok(report) => {
                let get = |s: &Option<train::evaluate::EvaluationSummary>| s.clone();
                let (t, u, rt, ru) = (
                    get(&report.trained_mean),
                    get(&report.unseen_mean),
                    get(&report.random_trained_mean),
                    get(&report.random_unseen_mean),
                );
                let row = LearningRow {
                    method: format!("{:?}", self.method).to_lowercase(),
                    frames: step,
                    minutes: self.training_time.as_secs_f64() / 60.0,
                    trained_success: t.as_ref().map_or(0.0, |s| s.success_rate),
                    trained_spl: t.as_ref().map_or(0.0, |s| s.spl),
                    trained_length_ratio: t.as_ref().and_then(|s| s.length_ratio),
                    unseen_success: u.as_ref().map_or(0.0, |s| s.success_rate),
                    unseen_spl: u.as_ref().map_or(0.0, |s| s.spl),
                    unseen_length_ratio: u.as_ref().and_then(|s| s.length_ratio),
                    random_trained_success: rt.as_ref().map_or(0.0, |s| s.success_rate),
                    random_trained_spl: rt.as_ref().map_or(0.0, |s| s.spl),
                    random_unseen_success: ru.as_ref().map_or(0.0, |s| s.success_rate),
                    random_unseen_spl: ru.as_ref().map_or(0.0, |s| s.spl),
                };
                eprintln!("{}", format_row(&row));
                self.rows.push(row);
            }
            Err(e) => eprintln!("evaluation at {step} frames failed: {e:#}"),
        }
        self.resumed_at = Instant::now();
    }
}

pub fn header() -> String {
    "method    frames     min | trained: success   SPL  len/short | unseen: success   SPL  len/short | random trained: success   SPL | random unseen: success   SPL".to_string()
}

pub fn format_row(row: &LearningRow) -> String {
    let ratio = |r: Option<f64>| r.map_or("    -".to_string(), |r| format!("{r:>5.2}"));
    format!(
        "{:<8} {:>8} {:>6.1} |          {:>5.2} {:>5.3}      {} |         {:>5.2} {:>5.3}      {} |                  {:>5.2} {:>5.3} |                 {:>5.2} {:>5.3}",
        row.method,
        row.frames,
        row.minutes,
        row.trained_success,
        row.trained_spl,
        ratio(row.trained_length_ratio),
        row.unseen_success,
        row.unseen_spl,
        ratio(row.unseen_length_ratio),
        row.random_trained_success,
        row.random_trained_spl,
        row.random_unseen_success,
        row.random_unseen_spl
    )
}

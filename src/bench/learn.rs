//! `hausr bench learn`: does the agent learn in CPU-minutes, and reach goals it never trained
//! on? Pretrains, then trains HAUSR and the λ = 0 baseline on the same scene and goals for the
//! same wall-clock budget, evaluating at intervals on the trained goals and on unseen goals, with
//! a uniformly random policy's figures on the same starts beside every row.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::domain::{JobConfig, Method, ProgressReport};
use crate::scene::Scene;
use crate::train::{self, Progress};

/// One row of the learning table.
#[derive(Debug, Clone, Serialize)]
pub struct LearningRow {
    pub method: String,
    pub seed: u64,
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
    /// Runs every (method, seed) pair, `parallel` at a time, each on threads of its own (its
    /// `threads` cores: one a run with the `cpu` preset), and returns their rows in the order of
    /// `runs`. Every run keeps its own wall-clock budget.
    pub fn run_all(
        &self,
        runs: &[(Method, u64)],
        parallel: usize,
        pretrained: &std::path::Path,
    ) -> anyhow::Result<Vec<LearningRow>> {
        let next = std::sync::atomic::AtomicUsize::new(0);
        let results: Vec<std::sync::Mutex<Option<anyhow::Result<Vec<LearningRow>>>>> =
            runs.iter().map(|_| std::sync::Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..parallel.clamp(1, runs.len().max(1)) {
                scope.spawn(|| loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(&(method, seed)) = runs.get(i) else {
                        break;
                    };
                    let result = self.run(method, seed, pretrained);
                    *results[i].lock().unwrap() = Some(result);
                });
            }
        });
        let mut rows = Vec::new();
        for (result, &(method, seed)) in results.into_iter().zip(runs) {
            let result = result.into_inner().unwrap().expect("every run ran");
            rows.extend(result.map_err(|e| e.context(format!("{method:?}, seed {seed}")))?);
        }
        Ok(rows)
    }

    /// Runs one method with one seed for the budget and returns its rows.
    pub fn run(
        &self,
        method: Method,
        seed: u64,
        pretrained: &std::path::Path,
    ) -> anyhow::Result<Vec<LearningRow>> {
        anyhow::ensure!(
            method.learns(),
            "bench learn trains networks; the planner has none (bench capture measures it)"
        );
        let name = method.name();
        let out = self.work_dir.join(format!("{name}-seed{seed}"));
        let _ = std::fs::remove_dir_all(&out);
        let mut all_goals = self.trained_goals.clone();
        all_goals.extend(&self.unseen_goals);
        let mut config = self.config.clone();
        config.run.seed = seed;
        // `steps` is the frames expected within the time budget: it spaces the evaluations and
        // sets the learning-rate annealing; the budget itself stops the run.
        config.run.checkpoint_every = (config.run.steps / self.evaluations).max(1);
        let mut sink = BudgetProgress {
            bench: self,
            method,
            seed,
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
    seed: u64,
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
        let imitation = report
            .metrics
            .get("imitation_loss")
            .map(|loss| format!(", imitation loss {loss:.4}"))
            .unwrap_or_default();
        eprintln!(
            "  {:?} seed {} {} frames, {:.0} fps, success {:.2}, auxiliary success {:.2}, entropy {:.3}, |ÂV| {:.3}, |Âψ| {:.3}{pose}{imitation}",
            self.method,
            self.seed,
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
                let get = |s: &Option<train::EvaluationSummary>| s.clone();
                let (t, u, rt, ru) = (
                    get(&report.trained_mean),
                    get(&report.unseen_mean),
                    get(&report.random_trained_mean),
                    get(&report.random_unseen_mean),
                );
                let row = LearningRow {
                    method: format!("{:?}", self.method).to_lowercase(),
                    seed: self.seed,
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
    "method   seed   frames     min | trained: success   SPL  len/short | unseen: success   SPL  len/short | random trained: success   SPL | random unseen: success   SPL".to_string()
}

pub fn format_row(row: &LearningRow) -> String {
    let ratio = |r: Option<f64>| r.map_or("    -".to_string(), |r| format!("{r:>5.2}"));
    format!(
        "{:<8} {:>4} {:>8} {:>6.1} |          {:>5.2} {:>5.3}      {} |         {:>5.2} {:>5.3}      {} |                  {:>5.2} {:>5.3} |                 {:>5.2} {:>5.3}",
        row.method,
        row.seed,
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

/// Mean and range of one figure over seeds.
fn spread(values: &[f64]) -> String {
    if values.is_empty() {
        return "-".into();
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if values.len() == 1 {
        format!("{mean:.3}")
    } else {
        format!("{mean:.3} ({min:.3}–{max:.3})")
    }
}

/// Each method's last evaluation of every seed, as the mean over seeds with its range, and the
/// random walk on the same starts (its mean over every run) beside them.
pub fn summary(rows: &[LearningRow]) -> String {
    let mut out = String::from(
        "method      seeds | frames (mean) | trained: success       SPL                 | unseen: success        SPL\n",
    );
    let mut methods: Vec<&str> = Vec::new();
    for row in rows {
        if !methods.contains(&row.method.as_str()) {
            methods.push(&row.method);
        }
    }
    let mut finals: Vec<&LearningRow> = Vec::new();
    for method in &methods {
        let mut seeds: Vec<u64> = rows
            .iter()
            .filter(|r| r.method == *method)
            .map(|r| r.seed)
            .collect();
        seeds.dedup();
        let last: Vec<&LearningRow> = seeds
            .iter()
            .filter_map(|&seed| {
                rows.iter()
                    .filter(|r| r.method == *method && r.seed == seed)
                    .max_by_key(|r| r.frames)
            })
            .collect();
        let figure =
            |f: fn(&LearningRow) -> f64| spread(&last.iter().map(|r| f(r)).collect::<Vec<_>>());
        let frames = last.iter().map(|r| r.frames as f64).sum::<f64>() / last.len().max(1) as f64;
        out += &format!(
            "{method:<11} {:>5} | {frames:>13.0} | {:<22} {:<20}| {:<22} {}\n",
            last.len(),
            figure(|r| r.trained_success),
            figure(|r| r.trained_spl),
            figure(|r| r.unseen_success),
            figure(|r| r.unseen_spl),
        );
        finals.extend(last);
    }
    let random = |f: fn(&LearningRow) -> f64| {
        let values: Vec<f64> = finals.iter().map(|r| f(r)).collect();
        if values.is_empty() {
            "-".to_string()
        } else {
            format!("{:.3}", values.iter().sum::<f64>() / values.len() as f64)
        }
    };
    out += &format!(
        "{:<11} {:>5} | {:>13} | {:<22} {:<20}| {:<22} {}\n",
        "random walk",
        "",
        "",
        random(|r| r.random_trained_success),
        random(|r| r.random_trained_spl),
        random(|r| r.random_unseen_success),
        random(|r| r.random_unseen_spl),
    );
    out
}
